//! The elastic object the robots carry: Meshless Shape Matching (Müller, Heidelberger, Teschner,
//! Gross, "Meshless deformations based on shape matching", SIGGRAPH 2005 — the paper's [6]).
//!
//! Particles with rest positions x⁰_i and masses m_i are pulled towards goal positions g_i, the
//! rest positions moved by the transformation that best matches the current cloud to the rest
//! cloud. The model is pure: [`ElasticObject::step`] takes the robots' positions and the time
//! step in its signature (rapier's `PhysicsPipeline::step` style) and nothing else changes it.
//!
//! The object is planar (z ≡ 0): the paper's sheet and bar lie in the robots' plane.

use mission::law::Vec3;
use mission::ObjectSpec;
use nalgebra::{Matrix2, Vector2};

type V2 = Vector2<f64>;
type M2 = Matrix2<f64>;

/// The shape-matching parameters of [6], validated by `mission::ObjectSpec`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MsmParams {
    /// α ∈ (0, 1]: the fraction of the way to its goal a free particle is pulled per step.
    pub stiffness: f64,
    /// β ∈ [0, 1]: blend of the linear match A into the rotation R, `T = β A + (1 − β) R`.
    pub beta: f64,
    /// Velocity decay rate in 1/s (v ← e^{−damping·h} v every step).
    pub damping: f64,
}

/// One shape-matching cluster: a set of particles matched as a whole.
#[derive(Clone, Debug)]
struct Cluster {
    members: Vec<usize>,
    /// q_i = x⁰_i − x⁰_cm of each member, in member order.
    q: Vec<V2>,
    /// A_qq = (Σ m_i q_i q_iᵀ)⁻¹, the constant half of the linear match. `None` when the
    /// cluster is (numerically) one-dimensional at rest; it then matches rotations only.
    a_qq: Option<M2>,
}

/// What robot `robot` holds: particle `particle`, which sits at the robot's position.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Grasp {
    pub robot: usize,
    pub particle: usize,
}

/// An elastic object simulated by Meshless Shape Matching.
#[derive(Clone, Debug)]
pub struct ElasticObject {
    rest: Vec<Vec3>,
    mass: Vec<f64>,
    params: MsmParams,
    clusters: Vec<Cluster>,
    /// How many clusters hold each particle: its goal is the mean of its clusters' goals.
    cover: Vec<u32>,
    grasps: Vec<Grasp>,
    /// Whether each particle is held (held particles move with their robot, not by [6]).
    held: Vec<bool>,
    x: Vec<Vec3>,
    v: Vec<Vec3>,
    /// Scratch: accumulated goals.
    goal: Vec<V2>,
    measure: ShapeMeasure,
}

impl ElasticObject {
    /// An object at rest, except that every grasped particle is moved onto its robot (a robot
    /// that starts away from its contact point starts with the object deformed).
    ///
    /// `cluster_radius` 0 gives the single cluster of basic shape matching; a positive radius
    /// gives one cluster per particle of every particle within that rest distance ([6]'s
    /// cluster-based deformation), which lets a long object bend.
    ///
    /// Panics if a grasp names a particle or robot that does not exist (`ObjectSpec`
    /// validation rules that out).
    pub fn new(
        rest: Vec<Vec3>,
        mass: Vec<f64>,
        params: MsmParams,
        cluster_radius: f64,
        grasps: Vec<Grasp>,
        robots: &[Vec3],
    ) -> ElasticObject {
        assert_eq!(rest.len(), mass.len(), "one mass per particle");
        let n = rest.len();
        let clusters: Vec<Cluster> = if cluster_radius > 0.0 {
            (0..n)
                .map(|c| {
                    let members: Vec<usize> =
                        (0..n).filter(|&j| (rest[j] - rest[c]).norm() <= cluster_radius * (1.0 + 1e-9)).collect();
                    Cluster::new(members, &rest, &mass)
                })
                .collect()
        } else {
            vec![Cluster::new((0..n).collect(), &rest, &mass)]
        };
        let mut cover = vec![0u32; n];
        for c in &clusters {
            for &j in &c.members {
                cover[j] += 1;
            }
        }
        let mut held = vec![false; n];
        let mut x = rest.clone();
        for g in &grasps {
            held[g.particle] = true;
            x[g.particle] = robots[g.robot];
        }
        ElasticObject {
            measure: ShapeMeasure::new(&rest),
            v: vec![Vec3::zeros(); n],
            goal: vec![V2::zeros(); n],
            rest,
            mass,
            params,
            clusters,
            cover,
            grasps,
            held,
            x,
        }
    }

