//! The simulator behind `mission simulate` and the experiments, stepped one control tick at a
//! time.
//!
//! An ideal mission (no `[world]` perturbation, no fault) runs the paper's closed form: the
//! command is computed from the sample Q_k and held over the tick,
//! `Q_{k+1} = Q_k + dt · U(Q_k)`, dt = 1/rate_hz, for k = 0..round(duration_s · rate_hz).
//!
//! Anything else runs the real world node and the real agent nodes on the deterministic
//! in-process network of [`crate::team`]: each robot's controller sees only what reached it,
//! and delay, dropout, faults and membership follow the runtime's own code. With perfect links
//! the team runs in lockstep — the same numbers as `mission run --lockstep` —, with delay or
//! dropout it runs free-running on the virtual clock (lockstep refuses those).
//!
//! The library reads no clock: [`simulate_as`] is given the wall clock for `wall_time_s`.

use std::path::Path;

use mission::law::{Formation, Vec3};
use mission::Mission;

use crate::node::Output;
use crate::object::{ElasticObject, ObjectDeformation};
use crate::reach::{Progress, Reach, Sample};
use crate::records::write::{Format, ObjectSample, Record, Records, Writer};
use crate::summary::{FinalErrors, Mode, SafetyFilter, Summary};
use crate::team::{Team, TeamError};
use crate::world::World;

/// The closed form of the ideal sampled-data system.
struct Closed {
    mission: Mission,
    formation: Formation,
    world: World,
    reach: Reach,
    all: Vec<u32>,
    u: Vec<Vec3>,
}

enum Engine {
    Closed(Box<Closed>),
    Team { team: Box<Team>, lockstep: bool },
}

/// A simulation, stepped one control tick at a time.
pub struct Simulation {
    engine: Engine,
}

impl Simulation {
    /// The closed form for an ideal mission, the team of nodes otherwise (lockstep unless the
    /// links are perturbed). A safety filter is the agents' (`[safety]`): a mission with one on
    /// runs the nodes, and so does a ROS 2 mission (`[robots] kind = "ros2"`), free-running
    /// over the ROS 2 path as its robots run (issue 33). Fails on a fault schedule the
    /// simulator cannot run (a world crash).
    pub fn new(mission: &Mission) -> Result<Simulation, TeamError> {
        if mission.robots.is_some() {
            Simulation::team(mission, false)
        } else if mission.world.is_ideal() && mission.faults.is_empty() && mission.filter().is_none() {
            Ok(Simulation::closed_form(mission))
        } else {
            Simulation::team(mission, mission.world.is_link_ideal())
        }
    }

    /// The paper's closed form, whatever the mission's perturbations (they are applied by the
    /// world model; only the controller sees the true positions).
    pub fn closed_form(mission: &Mission) -> Simulation {
        let n = mission.n();
        Simulation {
            engine: Engine::Closed(Box::new(Closed {
                formation: mission.formation(),
                world: World::new(mission),
                reach: Reach::new(mission),
                all: (0..n as u32).collect(),
                u: Vec::with_capacity(n),
                mission: mission.clone(),
            })),
        }
    }

    /// The world and agent nodes on the in-process network.
    pub fn team(mission: &Mission, lockstep: bool) -> Result<Simulation, TeamError> {
        let team = Box::new(Team::new(mission, lockstep)?);
        Ok(Simulation { engine: Engine::Team { team, lockstep } })
    }

    pub fn mission(&self) -> &Mission {
        match &self.engine {
            Engine::Closed(c) => &c.mission,
            Engine::Team { team, .. } => team.mission(),
        }
    }

    /// The world model being stepped (its positions, the unicycles' headings).
    pub fn world(&self) -> &World {
        match &self.engine {
            Engine::Closed(c) => &c.world,
            Engine::Team { team, .. } => team.world().world(),
        }
    }

    /// How it runs.
    pub fn mode(&self) -> Mode {
        match &self.engine {
            Engine::Closed(_) => Mode::Ideal,
            Engine::Team { lockstep: true, .. } => Mode::Lockstep,
            Engine::Team { .. } => Mode::FreeRunning,
        }
    }

    /// True positions Q_k.
    pub fn positions(&self) -> &[Vec3] {
        self.world().positions()
    }

    /// The control step index k.
    pub fn k(&self) -> u64 {
        self.world().k()
    }

    /// t = k · dt.
    pub fn time(&self) -> f64 {
        self.world().time()
    }

    /// The elastic object, if the mission carries one.
    pub fn object(&self) -> Option<&ElasticObject> {
        self.world().object()
    }

    /// Replaces (or removes) the elastic object, e.g. one built by an experiment. Call before
    /// the first step.
    pub fn set_object(&mut self, object: Option<ElasticObject>) {
        match &mut self.engine {
            Engine::Closed(c) => c.world.set_object(object),
            Engine::Team { team, .. } => team.set_object(object),
        }
    }

    /// γ_obj of the object against its rest shape, if there is an object.
    pub fn object_deformation(&self) -> Option<ObjectDeformation> {
        self.object().map(ElasticObject::deformation)
    }

