//! The simulated ROS 2 fleet (issue 22), sans I/O: the world's robots as ROS 2 robots on
//! rmw_zenoh's keys. The world node stays the one world: [`Fleet`] only translates at its
//! edge. Each sensing the node sends robot i becomes a sample of robot i's pose topic (a
//! unicycle's axle, behind its sensed look-ahead point, and its heading), and each sample of
//! robot i's velocity topic becomes the point velocity the node's `World::step` integrates: for
//! a unicycle the inverse of the near-identity map, u = v·(cos θ, sin θ) + l·ω·(−sin θ, cos θ),
//! which `mission::unicycle` maps back to the same (v, ω) (its limits, the robot's).
//!
//! A ROS 2 command names no tick: it is taken as the command of the latest tick the world
//! sensed for that robot, as a real robot acts on its latest command.

use std::collections::{BTreeMap, HashMap};

use mission::keys::Topic;
use mission::law::SampleErrors;
use mission::law::Vec3;
use mission::ros2::attachment::{self, Sequence};
use mission::ros2::team::{TeamInstant, TeamLook};
use mission::ros2::{self, Endpoint, GraphSide, PoseType, RobotPose, Ros2Robots};
use mission::tally::Tally;
use mission::unicycle::Unicycle;
use mission::wire::Body;
use mission::Mission;

use crate::node::{Input, Transmit, WorldNode};

/// A pose sample to publish on `key`.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseSample {
    pub robot: u32,
    pub key: String,
    pub payload: Vec<u8>,
    pub attachment: [u8; attachment::LEN],
}

/// What a sample on one of [`Fleet::listen_keys`] is for the world node.
#[derive(Clone, Debug, PartialEq)]
pub enum FleetInput {
    /// A simulated robot's velocity sample, as the node's command (`Input::Typed`).
    Command(Topic, Body),
    /// A real robot's pose sample, as the recorder's observation (`WorldNode::observe`): the
    /// robot, its controlled point, its heading.
    Observed(u32, Vec3, f64),
    /// A goal on the team's goal topic (issue 34), and its frame (`WorldNode::goal_pose`).
    Goal(RobotPose, String),
}

/// Where one of the world node's transmits goes, at the fleet's edge.
#[derive(Clone, Debug, PartialEq)]
pub enum Outgoing {
    /// Not the fleet's: on the team's keys, as the node gave it.
    Team,
    /// A robot's sensing: a ROS 2 robot is sensed on its pose topic only, as this sample (none
    /// for a recorder, whose robots publish their own).
    Robot(Option<PoseSample>),
}

/// A sample of one of the world's team topics (issue 34): the `which`-th of
/// [`Fleet::team_keys`].
#[derive(Clone, Debug, PartialEq)]
pub struct TeamSample {
    pub which: usize,
    pub payload: Vec<u8>,
    pub attachment: [u8; attachment::LEN],
}

/// The team's topics' rate: RViz2 and Foxglove redraw at their own, and a MarkerArray is a few
/// kB; a few a second shows a formation move.
pub const TEAM_HZ: f64 = 5.0;

/// The world's own ROS node, publishing the team's topics: `/<team>/deformo_world`.
pub const TEAM_NODE: &str = "deformo_world";

/// The team's topics as the world publishes them, from its frames.
struct TeamTopics {
    look: TeamLook,
    keys: [String; 3],
    seqs: [Sequence; 3],
    /// The frame time (s) of the last publication.
    last: Option<f64>,
    formation: mission::Formation,
    q: Vec<Vec3>,
    live: Vec<bool>,
    target: Vec<Vec3>,
    touching: Vec<[u32; 2]>,
}