    /// The object a mission describes, held by robots at `robots` (their start positions).
    pub fn from_spec(spec: &ObjectSpec, robots: &[Vec3]) -> ElasticObject {
        let rest = spec.rest_positions();
        let m = spec.mass / rest.len() as f64;
        let grasps = spec.grasp.iter().enumerate().map(|(robot, &particle)| Grasp { robot, particle }).collect();
        ElasticObject::new(
            rest.clone(),
            vec![m; rest.len()],
            MsmParams { stiffness: spec.stiffness, beta: spec.beta, damping: spec.damping },
            spec.cluster_radius,
            grasps,
            robots,
        )
    }

    /// Current particle positions x_i.
    pub fn positions(&self) -> &[Vec3] {
        &self.x
    }

    /// Current particle velocities v_i.
    pub fn velocities(&self) -> &[Vec3] {
        &self.v
    }

    /// Rest positions x⁰_i.
    pub fn rest(&self) -> &[Vec3] {
        &self.rest
    }

    pub fn grasps(&self) -> &[Grasp] {
        &self.grasps
    }

    pub fn params(&self) -> MsmParams {
        self.params
    }

    /// Number of shape-matching clusters.
    pub fn cluster_count(&self) -> usize {
        self.clusters.len()
    }

    /// Overwrites the state (tests and scripted experiments).
    pub fn set_state(&mut self, x: &[Vec3], v: &[Vec3]) {
        self.x.copy_from_slice(x);
        self.v.copy_from_slice(v);
    }

    /// Kinetic energy ½ Σ m_i ‖v_i‖² in J.
    pub fn kinetic_energy(&self) -> f64 {
        0.5 * self.v.iter().zip(&self.mass).map(|(v, m)| m * v.norm_squared()).sum::<f64>()
    }

    /// The object's deformation against its rest shape: γ_obj (Sec. VI-B).
    pub fn deformation(&self) -> ObjectDeformation {
        self.measure.deformation(&self.x)
    }

    /// The shape-matching goal g_i of every particle for the current positions ([6], rigid
    /// match blended with the linear one): `g_i = T (x⁰_i − x⁰_cm) + x_cm`, `T = β A + (1 − β) R`, R the
    /// rotation of the polar decomposition of A_pq = Σ m_i p_i q_iᵀ and A = A_pq A_qq scaled to
    /// det A = 1 (volume preservation). With clusters, each particle's goal is the mean of the
    /// goals its clusters give it.
    pub fn goals(&mut self) -> Vec<Vec3> {
        self.compute_goals();
        self.goal.iter().map(|g| Vec3::new(g.x, g.y, 0.0)).collect()
    }

    fn compute_goals(&mut self) {
        for g in &mut self.goal {
            *g = V2::zeros();
        }
        let beta = self.params.beta;
        for c in &self.clusters {
            let mut m_sum = 0.0;
            let mut cm = V2::zeros();
            for &j in &c.members {
                m_sum += self.mass[j];
                cm += xy(self.x[j]) * self.mass[j];
            }
            cm /= m_sum;
            let mut a_pq = M2::zeros();
            for (&j, q) in c.members.iter().zip(&c.q) {
                a_pq += (xy(self.x[j]) - cm) * q.transpose() * self.mass[j];
            }
            let r = polar_rotation_2d(&a_pq);
            let t = match c.a_qq {
                Some(a_qq) if beta > 0.0 => {
                    let a = a_pq * a_qq;
                    let det = a.determinant();
                    // An inverted (det ≤ 0) or collapsed cluster has no volume-preserving linear
                    // match; it falls back to the rigid one, which always pushes it back out.
                    if det > 1e-12 {
                        a / det.sqrt() * beta + r * (1.0 - beta)
                    } else {
                        r
                    }
                }
                _ => r,
            };
            for (&j, q) in c.members.iter().zip(&c.q) {
                self.goal[j] += t * q + cm;
            }
        }
        for (g, &k) in self.goal.iter_mut().zip(&self.cover) {
            *g /= k as f64;
        }
    }

