//! The controller of one robot, sans I/O: [`AgentCore`] takes events ([`CoreInput`]) with the
//! time they happened and returns what to publish ([`CoreOutput`]). [`crate::AgentNode`] wraps it
//! with the protocol (decoding, timers, emulated link).
//!
//! The agent computes only its own column u_i of the global controller, from its own sensed
//! position and the latest positions its peers broadcast. It never sees another robot's
//! position from the world.
//!
//! Membership: a peer is live while its liveliness token exists and its last position is
//! fresher than `stale_after`. The controller runs on the live sub-team (see
//! [`mission::Formation::sub_team`]): each survivor heads for its own place in the full target.
//! In lockstep the world's member list is used instead, so that every agent computes with
//! exactly the same sub-team at tick k.

use std::collections::BTreeSet;
use std::sync::Arc;

use mission::event::Event;
use mission::law::{Formation, KrickSums, Target, Vec3};
use mission::safety::{Filter, FilterConfig, Neighbour};
use mission::{Dim, Mission, Predict};

use crate::predict::Predictor;

/// What happened.
#[derive(Clone, Debug, PartialEq)]
pub enum CoreInput {
    /// The world (incarnation `epoch`) sensed this robot at tick `tick`.
    /// `goal` is the active target the world sensed this tick for (a retarget takes effect for
    /// every robot at the tick the world switched). `held`: the tick of our command the world
    /// held then (for [`crate::predict`]). `silent`: lockstep members whose pose of this tick
    /// will not come (hung), kept with their last pose until the world drops them.
    Sensed {
        epoch: u64,
        tick: u64,
        pos: Vec3,
        goal: Target,
        lockstep: bool,
        members: Vec<u32>,
        held: Option<u64>,
        silent: Vec<u32>,
    },
    /// Peer `id` broadcast its position of tick `tick` of world epoch `epoch` (predicted for
    /// tick `tick + ahead`), and `vel`, the command it sent last.
    Pose { id: u32, epoch: u64, tick: u64, pos: Vec3, vel: Vec3, ahead: u32 },
    /// Peer `id`'s liveliness token appeared.
    PeerUp(u32),
    /// Peer `id`'s liveliness token vanished.
    PeerDown(u32),
    /// The world's liveliness token appeared or vanished.
    World(bool),
    /// The control timer fired (at the mission rate): check staleness.
    Tick,
}

/// What to do.
#[derive(Clone, Debug, PartialEq)]
pub enum CoreOutput {
    /// Broadcast our position (sensed at world tick `tick` of `epoch`; with `predict = "full"`
    /// predicted for tick `tick + ahead`) to the team, with the command we sent last.
    Pose { epoch: u64, tick: u64, pos: Vec3, vel: Vec3, ahead: u32 },
    /// Send our velocity command, computed from our sensing of tick `tick` of `epoch`, to the
    /// world.
    Command { epoch: u64, tick: u64, vel: Vec3 },
    /// Something worth recording.
    Event(Event),
}

/// Tuning of an agent.
#[derive(Clone, Copy, Debug)]
pub struct AgentConfig {
    /// A peer (or our own sensing) older than this (s) is stale.
    pub stale_after: f64,
    /// Free-running, how far into the control period (a fraction of it, 0 ≤ φ < 1) the
    /// robot broadcasts the position it sensed at the period's start. Its command leaves at
    /// once; the peers use the position at their next tick in any case (their own sensing of
    /// this tick arrives with ours), so a later broadcast costs them nothing and keeps the
    /// N·(N − 1) pose deliveries of a tick from competing for the CPU with the N commands the
    /// world is waiting for (BENCHMARKS.md, issue 10). Lockstep broadcasts at once: the team
    /// waits for the poses of the tick.
    pub pose_phase: f64,
}

impl AgentConfig {
    /// The default staleness timeout: 10 control periods but at least 250 ms. A few periods
    /// per the design; the floor keeps a 100 Hz team from dropping peers on the tens-of-ms
    /// scheduling stalls these shared machines show.
    pub fn for_mission(m: &Mission) -> AgentConfig {
        AgentConfig { stale_after: m.stale_after_s(), pose_phase: 0.5 }
    }
}