    pub fn progress(&self) -> &Progress {
        match &self.engine {
            Engine::Closed(c) => c.reach.progress(),
            Engine::Team { team, .. } => team.world().progress(),
        }
    }

    /// The team of nodes, on that path.
    pub fn team_mut(&mut self) -> Option<&mut Team> {
        match &mut self.engine {
            Engine::Team { team, .. } => Some(team),
            Engine::Closed(_) => None,
        }
    }

    /// The closed form's contact measurement since the last call (the team's world node takes
    /// its own, and records its changes as events): the smallest gap of the tick.
    fn take_contacts(&mut self) -> Option<f64> {
        match &mut self.engine {
            Engine::Closed(c) => c.world.contacts_mut().map(|m| m.take().0),
            Engine::Team { .. } => None,
        }
    }

    /// Measures the current sample against the active target and advances the target sequence.
    /// Call once per step, before [`Simulation::step`].
    pub fn observe(&mut self) -> Sample {
        match &mut self.engine {
            Engine::Closed(c) => c.reach.sample(c.world.k(), c.world.time(), c.world.positions(), &c.all),
            Engine::Team { team, .. } => {
                // Stepping, the outputs are for `simulate`: the world node measured tick k when
                // it began it.
                while team.poll_output().is_some() {}
                team.world().sample().cloned().expect("the world samples every tick it begins")
            }
        }
    }

    /// Advances one control tick: Q_k → Q_{k+1}.
    pub fn step(&mut self) {
        match &mut self.engine {
            Engine::Closed(c) => {
                let target = c.reach.active_target().target;
                c.mission.controller.commands(&c.formation, &target, c.world.positions(), &mut c.u);
                c.world.step(&c.u);
            }
            Engine::Team { team, .. } => {
                team.step();
            }
        }
    }
}

/// Runs a mission for its whole duration, writing the records (and, for the team of nodes,
/// `events.jsonl`) into `out` when given. No clock is given: `wall_time_s` is 0.
pub fn simulate(mission: &Mission, out: Option<&Path>) -> Result<Summary, SimulateError> {
    simulate_as(mission, out, &SimOptions::default(), &|| 0.0)
}

/// How [`simulate_as`] runs a mission. None of it changes what is simulated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SimOptions {
    /// Run the team of nodes free-running (as `mission run` does by default), even with
    /// perfect links or an ideal world.
    pub free_running: bool,
    /// Threads stepping the team's agents (1: the caller's alone; the records are the same).
    pub threads: usize,
    /// Write the positions of every `every`-th tick only (and of the last), for big teams;
    /// the metrics keep every tick.
    pub every: u64,
}

impl Default for SimOptions {
    fn default() -> SimOptions {
        SimOptions { free_running: false, threads: 1, every: 1 }
    }
}

/// [`simulate`] as `opts` say; `wall_clock` (seconds, any origin) measures `wall_time_s`.
pub fn simulate_as(
    mission: &Mission,
    out: Option<&Path>,
    opts: &SimOptions,
    wall_clock: &dyn Fn() -> f64,
) -> Result<Summary, SimulateError> {
    simulate_watched(mission, out, opts, wall_clock, &mut |_| {})
}

/// [`simulate_as`], telling `on_sample` the tick of every sample as it is recorded (a long
/// run's progress: `mission simulate`'s bar).
pub fn simulate_watched(
    mission: &Mission,
    out: Option<&Path>,
    opts: &SimOptions,
    wall_clock: &dyn Fn() -> f64,
    on_sample: &mut dyn FnMut(u64),
) -> Result<Summary, SimulateError> {
    run(mission, out, opts, wall_clock, None, on_sample).map(|(summary, _)| summary)
}

/// Where a simulation's wall time went (`mission bench --simulate`, issue 35): inside the
/// agents' and the world's nodes, writing the records, and the rest — the team's bus. The
/// closed form has no nodes: its stepping is all `world_s`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Breakdown {
    pub total_s: f64,
    pub agents_s: f64,
    pub world_s: f64,
    pub records_s: f64,
}

impl Breakdown {
    /// What is neither the nodes nor the records: the bus's routing, batching and timers.
    pub fn bus_s(&self) -> f64 {
        (self.total_s - self.agents_s - self.world_s - self.records_s).max(0.0)
    }
}

/// [`simulate_as`], measuring by `clock` where the time goes (each measured span costs two
/// readings of it: a little of the total is the measuring).
pub fn simulate_profiled(
    mission: &Mission,
    out: Option<&Path>,
    opts: &SimOptions,
    clock: fn() -> f64,
) -> Result<(Summary, Breakdown), SimulateError> {
    run(mission, out, opts, &clock, Some(clock), &mut |_| {}).map(|(summary, b)| (summary, b.unwrap_or_default()))
}

