//! The networked world's core, sans I/O: true positions, the zero-order hold on each robot's
//! last command, the command watchdog, the emulated network on the world's own links, target
//! sequencing on the live sub-team, and the counters of the summary. The driver
//! (`main.rs`) owns Zenoh, the clock and the files, and calls in with the time.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use mission::law::{Formation, Metrics, Vec3};
use mission::wire::{self, Body, Counters};
use mission::Mission;
use serde::Serialize;

use crate::link::{DelayQueue, LinkModel};
use crate::object::ElasticObject;
use crate::physics::Physics;
use crate::reach::{self, Progress};
use crate::rng::Rng;
use crate::sim::{watchdog_s, world_physics, STREAM_MOTION, STREAM_NET};

/// How many recent sensing publications per robot are remembered for latency matching.
const LATENCY_WINDOW: usize = 64;
/// At most this many latency samples are kept (a 100 Hz, 20-robot run of 10 min is 1.2 M).
const LATENCY_CAP: usize = 1 << 20;

#[derive(Clone, Copy, Debug)]
struct Cmd {
    tick: u64,
    vel: Vec3,
    at: f64,
}

/// A world event for `events.jsonl`.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldEvent {
    pub kind: &'static str,
    pub id: Option<u32>,
    /// A JSON object.
    pub detail: String,
}

/// A message the world must publish after `delay` seconds.
#[derive(Clone, Debug)]
pub struct Outgoing {
    pub id: u32,
    pub delay: f64,
    pub body: Body,
}

/// The record of one control sample.
#[derive(Clone, Debug)]
pub struct Sample {
    pub k: u64,
    pub t: f64,
    pub metrics: Metrics,
    pub target: usize,
    pub reached: Option<usize>,
    pub live: Vec<u32>,
    /// Whether the live sub-team is within tolerance of the active target.
    pub inside: bool,
}

/// Everything the world needs to continue a run after a crash: written (atomically, after the
/// records are synced) every few ticks, read by `sim-world --resume`.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct Checkpoint {
    /// The tick whose sample has NOT been recorded yet.
    pub k: u64,
    pub q: Vec<[f64; 3]>,
    pub progress: Progress,
    pub motion_rng: Rng,
    pub net_rng: Rng,
    pub counters: Counters,
    pub dropped_by_reason: BTreeMap<String, u64>,
    /// Robots live when the checkpoint was taken.
    pub live: Vec<u32>,
    /// Byte lengths of trajectory.csv and metrics.csv holding exactly the samples 0..k.
    pub trajectory_bytes: u64,
    pub metrics_bytes: u64,
    pub unix_ms: u64,
    pub lockstep: bool,
    pub full_duration: bool,
    /// The elastic object's particle positions and velocities, if the mission has one.
    #[serde(default)]
    pub object: Option<ObjectState>,
    /// Byte lengths of object.csv and object_metrics.csv at the checkpoint.
    #[serde(default)]
    pub object_bytes: Option<(u64, u64)>,
    /// The world outages so far (filled by the driver).
    #[serde(default)]
    pub outages: Vec<Outage>,
}

/// The elastic object's state in a checkpoint.
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
pub struct ObjectState {
    /// Particle positions.
    pub x: Vec<[f64; 3]>,
    /// Particle velocities.
    pub v: Vec<[f64; 3]>,
}

/// A period during which the world process was down.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct Outage {
    /// The last checkpoint before the crash (ms since the Unix epoch).
    pub last_checkpoint_unix_ms: u64,
    /// When the resumed world started (ms since the Unix epoch).
    pub resumed_unix_ms: u64,
    /// Upper bound of the outage (s): resume minus last checkpoint.
    pub duration_s: f64,
    /// The tick the run resumed from.
    pub resumed_at_k: u64,
}

/// The world's counters and measurements for `summary.json`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct WorldStats {
    pub counters: Counters,
    /// Dropped messages by reason.
    pub dropped_by_reason: BTreeMap<String, u64>,
    /// The latest counters each agent reported.
    pub agents: BTreeMap<u32, Counters>,
}

