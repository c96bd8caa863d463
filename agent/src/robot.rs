//! One robot's agent as the process runs it (issue 33), sans I/O: the [`AgentNode`] and, for a
//! ROS 2 robot (`[robots] kind = "ros2"`), its [`RobotPort`], with every decision between them
//! that used to live in the `agent` binary's driver. The driver (`agent/process/src/wiring.rs`)
//! and the in-process team (`sim_world::team`) both run this, so a ROS 2 robot's whole agent
//! side is tested in memory.
//!
//! The contract is the node's: feed [`Robot::handle`], [`Robot::handle_pose`] (a sample of our
//! robot's own pose topic) and [`Robot::handle_timeout`]; drain [`Robot::poll_transmit`]; sleep
//! until [`Robot::poll_timeout`].
//!
//! What it decides:
//! - a liveliness change goes to the node, which keeps the team's one table of tokens, and what
//!   it then says of that robot's agent goes to the port (the dead man's switch watches them);
//! - a ROS 2 robot's command does not go on the team's `cmd/<i>` topic: the port turns it
//!   into the robot's velocity sample ([`Transmit::Ros`]); everything else the node sends
//!   goes out as it is ([`Transmit::Team`]);
//! - the port's pose samples become the node's sensing at once, so the command follows them;
//! - what the port refused, and what the session's access control refused (totals the driver
//!   reads), reach the node's counters as the increments since they were last given.

use std::collections::VecDeque;

use mission::event::Event;
use mission::keys::{Keys, Token, Topic};
use mission::tally::Tally;
use mission::wire::Body;

use crate::node::{AgentNode, Input};
use crate::ros2::{RobotPort, RosTransmit};

/// Something to publish.
#[derive(Clone, Debug, PartialEq)]
pub enum Transmit {
    /// On the team's keys (`mission::keys`), as the node gave it.
    Team(crate::node::Transmit),
    /// A velocity sample on a ROS 2 robot's command topic (ours, or a dead mate's: the switch).
    Ros(RosTransmit),
}

/// One robot's agent: the node, and the ROS 2 port of a ROS 2 robot.
pub struct Robot {
    node: AgentNode,
    port: Option<RobotPort>,
    /// Where our robot is sensed: its ROS 2 pose topic, or the world's `sense/<i>`.
    sensing_key: String,
    /// A ROS 2 team's goal topic (`[robots] goal_topic`), whose goals go to the port, and the
    /// team's key of the world's switches (`Keys::goal`), compared with every message's key.
    goal_key: Option<String>,
    switch_key: String,
    keys: Keys,
    /// The port's refusals, and the access control's, already given to the node.
    given: Tally,
    transmits: VecDeque<Transmit>,
}

impl Robot {
    /// `node`'s robot, behind `port` if it is a ROS 2 robot. `acl_denied`: the session's
    /// access-control refusals so far (counted from here on).
    pub fn new(node: AgentNode, port: Option<RobotPort>, acl_denied: u64) -> Robot {
        let (m, id) = (node.core().mission(), node.id());
        let keys = Keys::new(&m.name);
        let (sensing_key, goal_key) = match (&m.robots, &port) {
            (Some(r), Some(_)) => (r.pose_key(id), Some(r.goal_key(&m.name))),
            _ => (keys.sense(id), None),
        };
        Robot {
            node,
            port,
            sensing_key,
            goal_key,
            switch_key: keys.goal(),
            keys,
            given: {
                let mut t = Tally::default();
                t.baseline("acl", acl_denied);
                t
            },
            transmits: VecDeque::new(),
        }
    }

    /// The key our robot is sensed on (a driver subscribes to it): a ROS 2 robot's pose topic,
    /// or the world's `sense/<i>`.
    pub fn sensing_key(&self) -> &str {
        &self.sensing_key
    }

    /// Every key a driver subscribes to for this robot beyond the team's poses and tokens: the
    /// sensing key, and for a ROS 2 robot the world's switches (`goal`) and the goal topic.
    pub fn listen_keys(&self) -> Vec<String> {
        let mut keys = vec![self.sensing_key.clone()];
        if let Some(g) = &self.goal_key {
            keys.extend([self.switch_key.clone(), g.clone()]);
        }
        keys
    }

    /// The ROS graph's tokens of a ROS 2 robot's agent in session `zid` (none for a robot of
    /// the world's): its node, its two topics and the goal topic it hears.
    pub fn graph_tokens(&self, zid: &str) -> Vec<String> {
        let (m, id) = (self.node.core().mission(), self.node.id());
        let Some(r) = m.robots.as_ref().filter(|_| self.port.is_some()) else { return Vec::new() };
        let mut tokens = r.graph_tokens(zid, 0, id, mission::ros2::GraphSide::Agent);
        tokens.push(r.goal_token(zid, 0, &r.namespace_of(id), mission::ros2::AGENT_NODE, &m.name));
        tokens
    }

