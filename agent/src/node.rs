//! The agent node, sans I/O: one robot's whole protocol as a state machine in the shape of
//! quinn-proto's `Connection`, around the controller core ([`crate::AgentCore`]). The `agent`
//! binary's driver and the simulator's in-process network run this same code.
//!
//! The contract:
//! - feed it with [`AgentNode::handle`] (bytes received on a key, a liveliness change, or a
//!   message already typed by an in-process network) and [`AgentNode::handle_timeout`];
//! - then drain [`AgentNode::poll_transmit`] until `None` (what to publish, on which topic);
//! - then sleep until [`AgentNode::poll_timeout`] or the next input. Only `handle` and
//!   `handle_timeout` change that answer; spurious wake-ups are harmless.
//!
//! What lives here: decoding and validation of what arrives (dropped and counted), the
//! mission's emulated link on received poses (delay, jitter, loss), the control timer, the
//! counters and their report to the world, and the events kept while the world is down (sent,
//! with their own timestamps, when it is back).

use std::collections::VecDeque;
use std::sync::Arc;

use mission::keys::{Keys, Token, TokenTable, Topic};
use mission::law::Vec3;
use mission::link::{DelayQueue, LinkModel};
pub use mission::node::{Input, Transmit};
use mission::rng::{stream, Rng};
use mission::wire::{self, Body, Counters};
use mission::Mission;

use crate::core::{AgentConfig, AgentCore, CoreInput, CoreOutput};
use crate::peers::{FullTeam, Pose, PoseBatch};

/// Events kept while the world is down (a few per second at most: membership and holds). Less
/// than the burst the world accepts from one agent (500), so that a backlog is not cut by the
/// world's rate limit; beyond it the oldest are kept and the rest counted (`events-unsent`).
pub const MAX_UNSENT_EVENTS: usize = 400;
/// Periods after an accepted sensing before the control tick (membership of a free-running
/// agent, and its hold when sensing stops) is due again: a sensing late by up to half a period
/// does not wake the agent in between.
pub const TICK_GRACE: f64 = 1.5;
/// Seconds between two reports of the counters to the world.
pub const STATS_EVERY_S: f64 = 1.0;

/// One robot's agent.
pub struct AgentNode {
    core: AgentCore,
    keys: Keys,
    id: u32,
    link: LinkModel,
    net_rng: Rng,
    delayed: DelayQueue<(u32, u64, u64, Vec3, Vec3, u32)>,
    tokens: TokenTable,
    /// Who holds a world token (several: a forgery, or a world and its stale twin).
    worlds: TokenTable,
    counters: Counters,
    /// What this node dropped before the core, by reason (the core counts its own refusals).
    dropped_by_reason: std::collections::BTreeMap<&'static str, u64>,
    world_up: bool,
    unsent: Vec<Body>,
    period: f64,
    /// Seconds after its sensing that a free-running robot broadcasts its position
    /// ([`AgentConfig::pose_phase`]), and the broadcast waiting for that moment.
    pose_delay: f64,
    deferred_pose: Option<(f64, Transmit)>,
    next_tick: f64,
    /// The last accepted sensing plus [`TICK_GRACE`] periods: no tick is due before (see
    /// [`AgentNode::tick_due`]).
    quiet_until: f64,
    next_stats: f64,
    unix_origin_ms: u64,
    out: Vec<CoreOutput>,
    transmits: VecDeque<Transmit>,
}

impl AgentNode {
    /// Robot `id`'s agent (the id was validated against the mission), started at `now`;
    /// its events are stamped `unix_origin_ms + 1000 · now`.
    pub fn new(
        mission: impl Into<Arc<Mission>>,
        id: u32,
        cfg: AgentConfig,
        now: f64,
        unix_origin_ms: u64,
    ) -> AgentNode {
        let mission: Arc<Mission> = mission.into();
        let link = LinkModel::from_spec(&mission.world);
        let net_rng = Rng::stream(mission.world.seed, stream::AGENT_NET + id as u64);
        let period = mission.dt();
        let pose_delay = cfg.pose_phase.clamp(0.0, 0.99) * period;
        AgentNode {
            keys: Keys::new(&mission.name),
            core: AgentCore::new(mission, id, cfg),
            id,
            link,
            net_rng,
            delayed: DelayQueue::default(),
            tokens: TokenTable::default(),
            worlds: TokenTable::default(),
            counters: Counters::default(),
            dropped_by_reason: Default::default(),
            world_up: false,
            unsent: Vec::new(),
            period,
            pose_delay,
            deferred_pose: None,
            next_tick: now,
            quiet_until: f64::NEG_INFINITY,
            next_stats: now + STATS_EVERY_S,
            unix_origin_ms,
            out: Vec::new(),
            transmits: VecDeque::new(),
        }
    }

