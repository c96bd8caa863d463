//! The world node, sans I/O: the whole protocol of the world process as a state machine in
//! the shape of quinn-proto's `Connection`. The `sim-world` binary's driver and the
//! simulator's in-process network ([`crate::team`]) run this same code.
//!
//! The contract:
//! - feed it with [`WorldNode::handle`] (bytes received on a key, a liveliness change, or a
//!   message already typed by an in-process network) and [`WorldNode::handle_timeout`];
//! - then drain [`WorldNode::poll_transmit`] (what to publish, on which topic) and
//!   [`WorldNode::poll_output`] (records, events, checkpoints, status lines, the summary)
//!   until both say `None`;
//! - then sleep until [`WorldNode::poll_timeout`] or the next input. Only `handle`,
//!   `handle_timeout` and [`WorldNode::interrupt`] change that answer; spurious wake-ups
//!   are harmless.
//!
//! Time is seconds on the driver's monotonic clock (`now`); wall-clock stamps of events are
//! `unix_origin_ms + 1000 · now`. Everything a test would want to check lives here: decoding
//! and validation, the emulated link, tick pacing, lockstep resends on membership changes,
//! the watchdog, live-set and formation events, checkpoint timing, outages and the summary.

use std::collections::{BTreeSet, VecDeque};
use std::sync::Arc;

use mission::event::RetargetBy;
use mission::event::{Event, EventRecord, Source};
use mission::keys::{Keys, Token, TokenTable, Topic};
use mission::law::Vec3;
use mission::link::{DelayQueue, LinkModel};
pub use mission::node::{Input, Transmit};
use mission::rng::{stream, Rng};
use mission::wire::{self, Body, WireTarget};
use mission::{FaultError, Mission};

use crate::faults::{self, Due, Supervisor};
use crate::reach::{Progress, Reach, Sample};
use crate::records::write::{ObjectSample, Record, RecordLengths};
use crate::summary::{Outage, Security, Status, Summary, WorldStats};
use crate::world::{watchdog_s, Mismatch, World};

mod checkpoint;
mod finish;
mod goals;
mod inputs;
mod recorder;
mod schedule;
#[cfg(test)]
mod tests;
mod watchdog;

pub use checkpoint::Checkpoint;
use schedule::Hold;

/// How many recent sensing publications per robot are remembered for latency matching.
const LATENCY_WINDOW: usize = 64;
/// At most this many latency samples are kept (a 100 Hz, 20-robot run of 10 min is 1.2 M).
const LATENCY_CAP: usize = 1 << 20;
/// How often a lockstep world says it is still waiting, and a waiting world how many are in.
const WAIT_LOG_S: f64 = 5.0;
/// A lockstep world still missing commands this long after it sent tick k's sensing sends it
/// again: an agent that subscribed after the last sending (a restarted one declares its token
/// before its subscribers) would otherwise never hear of tick k, and the team would stall.
/// Resending is harmless: the same tick's sensing is the same measurement.
const LOCKSTEP_RESEND_S: f64 = 0.2;