/// The fleet's side of the world's process.
pub struct Fleet {
    /// A recorder of real robots (`sim-world --real-robots`) rather than a simulated fleet.
    recorder: bool,
    robots: Ros2Robots,
    unicycle: Option<Unicycle>,
    pose_keys: Vec<String>,
    cmd_keys: HashMap<String, u32>,
    /// The team's name, and its goal topic's key (`[robots] goal_topic`), which both kinds of
    /// fleet hear.
    team_name: String,
    goal_key: String,
    /// The (epoch, tick) of the latest sensing of each robot.
    sensed: Vec<Option<(u64, u64)>>,
    seqs: Vec<Sequence>,
    dropped: BTreeMap<&'static str, u64>,
    /// The refusals already given to the world node's counters.
    given: Tally,
    team: TeamTopics,
}

impl Fleet {
    /// The fleet of a mission with `[robots] kind = "ros2"`: simulated, or (`recorder`) real
    /// robots the world only records; `zid` is the world's session, for the publishers' GIDs.
    pub fn new(mission: &Mission, zid: &str, recorder: bool) -> Option<Fleet> {
        let robots = mission.robots.clone()?;
        let n = mission.n() as u32;
        Some(Fleet {
            recorder,
            pose_keys: (0..n).map(|i| robots.pose_key(i)).collect(),
            cmd_keys: (0..n).map(|i| (robots.cmd_key(i), i)).collect(),
            team_name: mission.name.clone(),
            goal_key: robots.goal_key(&mission.name),
            sensed: vec![None; n as usize],
            seqs: (0..n).map(|k| Sequence::new(ros2::gid(zid, Endpoint::Pose { k }))).collect(),
            unicycle: mission.world.unicycle,
            robots,
            dropped: BTreeMap::new(),
            given: Tally::default(),
            team: TeamTopics::new(mission, zid),
        })
    }

    /// The keys of the team's topics (`/<team>/markers`, `target`, `status`), in
    /// [`TeamSample::which`]'s order.
    pub fn team_keys(&self) -> &[String; 3] {
        &self.team.keys
    }

    /// The world node's transmit `t` as samples of the team's topics, stamped `unix_ns`: a
    /// frame (`Body::Frame`) at most [`TEAM_HZ`] times a second of its time; anything else
    /// gives none. The frame itself stays on the team's keys, for deformo's observers.
    pub fn team(&mut self, t: &Transmit, unix_ns: i64) -> Vec<TeamSample> {
        let Body::Frame(f) = &t.body else { return Vec::new() };
        let tt = &mut self.team;
        if tt.last.is_some_and(|last| f.t >= last && f.t - last < 1.0 / TEAM_HZ - 1e-9) {
            return Vec::new();
        }
        tt.last = Some(f.t);
        let n = tt.q.len();
        for (i, p) in tt.q.iter_mut().enumerate() {
            *p = f.q.get(i).map_or(Vec3::repeat(f64::NAN), |&w| mission::wire::from_wire(w));
        }
        tt.live.iter_mut().for_each(|l| *l = false);
        for &i in &f.live {
            if let Some(l) = tt.live.get_mut(i as usize) {
                *l = true;
            }
        }
        let goal = f.goal.spec().target;
        tt.target.clear();
        tt.target.extend((0..n).map(|i| tt.formation.target_position(&goal, i)));
        tt.touching.clone_from(&f.touching);
        let [gamma, e0, e_theta, e_s] = f.metrics;
        let errors = SampleErrors { gamma, e0, e_theta, e_s, target: f.target as usize, min_gap: f.min_gap };
        let instant = TeamInstant {
            q: &tt.q,
            headings: &f.headings,
            live: &tt.live,
            target: &tt.target,
            touching: &tt.touching,
            errors,
        };
        let m = tt.look.messages(unix_ns, &instant);
        [m.markers, m.target, m.status]
            .into_iter()
            .enumerate()
            .map(|(which, payload)| TeamSample { which, payload, attachment: tt.seqs[which].next(unix_ns) })
            .collect()
    }

    /// The keys the world listens on: a simulated fleet's robots hear their velocity topics, a
    /// recorder the real robots' pose topics; both the team's goal topic.
    pub fn listen_keys(&self) -> Vec<String> {
        let mut keys: Vec<String> = match self.recorder {
            true => self.pose_keys.clone(),
            false => self.cmd_keys.keys().cloned().collect(),
        };
        keys.push(self.goal_key.clone());
        keys
    }