/// The networked world.
pub struct WorldCore {
    mission: Mission,
    physics: Physics,
    motion_rng: Rng,
    net_rng: Rng,
    link: LinkModel,
    q: Vec<Vec3>,
    /// Control tick k (the sample Q_k is the current state).
    k: u64,
    substeps: u32,
    tokens: BTreeSet<u32>,
    cmds: Vec<Option<Cmd>>,
    stopped: Vec<bool>,
    watchdog: f64,
    progress: Progress,
    tolerance: mission::Tolerance,
    size: f64,
    full: Formation,
    sub: (Vec<u32>, Option<Formation>),
    lockstep: bool,
    sent_at: Vec<VecDeque<(u64, f64)>>,
    latency: Vec<f64>,
    pub stats: WorldStats,
    delayed_cmds: DelayQueue<(u32, u64, Vec3)>,
    /// The elastic object the robots carry, stepped after them every tick exactly as in the
    /// centralized simulator.
    object: Option<ElasticObject>,
}

impl WorldCore {
    pub fn new(mission: Mission, lockstep: bool) -> WorldCore {
        let n = mission.n();
        let w = &mission.world;
        let (physics, substeps) = world_physics(&mission);
        let full = mission.formation();
        WorldCore {
            physics,
            motion_rng: Rng::stream(w.seed, STREAM_MOTION),
            net_rng: Rng::stream(w.seed, STREAM_NET),
            // Lockstep waits for every command anyway: network emulation would only slow it.
            link: if lockstep { LinkModel::ideal() } else { LinkModel::from_spec(w) },
            q: mission.start.clone(),
            k: 0,
            substeps,
            tokens: BTreeSet::new(),
            cmds: vec![None; n],
            stopped: vec![false; n],
            watchdog: watchdog_s(&mission),
            progress: Progress::new(mission.targets.len()),
            tolerance: mission.reach_tolerance(),
            size: reach::shape_size(&full),
            full,
            sub: (Vec::new(), None),
            lockstep,
            sent_at: vec![VecDeque::new(); n],
            latency: Vec::new(),
            stats: WorldStats::default(),
            delayed_cmds: DelayQueue::default(),
            object: mission.object.as_ref().map(|o| ElasticObject::from_spec(o, &mission.start)),
            mission,
        }
    }

    pub fn mission(&self) -> &Mission {
        &self.mission
    }
    pub fn positions(&self) -> &[Vec3] {
        &self.q
    }
    pub fn k(&self) -> u64 {
        self.k
    }
    /// Simulated time t = k · dt.
    pub fn time(&self) -> f64 {
        self.k as f64 * self.mission.dt()
    }
    pub fn progress(&self) -> &Progress {
        &self.progress
    }
    /// Robots whose liveliness token exists.
    pub fn tokens(&self) -> &BTreeSet<u32> {
        &self.tokens
    }
    /// Physics steps per control tick.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }
    /// The loop-latency samples (s) measured so far.
    pub fn latency(&self) -> &[f64] {
        &self.latency
    }

    /// The robots the world counts as live: a token, and not stopped by the watchdog.
    pub fn live(&self) -> Vec<u32> {
        self.tokens.iter().copied().filter(|&i| !self.stopped[i as usize]).collect()
    }

    /// A robot's liveliness token appeared or vanished.
    pub fn token(&mut self, id: u32, up: bool, events: &mut Vec<WorldEvent>) {
        if id as usize >= self.q.len() {
            return;
        }
        let changed = if up { self.tokens.insert(id) } else { self.tokens.remove(&id) };
        if changed {
            events.push(WorldEvent {
                kind: if up { "agent-up" } else { "agent-down" },
                id: Some(id),
                detail: "{}".into(),
            });
        }
    }

    /// Counts a message dropped for `reason`.
    pub fn drop_msg(&mut self, reason: &str) {
        self.stats.counters.dropped += 1;
        *self.stats.dropped_by_reason.entry(reason.to_string()).or_default() += 1;
    }

    /// A command arrived from robot `id` at `now`. Applies the emulated link (loss, delay).
    pub fn command_in(&mut self, now: f64, id: u32, tick: u64, vel: Vec3) {
        self.stats.counters.received += 1;
        match self.link.draw_ms(&mut self.net_rng) {
            None => self.drop_msg("emulated-loss"),
            Some(ms) if ms > 0.0 => {
                self.stats.counters.delayed += 1;
                self.delayed_cmds.push(now + ms / 1000.0, (id, tick, vel));
            }
            Some(_) => self.apply_command(now, id, tick, vel),
        }
    }

    /// Applies the delayed commands that are due.
    pub fn poll(&mut self, now: f64) {
        for (id, tick, vel) in self.delayed_cmds.pop_due(now) {
            self.apply_command(now, id, tick, vel);
        }
    }

