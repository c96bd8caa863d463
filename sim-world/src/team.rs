//! A whole team in one process: the real world node and the real agent nodes on a
//! deterministic in-process network, on a virtual clock (quinn-proto's `Pair` harness, made
//! library code). The simulator's perturbed path and the in-memory tests run on it, so delay,
//! dropout, faults and membership follow exactly the runtime's code.
//!
//! The network itself is perfect and instantaneous: what the mission's `[world]` section says
//! about links is emulated inside the nodes, as in the processes. Messages are delivered in the
//! order they were sent; timers fire in time order (ties: world first, then by robot id), so a
//! run is a function of the mission and its seed. Faults act on the agents as the processes'
//! signals do: `kill` removes an agent and its liveliness token, `restart` starts a fresh agent
//! with the same id (claimed at once: there is no rival here), `stop` freezes an agent (its
//! token stays; what is sent to it waits, as in a socket buffer), `cont` thaws it.

use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, VecDeque};

use agent::node::AgentNode;
use agent::AgentConfig;
use mission::event::{Event, EventRecord, Source};
use mission::keys::{Keys, Topic};
use mission::link::DelayQueue;
use mission::rng::Rng;
use mission::wire::Body;
use mission::{FaultAction, FaultSpec, Mission};

use mission::node::{Input, Transmit};

use crate::node::{Output, WorldConfig, WorldError, WorldNode};
use crate::object::ElasticObject;
use crate::summary::Applied;

/// The Unix time the virtual clock starts at in event stamps (0: stamps are virtual ms).
const UNIX_ORIGIN_MS: u64 = 0;

/// Why a fault schedule cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TeamError {
    #[error(transparent)]
    World(#[from] WorldError),
    #[error("fault {0}@{1}s: a world crash is a process fault (run it with `mission run`)")]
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
    Running(Box<AgentNode>),
    /// SIGSTOPped: what is sent to it waits in its inbox.
    Stopped(Box<AgentNode>, Vec<(Topic, Body)>),
}

/// A message in flight on the in-process network.
enum Msg {
    ToWorld(Topic, Body),
    ToAgent(u32, Topic, Body),
    /// A pose for every agent but its sender.
    Broadcast(u32, Body),
}

/// The world and its agents on one virtual clock.
pub struct Team {
    mission: Mission,
    /// The mission every agent reads (one copy for the team).
    shared: std::sync::Arc<Mission>,
    keys: Keys,
    world: WorldNode,
    agents: Vec<Slot>,
    /// How many times each robot's agent was started (its sessions' "zid"s).
    generation: Vec<u32>,
    cfg: AgentConfig,
    now: f64,
    timers: BinaryHeap<Reverse<Timer>>,
    /// The time each node's pending timer entry was pushed for (older entries are stale).
    scheduled_world: f64,
    scheduled: Vec<f64>,
    fifo: VecDeque<Msg>,
    /// A network that is not perfect (tests): each message takes latency ± jitter (s).
    bus: Option<(f64, f64, Rng)>,
    in_flight: DelayQueue<Msg>,
    faults: VecDeque<FaultSpec>,
    applied: Vec<Applied>,
    outputs: VecDeque<Output>,
}

impl Team {
    /// A team of `mission` (every agent started at t = 0), stepped in lockstep or free-running,
    /// with the mission's `[[fault]]` schedule. The world runs the whole duration.
    pub fn new(mission: &Mission, lockstep: bool) -> Result<Team, TeamError> {
        Team::new_inner(mission, lockstep, None)
    }

