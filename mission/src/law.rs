//! The paper's control laws as pure functions of a position snapshot (no I/O, no clock).
//!
//! Three layers, each computed as rarely as its inputs change:
//! - [`Formation`]: everything that depends only on the desired shape C (C_b, the rows of
//!   C_b⁺, c_s). Built once per mission, or once per membership change for a sub-team.
//! - [`Snapshot`]: the O(N) aggregates of one position sample Q (q_0, Q_b C_bᵀ, H, G and the
//!   error variables). Built once per control tick.
//! - [`Snapshot::command`]: robot i's column u_i of the team input U, O(1) from a snapshot.
//!
//! No N×N matrix is ever formed: the centering matrix K_b of the paper is applied implicitly by
//! subtracting centroids, and G = Q_b C_b⁺ is computed as M·P with M = Q_b C_bᵀ and
//! P = (C_b C_bᵀ)⁻¹, both d×d.
//!
//! Points are `Vector3`; a 2D mission keeps z ≡ 0 exactly (every 2D term below maps the plane
//! z = 0 into itself), which lets one code path serve both dimensions.

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

/// A point or a velocity. In 2D missions the z component is always exactly 0.
pub type Vec3 = Vector3<f64>;
/// A d×d matrix (the upper-left 2×2 block in 2D, zeros elsewhere).
pub type Mat3 = Matrix3<f64>;

/// Dimension of the workspace the robots move in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dim {
    D2,
    D3,
}

impl Dim {
    /// Number of coordinates (2 or 3).
    pub fn n(self) -> usize {
        match self {
            Dim::D2 => 2,
            Dim::D3 => 3,
        }
    }
}

/// The control law, selected by name in the mission file (`[control] law`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Law {
    /// U_f = U_γ + U_0 + U_θ + U_s — eq. (18). 2D only.
    Decoupled,
    /// 2D: U_γ + U_0 + U_θq + U_sq — eqs. (12), (15), (19), (20); 3D: U_γ + U_0 + U_sq.
    CurrentShape,
    /// U_γ + U_0 + U_Hd — eqs. (12), (15), (21). 2D and 3D.
    Similarity,
    /// Baseline [23] on the complete graph, in centroid form:
    /// `u_i = −α_H((q_i − q_0) − (t_i − t_0)) − α_0 e_0`, t_i the columns of Q_T.
    Dimarogonas,
    /// Baseline [26] on the complete graph:
    /// `u_i = −α_H Σ_j (‖q_i−q_j‖² − d_ij²)(q_i − q_j) − α_0 e_0`, d_ij = s_d‖c_i − c_j‖.
    Krick,
}

impl Law {
    /// All laws with their mission-file names.
    pub const ALL: [(Law, &'static str); 5] = [
        (Law::Decoupled, "decoupled"),
        (Law::CurrentShape, "current-shape"),
        (Law::Similarity, "similarity"),
        (Law::Dimarogonas, "dimarogonas"),
        (Law::Krick, "krick"),
    ];

    /// The mission-file name of this law.
    pub fn name(self) -> &'static str {
        Law::ALL.iter().find(|(l, _)| *l == self).map(|(_, n)| *n).unwrap_or("?")
    }

    /// Parses a mission-file name.
    pub fn from_name(name: &str) -> Option<Law> {
        Law::ALL.iter().find(|(_, n)| *n == name).map(|(l, _)| *l)
    }

    /// Whether the law is defined in 3D (U_θ and U_θq use the 2D rotation S).
    pub fn supports(self, dim: Dim) -> bool {
        !(self == Law::Decoupled && dim == Dim::D3)
    }
}

/// Control weights α of the paper, each in 1/s (they are rates of exponential decay).
///
/// `alpha_theta` and `alpha_s` serve as α_θ, α_s in (16)–(17) and as α_θq, α_sq in (19)–(20).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// α_H > 0, weight of the pure deformation term U_H (9).
    pub alpha_h: f64,
    /// α_G ≥ 0, weight of the affine deformation term U_G (11).
    pub alpha_g: f64,
    /// α_0 > 0, centroid gain (15).
    pub alpha_0: f64,
    /// α_θ > 0, rotation gain (16), (19).
    pub alpha_theta: f64,
    /// α_s > 0, scale gain (17), (20).
    pub alpha_s: f64,
    /// α_Hd > 0, desired-similarity gain (21).
    pub alpha_hd: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Gains { alpha_h: 1.0, alpha_g: 0.0, alpha_0: 1.0, alpha_theta: 1.0, alpha_s: 1.0, alpha_hd: 1.0 }
    }
}

