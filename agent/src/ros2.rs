//! An agent's robot behind ROS 2 topics (issue 22), sans I/O: [`RobotPort`] turns the robot's
//! pose samples into the sensing the [`crate::AgentNode`] steers by, and the node's commands
//! into the robot's velocity samples, each with its rmw_zenoh attachment.
//!
//! With no world, time is the agent's own clock: the port senses on the grid of the Unix
//! clock's control periods, tick k = ⌊t_unix · rate_hz⌋, so that agents on one host (or on
//! hosts whose clocks NTP keeps within a period) stamp their poses with the same ticks, as a
//! world would. A pose is given to the node as tick k's sensing the moment it arrives, so the
//! command follows it at once (the loop's latency is the robot's, not a wait for a timer), but
//! at most one per tick: a second pose within tick k waits for tick k + 1. A robot whose own
//! pose is stale gets a zero command every tick instead, as the world's watchdog would give it,
//! and so does a team of fewer than two live robots (the core's `TooFewLive` hold).
//!
//! The loop's delay, which the predictor and the safety filter need, without a world to say
//! which command it held (`Sensed::held`): from each pose's header stamp and its arrival, with
//! the links taken as symmetric, the port finds the last command the robot had when it measured
//! that pose ([`RobotPort`]'s `held_at`). It needs the hosts' clocks within a tick of each
//! other, as the tick grid does.
//!
//! A unicycle's pose is its axle and heading; the law steers its look-ahead point
//! (`mission::unicycle`), so the port senses p = axle + l·(cos θ, sin θ) and maps the law's
//! point velocity u to (v, ω) with the heading of the same pose.
//!
//! The dead man's switch: when a robot's agent vanishes (its liveliness token goes: a
//! `kill -9` cannot send its own zero), the lowest-numbered live agent publishes a zero command
//! on that robot's velocity topic every control period until an agent holds its id again. A
//! robot whose driver keeps its last command (TurtleBot 3) then stops within a period of the
//! token's loss.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use mission::law::Vec3;
use mission::ros2::attachment::{self, Sequence};
use mission::ros2::{self, Endpoint, RobotPose, Ros2Robots};
use mission::switch::{self, GoalBook, GoalTopic, Switch};
use mission::unicycle::Unicycle;
use mission::wire::{Body, WireTarget};
use mission::Mission;

/// The epoch of a team with no world: ticks come from the Unix clock, never restart, so one
/// epoch serves for ever. Not 0, which no world uses either.
pub const CLOCK_EPOCH: u64 = 1;

/// How many of our commands the port remembers for the loop's measurement: 5 s at 50 Hz, more
/// than any loop a law survives.
pub const SENT_KEPT: usize = 256;

/// A velocity sample to publish: on robot `robot`'s command topic, with its attachment.
#[derive(Clone, Debug, PartialEq)]
pub struct RosTransmit {
    pub robot: u32,
    /// `None`: our own robot's topic, on the publisher declared for it (every period).
    /// `Some(key)`: another robot's topic, for the dead man's switch's zeros (rare: put on the
    /// key without declaring a publisher).
    pub key: Option<String>,
    pub payload: Vec<u8>,
    pub attachment: [u8; attachment::LEN],
}

/// One agent's ROS 2 robot.
pub struct RobotPort {
    id: u32,
    robots: Ros2Robots,
    unicycle: Option<Unicycle>,
    /// The active target, and the switches to come (issue 34: `mission::switch`).
    goals: GoalBook,
    goal_topic: GoalTopic,
    /// The switches taken, and the sensing tick each was taken at, for the node's events.
    switched: VecDeque<(Switch, u64)>,
    planar: bool,
    rate_hz: f64,
    stale_after: f64,
    /// Node time 0 on the Unix clock (ns).
    unix_origin_ns: i64,
    /// The latest pose: when it came (node time), the controlled point, the heading, and
    /// whether the node has been given it.
    last: Option<(f64, Vec3, f64, bool)>,
    /// Which of our commands the robot held when the latest pose was measured: the sensing
    /// tick it was computed from (`Sensed::held`, for the predictor and the safety filter).
    last_held: Option<u64>,
    /// Our commands to our robot: when each was published (Unix ns) and the sensing tick it
    /// was computed from, the newest last (at most [`SENT_KEPT`]).
    sent: VecDeque<(i64, u64)>,
    /// The tick last given to the node.
    sensed_tick: Option<u64>,
    /// Node time of the next tick on the Unix grid.
    next_tick: f64,
    own: Sequence,
    /// The agent's current session, for the publishers' GIDs (`mission::ros2::gid`).
    zid: String,
    /// The dead man's switch: which robots' agents are up (as the node's table of tokens
    /// says), which were seen up, and the sequence of the zeros we publish for each.
    live: Vec<bool>,
    seen: Vec<bool>,
    switch: BTreeMap<u32, Sequence>,
    sensing: VecDeque<Body>,
    transmits: VecDeque<RosTransmit>,
    dropped: BTreeMap<&'static str, u64>,
    /// Zero commands given because our own pose was stale.
    pub zeros_stale: u64,
    /// Zero commands published by the switch, for robots whose agent had vanished.
    pub zeros_switch: u64,
}