    fn new_inner(mission: &Mission, lockstep: bool, bus: Option<(f64, f64, Rng)>) -> Result<Team, TeamError> {
        let mut faults: Vec<FaultSpec> = mission.faults.clone();
        faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        FaultSpec::validate_schedule(&faults, mission.n(), mission.world.duration_s)?;
        if let Some(f) = faults.iter().find(|f| f.action.robot().is_none()) {
            return Err(TeamError::WorldFault(f.action.name(), f.at_s));
        }
        let cfg = WorldConfig {
            lockstep,
            paced: true,
            full_duration: true,
            // Every agent starts at once: the world steps when the last token is in.
            wait_agents_s: f64::INFINITY,
            checkpoint_every_s: None,
            status_every_s: None,
            unix_origin_ms: UNIX_ORIGIN_MS,
            frame_every_s: None,
        };
        let n = mission.n();
        let mut team = Team {
            keys: Keys::new(&mission.name),
            world: WorldNode::new(mission.clone(), cfg, 0.0)?,
            agents: (0..n).map(|_| Slot::Dead).collect(),
            generation: vec![0; n],
            cfg: AgentConfig::for_mission(mission),
            now: 0.0,
            timers: BinaryHeap::new(),
            scheduled_world: f64::INFINITY,
            scheduled: vec![f64::INFINITY; n],
            fifo: VecDeque::new(),
            bus,
            in_flight: DelayQueue::default(),
            faults: faults.into(),
            applied: Vec::new(),
            outputs: VecDeque::new(),
            shared: std::sync::Arc::new(mission.clone()),
            mission: mission.clone(),
        };
        // The world's token first, then every agent's: all up before the world's first tick.
        for i in 0..n as u32 {
            team.start_agent(i);
        }
        team.settle();
        team.world.handle_timeout(0.0);
        team.after_world();
        team.settle();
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
        Team::new_inner(mission, lockstep, Some((latency, jitter, Rng::new(seed))))
    }

    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// The virtual time (s).
    pub fn now(&self) -> f64 {
        self.now
    }

    pub fn world(&self) -> &WorldNode {
        &self.world
    }

    /// Robot `i`'s agent, if its process is running or stopped.
    pub fn agent(&self, i: u32) -> Option<&AgentNode> {
        match &self.agents[i as usize] {
            Slot::Running(a) | Slot::Stopped(a, _) => Some(a),
            Slot::Dead => None,
        }
    }

    /// Replaces the world's elastic object before the run (experiments that build their own).
    pub fn set_object(&mut self, object: Option<ElasticObject>) {
        self.world.set_object(object);
    }

    /// The faults applied so far, with their virtual times.
    pub fn applied(&self) -> &[Applied] {
        &self.applied
    }

