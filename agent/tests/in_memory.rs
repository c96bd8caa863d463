//! Agent cores and the world core stepped in memory, on a virtual clock, over a simulated
//! network with latency and loss (quinn-proto's `Pair` harness is the model): fast and
//! deterministic tests of the distributed algorithm without processes or sockets.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use agent::{AgentConfig, AgentCore, Input, Output};
use mission::wire::{self, Body};
use mission::{Mission, Vec3};
use sim_world::rng::Rng;
use sim_world::server::WorldCore;
use sim_world::Simulation;

fn mission(file: &str, world: &str) -> Mission {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions").join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    // Replace the [world] table: it is the last table of every shipped mission.
    let head = text.split("\n[world]").next().unwrap();
    Mission::parse(file, &format!("{head}\n[world]\n{world}\n")).unwrap()
}

#[derive(Clone, Debug)]
enum Msg {
    ToAgent(u32, Input),
    ToWorld { id: u32, tick: u64, vel: Vec3 },
}

/// A simulated network: messages in flight ordered by delivery time.
struct Net {
    now: f64,
    seq: u64,
    queue: BinaryHeap<Reverse<(u64, u64, usize)>>,
    slots: Vec<Option<Msg>>,
    rng: Rng,
    latency: f64,
    jitter: f64,
    loss: f64,
    /// Robots whose process is "dead": nothing reaches them and nothing leaves them.
    dead: Vec<bool>,
}

impl Net {
    fn new(n: usize, latency: f64, jitter: f64, loss: f64, seed: u64) -> Net {
        Net {
            now: 0.0,
            seq: 0,
            queue: BinaryHeap::new(),
            slots: Vec::new(),
            rng: Rng::new(seed),
            latency,
            jitter,
            loss,
            dead: vec![false; n],
        }
    }

    fn send(&mut self, msg: Msg) {
        if self.rng.chance(self.loss) {
            return;
        }
        let d =
            (self.latency + if self.jitter > 0.0 { self.rng.range(-self.jitter, self.jitter) } else { 0.0 }).max(0.0);
        // Microsecond resolution keeps the ordering total and deterministic.
        let at = ((self.now + d) * 1e6).round() as u64;
        self.seq += 1;
        self.slots.push(Some(msg));
        self.queue.push(Reverse((at, self.seq, self.slots.len() - 1)));
    }

    fn pop_until(&mut self, t: f64) -> Option<(f64, Msg)> {
        let limit = (t * 1e6).round() as u64;
        let Reverse((at, _, slot)) = *self.queue.peek()?;
        if at > limit {
            return None;
        }
        self.queue.pop();
        Some((at as f64 / 1e6, self.slots[slot].take().unwrap()))
    }
}

/// A world and its agents on one simulated network.
struct Team {
    world: WorldCore,
    agents: Vec<AgentCore>,
    net: Net,
    out: Vec<Output>,
}

impl Team {
    fn new(m: &Mission, lockstep: bool, net: Net) -> Team {
        let mut world = WorldCore::new(m.clone(), lockstep);
        let mut agents: Vec<AgentCore> =
            (0..m.n() as u32).map(|i| AgentCore::new(m.clone(), i, AgentConfig::for_mission(m))).collect();
        let mut ev = Vec::new();
        let mut out = Vec::new();
        for i in 0..m.n() as u32 {
            world.token(i, true, &mut ev);
            for (j, a) in agents.iter_mut().enumerate() {
                if j as u32 != i {
                    a.handle(0.0, Input::PeerUp(i), &mut out);
                }
            }
        }
        out.clear();
        Team { world, agents, net, out }
    }

    /// Hands an agent's outputs to the network.
    fn route(&mut self, from: u32) {
        let n = self.agents.len() as u32;
        for o in std::mem::take(&mut self.out) {
            if self.net.dead[from as usize] {
                continue;
            }
            match o {
                Output::Pose { tick, pos } => {
                    for j in (0..n).filter(|&j| j != from) {
                        self.net.send(Msg::ToAgent(j, Input::Pose { id: from, tick, pos }));
                    }
                }
                Output::Command { tick, vel } => self.net.send(Msg::ToWorld { id: from, tick, vel }),
                Output::Event { .. } => {}
            }
        }
    }

    /// Delivers everything due up to `t`.
    fn deliver_until(&mut self, t: f64) {
        while let Some((at, msg)) = self.net.pop_until(t) {
            self.net.now = at;
            match msg {
                Msg::ToAgent(i, input) => {
                    if !self.net.dead[i as usize] {
                        self.agents[i as usize].handle(at, input, &mut self.out);
                        self.route(i);
                    }
                }
                Msg::ToWorld { id, tick, vel } => self.world.command_in(at, id, tick, vel),
            }
        }
        self.net.now = t;
    }