fn run(
    mission: &Mission,
    out: Option<&Path>,
    opts: &SimOptions,
    wall_clock: &dyn Fn() -> f64,
    profile: Option<fn() -> f64>,
    on_sample: &mut dyn FnMut(u64),
) -> Result<(Summary, Option<Breakdown>), SimulateError> {
    let started = wall_clock();
    let mut sim = if opts.free_running { Simulation::team(mission, false)? } else { Simulation::new(mission)? };
    if let Some(team) = sim.team_mut() {
        team.set_threads(opts.threads);
        if let Some(clock) = profile {
            team.profile(clock);
        }
    }
    // Time spent writing records, when profiling.
    let mut records_s = 0.0;
    let mark = || profile.map(|c| c());
    let mut book = |from: Option<f64>| {
        if let (Some(c), Some(from)) = (profile, from) {
            records_s += c() - from;
        }
    };
    let (every, last) = (opts.every.max(1), mission.steps());
    let thin = |k: u64| !k.is_multiple_of(every) && k < last;
    let io = |source| SimulateError::Io { dir: out.map(Path::to_path_buf).unwrap_or_default(), source };
    // The rows are formatted on a thread of their own, but when profiling, where their cost
    // is measured on the stepping thread.
    let mut records = match out {
        Some(d) => {
            let r = Records::create(d, Format::of(mission), mission.object.is_some(), sim.mode() != Mode::Ideal);
            Some(Writer::new(r.map_err(io)?, profile.is_none()).map_err(io)?)
        }
        None => None,
    };
    let mode = sim.mode();
    let mut summary = match &mut sim.engine {
        Engine::Closed(_) => {
            let steps = mission.steps();
            let mut last = None;
            for k in 0..=steps {
                let sample = sim.observe();
                on_sample(k);
                if let Some(r) = records.as_mut() {
                    let object =
                        sim.object().map(|o| ObjectSample { x: o.positions().to_vec(), deformation: o.deformation() });
                    let min_gap = sim.take_contacts();
                    let w = sim.world();
                    let (q, headings) = (w.positions().to_vec(), w.headings().to_vec());
                    let rec = Box::new(Record { sample: sample.clone(), q, headings, min_gap, object });
                    let t0 = mark();
                    r.write(rec, thin(k)).map_err(io)?;
                    book(t0);
                } else {
                    sim.take_contacts();
                }
                last = Some(sample);
                if k < steps {
                    sim.step();
                }
            }
            let last = last.expect("at least one sample");
            Summary {
                mission: mission.name.clone(),
                law: mission.controller.law.name().to_string(),
                n: mission.n(),
                dim: mission.dim.n(),
                mode,
                converged: sim.progress().done(),
                interrupted: false,
                targets: sim.progress().outcomes(),
                final_errors: FinalErrors::from(&last.metrics),
                final_live: last.live,
                no_pose: Vec::new(),
                steps,
                dt: mission.dt(),
                sim_time_s: last.t,
                wall_time_s: 0.0,
                startup_s: None,
                messages: Default::default(),
                outages: Vec::new(),
                loop_latency_ms: None,
                faults: Vec::new(),
                faults_not_applied: Vec::new(),
                security: None,
                min_gap_m: sim.world().contacts().map(|c| c.min_gap()),
                contacts: sim.world().contacts().map(|c| c.count()),
                safety: SafetyFilter::of(mission),
            }
        }
        Engine::Team { team, .. } => {
            let mut done = None;
            loop {
                while let Some(o) = team.poll_output() {
                    match o {
                        Output::Record(r) => {
                            on_sample(r.sample.k);
                            if let Some(w) = records.as_mut() {
                                let (t0, thin) = (mark(), thin(r.sample.k));
                                w.write(r, thin).map_err(io)?;
                                book(t0);
                            }
                        }
                        Output::Event(e) => {
                            if let Some(w) = records.as_mut() {
                                let t0 = mark();
                                w.event(e).map_err(io)?;
                                book(t0);
                            }
                        }
                        Output::Done(s) => done = Some(*s),
                        Output::Checkpoint(_) | Output::Status(_) | Output::Fault(_) => {}
                    }
                }
                if done.is_some() {
                    break;
                }
                team.step();
            }
            // The world's summary is whole: its fault reports included.
            done.expect("the world ends every run with its summary")
        }
    };
    // The rows all written before the clock is read: they are part of the run.
    let t0 = mark();
    let records = records.map(Writer::close).transpose().map_err(io)?;
    summary.wall_time_s = wall_clock() - started;
    if let Some(mut r) = records {
        r.finish(&summary).map_err(io)?;
    }
    book(t0);
    let breakdown = profile.map(|clock| {
        let total_s = clock() - started;
        match sim.team_mut().and_then(|t| t.spent()) {
            Some(spent) => Breakdown { total_s, agents_s: spent.agents_s, world_s: spent.world_s, records_s },
            None => Breakdown { total_s, agents_s: 0.0, world_s: total_s - records_s, records_s },
        }
    });
    Ok((summary, breakdown))
}

/// Why [`simulate`] failed.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// The mission cannot be simulated (its user's to fix).
    #[error(transparent)]
    Mission(#[from] TeamError),
    #[error("writing the records into {}: {source}", dir.display())]
    Io {
        dir: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
}