#[derive(Clone, Copy, Debug)]
struct Entry {
    epoch: u64,
    /// `None`: kept from an earlier epoch of the world (its position is still the peer's
    /// latest, its tick compares with nothing, so any pose of the current epoch replaces it).
    tick: Option<u64>,
    pos: Vec3,
    /// The peer's command when it broadcast, and how many ticks ahead of `tick` its position
    /// was predicted (for the prediction).
    vel: Vec3,
    ahead: u32,
    /// When we received it (driver time, s).
    at: f64,
}

#[derive(Clone, Debug)]
struct Own {
    epoch: u64,
    tick: u64,
    pos: Vec3,
    goal: Target,
    at: f64,
}

/// Why the agent is not moving its robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Hold {
    None,
    NoSensing,
    TooFewLive,
    BadShape,
}

/// How long (in `stale_after`s) a free-running agent with a safety filter holds still for a
/// peer whose token it sees and whose pose it has never had (issue 33): 1 s at 100 Hz, 2 s for
/// the TurtleBots' 20 Hz.
pub const PLACE_WAIT_STALES: f64 = 4.0;

/// One robot's controller state.
pub struct AgentCore {
    /// Shared, not copied: a simulator holds a thousand agents of one mission.
    mission: Arc<Mission>,
    id: u32,
    cfg: AgentConfig,
    /// has_token[j]: peer j's liveliness token exists (a flat table: membership is refreshed
    /// every tick by every agent, over every peer).
    has_token: Vec<bool>,
    /// token_at[j]: when peer j's token last came (node time): a peer with a token and no
    /// pose is waited for [`PLACE_WAIT_STALES`] × `stale_after` from then, no longer.
    token_at: Vec<f64>,
    table: Vec<Option<Entry>>,
    /// early[j]: peer j's latest pose of an epoch not ours (yet): the world resumed and j
    /// heard it first, or a forgery. Taken into the table if our next epoch is that one.
    early: Vec<Option<Entry>>,
    /// How many ticks ahead of our own sensing a peer's pose may be: peers hear the world's
    /// tick before us by at most the sensing link's spread (lockstep: one tick). A later tick
    /// is a forgery and refused, so it cannot hold back the peer's real poses.
    pose_slack: u64,
    /// Messages refused here, by reason.
    refused: std::collections::BTreeMap<&'static str, u64>,
    own: Option<Own>,
    members: Vec<u32>,
    /// heard[j]: when peer j's latest pose arrived (−∞ before any): the table's times, kept
    /// apart so that the membership scan every tick reads 8 bytes a peer, not the whole table.
    heard: Vec<f64>,
    /// Scratch: the sub-team's positions of the last command.
    q: Vec<Vec3>,
    /// The near members' law commands by robot id, for giving way (a buffer kept across ticks).
    wants: Vec<Vec3>,
    /// is_member[j]: j is in `members` (a pose is checked in O(1): a 1 000-robot team
    /// delivers a million poses per tick).
    is_member: Vec<bool>,
    /// Free-running: a peer with a token and a fresh pose is not a member yet; the next
    /// control tick takes it in (see [`AgentCore::join_waiting`]).
    join_waiting: bool,
    formation: Option<Formation>,
    lockstep: bool,
    /// Lockstep: the tick we sensed and still owe a command for.
    pending: Option<u64>,
    /// Lockstep: how many members (other than us) have no pose of the pending tick yet.
    missing: usize,
    /// Lockstep: the members the world says will send no pose this tick (hung).
    silent: Vec<u32>,
    hold: Hold,
    affine_dropped: bool,
    world_up: bool,
    /// The positions the law is given, predicted to when our command acts (issue 23).
    predictor: Predictor,
    /// The command we sent last (what our pose tells the peers).
    last_vel: Vec3,
    /// Scratch of the rollout: per member, the tick its position is for and its command.
    known: Vec<(u64, Vec3)>,
    /// The safety filter after the law (`[safety]`, issue 31), and what it has done.
    safety: Option<Filter>,
    safety_stats: SafetyStats,
}