/// The desired absolute configuration Q_T = s_d R_d C_b + q_0d — eq. (2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    /// q_0d, the desired centroid.
    pub centroid: Vec3,
    /// θ_d in radians: in 2D the angle of R_d, in 3D the angle about `axis`.
    pub theta: f64,
    /// Unit rotation axis (z in 2D).
    pub axis: Vec3,
    /// s_d > 0, the desired size.
    pub scale: f64,
}

impl Target {
    /// A target with the given centroid, angle (rad) about `axis`, and scale.
    pub fn new(centroid: Vec3, theta: f64, axis: Vec3, scale: f64) -> Target {
        Target { centroid, theta, axis: axis.normalize(), scale }
    }

    /// R_d(θ_d).
    pub fn rotation(&self) -> Mat3 {
        Rotation3::from_axis_angle(&Unit::new_normalize(self.axis), self.theta).into_inner()
    }

    /// H_d = s_d R_d — the desired similarity of eq. (21).
    pub fn similarity(&self) -> Mat3 {
        self.rotation() * self.scale
    }
}

/// Why a shape cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    #[error("needs at least 2 robots, got {0}")]
    TooFew(usize),
    #[error("all points are equal (c_s = 0): the shape is degenerate")]
    Degenerate,
    #[error("a coordinate is not finite")]
    NotFinite,
    #[error("2D shape has a non-zero z coordinate")]
    NotPlanar,
}

/// The relative tolerance used to decide whether C_b C_bᵀ is invertible (the affine fit G needs
/// a C_b of full rank d: not collinear in 2D, not coplanar in 3D). The smallest eigenvalue of
/// C_b C_bᵀ / c_s must exceed it; 1e-9 is far above rounding (~1e-16) and far below any shape a
/// user would draw on purpose (a 1 m shape 1 µm thick gives 1e-12 — rank-deficient for us).
pub const RANK_TOL: f64 = 1e-9;

/// Everything that depends only on the desired shape C: built once per mission (or per
/// membership change), then shared read-only by every tick.
#[derive(Clone, Debug)]
pub struct Formation {
    dim: Dim,
    /// c_b,i — columns of C_b = C K_b (1).
    c_b: Vec<Vec3>,
    /// c_0 of this (sub-)shape.
    c_0: Vec3,
    /// c_0(sub) − c_0(full): where this sub-team's centroid sits in the full shape's frame.
    /// Zero for the full team. Shifts the sub-team's target centroid so that every member heads
    /// for the place it holds in the full target.
    offset: Vec3,
    /// c_s = ‖C_b‖²_F.
    c_s: f64,
    /// w_i = (C_b C_bᵀ)⁻¹ c_b,i, the i-th row of C_b⁺ (as a column). `None` when C_b is not of
    /// full rank d, and then the affine term is unavailable.
    pinv_rows: Option<Vec<Vec3>>,
    /// P = (C_b C_bᵀ)⁻¹ when it exists.
    pinv: Option<Mat3>,
}

impl Formation {
    /// Builds the formation of the full shape C (robot i = `shape[i]`).
    pub fn new(dim: Dim, shape: &[Vec3]) -> Result<Formation, ShapeError> {
        let ids: Vec<usize> = (0..shape.len()).collect();
        Formation::sub_team(dim, shape, &ids)
    }