    /// Advances the object by `h` seconds with the robots at `robots` (their positions at the end
    /// of the step) — the integration scheme of [6] with the damping of [`MsmParams`]:
    ///
    /// 1. every grasped particle moves onto its robot (velocity = displacement / h);
    /// 2. goals g_i are computed from that cloud;
    /// 3. every free particle: `v ← e^{−d h} (v + α (g − x)/h)`, `x ← x + h v`.
    ///
    /// For a fixed goal the undamped scheme maps (x − g, h v) by a matrix of determinant 1 and
    /// trace 2 − α, so for 0 < α ≤ 1 it is marginally stable — the unconditional stability [6]
    /// claims for rigid matching. The linear match (β > 0) leaves volume-preserving affine modes
    /// nearly free, and undamped they grow: hence the range `ObjectSpec` accepts, β ≤ 0.5 and
    /// damping ≥ 0.5/s when β > 0 (swept in `tests/object.rs`).
    pub fn step(&mut self, robots: &[Vec3], h: f64) {
        for g in &self.grasps {
            let p = robots[g.robot];
            self.v[g.particle] = (p - self.x[g.particle]) / h;
            self.x[g.particle] = p;
        }
        self.compute_goals();
        let alpha = self.params.stiffness;
        let decay = (-self.params.damping * h).exp();
        for j in 0..self.x.len() {
            if self.held[j] {
                continue;
            }
            let g = Vec3::new(self.goal[j].x, self.goal[j].y, 0.0);
            let v = (self.v[j] + (g - self.x[j]) * (alpha / h)) * decay;
            self.v[j] = v;
            self.x[j] += v * h;
        }
    }
}

impl Cluster {
    fn new(members: Vec<usize>, rest: &[Vec3], mass: &[f64]) -> Cluster {
        let mut m_sum = 0.0;
        let mut cm = V2::zeros();
        for &j in &members {
            m_sum += mass[j];
            cm += xy(rest[j]) * mass[j];
        }
        cm /= m_sum;
        let q: Vec<V2> = members.iter().map(|&j| xy(rest[j]) - cm).collect();
        let mut qq = M2::zeros();
        let mut spread = 0.0;
        for (&j, qi) in members.iter().zip(&q) {
            qq += qi * qi.transpose() * mass[j];
            spread += qi.norm_squared() * mass[j];
        }
        // Same relative rank test as the control law's C_b C_bᵀ (mission::law::RANK_TOL).
        let a_qq = if spread > 0.0 && qq.symmetric_eigenvalues().min() / spread > mission::law::RANK_TOL {
            qq.try_inverse()
        } else {
            None
        };
        Cluster { members, q, a_qq }
    }
}

/// The deformation of the object's particles against their rest shape (Sec. VI-B): the
/// paper's γ (5) computed on particles instead of robots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectDeformation {
    /// γ_obj = ½‖X_b − H X⁰_b‖²_F with the optimal similarity H (6)–(7), in m².
    pub gamma: f64,
    /// γ_obj with the optimal rotation only (s_h fixed to 1), in m²: also sees stretching.
    pub gamma_rot: f64,
}

/// γ (5) of a particle cloud against a fixed rest cloud, with the similarity and with the
/// rotation only.
#[derive(Clone, Debug)]
pub struct ShapeMeasure {
    /// Centroid-free rest positions X⁰_b.
    rest_b: Vec<V2>,
    /// c_s = ‖X⁰_b‖²_F.
    c_s: f64,
}