/// What the safety filter did to this agent's commands (control ticks).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SafetyStats {
    /// Commands the filter changed.
    pub active: u64,
    /// Commands steered by the right-hand rule out of a deadlock.
    pub resolving: u64,
    /// Commands computed with a neighbour inside its (grown) separation: the pair only stops
    /// approaching.
    pub inside: u64,
    /// Zero commands sent while the loop delay was not yet measured (free-running).
    pub waiting: u64,
}

impl AgentCore {
    /// A core for robot `id` of `mission` (the id was validated by the caller).
    pub fn new(mission: impl Into<Arc<Mission>>, id: u32, cfg: AgentConfig) -> AgentCore {
        let mission = mission.into();
        let n = mission.n();
        assert!((id as usize) < n, "agent id {id} outside 0..{n}");
        let pose_slack = pose_slack(&mission);
        let predictor = Predictor::new(mission.prediction, mission.dt());
        let safety = mission.filter().map(|&safety| {
            Filter::new(FilterConfig {
                dim: mission.dim,
                safety,
                separation: mission.separation().expect("a filter has bodies"),
                gain_bound: 1.0 + mission.world.gain_spread,
                dt: mission.dt(),
                give_way: mission.world.unicycle.is_none(),
            })
        });
        // The filter grows its separation by the loop delay: measure it.
        let predictor = if safety.is_some() { predictor.measuring() } else { predictor };
        AgentCore {
            mission,
            id,
            cfg,
            has_token: vec![false; n],
            token_at: vec![f64::NEG_INFINITY; n],
            table: vec![None; n],
            early: vec![None; n],
            pose_slack,
            refused: Default::default(),
            own: None,
            members: Vec::new(),
            heard: vec![f64::NEG_INFINITY; n],
            q: Vec::with_capacity(n),
            wants: Vec::new(),
            is_member: vec![false; n],
            join_waiting: false,
            formation: None,
            lockstep: false,
            pending: None,
            missing: 0,
            silent: Vec::new(),
            hold: Hold::NoSensing,
            affine_dropped: false,
            world_up: false,
            predictor,
            last_vel: Vec3::zeros(),
            known: Vec::new(),
            safety,
            safety_stats: SafetyStats::default(),
        }
    }

    /// What the safety filter has done so far (zeros without `[safety]`).
    pub fn safety_stats(&self) -> SafetyStats {
        self.safety_stats
    }

    pub fn id(&self) -> u32 {
        self.id
    }

    /// The live sub-team this agent computes with (sorted ids, itself included).
    pub fn members(&self) -> &[u32] {
        &self.members
    }

    /// Whether the last sensing said the world runs in lockstep.
    pub fn is_lockstep(&self) -> bool {
        self.lockstep
    }

    /// Whether a free-running agent has a peer to take into the team at its next control tick
    /// (a fresh pose of a peer with a token that is not a member): the tick is due then even
    /// while sensing flows.
    pub fn join_waiting(&self) -> bool {
        self.join_waiting
    }