    pub fn id(&self) -> u32 {
        self.node.id()
    }

    pub fn node(&self) -> &AgentNode {
        &self.node
    }

    /// The ROS 2 port, for a ROS 2 robot.
    pub fn port(&self) -> Option<&RobotPort> {
        self.port.as_ref()
    }

    /// One input for the node, received at `now`.
    pub fn handle(&mut self, now: f64, input: Input<'_>) {
        // A ROS 2 robot's switches of target are its port's (the node steers by the sensing).
        if let Some(port) = self.port.as_mut() {
            let switch = match &input {
                Input::Message { key, payload } if *key == self.switch_key => {
                    let m = self.node.core().mission();
                    match mission::wire::decode_for_key(payload, &m.name, m.n(), None) {
                        Ok(body) => Some(body),
                        Err(e) => {
                            self.node.handle(now, Input::Dropped { reason: e.reason(), n: 1 });
                            return;
                        }
                    }
                }
                Input::Typed { topic: Topic::Goal, body } => Some(body.clone()),
                _ => None,
            };
            match switch {
                Some(Body::Switch { tick, nonce, by, goal }) => {
                    port.handle_switch(now, mission::switch::Switch { tick, nonce, by, goal });
                    self.feed(now);
                    return;
                }
                Some(_) => {
                    self.node.handle(now, Input::Dropped { reason: "wrong-body-for-key", n: 1 });
                    return;
                }
                None => {}
            }
        }
        let peer = match (&input, &self.port) {
            (Input::Liveliness { key, .. }, Some(_)) => match self.keys.parse_token(key) {
                Some(Token::Robot { id, .. }) => Some(id),
                _ => None,
            },
            _ => None,
        };
        self.node.handle(now, input);
        // The node keeps the one table of the team's tokens; the port's switch reads it.
        if let (Some(id), Some(port)) = (peer, self.port.as_mut()) {
            port.handle_peer(id, self.node.peer_live(id));
        }
        self.flush(now);
    }

    /// Messages of an in-process network that all arrived at `now` (the node's
    /// [`AgentNode::handle_typed`]).
    pub fn handle_typed(&mut self, now: f64, msgs: &[(Topic, Body)]) {
        self.node.handle_typed(now, msgs);
        self.flush(now);
    }

    /// The poses of one instant's broadcasts ([`AgentNode::handle_batches`]).
    pub fn handle_batches(&mut self, now: f64, batches: &[std::sync::Arc<crate::peers::PoseBatch>]) {
        self.node.handle_batches(now, batches);
        self.flush(now);
    }

    /// A sample received on `key` at `now`: on a ROS 2 robot's pose topic, for its port
    /// ([`Robot::handle_pose`]); anything else for the node ([`Input::Message`]).
    pub fn handle_sample(&mut self, now: f64, key: &str, payload: &[u8]) {
        if self.port.is_some() && key == self.sensing_key {
            self.handle_pose(now, payload);
        } else if self.goal_key.as_deref() == Some(key) {
            if let Some(port) = self.port.as_mut() {
                port.handle_goal_pose(now, payload);
            }
            self.feed(now);
            self.flush(now);
        } else {
            self.handle(now, Input::Message { key, payload });
        }
    }

    /// A sample of our robot's own pose topic, at `now` (ignored for a robot of the world's:
    /// it has no such topic).
    pub fn handle_pose(&mut self, now: f64, payload: &[u8]) {
        let Some(port) = self.port.as_mut() else { return };
        port.handle_pose(now, payload);
        self.feed(now);
        self.flush(now);
    }

    /// The time has come; `acl_denied`: the session's access-control refusals so far.
    pub fn handle_timeout(&mut self, now: f64, acl_denied: u64) {
        if let Some(n) = self.given.since("acl", acl_denied) {
            self.node.handle(now, Input::Dropped { reason: "acl", n });
        }
        if let Some(port) = self.port.as_mut() {
            port.handle_timeout(now);
        }
        self.feed(now);
        self.node.handle_timeout(now);
        self.flush(now);
    }

    /// A clean stop: a ROS 2 robot is sent a zero command, then the counters' last report.
    pub fn shutdown(&mut self, now: f64) {
        if let Some(port) = self.port.as_mut() {
            port.shutdown(now);
        }
        self.flush(now);
        let last = self.node.shutdown();
        self.transmits.push_back(Transmit::Team(last));
    }

    /// The agent continues in a new session `zid` (the port's publisher is a new one).
    pub fn new_session(&mut self, zid: &str) {
        if let Some(p) = self.port.as_mut() {
            p.new_session(zid);
        }
    }

    /// The next message to publish.
    pub fn poll_transmit(&mut self) -> Option<Transmit> {
        self.transmits.pop_front()
    }

