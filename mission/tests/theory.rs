//! Property tests of the paper's theory (Secs. IV–V and the Appendix) over random shapes, starts
//! and gains.
//!
//! Every check is a statement the paper proves, verified against a calculation made here and
//! independently of `mission::law`: complex least squares for the 2D similarity, Horn's
//! quaternion method for the 3D rotation, central finite differences for derivatives, the direct
//! O(N²) pair sum for [26], and the paper's closed forms (exponential decay at rate α).
//!
//! Continuous-time statements (decay rates, Prop. 3) are integrated with RK4 at dt = 0.01 s.
//! Euler's O(dt) drift would blur them: an Euler step of U_θ rotates H C_b by φ = α_θ e_θ dt
//! and also stretches it by 1 + φ²/2, which accumulates into a spurious change of s_h of order
//! α_θ e_θ² dt — comparable to e_s itself late in a run. RK4 keeps such errors near 1e-9, so
//! the tolerances can be tight. Convergence statements run the sampled-data system the
//! simulator runs, Q_{k+1} = Q_k + dt U(Q_k), at the default 100 Hz.

use std::f64::consts::PI;

use mission::law::{wrap_angle, DistanceBounds, KrickSums, Mat3};
use mission::{Controller, Dim, Formation, Gains, Law, Target, Vec3};
use nalgebra::{Matrix4, Quaternion, Rotation3, Unit, UnitQuaternion};
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;

/// Cases per pointwise property: enough to meet awkward shapes, few enough for the whole file
/// to run in seconds in a debug build.
const CASES: u32 = 64;
/// Cases per property that integrates trajectories (hundreds to thousands of ticks each).
const SIM_CASES: u32 = 24;
/// Central-difference step relative to the perturbation's size: the truncation error (~ε²) and
/// the rounding error (~1e-16/ε) are both 1e-10 or less here, far below the 1e-6 tolerances.
const FD_EPS: f64 = 1e-5;
/// Relative tolerance of first-order statements checked by finite differences.
const FD_TOL: f64 = 1e-6;

// ---------------------------------------------------------------------------------------------
// Plain geometry on columns, written out here so the checks do not reuse the code under test.

fn mean(p: &[Vec3]) -> Vec3 {
    p.iter().fold(Vec3::zeros(), |a, x| a + x) / p.len() as f64
}

fn centred(p: &[Vec3]) -> Vec<Vec3> {
    let m = mean(p);
    p.iter().map(|x| x - m).collect()
}

/// tr(Aᵀ B) for two d×N matrices given by columns.
fn inner(a: &[Vec3], b: &[Vec3]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x.dot(y)).sum()
}

/// ‖A‖_F.
fn norm(a: &[Vec3]) -> f64 {
    inner(a, a).sqrt()
}

/// Q + e U.
fn step(q: &[Vec3], e: f64, u: &[Vec3]) -> Vec<Vec3> {
    q.iter().zip(u).map(|(x, v)| x + v * e).collect()
}

/// Columns of M A.
fn apply(m: &Mat3, a: &[Vec3]) -> Vec<Vec3> {
    a.iter().map(|x| m * x).collect()
}

/// s R C + t, column by column.
fn similar(c: &[Vec3], s: f64, r: &Mat3, t: Vec3) -> Vec<Vec3> {
    c.iter().map(|x| r * x * s + t).collect()
}

/// The counterclockwise rotation by θ in the plane (about z).
fn rot_z(theta: f64) -> Mat3 {
    Rotation3::from_axis_angle(&Vec3::z_axis(), theta).into_inner()
}

/// S v, the counterclockwise quarter turn of the paper's Sec. III-A.
fn quarter_turn(v: &Vec3) -> Vec3 {
    Vec3::new(-v.y, v.x, 0.0)
}

/// γ(H) = ½‖Q_b − H C_b‖²_F for a given H: eq. (5) without the minimisation over H.
fn deformation_for(q: &[Vec3], c: &[Vec3], h: &Mat3) -> f64 {
    let (qb, cb) = (centred(q), centred(c));
    0.5 * qb.iter().zip(&cb).map(|(x, y)| (x - h * y).norm_squared()).sum::<f64>()
}

/// c_s = ‖C_b‖²_F.
fn c_s(c: &[Vec3]) -> f64 {
    norm(&centred(c)).powi(2)
}

/// The optimal 2D similarity by complex least squares, (re h, im h): with points as complex
/// numbers, Σ|q_b − h c_b|² is minimised by h = Σ c̄_b q_b / Σ|c_b|².
fn similarity_2d_complex(q: &[Vec3], c: &[Vec3]) -> (f64, f64) {
    let (qb, cb) = (centred(q), centred(c));
    let (mut re, mut im, mut cs) = (0.0, 0.0, 0.0);
    for (q, c) in qb.iter().zip(&cb) {
        // c̄ q = (c_x − i c_y)(q_x + i q_y).
        re += c.x * q.x + c.y * q.y;
        im += c.x * q.y - c.y * q.x;
        cs += c.x * c.x + c.y * c.y;
    }
    (re / cs, im / cs)
}

/// The complex number h as the matrix of multiplication by h in the plane, eq. (6).
fn similarity_matrix(h: (f64, f64)) -> Mat3 {
    #[rustfmt::skip]
    let m = Mat3::new(
        h.0, -h.1, 0.0,
        h.1,  h.0, 0.0,
        0.0,  0.0, 0.0,
    );
    m
}

/// The team variables of Sec. V for a 2D sample, computed independently of the crate.
#[derive(Clone, Copy, Debug)]
struct Vars {
    gamma: f64,
    q_0: Vec3,
    theta: f64,
    s: f64,
}

fn vars_2d(q: &[Vec3], c: &[Vec3]) -> Vars {
    let h = similarity_2d_complex(q, c);
    Vars { gamma: deformation_for(q, c, &similarity_matrix(h)), q_0: mean(q), theta: h.1.atan2(h.0), s: h.0.hypot(h.1) }
}

/// The optimal rotation by Horn's quaternion method (J. Opt. Soc. Am. A 4(4), 1987), an
/// alternative to Kabsch that cannot produce a reflection: the rotation R maximising
/// Σ q_b·R c_b is the unit quaternion of the largest eigenvalue λ of a symmetric 4×4 matrix
/// built from S = Σ c_b q_bᵀ, and λ is that maximum. Returns (R, λ, gap to the next eigenvalue).
fn horn(q: &[Vec3], c: &[Vec3]) -> (Mat3, f64, f64) {
    let (qb, cb) = (centred(q), centred(c));
    let mut s = Mat3::zeros();
    for (q, c) in qb.iter().zip(&cb) {
        s += c * q.transpose();
    }
    let (sxx, sxy, sxz) = (s[(0, 0)], s[(0, 1)], s[(0, 2)]);
    let (syx, syy, syz) = (s[(1, 0)], s[(1, 1)], s[(1, 2)]);
    let (szx, szy, szz) = (s[(2, 0)], s[(2, 1)], s[(2, 2)]);
    #[rustfmt::skip]
    let n = Matrix4::new(
        sxx + syy + szz, syz - szy,        szx - sxz,        sxy - syx,
        syz - szy,       sxx - syy - szz,  sxy + syx,        szx + sxz,
        szx - sxz,       sxy + syx,       -sxx + syy - szz,  syz + szy,
        sxy - syx,       szx + sxz,        syz + szy,       -sxx - syy + szz,
    );
    let eig = n.symmetric_eigen();
    let k = eig.eigenvalues.imax();
    let v = eig.eigenvectors.column(k);
    let quat = UnitQuaternion::from_quaternion(Quaternion::new(v[0], v[1], v[2], v[3]));
    let lambda = eig.eigenvalues[k];
    let next = (0..4).filter(|&j| j != k).map(|j| eig.eigenvalues[j]).fold(f64::MIN, f64::max);
    (quat.to_rotation_matrix().into_inner(), lambda, lambda - next)
}