    /// When the sensing the agent acts on arrived (none before the first).
    pub fn sensed_at(&self) -> Option<f64> {
        self.own.as_ref().map(|o| o.at)
    }

    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// The messages this core refused, by reason.
    pub fn refused(&self) -> &std::collections::BTreeMap<&'static str, u64> {
        &self.refused
    }

    fn refuse(&mut self, reason: &'static str) {
        *self.refused.entry(reason).or_default() += 1;
    }

    /// A new epoch of the world (it resumed from a checkpoint, or this is the first sensing):
    /// the peers' ticks of the old one compare with nothing any more, and the poses that came
    /// early for this one are taken in if their ticks are plausible.
    fn new_epoch(&mut self, epoch: u64, tick: u64) {
        self.predictor.reset();
        let slack = self.pose_slack;
        let mut refused = 0;
        for (j, (slot, early)) in self.table.iter_mut().zip(self.early.iter_mut()).enumerate() {
            if let Some(e) = slot.as_mut().filter(|e| e.epoch != epoch) {
                e.epoch = epoch;
                e.tick = None;
            }
            if let Some(e) = early.take() {
                match e.tick {
                    Some(t) if e.epoch == epoch && t <= tick + slack => {
                        *slot = Some(e);
                        self.heard[j] = self.heard[j].max(e.at);
                    }
                    _ => refused += 1,
                }
            }
        }
        if refused > 0 {
            *self.refused.entry("epoch").or_default() += refused;
        }
    }

    /// Feeds one event that happened at `now` (s, any monotonic origin) and appends what to
    /// publish to `out`.
    pub fn handle(&mut self, now: f64, input: CoreInput, out: &mut Vec<CoreOutput>) {
        match input {
            CoreInput::Sensed { epoch, tick, pos, goal, lockstep, members, held, silent } => {
                if self.mission.dim == Dim::D2 && (goal.centroid.z != 0.0 || goal.axis != Vec3::z()) {
                    // A 2D team keeps z ≡ 0 exactly; a goal off the plane is not the world's.
                    self.refuse("target-not-planar");
                    return;
                }
                match &self.own {
                    // Within an epoch ticks only grow: an older sample was overtaken by a newer
                    // one. A "newer" one may be a forgery (tick u64::MAX): it holds back the
                    // real ones only while it is fresh, so its effect ends `stale_after` after
                    // the attack does.
                    Some(o) if o.epoch == epoch => {
                        if tick < o.tick && now - o.at <= self.cfg.stale_after {
                            return;
                        }
                    }
                    _ => self.new_epoch(epoch, tick),
                }
                self.lockstep = lockstep;
                self.own = Some(Own { epoch, tick, pos, goal, at: now });
                self.predictor.sensed(tick, held);
                if lockstep && !members.contains(&self.id) {
                    // The world does not count us in this tick's team yet (a robot whose
                    // token it has not seen): nothing to compute, no membership to report —
                    // our first tick is the one whose member list includes us.
                    return;
                }
                if lockstep {
                    // Lockstep: the peers need our tick-k pose before anyone can command.
                    out.push(CoreOutput::Pose { epoch, tick, pos, vel: self.last_vel, ahead: 0 });
                    let members: Vec<u32> = members.into_iter().filter(|&m| (m as usize) < self.table.len()).collect();
                    self.set_members(now, members, out);
                    self.pending = Some(tick);
                    // A silent member (hung) sends no pose of this tick: its last one stands in.
                    self.missing = self
                        .members
                        .iter()
                        .filter(|&&j| j != self.id && !silent.contains(&j))
                        .filter(|&&j| self.table[j as usize].is_none_or(|e| e.tick != Some(tick)))
                        .count();
                    self.silent = silent;
                    self.try_lockstep(out);
                } else {
                    // Free-running: the command first, then the broadcast, so that the loop
                    // to the world does not wait behind N − 1 pose writes.
                    self.refresh_members(now, out);
                    let (pos, ahead) = self.command(tick, out);
                    out.push(CoreOutput::Pose { epoch, tick, pos, vel: self.last_vel, ahead });
                }
            }
            CoreInput::Pose { id, epoch, tick, pos, vel, ahead } => {
                if id == self.id || id as usize >= self.table.len() {
                    return;
                }
                let entry = Entry { epoch, tick: Some(tick), pos, vel, ahead, at: now };
                let Some(own_tick) = self.own.as_ref().filter(|o| o.epoch == epoch).map(|o| o.tick) else {
                    // Before our first sensing, or of an epoch not ours: set aside until we
                    // know (see `new_epoch`).
                    if self.early[id as usize].replace(entry).is_some_and(|e| e.epoch != epoch) {
                        self.refuse("epoch");
                    }
                    return;
                };
                if tick > own_tick.saturating_add(self.pose_slack) {
                    // A tick the world cannot have sensed yet: a forgery that would otherwise
                    // make every real pose of this peer look old.
                    self.refuse("future-tick");
                    return;
                }
                let slot = &mut self.table[id as usize];
                let old = slot.and_then(|e| e.tick);
                if old.is_none_or(|o| tick >= o) {
                    *slot = Some(entry);
                    self.heard[id as usize] = now;
                    if self.early[id as usize].take().is_some() {
                        // Set aside from another epoch, now overtaken by this one's.
                        self.refuse("epoch");
                    }
                    let counted = self.is_member[id as usize] && !self.silent.contains(&id);
                    if let (Some(k), true) = (self.pending, counted) {
                        // Keep the count of members still missing tick k's pose.
                        match (old == Some(k), tick == k) {
                            (false, true) => self.missing -= 1,
                            (true, false) => self.missing += 1,
                            _ => {}
                        }
                    }
                }
                // Free-running, a peer that (re)appears is taken in at the next control tick,
                // not on its first pose: one membership change per tick, not one per peer
                // (a robot joining a 1 000-robot team would otherwise see 999 changes).
                if self.lockstep {
                    self.try_lockstep(out);
                } else if self.has_token[id as usize] && !self.is_member[id as usize] && self.heard[id as usize] == now
                {
                    self.join_waiting = true;
                }
            }
            CoreInput::PeerUp(id) => {
                if id != self.id && (id as usize) < self.table.len() {
                    if !std::mem::replace(&mut self.has_token[id as usize], true) {
                        self.token_at[id as usize] = now;
                    }
                    // Only a peer with a fresh position can change the membership.
                    let fresh = self.table[id as usize].is_some_and(|e| now - e.at <= self.cfg.stale_after);
                    if !self.lockstep && fresh {
                        self.refresh_members(now, out);
                    }
                }
            }
            CoreInput::PeerDown(id) => {
                let had = (id as usize) < self.has_token.len() && std::mem::take(&mut self.has_token[id as usize]);
                if had && !self.lockstep && self.is_member[id as usize] {
                    self.refresh_members(now, out);
                }
            }
            CoreInput::World(up) => {
                if up != self.world_up {
                    self.world_up = up;
                    out.push(CoreOutput::Event(if up { Event::WorldUp {} } else { Event::WorldDown {} }));
                }
            }
            CoreInput::Tick => {
                if !self.lockstep {
                    self.refresh_members(now, out);
                }
                let fresh = self.own.as_ref().is_some_and(|o| now - o.at <= self.cfg.stale_after);
                if !fresh && !self.lockstep {
                    self.set_hold(Hold::NoSensing, out);
                }
            }
        }
    }

    /// Free-running membership: ourselves plus every peer with a token and a fresh position.
    fn refresh_members(&mut self, now: f64, out: &mut Vec<CoreOutput>) {
        self.join_waiting = false;
        if self.own.is_none() {
            // Before its first sensing an agent knows neither the world's mode nor where it
            // is: it holds still and computes no membership (else a lockstep team's agents
            // would each first report a team of one, depending on who started first).
            return;
        }
        let stale = self.cfg.stale_after;
        let me = self.id as usize;
        let live = |j: &usize| *j == me || (self.has_token[*j] && now - self.heard[*j] <= stale);
        // Every tick, every agent, over every peer: compare in place, allocate only on a change.
        if (0..self.table.len()).filter(live).eq(self.members.iter().map(|&j| j as usize)) {
            return;
        }
        let m: Vec<u32> = (0..self.table.len()).filter(live).map(|j| j as u32).collect();
        self.set_members(now, m, out);
    }

    fn set_members(&mut self, now: f64, members: Vec<u32>, out: &mut Vec<CoreOutput>) {
        if members == self.members {
            return;
        }
        let old: BTreeSet<u32> = self.members.iter().copied().collect();
        let new: BTreeSet<u32> = members.iter().copied().collect();
        let joined: Vec<u32> = new.difference(&old).copied().collect();
        let left: Vec<u32> = old.difference(&new).copied().collect();
        out.push(CoreOutput::Event(Event::Membership { members: members.clone(), joined, left, t_agent: now }));
        for &j in &self.members {
            self.is_member[j as usize] = false;
        }
        for &j in &members {
            self.is_member[j as usize] = true;
        }
        self.members = members;
        // C_b⁺ and c_s of the sub-team are recomputed here, on a membership change only.
        let ids: Vec<usize> = self.members.iter().map(|&j| j as usize).collect();
        self.formation =
            if ids.len() >= 2 { Formation::sub_team(self.mission.dim, &self.mission.shape, &ids).ok() } else { None };
        if let Some(f) = &self.formation {
            let wants_affine = self.mission.controller.gains.alpha_g > 0.0;
            if wants_affine && !f.has_affine() && !self.affine_dropped {
                self.affine_dropped = true;
                out.push(CoreOutput::Event(Event::AffineDropped {
                    members: self.members.clone(),
                    why: "live sub-shape is not of full rank".into(),
                }));
            } else if f.has_affine() {
                self.affine_dropped = false;
            }
        }
    }

    fn try_lockstep(&mut self, out: &mut Vec<CoreOutput>) {
        let Some(k) = self.pending else { return };
        if self.missing == 0 {
            self.pending = None;
            self.command(k, out); // lockstep broadcast its pose before: every prediction is the identity there
        }
    }

    /// Computes and emits our column u_i for the sensing of `tick`; returns the position to
    /// broadcast and how many ticks ahead of `tick` it is (with `predict = "full"` our own
    /// prediction for when this command acts, else the sensed one and 0).
    fn command(&mut self, tick: u64, out: &mut Vec<CoreOutput>) -> (Vec3, u32) {
        let Some(own) = self.own.clone() else { return (Vec3::zeros(), 0) };
        let epoch = own.epoch;
        // When this command will act, and where we will be then (`predict`; none: now, here).
        let p = &mut self.predictor;
        let acting = if p.mode() == Predict::None { tick } else { p.acting_tick(tick) };
        let me_then = self.predictor.own(tick, own.pos, acting);
        let broadcast = match self.predictor.mode() {
            Predict::Full => (me_then, (acting - tick).min(u32::MAX as u64) as u32),
            _ => (own.pos, 0),
        };
        if self.members.len() < 2 || !self.members.contains(&self.id) {
            self.set_hold(Hold::TooFewLive, out);
            self.send(epoch, tick, Vec3::zeros(), out);
            return broadcast;
        }
        if self.formation.is_none() {
            self.set_hold(Hold::BadShape, out);
            self.send(epoch, tick, Vec3::zeros(), out);
            return broadcast;
        }
        // The sub-team's positions, in a buffer kept across ticks: as they arrived, or
        // predicted to the tick our command acts (none: exactly as they arrived).
        let mut q = std::mem::take(&mut self.q);
        q.clear();
        let full = self.predictor.mode() == Predict::Full;
        let p = &self.predictor;
        q.extend(self.members.iter().map(|&j| {
            if j == self.id {
                if full {
                    own.pos
                } else {
                    me_then
                }
            } else {
                match self.table[j as usize] {
                    Some(Entry { pos, .. }) if full => pos,
                    Some(Entry { tick: Some(k), pos, vel, ahead, .. }) => p.peer(k + ahead as u64, pos, vel, acting),
                    Some(e) => e.pos,
                    None => own.pos,
                }
            }
        }));
        let f = self.formation.as_ref().expect("checked above");
        let me = self.members.iter().position(|&j| j == self.id).expect("self is a member");
        let target = own.goal;
        let ctl = &self.mission.controller;
        if full {
            // Every member rolled forward to `acting` with the law as the model (see `predict`).
            let table = &self.table;
            self.known.clear();
            self.known.extend(self.members.iter().map(|&j| match table[j as usize] {
                Some(Entry { tick: Some(k), vel, ahead, .. }) if j != self.id => (k + ahead as u64, vel),
                _ => (acting, Vec3::zeros()),
            }));
            self.predictor.rollout(f, ctl, &target, tick, acting, me, &mut self.known, &mut q);
        }
        let s = f.snapshot(&q, &target);
        let ks = ctl.needs_krick_sums().then(|| KrickSums::new(f, &s, &q));
        let vel = ctl.command(&s, ks.as_ref(), me, q[me]);
        // Where the near mates want to go, from the same snapshot: the filter gives way to them
        // (`mission::safety`, giving way; beyond its band, a few separations, nobody does).
        let mut wants = std::mem::take(&mut self.wants);
        wants.clear();
        if let Some(reach) = self.safety.as_ref().and_then(|f| f.gives_way().then(|| f.give_way_reach())) {
            wants.resize(self.table.len(), Vec3::zeros());
            for (m, &j) in self.members.iter().enumerate() {
                if m != me && (q[m] - q[me]).norm() < reach {
                    wants[j as usize] = ctl.command(&s, ks.as_ref(), m, q[m]);
                }
            }
        }
        let vel = self.guard(tick, vel, &wants);
        self.wants = wants;
        self.q = q;
        self.set_hold(Hold::None, out);
        self.send(epoch, tick, vel, out);
        broadcast
    }

    /// The safety filter on the law's command `nominal` for our sensing of `tick` (issue 31,
    /// `mission::safety`). The members keep clear of each other by halves; every other robot we
    /// have heard of is an obstacle at its last position, grown by how far it can go before its
    /// watchdog stops it. The filter works on what we know, not on a prediction (a filter on a
    /// guess guards the guess): our sensed position and each peer's last pose, each separation
    /// grown by how far both robots can move in the time that view is old — the peer's pose's
    /// age and our loop delay (the longest of the last measured), in the world's ticks — at the
    /// world's speed bound (`Mission::max_speed`; without one, at the speeds they last
    /// commanded, an estimate).
    fn guard(&mut self, tick: u64, nominal: Vec3, wants: &[Vec3]) -> Vec3 {
        let Some(filter) = self.safety.as_mut() else { return nominal };
        let Some(own) = self.own.as_ref() else { return nominal };
        let m = &*self.mission;
        let dt = m.dt();
        if !self.lockstep && m.robots.is_none() && !self.predictor.has_measured() {
            // Free-running, how old our view is when our command acts is known only once the
            // world's sensing has said which of our commands it held (a loop): until then, a
            // robot that moved could not bound how far it is from where it thinks. It waits one
            // loop, still (a still robot is always safe while every gap is ≥ 0). A ROS 2 robot's
            // port measures the loop from its odometry's stamps, which a robot may not give (a
            // stamp of 0): it does not wait, and until measured its loop delay is taken as
            // nothing but the pose's age.
            self.safety_stats.waiting += 1;
            return Vec3::zeros();
        }
        // A peer whose token says it is there but whose pose has not reached us: we know it is
        // somewhere, not where. Still until it is placed — but not for ever: a peer whose robot
        // never reports (its odometry never started, issue 33) would hold the team still for
        // good. Its first pose normally follows its token within a period or two; after
        // PLACE_WAIT_STALES × stale_after without one, the team goes on without it, a robot
        // nobody can see being one nobody can keep clear of (README, "Safety").
        let (now, wait) = (own.at, PLACE_WAIT_STALES * self.cfg.stale_after);
        let unplaced = |j: usize| {
            j as u32 != self.id && self.has_token[j] && self.table[j].is_none() && now - self.token_at[j] <= wait
        };
        if !self.lockstep && (0..self.table.len()).any(unplaced) {
            self.safety_stats.waiting += 1;
            return Vec3::zeros();
        }
        // How long one command can act: a tick in lockstep; free-running, until the world's
        // watchdog stops the robot. A ROS 2 robot's own timeout is not ours to know (a TurtleBot
        // 3 keeps its last command): until our dead man's switch stops it, at the latest.
        let switch_s = self.cfg.stale_after + dt;
        let stop_s = match m.watchdog_s() {
            Some(w) if m.robots.is_some() => w.max(switch_s),
            Some(w) => w,
            None => switch_s,
        };
        // In lockstep every tick's command replaces the last: one period. Free-running over
        // links that may lose a command (`[world] dropout`), until the watchdog stops the robot.
        // Otherwise two periods: a command one tick late (a scheduling stall, jitter) is
        // covered, and every further one only uses up the margin — a shorter hold lets pairs
        // close in as fast as in lockstep, where a watchdog-long one held lined-up unicycles
        // back so long that they never formed (turtlebots-lineup, free-running).
        let hold_s = if self.lockstep {
            dt
        } else if m.world.dropout > 0.0 {
            stop_s.max(dt)
        } else {
            (2.0 * dt).min(stop_s.max(dt))
        };
        let limit = m.max_speed();
        let lag = (self.predictor.longest_loop_ticks() - 1) as f64 * dt;
        let own_speed = limit.unwrap_or(self.last_vel.norm().max(nominal.norm()));
        let is_member = &self.is_member;
        let neighbours = self.table.iter().enumerate().filter(|(j, _)| *j as u32 != self.id).filter_map(|(j, e)| {
            let e = e.as_ref()?;
            let speed = limit.unwrap_or(e.vel.norm());
            // A pose predicted `ahead` ticks (`predict = "full"`) is the sensed position plus the
            // commands still on their way: within `ahead` ticks of travel of the sensed one.
            let age = (e.tick.map_or(0, |k| tick.saturating_sub(k)) + e.ahead as u64) as f64 * dt;
            Some(if is_member[j] {
                Neighbour {
                    pos: e.pos,
                    grow: speed * (age + lag) + own_speed * lag,
                    cooperative: true,
                    speed,
                    wants: wants.get(j).copied().unwrap_or_else(Vec3::zeros),
                }
            } else {
                Neighbour {
                    pos: e.pos,
                    grow: speed * (stop_s + age + lag) + own_speed * lag,
                    cooperative: false,
                    speed,
                    wants: Vec3::zeros(),
                }
            })
        });
        let r = filter.command(own.pos, nominal, hold_s, neighbours);
        let st = &mut self.safety_stats;
        st.active += r.active as u64;
        st.resolving += r.resolving as u64;
        st.inside += r.inside as u64;
        // What we send is what the robot will do: scaled to the speed it executes unsaturated
        // (a scaling keeps every half-plane, each b being ≥ 0), so that our pose's command, and
        // the positions predicted from our commands (`predict = "full"`), are the robot's own.
        match m.max_command() {
            Some(l) if r.u.norm() > l => r.u * (l / r.u.norm()),
            _ => r.u,
        }
    }

    /// Our command of `tick`, remembered for the prediction and for our next pose.
    fn send(&mut self, epoch: u64, tick: u64, vel: Vec3, out: &mut Vec<CoreOutput>) {
        self.predictor.sent(tick, vel);
        self.last_vel = vel;
        out.push(CoreOutput::Command { epoch, tick, vel });
    }

    fn set_hold(&mut self, h: Hold, out: &mut Vec<CoreOutput>) {
        if h == self.hold {
            return;
        }
        let members = self.members.clone();
        self.hold = h;
        out.push(CoreOutput::Event(match h {
            Hold::None => Event::Moving { members },
            Hold::NoSensing => Event::HoldNoSensing { members },
            Hold::TooFewLive => Event::HoldTooFewLive { members },
            Hold::BadShape => Event::HoldDegenerateSubShape { members },
        }));
    }
}

/// How many ticks a peer's pose may be ahead of our own sensing ([`AgentCore`]'s
/// `pose_slack`): two, plus the ticks the emulated link's delay and jitter can put between the
/// sensing of two robots.
fn pose_slack(m: &Mission) -> u64 {
    let spread_s = (m.world.delay_ms + 2.0 * m.world.jitter_ms) / 1000.0;
    2 + (spread_s / m.dt()).ceil().min(1e6) as u64
}