    /// When [`Robot::handle_timeout`] is next due: the node's or the port's, the earlier.
    pub fn poll_timeout(&self) -> Option<f64> {
        let port = self.port.as_ref().and_then(RobotPort::poll_timeout);
        match (self.node.poll_timeout(), port) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The port's sensing, to the node; the port's new refusals, to its counters.
    fn feed(&mut self, now: f64) {
        let Some(port) = self.port.as_mut() else { return };
        let id = self.node.id();
        while let Some(body) = port.poll_sensing() {
            // The switch first: its event comes before what the new target makes happen.
            while let Some((s, at_tick)) = port.poll_switched() {
                let event = Event::GoalSwitch { tick: s.tick, at_tick, nonce: s.nonce, by: s.by, goal: s.goal };
                self.node.report(now, event);
            }
            self.node.handle(now, Input::Typed { topic: Topic::Sense(id), body });
        }
        for (&reason, &total) in port.dropped_by_reason() {
            if let Some(n) = self.given.since(reason, total) {
                self.node.handle(now, Input::Dropped { reason, n });
            }
        }
    }

    /// The node's transmits, a ROS 2 robot's command through its port, then the port's.
    fn flush(&mut self, now: f64) {
        while let Some(t) = self.node.poll_transmit() {
            match (self.port.as_mut(), &t.body) {
                (Some(port), Body::Command { vel, .. }) => port.handle_command(now, *vel),
                _ => self.transmits.push_back(Transmit::Team(t)),
            }
        }
        if let Some(port) = self.port.as_mut() {
            while let Some(t) = port.poll_transmit() {
                self.transmits.push_back(Transmit::Ros(t));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use mission::keys::Keys;
    use mission::law::Vec3;
    use mission::ros2::{PoseType, RobotPose};
    use mission::Mission;

    use super::*;
    use crate::AgentConfig;

    fn mission() -> Arc<Mission> {
        crate::ros2::tests::mission(false)
    }

    fn robot(m: &Arc<Mission>, id: u32, acl: u64) -> Robot {
        let node = AgentNode::new(m.clone(), id, AgentConfig::for_mission(m), 0.0, 0);
        let port = RobotPort::new(m, id, 0.25, "00ff", 0.0, 0);
        assert!(port.is_some(), "a ROS 2 mission's robot has a port");
        Robot::new(node, port, acl)
    }

    fn pose(x: f64, y: f64) -> Vec<u8> {
        let p = RobotPose { position: Vec3::new(x, y, 0.0), yaw: 0.0, stamp_ns: 0, linear: 0.0, angular: 0.0 };
        PoseType::Odometry.encode(&p, 0, "odom", "base_footprint")
    }

    fn drain(r: &mut Robot) -> Vec<Transmit> {
        std::iter::from_fn(|| r.poll_transmit()).collect()
    }

    /// Runs `r`'s timers from `from` to `to` (s), draining as a driver would.
    fn run(r: &mut Robot, from: f64, to: f64, out: &mut Vec<Transmit>) {
        let mut now = from;
        while let Some(t) = r.poll_timeout().filter(|&t| t <= to) {
            now = t.max(now);
            r.handle_timeout(now, 0);
            out.extend(drain(r));
        }
    }

    /// The driver's old decision, now the machine's: a ROS 2 robot's command goes on its own
    /// velocity topic (through the port, as CDR with its attachment), never on the team's
    /// `cmd/<i>`; its pose broadcast goes to the team as for any robot.
    #[test]
    fn a_ros2_robots_command_goes_to_its_velocity_topic_not_to_the_teams() {
        let m = mission();
        let mut r = robot(&m, 0, 0);
        let mut out = Vec::new();
        for k in 0..5 {
            let at = 0.01 + 0.1 * k as f64;
            r.handle_pose(at, &pose(0.1 * k as f64, 0.0));
            out.extend(drain(&mut r));
            run(&mut r, at, at + 0.1, &mut out);
        }
        let ros: Vec<&RosTransmit> =
            out.iter().filter_map(|t| if let Transmit::Ros(t) = t { Some(t) } else { None }).collect();
        assert!(ros.len() >= 5, "a velocity sample per pose: {out:?}");
        assert!(ros.iter().all(|t| t.robot == 0), "{ros:?}");
        let cdr = m.robots.as_ref().unwrap().cmd_type;
        assert!(ros.iter().all(|t| cdr.decode(&t.payload).is_ok()));
        let team = |topic: fn(&Topic) -> bool| {
            out.iter()
                .filter(|t| matches!(t, Transmit::Team(crate::node::Transmit { topic: x, .. }) if topic(x)))
                .count()
        };
        assert_eq!(team(|t| matches!(t, Topic::Cmd(_))), 0, "{out:?}");
        assert!(team(|t| *t == Topic::Pose(0)) >= 5, "{out:?}");
    }

    /// One entry for every sample: a ROS 2 robot's pose topic goes to its port (sensing),
    /// the team's keys to the node.
    #[test]
    fn a_sample_goes_to_the_port_or_the_node_by_its_key() {
        let m = mission();
        let mut r = robot(&m, 1, 0);
        assert_eq!(r.sensing_key(), m.robots.as_ref().unwrap().pose_key(1));
        let key = r.sensing_key().to_string();
        r.handle_sample(0.01, &key, &pose(1.0, 0.0));
        let mut out = drain(&mut r);
        run(&mut r, 0.01, 0.1, &mut out);
        assert!(out.iter().any(|t| matches!(t, Transmit::Team(t) if t.topic == Topic::Pose(1))), "not sensed: {out:?}");
        // The same bytes on the team's own sense key are no sensing of a ROS 2 robot: the node
        // refuses them as what they are not (a wire message).
        r.handle_sample(0.02, &Keys::new("rostest").sense(1), &pose(1.0, 0.0));
        assert!(r.node().dropped_by_reason().values().sum::<u64>() >= 1);
        // A robot of the world's is sensed on `sense/<i>`.
        let sim = Arc::new(
            Mission::parse("t", &crate::ros2::tests::mission_text(false).replace("kind = \"ros2\"", "kind = \"sim\""))
                .unwrap(),
        );
        let node = AgentNode::new(sim.clone(), 1, AgentConfig::for_mission(&sim), 0.0, 0);
        assert_eq!(Robot::new(node, None, 0).sensing_key(), Keys::new("rostest").sense(1));
    }

    /// Liveliness reaches the port as well as the node: when a mate's token goes, the lowest
    /// live robot speaks for it on its velocity topic (the dead man's switch), and not for a
    /// robot it never saw live.
    #[test]
    fn a_vanished_mates_robot_gets_zeros_from_the_lowest_live_robot() {
        let m = mission();
        let keys = Keys::new("rostest");
        let mut r = robot(&m, 0, 0);
        r.handle(0.0, Input::Liveliness { key: &keys.alive(1, "z1"), up: true });
        r.handle(0.0, Input::Liveliness { key: &keys.alive(1, "z1"), up: false });
        let mut out = drain(&mut r);
        run(&mut r, 0.0, 0.35, &mut out);
        let to = |j: u32| out.iter().filter(|t| matches!(t, Transmit::Ros(t) if t.robot == j)).count();
        assert!(to(1) >= 3, "a zero every period for robot 1: {out:?}");
        assert_eq!(to(2), 0, "robot 2 was never seen live");
        assert_eq!(r.port().unwrap().zeros_switch, to(1) as u64);
    }

    /// A ROS 2 robot's agent declares its node, its two topics and the team's goal topic on the
    /// ROS graph (issue 34); a robot of the world's declares nothing there.
    #[test]
    fn a_ros2_robots_agent_is_on_the_graph_with_the_goal_topic() {
        let m = mission();
        let t = robot(&m, 2, 0).graph_tokens("cd");
        assert_eq!(t.len(), 4, "{t:?}");
        let goal = mission::ros2::keys::mangle(&m.robots.as_ref().unwrap().goal_topic_of(&m.name));
        assert!(t[3].contains("/MS/") && t[3].contains(&goal) && t[3].contains("%robot2/deformo_agent"), "{}", t[3]);
        let sim = Arc::new(
            Mission::parse("t", &crate::ros2::tests::mission_text(false).replace("kind = \"ros2\"", "kind = \"sim\""))
                .unwrap(),
        );
        let node = AgentNode::new(sim.clone(), 1, AgentConfig::for_mission(&sim), 0.0, 0);
        assert!(Robot::new(node, None, 0).graph_tokens("cd").is_empty());
    }

    /// What the port refuses, and what the session's access control refused (a total the
    /// driver reads), reach the node's counters once each, as increments.
    #[test]
    fn refusals_reach_the_counters_once_each() {
        let m = mission();
        let mut r = robot(&m, 0, 2);
        r.handle_pose(0.01, b"not CDR");
        r.handle_timeout(0.05, 5);
        r.handle_timeout(0.15, 5);
        r.handle_pose(0.16, b"nor this");
        r.handle_timeout(0.25, 6);
        let d = r.node().dropped_by_reason();
        assert_eq!(d.get("acl"), Some(&4), "{d:?}");
        let port: u64 = r.port().unwrap().dropped_by_reason().values().sum();
        assert_eq!(port, 2);
        let counted: u64 = d.iter().filter(|(k, _)| k.as_str() != "acl").map(|(_, n)| n).sum();
        assert_eq!(counted, 2, "{d:?}");
    }
}
