//! The centralized, in-process simulator: the sampled-data system of the paper, optionally with
//! the `[world]` perturbations applied deterministically (delays in whole ticks, losses and
//! noise from the seeded generator).
//!
//! Ideal world: the command is computed from the sample Q_k and held over the tick,
//! `Q_{k+1} = Q_k + dt · U(Q_k)`, dt = 1/rate_hz, for k = 0..round(duration_s · rate_hz).
//!
//! Perturbed world: each robot's controller sees only what reached it — its own sensed
//! position (world → robot link) and its peers' broadcasts (robot → robot links) — and the
//! world executes the last command that reached it (robot → world link), through the robot's
//! actuation perturbations, integrated at the physics rate. This mirrors the networked runtime
//! message for message.

use std::path::Path;
use std::time::Instant;

use mission::law::{Formation, KrickSums, Metrics, Vec3};
use mission::Mission;

use crate::link::{LinkModel, TickChannel};
use crate::object::{ElasticObject, ObjectDeformation};
use crate::physics::Physics;
use crate::reach::{self, Progress};
use crate::record::{self, Recorder, SimSummary};
use crate::rng::Rng;

/// Random streams of a world, one per purpose, so that e.g. adding sensing noise does not
/// change which messages are lost. The centralized simulator and the networked world must use
/// the same ones: lockstep runs reproduce the simulator's perturbed runs draw for draw.
pub(crate) const STREAM_PARAMS: u64 = 1;
pub(crate) const STREAM_MOTION: u64 = 2;
pub(crate) const STREAM_NET: u64 = 3;

/// The per-robot physics (drawn from the seed's parameter stream) and the number of physics
/// steps per control tick: the set-up both worlds share.
pub(crate) fn world_physics(mission: &Mission) -> (Physics, u32) {
    let w = &mission.world;
    let mut params_rng = Rng::stream(w.seed, STREAM_PARAMS);
    let physics = Physics::new(w, mission.dim, mission.n(), &mut params_rng);
    let substeps = match w.physics_hz {
        Some(hz) => ((hz / mission.rate_hz).round() as u32).max(1),
        None => 1,
    };
    (physics, substeps)
}

/// The default command watchdog: 5 control periods, but at least 100 ms (a robot on a 1 kHz
/// loop must not be stopped by one scheduling hiccup of a shared machine).
pub fn watchdog_s(mission: &Mission) -> f64 {
    match mission.world.watchdog_ms {
        Some(ms) => ms / 1000.0,
        None => (5.0 * mission.dt()).max(0.1),
    }
}

/// What a robot's controller knows in the perturbed world.
#[derive(Clone, Debug)]
struct Net {
    link: LinkModel,
    /// known[i][j]: robot i's latest (stamp, position) of robot j.
    known: Vec<Vec<Option<(u64, Vec3)>>>,
    /// The active target as robot i last heard it from the world.
    known_target: Vec<usize>,
    sense: Vec<TickChannel<(u64, Vec3, usize)>>,
    peer: Vec<TickChannel<(usize, u64, Vec3)>>,
    cmd: Vec<TickChannel<(u64, Vec3)>>,
    /// The command the world executes for each robot, with the tick it was computed at.
    last_cmd: Vec<Option<(u64, Vec3)>>,
    /// The tick each robot's last command arrived at the world.
    last_rx: Vec<Option<u64>>,
    rng: Rng,
}

/// One sample of the run, as recorded.
#[derive(Clone, Debug)]
pub struct Sample {
    pub k: u64,
    pub t: f64,
    pub metrics: Metrics,
    /// Active target when the sample was taken.
    pub target: usize,
    /// `Some(j)` if target j was reached at this sample.
    pub reached: Option<usize>,
}

/// A centralized simulation, stepped one control tick at a time.
pub struct Simulation {
    mission: Mission,
    formation: Formation,
    physics: Physics,
    motion_rng: Rng,
    q: Vec<Vec3>,
    k: u64,
    progress: Progress,
    size: f64,
    tolerance: mission::Tolerance,
    substeps: u32,
    watchdog_ticks: u64,
    net: Option<Net>,
    u: Vec<Vec3>,
    /// The mission's elastic object, stepped after the robots every tick (its grasped particles
    /// follow their robots). `None` leaves the simulation exactly as without objects.
    object: Option<ElasticObject>,
}