    /// Builds the formation of the sub-team `members` (indices into the full shape, in the order
    /// their positions will be given). Each member keeps its place in the full target: the
    /// sub-team's target centroid is shifted by s_d R_d (c_0(sub) − c_0(full)).
    pub fn sub_team(dim: Dim, shape: &[Vec3], members: &[usize]) -> Result<Formation, ShapeError> {
        if members.len() < 2 {
            return Err(ShapeError::TooFew(members.len()));
        }
        if shape.iter().any(|p| !p.iter().all(|x| x.is_finite())) {
            return Err(ShapeError::NotFinite);
        }
        if dim == Dim::D2 && shape.iter().any(|p| p.z != 0.0) {
            return Err(ShapeError::NotPlanar);
        }
        let full_c0 = mean(shape.iter().copied());
        let c_0 = mean(members.iter().map(|&i| shape[i]));
        let c_b: Vec<Vec3> = members.iter().map(|&i| shape[i] - c_0).collect();
        let c_s: f64 = c_b.iter().map(|c| c.norm_squared()).sum();
        let scale2 = c_b.iter().map(|c| c.norm_squared()).fold(0.0, f64::max);
        if c_s <= 0.0 || scale2 <= f64::EPSILON * f64::EPSILON * full_c0.norm_squared().max(1.0) {
            return Err(ShapeError::Degenerate);
        }
        let pinv = inverse_scatter(dim, &c_b, c_s);
        let pinv_rows = pinv.map(|p| c_b.iter().map(|c| p * c).collect());
        Ok(Formation { dim, c_b, c_0, offset: c_0 - full_c0, c_s, pinv_rows, pinv })
    }

    pub fn dim(&self) -> Dim {
        self.dim
    }

    /// Number of robots in this (sub-)team.
    pub fn len(&self) -> usize {
        self.c_b.len()
    }

    /// Always false: a formation has at least 2 robots.
    pub fn is_empty(&self) -> bool {
        self.c_b.is_empty()
    }

    /// c_s = ‖C_b‖²_F.
    pub fn c_s(&self) -> f64 {
        self.c_s
    }

    /// c_b,i.
    pub fn c_b(&self, i: usize) -> Vec3 {
        self.c_b[i]
    }

    /// The centroid of this (sub-)shape, in the shape's frame.
    pub fn shape_centroid(&self) -> Vec3 {
        self.c_0
    }

    /// Whether the affine fit G (10) exists: C_b of full rank (2D not collinear, 3D not coplanar).
    pub fn has_affine(&self) -> bool {
        self.pinv_rows.is_some()
    }

    /// RMS radius of the shape, ρ = √(c_s / N): the length that normalises tolerances.
    pub fn rms_radius(&self) -> f64 {
        (self.c_s / self.len() as f64).sqrt()
    }

    /// The desired position of member i under `target`: column i of Q_T (2), with the sub-team
    /// centroid shift applied.
    pub fn target_position(&self, target: &Target, i: usize) -> Vec3 {
        self.target_centroid(target) + target.similarity() * self.c_b[i]
    }

    /// The centroid this (sub-)team must reach: q_0d + s_d R_d (c_0(sub) − c_0(full)).
    pub fn target_centroid(&self, target: &Target) -> Vec3 {
        target.centroid + target.similarity() * self.offset
    }

    /// Computes the O(N) aggregates of the sample `q` (member order) for `target`.
    ///
    /// `q` must have `self.len()` finite entries; the agent and the world validate positions at
    /// their edges, so this function does not return a `Result`.
    pub fn snapshot(&self, q: &[Vec3], target: &Target) -> Snapshot<'_> {
        assert_eq!(q.len(), self.len(), "snapshot needs one position per member");
        let q_0 = mean(q.iter().copied());
        // M = Q_b C_bᵀ = Σ_i q_b,i c_b,iᵀ. Since Σ c_b,i = 0 this equals Σ q_i c_b,iᵀ, but
        // centring first keeps it accurate far from the origin.
        let mut m = Mat3::zeros();
        for (qi, ci) in q.iter().zip(&self.c_b) {
            m += (qi - q_0) * ci.transpose();
        }
        let (h, s_h, r_h) = match self.dim {
            Dim::D2 => similarity_2d(&m, self.c_s),
            Dim::D3 => similarity_3d(&m, self.c_s),
        };
        let r_d = target.rotation();
        let (theta_h, e_theta) = match self.dim {
            Dim::D2 => {
                let theta_h = r_h[(1, 0)].atan2(r_h[(0, 0)]);
                (theta_h, wrap_angle(theta_h - target.theta))
            }
            Dim::D3 => {
                // In 3D, e_θ is the angle of the rotation R_h R_dᵀ (geodesic distance on SO(3)).
                let rel = r_h * r_d.transpose();
                let cos = ((rel.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
                (f64::NAN, cos.acos())
            }
        };
        Snapshot {
            f: self,
            q_0,
            m,
            h,
            s_h,
            r_h,
            theta_h,
            e_0: q_0 - self.target_centroid(target),
            e_theta,
            e_s: s_h - target.scale,
            h_d: r_d * target.scale,
            target: *target,
        }
    }
}

/// The aggregates of one position sample: what every robot's column needs, computed once.
#[derive(Clone, Debug)]
pub struct Snapshot<'f> {
    f: &'f Formation,
    /// q_0, centroid of the sample.
    pub q_0: Vec3,
    /// M = Q_b C_bᵀ.
    pub m: Mat3,
    /// H = s_h R_h, the optimal similarity — (6)–(7) in 2D, Kabsch in 3D (Sec. V-D).
    pub h: Mat3,
    /// s_h, the scale of H.
    pub s_h: f64,
    /// R_h, the rotation of H.
    pub r_h: Mat3,
    /// θ_h = atan2(h_2, h_1) in 2D; NaN in 3D.
    pub theta_h: f64,
    /// e_0 = q_0 − q_0d (14).
    pub e_0: Vec3,
    /// e_θ = θ_h − θ_d wrapped into (−π, π] (Remark 1); in 3D the angle of R_h R_dᵀ (≥ 0).
    pub e_theta: f64,
    /// e_s = s_h − s_d (14).
    pub e_s: f64,
    /// H_d = s_d R_d (21).
    pub h_d: Mat3,
    target: Target,
}