    /// Whether `key` is one of [`Fleet::listen_keys`].
    pub fn hears(&self, key: &str) -> bool {
        key == self.goal_key
            || match self.recorder {
                true => self.pose_keys.iter().any(|k| k == key),
                false => self.cmd_keys.contains_key(key),
            }
    }

    /// The keys the world publishes robots' poses on (none for a recorder).
    pub fn publish_keys(&self) -> &[String] {
        if self.recorder {
            &[]
        } else {
            &self.pose_keys
        }
    }

    /// A sample on `key`, if it is one of [`Fleet::listen_keys`] (`None` otherwise, or if it is
    /// refused: counted by reason), as what the node is given; `heading(i)` is robot i's heading.
    pub fn handle(&mut self, key: &str, payload: &[u8], heading: impl Fn(u32) -> Option<f64>) -> Option<FleetInput> {
        if key == self.goal_key {
            return match PoseType::decode_goal(payload) {
                Ok((pose, frame)) => Some(FleetInput::Goal(pose, frame)),
                Err(e) => {
                    *self.dropped.entry(e.reason()).or_default() += 1;
                    None
                }
            };
        }
        if self.recorder {
            self.observe(key, payload).map(|(i, p, th)| FleetInput::Observed(i, p, th))
        } else {
            self.command(key, payload, heading).map(|(t, b)| FleetInput::Command(t, b))
        }
    }

    /// A real robot's pose sample on `key`, one of the pose keys, as the recorder's
    /// observation: (robot, controlled point, heading); `None` (counted by reason) if it does
    /// not decode.
    fn observe(&mut self, key: &str, payload: &[u8]) -> Option<(u32, Vec3, f64)> {
        let id = self.pose_keys.iter().position(|k| k == key)? as u32;
        match self.robots.pose_type.decode(payload) {
            Ok(pose) => {
                let p = Unicycle::controlled(self.unicycle.as_ref(), pose.position, pose.yaw);
                Some((id, p, pose.yaw))
            }
            Err(e) => {
                *self.dropped.entry(e.reason()).or_default() += 1;
                None
            }
        }
    }

    /// The world node's sensing of a robot (`Body::Sensed`, at heading `heading` for a unicycle)
    /// as that robot's pose sample, stamped `unix_ns`. Anything else, or a recorder: `None`.
    pub fn pose(&mut self, body: &Body, heading: Option<f64>, unix_ns: i64) -> Option<PoseSample> {
        let Body::Sensed { id, epoch, tick, pos, .. } = body else { return None };
        if self.recorder {
            return None;
        }
        let i = *id as usize;
        self.sensed[i] = Some((*epoch, *tick));
        let p = Vec3::new(pos[0], pos[1], pos[2]);
        let (position, yaw) = match (self.unicycle, heading) {
            (Some(u), Some(theta)) => (u.axle(p, theta), theta),
            _ => (p, 0.0),
        };
        let pose = RobotPose { position, yaw, stamp_ns: unix_ns, linear: 0.0, angular: 0.0 };
        let payload =
            self.robots.pose_type.encode(&pose, unix_ns, mission::ros2::ODOM_FRAME, mission::ros2::BASE_FRAME);
        let attachment = self.seqs[i].next(unix_ns);
        Some(PoseSample { robot: *id, key: self.pose_keys[i].clone(), payload, attachment })
    }