    /// Publishes the world's sensing of the current tick.
    fn sense(&mut self) {
        for o in self.world.sensing(self.net.now) {
            if let Body::Sensed { id, tick, pos, target, lockstep, members, .. } = o.body {
                let input =
                    Input::Sensed { tick, pos: wire::from_wire(pos), target: target as usize, lockstep, members };
                self.net.send(Msg::ToAgent(id, input));
            }
        }
    }

    /// Free-running: one world tick of `dt` on the virtual clock, agents' timers included.
    fn free_tick(&mut self, dt: f64) -> sim_world::server::Sample {
        let s = self.world.sample();
        self.sense();
        let end = self.net.now + dt;
        self.deliver_until(end - 1e-6);
        for i in 0..self.agents.len() {
            if !self.net.dead[i] {
                self.agents[i].handle(self.net.now, Input::Tick, &mut self.out);
                self.route(i as u32);
            }
        }
        self.deliver_until(end);
        let mut ev = Vec::new();
        self.world.step(self.net.now, &mut ev);
        s
    }

    /// Kills robot `i`'s process: its token goes, nothing more comes from it.
    fn kill(&mut self, i: usize) {
        self.net.dead[i] = true;
        let mut ev = Vec::new();
        self.world.token(i as u32, false, &mut ev);
        for (j, a) in self.agents.iter_mut().enumerate() {
            if j != i {
                a.handle(self.net.now, Input::PeerDown(i as u32), &mut self.out);
            }
        }
        self.out.clear();
    }
}

#[test]
fn lockstep_in_memory_is_exactly_the_centralized_simulator() {
    for file in ["hexagon.toml", "fingertips-3d-similarity.toml", "bar8.toml"] {
        let m = mission(file, "duration_s = 2.0");
        let mut team = Team::new(&m, true, Net::new(m.n(), 0.003, 0.002, 0.0, 1));
        let mut sim = Simulation::new(&m);
        for k in 0..=m.steps() {
            let expected = sim.observe();
            let got = team.world.sample();
            assert_eq!(team.world.positions(), sim.positions(), "{file}: positions differ at step {k}");
            assert_eq!(got.metrics.gamma, expected.metrics.gamma, "{file}: γ differs at step {k}");
            if k == m.steps() {
                break;
            }
            team.sense();
            let live = team.world.live();
            let mut guard = 0;
            while !team.world.lockstep_ready(&live) {
                let t = team.net.now + 0.001;
                team.deliver_until(t);
                guard += 1;
                assert!(guard < 10_000, "{file}: lockstep stalled at tick {k}");
            }
            let mut ev = Vec::new();
            team.world.step(team.net.now, &mut ev);
            sim.step();
        }
    }
}

#[test]
fn free_running_in_memory_converges_with_latency_and_loss() {
    let m = mission("hexagon.toml", "duration_s = 30.0");
    let mut team = Team::new(&m, false, Net::new(m.n(), 0.02, 0.01, 0.1, 2));
    let mut reached = None;
    for _ in 0..m.steps() {
        let s = team.free_tick(m.dt());
        if s.reached.is_some() {
            reached = Some(s.t);
            break;
        }
    }
    let t = reached.expect("the hexagon was not reached with 20 ± 10 ms latency and 10 % loss");
    // The ideal system reaches it at ~5.6 s; one control period of delay must not cost much.
    assert!(t < 15.0, "reached only at t = {t}");
}

#[test]
fn survivors_drop_a_dead_robot_and_reach_their_own_places() {
    let m = mission("hexagon.toml", "duration_s = 40.0");
    let mut team = Team::new(&m, false, Net::new(m.n(), 0.005, 0.002, 0.0, 3));
    for _ in 0..200 {
        team.free_tick(m.dt());
    }
    team.kill(2);
    team.kill(4);
    let killed_at = team.net.now;
    // Membership: every survivor must have dropped both within a second.
    let mut dropped_at = None;
    for _ in 0..(40.0 / m.dt()) as usize {
        team.free_tick(m.dt());
        let all_dropped = [0usize, 1, 3, 5].iter().all(|&i| team.agents[i].members() == [0, 1, 3, 5]);
        if all_dropped && dropped_at.is_none() {
            dropped_at = Some(team.net.now);
        }
        if team.world.progress().done() {
            break;
        }
    }
    let dropped_at = dropped_at.expect("survivors never agreed on the new membership");
    assert!(dropped_at - killed_at < 1.0, "membership took {} s", dropped_at - killed_at);
    assert!(team.world.progress().done(), "the sub-team did not reach its part of the target");
    // Each survivor sits at its own place of the full target (the object's contact points do
    // not move when a robot is lost).
    let f = m.formation();
    let target = m.targets[0].target;
    let size = f.rms_radius() * target.scale;
    for i in [0usize, 1, 3, 5] {
        let err = (team.world.positions()[i] - f.target_position(&target, i)).norm();
        assert!(err < 0.05 * size, "robot {i} is {err} m from its place in the full target");
    }
}