impl Snapshot<'_> {
    /// G = Q_b C_b⁺ = M (C_b C_bᵀ)⁻¹ — eq. (10), or `None` when the shape cannot carry the
    /// affine term. The commands do not need it (they use G c_b,i = M w_i); tests and records do.
    pub fn g(&self) -> Option<Mat3> {
        self.f.pinv.map(|p| self.m * p)
    }

    /// The formation this snapshot belongs to.
    pub fn formation(&self) -> &Formation {
        self.f
    }

    /// The target the errors are measured against.
    pub fn target(&self) -> &Target {
        &self.target
    }

    /// q_b,i = q_i − q_0, centroid-free position of member i.
    fn q_b(&self, q_i: Vec3) -> Vec3 {
        q_i - self.q_0
    }

    /// U_H column i: `H c_b,i − q_b,i` — eq. (9).
    pub fn u_h(&self, i: usize, q_i: Vec3) -> Vec3 {
        self.h * self.f.c_b[i] - self.q_b(q_i)
    }

    /// U_G column i: `G c_b,i − q_b,i` — eq. (11), with G c_b,i = M w_i. Zero when the shape
    /// cannot carry the affine term.
    pub fn u_g(&self, i: usize, q_i: Vec3) -> Vec3 {
        match &self.f.pinv_rows {
            Some(w) => self.m * w[i] - self.q_b(q_i),
            None => Vec3::zeros(),
        }
    }

    /// U_γ column i: `α_H U_H + α_G U_G` — eq. (12).
    pub fn u_gamma(&self, g: &Gains, i: usize, q_i: Vec3) -> Vec3 {
        let mut u = self.u_h(i, q_i) * g.alpha_h;
        if g.alpha_g != 0.0 {
            u += self.u_g(i, q_i) * g.alpha_g;
        }
        u
    }

    /// U_0 column: `−α_0 e_0` — eq. (15) (the same for every robot).
    pub fn u_0(&self, g: &Gains) -> Vec3 {
        -self.e_0 * g.alpha_0
    }

    /// U_θ column i: `−α_θ e_θ S H c_b,i` — eq. (16). 2D only.
    pub fn u_theta(&self, g: &Gains, i: usize) -> Vec3 {
        -rot90(self.h * self.f.c_b[i]) * (g.alpha_theta * self.e_theta)
    }

    /// U_s column i: `−α_s e_s (1/s_h) H c_b,i` — eq. (17).
    ///
    /// Computed as `−α_s e_s R_h c_b,i` (H / s_h = R_h): the same for s_h > 0, and defined when
    /// every robot is at one point (s_h = 0, where H / s_h would be 0 · ∞ = NaN); there it
    /// expands the team along its shape.
    pub fn u_s(&self, g: &Gains, i: usize) -> Vec3 {
        -(self.r_h * self.f.c_b[i]) * (g.alpha_s * self.e_s)
    }

    /// U_θq column i: `−α_θq e_θ S q_b,i` — eq. (19). 2D only.
    pub fn u_theta_q(&self, g: &Gains, q_i: Vec3) -> Vec3 {
        -rot90(self.q_b(q_i)) * (g.alpha_theta * self.e_theta)
    }

    /// U_sq column i: `−α_sq e_s q_b,i` — eq. (20).
    pub fn u_s_q(&self, g: &Gains, q_i: Vec3) -> Vec3 {
        -self.q_b(q_i) * (g.alpha_s * self.e_s)
    }

    /// U_Hd column i: `α_Hd (H_d c_b,i − q_b,i)` — eq. (21).
    pub fn u_hd(&self, g: &Gains, i: usize, q_i: Vec3) -> Vec3 {
        (self.h_d * self.f.c_b[i] - self.q_b(q_i)) * g.alpha_hd
    }

    /// γ = ½‖Q_b − H C_b‖²_F — eq. (5). O(N): a metric, not needed for the commands.
    pub fn gamma(&self, q: &[Vec3]) -> f64 {
        0.5 * q.iter().zip(&self.f.c_b).map(|(qi, ci)| (self.q_b(*qi) - self.h * ci).norm_squared()).sum::<f64>()
    }

    /// The error variables of eq. (14) and the similarity's parameters, for records.
    pub fn metrics(&self, q: &[Vec3]) -> Metrics {
        Metrics {
            gamma: self.gamma(q),
            e_0: self.e_0,
            e_theta: self.e_theta,
            e_s: self.e_s,
            s_h: self.s_h,
            theta_h: self.theta_h,
        }
    }
}