    /// A sample on `key`, one of the velocity keys, as the world node's command of that robot
    /// at heading `heading`: `None` (counted by reason) if it does not decode or the robot was
    /// never sensed.
    pub fn command(
        &mut self,
        key: &str,
        payload: &[u8],
        heading: impl Fn(u32) -> Option<f64>,
    ) -> Option<(Topic, Body)> {
        let &id = self.cmd_keys.get(key)?;
        let (linear, w) = match self.robots.cmd_type.decode(payload) {
            Ok(c) => c,
            Err(e) => {
                *self.dropped.entry(e.reason()).or_default() += 1;
                return None;
            }
        };
        let Some((epoch, tick)) = self.sensed[id as usize] else {
            *self.dropped.entry("ros2-unsensed").or_default() += 1;
            return None;
        };
        let u = match (self.unicycle, heading(id)) {
            (Some(uni), Some(theta)) => uni.point_velocity((linear.x, w), theta),
            _ => linear,
        };
        Some((Topic::Cmd(id), Body::Command { id, epoch, tick, vel: [u.x, u.y, u.z] }))
    }

    /// The world node's transmit `t` at the fleet's edge (issue 33: the decision the world's
    /// driver used to make): a robot's sensing becomes its pose sample at the heading the
    /// node's world holds, stamped `unix_ns`; anything else stays on the team's keys.
    pub fn outgoing(&mut self, node: &WorldNode, t: &Transmit, unix_ns: i64) -> Outgoing {
        let Topic::Sense(i) = t.topic else { return Outgoing::Team };
        let heading = node.world().headings().get(i as usize).copied();
        Outgoing::Robot(self.pose(&t.body, heading, unix_ns))
    }

    /// A sample on `key` arrived at `now`: if it is the fleet's (returns whether), the node is
    /// given what it means (a command, or a recorder's observation), and the fleet's refusals
    /// since the last sample are counted with the node's own.
    pub fn arrival(&mut self, node: &mut WorldNode, key: &str, payload: &[u8], now: f64) -> bool {
        if !self.hears(key) {
            return false;
        }
        let world = node.world();
        match self.handle(key, payload, |i| world.headings().get(i as usize).copied()) {
            Some(FleetInput::Command(topic, body)) => node.handle(now, Input::Typed { topic, body }),
            Some(FleetInput::Observed(i, p, heading)) => node.observe(now, i, p, heading),
            Some(FleetInput::Goal(pose, frame)) => node.goal_pose(now, &pose, &frame),
            None => {}
        }
        for (&reason, &n) in &self.dropped {
            if let Some(n) = self.given.since(reason, n) {
                node.handle(now, Input::Dropped { reason, n });
            }
        }
        true
    }

    /// The velocity samples refused, by reason.
    pub fn dropped_by_reason(&self) -> &BTreeMap<&'static str, u64> {
        &self.dropped
    }

    /// The ROS graph's tokens of a simulated fleet: a node `sim_robot` per robot, publishing
    /// its pose and subscribing its velocity (`zid`: the world's session). A recorder has none:
    /// the real robots declare their own.
    pub fn graph_tokens(&self, zid: &str, n: u32) -> Vec<String> {
        let mut tokens: Vec<String> = match self.recorder {
            true => Vec::new(),
            false => (0..n).flat_map(|i| self.robots.graph_tokens(zid, i, i, GraphSide::Robot)).collect(),
        };
        // And the world's own node, after the robots' (node id 3n), publishing the team's topics.
        let node = ros2::graph::Node {
            domain: self.robots.domain_id,
            zid: zid.into(),
            nid: 3 * n,
            namespace: self.team.look.ns.clone(),
            name: TEAM_NODE.into(),
        };
        tokens.push(node.token());
        for (which, (topic, ty)) in self.team.look.topics().iter().enumerate() {
            let id = Endpoint::Team { which: which as u32 }.id();
            let hash = ty.hash(self.robots.type_hash);
            tokens.push(node.endpoint(ros2::graph::Endpoint::Publisher, id, topic, &ty.dds(), hash));
        }
        // And its subscription of the goal topic, so that `ros2 topic info` shows who hears goals.
        tokens.push(self.robots.goal_token(zid, n, &self.team.look.ns, TEAM_NODE, &self.team_name));
        tokens
    }
}