impl Simulation {
    pub fn new(mission: &Mission) -> Simulation {
        let n = mission.n();
        let w = &mission.world;
        let (physics, substeps) = world_physics(mission);
        let formation = mission.formation();
        let watchdog_ticks = (watchdog_s(mission) / mission.dt()).ceil() as u64;
        let net = (!w.is_ideal()).then(|| Net {
            link: LinkModel::from_spec(w),
            known: vec![vec![None; n]; n],
            known_target: vec![0; n],
            sense: (0..n).map(|_| TickChannel::default()).collect(),
            peer: (0..n).map(|_| TickChannel::default()).collect(),
            cmd: (0..n).map(|_| TickChannel::default()).collect(),
            last_cmd: vec![None; n],
            last_rx: vec![None; n],
            rng: Rng::stream(w.seed, STREAM_NET),
        });
        Simulation {
            size: reach::shape_size(&formation),
            tolerance: mission.reach_tolerance(),
            formation,
            physics,
            motion_rng: Rng::stream(w.seed, STREAM_MOTION),
            q: mission.start.clone(),
            k: 0,
            progress: Progress::new(mission.targets.len()),
            substeps,
            watchdog_ticks,
            net,
            u: Vec::with_capacity(n),
            object: mission.object.as_ref().map(|o| ElasticObject::from_spec(o, &mission.start)),
            mission: mission.clone(),
        }
    }

    /// The elastic object, if the mission carries one.
    pub fn object(&self) -> Option<&ElasticObject> {
        self.object.as_ref()
    }

    /// Replaces (or removes) the elastic object, e.g. one built by an experiment.
    pub fn set_object(&mut self, object: Option<ElasticObject>) {
        self.object = object;
    }

    /// γ_obj of the object against its rest shape, if there is an object.
    pub fn object_deformation(&self) -> Option<ObjectDeformation> {
        self.object.as_ref().map(ElasticObject::deformation)
    }

    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// True positions Q_k.
    pub fn positions(&self) -> &[Vec3] {
        &self.q
    }

    /// Overwrites the true positions (experiments that script the robots, e.g. bending a bar).
    pub fn set_positions(&mut self, q: &[Vec3]) {
        self.q.copy_from_slice(q);
    }

    /// The control step index k.
    pub fn k(&self) -> u64 {
        self.k
    }

    /// t = k · dt.
    pub fn time(&self) -> f64 {
        self.k as f64 * self.mission.dt()
    }

    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    pub fn physics(&self) -> &Physics {
        &self.physics
    }

    /// The commands executed in the last step (true velocities are these through the physics).
    pub fn last_commands(&self) -> &[Vec3] {
        &self.u
    }

    /// Measures the current sample against the active target and advances the target sequence.
    /// Call once per step, before [`Simulation::step`].
    pub fn observe(&mut self) -> Sample {
        let target = self.progress.active;
        let spec = &self.mission.targets[target];
        let s = self.formation.snapshot(&self.q, &spec.target);
        let metrics = s.metrics(&self.q);
        let t = self.time();
        let inside = reach::within(&metrics, self.q.len(), self.size, spec, &self.tolerance);
        let reached = self.progress.observe(t, inside, &self.mission.targets);
        Sample { k: self.k, t, metrics, target, reached }
    }