    pub fn id(&self) -> u32 {
        self.id
    }

    /// The controller core (membership, formation).
    pub fn core(&self) -> &AgentCore {
        &self.core
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Whether robot `id`'s agent is up: some session holds its liveliness token (the one
    /// tracking of the team's tokens, which the ROS 2 port's dead man's switch reads too).
    pub fn peer_live(&self, id: u32) -> bool {
        self.tokens.is_live(id)
    }

    /// Events waiting for the world.
    pub fn unsent_events(&self) -> usize {
        self.unsent.len()
    }

    /// Feeds one input received at `now`.
    pub fn handle(&mut self, now: f64, input: Input<'_>) {
        self.counters.received += 1;
        match input {
            Input::Liveliness { key, up } => match self.keys.parse_token(key) {
                Some(Token::World { zid }) => {
                    if let Some(up) = self.worlds.apply(0, &zid, up) {
                        self.world_up = up;
                        self.core.handle(now, CoreInput::World(up), &mut self.out);
                    }
                }
                Some(Token::Robot { id, zid }) if (id as usize) < self.core.mission().n() => {
                    if let Some(live) = self.tokens.apply(id, &zid, up) {
                        let i = if live { CoreInput::PeerUp(id) } else { CoreInput::PeerDown(id) };
                        self.core.handle(now, i, &mut self.out);
                    }
                }
                _ => {}
            },
            Input::Message { key, payload } => {
                let n = self.core.mission().n();
                match self.keys.parse_topic(key) {
                    Some(topic) => match wire::decode_for_key(payload, &self.core.mission().name, n, topic.id()) {
                        Ok(body) => self.body(now, topic, &body),
                        Err(e) => {
                            tracing::debug!(%key, error = %e, "dropped message");
                            self.drop_msg(e.reason());
                        }
                    },
                    None => self.drop_msg("bad-key"),
                }
            }
            Input::Typed { topic, body } => self.body(now, topic, &body),
            Input::Dropped { reason, n } => {
                self.counters.dropped += n;
                *self.dropped_by_reason.entry(reason).or_default() += n;
            }
        }
        self.flush(now);
    }

    /// Feeds messages of an in-process network that all arrived at `now`, as [`Input::Typed`]
    /// one after the other would (the simulator hands an agent its peers' poses of an instant
    /// in one call). A pose of our own is skipped: a subscriber never receives its own.
    pub fn handle_typed(&mut self, now: f64, msgs: &[(Topic, Body)]) {
        for (topic, body) in msgs {
            if *topic != Topic::Pose(self.id) {
                self.counters.received += 1;
                self.body(now, *topic, body);
            }
        }
        self.flush(now);
    }

    /// Feeds the poses one instant's broadcasts brought, `batch` after batch, as
    /// [`AgentNode::handle_typed`] would. Through a link that emulates nothing the core points
    /// at the shared rows ([`AgentCore::handle_poses`]); through one that delays or loses,
    /// each pose takes its own draw, in order, as it would alone.
    pub fn handle_batches(&mut self, now: f64, batches: &[Arc<PoseBatch>]) {
        for batch in batches {
            if self.link.is_ideal() {
                self.counters.received += (batch.len() - batch.has(self.id) as usize) as u64;
                self.core.handle_poses(now, batch, &mut self.out);
            } else {
                let me = self.id;
                for (id, p) in batch.iter().filter(|&(id, _)| id != me) {
                    self.counters.received += 1;
                    self.pose(now, id, p);
                }
            }
        }
        self.flush(now);
    }

    /// Shares the whole team's formation with the other agents given the same `full`.
    pub fn share_full_team(&mut self, full: Arc<FullTeam>) {
        self.core.share_full_team(full);
    }

    /// The time has come (see [`AgentNode::poll_timeout`]).
    pub fn handle_timeout(&mut self, now: f64) {
        if self.deferred_pose.as_ref().is_some_and(|(at, _)| now >= *at) {
            let (_, t) = self.deferred_pose.take().expect("checked");
            self.transmits.push_back(t);
        }
        while let Some((id, epoch, tick, pos, vel, ahead)) = self.delayed.pop_due(now) {
            self.core.handle(now, CoreInput::Pose { id, epoch, tick, pos, vel, ahead }, &mut self.out);
        }
        if now >= self.tick_due() {
            self.core.handle(now, CoreInput::Tick, &mut self.out);
            // Missed ticks are skipped, not made up (tokio's `MissedTickBehavior::Skip`).
            let behind = ((now - self.next_tick) / self.period).floor() + 1.0;
            self.next_tick += behind * self.period;
        }
        if now >= self.next_stats {
            self.transmits.push_back(self.stats());
            self.next_stats = now + STATS_EVERY_S;
        }
        self.flush(now);
    }

    /// An event the node's owner observed (a ROS 2 robot's port: a switch of target), sent as
    /// the core's own are.
    pub fn report(&mut self, now: f64, event: mission::event::Event) {
        self.out.push(CoreOutput::Event(event));
        self.flush(now);
    }

    /// The counters' last report, for a clean stop.
    pub fn shutdown(&mut self) -> Transmit {
        self.stats()
    }

    /// The next message to publish.
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        self.transmits.pop_front()
    }