impl TeamTopics {
    fn new(mission: &Mission, zid: &str) -> TeamTopics {
        let look = TeamLook::new(mission);
        let robots = mission.robots.clone().unwrap_or_default();
        let keys = look
            .topics()
            .map(|(topic, ty)| ros2::keys::topic_key(robots.domain_id, &topic, &ty.dds(), ty.hash(robots.type_hash)));
        let seqs = [0, 1, 2].map(|which| Sequence::new(ros2::gid(zid, Endpoint::Team { which })));
        let n = mission.n();
        TeamTopics {
            look,
            keys,
            seqs,
            last: None,
            formation: mission.formation(),
            q: vec![Vec3::zeros(); n],
            live: vec![false; n],
            target: Vec::with_capacity(n),
            touching: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mission::wire::WireTarget;

    fn mission() -> Mission {
        Mission::parse(
            "test",
            r#"
            name = "fleet"
            [shape]
            points = [[0, 0], [1, 0]]
            [[target]]
            centroid = [0, 0]
            [control]
            law = "decoupled"
            [world]
            kinematics = "unicycle"
            lookahead_m = 0.1
            [robots]
            kind = "ros2"
            [safety]
            enabled = false
            "#,
        )
        .unwrap()
    }

    fn sensed(id: u32, tick: u64, pos: [f64; 3]) -> Body {
        let m = mission();
        Body::Sensed {
            id,
            epoch: 9,
            tick,
            t: 0.0,
            pos,
            target: 0,
            goal: WireTarget::from(&m.targets[0]),
            lockstep: false,
            members: Default::default(),
            held: None,
            silent: Vec::new(),
        }
    }

    #[test]
    fn a_sensing_is_the_axle_behind_the_point_and_a_twist_the_point_velocity() {
        let m = mission();
        let mut f = Fleet::new(&m, "ab", false).unwrap();
        let theta = 0.4;
        let s = f.pose(&sensed(1, 7, [1.0, 2.0, 0.0]), Some(theta), 5).unwrap();
        assert_eq!(s.key, m.robots.as_ref().unwrap().pose_key(1));
        let pose = m.robots.as_ref().unwrap().pose_type.decode(&s.payload).unwrap();
        let uni = m.world.unicycle.unwrap();
        assert!((pose.position - uni.axle(Vec3::new(1.0, 2.0, 0.0), theta)).norm() < 1e-12);
        assert!((pose.yaw - theta).abs() < 1e-12);
        // What an agent would send for u, mapped back, is u again.
        let u = Vec3::new(0.03, -0.02, 0.0);
        let (v, w) = uni.command(u, theta);
        let twist = m.robots.as_ref().unwrap().cmd_type.encode(Vec3::new(v, 0.0, 0.0), w, 0, "");
        let key = m.robots.as_ref().unwrap().cmd_key(1);
        let (topic, body) = f.command(&key, &twist, |_| Some(theta)).unwrap();
        assert_eq!(topic, Topic::Cmd(1));
        let Body::Command { id, epoch, tick, vel } = body else { panic!() };
        assert_eq!((id, epoch, tick), (1, 9, 7));
        assert!((Vec3::new(vel[0], vel[1], vel[2]) - u).norm() < 1e-15, "{vel:?}");
    }

    #[test]
    fn what_is_not_a_command_is_counted() {
        let m = mission();
        let mut f = Fleet::new(&m, "ab", false).unwrap();
        let key = m.robots.as_ref().unwrap().cmd_key(0);
        let twist = m.robots.as_ref().unwrap().cmd_type.encode(Vec3::zeros(), 0.0, 0, "");
        assert!(f.command(&key, &twist, |_| Some(0.0)).is_none(), "never sensed");
        assert!(f.command(&key, b"junk", |_| Some(0.0)).is_none());
        assert!(f.command("0/elsewhere", &twist, |_| Some(0.0)).is_none());
        assert_eq!(f.dropped_by_reason().get("ros2-unsensed"), Some(&1));
        assert_eq!(f.dropped_by_reason().get("ros2-encapsulation"), Some(&1));
        // Two robots' nodes with two endpoints each, then the world's with three.
        assert_eq!(f.graph_tokens("ab", 2).len(), 6 + 5);
    }

    #[test]
    fn a_recorder_sees_the_look_ahead_point_of_a_real_robots_pose() {
        let m = mission();
        let mut f = Fleet::new(&m, "ab", true).unwrap();
        let r = m.robots.as_ref().unwrap();
        // The robots' poses, and the team's goal topic (issue 34).
        let mut keys: Vec<String> = (0..2).map(|i| r.pose_key(i)).collect();
        keys.push(r.goal_key(&m.name));
        assert_eq!(f.listen_keys(), keys);
        // The real robots declare their own nodes: the recorder only its own, for the team's topics.
        assert!(f.publish_keys().is_empty());
        let tokens = f.graph_tokens("ab", 2);
        assert_eq!(tokens.len(), 5, "{tokens:?}");
        assert!(tokens.iter().all(|k| k.contains("/deformo_world")), "{tokens:?}");
        let pose = RobotPose {
            position: Vec3::new(1.0, 1.0, 0.0),
            yaw: std::f64::consts::FRAC_PI_2,
            stamp_ns: 0,
            linear: 0.0,
            angular: 0.0,
        };
        let bytes = r.pose_type.encode(&pose, 0, "odom", "base_footprint");
        let (i, p, th) = f.observe(&r.pose_key(1), &bytes).unwrap();
        assert_eq!(i, 1);
        assert!((p - Vec3::new(1.0, 1.1, 0.0)).norm() < 1e-12 && (th - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(f.observe(&r.pose_key(0), b"bad").is_none());
        assert!(f.observe("0/other", &bytes).is_none());
        assert_eq!(f.dropped_by_reason().values().sum::<u64>(), 1);
    }

    /// The world's frames (20 a second) become the team's three topics five times a second,
    /// each with its own publisher's attachment numbered from 1; other transmits none.
    #[test]
    fn frames_become_the_team_topics_at_their_rate() {
        let m = mission();
        let mut f = Fleet::new(&m, "ab", true).unwrap();
        let r = m.robots.as_ref().unwrap();
        let keys = f.team_keys().clone();
        assert!(
            keys[0].starts_with(&format!("{}/", r.domain_id))
                && keys[0].contains("/markers/visualization_msgs::msg::dds_::MarkerArray_/RIHS01_"),
            "{keys:?}"
        );
        assert!(keys[2].contains("/status/diagnostic_msgs::msg::dds_::DiagnosticArray_/"), "{keys:?}");
        let frame = |t: f64| Transmit {
            topic: Topic::Frame,
            body: Body::Frame(Box::new(mission::wire::Frame {
                epoch: 1,
                tick: (t * 20.0).round() as u64,
                t,
                target: 0,
                goal: WireTarget::from(&m.targets[0]),
                live: vec![0],
                stopped: vec![],
                inside: false,
                q: vec![[0.0, 0.0, 0.0], [f64::NAN; 3]],
                metrics: [0.5, 0.1, 0.2, 0.0],
                headings: vec![0.0, 0.0],
                min_gap: None,
                touching: vec![],
            })),
        };
        let mut published = Vec::new();
        for k in 0..40 {
            published.extend(f.team(&frame(k as f64 * 0.05), 1_000 + k));
        }
        assert_eq!(published.len(), 3 * 10, "2 s of frames at 5 Hz");
        for (j, s) in published.iter().enumerate() {
            assert_eq!(s.which, j % 3);
            let a = mission::ros2::Attachment::decode(&s.attachment).unwrap();
            assert_eq!(a.sequence, (j / 3) as i64 + 1);
        }
        let sensing = Transmit { topic: Topic::Sense(0), body: sensed(0, 1, [0.0; 3]) };
        assert!(f.team(&sensing, 0).is_empty());
    }
}