/// The optimal 3D similarity from Horn's rotation: s = max_R tr(Q_bᵀ R C_b) / c_s.
struct Fit3 {
    h: Mat3,
    s: f64,
    r: Mat3,
    gamma: f64,
    /// Eigenvalue gap of Horn's matrix: R is unique and well conditioned when it is large.
    gap: f64,
}

fn fit_3d(q: &[Vec3], c: &[Vec3]) -> Fit3 {
    let (r, lambda, gap) = horn(q, c);
    let s = lambda / c_s(c);
    let h = r * s;
    Fit3 { h, s, r, gamma: deformation_for(q, c, &h), gap }
}

/// H by the independent method of each dimension.
fn optimal_similarity(dim: Dim, q: &[Vec3], c: &[Vec3]) -> Mat3 {
    match dim {
        Dim::D2 => similarity_matrix(similarity_2d_complex(q, c)),
        Dim::D3 => fit_3d(q, c).h,
    }
}

/// γ by the independent method of each dimension.
fn optimal_deformation(dim: Dim, q: &[Vec3], c: &[Vec3]) -> f64 {
    deformation_for(q, c, &optimal_similarity(dim, q, c))
}

/// The least-squares affine map G (10), from its normal equations G (C_b C_bᵀ) = Q_b C_bᵀ.
fn affine_fit(dim: Dim, q: &[Vec3], c: &[Vec3]) -> Mat3 {
    let (qb, cb) = (centred(q), centred(c));
    let (mut m, mut a) = (Mat3::zeros(), Mat3::zeros());
    for (q, c) in qb.iter().zip(&cb) {
        m += q * c.transpose();
        a += c * c.transpose();
    }
    if dim == Dim::D2 {
        // Solve in the plane only: the z row and column of C_b C_bᵀ are zero.
        a[(2, 2)] = 1.0;
    }
    m * a.try_inverse().expect("full-rank shape")
}

/// The smallest eigenvalue of C_b C_bᵀ over c_s (0 for a collinear 2D or coplanar 3D shape).
fn spread(dim: Dim, c: &[Vec3]) -> f64 {
    let mut a = Mat3::zeros();
    for x in centred(c) {
        a += x * x.transpose();
    }
    let trace = a.trace();
    let eig = a.symmetric_eigenvalues();
    let smallest = match dim {
        Dim::D2 => a.fixed_view::<2, 2>(0, 0).into_owned().symmetric_eigenvalues().min(),
        Dim::D3 => eig.min(),
    };
    smallest / trace
}

// ---------------------------------------------------------------------------------------------
// Strategies.

fn points(dim: Dim, n: std::ops::RangeInclusive<usize>) -> impl Strategy<Value = Vec<Vec3>> {
    prop::collection::vec((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64), n).prop_map(move |v| {
        v.into_iter().map(|(x, y, z)| Vec3::new(x, y, if dim == Dim::D3 { z } else { 0.0 })).collect()
    })
}

/// A random shape of 3 (2D) or 4 (3D) to 12 robots whose scatter C_b C_bᵀ has its smallest
/// eigenvalue above 5 % of c_s: not near-collinear in 2D, not near-coplanar in 3D. 5 % keeps
/// θ_h and the affine fit well conditioned while rejecting few draws.
fn shape(dim: Dim) -> impl Strategy<Value = Vec<Vec3>> {
    let min_n = if dim == Dim::D2 { 3 } else { 4 };
    points(dim, min_n..=12).prop_filter("near-degenerate shape", move |c| spread(dim, c) > 0.05)
}

/// Twelve perturbation vectors in the unit box (z = 0 in 2D); a case uses the first N.
fn noise(dim: Dim) -> impl Strategy<Value = Vec<Vec3>> {
    points(dim, 12..=12)
}

/// A rotation: about z in 2D, about a random axis in 3D, by an angle in (−π, π).
fn rotation(dim: Dim) -> impl Strategy<Value = Mat3> {
    ((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64), -PI..PI)
        .prop_filter("axis too short", |((x, y, z), _)| x * x + y * y + z * z > 0.01)
        .prop_map(move |((x, y, z), angle)| match dim {
            Dim::D2 => rot_z(angle),
            Dim::D3 => Rotation3::from_axis_angle(&Unit::new_normalize(Vec3::new(x, y, z)), angle).into_inner(),
        })
}

fn vector(dim: Dim, r: f64) -> impl Strategy<Value = Vec3> {
    (-r..r, -r..r, -r..r).prop_map(move |(x, y, z)| Vec3::new(x, y, if dim == Dim::D3 { z } else { 0.0 }))
}

/// A target with centroid in a 6 m box, any angle, scale 0.5–2.
fn target(dim: Dim) -> impl Strategy<Value = Target> {
    (vector(dim, 3.0), -PI..PI, vector(Dim::D3, 1.0), 0.5..2.0f64)
        .prop_filter("axis too short", |(_, _, a, _)| a.norm() > 0.1)
        .prop_map(move |(centroid, theta, axis, scale)| match dim {
            Dim::D2 => Target::new(centroid, theta, Vec3::z(), scale),
            Dim::D3 => Target::new(centroid, theta, axis, scale),
        })
}

/// Gains α_H, α_0, α_θ, α_s, α_Hd in [lo, hi) 1/s, and α_G in [0, g_hi) (0 when g_hi is 0).
fn gains(lo: f64, hi: f64, g_hi: f64) -> impl Strategy<Value = Gains> {
    let g = if g_hi > 0.0 { (0.0..g_hi).boxed() } else { Just(0.0).boxed() };
    (lo..hi, g, lo..hi, lo..hi, lo..hi, lo..hi).prop_map(|(h, g, z, t, s, d)| Gains {
        alpha_h: h,
        alpha_g: g,
        alpha_0: z,
        alpha_theta: t,
        alpha_s: s,
        alpha_hd: d,
    })
}

/// Q = s R C + t + a δ: a configuration near the shape, a deformation of relative size a.
fn perturbed(c: &[Vec3], s: f64, r: &Mat3, t: Vec3, a: f64, delta: &[Vec3]) -> Vec<Vec3> {
    let mut q = similar(c, s, r, t);
    for (x, d) in q.iter_mut().zip(delta) {
        *x += d * (a * s);
    }
    q
}

// ---------------------------------------------------------------------------------------------
// Integration of Q̇ = U(Q).