    /// Advances one control tick: Q_k → Q_{k+1}.
    pub fn step(&mut self) {
        let dt = self.mission.dt();
        let target = self.mission.targets[self.progress.active].target;
        match &mut self.net {
            None => {
                // The ideal sampled-data system, computed exactly as U(Q_k) held over dt. The
                // physics is skipped only when it is the identity (no perturbation at all), so
                // this is the same arithmetic as the perturbed path with a perfect world.
                self.mission.controller.commands(&self.formation, &target, &self.q, &mut self.u);
                if self.substeps == 1 {
                    for (q, u) in self.q.iter_mut().zip(&self.u) {
                        *q += *u * dt;
                    }
                } else {
                    integrate(&self.physics, &mut self.motion_rng, &mut self.q, &self.u, dt, self.substeps);
                }
            }
            Some(net) => {
                let k = self.k;
                let n = self.q.len();
                let link = net.link;
                // 1. The world senses every robot and sends each its own position.
                for i in 0..n {
                    let sensed = self.physics.sense(self.q[i], &mut self.motion_rng);
                    net.sense[i].send(&link, dt, k, (k, sensed, self.progress.active), &mut net.rng);
                }
                // 2. Robots take in their sensing and broadcast it to their peers.
                for i in 0..n {
                    for (stamp, p, tgt) in net.sense[i].deliver(k) {
                        if newer(&net.known[i][i], stamp) {
                            net.known[i][i] = Some((stamp, p));
                            net.known_target[i] = tgt;
                        }
                    }
                }
                for j in 0..n {
                    if let Some((stamp, p)) = net.known[j][j] {
                        for i in (0..n).filter(|&i| i != j) {
                            net.peer[i].send(&link, dt, k, (j, stamp, p), &mut net.rng);
                        }
                    }
                }
                // 3. Each robot computes its own column from its own table.
                for i in 0..n {
                    for (j, stamp, p) in net.peer[i].deliver(k) {
                        if newer(&net.known[i][j], stamp) {
                            net.known[i][j] = Some((stamp, p));
                        }
                    }
                    let table: Option<Vec<Vec3>> = net.known[i].iter().map(|e| e.map(|(_, p)| p)).collect();
                    // A robot that has not yet heard from every peer holds still.
                    if let Some(table) = table {
                        let tgt = self.mission.targets[net.known_target[i]].target;
                        let s = self.formation.snapshot(&table, &tgt);
                        let ctl = &self.mission.controller;
                        let ks = ctl.needs_krick_sums().then(|| KrickSums::new(&self.formation, &s, &table));
                        let u = ctl.command(&s, ks.as_ref(), i, table[i]);
                        net.cmd[i].send(&link, dt, k, (k, u), &mut net.rng);
                    }
                }
                // 4. The world executes the freshest command that reached it, or stops a robot
                //    whose commands went stale (the watchdog).
                self.u.clear();
                for i in 0..n {
                    for (stamp, u) in net.cmd[i].deliver(k) {
                        if newer(&net.last_cmd[i], stamp) {
                            net.last_cmd[i] = Some((stamp, u));
                            net.last_rx[i] = Some(k);
                        }
                    }
                    // Staleness counts from the command's arrival, as the networked world's
                    // watchdog does: a long but steady delay is not a dead robot.
                    let u = match (net.last_cmd[i], net.last_rx[i]) {
                        (Some((_, u)), Some(rx)) if k - rx <= self.watchdog_ticks => u,
                        _ => Vec3::zeros(),
                    };
                    self.u.push(u);
                }
                integrate(&self.physics, &mut self.motion_rng, &mut self.q, &self.u, dt, self.substeps);
            }
        }
        // The object moves after the robots: its grasped particles take the robots' new
        // positions, the free ones follow by shape matching over the same tick.
        if let Some(obj) = self.object.as_mut() {
            obj.step(&self.q, dt);
        }
        self.k += 1;
    }
}

fn newer(entry: &Option<(u64, Vec3)>, stamp: u64) -> bool {
    entry.is_none_or(|(s, _)| stamp > s)
}

/// Integrates q̇_i = physics(u_i) over dt in `substeps` equal steps, commands held (ZOH).
fn integrate(physics: &Physics, rng: &mut Rng, q: &mut [Vec3], u: &[Vec3], dt: f64, substeps: u32) {
    let h = dt / substeps as f64;
    for _ in 0..substeps {
        for (i, (qi, ui)) in q.iter_mut().zip(u).enumerate() {
            *qi += physics.velocity(i, *ui, rng) * h;
        }
    }
}