impl RobotPort {
    /// Robot `id`'s port, if the mission's robots are ROS 2 robots (`None` otherwise), started
    /// at node time `now`, whose origin is `unix_origin_ns` on the Unix clock; `zid` is the
    /// session's id, for the publishers' GIDs.
    pub fn new(
        mission: &Arc<Mission>,
        id: u32,
        stale_after: f64,
        zid: &str,
        now: f64,
        unix_origin_ns: i64,
    ) -> Option<RobotPort> {
        let robots = mission.robots.clone()?;
        let n = mission.n();
        let mut port = RobotPort {
            id,
            goal_topic: GoalTopic::new(&robots.goal_frame),
            robots,
            unicycle: mission.world.unicycle,
            goals: GoalBook::new(WireTarget::from(&mission.targets[0])),
            switched: VecDeque::new(),
            planar: mission.dim == mission::Dim::D2,
            rate_hz: mission.rate_hz,
            stale_after,
            unix_origin_ns,
            last: None,
            last_held: None,
            sent: VecDeque::new(),
            sensed_tick: None,
            next_tick: now,
            own: Sequence::new(ros2::gid(zid, Endpoint::Velocity { k: 0 })),
            zid: zid.to_string(),
            live: vec![false; n],
            seen: vec![false; n],
            switch: BTreeMap::new(),
            sensing: VecDeque::new(),
            transmits: VecDeque::new(),
            dropped: BTreeMap::new(),
            zeros_stale: 0,
            zeros_switch: 0,
        };
        port.live[id as usize] = true;
        port.seen[id as usize] = true;
        port.next_tick = port.tick_time(port.tick_at(now) + 1);
        Some(port)
    }

    fn unix_ns(&self, now: f64) -> i64 {
        self.unix_origin_ns + (now * 1e9) as i64
    }

    /// The Unix-grid tick at node time `now` (a millionth of a period early, so that a timer
    /// set for a tick's time by [`RobotPort::tick_time`] is in it despite rounding).
    fn tick_at(&self, now: f64) -> u64 {
        switch::tick_at(self.unix_ns(now), self.rate_hz)
    }

    /// Node time of tick `k`.
    fn tick_time(&self, k: u64) -> f64 {
        (k as f64 / self.rate_hz) - self.unix_origin_ns as f64 * 1e-9
    }

    /// The robot's pose sample, received at `now`. What does not decode is counted by reason
    /// and dropped.
    /// The agent's process opened a new Zenoh session `zid` (issue 33): its velocity publisher
    /// is a new one, with the GID of the new session and a sequence from 1 again, as rmw_zenoh
    /// numbers each publisher's samples.
    pub fn new_session(&mut self, zid: &str) {
        self.own = Sequence::new(ros2::gid(zid, Endpoint::Velocity { k: 0 }));
        self.zid = zid.to_string();
        self.switch.clear();
    }

    pub fn handle_pose(&mut self, now: f64, payload: &[u8]) {
        match self.robots.pose_type.decode(payload) {
            Ok(pose) => {
                let p = self.controlled_point(&pose);
                self.last = Some((now, p, pose.yaw, false));
                self.last_held = self.held_at(pose.stamp_ns, self.unix_ns(now));
                self.sense(now);
            }
            Err(e) => *self.dropped.entry(e.reason()).or_default() += 1,
        }
    }