fn field(ctrl: &Controller, f: &Formation, t: &Target, q: &[Vec3]) -> Vec<Vec3> {
    let mut u = Vec::with_capacity(q.len());
    ctrl.commands(f, t, q, &mut u);
    u
}

/// One classical Runge–Kutta step of Q̇ = U(Q).
fn rk4(ctrl: &Controller, f: &Formation, t: &Target, q: &[Vec3], dt: f64) -> Vec<Vec3> {
    let k1 = field(ctrl, f, t, q);
    let k2 = field(ctrl, f, t, &step(q, dt / 2.0, &k1));
    let k3 = field(ctrl, f, t, &step(q, dt / 2.0, &k2));
    let k4 = field(ctrl, f, t, &step(q, dt, &k3));
    q.iter().enumerate().map(|(i, x)| x + (k1[i] + k2[i] * 2.0 + k3[i] * 2.0 + k4[i]) * (dt / 6.0)).collect()
}

/// One tick of the sampled-data system: Q_{k+1} = Q_k + dt U(Q_k).
fn euler(ctrl: &Controller, f: &Formation, t: &Target, q: &[Vec3], dt: f64) -> Vec<Vec3> {
    step(q, dt, &field(ctrl, f, t, q))
}

/// Runs the sampled-data system from `q` at 100 Hz for at most `max_s` seconds, stopping at the
/// first whole second at which `reached` holds. Returns the last sample.
fn run_sampled(
    ctrl: &Controller,
    f: &Formation,
    t: &Target,
    mut q: Vec<Vec3>,
    max_s: usize,
    reached: impl Fn(&[Vec3]) -> bool,
) -> Vec<Vec3> {
    for _ in 0..max_s {
        for _ in 0..100 {
            q = euler(ctrl, f, t, &q, 0.01);
        }
        if reached(&q) {
            break;
        }
    }
    q
}

/// The least-squares slope of ln y over t: the exponential rate of a decaying sequence.
fn log_slope(samples: &[(f64, f64)]) -> f64 {
    let pts: Vec<(f64, f64)> = samples.iter().map(|&(t, y)| (t, y.ln())).collect();
    let n = pts.len() as f64;
    let (mt, my) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let cov: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - my)).sum();
    let var: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    cov / var
}

/// The largest distance of any robot from its place in Q_T.
fn distance_to_target(f: &Formation, t: &Target, q: &[Vec3]) -> f64 {
    q.iter().enumerate().map(|(i, x)| (x - f.target_position(t, i)).norm()).fold(0.0, f64::max)
}

fn columns(n: usize, mut u: impl FnMut(usize) -> Vec3) -> Vec<Vec3> {
    (0..n).map(&mut u).collect()
}

// ---------------------------------------------------------------------------------------------
// Lemma 1 and the optimality of H.

/// Lemma 1: γ = 0 iff Q_b = s R C_b. The "if" on exact similarities; the "only if" through the
/// exact value of γ for a similarity plus a deformation δ orthogonal to every similarity of C_b.
fn lemma_1(dim: Dim, c: &[Vec3], s: f64, r: &Mat3, t: Vec3, delta: &[Vec3]) -> Result<(), TestCaseError> {
    let f = Formation::new(dim, c).expect("valid shape");
    let target = Target::new(Vec3::zeros(), 0.0, Vec3::z(), 1.0);
    let q = similar(c, s, r, t);
    let snap = f.snapshot(&q, &target);
    let scale2 = s * s * c_s(c);
    prop_assert!(snap.gamma(&q) <= 1e-12 * scale2, "γ = {} for an exact similarity", snap.gamma(&q));
    // In 2D, H is the 2×2 similarity (6): its z row and column are zero.
    let mut s_r = r * s;
    if dim == Dim::D2 {
        s_r[(2, 2)] = 0.0;
    }
    prop_assert!((snap.h - s_r).norm() <= 1e-9 * s, "H = {} is not s R = {s_r}", snap.h);

    // γ > 0 away from the similarities. In 2D they form the plane spanned by C_b and S C_b, so
    // removing from δ its centroid and its components along C_b and S C_b leaves a δ⊥ with
    // γ(Q + δ⊥) = ½‖δ⊥‖² exactly. In 3D they are not a linear space: compare with Horn.
    let cb = centred(c);
    let mut d = centred(&delta[..c.len()]);
    if dim == Dim::D2 {
        let scb: Vec<Vec3> = cb.iter().map(quarter_turn).collect();
        let (a, b) = (inner(&d, &cb) / c_s(c), inner(&d, &scb) / c_s(c));
        for ((x, y), z) in d.iter_mut().zip(&cb).zip(&scb) {
            *x -= y * a + z * b;
        }
    }
    let q2 = step(&q, s, &d);
    let gamma = f.snapshot(&q2, &target).gamma(&q2);
    let expected = match dim {
        Dim::D2 => 0.5 * (s * norm(&d)).powi(2),
        Dim::D3 => fit_3d(&q2, c).gamma,
    };
    prop_assume!(norm(&d) > 1e-3 * norm(&cb));
    prop_assert!(gamma > 0.0);
    prop_assert!((gamma - expected).abs() <= 1e-9 * (scale2 + expected), "γ = {gamma}, independent value {expected}");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn lemma_1_2d(c in shape(Dim::D2), s in 0.1..10.0f64, r in rotation(Dim::D2),
                  t in vector(Dim::D2, 100.0), d in noise(Dim::D2)) {
        lemma_1(Dim::D2, &c, s, &r, t, &d)?;
    }

    #[test]
    fn lemma_1_3d(c in shape(Dim::D3), s in 0.1..10.0f64, r in rotation(Dim::D3),
                  t in vector(Dim::D3, 100.0), d in noise(Dim::D3)) {
        lemma_1(Dim::D3, &c, s, &r, t, &d)?;
    }

    /// H of (6)–(7) is the least-squares similarity: it equals the complex least-squares
    /// solution, and since γ is quadratic in (h_1, h_2) with Hessian c_s I, moving H by any
    /// similarity Δ raises γ by exactly ½ c_s ‖Δ‖² (so nothing beats H).
    #[test]
    fn h_is_the_optimal_similarity_2d(c in shape(Dim::D2), q in points(Dim::D2, 12..=12),
                                      dh in (-1.0..1.0f64, -1.0..1.0f64)) {
        let q = &q[..c.len()];
        let f = Formation::new(Dim::D2, &c).expect("valid shape");
        let snap = f.snapshot(q, &Target::new(Vec3::zeros(), 0.0, Vec3::z(), 1.0));
        let (h1, h2) = similarity_2d_complex(q, &c);
        let size = norm(&centred(q)) / c_s(&c).sqrt();
        prop_assert!((snap.h[(0, 0)] - h1).abs() <= 1e-12 * size && (snap.h[(1, 0)] - h2).abs() <= 1e-12 * size);
        prop_assert!((snap.s_h - h1.hypot(h2)).abs() <= 1e-12 * size);
        prop_assert!(snap.theta_h == h2.atan2(h1) || (snap.theta_h - h2.atan2(h1)).abs() <= 1e-12);

        let gamma = snap.gamma(q);
        let moved = deformation_for(q, &c, &(snap.h + similarity_matrix(dh)));
        let rise = 0.5 * c_s(&c) * (dh.0 * dh.0 + dh.1 * dh.1);
        prop_assert!((moved - gamma - rise).abs() <= 1e-9 * (moved + gamma), "γ(H+Δ) − γ(H) = {}, expected {rise}", moved - gamma);
    }

    /// Kabsch (Sec. V-D) gives the optimal similarity: the same γ and s_h as Horn's independent
    /// method, the same rotation when it is unique, and no nearby rotation or scale does better.
    #[test]
    fn h_is_the_optimal_similarity_3d(c in shape(Dim::D3), q in points(Dim::D3, 12..=12),
                                      w in vector(Dim::D3, 0.3), ds in -0.3..0.3f64) {
        let q = &q[..c.len()];
        let f = Formation::new(Dim::D3, &c).expect("valid shape");
        let snap = f.snapshot(q, &Target::new(Vec3::zeros(), 0.0, Vec3::z(), 1.0));
        let horn = fit_3d(q, &c);
        let size2 = norm(&centred(q)).powi(2);
        let gamma = snap.gamma(q);
        prop_assert!((gamma - horn.gamma).abs() <= 1e-9 * size2, "Kabsch γ {gamma}, Horn γ {}", horn.gamma);
        prop_assert!((snap.s_h - horn.s).abs() <= 1e-9 * size2.sqrt() / c_s(&c).sqrt());
        if horn.gap > 1e-2 * horn.s * c_s(&c) {
            prop_assert!((snap.r_h - horn.r).norm() <= 1e-6, "Kabsch R {}, Horn R {}", snap.r_h, horn.r);
        }
        for scale in [1.0, 1.0 + ds] {
            for omega in [w, w * 1e-3, Vec3::zeros()] {
                let turn = Rotation3::new(omega).into_inner();
                let other = deformation_for(q, &c, &(turn * snap.r_h * (snap.s_h * scale)));
                prop_assert!(other >= gamma - 1e-12 * size2, "a perturbed similarity lowers γ: {other} < {gamma}");
            }
        }
    }

    /// Kabsch's sign correction: a mirrored configuration still yields a proper rotation
    /// (RᵀR = I, det R = +1), and the best one (Horn's γ).
    #[test]
    fn kabsch_returns_a_proper_rotation_for_mirrored_input(
        c in shape(Dim::D3), s in 0.2..5.0f64, r in rotation(Dim::D3), n in vector(Dim::D3, 1.0),
        t in vector(Dim::D3, 10.0), a in 0.0..0.2f64, d in noise(Dim::D3),
    ) {
        prop_assume!(n.norm() > 0.1);
        let n = n.normalize();
        let mirror = Mat3::identity() - n * n.transpose() * 2.0;
        let q = perturbed(&c, s, &(mirror * r), t, a, &d);
        let f = Formation::new(Dim::D3, &c).expect("valid shape");
        let snap = f.snapshot(&q, &Target::new(Vec3::zeros(), 0.0, Vec3::z(), 1.0));
        prop_assert!((snap.r_h.transpose() * snap.r_h - Mat3::identity()).norm() <= 1e-12);
        prop_assert!((snap.r_h.determinant() - 1.0).abs() <= 1e-12, "det R_h = {}", snap.r_h.determinant());
        let horn = fit_3d(&q, &c);
        prop_assert!((snap.gamma(&q) - horn.gamma).abs() <= 1e-9 * s * s * c_s(&c));
    }
}