/// How a world runs.
#[derive(Clone, Debug)]
pub struct WorldConfig {
    /// Integrate tick k only once every live robot's tick-k command is in.
    pub lockstep: bool,
    /// Lockstep ticks no faster than the control rate. The simulator's virtual clock sets it
    /// (so simulated and virtual time agree and faults land on their tick); the process
    /// runs lockstep as fast as its team answers.
    pub paced: bool,
    /// Keep running for the whole duration after every target is reached.
    pub full_duration: bool,
    /// Seconds to wait for every robot's agent before starting with those present.
    pub wait_agents_s: f64,
    /// Simulated seconds between checkpoints; `None` writes none.
    pub checkpoint_every_s: Option<f64>,
    /// Wall seconds between status lines; `None` prints none.
    pub status_every_s: Option<f64>,
    /// ms since the Unix epoch at `now = 0`.
    pub unix_origin_ms: u64,
    /// Simulated seconds between the [`Body::Frame`]s for observers (`mission view`), which
    /// also get every event as a [`Body::Log`]; `None` publishes neither (the simulator).
    pub frame_every_s: Option<f64>,
    /// Who applies the mission's `[[fault]]` schedule: the world hands each fault out when it
    /// is due ([`Output::Fault`]; in lockstep it holds the fault's tick until the fault is
    /// reported applied, [`WorldNode::fault_applied`]) and reports them in the summary.
    /// `None`: nobody does, and the world ignores the schedule.
    pub faults: Option<Source>,
    /// A recorder of real robots (`mission run --real-robots`, issue 22): the positions are
    /// observed ([`WorldNode::observe`], from the robots' own pose topics), not integrated, and
    /// nothing is sensed for the agents, which read their robots themselves. The world starts
    /// once every expected robot has an agent and has been observed (or the wait runs out). A
    /// robot with no pose fresher than `stale_after` is not live (issue 33): the target is
    /// judged on the robots that report, as the agents steer them.
    pub observed: bool,
    /// How the world's session is secured, for the summary (`None`: not a process).
    pub security: Option<Security>,
}

impl WorldConfig {
    /// The world of `mission run` and of the `sim-world` binary's defaults.
    pub fn process(lockstep: bool, full_duration: bool, unix_origin_ms: u64) -> WorldConfig {
        WorldConfig {
            lockstep,
            paced: false,
            full_duration,
            wait_agents_s: 30.0,
            checkpoint_every_s: Some(0.25),
            status_every_s: None,
            unix_origin_ms,
            frame_every_s: Some(FRAME_EVERY_S),
            faults: None,
            observed: false,
            security: None,
        }
    }
}

/// Observers get 20 frames per simulated second: smooth enough to watch, and at most a
/// twentieth of the sensing traffic at 100 Hz whatever the team's size.
pub const FRAME_EVERY_S: f64 = 0.05;

/// Something for the driver's files and terminal.
#[derive(Clone, Debug)]
pub enum Output {
    /// Append one sample to the records.
    Record(Box<Record>),
    /// Append one line to `events.jsonl`.
    Event(EventRecord),
    /// Sync the records, fill in their lengths, write `checkpoint.json` atomically. Comes
    /// before the record of its tick: a checkpoint never points past what is on disk.
    Checkpoint(Box<Checkpoint>),
    /// Print a status line.
    Status(Status),
    /// A fault of the schedule is due: apply it, then report it ([`WorldNode::fault_applied`]).
    /// Handed out again every [`faults::REANNOUNCE_S`] until reported.
    Fault(Box<Due>),
    /// The run is over: write `summary.json` and exit (0 if `converged`).
    Done(Box<Summary>),
}