    /// Tick k's sensing from the latest pose, if it is fresh, not yet given, and tick k has
    /// none yet.
    fn sense(&mut self, now: f64) {
        let k = self.tick_at(now);
        if self.sensed_tick.is_some_and(|s| k <= s) {
            return;
        }
        let Some((_, p, _, used)) = self.last.as_mut().filter(|(at, ..)| now - *at <= self.stale_after) else { return };
        if *used {
            return;
        }
        *used = true;
        let p = *p;
        self.sensed_tick = Some(k);
        let (goal, taken) = self.goals.at(k);
        self.switched.extend(taken.map(|s| (s, k)));
        self.sensing.push_back(Body::Sensed {
            id: self.id,
            epoch: CLOCK_EPOCH,
            tick: k,
            t: k as f64 / self.rate_hz,
            pos: [p.x, p.y, p.z],
            target: 0,
            goal,
            lockstep: false,
            members: Default::default(),
            held: self.last_held,
            silent: Vec::new(),
        });
    }

    /// The world's announcement of a switch (`Body::Switch` on the team's `goal`), at `now`:
    /// kept for its tick if it outranks every switch known (or mends one of the same rank:
    /// `GoalBook::offer`); refused and counted if it is too far ahead.
    pub fn handle_switch(&mut self, now: f64, s: Switch) {
        self.offer(now, s, true);
    }

    fn offer(&mut self, now: f64, s: Switch, announced: bool) {
        if let Err(reason) = self.goals.offer(s, self.tick_at(now), self.rate_hz, announced) {
            *self.dropped.entry(reason).or_default() += 1;
        }
    }

    /// A sample of the goal topic (a `PoseStamped`, RViz2's "2D Goal Pose"), at `now`: the
    /// switch every receiver makes of its stamp, refused and counted by reason.
    pub fn handle_goal_pose(&mut self, now: f64, payload: &[u8]) {
        let (now_ns, rate) = (self.unix_ns(now), self.rate_hz);
        let taken = ros2::PoseType::decode_goal(payload).map_err(|e| e.reason()).and_then(|(pose, frame)| {
            self.goal_topic.take(&pose, &frame, &self.goals.latest_goal(), self.planar, now_ns, rate)
        });
        match taken {
            Ok(s) => self.offer(now, s, false),
            Err(reason) => *self.dropped.entry(reason).or_default() += 1,
        }
    }

    /// A switch taken at a sensing (once each), with that sensing's tick, for the node's
    /// `goal-switch` event.
    pub fn poll_switched(&mut self) -> Option<(Switch, u64)> {
        self.switched.pop_front()
    }

    /// The loop without a world (issue 33): which of our commands the robot held when it
    /// measured a pose stamped `stamp_ns` that arrived at `arrived_ns` (Unix ns). The pose took
    /// `arrived − stamp` to come; the links are taken as symmetric (NTP's assumption), so the
    /// robot held the last command we published at least that long before the stamp. A world
    /// says this outright (`Sensed::held`); here it rests on the hosts' clocks agreeing, as the
    /// Unix tick grid already does. No stamp (0), or one from the future: unknown.
    fn held_at(&self, stamp_ns: i64, arrived_ns: i64) -> Option<u64> {
        if stamp_ns <= 0 || stamp_ns > arrived_ns {
            return None;
        }
        let cutoff = stamp_ns - (arrived_ns - stamp_ns);
        self.sent.iter().rev().find(|(at, _)| *at <= cutoff).map(|&(_, k)| k)
    }

    /// The point the law steers: a unicycle's look-ahead point, else the robot's origin.
    fn controlled_point(&self, pose: &RobotPose) -> Vec3 {
        mission::unicycle::Unicycle::controlled(self.unicycle.as_ref(), pose.position, pose.yaw)
    }

    /// Robot `id`'s agent is up (`live`) or gone, as the node's one table of the team's
    /// liveliness tokens says after a change (`AgentNode::peer_live`): the dead man's switch
    /// watches the robots' agents.
    pub fn handle_peer(&mut self, id: u32, live: bool) {
        if (id as usize) < self.live.len() && id != self.id && self.live[id as usize] != live {
            self.live[id as usize] = live;
            self.seen[id as usize] |= live;
            if live {
                self.switch.remove(&id);
            }
        }
    }