// ---------------------------------------------------------------------------------------------
// Prop. 1 and Lemma 2: the shape controller.

/// Prop. 1: H (so s_h, R_h) and q_0 do not change under U_γ, checked by central differences of
/// the independently computed H along U_γ and, in 2D, by the analytic rates (30)–(31). Eq. (32):
/// γ̇ = −2α_H γ − α_G ‖U_G‖² along U_γ.
fn prop_1(dim: Dim, c: &[Vec3], q: &[Vec3], g: &Gains) -> Result<(), TestCaseError> {
    let f = Formation::new(dim, c).expect("valid shape");
    let target = Target::new(Vec3::zeros(), 0.0, Vec3::z(), 1.0);
    let snap = f.snapshot(q, &target);
    let n = q.len();
    let u = columns(n, |i| snap.u_gamma(g, i, q[i]));
    let size = norm(&u);
    prop_assume!(size > 1e-6);
    let eps = FD_EPS * norm(&centred(q)) / size;
    let (plus, minus) = (step(q, eps, &u), step(q, -eps, &u));

    let dh = (optimal_similarity(dim, &plus, c) - optimal_similarity(dim, &minus, c)) / (2.0 * eps);
    let h_scale = size / c_s(c).sqrt();
    prop_assert!(dh.norm() <= FD_TOL * h_scale, "dH/dt = {dh} along U_γ (scale {h_scale})");
    prop_assert!(mean(&u).norm() <= 1e-12 * size, "dq_0/dt = {} along U_γ", mean(&u));
    if dim == Dim::D2 {
        // (30)–(31): ḣ_1 = tr(U K_b C_bᵀ)/c_s, ḣ_2 = tr(U K_b (S C_b)ᵀ)/c_s.
        let cb = centred(c);
        let scb: Vec<Vec3> = cb.iter().map(quarter_turn).collect();
        let (h1_dot, h2_dot) = (inner(&centred(&u), &cb) / c_s(c), inner(&centred(&u), &scb) / c_s(c));
        prop_assert!(h1_dot.abs() <= 1e-12 * h_scale && h2_dot.abs() <= 1e-12 * h_scale, "ḣ = ({h1_dot}, {h2_dot})");
    }

    // (32), with U_G from the independent affine fit.
    let gamma = optimal_deformation(dim, q, c);
    let gamma_dot = (optimal_deformation(dim, &plus, c) - optimal_deformation(dim, &minus, c)) / (2.0 * eps);
    let u_g = if g.alpha_g > 0.0 {
        let gm = affine_fit(dim, q, c);
        let (qb, cb) = (centred(q), centred(c));
        norm(&columns(n, |i| gm * cb[i] - qb[i])).powi(2)
    } else {
        0.0
    };
    let predicted = -2.0 * g.alpha_h * gamma - g.alpha_g * u_g;
    prop_assert!(
        (gamma_dot - predicted).abs() <= FD_TOL * (2.0 * gamma).sqrt() * size + 1e-12,
        "γ̇ = {gamma_dot}, (32) gives {predicted}"
    );
    Ok(())
}