    /// When [`AgentNode::handle_timeout`] is next due.
    pub fn poll_timeout(&self) -> Option<f64> {
        let mut t = self.tick_due().min(self.next_stats);
        if let Some((at, _)) = &self.deferred_pose {
            t = t.min(*at);
        }
        Some(self.delayed.next_due().map_or(t, |d| d.min(t)))
    }

    /// When the control tick is next due: the next point of its grid, but while the world's
    /// sensing flows (each refreshes the membership) not before the next sensing is overdue,
    /// unless a peer waits to be taken in.
    fn tick_due(&self) -> f64 {
        if self.next_tick >= self.quiet_until || self.core.join_waiting() {
            return self.next_tick;
        }
        let skipped = ((self.quiet_until - self.next_tick) / self.period).ceil();
        self.next_tick + skipped * self.period
    }

    /// Everything this agent dropped, by reason: the node's (decoding, keys, the emulated
    /// link) and the core's refusals (epochs, ticks).
    pub fn dropped_by_reason(&self) -> std::collections::BTreeMap<String, u64> {
        let mut all: std::collections::BTreeMap<String, u64> = Default::default();
        for (r, n) in self.dropped_by_reason.iter().chain(self.core.refused()) {
            *all.entry(r.to_string()).or_default() += n;
        }
        all
    }

    fn drop_msg(&mut self, reason: &'static str) {
        self.counters.dropped += 1;
        *self.dropped_by_reason.entry(reason).or_default() += 1;
    }

    fn stats(&self) -> Transmit {
        let mut counters = self.counters;
        counters.dropped += self.core.refused().values().sum::<u64>();
        let body = Body::Stats { id: self.id, counters, dropped_by_reason: self.dropped_by_reason() };
        Transmit { topic: Topic::Stats(self.id), body }
    }

    fn body(&mut self, now: f64, topic: Topic, body: &Body) {
        match (topic, body) {
            (Topic::Sense(i), Body::Sensed { epoch, tick, pos, goal, lockstep, members, held, silent, .. })
                if i == self.id =>
            {
                let (epoch, tick, pos, goal, lockstep, members, held) =
                    (*epoch, *tick, *pos, goal.spec().target, *lockstep, members.clone(), *held);
                let (pos, silent) = (wire::from_wire(pos), silent.clone());
                let input = CoreInput::Sensed { epoch, tick, pos, goal, lockstep, members, held, silent };
                self.core.handle(now, input, &mut self.out);
                // An accepted sensing refreshed the membership, and is fresh: the control tick
                // has nothing to do until the next sensing is overdue. While the world senses
                // every period the tick never fires, one wake-up per period less (issue 24);
                // when sensing stops it fires every period again, as before.
                if self.core.sensed_at() == Some(now) {
                    self.quiet_until = now + TICK_GRACE * self.period;
                }
            }
            (Topic::Pose(_), &Body::Pose { id, epoch, tick, pos, vel, ahead }) if id != self.id => {
                let (pos, vel) = (wire::from_wire(pos), wire::from_wire(vel));
                self.pose(now, id, Pose { epoch, tick, pos, vel, ahead })
            }
            // Our own id on the pose key: nobody else may speak for us (we never hear our own).
            (Topic::Pose(_), Body::Pose { .. }) => self.drop_msg("own-id"),
            _ => self.drop_msg("wrong-body-for-key"),
        }
    }