/// Runs a mission for its whole duration, writing the records into `out` when given.
pub fn simulate(mission: &Mission, out: Option<&Path>) -> std::io::Result<SimSummary> {
    let started = Instant::now();
    let mut sim = Simulation::new(mission);
    let mut rec = out.map(|d| Recorder::create(d, mission.dim)).transpose()?;
    let mut obj_rec = match (out, sim.object()) {
        (Some(d), Some(_)) => Some(ObjectRecorder::create(d)?),
        _ => None,
    };
    let steps = mission.steps();
    let mut last = None;
    for k in 0..=steps {
        let sample = sim.observe();
        if let Some(r) = rec.as_mut() {
            r.positions(sample.t, sim.positions())?;
            r.metrics(sample.t, &sample.metrics, sample.target)?;
        }
        if let (Some(r), Some(obj)) = (obj_rec.as_mut(), sim.object()) {
            r.sample(sample.t, obj)?;
        }
        last = Some(sample.metrics);
        if k < steps {
            sim.step();
        }
    }
    let summary = SimSummary {
        mission: mission.name.clone(),
        law: mission.controller.law.name().to_string(),
        n: mission.n(),
        dim: mission.dim.n(),
        steps,
        dt: mission.dt(),
        converged: sim.progress.done(),
        targets: sim.progress.outcomes(),
        final_errors: record::FinalErrors::from(&last.expect("at least one sample")),
        wall_time_s: started.elapsed().as_secs_f64(),
    };
    if let (Some(r), Some(dir)) = (rec.as_mut(), out) {
        r.flush()?;
        if let Some(o) = obj_rec.as_mut() {
            o.flush()?;
        }
        record::write_json_atomic(&dir.join("summary.json"), &summary)?;
    }
    Ok(summary)
}

/// Header of `object.csv`: one row per particle per sample.
pub const OBJECT_HEADER: &str = "t,particle,x,y";
/// Header of `object_metrics.csv`: γ_obj with the similarity and with the rotation only.
pub const OBJECT_METRICS_HEADER: &str = "t,gamma_obj,gamma_obj_rot";

/// Writes the object's records beside `trajectory.csv`: `object.csv` and `object_metrics.csv`
/// (separate files, so the robot records keep their format whether or not there is an object).
pub struct ObjectRecorder {
    particles: std::io::BufWriter<std::fs::File>,
    metrics: std::io::BufWriter<std::fs::File>,
    line: String,
}

impl ObjectRecorder {
    pub fn create(dir: &Path) -> std::io::Result<ObjectRecorder> {
        use std::io::Write as _;
        std::fs::create_dir_all(dir)?;
        let mut particles = std::io::BufWriter::new(std::fs::File::create(dir.join("object.csv"))?);
        let mut metrics = std::io::BufWriter::new(std::fs::File::create(dir.join("object_metrics.csv"))?);
        writeln!(particles, "{OBJECT_HEADER}")?;
        writeln!(metrics, "{OBJECT_METRICS_HEADER}")?;
        Ok(ObjectRecorder { particles, metrics, line: String::new() })
    }

    /// Opens existing object records for appending (a resumed run).
    pub fn append(dir: &Path) -> std::io::Result<ObjectRecorder> {
        let open = |name: &str| std::fs::OpenOptions::new().append(true).open(dir.join(name));
        Ok(ObjectRecorder {
            particles: std::io::BufWriter::new(open("object.csv")?),
            metrics: std::io::BufWriter::new(open("object_metrics.csv")?),
            line: String::new(),
        })
    }

    /// Byte lengths of object.csv and object_metrics.csv as flushed so far (synced to disk).
    pub fn sync_lengths(&mut self) -> std::io::Result<(u64, u64)> {
        self.flush()?;
        self.particles.get_ref().sync_data()?;
        self.metrics.get_ref().sync_data()?;
        Ok((self.particles.get_ref().metadata()?.len(), self.metrics.get_ref().metadata()?.len()))
    }

    pub fn sample(&mut self, t: f64, obj: &ElasticObject) -> std::io::Result<()> {
        use std::fmt::Write as _;
        use std::io::Write as _;
        for (i, p) in obj.positions().iter().enumerate() {
            self.line.clear();
            let _ = writeln!(self.line, "{t},{i},{},{}", p.x, p.y);
            self.particles.write_all(self.line.as_bytes())?;
        }
        let d = obj.deformation();
        self.line.clear();
        let _ = writeln!(self.line, "{t},{},{}", d.gamma, d.gamma_rot);
        self.metrics.write_all(self.line.as_bytes())
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        use std::io::Write as _;
        self.particles.flush()?;
        self.metrics.flush()
    }
}