/// Lemma 2 and its consequence in Theorem 1: tr(U_Hᵀ U_G) = ‖U_G‖² ≥ 0, so the rate of γ
/// along U_G, tr((Q_b − H C_b)ᵀ U_G), is −‖U_G‖² ≤ 0. Also (13) for a random similarity H_w,
/// and G = Q_b C_b⁺ against its normal equations.
fn lemma_2(dim: Dim, c: &[Vec3], q: &[Vec3], hw: &Mat3) -> Result<(), TestCaseError> {
    let f = Formation::new(dim, c).expect("valid shape");
    let snap = f.snapshot(q, &Target::new(Vec3::zeros(), 0.0, Vec3::z(), 1.0));
    let n = q.len();
    let u_h = columns(n, |i| snap.u_h(i, q[i]));
    let u_g = columns(n, |i| snap.u_g(i, q[i]));
    let g_norm2 = norm(&u_g).powi(2);
    // Rounding in U_G is about 1e-16 ‖Q_b‖ per entry, whatever its size.
    let rounding = 1e-13 * norm(&centred(q)) * norm(&u_h);
    prop_assert!(
        (inner(&u_h, &u_g) - g_norm2).abs() <= 1e-9 * norm(&u_h) * norm(&u_g) + rounding,
        "tr(U_Hᵀ U_G) = {}, ‖U_G‖² = {g_norm2}",
        inner(&u_h, &u_g)
    );
    // With d + 1 robots (a triangle, a tetrahedron) every configuration is an affine image of
    // the shape and U_G ≡ 0: nothing to differentiate.
    if norm(&u_g) > 1e-9 * norm(&centred(q)) {
        let eps = FD_EPS * norm(&centred(q)) / norm(&u_g);
        let rate = (optimal_deformation(dim, &step(q, eps, &u_g), c)
            - optimal_deformation(dim, &step(q, -eps, &u_g), c))
            / (2.0 * eps);
        let slack = FD_TOL * norm(&u_h) * norm(&u_g);
        prop_assert!(rate <= slack, "U_G increases γ at rate {rate}");
        prop_assert!((rate + g_norm2).abs() <= slack, "γ̇ along U_G = {rate}, expected −‖U_G‖² = {}", -g_norm2);
    }

    // G from the crate against the normal equations of (10).
    let g = snap.g().expect("full-rank shape");
    let g_ref = affine_fit(dim, q, c);
    prop_assert!((g - g_ref).norm() <= 1e-9 * g_ref.norm().max(1e-12), "G = {g}, normal equations give {g_ref}");

    // (13): ‖A − H_w B‖² = ‖A − G B‖² + ‖G B − H_w B‖² with A = Q_b, B = C_b.
    let (qb, cb) = (centred(q), centred(c));
    let lhs = norm(&step(&qb, -1.0, &apply(hw, &cb))).powi(2);
    let gb = apply(&g, &cb);
    let rhs = norm(&step(&qb, -1.0, &gb)).powi(2) + norm(&step(&gb, -1.0, &apply(hw, &cb))).powi(2);
    prop_assert!((lhs - rhs).abs() <= 1e-9 * lhs.max(rhs), "(13): {lhs} ≠ {rhs}");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn prop_1_2d(c in shape(Dim::D2), s in 0.3..3.0f64, r in rotation(Dim::D2), a in 0.05..1.0f64,
                 d in noise(Dim::D2), g in gains(0.2, 2.0, 5.0)) {
        let q = perturbed(&c, s, &r, Vec3::new(1.0, -2.0, 0.0), a, &d);
        prop_1(Dim::D2, &c, &q, &g)?;
    }

    #[test]
    fn prop_1_3d(c in shape(Dim::D3), s in 0.3..3.0f64, r in rotation(Dim::D3), a in 0.05..1.0f64,
                 d in noise(Dim::D3), g in gains(0.2, 2.0, 5.0)) {
        let q = perturbed(&c, s, &r, Vec3::new(1.0, -2.0, 0.5), a, &d);
        prop_1(Dim::D3, &c, &q, &g)?;
    }

    #[test]
    fn lemma_2_2d(c in shape(Dim::D2), q in points(Dim::D2, 12..=12), sw in 0.0..3.0f64, rw in rotation(Dim::D2)) {
        lemma_2(Dim::D2, &c, &q[..c.len()], &(rw * sw))?;
    }

    #[test]
    fn lemma_2_3d(c in shape(Dim::D3), q in points(Dim::D3, 12..=12), sw in 0.0..3.0f64, rw in rotation(Dim::D3)) {
        lemma_2(Dim::D3, &c, &q[..c.len()], &(rw * sw))?;
    }
}