impl ShapeMeasure {
    pub fn new(rest: &[Vec3]) -> ShapeMeasure {
        let c0 = rest.iter().map(|p| xy(*p)).sum::<V2>() / rest.len() as f64;
        let rest_b: Vec<V2> = rest.iter().map(|p| xy(*p) - c0).collect();
        let c_s = rest_b.iter().map(|c| c.norm_squared()).sum();
        ShapeMeasure { rest_b, c_s }
    }

    /// γ with the optimal similarity H = s_h R_h of (7), and with R_h alone.
    pub fn deformation(&self, x: &[Vec3]) -> ObjectDeformation {
        let x0 = x.iter().map(|p| xy(*p)).sum::<V2>() / x.len() as f64;
        let mut m = M2::zeros();
        for (p, c) in x.iter().zip(&self.rest_b) {
            m += (xy(*p) - x0) * c.transpose();
        }
        // (7): h_1 = tr(M)/c_s, h_2 = (M_10 − M_01)/c_s.
        let h1 = (m[(0, 0)] + m[(1, 1)]) / self.c_s;
        let h2 = (m[(1, 0)] - m[(0, 1)]) / self.c_s;
        let h = M2::new(h1, -h2, h2, h1);
        let s = h1.hypot(h2);
        let r = if s > 0.0 { h / s } else { M2::identity() };
        let mut gamma = 0.0;
        let mut gamma_rot = 0.0;
        for (p, c) in x.iter().zip(&self.rest_b) {
            let pb = xy(*p) - x0;
            gamma += (pb - h * c).norm_squared();
            gamma_rot += (pb - r * c).norm_squared();
        }
        ObjectDeformation { gamma: 0.5 * gamma, gamma_rot: 0.5 * gamma_rot }
    }
}

/// The rotation R of the polar decomposition A = R S in 2D, for any A: the rotation closest to
/// A in the Frobenius norm, angle atan2(a_10 − a_01, a_00 + a_11). (For det A > 0 this is
/// exactly the polar factor of [6]; for a reflected cluster it is still the best rotation,
/// which is what pushes the cluster back out.)
pub fn polar_rotation_2d(a: &M2) -> M2 {
    let (s, c) = (a[(1, 0)] - a[(0, 1)]).atan2(a[(0, 0)] + a[(1, 1)]).sin_cos();
    M2::new(c, -s, s, c)
}

fn xy(p: Vec3) -> V2 {
    V2::new(p.x, p.y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polar_rotation_recovers_the_rotation_of_a_stretched_rotation() {
        let th: f64 = 0.7;
        let rot = M2::new(th.cos(), -th.sin(), th.sin(), th.cos());
        let stretch = M2::new(2.0, 0.3, 0.3, 0.5);
        let r = polar_rotation_2d(&(rot * stretch));
        assert!((r - rot).norm() < 1e-12, "{r}");
    }

    #[test]
    fn measure_ignores_similarities_and_rotation_only_sees_scale() {
        let rest: Vec<Vec3> = (0..6).map(|i| Vec3::new(i as f64, (i * i) as f64 * 0.1, 0.0)).collect();
        let m = ShapeMeasure::new(&rest);
        let (s, c) = 0.4f64.sin_cos();
        let moved: Vec<Vec3> =
            rest.iter().map(|p| Vec3::new(c * p.x - s * p.y + 3.0, s * p.x + c * p.y - 1.0, 0.0)).collect();
        let d = m.deformation(&moved);
        assert!(d.gamma < 1e-20 && d.gamma_rot < 1e-20, "{d:?}");
        let scaled: Vec<Vec3> = moved.iter().map(|p| p * 2.0).collect();
        let d = m.deformation(&scaled);
        assert!(d.gamma < 1e-18);
        // Doubled size: X_b = 2 R X⁰_b, best rotation-only residual ½‖R X⁰_b‖² = c_s / 2.
        assert!((d.gamma_rot - 0.5 * m.c_s).abs() < 1e-9, "{d:?}");
    }
}
