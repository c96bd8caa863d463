//! One control tick of the mission crate, against a straightforward dense implementation.
//!
//! Measured per team size N and dimension:
//! - `all`: [`Controller::commands`] — the snapshot's O(N) aggregates and every robot's column
//!   (what the centralised simulator does each tick);
//! - `one`: a snapshot plus one robot's column, [`Controller::command`] (what one agent does);
//! - `dense`: the paper's matrix formulas taken literally ([`dense::DenseFormation`]): K_b as an
//!   N×N matrix, Q_b = Q K_b, G = Q_b C_b⁺ with C_b⁺ = C_bᵀ(C_b C_bᵀ)⁻¹, U as matrix products.
//!   K_b and C_b⁺ are built once, outside the timing, as [`Formation`] builds its own constants
//!   once. Only up to N = 1000: K_b alone is 8 N² bytes (800 MB at N = 10 000).
//!
//! 2D uses `decoupled` (18), 3D `similarity` (U_γ + U_0 + U_Hd, Kabsch), both with α_G > 0 so
//! the affine term is timed too. Before any timing, the dense result is checked against the
//! fast one to 1e-9.
//!
//! Run: `cargo bench -p mission --features bench --bench tick`; results in BENCHMARKS.md.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use mission::{Controller, Dim, Formation, Gains, Law, Target, Vec3};

/// Team sizes timed; the dense reference stops at [`DENSE_MAX_N`].
const SIZES: [usize; 4] = [10, 100, 1000, 10_000];
const DENSE_MAX_N: usize = 1000;

/// The paper's formulas as dense matrix products, for comparison only.
mod dense {
    use mission::law::wrap_angle;
    use mission::{Dim, Gains, Law, Target, Vec3};
    use nalgebra::DMatrix;

    /// The constants of a shape, as matrices.
    pub struct DenseFormation {
        d: usize,
        /// K_b = I_N − (1/N) 1 1ᵀ (1).
        k_b: DMatrix<f64>,
        /// C_b = C K_b, d×N.
        c_b: DMatrix<f64>,
        /// S C_b (2D only; empty in 3D).
        s_c_b: DMatrix<f64>,
        /// C_b⁺ = C_bᵀ (C_b C_bᵀ)⁻¹, N×d.
        c_b_pinv: DMatrix<f64>,
        /// c_s = tr(C_b C_bᵀ).
        c_s: f64,
    }

    /// Points as the columns of a d×N matrix.
    fn columns(d: usize, p: &[Vec3]) -> DMatrix<f64> {
        DMatrix::from_fn(d, p.len(), |r, j| p[j][r])
    }

    /// The upper-left d×d block of a 3×3 matrix.
    fn block(d: usize, m: &nalgebra::Matrix3<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(d, d, |r, c| m[(r, c)])
    }

    impl DenseFormation {
        pub fn new(dim: Dim, shape: &[Vec3]) -> DenseFormation {
            let (d, n) = (dim.n(), shape.len());
            let k_b = DMatrix::identity(n, n) - DMatrix::from_element(n, n, 1.0 / n as f64);
            let c_b = columns(d, shape) * &k_b;
            let s_c_b = if d == 2 {
                DMatrix::from_row_slice(2, 2, &[0.0, -1.0, 1.0, 0.0]) * &c_b
            } else {
                DMatrix::zeros(0, 0)
            };
            let scatter = &c_b * c_b.transpose();
            let c_b_pinv = c_b.transpose() * scatter.try_inverse().expect("full-rank shape");
            let c_s = (&c_b * c_b.transpose()).trace();
            DenseFormation { d, k_b, c_b, s_c_b, c_b_pinv, c_s }
        }

        /// The team input U (d×N) of `law` (`decoupled` in 2D or `similarity`) for sample `q`.
        pub fn commands(&self, law: Law, g: &Gains, target: &Target, q: &[Vec3]) -> DMatrix<f64> {
            let (d, n) = (self.d, q.len());
            let q = columns(d, q);
            let q_b = &q * &self.k_b;
            let ones = DMatrix::from_element(1, n, 1.0);
            let q_0 = &q * ones.transpose() / n as f64;
            let (h, s_h, theta_h) = if d == 2 {
                // (6)–(7).
                let h1 = (&q_b * self.c_b.transpose()).trace() / self.c_s;
                let h2 = (&q_b * self.s_c_b.transpose()).trace() / self.c_s;
                let h = DMatrix::from_row_slice(2, 2, &[h1, -h2, h2, h1]);
                (h, h1.hypot(h2), h2.atan2(h1))
            } else {
                // Kabsch on M = Q_b C_bᵀ; nalgebra sorts the singular values, so the smallest
                // is the last.
                let m = &q_b * self.c_b.transpose();
                let svd = m.clone().svd(true, true);
                let (u, v_t) = (svd.u.expect("U"), svd.v_t.expect("Vᵀ"));
                let mut fix = DMatrix::identity(3, 3);
                if (&u * &v_t).determinant() < 0.0 {
                    fix[(2, 2)] = -1.0;
                }
                let r = u * fix * v_t;
                let s = (&r * m.transpose()).trace() / self.c_s;
                (r * s, s, f64::NAN)
            };
            let g_affine = &q_b * &self.c_b_pinv;
            let h_c_b = &h * &self.c_b;
            let u_h = &h_c_b - &q_b;
            let u_g = &g_affine * &self.c_b - &q_b;
            let mut u = u_h * g.alpha_h + u_g * g.alpha_g;
            let e_0 = q_0 - DMatrix::from_fn(d, 1, |r, _| target.centroid[r]);
            u -= &e_0 * &ones * g.alpha_0;
            let h_d = block(d, &target.similarity());
            match law {
                Law::Decoupled => {
                    let s = DMatrix::from_row_slice(2, 2, &[0.0, -1.0, 1.0, 0.0]);
                    let e_theta = wrap_angle(theta_h - target.theta);
                    let e_s = s_h - target.scale;
                    u -= &s * &h_c_b * (g.alpha_theta * e_theta);
                    u -= &h_c_b * (g.alpha_s * e_s / s_h);
                }
                Law::Similarity => u += (h_d * &self.c_b - &q_b) * g.alpha_hd,
                other => unreachable!("the benchmark runs decoupled (2D) and similarity (3D) only, not {other:?}"),
            }
            u
        }
    }
}