/// Why a world cannot start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    #[error(
        "lockstep cannot emulate the mission's delay_ms/jitter_ms/dropout (a lost command would stall it \
         for ever); run it free-running, or in `mission simulate`"
    )]
    LockstepLink,
    #[error("the checkpoint does not fit the mission: {0}")]
    Checkpoint(#[from] Mismatch),
    #[error("fault schedule: {0}")]
    Schedule(#[from] FaultError),
}

/// Events an agent may report, sustained (per second) and in a burst: its own are a few per
/// membership change, and a world coming back receives at most its backlog (which the agent
/// bounds too); anything beyond is dropped and counted (`event-rate`), so a forger cannot fill
/// the records.
const EVENT_RATE_PER_S: f64 = 50.0;
const EVENT_BURST: f64 = 500.0;

#[derive(Clone, Copy, Debug)]
struct Cmd {
    tick: u64,
    vel: Vec3,
    at: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Waiting for the team until `deadline`.
    Waiting {
        deadline: f64,
    },
    /// Stepping since `t0` (from tick `k0`).
    Stepping {
        t0: f64,
        k0: u64,
    },
    Done,
}

/// How far [`WorldNode::lockstep_ready`] got: for the (tick, gen) `at`, the members before
/// index `from` have their command, and whether one of them is awake.
#[derive(Default)]
struct ReadyScan {
    at: Option<(u64, u64)>,
    from: usize,
    awake: bool,
}

/// The networked world.
pub struct WorldNode {
    mission: Mission,
    keys: Keys,
    cfg: WorldConfig,
    /// This incarnation of the world (ms since the Unix epoch when it was made): a resumed world
    /// is a new epoch, and a command of another epoch is refused.
    epoch: u64,
    /// The latest tick whose sensing was sent to each robot: a command for a later tick is a
    /// forgery (a tick the world has not sensed for that robot), refused.
    sensed_tick: Vec<Option<u64>>,
    /// Each agent's event allowance (tokens, last refill).
    event_bucket: Vec<(f64, f64)>,
    /// When the world first stepped.
    stepping_at: Option<f64>,
    world: World,
    reach: Reach,
    link: LinkModel,
    net_rng: Rng,
    tokens: TokenTable,
    /// Robots whose liveliness token exists.
    alive: BTreeSet<u32>,
    cmds: Vec<Option<Cmd>>,
    stopped: Vec<bool>,
    /// A recorder: when each robot was last observed (none: never).
    seen: Vec<Option<f64>>,
    /// A recorder: whether each robot's last pose was fresh at this tick's start.
    fresh: Vec<bool>,
    watchdog: f64,
    /// The access control's refusal total last counted ([`WorldNode::handle_acl_total`]).
    acl: mission::tally::Tally,
    sent_at: Vec<VecDeque<(u64, f64)>>,
    latency: Vec<f64>,
    stats: WorldStats,
    delayed_cmds: DelayQueue<(u32, u64, Vec3)>,
    delayed_sense: DelayQueue<Transmit>,
    phase: Phase,
    /// How many tokens to wait for before stepping.
    wait_for: usize,
    /// Lockstep: the members tick k's sensing was sent with.
    members: Vec<u32>,
    /// Bumped whenever what the lockstep team is made of may change (tokens, faults, the
    /// members): with the tick, what the memos of every command's two questions are for.
    gen: u64,
    /// The (tick, gen) the team was last checked against `members` at.
    team_checked: Option<(u64, u64)>,
    /// [`WorldNode::lockstep_ready`]'s scan so far. A thousand commands a tick
    /// each asking over a thousand members was a tenth of a 1 000-robot run (issue 35).
    ready_scan: std::sync::Mutex<ReadyScan>,
    /// Tick k's sensed positions: measured once, whoever asks again gets the same.
    sensed: Vec<Vec3>,
    /// The member list of the last sensing.
    sensed_members: Option<Arc<[u32]>>,
    /// When tick k's sensing was last sent.
    sent: f64,
    prev_live: Vec<u32>,
    prev_inside: bool,
    last_sample: Option<Sample>,
    /// The smallest body-to-body gap since the last frame (so a frame shows a contact that
    /// began and ended between two frames).
    frame_gap: Option<f64>,
    outages: Vec<Outage>,
    created: f64,
    next_status: f64,
    next_log: f64,
    transmits: VecDeque<Transmit>,
    outputs: VecDeque<Output>,
    /// The last operator retargets' announcements, to answer a repeated request again.
    announced: VecDeque<Body>,
    /// The fault schedule, when a runner applies it.
    sup: Option<Supervisor>,
    /// Lockstep: the fault the world waits for before it goes on (at a tick's start, or while
    /// a hung robot stalls the tick).
    held: Option<Hold>,
    /// The events the fault reports read (kept only with a schedule).
    history: Vec<EventRecord>,
    /// A ROS 2 team's switches of target (`goals.rs`).
    goals: Option<goals::Goals>,
}

/// How many answered retarget requests are remembered.
const ANNOUNCED_KEPT: usize = 16;

impl WorldNode {
    /// A fresh world at `now`, waiting for its team.
    pub fn new(mission: Mission, cfg: WorldConfig, now: f64) -> Result<WorldNode, WorldError> {
        if cfg.lockstep && !mission.world.is_link_ideal() {
            return Err(WorldError::LockstepLink);
        }
        let n = mission.n();
        let w = &mission.world;
        let sup = match cfg.faults {
            Some(source) => Some(Supervisor::new(faults::schedule(mission.faults.clone(), n, w.duration_s)?, source)),
            None => None,
        };
        let mut node = WorldNode {
            epoch: cfg.unix_origin_ms + (now * 1000.0).round().max(0.0) as u64,
            sensed_tick: vec![None; n],
            event_bucket: vec![(EVENT_BURST, now); n],
            keys: Keys::new(&mission.name),
            world: World::new(&mission),
            reach: Reach::new(&mission),
            link: LinkModel::from_spec(w),
            net_rng: Rng::stream(w.seed, stream::NET),
            tokens: TokenTable::default(),
            alive: BTreeSet::new(),
            cmds: vec![None; n],
            stopped: vec![false; n],
            seen: vec![None; n],
            fresh: vec![false; n],
            watchdog: watchdog_s(&mission),
            acl: Default::default(),
            sent_at: vec![VecDeque::new(); n],
            latency: Vec::new(),
            stats: WorldStats::default(),
            delayed_cmds: DelayQueue::default(),
            delayed_sense: DelayQueue::default(),
            phase: Phase::Waiting { deadline: now + cfg.wait_agents_s },
            wait_for: n,
            members: Vec::new(),
            gen: 0,
            team_checked: None,
            ready_scan: std::sync::Mutex::default(),
            sensed: Vec::new(),
            sensed_members: None,
            sent: now,
            prev_live: Vec::new(),
            prev_inside: false,
            last_sample: None,
            frame_gap: None,
            outages: Vec::new(),
            created: now,
            stepping_at: None,
            next_status: now,
            next_log: now,
            transmits: VecDeque::new(),
            outputs: VecDeque::new(),
            announced: VecDeque::new(),
            sup,
            held: None,
            history: Vec::new(),
            goals: goals::Goals::of(&mission),
            cfg,
            mission,
        };
        node.event(now, None, Event::WorldStart { lockstep: node.cfg.lockstep });
        Ok(node)
    }

    /// A world continuing the run of checkpoint `ck` at `now`: it waits for the robots that
    /// were live then, and records the outage since the checkpoint.
    pub fn resume(mission: Mission, mut cfg: WorldConfig, ck: &Checkpoint, now: f64) -> Result<WorldNode, WorldError> {
        cfg.lockstep = ck.lockstep;
        cfg.full_duration = ck.full_duration;
        let mut node = WorldNode::new(mission, cfg, now)?;
        ck.check(&node.mission)?;
        node.world.restore(&ck.world);
        node.reach.restore(ck.progress.clone());
        if let Some(g) = node.goals.as_mut() {
            g.resume(ck.progress.scheduled_done);
        }
        node.net_rng = ck.net_rng.clone();
        node.stats.counters = ck.counters;
        node.stats.dropped_by_reason = ck.dropped_by_reason.clone();
        node.wait_for = ck.live.len();
        if let Some(s) = node.sup.as_mut() {
            s.restore(&ck.faults);
        }
        let resumed = node.unix_ms(now);
        node.outages = ck.outages.clone();
        let duration_s = resumed.saturating_sub(ck.unix_ms) as f64 / 1000.0;
        node.outages.push(Outage {
            last_checkpoint_unix_ms: ck.unix_ms,
            resumed_unix_ms: resumed,
            duration_s,
            resumed_at_k: ck.world.k,
        });
        node.event(now, None, Event::WorldResumed { k: ck.world.k, outage_upper_bound_s: duration_s });
        Ok(node)
    }

    pub fn mission(&self) -> &Mission {
        &self.mission
    }
    pub fn world(&self) -> &World {
        &self.world
    }
    /// Replaces the elastic object (before the run: experiments that build their own).
    pub fn set_object(&mut self, object: Option<crate::object::ElasticObject>) {
        self.world.set_object(object);
    }
    pub fn k(&self) -> u64 {
        self.world.k()
    }
    /// This world's epoch (see [`Body::Sensed`]).
    pub fn epoch(&self) -> u64 {
        self.epoch
    }
    pub fn progress(&self) -> &Progress {
        self.reach.progress()
    }
    pub fn stats(&self) -> &WorldStats {
        &self.stats
    }
    /// Whether the world is stepping (its team is in, or the wait is over).
    pub fn is_stepping(&self) -> bool {
        matches!(self.phase, Phase::Stepping { .. })
    }
    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// The robots the world counts as live: a token, and not stopped by the watchdog (a
    /// recorder: and a fresh pose).
    pub fn live(&self) -> Vec<u32> {
        let reports = |i: u32| !self.cfg.observed || self.fresh[i as usize];
        self.alive.iter().copied().filter(|&i| !self.stopped[i as usize] && reports(i)).collect()
    }

    /// The sample of the tick begun last (Q_k measured).
    pub fn sample(&self) -> Option<&Sample> {
        self.last_sample.as_ref()
    }

    /// Feeds one input received at `now`.
    pub fn handle(&mut self, now: f64, input: Input<'_>) {
        match input {
            Input::Liveliness { key, up } => {
                if let Some(Token::Robot { id, zid }) = self.keys.parse_token(key) {
                    if (id as usize) < self.mission.n() {
                        if let Some(live) = self.tokens.apply(id, &zid, up) {
                            self.token(now, id, live);
                        }
                    }
                }
            }
            Input::Message { key, payload } => match self.keys.parse_topic(key) {
                None => self.drop_msg("bad-key"),
                Some(topic) => match wire::decode_for_key(payload, &self.mission.name, self.mission.n(), topic.id()) {
                    Err(e) => {
                        tracing::debug!(%key, error = %e, "dropped message");
                        self.drop_msg(e.reason());
                    }
                    Ok(body) => self.body(now, topic, body),
                },
            },
            Input::Typed { topic, body } => self.body(now, topic, body),
            Input::Dropped { reason, n } => {
                self.stats.counters.dropped += n;
                *self.stats.dropped_by_reason.entry(reason.to_string()).or_default() += n;
            }
        }
        self.drive(now);
    }

    /// The time has come (see [`WorldNode::poll_timeout`]).
    pub fn handle_timeout(&mut self, now: f64) {
        self.drive(now);
    }

    /// Ends the run now (Ctrl-C, SIGTERM, parent gone): the summary says `interrupted`.
    pub fn interrupt(&mut self, now: f64) {
        if self.phase != Phase::Done {
            self.finish(now, true);
        }
    }

    /// The next message to publish.
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        self.transmits.pop_front()
    }

    /// The next record, event, checkpoint, status line or summary.
    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    /// When [`WorldNode::handle_timeout`] is next due (`None`: only an input can wake it).
    pub fn poll_timeout(&self) -> Option<f64> {
        let due = [self.delayed_sense.next_due(), self.delayed_cmds.next_due()];
        let phase = match self.phase {
            Phase::Waiting { deadline } => Some(deadline.min(self.next_log)),
            Phase::Stepping { .. } if self.cfg.lockstep && self.cfg.paced && self.lockstep_ready() => {
                Some(self.tick_time(self.k() + 1))
            }
            Phase::Stepping { .. } if self.cfg.lockstep => Some(self.next_log.min(self.sent + LOCKSTEP_RESEND_S)),
            Phase::Stepping { .. } => Some(self.tick_time(self.k() + 1)),
            Phase::Done => return None,
        };
        let faults = self.sup.as_ref().and_then(Supervisor::poll_timeout);
        due.into_iter().chain([phase, faults]).flatten().min_by(f64::total_cmp)
    }

    // ---- the loop

    /// Releases what is due, then advances the phase as far as `now` allows.
    fn drive(&mut self, now: f64) {
        while let Some(t) = self.delayed_sense.pop_due(now) {
            self.transmits.push_back(t);
        }
        while let Some((id, tick, vel)) = self.delayed_cmds.pop_due(now) {
            self.apply_command(now, id, tick, vel);
        }
        if let Phase::Waiting { deadline } = self.phase {
            let seen = self.seen.iter().filter(|o| o.is_some()).count();
            let ready = self.alive.len() >= self.wait_for && (!self.cfg.observed || seen >= self.wait_for);
            if ready || now >= deadline {
                tracing::info!("starting with {}/{} agents live", self.alive.len(), self.mission.n());
                self.phase = Phase::Stepping { t0: now, k0: self.k() };
                self.stepping_at.get_or_insert(now);
                self.begin_tick(now);
            } else if now >= self.next_log {
                tracing::info!("waiting for agents: {}/{} live", self.alive.len(), self.mission.n());
                self.next_log = now + 2.0;
            }
        }
        while let Phase::Stepping { .. } = self.phase {
            if let Some(h) = self.held {
                if !self.settled(h.index) {
                    break;
                }
                self.held = None;
                self.begin_tick(now);
                continue;
            }
            let due = now >= self.tick_time(self.k() + 1);
            if self.cfg.lockstep {
                // Unchanged since the last check at this (tick, gen): the team is the same.
                let key = (self.k(), self.gen);
                let changed = self.team_checked != Some(key) && {
                    self.team_checked = Some(key);
                    let team = self.team();
                    team != self.members && {
                        self.members = team;
                        self.gen += 1;
                        true
                    }
                };
                if changed {
                    // A robot came or went while we waited: ask again with the new team.
                    self.sensing(now);
                } else if now >= self.sent + LOCKSTEP_RESEND_S && !self.lockstep_ready() {
                    self.sensing(now);
                }
                if !self.lockstep_ready() || (self.cfg.paced && !due) {
                    if now >= self.next_log {
                        tracing::warn!(tick = self.k(), members = ?self.members, "lockstep: still waiting for commands");
                        self.next_log = now + WAIT_LOG_S;
                    }
                    break;
                }
            } else if !due {
                break;
            }
            self.end_tick(now);
        }
        if let Some(s) = self.sup.as_mut() {
            for d in s.reannounce(now) {
                self.outputs.push_back(Output::Fault(Box::new(d)));
            }
        }
    }

    /// The wall (driver) time at which tick `k` starts.
    fn tick_time(&self, k: u64) -> f64 {
        match self.phase {
            Phase::Stepping { t0, k0 } => t0 + (k - k0) as f64 * self.mission.dt(),
            _ => f64::INFINITY,
        }
    }

    /// Tick k begins: checkpoint, sample and record Q_k, events, then hand out tick k's sensing
    /// (or finish).
    fn begin_tick(&mut self, now: f64) {
        let Phase::Stepping { k0, .. } = self.phase else { return };
        if self.fault_gate(now) {
            return;
        }
        if self.cfg.observed {
            let stale = self.mission.stale_after_s();
            for (f, s) in self.fresh.iter_mut().zip(&self.seen) {
                *f = s.is_some_and(|at| now - at <= stale);
            }
        }
        let k = self.k();
        if let Some(every_s) = self.cfg.checkpoint_every_s {
            let every = ((every_s / self.mission.dt()).round() as u64).max(1);
            if (k - k0).is_multiple_of(every) {
                let ck = self.checkpoint(now);
                self.outputs.push_back(Output::Checkpoint(Box::new(ck)));
            }
        }
        let live = self.live();
        self.goals_tick(now);
        let sample = self.reach.sample(k, self.world.time(), self.world.positions(), &live);
        if let Some(r) = sample.retarget {
            let goal = WireTarget::from(&r.goal);
            let (index, nonce, t) = (r.index, r.nonce, sample.t);
            self.event(now, None, Event::Retarget { target: index, tick: k, by: r.by, nonce, goal });
            if r.by == RetargetBy::Operator || self.cfg.frame_every_s.is_some() {
                let body = Body::Retargeted { epoch: self.epoch, nonce, index: index as u32, tick: k, t, goal };
                if r.by == RetargetBy::Operator {
                    if self.announced.len() == ANNOUNCED_KEPT {
                        self.announced.pop_front();
                    }
                    self.announced.push_back(body.clone());
                }
                self.transmits.push_back(Transmit { topic: Topic::TargetNow, body });
            }
        }
        if sample.live != self.prev_live {
            self.event(now, None, Event::LiveSet { live: sample.live.clone() });
        }
        let formation = (sample.live.clone(), sample.target);
        if sample.inside && (!self.prev_inside || sample.live != self.prev_live) {
            self.event(now, None, Event::FormationIn { live: formation.0, target: formation.1 });
        } else if !sample.inside && self.prev_inside {
            self.event(now, None, Event::FormationOut { live: formation.0, target: formation.1 });
        }
        self.prev_inside = sample.inside;
        self.prev_live = sample.live.clone();
        let object =
            self.world.object().map(|o| ObjectSample { x: o.positions().to_vec(), deformation: o.deformation() });
        let (min_gap, contacts) = self.world.contacts_mut().map(|c| c.take()).unzip();
        for change in contacts.into_iter().flatten() {
            self.event(now, None, change.event());
        }
        self.frame_gap = min_gap.map(|g| self.frame_gap.map_or(g, |f| f.min(g)));
        let (q, headings) = self.shown();
        self.outputs.push_back(Output::Record(Box::new(Record {
            sample: sample.clone(),
            q,
            headings,
            min_gap,
            object,
        })));
        if let Some(j) = sample.reached {
            self.event(now, None, Event::TargetReached { target: j });
        }
        if let Some(every_s) = self.cfg.frame_every_s {
            let every = ((every_s / self.mission.dt()).round() as u64).max(1);
            if (k - k0).is_multiple_of(every) || sample.retarget.is_some() || k >= self.mission.steps() {
                self.frame(&sample);
            }
        }
        if let Some(every) = self.cfg.status_every_s.filter(|_| now >= self.next_status) {
            self.outputs.push_back(Output::Status(Status::of(&sample, self.mission.n(), self.never_observed())));
            self.next_status = now + every;
        }
        let done = self.reach.progress().done() && !self.cfg.full_duration;
        if done && self.cfg.frame_every_s.is_some() {
            self.frame(&sample);
        }
        self.last_sample = Some(sample);
        if done || k >= self.mission.steps() {
            self.finish(now, false);
            return;
        }
        self.members = if self.cfg.lockstep { self.team() } else { live };
        self.gen += 1;
        if self.cfg.observed {
            return;
        }
        self.sensed = (0..self.mission.n()).map(|i| self.world.sense(i)).collect();
        self.sensing(now);
    }

    /// The sensing of tick k for every robot, through the emulated link (lost ones are counted
    /// and left out).
    fn sensing(&mut self, now: f64) {
        let n = self.mission.n();
        let k = self.k();
        // One list for the N sensings, the last one's while the team is the same (issue 35).
        let team = self.team();
        let members = match self.sensed_members.take() {
            Some(last) if *last == *team => last,
            _ => Arc::from(team),
        };
        self.sensed_members = Some(members.clone());
        let silent: Vec<u32> = members.iter().copied().filter(|&i| self.hung_since(i).is_some()).collect();
        let mut sent = 0;
        self.sent = now;
        for i in 0..n {
            let pos = self.sensed[i];
            let Some(d) = self.link.draw_s(&mut self.net_rng) else {
                self.drop_msg("emulated-loss");
                continue;
            };
            let s = &mut self.sent_at[i];
            s.push_back((k, now + d));
            if s.len() > LATENCY_WINDOW {
                s.pop_front();
            }
            self.sensed_tick[i] = Some(k);
            let t = Transmit {
                topic: Topic::Sense(i as u32),
                body: Body::Sensed {
                    id: i as u32,
                    epoch: self.epoch,
                    tick: k,
                    t: self.world.time(),
                    pos: wire::to_wire(pos),
                    target: self.reach.progress().active as u32,
                    goal: WireTarget::from(&self.reach.active_target()),
                    lockstep: self.cfg.lockstep,
                    members: members.clone(),
                    held: self.cmds[i].map(|c| c.tick),
                    silent: silent.clone(),
                },
            };
            sent += 1;
            if d > 0.0 {
                self.stats.counters.delayed += 1;
                self.delayed_sense.push(now + d, t);
            } else {
                self.transmits.push_back(t);
            }
        }
        self.stats.counters.sent += sent;
    }

    /// Tick k ends: the watchdog, then Q_{k+1} from each robot's last command (ZOH).
    fn end_tick(&mut self, now: f64) {
        if self.cfg.observed {
            // The robots moved themselves: only time advances.
            let unseen = self.unseen();
            self.world.advance(&unseen);
            self.begin_tick(now);
            return;
        }
        let u = self.held_commands(now);
        self.world.step(&u);
        self.begin_tick(now);
    }

    /// A frame of `sample` for observers: the true positions, who is live and stopped, the
    /// active target and the errors.
    fn frame(&mut self, sample: &Sample) {
        let m = &sample.metrics;
        let shown = self.shown();
        let body = Body::Frame(Box::new(wire::Frame {
            epoch: self.epoch,
            tick: sample.k,
            t: sample.t,
            target: sample.target as u32,
            goal: WireTarget::from(&self.reach.active_target()),
            live: sample.live.clone(),
            stopped: (0..self.mission.n() as u32).filter(|&i| self.stopped[i as usize]).collect(),
            inside: sample.inside,
            q: shown.0.iter().map(|&p| wire::to_wire(p)).collect(),
            metrics: [m.gamma, m.e_0.norm(), m.e_theta, m.e_s].map(|x| if x.is_finite() { x } else { 0.0 }),
            headings: shown.1,
            min_gap: self.frame_gap.take().filter(|g| g.is_finite()),
            touching: self.world.contacts().map(|c| c.touching().collect()).unwrap_or_default(),
        }));
        self.transmits.push_back(Transmit { topic: Topic::Frame, body });
    }

    fn checkpoint(&self, now: f64) -> Checkpoint {
        Checkpoint {
            world: self.world.state(),
            progress: self.reach.progress().clone(),
            net_rng: self.net_rng.clone(),
            counters: self.stats.counters,
            dropped_by_reason: self.stats.dropped_by_reason.clone(),
            live: self.live(),
            lengths: RecordLengths::default(),
            unix_ms: self.unix_ms(now),
            lockstep: self.cfg.lockstep,
            full_duration: self.cfg.full_duration,
            outages: self.outages.clone(),
            faults: self.sup.as_ref().map(|s| s.stamps().to_vec()).unwrap_or_default(),
        }
    }

    fn unix_ms(&self, now: f64) -> u64 {
        self.cfg.unix_origin_ms + (now * 1000.0).round().max(0.0) as u64
    }

    fn event(&mut self, now: f64, id: Option<u32>, event: Event) {
        event.log(Source::World, id);
        let rec =
            EventRecord { t: Some(self.world.time()), unix_ms: self.unix_ms(now), source: Source::World, id, event };
        self.record(rec);
    }

    /// One line for `events.jsonl`, and for observers.
    fn record(&mut self, rec: EventRecord) {
        if self.sup.as_ref().is_some_and(|s| !s.is_empty()) && faults::is_reported(&rec) {
            self.history.push(rec.clone());
        }
        if self.cfg.frame_every_s.is_some() {
            self.transmits.push_back(Transmit { topic: Topic::Log, body: Body::Log { record: rec.clone() } });
        }
        self.outputs.push_back(Output::Event(rec));
    }
}