/// A sample's errors as the records and the team's ROS 2 status give them: γ (5), ‖e_0‖, e_θ
/// and e_s (eq. 14), against the active target, whose index it names, and the bodies' smallest
/// gap of the tick (robots with bodies, `[safety]`, only).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleErrors {
    pub gamma: f64,
    pub e0: f64,
    pub e_theta: f64,
    pub e_s: f64,
    /// The active target's index.
    pub target: usize,
    /// The smallest body-to-body gap (m).
    pub min_gap: Option<f64>,
}

/// The error variables of eq. (14) plus s_h and θ_h, as recorded per sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// γ (5).
    pub gamma: f64,
    /// e_0 = q_0 − q_0d.
    pub e_0: Vec3,
    /// e_θ (2D: wrapped θ_h − θ_d; 3D: angle of R_h R_dᵀ).
    pub e_theta: f64,
    /// e_s = s_h − s_d.
    pub e_s: f64,
    /// s_h.
    pub s_h: f64,
    /// θ_h (NaN in 3D).
    pub theta_h: f64,
}

/// A law with its gains over a formation: "the controller". Pure: commands are functions of the
/// snapshot alone.
#[derive(Clone, Debug)]
pub struct Controller {
    pub law: Law,
    pub gains: Gains,
}

impl Controller {
    /// Robot i's column u_i of the team input for snapshot `s` (member index `i`, position
    /// `q[i]`). O(1) for every law except `krick`, whose aggregates [`KrickSums`] make it O(1)
    /// too once computed.
    pub fn command(&self, s: &Snapshot<'_>, krick: Option<&KrickSums>, i: usize, q_i: Vec3) -> Vec3 {
        let g = &self.gains;
        let f = s.formation();
        // The affine term needs a full-rank C_b; a sub-team that lost it drops the term (the
        // agent logs that once), so `u_g` returns zero there.
        match self.law {
            Law::Decoupled => s.u_gamma(g, i, q_i) + s.u_0(g) + s.u_theta(g, i) + s.u_s(g, i),
            Law::CurrentShape => {
                let rot = match f.dim() {
                    Dim::D2 => s.u_theta_q(g, q_i),
                    Dim::D3 => Vec3::zeros(),
                };
                s.u_gamma(g, i, q_i) + s.u_0(g) + rot + s.u_s_q(g, q_i)
            }
            Law::Similarity => s.u_gamma(g, i, q_i) + s.u_0(g) + s.u_hd(g, i, q_i),
            Law::Dimarogonas => {
                // (q_i − q_0) − (t_i − t_0) with t_i − t_0 = s_d R_d c_b,i.
                -(s.q_b(q_i) - s.h_d * f.c_b(i)) * g.alpha_h + s.u_0(g)
            }
            Law::Krick => {
                let k = krick.expect("krick law needs KrickSums");
                -k.pair_sum(f, s, i, q_i) * g.alpha_h + s.u_0(g)
            }
        }
    }