    /// The world's next output (records, events, the summary), in order.
    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    /// Advances until the world has stepped once more or is done. Returns false when it was
    /// already done.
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
        if let Some(at) = self.in_flight.next_due() {
            if next_timer.is_none_or(|t| at < t.at) && self.faults.front().is_none_or(|f| at < f.at_s) {
                self.now = self.now.max(at);
                while let Some(m) = self.in_flight.pop_due(self.now) {
                    self.fifo.push_back(m);
                }
                self.settle();
                return true;
            }
        }
        let next_fault = self.faults.front().map(|f| f.at_s);
        match (next_timer, next_fault) {
            (_, Some(at)) if next_timer.is_none_or(|t| at <= t.at) => {
                self.now = self.now.max(at);
                let f = self.faults.pop_front().expect("peeked");
                self.apply(f);
            }
            (Some(t), _) => {
                self.timers.pop();
                self.now = self.now.max(t.at);
                match t.node {
                    Node::World => {
                        self.scheduled_world = f64::INFINITY;
                        self.world.handle_timeout(self.now);
                        self.after_world();
                    }
                    Node::Agent(i) => {
                        self.scheduled[i as usize] = f64::INFINITY;
                        if let Slot::Running(a) = &mut self.agents[i as usize] {
                            a.handle_timeout(self.now);
                            self.after_agent(i);
                        }
                    }
                }
            }
            (None, None) => return false,
            (None, Some(_)) => unreachable!("handled by the first arm"),
        }
        self.settle();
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
        let mut poses: Vec<(Topic, Body)> = Vec::new();
        while !self.fifo.is_empty() {
            let round: Vec<Msg> = self.fifo.drain(..).collect();
            for m in round {
                match m {
                    Msg::ToWorld(topic, body) => {
                        self.world.handle(now, Input::Typed { topic, body });
                        self.after_world();
                    }
                    Msg::ToAgent(i, topic, body) => self.deliver(i, topic, body),
                    Msg::Broadcast(from, body) => poses.push((Topic::Pose(from), body)),
                }
            }
            if !poses.is_empty() {
                for j in 0..self.agents.len() as u32 {
                    match &mut self.agents[j as usize] {
                        Slot::Running(a) => {
                            a.handle_typed(now, &poses);
                            self.after_agent(j);
                        }
                        Slot::Stopped(_, inbox) => {
                            inbox.extend(poses.iter().filter(|(t, _)| *t != Topic::Pose(j)).cloned());
                        }
                        Slot::Dead => {}
                    }
                }
                poses.clear();
            }
        }
    }

    fn deliver(&mut self, i: u32, topic: Topic, body: Body) {
        match &mut self.agents[i as usize] {
            Slot::Running(a) => {
                a.handle(self.now, Input::Typed { topic, body });
                self.after_agent(i);
            }
            Slot::Stopped(_, inbox) => inbox.push((topic, body)),
            Slot::Dead => {}
        }
    }

    /// Routes the world's transmits, collects its outputs, re-arms its timer.
    fn after_world(&mut self) {
        while let Some(Transmit { topic, body }) = self.world.poll_transmit() {
            if let Topic::Sense(i) = topic {
                self.send(Msg::ToAgent(i, topic, body));
            }
        }
        while let Some(o) = self.world.poll_output() {
            self.outputs.push_back(o);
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
        let Slot::Running(a) = &mut self.agents[i as usize] else { return };
        let mut sent = Vec::new();
        while let Some(Transmit { topic, body }) = a.poll_transmit() {
            sent.push(match topic {
                Topic::Pose(_) => Msg::Broadcast(i, body),
                _ => Msg::ToWorld(topic, body),
            });
        }
        let timeout = a.poll_timeout();
        for m in sent {
            self.send(m);
        }
        if let Some(at) = timeout {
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
        let mut a = AgentNode::new(self.shared.clone(), i, self.cfg, self.now, UNIX_ORIGIN_MS);
        a.handle(self.now, Input::Liveliness { key: &self.keys.alive_world("sim-world"), up: true });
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
        self.world.handle(self.now, Input::Liveliness { key: &key, up });
        self.after_world();
        for j in 0..self.agents.len() as u32 {
            if j == i {
                continue;
            }
            match &mut self.agents[j as usize] {
                Slot::Running(a) => {
                    a.handle(self.now, Input::Liveliness { key: &key, up });
                    self.after_agent(j);
                }
                // A frozen process learns of the token when it thaws; what it does with it is
                // sent then (its transmits wait in its queue until `cont`).
                Slot::Stopped(a, _) => a.handle(self.now, Input::Liveliness { key: &key, up }),
                Slot::Dead => {}
            }
        }
    }

    fn apply(&mut self, f: FaultSpec) {
        let unix_ms = UNIX_ORIGIN_MS + (self.now * 1000.0).round() as u64;
        self.applied.push(Applied { fault: f, unix_ms });
        self.outputs.push_back(Output::Event(EventRecord {
            t: None,
            unix_ms,
            source: Source::MissionRun,
            id: f.action.robot(),
            event: Event::Fault { action: f.action.kind(), at_s: f.at_s },
        }));
        match f.action {
            FaultAction::Kill(i) => {
                if !matches!(self.agents[i as usize], Slot::Dead) {
                    self.agents[i as usize] = Slot::Dead;
                    self.scheduled[i as usize] = f64::INFINITY;
                    self.token(i, false);
                }
            }
            FaultAction::Restart(i) => {
                if matches!(self.agents[i as usize], Slot::Dead) {
                    self.start_agent(i);
                }
            }
            FaultAction::Stop(i) => {
                if let Slot::Running(a) = std::mem::replace(&mut self.agents[i as usize], Slot::Dead) {
                    self.agents[i as usize] = Slot::Stopped(a, Vec::new());
                    self.scheduled[i as usize] = f64::INFINITY;
                }
            }
            FaultAction::Cont(i) => {
                if let Slot::Stopped(a, inbox) = std::mem::replace(&mut self.agents[i as usize], Slot::Dead) {
                    self.agents[i as usize] = Slot::Running(a);
                    for (topic, body) in inbox {
                        self.deliver(i, topic, body);
                    }
                    if let Slot::Running(a) = &mut self.agents[i as usize] {
                        a.handle_timeout(self.now);
                    }
                    self.after_agent(i);
                }
            }
            FaultAction::KillWorld | FaultAction::ResumeWorld => unreachable!("refused by Team::new"),
        }
    }
}