    /// The node's command for our robot (`Body::Command`'s velocity): the robot's velocity
    /// sample, or a zero while our pose is stale.
    pub fn handle_command(&mut self, now: f64, vel: [f64; 3]) {
        let u = Vec3::new(vel[0], vel[1], vel[2]);
        let fresh = self.last.filter(|(at, ..)| now - at <= self.stale_after);
        let (linear, angular) = match (fresh, self.unicycle) {
            (None, _) => (Vec3::zeros(), 0.0),
            (Some((_, _, theta, _)), Some(uni)) => {
                let (v, w) = uni.command(u, theta);
                (Vec3::new(v, 0.0, 0.0), w)
            }
            (Some(_), None) => (u, 0.0),
        };
        if let (Some(k), Some(_)) = (self.sensed_tick, fresh) {
            if self.sent.len() == SENT_KEPT {
                self.sent.pop_front();
            }
            self.sent.push_back((self.unix_ns(now), k));
        }
        self.push_own(now, linear, angular);
    }

    fn push_own(&mut self, now: f64, linear: Vec3, angular: f64) {
        let ns = self.unix_ns(now);
        let payload = self.robots.cmd_type.encode(linear, angular, ns, mission::ros2::CMD_FRAME);
        let attachment = self.own.next(ns);
        self.transmits.push_back(RosTransmit { robot: self.id, key: None, payload, attachment });
    }

    /// The control tick: a pose that waited for it is given to the node, a stale one gets a zero
    /// command; and the switch's zeros.
    pub fn handle_timeout(&mut self, now: f64) {
        if now < self.next_tick {
            return;
        }
        let k = self.tick_at(now);
        self.next_tick = self.tick_time(k + 1).max(now + 1e-6);
        if self.last.is_some_and(|(at, ..)| now - at <= self.stale_after) {
            self.sense(now);
        } else {
            self.zeros_stale += 1;
            self.push_own(now, Vec3::zeros(), 0.0);
        }
        // The switch: only the lowest-numbered live agent speaks, for every robot once seen
        // live whose agent is gone.
        let designated = self.live.iter().position(|&l| l) == Some(self.id as usize);
        if designated {
            let dead: Vec<u32> =
                (0..self.live.len() as u32).filter(|&j| self.seen[j as usize] && !self.live[j as usize]).collect();
            let ns = self.unix_ns(now);
            for j in dead {
                let payload = self.robots.cmd_type.encode(Vec3::zeros(), 0.0, ns, mission::ros2::CMD_FRAME);
                // One publisher GID per robot we speak for.
                let (zid, by) = (&self.zid, self.id);
                let seq = self
                    .switch
                    .entry(j)
                    .or_insert_with(|| Sequence::new(ros2::gid(zid, Endpoint::Switch { by, robot: j })));
                let attachment = seq.next(ns);
                self.zeros_switch += 1;
                let key = Some(self.robots.cmd_key(j));
                self.transmits.push_back(RosTransmit { robot: j, key, payload, attachment });
            }
        }
    }

    /// A clean stop: one zero command for our robot.
    pub fn shutdown(&mut self, now: f64) {
        self.push_own(now, Vec3::zeros(), 0.0);
    }

    /// The next sensing to give the node (as `Input::Typed` on our `sense` topic).
    pub fn poll_sensing(&mut self) -> Option<Body> {
        self.sensing.pop_front()
    }

    /// The next velocity sample to publish.
    pub fn poll_transmit(&mut self) -> Option<RosTransmit> {
        self.transmits.pop_front()
    }

    /// When to call [`RobotPort::handle_timeout`] next (node time): the next tick's boundary
    /// only when there is work at it (a pose waiting for its tick, zeros to send for a stale
    /// pose or for a vanished agent's robot), else the first boundary after our pose would go
    /// stale. No wake-up every tick: the agents of a team share the grid's boundaries, and a
    /// team of them all waking at once would compete for the cores with the poses arriving.
    /// Always `Some` (a robot always has a next boundary to be checked at), in the shape of
    /// every machine's `poll_timeout`.
    pub fn poll_timeout(&self) -> Option<f64> {
        let switching = !self.switch.is_empty() || self.live.iter().zip(&self.seen).any(|(l, s)| *s && !*l);
        Some(match self.last {
            _ if switching => self.next_tick,
            None => self.next_tick,
            Some((_, _, _, false)) => self.next_tick,
            Some((at, ..)) => self.tick_time(self.tick_at(at + self.stale_after) + 1).max(self.next_tick),
        })
    }