    /// The state to checkpoint before recording sample k (the record lengths are the caller's).
    pub fn checkpoint(
        &self,
        trajectory_bytes: u64,
        metrics_bytes: u64,
        unix_ms: u64,
        full_duration: bool,
    ) -> Checkpoint {
        Checkpoint {
            k: self.k,
            q: self.q.iter().map(|p| wire::to_wire(*p)).collect(),
            progress: self.progress.clone(),
            motion_rng: self.motion_rng.clone(),
            net_rng: self.net_rng.clone(),
            counters: self.stats.counters,
            dropped_by_reason: self.stats.dropped_by_reason.clone(),
            live: self.live(),
            trajectory_bytes,
            metrics_bytes,
            unix_ms,
            lockstep: self.lockstep,
            full_duration,
            object: self.object.as_ref().map(|o| ObjectState {
                x: o.positions().iter().map(|p| wire::to_wire(*p)).collect(),
                v: o.velocities().iter().map(|p| wire::to_wire(*p)).collect(),
            }),
            object_bytes: None,
            outages: Vec::new(),
        }
    }

    /// Continues from a checkpoint (per-robot parameters follow from the seed, so they are not
    /// stored). Fails if the checkpoint does not fit the mission.
    pub fn restore(&mut self, c: &Checkpoint) -> Result<(), String> {
        if c.q.len() != self.q.len() {
            return Err(format!("checkpoint has {} robots, the mission {}", c.q.len(), self.q.len()));
        }
        if c.progress.reached_at.len() != self.mission.targets.len() || c.progress.active >= self.mission.targets.len()
        {
            return Err("checkpoint's targets do not match the mission".into());
        }
        if c.q.iter().flatten().any(|x| !x.is_finite()) {
            return Err("checkpoint holds a non-finite position".into());
        }
        self.k = c.k;
        self.q = c.q.iter().map(|p| wire::from_wire(*p)).collect();
        self.progress = c.progress.clone();
        self.motion_rng = c.motion_rng.clone();
        self.net_rng = c.net_rng.clone();
        self.stats.counters = c.counters;
        self.stats.dropped_by_reason = c.dropped_by_reason.clone();
        self.lockstep = c.lockstep;
        if let (Some(obj), Some(ObjectState { x, v })) = (self.object.as_mut(), &c.object) {
            if x.len() != obj.positions().len() || v.len() != x.len() {
                return Err("checkpoint's object does not match the mission's".into());
            }
            let x: Vec<Vec3> = x.iter().map(|p| wire::from_wire(*p)).collect();
            let v: Vec<Vec3> = v.iter().map(|p| wire::from_wire(*p)).collect();
            obj.set_state(&x, &v);
        }
        Ok(())
    }

    /// When the next delayed command is due.
    pub fn next_due(&self) -> Option<f64> {
        self.delayed_cmds.next_due()
    }

    fn apply_command(&mut self, now: f64, id: u32, tick: u64, vel: Vec3) {
        let i = id as usize;
        if self.cmds[i].is_some_and(|c| c.tick > tick) {
            return; // overtaken by a newer command
        }
        self.cmds[i] = Some(Cmd { tick, vel, at: now });
        if let Some(&(_, at)) = self.sent_at[i].iter().find(|(t, _)| *t == tick) {
            if self.latency.len() < LATENCY_CAP {
                self.latency.push(now - at);
            }
        }
    }

    /// Agent `id` reported its counters.
    pub fn agent_stats(&mut self, id: u32, c: Counters) {
        self.stats.agents.insert(id, c);
    }

    /// Measures the current sample Q_k on the live sub-team against the active target, and
    /// advances the target sequence.
    pub fn sample(&mut self) -> Sample {
        let live = self.live();
        if live != self.sub.0 {
            let ids: Vec<usize> = live.iter().map(|&i| i as usize).collect();
            let f = Formation::sub_team(self.mission.dim, &self.mission.shape, &ids).ok();
            self.sub = (live.clone(), f);
        }
        let target = self.progress.active;
        let spec = self.mission.targets[target];
        let t = self.time();
        let (metrics, inside) = match &self.sub.1 {
            Some(f) if live.len() < self.q.len() => {
                let q: Vec<Vec3> = live.iter().map(|&i| self.q[i as usize]).collect();
                let m = f.snapshot(&q, &spec.target).metrics(&q);
                (m, reach::within(&m, q.len(), self.size, &spec, &self.tolerance))
            }
            _ => {
                let m = self.full.snapshot(&self.q, &spec.target).metrics(&self.q);
                let inside =
                    live.len() == self.q.len() && reach::within(&m, self.q.len(), self.size, &spec, &self.tolerance);
                (m, inside)
            }
        };
        let reached = self.progress.observe(t, inside, &self.mission.targets);
        Sample { k: self.k, t, metrics, target, reached, live, inside }
    }

