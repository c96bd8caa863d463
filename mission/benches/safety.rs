//! The safety filter's cost per control tick (issue 31): one agent's `Filter::command` among
//! N − 1 neighbours, as `AgentCore::guard` calls it.
//!
//! Two cases per N: `free`, a robot whose law's command violates no constraint (the common
//! tick: every half-plane is built and checked, no QP is solved), and `packed`, a robot in the
//! middle of a packed team driven straight into its neighbours, so that several half-planes bind
//! and the exact QP runs. The neighbours stand on a jittered grid 1.1 separations apart.
//!
//! Run: `cargo bench -p mission --features bench --bench safety`; results in BENCHMARKS.md.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use mission::rng::Rng;
use mission::safety::{Filter, FilterConfig, Neighbour, Safety};
use mission::{Dim, Vec3};

const SIZES: [usize; 3] = [6, 20, 100];

/// N − 1 neighbours on a jittered square grid around the origin, where our robot stands.
fn neighbours(n: usize, sep: f64) -> Vec<Neighbour> {
    let mut rng = Rng::new(n as u64);
    let side = (n as f64).sqrt().ceil() as i64;
    let mut out = Vec::new();
    'grid: for x in -side / 2..=side / 2 + 1 {
        for y in -side / 2..=side / 2 + 1 {
            if out.len() == n - 1 {
                break 'grid;
            }
            if x == 0 && y == 0 {
                continue;
            }
            let j = Vec3::new(rng.range(-0.02, 0.02), rng.range(-0.02, 0.02), 0.0);
            out.push(Neighbour {
                pos: Vec3::new(x as f64, y as f64, 0.0) * 1.1 * sep + j,
                grow: 0.0,
                cooperative: true,
                speed: 0.0,
                wants: Vec3::zeros(),
            });
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let s = Safety::with_radius(0.2);
    let sep = s.separation(None);
    let cfg = FilterConfig { dim: Dim::D2, safety: s, separation: sep, gain_bound: 1.0, dt: 0.01 };
    let mut g = c.benchmark_group("safety-filter");
    for n in SIZES {
        let ns = neighbours(n, sep);
        for (case, nominal) in [("free", Vec3::new(0.0, 0.001, 0.0)), ("packed", Vec3::new(-3.0, -1.0, 0.0))] {
            let mut f = Filter::new(cfg);
            let r = f.command(Vec3::zeros(), nominal, 0.1, ns.iter().copied());
            // The two cases are what they say: the free one changes nothing, the packed one binds.
            assert_eq!(r.active, case == "packed", "{case} at N = {n}: {r:?}");
            g.bench_with_input(BenchmarkId::new(case, n), &ns, |b, ns| {
                b.iter(|| black_box(f.command(Vec3::zeros(), black_box(nominal), 0.1, ns.iter().copied())))
            });
        }
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_secs(1));
    targets = bench
}
criterion_main!(benches);