    /// Whether this law needs [`KrickSums`] in its snapshot.
    pub fn needs_krick_sums(&self) -> bool {
        self.law == Law::Krick
    }

    /// The whole team input U for sample `q` (the simulator's call): O(N).
    pub fn commands(&self, f: &Formation, target: &Target, q: &[Vec3], out: &mut Vec<Vec3>) {
        let s = f.snapshot(q, target);
        let k = self.needs_krick_sums().then(|| KrickSums::new(f, &s, q));
        out.clear();
        out.extend(q.iter().enumerate().map(|(i, qi)| self.command(&s, k.as_ref(), i, *qi)));
    }
}

/// O(N) moments that turn the complete-graph sum of [26] into an O(1) expression per robot.
///
/// With centred q_b, c_b and a_ij = ‖q_i−q_j‖² − s_d²‖c_i−c_j‖²:
/// `Σ_j a_ij (q_i − q_j) = q_i Σ_j a_ij − Σ_j a_ij q_j`, where, since Σ q_b,j = Σ c_b,j = 0,
/// `Σ_j a_ij = N‖q_i‖² + Σ‖q_j‖² − s²(N‖c_i‖² + Σ‖c_j‖²)` and
/// `Σ_j a_ij q_j = −2(Σ q_j q_jᵀ) q_i + Σ‖q_j‖² q_j + 2s² M c_i − s² Σ‖c_j‖² q_j`.
#[derive(Clone, Debug)]
pub struct KrickSums {
    sum_q2: f64,
    sum_c2: f64,
    qq: Mat3,
    q2q: Vec3,
    c2q: Vec3,
}

impl KrickSums {
    pub fn new(f: &Formation, s: &Snapshot<'_>, q: &[Vec3]) -> KrickSums {
        let mut k =
            KrickSums { sum_q2: 0.0, sum_c2: f.c_s(), qq: Mat3::zeros(), q2q: Vec3::zeros(), c2q: Vec3::zeros() };
        for (j, qj) in q.iter().enumerate() {
            let qb = qj - s.q_0;
            let q2 = qb.norm_squared();
            k.sum_q2 += q2;
            k.qq += qb * qb.transpose();
            k.q2q += qb * q2;
            k.c2q += qb * f.c_b(j).norm_squared();
        }
        k
    }

    /// `Σ_j (‖q_i−q_j‖² − d_ij²)(q_i − q_j)` for member i.
    fn pair_sum(&self, f: &Formation, s: &Snapshot<'_>, i: usize, q_i: Vec3) -> Vec3 {
        let n = f.len() as f64;
        let s2 = s.target.scale * s.target.scale;
        let qi = q_i - s.q_0;
        let ci = f.c_b(i);
        let sum_a = n * qi.norm_squared() + self.sum_q2 - s2 * (n * ci.norm_squared() + self.sum_c2);
        let sum_aq = -2.0 * (self.qq * qi) + self.q2q + 2.0 * s2 * (s.m * ci) - s2 * self.c2q;
        qi * sum_a - sum_aq
    }
}

/// The bounds of Prop. 3 on every inter-robot distance under (18):
/// `min(s_h(0), s_d)‖c_i − c_j‖ − e ≤ d_ij ≤ max(s_h(0), s_d)‖c_i − c_j‖ + e`, e = 2√(Nγ(0)).
#[derive(Clone, Copy, Debug)]
pub struct DistanceBounds {
    pub lo_scale: f64,
    pub hi_scale: f64,
    pub e: f64,
}

impl DistanceBounds {
    /// Bounds from the initial snapshot metrics and the target scale.
    pub fn new(n: usize, initial: &Metrics, s_d: f64) -> DistanceBounds {
        DistanceBounds {
            lo_scale: initial.s_h.min(s_d),
            hi_scale: initial.s_h.max(s_d),
            e: 2.0 * (n as f64 * initial.gamma).sqrt(),
        }
    }

    /// The worst violation over all pairs (≤ 0 when every pair is within its bounds). O(N²):
    /// a check for tests and experiments, not for the control loop.
    pub fn worst_violation(&self, shape: &[Vec3], q: &[Vec3]) -> f64 {
        let mut worst = f64::NEG_INFINITY;
        for i in 0..q.len() {
            for j in i + 1..q.len() {
                let dc = (shape[i] - shape[j]).norm();
                let d = (q[i] - q[j]).norm();
                let lo = self.lo_scale * dc - self.e;
                let hi = self.hi_scale * dc + self.e;
                worst = worst.max(lo - d).max(d - hi);
            }
        }
        worst
    }
}

