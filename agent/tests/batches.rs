//! An agent that takes an instant's poses as shared batches (`AgentCore::handle_poses`, what the
//! in-process team hands it, issue 35) does exactly what it does taking them one by one
//! (`CoreInput::Pose`, what a process's agent gets): the same outputs after every input, over
//! random runs of sensings, tokens, control ticks and poses — old, repeated, of another epoch,
//! from the future, our own — in lockstep and free-running, with and without a safety filter.

use std::sync::Arc;

use agent::peers::{Pose, PoseBatch};
use agent::{AgentConfig, AgentCore, CoreInput, CoreOutput};
use mission::law::{Target, Vec3};
use mission::rng::Rng;
use mission::Mission;

const N: usize = 7;

fn mission(safety: bool) -> Mission {
    let pts: Vec<String> = (0..N)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / N as f64;
            format!("[{:.3}, {:.3}]", 2.0 * a.cos(), 2.0 * a.sin())
        })
        .collect();
    let mut text = format!(
        "name = \"t\"\n[shape]\npoints = [{}]\n[[target]]\ncentroid = [0.5, 0.0]\n[control]\nlaw = \"decoupled\"\n",
        pts.join(", ")
    );
    if safety {
        text.push_str("[safety]\nradius_m = 0.05\n");
    }
    Mission::parse("t.toml", &text).unwrap()
}

/// One step of a run, fed to both agents.
enum Step {
    Input(CoreInput),
    /// Poses that arrive at one instant, in order.
    Poses(Vec<(u32, Pose)>),
}

fn pos(rng: &mut Rng) -> Vec3 {
    Vec3::new(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), 0.0)
}

fn run(rng: &mut Rng, lockstep: bool) -> Vec<(f64, Step)> {
    let (mut t, mut tick, mut epoch) = (0.0, 0u64, 1u64);
    let mut steps = Vec::new();
    // The world's list, kept while its team stays the same (as the world node keeps it).
    let mut last: Option<Arc<[u32]>> = None;
    for j in 1..N as u32 {
        steps.push((t, Step::Input(CoreInput::PeerUp(j))));
    }
    for _ in 0..60 {
        t += 0.01;
        if rng.chance(0.03) {
            epoch += 1; // the world resumed
        }
        if rng.chance(0.9) {
            tick += 1;
        }
        let members: Arc<[u32]> = match last.take() {
            Some(l) if rng.chance(0.7) => l,
            _ => (0..N as u32).filter(|&j| j == 0 || rng.chance(0.9)).collect(),
        };
        last = Some(members.clone());
        let silent: Vec<u32> = members.iter().copied().filter(|&j| j != 0 && lockstep && rng.chance(0.05)).collect();
        let goal = Target::new(Vec3::new(0.5, 0.0, 0.0), 0.0, Vec3::z(), 1.0);
        let sensed = CoreInput::Sensed {
            epoch,
            tick,
            pos: pos(rng),
            goal,
            lockstep,
            members,
            held: tick.checked_sub(1),
            silent,
        };
        steps.push((t, Step::Input(sensed)));
        if rng.chance(0.1) {
            let j = 1 + (rng.next_u64() % (N as u64 - 1)) as u32;
            let up = rng.chance(0.5);
            steps.push((t, Step::Input(if up { CoreInput::PeerUp(j) } else { CoreInput::PeerDown(j) })));
        }
        // Mostly every robot's pose of this tick (ours too), sometimes a mix.
        let mut poses = Vec::new();
        let whole = rng.chance(0.6);
        for j in 0..N as u32 {
            if !whole && rng.chance(0.2) {
                continue;
            }
            let mut p = Pose { epoch, tick, pos: pos(rng), vel: pos(rng) * 0.1, ahead: 0 };
            if !whole {
                match rng.next_u64() % 8 {
                    0 => p.tick = tick.saturating_sub(2), // old
                    1 => p.tick = tick + 1_000,           // from the future
                    2 => p.epoch = epoch + 1,             // of an epoch not ours (yet)
                    3 => p.tick = tick + 1,               // a peer a tick ahead
                    _ => {}
                }
            }
            poses.push((j, p));
            if !whole && rng.chance(0.1) {
                poses.push((j, Pose { tick: p.tick + 1, ..p })); // twice in one instant
            }
        }
        steps.push((t, Step::Poses(poses)));
        if rng.chance(0.5) {
            steps.push((t + 0.005, Step::Input(CoreInput::Tick)));
        }
    }
    steps
}

/// The batches an in-process team makes of one instant's poses: a new one at a repeat.
fn batches(poses: &[(u32, Pose)]) -> Vec<Arc<PoseBatch>> {
    let mut out = Vec::new();
    let mut b = PoseBatch::new(N);
    for &(j, p) in poses {
        if !b.push(j, p) {
            out.push(Arc::new(std::mem::replace(&mut b, PoseBatch::new(N))));
            assert!(b.push(j, p));
        }
    }
    out.push(Arc::new(b));
    out
}

#[test]
fn poses_taken_as_shared_batches_are_poses_taken_one_by_one() {
    let (mut whole_batches, mut shared_lists) = (0, 0);
    for seed in 0..120u64 {
        let (lockstep, safety) = (seed % 2 == 0, seed % 3 == 0);
        let m = Arc::new(mission(safety));
        let cfg = AgentConfig::for_mission(&m);
        let (mut one, mut batched) = (AgentCore::new(m.clone(), 0, cfg), AgentCore::new(m.clone(), 0, cfg));
        let mut rng = Rng::new(seed);
        let mut prev: Option<Arc<[u32]>> = None;
        for (k, (t, step)) in run(&mut rng, lockstep).into_iter().enumerate() {
            let (mut a, mut b): (Vec<CoreOutput>, Vec<CoreOutput>) = (Vec::new(), Vec::new());
            match step {
                Step::Input(i) => {
                    // The one-by-one core gets a fresh copy of every member list; the batched
                    // one the world's shared list, as sent again (its shortcut: nothing to scan).
                    let mut fresh = i.clone();
                    if let (CoreInput::Sensed { members, .. }, CoreInput::Sensed { members: m, .. }) = (&mut fresh, &i)
                    {
                        *members = m.to_vec().into();
                        shared_lists += prev.as_ref().is_some_and(|p| Arc::ptr_eq(p, m)) as usize;
                        prev = Some(m.clone());
                    }
                    one.handle(t, fresh, &mut a);
                    batched.handle(t, i, &mut b);
                }
                Step::Poses(poses) => {
                    for &(id, p) in &poses {
                        let Pose { epoch, tick, pos, vel, ahead } = p;
                        one.handle(t, CoreInput::Pose { id, epoch, tick, pos, vel, ahead }, &mut a);
                    }
                    for batch in batches(&poses) {
                        whole_batches += batch.whole().is_some() as usize;
                        batched.handle_poses(t, &batch, &mut b);
                    }
                }
            }
            assert_eq!(a, b, "seed {seed}, step {k}: the outputs differ");
            assert_eq!(one.members(), batched.members(), "seed {seed}, step {k}");
            assert_eq!(one.refused(), batched.refused(), "seed {seed}, step {k}");
        }
    }
    // The whole-batch path (every robot's pose of one tick) was taken, not only the general one.
    assert!(whole_batches > 100, "only {whole_batches} whole batches");
    // And the world's list sent again, which the batched core does not scan again.
    assert!(shared_lists > 1000, "only {shared_lists} member lists sent again");
}