    /// The sensing messages of tick k for every robot, with their emulated delays (lost ones
    /// are counted and left out). `now` is when they are handed to the network.
    pub fn sensing(&mut self, now: f64) -> Vec<Outgoing> {
        let members = self.live();
        let mut out = Vec::with_capacity(self.q.len());
        for i in 0..self.q.len() {
            let pos = self.physics.sense(self.q[i], &mut self.motion_rng);
            let fate = self.link.draw_ms(&mut self.net_rng);
            let Some(ms) = fate else {
                self.drop_msg("emulated-loss");
                continue;
            };
            if ms > 0.0 {
                self.stats.counters.delayed += 1;
            }
            let sent = &mut self.sent_at[i];
            sent.push_back((self.k, now + ms / 1000.0));
            if sent.len() > LATENCY_WINDOW {
                sent.pop_front();
            }
            out.push(Outgoing {
                id: i as u32,
                delay: ms / 1000.0,
                body: Body::Sensed {
                    id: i as u32,
                    tick: self.k,
                    t: self.time(),
                    pos: wire::to_wire(pos),
                    target: self.progress.active as u32,
                    lockstep: self.lockstep,
                    members: members.clone(),
                },
            });
        }
        self.stats.counters.sent += out.len() as u64;
        out
    }

    /// Lockstep: whether every live robot's command for tick k is in.
    pub fn lockstep_ready(&self, members: &[u32]) -> bool {
        members.iter().all(|&i| self.cmds[i as usize].is_some_and(|c| c.tick == self.k))
    }

    /// Integrates one control tick (ZOH on each robot's last command, watchdog applied at
    /// `now`) and advances k. Watchdog stops and resumes are appended to `events`.
    pub fn step(&mut self, now: f64, events: &mut Vec<WorldEvent>) {
        let dt = self.mission.dt();
        let n = self.q.len();
        let mut u = vec![Vec3::zeros(); n];
        for (i, ui) in u.iter_mut().enumerate() {
            // In lockstep the world waits for commands, so wall-clock staleness means nothing.
            let fresh = self.cmds[i].filter(|c| self.lockstep || now - c.at <= self.watchdog);
            match fresh {
                Some(c) => {
                    *ui = c.vel;
                    if self.stopped[i] {
                        self.stopped[i] = false;
                        events.push(WorldEvent { kind: "watchdog-resume", id: Some(i as u32), detail: "{}".into() });
                    }
                }
                None => {
                    if self.cmds[i].is_some() && !self.stopped[i] {
                        self.stopped[i] = true;
                        let age = self.cmds[i].map(|c| now - c.at).unwrap_or(f64::NAN);
                        events.push(WorldEvent {
                            kind: "watchdog-stop",
                            id: Some(i as u32),
                            detail: format!("{{\"command_age_s\":{age}}}"),
                        });
                    }
                }
            }
        }
        if self.substeps == 1 && self.mission.world.is_ideal() {
            // Exactly the arithmetic of the centralized simulator: Q_{k+1} = Q_k + dt·U.
            for (q, ui) in self.q.iter_mut().zip(&u) {
                *q += *ui * dt;
            }
        } else {
            let h = dt / self.substeps as f64;
            for _ in 0..self.substeps {
                for (i, (q, ui)) in self.q.iter_mut().zip(&u).enumerate() {
                    *q += self.physics.velocity(i, *ui, &mut self.motion_rng) * h;
                }
            }
        }
        if let Some(obj) = self.object.as_mut() {
            obj.step(&self.q, dt);
        }
        self.k += 1;
    }

    /// The elastic object, if the mission carries one.
    pub fn object(&self) -> Option<&ElasticObject> {
        self.object.as_ref()
    }
}

/// p-th percentile (0..=100) of `xs` by nearest rank, or NaN when empty.
pub fn percentile(xs: &[f64], p: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}