/// Wraps an angle into (−π, π] (Remark 1).
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut w = a.rem_euclid(2.0 * PI);
    if w > PI {
        w -= 2.0 * PI;
    }
    w
}

/// S v: the counterclockwise rotation by π/2 in the plane (z untouched, 0 in 2D).
fn rot90(v: Vec3) -> Vec3 {
    Vec3::new(-v.y, v.x, v.z)
}

fn mean(points: impl Iterator<Item = Vec3>) -> Vec3 {
    let mut sum = Vec3::zeros();
    let mut n = 0usize;
    for p in points {
        sum += p;
        n += 1;
    }
    if n == 0 {
        sum
    } else {
        sum / n as f64
    }
}

/// The optimal 2D similarity from M = Q_b C_bᵀ — eqs. (6)–(7):
/// h_1 = tr(Q_b C_bᵀ)/c_s, h_2 = tr(Q_b (S C_b)ᵀ)/c_s. Returns (H, s_h, R_h).
fn similarity_2d(m: &Mat3, c_s: f64) -> (Mat3, f64, Mat3) {
    let h1 = (m[(0, 0)] + m[(1, 1)]) / c_s;
    // tr(Q_b (S C_b)ᵀ) = Σ_i q_b,i · S c_b,i = Σ_i (q_y c_x − q_x c_y) = M_10 − M_01.
    let h2 = (m[(1, 0)] - m[(0, 1)]) / c_s;
    let s_h = h1.hypot(h2);
    #[rustfmt::skip]
    let h = Mat3::new(
        h1, -h2, 0.0,
        h2,  h1, 0.0,
        0.0, 0.0, 0.0,
    );
    let theta = h2.atan2(h1);
    let (sn, cs) = theta.sin_cos();
    #[rustfmt::skip]
    let r = Mat3::new(
        cs, -sn, 0.0,
        sn,  cs, 0.0,
        0.0, 0.0, 1.0,
    );
    (h, s_h, r)
}

/// The optimal 3D similarity by Kabsch (Sec. V-D): R_h = U diag(1, 1, sign det(U Vᵀ)) Vᵀ from
/// the SVD M = U Σ Vᵀ, then s_h = tr(Q_bᵀ R_h C_b)/c_s = tr(R_h Mᵀ)/c_s. Returns (H, s_h, R_h).
fn similarity_3d(m: &Mat3, c_s: f64) -> (Mat3, f64, Mat3) {
    let svd = m.svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        // nalgebra always returns U and Vᵀ when asked; keep a defined answer anyway.
        _ => (Mat3::identity(), Mat3::identity()),
    };
    // nalgebra does not sort singular values; the det correction flips the axis of the
    // smallest one.
    let mut d = Mat3::identity();
    if (u * v_t).determinant() < 0.0 {
        let k = (0..3).min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b])).unwrap_or(2);
        d[(k, k)] = -1.0;
    }
    let r = u * d * v_t;
    let s_h = (r * m.transpose()).trace() / c_s;
    (r * s_h, s_h, r)
}

/// P = (C_b C_bᵀ)⁻¹ (its 2×2 block in 2D), or `None` when C_b is not of full rank d.
fn inverse_scatter(dim: Dim, c_b: &[Vec3], c_s: f64) -> Option<Mat3> {
    let mut cct = Mat3::zeros();
    for c in c_b {
        cct += c * c.transpose();
    }
    let p = match dim {
        Dim::D2 => {
            let a = cct.fixed_view::<2, 2>(0, 0).into_owned();
            let eig = a.symmetric_eigenvalues();
            if eig.min() / c_s <= RANK_TOL {
                return None;
            }
            let inv = a.try_inverse()?;
            let mut p = Mat3::zeros();
            p.fixed_view_mut::<2, 2>(0, 0).copy_from(&inv);
            p
        }
        Dim::D3 => {
            let eig = cct.symmetric_eigenvalues();
            if eig.min() / c_s <= RANK_TOL {
                return None;
            }
            cct.try_inverse()?
        }
    };
    Some(p)
}
