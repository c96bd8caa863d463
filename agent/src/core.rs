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
use mission::safety::{Filter, FilterConfig};
use mission::{Dim, Mission, Predict};

use crate::peers::{Entry, FullTeam, LayerId, Peers, Pose, PoseBatch};
use crate::predict::Predictor;

mod guard;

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
        members: Arc<[u32]>,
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

thread_local! {
    /// The sub-team's positions of a command ([`AgentCore::command`]'s scratch).
    static SCRATCH: std::cell::Cell<Vec<Vec3>> = const { std::cell::Cell::new(Vec::new()) };
}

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
    /// Each peer's latest pose, and when it arrived.
    peers: Peers,
    /// early[j]: peer j's latest pose of an epoch not ours (yet): the world resumed and j
    /// heard it first, or a forgery. Taken into the table if our next epoch is that one.
    /// Allocated at the first such pose.
    early: Vec<Option<Entry>>,
    /// How many ticks ahead of our own sensing a peer's pose may be: peers hear the world's
    /// tick before us by at most the sensing link's spread (lockstep: one tick). A later tick
    /// is a forgery and refused, so it cannot hold back the peer's real poses.
    pose_slack: u64,
    /// Messages refused here, by reason.
    refused: std::collections::BTreeMap<&'static str, u64>,
    own: Option<Own>,
    members: Vec<u32>,
    /// Where we are in `members` (none: not a member).
    me_at: Option<usize>,
    /// The near members' law commands by robot id, for giving way (a buffer kept across ticks).
    wants: Vec<Vec3>,
    /// is_member[j]: j is in `members` (a pose is checked in O(1): a 1 000-robot team
    /// delivers a million poses per tick).
    is_member: Vec<bool>,
    /// Free-running: a peer with a token and a fresh pose is not a member yet; the next
    /// control tick takes it in (see [`AgentCore::join_waiting`]).
    join_waiting: bool,
    formation: Option<Arc<Formation>>,
    /// The whole team's formation, shared with the agents that share this.
    full_team: Arc<FullTeam>,
    lockstep: bool,
    /// Lockstep: the tick we sensed and still owe a command for.
    pending: Option<u64>,
    /// Lockstep: how many members (other than us) have no pose of the pending tick yet.
    missing: usize,
    /// The newest tick of the peers' poses of our epoch we hold (`None`: none): a sensing of a
    /// later tick knows that no peer has sent its pose of it yet without asking each.
    newest: Option<u64>,
    /// The world's list `members` was last set from ([`CoreInput::Sensed`]'s; `None` once set
    /// otherwise).
    members_src: Option<Arc<[u32]>>,
    /// The members are the whole team, in id order (known when they change, not asked a tick).
    everyone: bool,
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
            peers: Peers::new(n),
            early: Vec::new(),
            pose_slack,
            refused: Default::default(),
            own: None,
            members: Vec::new(),
            me_at: None,
            wants: Vec::new(),
            is_member: vec![false; n],
            join_waiting: false,
            formation: None,
            full_team: Arc::default(),
            lockstep: false,
            pending: None,
            missing: 0,
            newest: None,
            members_src: None,
            everyone: false,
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

    /// Shares the whole team's formation with every core given the same `full` (the in-process
    /// team's agents).
    pub fn share_full_team(&mut self, full: Arc<FullTeam>) {
        self.full_team = full;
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
        self.newest = None;
        let slack = self.pose_slack;
        let mut refused = 0;
        self.peers.update_all(|e| {
            let old = e.epoch != epoch;
            if old {
                e.epoch = epoch;
                e.tick = None;
            }
            old
        });
        for (j, early) in self.early.iter_mut().enumerate() {
            if let Some(e) = early.take() {
                match e.tick {
                    Some(t) if e.epoch == epoch && t <= tick + slack => {
                        let heard = self.peers.heard(j).max(e.at);
                        self.peers.set_heard(j, e, heard);
                        self.newest = self.newest.max(Some(t));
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
                // The list our members were last set from, shared by the world's sensings of a
                // tick and kept while the team stays the same: nothing to scan (issue 35).
                let same = self.members_src.as_ref().is_some_and(|a| Arc::ptr_eq(a, &members));
                let counted = if same { self.me_at.is_some() } else { members.contains(&self.id) };
                if lockstep && !counted {
                    // The world does not count us in this tick's team yet (a robot whose
                    // token it has not seen): nothing to compute, no membership to report —
                    // our first tick is the one whose member list includes us.
                    return;
                }
                if lockstep {
                    // Lockstep: the peers need our tick-k pose before anyone can command.
                    out.push(CoreOutput::Pose { epoch, tick, pos, vel: self.last_vel, ahead: 0 });
                    if !same {
                        let list = members.iter().copied().filter(|&m| (m as usize) < self.peers.len()).collect();
                        self.set_members(now, list, out);
                        self.members_src = Some(members);
                    }
                    self.pending = Some(tick);
                    // A silent member (hung) sends no pose of this tick: its last one stands in.
                    let others = self.members.iter().filter(|&&j| j != self.id && !silent.contains(&j));
                    self.missing = if self.newest.is_none_or(|t| t < tick) && silent.is_empty() {
                        // No pose of this tick has come yet: every other member's is missing.
                        self.members.len() - self.me_at.is_some() as usize
                    } else if self.newest.is_none_or(|t| t < tick) {
                        others.count()
                    } else {
                        others.filter(|&&j| self.peers.tick(j as usize) != Some(Some(tick))).count()
                    };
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
                self.pose(now, id, epoch, tick, || Pose { epoch, tick, pos, vel, ahead }, None, out)
            }
            CoreInput::PeerUp(id) => {
                if id != self.id && (id as usize) < self.peers.len() {
                    if !std::mem::replace(&mut self.has_token[id as usize], true) {
                        self.token_at[id as usize] = now;
                    }
                    // Only a peer with a fresh position can change the membership.
                    let fresh = self.peers.get(id as usize).is_some_and(|e| now - e.at <= self.cfg.stale_after);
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

    /// The poses of `batch`, all received at `now`, one after the other, as [`CoreInput::Pose`]
    /// each would be (a pose of our own is skipped). The table points at the batch's rows
    /// instead of copying them ([`crate::peers`]): what the in-process team hands every agent.
    pub fn handle_poses(&mut self, now: f64, batch: &Arc<PoseBatch>, out: &mut Vec<CoreOutput>) {
        let layer = self.peers.open(batch, now);
        let ids = batch.ids();
        let mut from = 0;
        if self.take_whole(batch, layer, out) {
            return;
        }
        // A lockstep team's every tick: poses of our epoch, none set aside, nobody silent. The
        // same steps as `pose`'s, with what cannot change between two poses read once.
        let lean = self.lockstep && self.early.is_empty() && self.silent.is_empty();
        if let Some((own_epoch, own_tick)) = self.own.as_ref().filter(|_| lean).map(|o| (o.epoch, o.tick)) {
            let (me, n, plausible) = (self.id, self.peers.len(), own_tick.saturating_add(self.pose_slack));
            while let Some(&id) = ids.get(from) {
                let j = id as usize;
                let (epoch, tick) = batch.stamp(j);
                if id != me && (j >= n || epoch != own_epoch || tick > plausible) {
                    break; // `pose` says what to do with it, and with the rest
                }
                from += 1;
                if id == me {
                    continue;
                }
                let old = self.peers.tick(j).flatten();
                if old.is_none_or(|o| tick >= o) {
                    self.peers.take(j, layer);
                    self.newest = self.newest.max(Some(tick));
                    if let (Some(k), true) = (self.pending, self.is_member[j]) {
                        match (old == Some(k), tick == k) {
                            (false, true) => self.missing -= 1,
                            (true, false) => self.missing += 1,
                            _ => {}
                        }
                    }
                }
                if self.pending.is_some() && self.missing == 0 {
                    self.try_lockstep(out);
                }
            }
        }
        // A pose is taken in on its epoch and tick alone; the rest is read where it is.
        for &id in &ids[from..] {
            let (epoch, tick) = batch.stamp(id as usize);
            self.pose(now, id, epoch, tick, || batch.pose(id as usize), Some(layer), out);
        }
    }

    /// A lockstep tick's batch of every robot's pose of the tick we owe a command for, newer
    /// than every pose we hold: each is taken, every member's is then in, and our command goes
    /// — as pose after pose would have it, with the poses after the last member's taken before
    /// the command, not after: the command reads only the members' (without a safety filter,
    /// which reads every robot's). False, and nothing done, for any other batch.
    fn take_whole(&mut self, batch: &PoseBatch, layer: LayerId, out: &mut Vec<CoreOutput>) -> bool {
        let Some((epoch, tick)) = batch.whole() else { return false };
        let Some(own) = self.own.as_ref() else { return false };
        let ours = own.epoch == epoch && tick <= own.tick.saturating_add(self.pose_slack);
        let fresh = self.newest.is_none_or(|t| t < tick);
        let lean = self.lockstep && self.early.is_empty() && self.silent.is_empty() && self.safety.is_none();
        if !(ours && fresh && lean && self.pending == Some(tick)) {
            return false;
        }
        self.peers.take_all(layer, self.id as usize);
        self.newest = Some(tick);
        // No member had this tick's pose (all were older): now every one has.
        self.missing = 0;
        self.try_lockstep(out);
        true
    }

    /// Peer `id`'s pose of tick `tick` of `epoch` (`pose` gives the whole of it), received at
    /// `now`: into its own slot, or (`layer`) as its row of a shared batch.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn pose(
        &mut self,
        now: f64,
        id: u32,
        epoch: u64,
        tick: u64,
        pose: impl Fn() -> Pose,
        layer: Option<LayerId>,
        out: &mut Vec<CoreOutput>,
    ) {
        if id == self.id || id as usize >= self.peers.len() {
            return;
        }
        let Some(own_tick) = self.own.as_ref().filter(|o| o.epoch == epoch).map(|o| o.tick) else {
            // Before our first sensing, or of an epoch not ours: set aside until we
            // know (see `new_epoch`).
            if self.early.is_empty() {
                self.early = vec![None; self.peers.len()];
            }
            if self.early[id as usize].replace(Entry::of(&pose(), now)).is_some_and(|e| e.epoch != epoch) {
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
        let j = id as usize;
        let old = self.peers.tick(j).flatten();
        if old.is_none_or(|o| tick >= o) {
            match layer {
                Some(l) => self.peers.take(j, l),
                None => self.peers.set(j, Entry::of(&pose(), now)),
            }
            self.newest = self.newest.max(Some(tick));
            if !self.early.is_empty() && self.early[j].take().is_some() {
                // Set aside from another epoch, now overtaken by this one's.
                self.refuse("epoch");
            }
            let counted = self.is_member[j] && (self.silent.is_empty() || !self.silent.contains(&id));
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
        } else if self.has_token[j] && !self.is_member[j] && self.peers.heard(j) == now {
            self.join_waiting = true;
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
        let live = |j: &usize| *j == me || (self.has_token[*j] && now - self.peers.heard(*j) <= stale);
        // Every tick, every agent, over every peer: compare in place, allocate only on a change.
        if (0..self.peers.len()).filter(live).eq(self.members.iter().map(|&j| j as usize)) {
            return;
        }
        let m: Vec<u32> = (0..self.peers.len()).filter(live).map(|j| j as u32).collect();
        self.set_members(now, m, out);
    }

    fn set_members(&mut self, now: f64, members: Vec<u32>, out: &mut Vec<CoreOutput>) {
        if members == self.members {
            return;
        }
        self.members_src = None;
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
        self.me_at = self.members.iter().position(|&j| j == self.id);
        self.everyone = self.peers.is_everyone(&self.members);
        // C_b⁺ and c_s of the sub-team are recomputed here, on a membership change only.
        let ids: Vec<usize> = self.members.iter().map(|&j| j as usize).collect();
        self.formation = if ids.len() >= 2 { self.full_team.formation(&self.mission, &ids) } else { None };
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
        if self.members.len() < 2 || self.me_at.is_none() {
            self.set_hold(Hold::TooFewLive, out);
            self.send(epoch, tick, Vec3::zeros(), out);
            return broadcast;
        }
        if self.formation.is_none() {
            self.set_hold(Hold::BadShape, out);
            self.send(epoch, tick, Vec3::zeros(), out);
            return broadcast;
        }
        // The sub-team's positions, in the thread's buffer (one for all the agents a thread
        // of the in-process team steps: it stays in cache): as they arrived, or predicted to
        // the tick our command acts (none: exactly as they arrived).
        let mut q = SCRATCH.take();
        q.clear();
        let full = self.predictor.mode() == Predict::Full;
        let p = &self.predictor;
        let me = self.me_at.expect("self is a member");
        // The whole team's poses of one batch, ours among them as we are now: the law reads
        // the batch's positions where they are (a lockstep team's every tick, no copy).
        let same = |a: Vec3, b: Vec3| a.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits());
        let shared = (p.mode() == Predict::None)
            .then(|| self.peers.whole_batch(self.everyone))
            .flatten()
            .filter(|b| same(b.positions()[me], me_then));
        if shared.is_some() {
            // Read where they are, below.
        } else if p.mode() == Predict::None {
            // Without prediction a peer's position is as it arrived (none yet: ours).
            self.peers.positions(&self.members, self.everyone, own.pos, &mut q);
            q[me] = me_then;
        } else {
            q.extend(self.members.iter().map(|&j| {
                if j == self.id {
                    if full {
                        own.pos
                    } else {
                        me_then
                    }
                } else {
                    match self.peers.get(j as usize) {
                        Some(Entry { pos, .. }) if full => pos,
                        Some(Entry { tick: Some(k), pos, vel, ahead, .. }) => {
                            p.peer(k + ahead as u64, pos, vel, acting)
                        }
                        Some(e) => e.pos,
                        None => own.pos,
                    }
                }
            }));
        }
        let f = self.formation.as_ref().expect("checked above");
        let target = own.goal;
        let ctl = &self.mission.controller;
        if full {
            // Every member rolled forward to `acting` with the law as the model (see `predict`).
            let peers = &self.peers;
            self.known.clear();
            self.known.extend(self.members.iter().map(|&j| match peers.get(j as usize) {
                Some(Entry { tick: Some(k), vel, ahead, .. }) if j != self.id => (k + ahead as u64, vel),
                _ => (acting, Vec3::zeros()),
            }));
            self.predictor.rollout(f, ctl, &target, tick, acting, me, &mut self.known, &mut q);
        }
        let q_all: &[Vec3] = shared.as_deref().map_or(&q, PoseBatch::positions);
        let s = f.snapshot(q_all, &target);
        let ks = ctl.needs_krick_sums().then(|| KrickSums::new(f, &s, q_all));
        let vel = ctl.command(&s, ks.as_ref(), me, q_all[me]);
        // Where the near mates want to go, from the same snapshot: the filter gives way to them
        // (`mission::safety`, giving way; beyond its band, a few separations, nobody does).
        let mut wants = std::mem::take(&mut self.wants);
        wants.clear();
        if let Some(reach) = self.safety.as_ref().and_then(|f| f.gives_way().then(|| f.give_way_reach())) {
            wants.resize(self.peers.len(), Vec3::zeros());
            for (m, &j) in self.members.iter().enumerate() {
                if m != me && (q_all[m] - q_all[me]).norm() < reach {
                    wants[j as usize] = ctl.command(&s, ks.as_ref(), m, q_all[m]);
                }
            }
        }
        let vel = self.guard(tick, vel, &wants);
        self.wants = wants;
        SCRATCH.set(q);
        self.set_hold(Hold::None, out);
        self.send(epoch, tick, vel, out);
        broadcast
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
