//! A whole team in one process: the real world node and the real agent nodes on a
//! deterministic in-process network, on a virtual clock (quinn-proto's `Pair` harness, made
//! library code). The simulator's perturbed path and the in-memory tests run on it, so delay,
//! dropout, faults and membership follow exactly the runtime's code.
//!
//! The network itself is perfect and instantaneous: what the mission's `[world]` section says
//! about links is emulated inside the nodes, as in the processes. Messages are delivered in the
//! order they were sent; timers fire in time order (ties: world first, then by robot id), so a
//! run is a function of the mission and its seed. The world node hands out the faults of the
//! `[[fault]]` schedule when they are due in simulated time ([`crate::faults`]); the team
//! applies them as `mission run`'s signals do and reports each back: `kill` removes an agent and
//! its liveliness token, `restart` starts a fresh agent with the same id (claimed at once: there
//! is no rival here), `stop` freezes an agent (its token stays; what is sent to it waits, as in
//! a socket buffer), `cont` thaws it. `kill-world` drops the world node (what it sent is lost,
//! and the records since its last checkpoint with it, as a resumed process cuts them);
//! `resume-world` builds a new one from that checkpoint (`WorldNode::resume`), with the events
//! the old one had kept for the fault reports. The faults of an outage are applied on the
//! virtual clock, (at_s − the crash's at_s) after the crash.
//!
//! ROS 2 robots (`[robots] kind = "ros2"`, issue 33) take the ROS 2 path, as the processes do:
//! the world's sensing of a robot goes through the simulated fleet ([`Fleet`]) as a CDR pose
//! sample with its rmw_zenoh attachment, to that robot's agent's port (`agent::robot::Robot`),
//! whose velocity samples (its own robot's, and the dead man's switch's zeros for a robot whose
//! agent has gone) go back through the fleet as the world's commands. The agents' ports watch
//! the same liveliness tokens as the nodes.

use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, VecDeque};
use std::sync::Arc;

use agent::node::AgentNode;
use agent::peers::{FullTeam, Pose, PoseBatch};
use agent::robot::{self, Robot};
use agent::ros2::RobotPort;
use agent::AgentConfig;
use mission::event::{EventRecord, Source};
use mission::keys::{Keys, Topic};
use mission::link::DelayQueue;
use mission::rng::Rng;
use mission::wire::{self, Body};
use mission::{FaultAction, FaultSpec, Mission};

use mission::node::{Input, Transmit};

use crate::faults::{self, Due, Stamp};
use crate::fleet::{Fleet, Outgoing};
use crate::node::{Checkpoint, Output, WorldConfig, WorldError, WorldNode};
use crate::object::ElasticObject;
use crate::par;

mod apply;

/// The Unix time the virtual clock starts at in event stamps (0: stamps are virtual ms).
const UNIX_ORIGIN_MS: u64 = 0;

