//! What the agents' prediction (issue 23, `[control] predict`) costs per control tick: one
//! agent's whole handling of its sensing — the membership check, the positions built for the
//! law (as they arrived, extrapolated, or rolled forward with the law), the snapshot and its
//! own column — at N robots, with every peer's pose in its table and the loop delay of a
//! 200 ms one-way radio (41 ticks at 100 Hz; peers' poses 20 ticks older still).
//!
//! Run: `cargo bench -p agent --features bench --bench predict`; results in BENCHMARKS.md.

use std::hint::black_box;
use std::time::Duration;

use agent::{AgentConfig, AgentCore, CoreInput, CoreOutput};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use mission::law::{Dim, Law, Target, Vec3};
use mission::{Mission, MissionBuilder, Predict, Prediction, TargetKeys};

fn mission(n: usize, mode: Predict) -> Mission {
    let ring: Vec<Vec3> = (0..n)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / n as f64;
            Vec3::new(a.cos(), a.sin(), 0.0)
        })
        .collect();
    MissionBuilder::new(format!("bench-{n}"), Dim::D2, Law::Decoupled)
        .shape(&ring)
        .target(TargetKeys::new(Vec3::new(3.0, 1.0, 0.0), 0.0, 1.0))
        .prediction(Prediction { mode, ..Default::default() })
        .build()
        .expect("the benchmark's mission")
}

/// A core of robot 0 that has heard every peer and the world for a while.
fn warm(m: &Mission) -> (AgentCore, Vec<CoreOutput>, CoreInput) {
    let n = m.n();
    let mut core = AgentCore::new(m.clone(), 0, AgentConfig::for_mission(m));
    let mut out = Vec::new();
    let goal = Target::new(Vec3::new(3.0, 1.0, 0.0), 0.0, Vec3::z(), 1.0);
    let now = 1.0;
    let sensed = |tick: u64| CoreInput::Sensed {
        epoch: 1,
        tick,
        pos: Vec3::new(1.1, 0.1, 0.0),
        goal,
        lockstep: false,
        members: Default::default(),
        held: tick.checked_sub(41),
        silent: Vec::new(),
    };
    for k in 0..100 {
        core.handle(now, sensed(k), &mut out);
    }
    for j in 1..n as u32 {
        core.handle(now, CoreInput::PeerUp(j), &mut out);
        let a = j as f64 * std::f64::consts::TAU / n as f64;
        let pose = CoreInput::Pose {
            id: j,
            epoch: 1,
            tick: 80,
            pos: Vec3::new(1.3 * a.cos(), a.sin(), 0.0),
            vel: Vec3::new(0.1, 0.0, 0.0),
            ahead: 40,
        };
        core.handle(now, pose, &mut out);
    }
    core.handle(now, CoreInput::Tick, &mut out);
    assert_eq!(core.members().len(), n, "every peer is a member");
    (core, out, sensed(100))
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("agent-tick");
    g.measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_millis(500)).sample_size(30);
    for n in [6usize, 100] {
        for mode in [Predict::None, Predict::Peers, Predict::Full] {
            let m = mission(n, mode);
            let (mut core, mut out, sensed) = warm(&m);
            g.bench_with_input(BenchmarkId::new(mode.name(), n), &n, |b, _| {
                b.iter(|| {
                    out.clear();
                    core.handle(1.0, black_box(sensed.clone()), &mut out);
                    black_box(&out);
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