// ---------------------------------------------------------------------------------------------
// Prop. 2: the full controller's terms are decoupled.

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    /// Prop. 2: U_0, U_θ and U_s each change only the variable they control (q_0, θ_h, s_h) —
    /// at the rates −α_0 e_0, −α_θ e_θ, −α_s e_s — and leave the other three of γ, q_0, θ_h,
    /// s_h unchanged to first order. Derivatives by central differences of the independently
    /// computed variables; each "unchanged" is judged against the largest rate a perturbation of
    /// that size could cause (‖∇‖ ‖U‖), so the tolerance is relative and dimensionless.
    #[test]
    fn prop_2_u0_u_theta_u_s_are_decoupled(
        c in shape(Dim::D2), s in 0.3..3.0f64, r in rotation(Dim::D2), a in 0.05..1.0f64,
        d in noise(Dim::D2), t0 in vector(Dim::D2, 3.0), target in target(Dim::D2),
        g in gains(0.2, 2.0, 2.0),
    ) {
        let q = perturbed(&c, s, &r, t0, a, &d);
        let f = Formation::new(Dim::D2, &c).expect("valid shape");
        let snap = f.snapshot(&q, &target);
        let n = q.len();
        let v = vars_2d(&q, &c);
        prop_assume!(v.s > 0.05 * s);
        let e_0 = v.q_0 - target.centroid;
        let e_theta = wrap_angle(v.theta - target.theta);
        let e_s = v.s - target.scale;
        let cs = c_s(&c);

        let terms = [
            ("U_0", columns(n, |_| snap.u_0(&g))),
            ("U_θ", columns(n, |i| snap.u_theta(&g, i))),
            ("U_s", columns(n, |i| snap.u_s(&g, i))),
        ];
        for (name, u) in &terms {
            let size = norm(u);
            if size < 1e-9 {
                continue;
            }
            let eps = FD_EPS * norm(&centred(&q)) / size;
            let (p, m) = (vars_2d(&step(&q, eps, u), &c), vars_2d(&step(&q, -eps, u), &c));
            let rate = |x: f64, y: f64| (x - y) / (2.0 * eps);
            let d_gamma = rate(p.gamma, m.gamma);
            let d_q0 = (p.q_0 - m.q_0) / (2.0 * eps);
            let d_theta = wrap_angle(p.theta - m.theta) / (2.0 * eps);
            let d_s = rate(p.s, m.s);
            // The largest rates a perturbation of norm ‖U‖ can cause in each variable.
            let (max_gamma, max_q0) = ((2.0 * v.gamma).sqrt() * size, size / (n as f64).sqrt());
            let (max_theta, max_s) = (size / (v.s * cs.sqrt()), size / cs.sqrt());
            prop_assert!(d_gamma.abs() <= FD_TOL * max_gamma + 1e-12, "{name} changes γ at {d_gamma}");
            let (want_q0, want_theta, want_s) = match *name {
                "U_0" => (-e_0 * g.alpha_0, 0.0, 0.0),
                "U_θ" => (Vec3::zeros(), -g.alpha_theta * e_theta, 0.0),
                _ => (Vec3::zeros(), 0.0, -g.alpha_s * e_s),
            };
            prop_assert!((d_q0 - want_q0).norm() <= FD_TOL * max_q0, "{name}: q̇_0 = {d_q0}, expected {want_q0}");
            prop_assert!((d_theta - want_theta).abs() <= FD_TOL * max_theta, "{name}: θ̇_h = {d_theta}, expected {want_theta}");
            prop_assert!((d_s - want_s).abs() <= FD_TOL * max_s, "{name}: ṡ_h = {d_s}, expected {want_s}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Theorem 1 and Prop. 3: trajectories of the decoupled controller (18).

/// A start for the decoupled law whose errors are all clearly non-zero, so each decay is
/// measurable: ‖e_0‖, |e_s| ≥ 0.1, 0.1 ≤ |e_θ| ≤ 3 (away from the ±π cut of Remark 1).
/// s_h(0) ≥ 0.25 bounds the relative growth rate α_s |e_s| / s_h of a small team (≤ 14/s for
/// s_d ≤ 2), which RK4 at dt = 0.01 s then follows to ~1e-6; a tinier s_h makes the ODE stiff
/// for the integrator, not for the theory.
fn decoupled_start_ok(v: &Vars, target: &Target) -> bool {
    let e_theta = wrap_angle(v.theta - target.theta).abs();
    v.s >= 0.25
        && (v.q_0 - target.centroid).norm() >= 0.1
        && (v.s - target.scale).abs() >= 0.1
        && (0.1..=3.0).contains(&e_theta)
        && v.gamma > 1e-6
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(SIM_CASES))]

    /// Theorem 1: under U_f (18) with α_G = 0, e_0, e_θ and e_s decay exponentially at rates
    /// α_0, α_θ, α_s, and γ like e^{−2α_H t} (from (32)). The log-slopes fitted over 2 s must
    /// match the gains within 2 %.
    #[test]
    fn theorem_1_errors_decay_at_their_gains(
        c in shape(Dim::D2), s in 0.3..3.0f64, r in rotation(Dim::D2), a in 0.05..0.8f64,
        d in noise(Dim::D2), t0 in vector(Dim::D2, 3.0), target in target(Dim::D2),
        g in gains(0.5, 2.0, 0.0),
    ) {
        let mut q = perturbed(&c, s, &r, t0, a, &d);
        prop_assume!(decoupled_start_ok(&vars_2d(&q, &c), &target));
        let f = Formation::new(Dim::D2, &c).expect("valid shape");
        let ctrl = Controller { law: Law::Decoupled, gains: g };
        let dt = 0.01;
        let mut series: [Vec<(f64, f64)>; 4] = Default::default();
        for k in 0..=200 {
            let v = vars_2d(&q, &c);
            let t = k as f64 * dt;
            series[0].push((t, (v.q_0 - target.centroid).norm()));
            series[1].push((t, wrap_angle(v.theta - target.theta).abs()));
            series[2].push((t, (v.s - target.scale).abs()));
            series[3].push((t, v.gamma));
            q = rk4(&ctrl, &f, &target, &q, dt);
        }
        let expected = [g.alpha_0, g.alpha_theta, g.alpha_s, 2.0 * g.alpha_h];
        for (name, (xs, rate)) in ["e_0", "e_θ", "e_s", "γ"].iter().zip(series.iter().zip(expected)) {
            let fitted = -log_slope(xs);
            prop_assert!((fitted - rate).abs() <= 0.02 * rate, "{name} decays at {fitted}/s, expected {rate}/s");
        }
    }

    /// Theorem 1 with the affine term: γ̇ = −2α_H γ − α_G ‖U_G‖² ≤ −2α_H γ, so γ never rises and
    /// stays below γ(0) e^{−2α_H t}, while e_0, e_θ, e_s still follow their exponentials exactly.
    #[test]
    fn theorem_1_affine_term_only_speeds_up_the_shape(
        c in shape(Dim::D2), s in 0.3..3.0f64, r in rotation(Dim::D2), a in 0.05..0.8f64,
        d in noise(Dim::D2), t0 in vector(Dim::D2, 3.0), target in target(Dim::D2),
        g in gains(0.5, 2.0, 5.0),
    ) {
        let mut q = perturbed(&c, s, &r, t0, a, &d);
        let v0 = vars_2d(&q, &c);
        prop_assume!(decoupled_start_ok(&v0, &target));
        let f = Formation::new(Dim::D2, &c).expect("valid shape");
        let ctrl = Controller { law: Law::Decoupled, gains: g };
        let dt = 0.01;
        let (e0, eth, es) = ((v0.q_0 - target.centroid).norm(), wrap_angle(v0.theta - target.theta), v0.s - target.scale);
        let mut last = v0.gamma;
        for k in 1..=200 {
            q = rk4(&ctrl, &f, &target, &q, dt);
            let v = vars_2d(&q, &c);
            let t = k as f64 * dt;
            prop_assert!(v.gamma <= last * (1.0 + 1e-9) + 1e-15, "γ rose from {last} to {} at t = {t}", v.gamma);
            prop_assert!(v.gamma <= v0.gamma * (-2.0 * g.alpha_h * t).exp() * (1.0 + 1e-6) + 1e-15);
            last = v.gamma;
            let close = |x: f64, y: f64| (x - y).abs() <= 1e-5 * y.abs() + 1e-12;
            prop_assert!(close((v.q_0 - target.centroid).norm(), e0 * (-g.alpha_0 * t).exp()));
            prop_assert!(close(wrap_angle(v.theta - target.theta), eth * (-g.alpha_theta * t).exp()));
            prop_assert!(close(v.s - target.scale, es * (-g.alpha_s * t).exp()));
        }
    }

    /// Prop. 3: along (18), every distance d_ij stays within
    /// [min(s_h(0), s_d)‖c_i − c_j‖ − e, max(s_h(0), s_d)‖c_i − c_j‖ + e], e = 2√(Nγ(0)).
    /// Starts include exact similarities (e = 0), where the bounds are tight.
    #[test]
    fn prop_3_distances_stay_within_their_bounds(
        c in shape(Dim::D2), s in 0.3..3.0f64, r in rotation(Dim::D2), a in prop_oneof![Just(0.0), 0.0..0.5f64],
        d in noise(Dim::D2), t0 in vector(Dim::D2, 3.0), target in target(Dim::D2),
        g in gains(0.5, 2.0, 3.0),
    ) {
        let mut q = perturbed(&c, s, &r, t0, a, &d);
        let f = Formation::new(Dim::D2, &c).expect("valid shape");
        let initial = f.snapshot(&q, &target).metrics(&q);
        prop_assume!(wrap_angle(initial.theta_h - target.theta).abs() < 3.0);
        let bounds = DistanceBounds::new(c.len(), &initial, target.scale);
        let ctrl = Controller { law: Law::Decoupled, gains: g };
        let diameter = c.iter().flat_map(|x| c.iter().map(move |y| (x - y).norm())).fold(0.0, f64::max);
        let tol = 1e-9 * bounds.hi_scale * diameter;
        for k in 0..=400 {
            let worst = bounds.worst_violation(&c, &q);
            prop_assert!(worst <= tol, "a distance leaves its bounds by {worst} at t = {}", k as f64 * 0.01);
            q = rk4(&ctrl, &f, &target, &q, 0.01);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Convergence of the sampled-data system.

/// A start with a large deformation: the shape scrambled by a permutation, or sheared (and
/// possibly mirrored) by an arbitrary linear map.
fn large_deformation() -> impl Strategy<Value = (Vec<Vec3>, Vec<Vec3>)> {
    let permuted = shape(Dim::D2).prop_flat_map(|c| {
        let n = c.len();
        (
            Just(c),
            Just((0..n).collect::<Vec<usize>>()).prop_shuffle(),
            0.3..3.0f64,
            rotation(Dim::D2),
            vector(Dim::D2, 5.0),
        )
            .prop_map(|(c, perm, s, r, t)| {
                let scrambled: Vec<Vec3> = perm.iter().map(|&j| c[j]).collect();
                let q = similar(&scrambled, s, &r, t);
                (c, q)
            })
    });
    let sheared = (
        shape(Dim::D2),
        -4.0..4.0f64,
        0.2..3.0f64,
        prop_oneof![Just(1.0), Just(-1.0)],
        0.2..3.0f64,
        vector(Dim::D2, 5.0),
    )
        .prop_map(|(c, shear, sx, sign, sy, t)| {
            #[rustfmt::skip]
            let a = Mat3::new(
                sx, shear, 0.0,
                0.0, sign * sy, 0.0,
                0.0, 0.0, 1.0,
            );
            let q = c.iter().map(|x| a * x + t).collect();
            (c, q)
        });
    prop_oneof![permuted, sheared]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(SIM_CASES))]

    /// Theorem 1 from large deformations, with α_G = 10 α_H as in Fig. 4: the sampled-data
    /// team reaches Q_T, and γ never exceeds its initial value on the way.
    #[test]
    fn decoupled_reaches_the_target_from_large_deformations(
        (c, q0) in large_deformation(), target in target(Dim::D2), g in gains(0.5, 1.5, 0.0),
    ) {
        let g = Gains { alpha_g: 10.0 * g.alpha_h, ..g };
        let f = Formation::new(Dim::D2, &c).expect("valid shape");
        let ctrl = Controller { law: Law::Decoupled, gains: g };
        let gamma0 = vars_2d(&q0, &c).gamma;
        let size = target.scale * f.rms_radius();
        let mut q = q0;
        for k in 1..=3000 {
            q = euler(&ctrl, &f, &target, &q, 0.01);
            prop_assert!(vars_2d(&q, &c).gamma <= gamma0 * (1.0 + 1e-3) + 1e-12);
            if k % 100 == 0 && distance_to_target(&f, &target, &q) <= 1e-4 * size {
                break;
            }
        }
        let miss = distance_to_target(&f, &target, &q);
        prop_assert!(miss <= 1e-4 * size, "after 30 s a robot is {miss} from its place (size {size})");
    }

    /// Sec. V-D: with Kabsch, `similarity` (U_γ + U_0 + U_Hd) reaches Q_T in 3D from random
    /// starts. `current-shape` in 3D (U_γ + U_0 + U_sq) has no rotation term and U_γ, U_sq leave
    /// R_h unchanged, so it reaches Q_T up to the start's rotation: s_d R_h(0) C_b + q_0d.
    ///
    /// U_sq = −α_s e_s Q_b makes ė_s = −α_s s_h e_s: its rate near the target is α_s s_d, not
    /// α_s. The test divides α_s by s_d for that law so both laws settle within the same 40 s.
    #[test]
    fn kabsch_laws_converge_in_3d(
        c in shape(Dim::D3), q0 in points(Dim::D3, 12..=12), spread_m in 0.5..3.0f64,
        target in target(Dim::D3), g in gains(0.5, 2.0, 2.0), similarity in any::<bool>(),
    ) {
        let q0: Vec<Vec3> = q0[..c.len()].iter().map(|x| x * spread_m).collect();
        let law = if similarity { Law::Similarity } else { Law::CurrentShape };
        let g = if similarity { g } else { Gains { alpha_s: g.alpha_s / target.scale, ..g } };
        let f = Formation::new(Dim::D3, &c).expect("valid shape");
        let ctrl = Controller { law, gains: g };
        let start = f.snapshot(&q0, &target);
        prop_assume!(start.s_h > 0.05 * spread_m);
        let r_0 = start.r_h;
        let size = target.scale * f.rms_radius();
        let check = |q: &[Vec3]| -> Result<(), TestCaseError> {
            let end = f.snapshot(q, &target);
            prop_assert!(end.gamma(q) <= 1e-10 * size * size, "γ = {} after 40 s", end.gamma(q));
            prop_assert!(end.e_0.norm() <= 1e-5 * size, "e_0 = {} after 40 s", end.e_0);
            prop_assert!(end.e_s.abs() <= 1e-5 * target.scale, "e_s = {} after 40 s (s_h(0) = {})", end.e_s, start.s_h);
            let miss = if similarity {
                distance_to_target(&f, &target, q)
            } else {
                prop_assert!((end.r_h - r_0).norm() <= 1e-7, "current-shape turned R_h from {r_0} to {}", end.r_h);
                let place = |i: usize| target.centroid + r_0 * f.c_b(i) * target.scale;
                q.iter().enumerate().map(|(i, x)| (x - place(i)).norm()).fold(0.0, f64::max)
            };
            prop_assert!(miss <= 1e-4 * size, "{law:?}: a robot is {miss} from its place (size {size})");
            Ok(())
        };
        let q = run_sampled(&ctrl, &f, &target, q0, 40, |q| check(q).is_ok());
        check(&q)?;
    }
}

// ---------------------------------------------------------------------------------------------
// The baseline [26] and sub-teams.

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    /// `krick`'s O(1)-per-robot moments equal the direct complete-graph sum of [26]:
    /// u_i = −α_H Σ_j (‖q_i−q_j‖² − d_ij²)(q_i − q_j) − α_0 e_0, d_ij = s_d ‖c_i − c_j‖.
    #[test]
    fn krick_moments_equal_the_direct_pair_sum(
        three_d in any::<bool>(), c in points(Dim::D3, 2..=12), q in points(Dim::D3, 12..=12),
        offset in vector(Dim::D3, 100.0), target in target(Dim::D3), g in gains(0.2, 2.0, 0.0),
    ) {
        let dim = if three_d { Dim::D3 } else { Dim::D2 };
        let flat = |p: &Vec3| if three_d { *p } else { Vec3::new(p.x, p.y, 0.0) };
        let c: Vec<Vec3> = c.iter().map(flat).collect();
        let q: Vec<Vec3> = q[..c.len()].iter().map(|x| flat(&(x + offset))).collect();
        let axis = if three_d { target.axis } else { Vec3::z() };
        let target = Target { centroid: flat(&target.centroid), axis, ..target };
        let Ok(f) = Formation::new(dim, &c) else { return Err(TestCaseError::reject("degenerate")) };
        let ctrl = Controller { law: Law::Krick, gains: g };
        let mut u = Vec::new();
        ctrl.commands(&f, &target, &q, &mut u);
        let snap = f.snapshot(&q, &target);
        let sums = KrickSums::new(&f, &snap, &q);
        let e_0 = mean(&q) - target.centroid;
        let mut scale = 0.0f64;
        for i in 0..q.len() {
            let mut sum = Vec3::zeros();
            for j in 0..q.len() {
                let dq = q[i] - q[j];
                let d_ij = target.scale * (c[i] - c[j]).norm();
                sum += dq * (dq.norm_squared() - d_ij * d_ij);
                scale = scale.max(dq.norm().max(d_ij));
            }
            let direct = -sum * g.alpha_h - e_0 * g.alpha_0;
            let tol = 1e-10 * (q.len() as f64 * scale.powi(3) * g.alpha_h + e_0.norm() * g.alpha_0);
            prop_assert!((u[i] - direct).norm() <= tol, "robot {i}: moments give {}, direct sum {direct}", u[i]);
            let single = ctrl.command(&snap, Some(&sums), i, q[i]);
            prop_assert!((single - u[i]).norm() <= 1e-12 * u[i].norm().max(1.0));
        }
    }

    /// A sub-team's members head for their own places in the full target: target_position of a
    /// member equals the full team's target_position of the same robot.
    #[test]
    fn sub_team_places_are_the_full_teams_places(
        c in shape(Dim::D2), picks in prop::collection::vec(any::<prop::sample::Index>(), 2..=12),
        target in target(Dim::D2), three_d in any::<bool>(), z in points(Dim::D3, 12..=12),
    ) {
        let (dim, c) = if three_d {
            (Dim::D3, c.iter().zip(&z).map(|(p, w)| Vec3::new(p.x, p.y, w.z)).collect::<Vec<_>>())
        } else {
            (Dim::D2, c)
        };
        let target = if three_d { Target::new(target.centroid + Vec3::z(), target.theta, Vec3::new(1.0, 2.0, 3.0), target.scale) } else { target };
        let mut members: Vec<usize> = picks.iter().map(|p| p.index(c.len())).collect();
        members.dedup();
        let Ok(sub) = Formation::sub_team(dim, &c, &members) else { return Err(TestCaseError::reject("degenerate sub-team")) };
        let full = Formation::new(dim, &c).expect("valid shape");
        for (k, &i) in members.iter().enumerate() {
            let (mine, theirs) = (sub.target_position(&target, k), full.target_position(&target, i));
            prop_assert!((mine - theirs).norm() <= 1e-12 * (1.0 + theirs.norm()), "member {k} (robot {i}): {mine} vs {theirs}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(SIM_CASES))]

    /// Driven by a law, a sub-team (members in any order) ends exactly where the full team's
    /// target puts those robots.
    #[test]
    fn sub_team_members_reach_their_places_in_the_full_target(
        c in shape(Dim::D2), picks in prop::collection::vec(any::<prop::sample::Index>(), 3..=12),
        q0 in points(Dim::D2, 12..=12), target in target(Dim::D2), g in gains(0.5, 2.0, 0.0),
        law in prop_oneof![Just(Law::Decoupled), Just(Law::Similarity), Just(Law::Dimarogonas)],
    ) {
        let mut members: Vec<usize> = picks.iter().map(|p| p.index(c.len())).collect();
        members.sort_unstable();
        members.dedup();
        // Any order, not just increasing: reverse every other member list.
        if picks[0].index(2) == 1 {
            members.reverse();
        }
        let sub_shape: Vec<Vec3> = members.iter().map(|&i| c[i]).collect();
        prop_assume!(members.len() >= 3 && spread(Dim::D2, &sub_shape) > 0.05);
        let sub = Formation::sub_team(Dim::D2, &c, &members).expect("valid sub-team");
        let full = Formation::new(Dim::D2, &c).expect("valid shape");
        let ctrl = Controller { law, gains: g };
        let mut q: Vec<Vec3> = q0[..members.len()].iter().map(|x| x * 3.0).collect();
        prop_assume!(vars_2d(&q, &sub_shape).s > 0.05);
        prop_assume!(law != Law::Decoupled || {
            let e = wrap_angle(vars_2d(&q, &sub_shape).theta - target.theta).abs();
            e < 3.0
        });
        let size = target.scale * full.rms_radius();
        let miss = |q: &[Vec3]| members.iter().enumerate().map(|(k, &i)| (q[k] - full.target_position(&target, i)).norm()).fold(0.0, f64::max);
        q = run_sampled(&ctrl, &sub, &target, q, 30, |q| miss(q) <= 1e-4 * size);
        for (k, &i) in members.iter().enumerate() {
            let miss = (q[k] - full.target_position(&target, i)).norm();
            prop_assert!(miss <= 1e-4 * size, "{law:?}: member {k} (robot {i}) is {miss} from its place");
        }
    }

    /// Regression: with every robot at one point, s_h = 0 and U_s (17) was computed as
    /// (α_s e_s / s_h) H c_b = (−∞) · 0 = NaN, so `decoupled` sent NaN commands. U_s is
    /// −α_s e_s R_h c_b, which is defined there and expands the team along its shape.
    #[test]
    fn decoupled_from_a_collapsed_start_is_finite_and_reaches_the_target(
        c in shape(Dim::D2), p in vector(Dim::D2, 5.0), target in target(Dim::D2), g in gains(0.5, 2.0, 5.0),
    ) {
        prop_assume!(target.theta.abs() < 3.0);
        let f = Formation::new(Dim::D2, &c).expect("valid shape");
        let ctrl = Controller { law: Law::Decoupled, gains: g };
        let q = vec![p; c.len()];
        let u = field(&ctrl, &f, &target, &q);
        prop_assert!(u.iter().all(|x| x.iter().all(|v| v.is_finite())), "commands {u:?}");
        let size = target.scale * f.rms_radius();
        let q = run_sampled(&ctrl, &f, &target, q, 30, |q| distance_to_target(&f, &target, q) <= 1e-4 * size);
        let miss = distance_to_target(&f, &target, &q);
        prop_assert!(miss <= 1e-4 * size, "a robot is {miss} from its place");
    }
}

/// The independent references above must themselves be right: Horn recovers a known rotation
/// and the complex fit a known similarity.
#[test]
fn the_reference_fits_recover_known_similarities() {
    let c = [
        Vec3::new(0.3, -0.2, 0.9),
        Vec3::new(-1.0, 0.4, 0.1),
        Vec3::new(0.5, 1.1, -0.6),
        Vec3::new(0.2, -0.8, -0.4),
        Vec3::new(-0.1, 0.0, 0.7),
    ];
    let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vec3::new(1.0, -2.0, 0.5)), 2.5).into_inner();
    let q = similar(&c, 1.7, &r, Vec3::new(4.0, 5.0, 6.0));
    let fit = fit_3d(&q, &c);
    assert!((fit.r - r).norm() < 1e-12, "Horn R = {}, expected {r}", fit.r);
    assert!((fit.s - 1.7).abs() < 1e-12 && fit.gamma < 1e-20);

    let flat: Vec<Vec3> = c.iter().map(|x| Vec3::new(x.x, x.y, 0.0)).collect();
    let q = similar(&flat, 0.6, &rot_z(-2.0), Vec3::new(-3.0, 1.0, 0.0));
    let (h1, h2) = similarity_2d_complex(&q, &flat);
    assert!((h1 - 0.6 * (-2.0f64).cos()).abs() < 1e-12 && (h2 - 0.6 * (-2.0f64).sin()).abs() < 1e-12);
}