    /// The pose samples refused, by reason.
    pub fn dropped_by_reason(&self) -> &BTreeMap<&'static str, u64> {
        &self.dropped
    }

    /// Robots whose agent is gone and for which the switch is speaking.
    pub fn switched(&self) -> impl Iterator<Item = u32> + '_ {
        self.switch.keys().copied()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use mission::ros2::attachment::Attachment;
    use mission::ros2::PoseType;

    /// A three-robot ROS 2 mission (team `rostest`, 10 Hz, no safety), of unicycles or not:
    /// also the robot machine's tests' (`crate::robot`).
    pub(crate) fn mission_text(unicycle: bool) -> String {
        format!(
            r#"
            name = "rostest"
            [shape]
            points = [[0, 0], [1, 0], [0, 1]]
            [[target]]
            centroid = [0, 0]
            [control]
            law = "decoupled"
            rate_hz = 10
            [world]
            {}
            [robots]
            kind = "ros2"
            [safety]
            enabled = false
            "#,
            if unicycle { "kinematics = \"unicycle\"\nlookahead_m = 0.1" } else { "" }
        )
    }

    pub(crate) fn mission(unicycle: bool) -> Arc<Mission> {
        Arc::new(Mission::parse("test", &mission_text(unicycle)).unwrap())
    }

    fn pose(x: f64, y: f64, yaw: f64) -> Vec<u8> {
        let p = RobotPose { position: Vec3::new(x, y, 0.0), yaw, stamp_ns: 0, linear: 0.0, angular: 0.0 };
        PoseType::Odometry.encode(&p, 0, "odom", "base_footprint")
    }

    /// Node time 0 is Unix time 1000 s + 0.05 s: ticks of 0.1 s fall at node times 0.05, 0.15…
    fn port(m: &Arc<Mission>, id: u32) -> RobotPort {
        RobotPort::new(m, id, 0.25, "00ff", 0.0, 1_000_050_000_000).expect("ROS 2 robots")
    }

    /// A pose stamped `stamp_ns` (Unix ns) at (x, 0).
    fn stamped(x: f64, stamp_ns: i64) -> Vec<u8> {
        let p = RobotPose { position: Vec3::new(x, 0.0, 0.0), yaw: 0.0, stamp_ns, linear: 0.0, angular: 0.0 };
        PoseType::Odometry.encode(&p, stamp_ns, "odom", "base_footprint")
    }

    /// Issue 33, item 4: the loop without a world. A pose that took 0.16 s to come was measured
    /// while the robot held the last command published 0.16 s before its stamp (the links taken
    /// as symmetric): its sensing says that command's tick, as a world's `held` would.
    #[test]
    fn the_port_measures_which_command_the_robot_held_from_the_odometry_stamps() {
        let m = mission(false);
        let mut p = port(&m, 0);
        let unix = |t: f64| 1_000_050_000_000 + (t * 1e9).round() as i64;
        let held = |p: &mut RobotPort| match p.poll_sensing() {
            Some(Body::Sensed { tick, held, .. }) => (tick, held),
            other => panic!("no sensing: {other:?}"),
        };
        // Poses with no delay, one a tick, each answered by a command at once.
        for k in 0..6 {
            let at = 0.01 + 0.1 * k as f64;
            p.handle_pose(at, &stamped(k as f64, unix(at)));
            let (tick, _) = held(&mut p);
            assert_eq!(tick, 10_000 + k);
            p.handle_command(at, [0.1, 0.0, 0.0]);
        }
        // A pose stamped 0.45 arriving at 0.61: the robot then held the command of 0.21 at the
        // latest, computed from the sensing of tick 10 002.
        p.handle_pose(0.61, &stamped(6.0, unix(0.45)));
        assert_eq!(held(&mut p), (10_006, Some(10_002)));
        // No stamp, or one from the future (clocks apart): unknown, not made up.
        p.handle_pose(0.71, &stamped(7.0, 0));
        assert_eq!(held(&mut p), (10_007, None));
        p.handle_pose(0.81, &stamped(8.0, unix(0.9)));
        assert_eq!(held(&mut p), (10_008, None));
    }

    /// A new session of the agent's process is a new publisher: the commands' attachments
    /// carry the new session's GID, numbered from 1 again.
    #[test]
    fn the_port_follows_the_current_sessions_id() {
        let m = mission(false);
        let mut p = port(&m, 1);
        let gid = |p: &mut RobotPort, at: f64| {
            p.handle_command(at, [0.05, 0.0, 0.0]);
            let a = Attachment::decode(&p.poll_transmit().unwrap().attachment).unwrap();
            (a.gid, a.sequence)
        };
        assert_eq!(gid(&mut p, 0.06), (ros2::gid("00ff", Endpoint::Velocity { k: 0 }), 1));
        assert_eq!(gid(&mut p, 0.16), (ros2::gid("00ff", Endpoint::Velocity { k: 0 }), 2));
        p.new_session("abcd");
        assert_eq!(gid(&mut p, 0.26), (ros2::gid("abcd", Endpoint::Velocity { k: 0 }), 1));
    }

    #[test]
    fn senses_the_look_ahead_point_on_the_unix_grid_and_maps_the_command() {
        let m = mission(true);
        let mut p = port(&m, 0);
        assert!((p.poll_timeout().unwrap() - 0.05).abs() < 1e-9, "{}", p.poll_timeout().unwrap());
        // A pose is sensed the moment it arrives, as the tick it arrives in.
        p.handle_pose(0.01, &pose(1.0, 2.0, std::f64::consts::FRAC_PI_2));
        let Some(Body::Sensed { tick, pos, epoch, .. }) = p.poll_sensing() else { panic!("no sensing") };
        assert_eq!((tick, epoch), (10_000, CLOCK_EPOCH));
        assert!((pos[0] - 1.0).abs() < 1e-12 && (pos[1] - 2.1).abs() < 1e-12, "{pos:?}");
        // u along +x at heading +y: no forward speed, a left-to-right turn ω = −u_x/l.
        p.handle_command(0.06, [0.05, 0.0, 0.0]);
        let t = p.poll_transmit().unwrap();
        assert_eq!(t.robot, 0);
        let (lin, w) = m.robots.as_ref().unwrap().cmd_type.decode(&t.payload).unwrap();
        assert!(lin.x.abs() < 1e-12 && (w + 0.5).abs() < 1e-12, "{lin} {w}");
        let a = Attachment::decode(&t.attachment).unwrap();
        assert_eq!(a.sequence, 1);
        assert_eq!(a.source_timestamp_ns, 1_000_110_000_000);
        // A pose once given is not given again at the next tick.
        p.handle_timeout(0.05);
        assert!(p.poll_sensing().is_none());
        // Two poses in one tick: the first at once, the second at the next tick.
        p.handle_pose(0.06, &pose(1.0, 2.0, 0.0));
        assert!(matches!(p.poll_sensing(), Some(Body::Sensed { tick: 10_001, .. })));
        p.handle_pose(0.07, &pose(1.5, 2.0, 0.0));
        assert!(p.poll_sensing().is_none());
        p.handle_timeout(p.poll_timeout().unwrap());
        let Some(Body::Sensed { tick: 10_002, pos, .. }) = p.poll_sensing() else { panic!("the waiting pose") };
        assert!((pos[0] - 1.6).abs() < 1e-12);
    }

    #[test]
    fn a_stale_pose_gets_a_zero_command_and_no_sensing() {
        let m = mission(false);
        let mut p = port(&m, 1);
        p.handle_pose(0.0, &pose(1.0, 0.0, 0.0));
        assert!(p.poll_sensing().is_some());
        p.handle_timeout(0.05);
        assert!(p.poll_transmit().is_none());
        p.handle_timeout(0.35); // 0.35 s after the pose: stale
        assert!(p.poll_sensing().is_none());
        let t = p.poll_transmit().expect("a zero");
        assert_eq!(m.robots.as_ref().unwrap().cmd_type.decode(&t.payload).unwrap(), (Vec3::zeros(), 0.0));
        assert_eq!(p.zeros_stale, 1);
        // And a command computed from an old sensing is a zero too.
        p.handle_command(0.36, [1.0, 1.0, 0.0]);
        let t = p.poll_transmit().unwrap();
        assert_eq!(m.robots.as_ref().unwrap().cmd_type.decode(&t.payload).unwrap(), (Vec3::zeros(), 0.0));
    }

    #[test]
    fn the_port_wakes_only_when_it_has_work() {
        let m = mission(false);
        let mut p = port(&m, 0);
        // No pose yet: zeros at every tick.
        assert!((p.poll_timeout().unwrap() - 0.05).abs() < 1e-9);
        p.handle_pose(0.06, &pose(1.0, 0.0, 0.0));
        assert!(p.poll_sensing().is_some());
        // A fresh pose given: nothing to do until the first tick after it goes stale (0.31).
        p.handle_timeout(0.05);
        assert!((p.poll_timeout().unwrap() - 0.35).abs() < 1e-9, "{}", p.poll_timeout().unwrap());
        // A second pose in the same tick waits for the next boundary.
        p.handle_pose(0.07, &pose(1.1, 0.0, 0.0));
        assert!((p.poll_timeout().unwrap() - 0.15).abs() < 1e-9, "{}", p.poll_timeout().unwrap());
    }

    #[test]
    fn a_bad_pose_is_counted_by_reason_and_changes_nothing() {
        let m = mission(false);
        let mut p = port(&m, 0);
        p.handle_pose(0.0, b"\x00\x01\x00\x00garbage");
        p.handle_pose(0.0, b"");
        assert_eq!(p.dropped_by_reason().get("ros2-cdr"), Some(&1));
        assert_eq!(p.dropped_by_reason().get("ros2-encapsulation"), Some(&1));
        p.handle_timeout(0.05);
        assert!(p.poll_sensing().is_none(), "no pose, no sensing");
    }

    #[test]
    fn the_lowest_live_agent_stops_a_vanished_agents_robot_until_it_is_back() {
        let m = mission(false);
        let (mut a, mut b) = (port(&m, 0), port(&m, 1));
        for p in [&mut a, &mut b] {
            for j in 0..3 {
                p.handle_peer(j, true);
            }
        }
        // Robot 2's agent is killed: only robot 0's agent (the lowest live) speaks for it.
        a.handle_peer(2, false);
        b.handle_peer(2, false);
        a.handle_timeout(0.05);
        b.handle_timeout(0.05);
        let from_a: Vec<RosTransmit> = std::iter::from_fn(|| a.poll_transmit()).collect();
        assert_eq!(from_a.iter().map(|t| t.robot).collect::<Vec<_>>(), vec![0, 2]); // own stale zero, robot 2's
        assert!(std::iter::from_fn(|| b.poll_transmit()).all(|t| t.robot == 1));
        let z = &from_a[1];
        assert_eq!(m.robots.as_ref().unwrap().cmd_type.decode(&z.payload).unwrap(), (Vec3::zeros(), 0.0));
        assert_eq!(Attachment::decode(&z.attachment).unwrap().sequence, 1);
        // Robot 0's agent dies too: robot 1's takes over for both.
        b.handle_peer(0, false);
        b.handle_timeout(0.15);
        let robots: Vec<u32> = std::iter::from_fn(|| b.poll_transmit()).map(|t| t.robot).collect();
        assert_eq!(robots, vec![1, 0, 2]);
        // Robot 2's agent is back: the switch leaves it alone.
        b.handle_peer(2, true);
        b.handle_timeout(0.25);
        let robots: Vec<u32> = std::iter::from_fn(|| b.poll_transmit()).map(|t| t.robot).collect();
        assert_eq!(robots, vec![1, 0]);
        assert_eq!(b.switched().collect::<Vec<_>>(), vec![0]);
    }

    /// Where each velocity sample goes is the port's decision, not the driver's: our own robot's
    /// on the publisher declared for it (no key), the switch's zeros on the dead robot's key.
    #[test]
    fn the_port_says_which_topic_each_velocity_sample_goes_to() {
        let m = mission(false);
        let mut a = port(&m, 0);
        for j in 0..3 {
            a.handle_peer(j, true);
        }
        a.handle_peer(2, false);
        a.handle_timeout(0.05);
        let out: Vec<RosTransmit> = std::iter::from_fn(|| a.poll_transmit()).collect();
        let keys: Vec<(u32, Option<String>)> = out.into_iter().map(|t| (t.robot, t.key)).collect();
        let robots = m.robots.as_ref().unwrap();
        assert_eq!(keys, vec![(0, None), (2, Some(robots.cmd_key(2)))]);
    }
}