/// A small deterministic generator (xorshift64*), so every run times the same inputs.
struct Lcg(u64);

impl Lcg {
    /// A value in [−1, 1).
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    fn point(&mut self, dim: Dim) -> Vec3 {
        let (x, y, z) = (self.next(), self.next(), self.next());
        Vec3::new(x, y, if dim == Dim::D3 { z } else { 0.0 })
    }
}

/// A benchmark case: a random shape of N robots, a start that is a rotated, scaled, shifted and
/// deformed copy of it, a target, and the law of its dimension with α_G > 0.
struct Case {
    dim: Dim,
    shape: Vec<Vec3>,
    start: Vec<Vec3>,
    target: Target,
    ctrl: Controller,
}

fn case(dim: Dim, n: usize) -> Case {
    let mut rng = Lcg(0x9e37_79b9_7f4a_7c15 ^ n as u64);
    let shape: Vec<Vec3> = (0..n).map(|_| rng.point(dim)).collect();
    let turn = Target::new(Vec3::zeros(), 0.7, Vec3::new(1.0, 2.0, 3.0), 1.0);
    let turn = if dim == Dim::D2 { Target { axis: Vec3::z(), ..turn } } else { turn };
    let start: Vec<Vec3> =
        shape.iter().map(|c| turn.rotation() * c * 1.3 + Vec3::new(2.0, -1.0, 0.0) + rng.point(dim) * 0.3).collect();
    let axis = if dim == Dim::D2 { Vec3::z() } else { Vec3::new(-1.0, 0.5, 2.0) };
    let target = Target::new(Vec3::new(-3.0, 4.0, 0.0), -0.4, axis, 2.0);
    let law = if dim == Dim::D2 { Law::Decoupled } else { Law::Similarity };
    let gains = Gains { alpha_g: 0.5, ..Gains::default() };
    Case { dim, shape, start, target, ctrl: Controller { law, gains } }
}

/// The fast and the dense team inputs agree to 1e-9 (relative to the largest command), and one
/// column alone equals its column in the whole.
fn check_against_dense(c: &Case, f: &Formation) {
    let mut fast = Vec::new();
    c.ctrl.commands(f, &c.target, &c.start, &mut fast);
    let dense = dense::DenseFormation::new(c.dim, &c.shape).commands(c.ctrl.law, &c.ctrl.gains, &c.target, &c.start);
    let scale = fast.iter().map(|u| u.norm()).fold(1.0, f64::max);
    let d = c.dim.n();
    let worst = (0..fast.len())
        .flat_map(|i| (0..d).map(move |r| (i, r)))
        .map(|(i, r)| (fast[i][r] - dense[(r, i)]).abs())
        .fold(0.0, f64::max);
    assert!(
        worst <= 1e-9 * scale,
        "{:?} N = {}: fast and dense commands differ by {worst} (scale {scale})",
        c.dim,
        fast.len()
    );
    eprintln!(
        "{:?} N = {}: dense and fast commands agree to {worst:.1e} (largest command {scale:.1})",
        c.dim,
        fast.len()
    );
    let i = fast.len() / 2;
    let s = f.snapshot(&c.start, &c.target);
    let one = c.ctrl.command(&s, None, i, c.start[i]);
    assert!((one - fast[i]).norm() <= 1e-12 * scale, "one column differs from the whole");
}

fn tick(cr: &mut Criterion) {
    for dim in [Dim::D2, Dim::D3] {
        let name = match dim {
            Dim::D2 => "tick/2d-decoupled",
            Dim::D3 => "tick/3d-similarity",
        };
        let mut group = cr.benchmark_group(name);
        for n in SIZES {
            let c = case(dim, n);
            let f = Formation::new(dim, &c.shape).expect("valid shape");
            if n <= DENSE_MAX_N {
                check_against_dense(&c, &f);
            }
            let mut out = Vec::with_capacity(n);
            group.bench_with_input(BenchmarkId::new("all", n), &n, |b, _| {
                b.iter(|| {
                    c.ctrl.commands(&f, black_box(&c.target), black_box(&c.start), &mut out);
                    black_box(out[0])
                })
            });
            let i = n / 2;
            group.bench_with_input(BenchmarkId::new("one", n), &n, |b, _| {
                b.iter(|| {
                    let s = f.snapshot(black_box(&c.start), black_box(&c.target));
                    black_box(c.ctrl.command(&s, None, i, c.start[i]))
                })
            });
            if n <= DENSE_MAX_N {
                let df = dense::DenseFormation::new(dim, &c.shape);
                group.bench_with_input(BenchmarkId::new("dense", n), &n, |b, _| {
                    b.iter(|| df.commands(c.ctrl.law, &c.ctrl.gains, black_box(&c.target), black_box(&c.start)))
                });
            }
        }
        group.finish();
    }
}

/// Short warm-up and measurement: the machine is a noisy 2-core VM, and the ratios of interest
/// span orders of magnitude, so 20 samples over 1 s per point resolve them while the whole run
/// stays near a minute.
fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1))
        .sample_size(20)
}

criterion_group! {
    name = benches;
    config = config();
    targets = tick
}
criterion_main!(benches);