/// Why a fault schedule cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TeamError {
    #[error(transparent)]
    World(#[from] WorldError),
    #[error("fault {0}@{1}s: the world is never resumed after it (add a resume-world)")]
    WorldFault(&'static str, f64),
    #[error("fault schedule: {0}")]
    Schedule(#[from] mission::FaultError),
}

/// Who a timer belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Node {
    World,
    Agent(u32),
}

#[derive(Clone, Copy, Debug)]
struct Timer {
    at: f64,
    node: Node,
}

impl PartialEq for Timer {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Timer {}
impl PartialOrd for Timer {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Timer {
    fn cmp(&self, o: &Self) -> Ordering {
        self.at.total_cmp(&o.at).then(self.node.cmp(&o.node))
    }
}

/// One robot's process.
enum Slot {
    /// Killed (or never started).
    Dead,
    Running(Box<Robot>),
    /// SIGSTOPped: what is sent to it waits in its inbox.
    Stopped(Box<Robot>, Vec<Inbound>),
}

/// What waits for a stopped agent.
enum Inbound {
    Typed(Topic, Body),
    /// A sample of its robot's pose topic.
    Pose(Vec<u8>),
    /// Its peers' poses of an instant.
    Batches(Vec<Arc<PoseBatch>>),
    /// A sample of the team's goal topic (issue 34).
    Goal(Vec<u8>),
}

/// A message in flight on the in-process network.
enum Msg {
    ToWorld(Topic, Body),
    ToAgent(u32, Topic, Body),
    /// A pose for every agent but its sender.
    Broadcast(u32, Body),
    /// A sample of robot i's ROS 2 pose topic (CDR), for its agent.
    RosPose(u32, Vec<u8>),
    /// A sample of robot i's ROS 2 velocity topic (CDR), for the fleet.
    RosCmd(u32, Vec<u8>),
    /// A sample of the team's ROS 2 goal topic (CDR), for agent i (`Some`) or the fleet.
    RosGoal(Option<u32>, Vec<u8>),
}

/// The world and its agents on one virtual clock.
pub struct Team {
    mission: Mission,
    /// The mission every agent reads (one copy for the team).
    shared: std::sync::Arc<Mission>,
    keys: Keys,
    world: WorldNode,
    /// ROS 2 robots: the simulated fleet at the world's edge.
    fleet: Option<Fleet>,
    agents: Vec<Slot>,
    /// How many times each robot's agent was started (its sessions' "zid"s).
    generation: Vec<u32>,
    /// silent[i]: robot i's odometry is never published ([`Team::with_silent_odometry`]).
    silent: Vec<bool>,
    /// How many of the world's next switch announcements each agent loses (a test's lossy link).
    lose: Vec<usize>,
    cfg: AgentConfig,
    now: f64,
    timers: BinaryHeap<Reverse<Timer>>,
    /// The time each node's pending timer entry was pushed for (older entries are stale).
    scheduled_world: f64,
    scheduled: Vec<f64>,
    fifo: VecDeque<Msg>,
    /// An empty buffer for [`Team::settle`]'s next round.
    spare: VecDeque<Msg>,
    /// A network that is not perfect (tests): each message takes latency ± jitter (s).
    bus: Option<(f64, f64, Rng)>,
    in_flight: DelayQueue<Msg>,
    world_cfg: WorldConfig,
    /// Faults the world handed out, to apply once the instant has settled.
    dues: VecDeque<Due>,
    /// Every fault applied, for a resumed world.
    stamps: Vec<Stamp>,
    /// The world is down (crashed): the faults of its outage, on the virtual clock
    /// `(at, index, fault, t)`.
    down: bool,
    plan: VecDeque<(f64, usize, FaultSpec, f64)>,
    /// The world's last checkpoint, and the events it kept for the fault reports.
    checkpoint: Option<Box<Checkpoint>>,
    history: Vec<EventRecord>,
    /// With a world crash in the schedule: the records since the last checkpoint, which a
    /// crash loses (as the process's records are cut back to it on resume).
    since_checkpoint: Option<Vec<Output>>,
    outputs: VecDeque<Output>,
    /// The whole team's formation, shared by its agents.
    full_team: Arc<FullTeam>,
    /// How many threads step the agents ([`crate::par`]).
    threads: usize,
    /// A benchmark's clock and what it measured ([`Team::profile`]).
    profile: Option<(fn() -> f64, Spent)>,
}

/// Where a team's time went ([`Team::profile`]): inside the agents' nodes (their law among
/// it), inside the world's; the rest of a step is the bus's (routing, batching, timers).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Spent {
    pub agents_s: f64,
    pub world_s: f64,
}

/// Which part of [`Spent`] a measured span goes to.
#[derive(Clone, Copy)]
enum Part {
    Agents,
    World,
}

/// One instant's broadcasts as shared batches: in the order sent, a new batch whenever a robot
/// broadcast twice.
fn batches(n: usize, poses: impl Iterator<Item = (u32, Body)>) -> Vec<Arc<PoseBatch>> {
    let mut out = Vec::new();
    let mut batch = PoseBatch::new(n);
    for (from, body) in poses {
        let Body::Pose { epoch, tick, pos, vel, ahead, .. } = body else { continue };
        let pose = Pose { epoch, tick, pos: wire::from_wire(pos), vel: wire::from_wire(vel), ahead };
        if !batch.push(from, pose) {
            out.push(Arc::new(std::mem::replace(&mut batch, PoseBatch::new(n))));
            batch.push(from, pose);
        }
    }
    out.push(Arc::new(batch));
    out
}

/// Message `m` for the agent in `slot`, at `now` (`goal_key`: a ROS 2 team's goal topic): taken
/// in by a running agent, kept for a stopped one.
fn take_in(slot: &mut Slot, now: f64, goal_key: Option<&str>, m: Inbound) {
    match slot {
        Slot::Running(a) => match m {
            Inbound::Typed(topic, body) => a.handle(now, Input::Typed { topic, body }),
            Inbound::Pose(payload) => a.handle_pose(now, &payload),
            Inbound::Batches(b) => a.handle_batches(now, &b),
            Inbound::Goal(payload) => a.handle_sample(now, goal_key.unwrap_or_default(), &payload),
        },
        Slot::Stopped(_, inbox) => inbox.push(m),
        Slot::Dead => {}
    }
}

impl Team {
    /// A team of `mission` (every agent started at t = 0), stepped in lockstep or free-running,
    /// with the mission's `[[fault]]` schedule. The world runs the whole duration.
    pub fn new(mission: &Mission, lockstep: bool) -> Result<Team, TeamError> {
        Team::new_inner(mission, lockstep, None, &[])
    }

    /// A team of ROS 2 robots (free-running) whose robots in `silent` never publish odometry,
    /// from the start: robots whose driver failed to boot while their agents run (issue 33).
    /// Their sensing is dropped at the fleet's edge; their agents have nothing to steer by.
    pub fn with_silent_odometry(mission: &Mission, silent: &[u32]) -> Result<Team, TeamError> {
        Team::new_inner(mission, false, None, silent)
    }

    fn new_inner(
        mission: &Mission,
        lockstep: bool,
        bus: Option<(f64, f64, Rng)>,
        silent: &[u32],
    ) -> Result<Team, TeamError> {
        let faults = faults::schedule(mission.faults.clone(), mission.n(), mission.world.duration_s)?;
        // A world crash needs its resume here: nothing else would ever end the run.
        let last_world = faults.iter().rfind(|f| f.action.robot().is_none());
        if let Some(f) = last_world.filter(|f| f.action == FaultAction::KillWorld) {
            return Err(TeamError::WorldFault(f.action.name(), f.at_s));
        }
        let crashes = last_world.is_some();
        let cfg = WorldConfig {
            lockstep,
            paced: true,
            full_duration: true,
            // Every agent starts at once: the world steps when the last token is in.
            wait_agents_s: f64::INFINITY,
            // Only a crash needs them (in memory), at the process's default interval.
            checkpoint_every_s: crashes.then_some(0.25),
            status_every_s: None,
            unix_origin_ms: UNIX_ORIGIN_MS,
            frame_every_s: None,
            faults: Some(Source::Simulator),
            observed: false,
            security: None,
        };
        let n = mission.n();
        let mut team = Team {
            keys: Keys::new(&mission.name),
            world: WorldNode::new(mission.clone(), cfg.clone(), 0.0)?,
            fleet: Fleet::new(mission, "sim-world", false),
            agents: (0..n).map(|_| Slot::Dead).collect(),
            generation: vec![0; n],
            silent: (0..n as u32).map(|i| silent.contains(&i)).collect(),
            lose: vec![0; n],
            cfg: AgentConfig::for_mission(mission),
            now: 0.0,
            timers: BinaryHeap::new(),
            scheduled_world: f64::INFINITY,
            scheduled: vec![f64::INFINITY; n],
            fifo: VecDeque::new(),
            spare: VecDeque::new(),
            bus,
            in_flight: DelayQueue::default(),
            world_cfg: cfg,
            dues: VecDeque::new(),
            stamps: Vec::new(),
            down: false,
            plan: VecDeque::new(),
            checkpoint: None,
            history: Vec::new(),
            since_checkpoint: crashes.then(Vec::new),
            outputs: VecDeque::new(),
            shared: std::sync::Arc::new(mission.clone()),
            mission: mission.clone(),
            full_team: Arc::default(),
            threads: 1,
            profile: None,
        };
        // The world's token first, then every agent's: all up before the world's first tick.
        for i in 0..n as u32 {
            team.start_agent(i);
        }
        team.settle();
        team.world.handle_timeout(0.0);
        team.after_world();
        team.settle();
        team.apply_dues();
        Ok(team)
    }

    /// The same team on a network whose every message takes `latency` ± `jitter` seconds
    /// (uniform, from `seed`), so messages overtake each other as on a real one. For tests of
    /// what must not depend on delivery order (lockstep's exactness).
    pub fn with_bus_delay(
        mission: &Mission,
        lockstep: bool,
        latency: f64,
        jitter: f64,
        seed: u64,
    ) -> Result<Team, TeamError> {
        Team::new_inner(mission, lockstep, Some((latency, jitter, Rng::new(seed))), &[])
    }

    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// The virtual time (s).
    pub fn now(&self) -> f64 {
        self.now
    }

    /// Steps the agents on `threads` threads (1: on the caller's alone). The records do not
    /// depend on it: each agent's step is its own, and their outputs are taken in id order.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    /// Measures, by `clock` (seconds, any origin), the time spent inside the nodes from now
    /// on (`mission bench --simulate`'s breakdown; each span costs two readings of it).
    pub fn profile(&mut self, clock: fn() -> f64) {
        self.profile = Some((clock, Spent::default()));
    }

    /// What [`Team::profile`] measured so far.
    pub fn spent(&self) -> Option<Spent> {
        self.profile.map(|p| p.1)
    }

    /// The profiler's reading now, if profiling.
    fn mark(&self) -> Option<f64> {
        self.profile.map(|(clock, _)| clock())
    }

    /// Books the time since `from` ([`Team::mark`]) to `part`.
    fn book(&mut self, from: Option<f64>, part: Part) {
        if let (Some((clock, spent)), Some(from)) = (self.profile.as_mut(), from) {
            let dt = clock() - from;
            match part {
                Part::Agents => spent.agents_s += dt,
                Part::World => spent.world_s += dt,
            }
        }
    }

    pub fn world(&self) -> &WorldNode {
        &self.world
    }

    /// Robot `i`'s agent, if its process is running or stopped.
    pub fn agent(&self, i: u32) -> Option<&AgentNode> {
        self.robot(i).map(Robot::node)
    }

    /// Robot `i`'s agent with its ROS 2 port, if its process is running or stopped.
    pub fn robot(&self, i: u32) -> Option<&Robot> {
        match &self.agents[i as usize] {
            Slot::Running(a) | Slot::Stopped(a, _) => Some(a),
            Slot::Dead => None,
        }
    }

    /// A hostile or broken publisher on robot `robot`'s ROS 2 pose topic: `payload` reaches
    /// its agent's port now, as the robot's own samples do (issue 33: forgeries tested in
    /// memory). ROS 2's topics are not authenticated; what the port can refuse, it refuses.
    pub fn forge_pose(&mut self, robot: u32, payload: Vec<u8>) {
        self.send(Msg::RosPose(robot, payload));
        self.settle();
    }

    /// Someone publishes `payload` on a ROS 2 team's goal topic (RViz2's "2D Goal Pose", issue
    /// 34): every agent and the world hear it, each through the network (the test bus's delay).
    pub fn publish_goal(&mut self, payload: Vec<u8>) {
        for j in 0..self.agents.len() as u32 {
            self.send(Msg::RosGoal(Some(j), payload.clone()));
        }
        self.send(Msg::RosGoal(None, payload));
        self.settle();
    }

    /// Agent `i` loses the world's next `n` switch announcements (`Body::Switch`), as a lossy
    /// link would: what `mission::switch`'s re-announcements bound.
    pub fn lose_switches(&mut self, i: u32, n: usize) {
        if let Some(l) = self.lose.get_mut(i as usize) {
            *l = n;
        }
    }

    /// An operator's `mission target` (request `nonce`): the world hears it now.
    pub fn retarget(&mut self, nonce: u64, goal: mission::wire::WireTarget) {
        self.send(Msg::ToWorld(Topic::Target, Body::Retarget { nonce, goal }));
        self.settle();
    }

    /// Replaces the world's elastic object before the run (experiments that build their own).
    pub fn set_object(&mut self, object: Option<ElasticObject>) {
        self.world.set_object(object);
    }

    /// The faults applied so far, with their simulated times and virtual-clock stamps.
    pub fn applied(&self) -> &[Stamp] {
        &self.stamps
    }

    /// Whether the world is down (between a crash and its resume).
    pub fn is_world_down(&self) -> bool {
        self.down
    }

    /// The world's next output (records, events, the summary), in order.
    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    /// Advances until the world has stepped once more (or was resumed from a checkpoint, at an
    /// earlier tick) or is done. Returns false when it did not step forward.
    pub fn step(&mut self) -> bool {
        let k = self.world.k();
        while !self.world.is_done() && self.world.k() == k {
            if !self.advance() {
                // Nothing can ever happen again (every node idle): end the run where it is.
                self.world.interrupt(self.now);
                self.after_world();
            }
        }
        self.world.k() > k
    }

    /// Runs to the end of the mission.
    pub fn run(&mut self) {
        while !self.world.is_done() {
            self.step();
        }
    }

    /// Processes the next instant: due faults, then the earliest timer. False if idle.
    fn advance(&mut self) -> bool {
        let next_timer = loop {
            match self.timers.peek() {
                Some(&Reverse(t)) if self.is_stale(t) => {
                    self.timers.pop();
                }
                Some(&Reverse(t)) => break Some(t),
                None => break None,
            }
        };
        let next_fault = self.plan.front().map(|p| p.0);
        if let Some(at) = self.in_flight.next_due() {
            if next_timer.is_none_or(|t| at < t.at) && next_fault.is_none_or(|f| at < f) {
                self.now = self.now.max(at);
                while let Some(m) = self.in_flight.pop_due(self.now) {
                    self.fifo.push_back(m);
                }
                self.settle();
                self.apply_dues();
                return true;
            }
        }
        match (next_timer, next_fault) {
            (_, Some(at)) if next_timer.is_none_or(|t| at <= t.at) => {
                self.now = self.now.max(at);
                let (_, index, f, t) = self.plan.pop_front().expect("peeked");
                self.apply_planned(index, f, t);
            }
            (Some(t), _) => {
                self.timers.pop();
                self.now = self.now.max(t.at);
                match t.node {
                    Node::World => {
                        self.scheduled_world = f64::INFINITY;
                        let t0 = self.mark();
                        self.world.handle_timeout(self.now);
                        self.book(t0, Part::World);
                        self.after_world();
                    }
                    Node::Agent(i) => {
                        self.scheduled[i as usize] = f64::INFINITY;
                        let t0 = self.mark();
                        if let Slot::Running(a) = &mut self.agents[i as usize] {
                            a.handle_timeout(self.now, 0);
                            self.book(t0, Part::Agents);
                            self.after_agent(i);
                        }
                    }
                }
            }
            (None, None) => return false,
            (None, Some(_)) => unreachable!("handled by the first arm"),
        }
        self.settle();
        self.apply_dues();
        true
    }

    fn is_stale(&self, t: Timer) -> bool {
        match t.node {
            Node::World => t.at != self.scheduled_world,
            Node::Agent(i) => t.at != self.scheduled[i as usize],
        }
    }

    /// Delivers every message in flight (and what they cause) at the current instant, in
    /// rounds: first what was sent to one node, in order, then the round's pose broadcasts
    /// receiver by receiver (each receiver gets the poses in the order they were sent). Any
    /// order of messages of one instant is one a network may deliver; this one keeps a
    /// receiver's state in cache while it takes in its peers' poses (a 1 000-robot team
    /// delivers a million a tick).
    fn settle(&mut self) {
        let now = self.now;
        let mut poses: Vec<(u32, Body)> = Vec::new();
        while !self.fifo.is_empty() {
            // The round's messages, in a buffer kept from the last round (no allocation a round).
            let mut taken = std::mem::replace(&mut self.fifo, std::mem::take(&mut self.spare));
            let mut round = taken.drain(..).peekable();
            while let Some(m) = round.next() {
                match m {
                    // A run of deliveries to distinct agents (an instant's sensing): each agent
                    // takes its own in parallel.
                    Msg::ToAgent(i, topic, body) if self.threads > 1 => {
                        let mut run = Vec::new();
                        run.resize_with(self.agents.len(), || None);
                        let mut order = vec![i];
                        run[i as usize] = Some(Inbound::Typed(topic, body));
                        while let Some(Msg::ToAgent(j, ..)) = round.peek() {
                            if run[*j as usize].is_some() {
                                break;
                            }
                            let Some(Msg::ToAgent(j, topic, body)) = round.next() else { unreachable!("peeked") };
                            run[j as usize] = Some(Inbound::Typed(topic, body));
                            order.push(j);
                        }
                        self.deliver_all(run, &order);
                    }
                    // A crashed world receives nothing.
                    Msg::ToWorld(..) if self.down => {}
                    Msg::ToWorld(topic, body) => {
                        let t0 = self.mark();
                        self.world.handle(now, Input::Typed { topic, body });
                        self.book(t0, Part::World);
                        self.after_world();
                    }
                    Msg::ToAgent(i, topic, body) => self.deliver(i, Inbound::Typed(topic, body)),
                    Msg::Broadcast(from, body) => poses.push((from, body)),
                    Msg::RosPose(i, payload) => self.deliver(i, Inbound::Pose(payload)),
                    Msg::RosGoal(Some(i), payload) => self.deliver(i, Inbound::Goal(payload)),
                    Msg::RosCmd(..) | Msg::RosGoal(None, _) if self.down => {}
                    Msg::RosGoal(None, payload) => {
                        if let (Some(fleet), Some(robots)) = (self.fleet.as_mut(), self.mission.robots.as_ref()) {
                            fleet.arrival(&mut self.world, &robots.goal_key(&self.mission.name), &payload, now);
                            self.after_world();
                        }
                    }
                    Msg::RosCmd(j, payload) => {
                        if let (Some(fleet), Some(robots)) = (self.fleet.as_mut(), self.mission.robots.as_ref()) {
                            fleet.arrival(&mut self.world, &robots.cmd_key(j), &payload, now);
                            self.after_world();
                        }
                    }
                }
            }
            drop(round);
            self.spare = taken;
            if !poses.is_empty() {
                let batches = batches(self.agents.len(), poses.drain(..));
                // Each agent takes the instant's poses on its own (its state, its link's draws):
                // in parallel, then what they send is routed in id order, as one at a time would.
                let mut none = vec![(); self.agents.len()];
                let t0 = self.mark();
                par::zip(self.threads, &mut self.agents, &mut none, |slot, _| match slot {
                    Slot::Running(a) => a.handle_batches(now, &batches),
                    Slot::Stopped(_, inbox) => inbox.push(Inbound::Batches(batches.clone())),
                    Slot::Dead => {}
                });
                self.book(t0, Part::Agents);
                for j in 0..self.agents.len() as u32 {
                    self.after_agent(j);
                }
            }
        }
    }

    fn deliver(&mut self, i: u32, m: Inbound) {
        let key = self.mission.robots.as_ref().map(|r| r.goal_key(&self.mission.name));
        let t0 = self.mark();
        take_in(&mut self.agents[i as usize], self.now, key.as_deref(), m);
        self.book(t0, Part::Agents);
        self.after_agent(i);
    }

    /// Delivers `run[j]` to each agent j (at most one message each) on the team's threads, then
    /// routes what they sent in `order`, as one delivery after the other would.
    fn deliver_all(&mut self, mut run: Vec<Option<Inbound>>, order: &[u32]) {
        let key = self.mission.robots.as_ref().map(|r| r.goal_key(&self.mission.name));
        let (now, key) = (self.now, key.as_deref());
        let t0 = self.mark();
        par::zip(self.threads, &mut self.agents, &mut run, |slot, m| {
            if let Some(m) = m.take() {
                take_in(slot, now, key, m);
            }
        });
        self.book(t0, Part::Agents);
        for &i in order {
            self.after_agent(i);
        }
    }

    /// Routes the world's transmits, collects its outputs, re-arms its timer.
    fn after_world(&mut self) {
        let unix_ns = UNIX_ORIGIN_MS as i64 * 1_000_000 + (self.now * 1e9) as i64;
        while let Some(t) = self.world.poll_transmit() {
            if t.topic == Topic::Goal {
                // A ROS 2 team's switch of target, for every agent (but those set to lose it).
                for j in 0..self.agents.len() as u32 {
                    match &mut self.lose[j as usize] {
                        0 => self.send(Msg::ToAgent(j, Topic::Goal, t.body.clone())),
                        lost => *lost -= 1,
                    }
                }
                continue;
            }
            let Topic::Sense(i) = t.topic else { continue };
            match self.fleet.as_mut().map(|f| f.outgoing(&self.world, &t, unix_ns)) {
                None | Some(Outgoing::Team) => self.send(Msg::ToAgent(i, t.topic, t.body)),
                Some(Outgoing::Robot(Some(p))) if !self.silent[p.robot as usize] => {
                    self.send(Msg::RosPose(p.robot, p.payload))
                }
                Some(Outgoing::Robot(_)) => {}
            }
        }
        while let Some(o) = self.world.poll_output() {
            match (o, self.since_checkpoint.as_mut()) {
                (Output::Fault(d), _) => {
                    if !self.world.is_fault_applied(d.index) && self.dues.iter().all(|x| x.index != d.index) {
                        self.dues.push_back(*d);
                    }
                }
                (Output::Checkpoint(ck), buffer) => {
                    self.outputs.extend(buffer.map(std::mem::take).unwrap_or_default());
                    self.checkpoint = Some(ck.clone());
                    self.outputs.push_back(Output::Checkpoint(ck));
                }
                (o @ Output::Record(_), Some(buffer)) => buffer.push(o),
                (o @ Output::Done(_), buffer) => {
                    self.outputs.extend(buffer.map(std::mem::take).unwrap_or_default());
                    self.outputs.push_back(o);
                }
                (o, _) => self.outputs.push_back(o),
            }
        }
        if let Some(at) = self.world.poll_timeout() {
            if at < self.scheduled_world {
                self.scheduled_world = at;
                self.timers.push(Reverse(Timer { at, node: Node::World }));
            }
        }
    }

    /// Routes agent `i`'s transmits and re-arms its timer.
    fn after_agent(&mut self, i: u32) {
        // One transmit at a time, straight onto the network (no buffer: this runs for every
        // agent at every instant).
        loop {
            let Slot::Running(a) = &mut self.agents[i as usize] else { return };
            let Some(t) = a.poll_transmit() else { break };
            self.send(match t {
                robot::Transmit::Team(Transmit { topic: Topic::Pose(_), body }) => Msg::Broadcast(i, body),
                robot::Transmit::Team(Transmit { topic, body }) => Msg::ToWorld(topic, body),
                robot::Transmit::Ros(r) => Msg::RosCmd(r.robot, r.payload),
            });
        }
        let Slot::Running(a) = &self.agents[i as usize] else { return };
        if let Some(at) = a.poll_timeout() {
            if at < self.scheduled[i as usize] {
                self.scheduled[i as usize] = at;
                self.timers.push(Reverse(Timer { at, node: Node::Agent(i) }));
            }
        }
    }

    /// Puts a message on the network: at once, or after the test bus's delay (a broadcast
    /// then becomes one message per receiver, each with its own delay).
    fn send(&mut self, m: Msg) {
        let Some((latency, jitter, rng)) = self.bus.as_mut() else {
            self.fifo.push_back(m);
            return;
        };
        let mut delay = || (*latency + if *jitter > 0.0 { rng.range(-*jitter, *jitter) } else { 0.0 }).max(0.0);
        match m {
            Msg::Broadcast(from, body) => {
                for j in (0..self.agents.len() as u32).filter(|&j| j != from) {
                    let at = self.now + delay();
                    self.in_flight.push(at, Msg::ToAgent(j, Topic::Pose(from), body.clone()));
                }
            }
            m => {
                let at = self.now + delay();
                self.in_flight.push(at, m);
            }
        }
    }

    fn zid(&self, i: u32) -> String {
        format!("sim{}", self.generation[i as usize])
    }

    /// Starts robot `i`'s agent: it sees every token alive (history), everyone sees its token.
    fn start_agent(&mut self, i: u32) {
        self.generation[i as usize] += 1;
        let mut node = AgentNode::new(self.shared.clone(), i, self.cfg, self.now, UNIX_ORIGIN_MS);
        node.share_full_team(self.full_team.clone());
        let port = RobotPort::new(
            &self.shared,
            i,
            self.cfg.stale_after,
            &self.zid(i),
            self.now,
            UNIX_ORIGIN_MS as i64 * 1_000_000,
        );
        let mut a = Robot::new(node, port, 0);
        if !self.down {
            a.handle(self.now, Input::Liveliness { key: &self.keys.alive_world("sim-world"), up: true });
        }
        for j in 0..self.agents.len() as u32 {
            if j != i && !matches!(self.agents[j as usize], Slot::Dead) {
                a.handle(self.now, Input::Liveliness { key: &self.keys.alive(j, &self.zid(j)), up: true });
            }
        }
        self.agents[i as usize] = Slot::Running(Box::new(a));
        self.scheduled[i as usize] = f64::INFINITY;
        self.after_agent(i);
        self.token(i, true);
    }

    /// Robot `i`'s token appeared or vanished: tell the world and every other agent.
    fn token(&mut self, i: u32, up: bool) {
        let key = self.keys.alive(i, &self.zid(i));
        if !self.down {
            self.world.handle(self.now, Input::Liveliness { key: &key, up });
            self.after_world();
        }
        self.tell_agents(&key, up, Some(i));
    }

    /// The world's token appeared or vanished, for every agent.
    fn world_token(&mut self, up: bool) {
        let key = self.keys.alive_world("sim-world");
        self.tell_agents(&key, up, None);
    }

    /// A liveliness change on `key`, for every agent but `except`. A frozen process learns of
    /// it when it thaws; what it does with it is sent then (its transmits wait in its queue
    /// until `cont`).
    fn tell_agents(&mut self, key: &str, up: bool, except: Option<u32>) {
        // Each agent on its own (a thousand agents hear every token of a thousand at the start),
        // then what they send is routed in id order.
        let now = self.now;
        let mut told: Vec<bool> = (0..self.agents.len() as u32).map(|j| Some(j) != except).collect();
        par::zip(self.threads, &mut self.agents, &mut told, |slot, told| {
            if !*told {
                return;
            }
            match slot {
                Slot::Running(a) | Slot::Stopped(a, _) => a.handle(now, Input::Liveliness { key, up }),
                Slot::Dead => {}
            }
        });
        for j in 0..self.agents.len() as u32 {
            if Some(j) != except {
                self.after_agent(j);
            }
        }
    }
}