    /// A peer's pose, through the team link's emulated delay and loss (applied on reception).
    fn pose(&mut self, now: f64, id: u32, Pose { epoch, tick, pos, vel, ahead }: Pose) {
        match self.link.draw_s(&mut self.net_rng) {
            None => self.drop_msg("emulated-loss"),
            Some(d) if d > 0.0 => {
                self.counters.delayed += 1;
                self.delayed.push(now + d, (id, epoch, tick, pos, vel, ahead));
            }
            Some(_) => {
                let pose = CoreInput::Pose { id, epoch, tick, pos, vel, ahead };
                self.core.handle(now, pose, &mut self.out)
            }
        }
    }

    /// Turns the core's outputs into transmits.
    fn flush(&mut self, now: f64) {
        let id = self.id;
        for o in std::mem::take(&mut self.out) {
            let t = match o {
                CoreOutput::Pose { epoch, tick, pos, vel, ahead } => {
                    let body = Body::Pose { id, epoch, tick, pos: wire::to_wire(pos), vel: wire::to_wire(vel), ahead };
                    let t = Transmit { topic: Topic::Pose(id), body };
                    if self.core.is_lockstep() || self.pose_delay <= 0.0 {
                        t
                    } else {
                        // A newer sensing replaces a broadcast still waiting (only the
                        // latest position is worth sending).
                        if self.deferred_pose.replace((now + self.pose_delay, t)).is_none() {
                            self.counters.sent += 1;
                        }
                        continue;
                    }
                }
                CoreOutput::Command { epoch, tick, vel } => {
                    Transmit { topic: Topic::Cmd(id), body: Body::Command { id, epoch, tick, vel: wire::to_wire(vel) } }
                }
                CoreOutput::Event(event) => {
                    event.log(mission::event::Source::Agent, Some(id));
                    let unix_ms = self.unix_origin_ms + (now * 1000.0).round().max(0.0) as u64;
                    let body = Body::Event { id, unix_ms, event };
                    // Events go to the world's records: while it is down they wait here, with
                    // their original timestamps, and follow it when it comes back.
                    if !self.world_up {
                        if self.unsent.len() < MAX_UNSENT_EVENTS {
                            self.unsent.push(body);
                        } else {
                            *self.dropped_by_reason.entry("events-unsent").or_default() += 1;
                        }
                        continue;
                    }
                    for b in self.unsent.drain(..) {
                        self.counters.sent += 1;
                        self.transmits.push_back(Transmit { topic: Topic::Event(id), body: b });
                    }
                    Transmit { topic: Topic::Event(id), body }
                }
            };
            self.counters.sent += 1;
            self.transmits.push_back(t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOAL: mission::wire::WireTarget =
        mission::wire::WireTarget { centroid: [0.0; 3], theta: 0.0, axis: [0.0, 0.0, 1.0], scale: 1.0, hold_s: 0.0 };
    use mission::event::Event;

    fn mission(world: &str) -> Mission {
        let text = format!(
            "name = \"t\"\n[shape]\npoints = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\n[[target]]\ncentroid = [0.0, 0.0]\n\
             [control]\nlaw = \"decoupled\"\n[world]\n{world}\n"
        );
        Mission::parse("t.toml", &text).unwrap()
    }

    fn drain(a: &mut AgentNode) -> Vec<Transmit> {
        std::iter::from_fn(|| a.poll_transmit()).collect()
    }

    fn sensed(tick: u64) -> Body {
        Body::Sensed {
            id: 0,
            epoch: 1,
            tick,
            t: 0.0,
            pos: [0.0; 3],
            target: 0,
            goal: GOAL,
            lockstep: false,
            members: Default::default(),
            held: None,
            silent: Vec::new(),
        }
    }

    #[test]
    fn events_wait_while_the_world_is_down_and_follow_it_with_their_own_stamps() {
        let m = mission("");
        let keys = Keys::new("t");
        let mut a = AgentNode::new(m.clone(), 0, AgentConfig::for_mission(&m), 0.0, 1_000_000);
        a.handle(0.0, Input::Liveliness { key: &keys.alive_world("w"), up: true });
        a.handle(0.1, Input::Liveliness { key: &keys.alive(1, "z1"), up: true });
        drain(&mut a);
        a.handle(0.5, Input::Liveliness { key: &keys.alive_world("w"), up: false });
        // While the world is down, the agent holds still and keeps what it observes.
        a.handle(0.6, Input::Typed { topic: Topic::Sense(0), body: sensed(1) });
        let out = drain(&mut a);
        assert!(out.iter().all(|t| !matches!(t.body, Body::Event { .. })), "an event was sent to a world that is down");
        assert!(a.unsent_events() >= 2, "world-down and the hold were not kept");
        a.handle(2.0, Input::Liveliness { key: &keys.alive_world("w"), up: true });
        let sent: Vec<(u64, Event)> = drain(&mut a)
            .into_iter()
            .filter_map(|t| match t.body {
                Body::Event { unix_ms, event, .. } => Some((unix_ms, event)),
                _ => None,
            })
            .collect();
        assert_eq!(sent.first().map(|e| (e.0, e.1.clone())), Some((1_000_500, Event::WorldDown {})));
        assert!(sent.iter().any(|(ms, e)| *ms == 1_000_600 && matches!(e, Event::Membership { .. })), "{sent:?}");
        assert_eq!(sent.last().map(|e| e.1.clone()), Some(Event::WorldUp {}));
        assert_eq!(a.unsent_events(), 0);
    }

    #[test]
    fn free_running_the_command_leaves_at_once_and_the_pose_half_a_period_later() {
        let m = mission("");
        let keys = Keys::new("t");
        let mut a = AgentNode::new(m.clone(), 0, AgentConfig::for_mission(&m), 0.0, 0);
        a.handle(0.0, Input::Liveliness { key: &keys.alive_world("w"), up: true });
        a.handle(0.0, Input::Liveliness { key: &keys.alive(1, "z1"), up: true });
        a.handle(
            0.99,
            Input::Typed {
                topic: Topic::Pose(1),
                body: Body::Pose { id: 1, epoch: 1, tick: 0, pos: [1.0, 0.0, 0.0], vel: [0.0; 3], ahead: 0 },
            },
        );
        a.handle_timeout(0.995);
        drain(&mut a);
        a.handle(1.0, Input::Typed { topic: Topic::Sense(0), body: sensed(7) });
        let out: Vec<Transmit> = drain(&mut a).into_iter().filter(|t| !matches!(t.topic, Topic::Event(_))).collect();
        assert_eq!(
            out.iter().map(|t| t.topic).collect::<Vec<_>>(),
            [Topic::Cmd(0)],
            "the command alone leaves with the sensing"
        );
        let Body::Command { vel, .. } = out[0].body else { panic!("{:?}", out[0].body) };
        assert!(vel != [0.0; 3], "a team of two at distinct places moves");
        // The broadcast is due half a period (10 ms at 100 Hz) after the sensing.
        let due = a.poll_timeout().unwrap();
        assert!(due <= 1.005 + 1e-12, "the node does not ask to be woken for its pose: {due}");
        a.handle_timeout(1.004);
        assert!(drain(&mut a).iter().all(|t| t.topic != Topic::Pose(0)), "the pose left early");
        a.handle_timeout(1.005);
        let poses: Vec<Body> =
            drain(&mut a).into_iter().filter(|t| t.topic == Topic::Pose(0)).map(|t| t.body).collect();
        // It carries the command that left (the peers' prediction extrapolates with it).
        assert_eq!(poses, [Body::Pose { id: 0, epoch: 1, tick: 7, pos: [0.0; 3], vel, ahead: 0 }]);

        // Lockstep: the pose goes at once (the team waits for it), with no command yet.
        let mut b = AgentNode::new(m.clone(), 0, AgentConfig::for_mission(&m), 0.0, 0);
        b.handle(0.0, Input::Liveliness { key: &keys.alive_world("w"), up: true });
        let lock = Body::Sensed {
            id: 0,
            epoch: 1,
            tick: 3,
            t: 0.0,
            pos: [0.0; 3],
            target: 0,
            goal: GOAL,
            lockstep: true,
            members: vec![0, 1].into(),
            held: None,
            silent: Vec::new(),
        };
        b.handle(0.5, Input::Typed { topic: Topic::Sense(0), body: lock });
        let out: Vec<Topic> =
            drain(&mut b).into_iter().map(|t| t.topic).filter(|t| !matches!(t, Topic::Event(_))).collect();
        assert_eq!(out, [Topic::Pose(0)]);

        // A lockstep tick whose member list leaves us out (the world has not seen our token
        // yet, as after a restart): nothing to compute and no membership to report.
        let mut c = AgentNode::new(m.clone(), 2, AgentConfig::for_mission(&m), 0.0, 0);
        c.handle(0.0, Input::Liveliness { key: &keys.alive_world("w"), up: true });
        drain(&mut c);
        let early = Body::Sensed {
            id: 2,
            epoch: 1,
            tick: 9,
            t: 0.0,
            pos: [0.0; 3],
            target: 0,
            goal: GOAL,
            lockstep: true,
            members: vec![0, 1].into(),
            held: None,
            silent: Vec::new(),
        };
        c.handle(0.5, Input::Typed { topic: Topic::Sense(2), body: early });
        assert!(drain(&mut c).is_empty(), "an agent outside the world's team spoke");
        assert!(c.core().members().is_empty(), "{:?}", c.core().members());
    }

    #[test]
    fn while_sensing_flows_the_tick_never_wakes_the_agent_and_when_it_stops_the_agent_holds() {
        let m = mission("");
        let keys = Keys::new("t");
        let period = m.dt();
        let cfg = AgentConfig::for_mission(&m);
        let mut a = AgentNode::new(m.clone(), 0, cfg, 0.0, 0);
        a.handle(0.0, Input::Liveliness { key: &keys.alive_world("w"), up: true });
        let mut woken = 0;
        let mut t = 0.0;
        for tick in 1..=50u64 {
            t = tick as f64 * period;
            a.handle(t, Input::Typed { topic: Topic::Sense(0), body: sensed(tick) });
            // Until the next sensing the agent is woken for its pose broadcast only.
            let next = t + period;
            while let Some(due) = a.poll_timeout().filter(|d| *d < next) {
                a.handle_timeout(due);
                // The counters' report once a second is the one other reason.
                let out = drain(&mut a);
                if out.iter().any(|x| x.topic == Topic::Pose(0)) {
                    assert!(due <= t + period / 2.0 + 1e-12, "the pose left at {due} after a sensing at {t}");
                    woken += 1;
                } else {
                    assert!(out.iter().any(|x| x.topic == Topic::Stats(0)), "woken at {due} for nothing: {out:?}");
                }
            }
        }
        assert_eq!(woken, 50, "one pose per period");
        // The sensing stops: the tick fires again, and once the last sensing is stale the
        // agent holds.
        let mut held_at = None;
        while held_at.is_none() {
            let due = a.poll_timeout().unwrap();
            assert!(due - t < cfg.stale_after + 2.0 * period, "no hold {} s after the last sensing", due - t);
            a.handle_timeout(due);
            if drain(&mut a).iter().any(|x| matches!(x.body, Body::Event { event: Event::HoldNoSensing { .. }, .. })) {
                held_at = Some(due);
            }
        }
        let late = held_at.unwrap() - t;
        assert!(
            late > cfg.stale_after && late <= cfg.stale_after + period + 1e-9,
            "held {late} s after the last sensing"
        );
    }

    #[test]
    fn received_poses_go_through_the_missions_link_and_wake_the_driver_when_due() {
        let m = mission("delay_ms = 40.0");
        let mut a = AgentNode::new(m.clone(), 0, AgentConfig::for_mission(&m), 0.0, 0);
        a.handle_timeout(0.0);
        a.handle(0.99, Input::Liveliness { key: &Keys::new("t").alive(1, "z"), up: true });
        a.handle(0.995, Input::Typed { topic: Topic::Sense(0), body: sensed(1) });
        drain(&mut a);
        let pose = Body::Pose { id: 1, epoch: 1, tick: 3, pos: [1.0, 0.0, 0.0], vel: [0.0; 3], ahead: 0 };
        a.handle(1.0, Input::Typed { topic: Topic::Pose(1), body: pose.clone() });
        assert_eq!(a.counters().delayed, 1);
        let due = a.poll_timeout().unwrap();
        // The control timer (every 10 ms) comes first; the pose is released 40 ms after arrival.
        assert!(due <= 1.04 + 1e-9);
        let mut t = 1.0;
        while t < 1.04 - 1e-9 {
            t = a.poll_timeout().unwrap().max(t);
            a.handle_timeout(t.min(1.039));
            if t >= 1.039 {
                break;
            }
        }
        assert_eq!(a.core().members(), [0], "the pose arrived before its delay");
        a.handle_timeout(1.05);
        assert_eq!(a.core().members(), [0, 1], "the delayed pose never arrived");
        // Garbage on a pose key is dropped and counted, never panics.
        let before = a.counters().dropped;
        a.handle(1.06, Input::Message { key: "deformo/t/pose/1", payload: &[1, 2, 3] });
        a.handle(1.06, Input::Message { key: "deformo/t/pose/zz", payload: &wire::encode("t", &pose) });
        assert_eq!(a.counters().dropped, before + 2);
    }

    /// Issue 11: a well-formed forged `Pose { tick: u64::MAX }` used to make every real pose of
    /// that peer look old for good, and a forged sensing froze the robot. Now a pose beyond what
    /// the world can have sensed is refused, a forged sensing holds only while fresh, and a new
    /// world epoch (a resumed world, whose ticks restart) resets what ticks are compared with.
    #[test]
    fn forged_ticks_are_refused_and_a_new_epoch_restarts_the_ticks() {
        let m = mission("");
        let keys = Keys::new("t");
        let mut a = AgentNode::new(m.clone(), 0, AgentConfig::for_mission(&m), 0.0, 0);
        a.handle(0.0, Input::Liveliness { key: &keys.alive_world("w"), up: true });
        a.handle(0.0, Input::Liveliness { key: &keys.alive(1, "z1"), up: true });
        let pose = |epoch, tick, x| Input::Typed {
            topic: Topic::Pose(1),
            body: Body::Pose { id: 1, epoch, tick, pos: [x, 0.0, 0.0], vel: [0.0; 3], ahead: 0 },
        };
        let sense = |epoch, tick| Input::Typed {
            topic: Topic::Sense(0),
            body: Body::Sensed {
                id: 0,
                epoch,
                tick,
                t: 0.0,
                pos: [0.0; 3],
                target: 0,
                goal: GOAL,
                lockstep: false,
                members: Default::default(),
                held: None,
                silent: Vec::new(),
            },
        };
        a.handle(0.0, sense(1, 10));
        a.handle(0.001, pose(1, u64::MAX, 9.0));
        a.handle(0.002, pose(1, 10, 1.0));
        a.handle_timeout(0.01);
        assert_eq!(a.core().members(), [0, 1], "the real pose was held back by the forged one");
        assert_eq!(a.dropped_by_reason().get("future-tick"), Some(&1));
        // A forged sensing far ahead holds back real sensings only while it is fresh.
        let cmd_ticks = |a: &mut AgentNode| -> Vec<u64> {
            drain(a)
                .into_iter()
                .filter_map(|t| match t.body {
                    Body::Command { tick, .. } => Some(tick),
                    _ => None,
                })
                .collect()
        };
        cmd_ticks(&mut a);
        a.handle(0.02, sense(1, u64::MAX));
        a.handle(0.03, sense(1, 12));
        assert_eq!(cmd_ticks(&mut a), [u64::MAX], "a fresh newer sample overtakes an older one");
        let stale = AgentConfig::for_mission(&m).stale_after;
        a.handle(0.02 + stale + 0.01, sense(1, 13));
        assert_eq!(cmd_ticks(&mut a), [13], "the forged sensing outlived the stale timeout");
        // The world resumes (epoch 2) at an earlier tick: its sensings and the peers' poses of
        // the new epoch are taken, the old epoch's are not.
        a.handle(0.5, pose(2, 5, 2.0));
        a.handle(0.5, sense(2, 5));
        let out = drain(&mut a);
        assert!(
            out.iter().any(|t| matches!(t.body, Body::Command { epoch: 2, tick: 5, .. })),
            "the resumed world's first sensing was ignored: {out:?}"
        );
        a.handle(0.51, pose(1, 13, 7.0));
        assert_eq!(a.dropped_by_reason().get("epoch"), None, "an old-epoch pose is set aside, not yet refused");
        a.handle(0.52, pose(2, 6, 3.0));
        a.handle(0.52, sense(2, 6));
        let stats = a.shutdown();
        let Body::Stats { dropped_by_reason, counters, .. } = stats.body else { panic!() };
        assert_eq!(dropped_by_reason.get("epoch"), Some(&1), "{dropped_by_reason:?}");
        assert_eq!(counters.dropped, dropped_by_reason.values().sum::<u64>());
    }
}
