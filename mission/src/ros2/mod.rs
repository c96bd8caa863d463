//! ROS 2 robots over rmw_zenoh (issue 22), pure: the `[robots]` section's types, ROS names,
//! rmw_zenoh's keys and type hashes ([`keys`]), the CDR messages a robot speaks ([`msg`]), the
//! attachment every sample carries ([`attachment`]) and the liveliness tokens of the ROS graph
//! ([`graph`]). What was checked, and against what, is in `docs/ROS2.md`.
//!
//! An agent drives its robot through two topics: it subscribes the robot's pose
//! (`nav_msgs/msg/Odometry` or `geometry_msgs/msg/PoseStamped`) and publishes its velocity
//! (`geometry_msgs/msg/Twist` or `TwistStamped`). Nothing here knows Zenoh: the drivers put
//! these bytes on these keys.

/// REP 105's frame ids deformo writes: a velocity command's (`TwistStamped`), and an
/// odometry's pose frame and child frame (a simulated fleet's `Odometry`).
pub const CMD_FRAME: &str = "base_link";
pub const ODOM_FRAME: &str = "odom";
pub const BASE_FRAME: &str = "base_footprint";

pub mod attachment;
pub mod graph;
pub mod keys;
pub mod msg;
pub mod team;

pub use attachment::Attachment;
pub use msg::{CmdType, PoseType, RobotPose, Ros2Error};
pub use team::RosType;

/// Humble's rmw_zenoh puts this in the key's hash slot instead of a RIHS01 hash.
pub const TYPE_HASH_NOT_SUPPORTED: &str = "TypeHashNotSupported";

/// What goes in the type-hash slot of every key and token.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TypeHash {
    /// REP 2011's `RIHS01_<sha256>` (Iron, Jazzy, Rolling): the default.
    #[default]
    Rihs01,
    /// Humble: [`TYPE_HASH_NOT_SUPPORTED`]. Humble and newer distros see each other but drop
    /// each other's messages (rmw_zenoh #569), so a team speaks its robots' distro.
    NotSupported,
}

impl TypeHash {
    pub const ALL: [(TypeHash, &'static str); 2] = [(TypeHash::Rihs01, "rihs01"), (TypeHash::NotSupported, "humble")];

    pub fn name(self) -> &'static str {
        TypeHash::ALL.iter().find(|(t, _)| *t == self).map(|(_, n)| *n).unwrap_or("rihs01")
    }

    pub fn from_name(s: &str) -> Option<TypeHash> {
        TypeHash::ALL.iter().find(|(_, n)| *n == s).map(|(t, _)| *t)
    }
}

/// `[robots] kind = "ros2"`: every robot is a ROS 2 robot behind two topics.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Robots {
    /// `ROS_DOMAIN_ID`, 0..=232: the first part of every key.
    pub domain_id: u32,
    /// Robot i's namespace: an absolute ROS namespace with `{i}` where its id goes
    /// (`/robot{i}`).
    pub namespace: String,
    /// The pose topic, relative to the namespace (`odom`).
    pub pose_topic: String,
    pub pose_type: PoseType,
    /// The velocity topic, relative to the namespace (`cmd_vel`).
    pub cmd_topic: String,
    pub cmd_type: CmdType,
    /// The distro's type hashes.
    pub type_hash: TypeHash,
    /// The simulated fleet only: its robots keep driving on their last command forever, as a
    /// TurtleBot 3's driver does, instead of stopping after `[world] watchdog_ms` (a
    /// `diff_drive_controller`'s `cmd_vel_timeout`). The agents' dead man's switch is what then
    /// stops a robot whose agent died.
    pub keep_last_command: bool,
    /// Where goals come from (issue 34, `mission::switch`): a fully qualified topic of
    /// `geometry_msgs/msg/PoseStamped` (RViz2's "2D Goal Pose" publishes on `/goal_pose`);
    /// `None`: the team's own, `/<team>/goal_pose` ([`Ros2Robots::goal_topic_of`]).
    pub goal_topic: Option<String>,
    /// The frame a goal must be given in; others are refused and counted (`goal-frame`).
    pub goal_frame: String,
}

impl Default for Ros2Robots {
    fn default() -> Self {
        Ros2Robots {
            domain_id: 0,
            namespace: "/robot{i}".into(),
            pose_topic: "odom".into(),
            pose_type: PoseType::Odometry,
            cmd_topic: "cmd_vel".into(),
            cmd_type: CmdType::Twist,
            type_hash: TypeHash::Rihs01,
            keep_last_command: false,
            goal_topic: None,
            goal_frame: team::TEAM_FRAME.into(),
        }
    }
}

/// An endpoint of ours on the ROS graph, for its id: one scheme (issue 33) for the graph's
/// tokens ([`Ros2Robots::graph_tokens`]) and the publishers' GIDs in every sample's attachment
/// ([`gid`]). The `k`-th node of a session has id 3k, its pose endpoint 3k + 1, its velocity
/// endpoint 3k + 2 (an agent's session holds one node, k = 0; the simulated fleet's one per
/// robot, k = the robot).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Endpoint {
    /// The pose topic's endpoint of the session's `k`-th node.
    Pose { k: u32 },
    /// The velocity topic's endpoint of the session's `k`-th node.
    Velocity { k: u32 },
    /// The dead man's switch: the zeros agent `by` puts on robot `robot`'s velocity topic (no
    /// declared endpoint, so no graph token; ids past every node's).
    Switch { by: u32, robot: u32 },
    /// The world's `which`-th team topic (`team::TeamLook::topics`, issue 34), on its own node
    /// (ids past every robot node's, apart from the switch's).
    Team { which: u32 },
    /// The goal topic's subscription (issue 34) of the session's `k`-th node (an agent's, or
    /// the world's own).
    Goal { k: u32 },
}

impl Endpoint {
    /// The endpoint's id in its session.
    pub fn id(self) -> u32 {
        match self {
            Endpoint::Pose { k } => 3 * k + 1,
            Endpoint::Velocity { k } => 3 * k + 2,
            Endpoint::Switch { by, robot } => 0x8000_0000 | (by << 16) | robot,
            Endpoint::Team { which } => 0x4000_0000 | which,
            Endpoint::Goal { k } => 0x2000_0000 | k,
        }
    }
}

/// The GID of endpoint `e`'s publisher in session `zid` (rmw_zenoh's attachment carries it).
pub fn gid(zid: &str, e: Endpoint) -> [u8; 16] {
    attachment::gid(zid, e.id())
}

/// The ROS node name of each robot's agent, in the robot's namespace.
pub const AGENT_NODE: &str = "deformo_agent";

/// Which side of a robot's two topics a ROS node is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraphSide {
    /// The robot (a simulated fleet's `sim_robot`): publishes its pose, subscribes its velocity.
    Robot,
    /// Its agent (`deformo_agent`): subscribes the pose, publishes the velocity.
    Agent,
}

impl Ros2Robots {
    /// The ROS graph's tokens (rmw_zenoh's `@ros2_lv`) of the `k`-th node of session `zid`, on
    /// robot `id`'s topics, from `side`: its node token and its two endpoints, so that `ros2
    /// node list` and `ros2 topic info` show it, with [`Endpoint`]'s ids.
    pub fn graph_tokens(&self, zid: &str, k: u32, id: u32, side: GraphSide) -> Vec<String> {
        use graph::Endpoint::{Publisher, Subscription};
        let (name, pose, cmd) = match side {
            GraphSide::Robot => ("sim_robot", Publisher, Subscription),
            GraphSide::Agent => (AGENT_NODE, Subscription, Publisher),
        };
        let nid = 3 * k;
        let (pose_id, cmd_id) = (Endpoint::Pose { k }.id(), Endpoint::Velocity { k }.id());
        let node = graph::Node {
            domain: self.domain_id,
            zid: zid.into(),
            nid,
            namespace: self.namespace_of(id),
            name: name.into(),
        };
        let (pt, ct) = (self.pose_type, self.cmd_type);
        vec![
            node.token(),
            node.endpoint(pose, pose_id, &self.pose_topic_of(id), pt.dds(), pt.hash(self.type_hash)),
            node.endpoint(cmd, cmd_id, &self.cmd_topic_of(id), ct.dds(), ct.hash(self.type_hash)),
        ]
    }

    /// The token of the `k`-th node of session `zid` (robot `id`'s agent, named `node`, or the
    /// world's own node in namespace `ns`) subscribing team `team`'s goal topic (issue 34), so
    /// that `ros2 topic info` lists who hears goals.
    pub fn goal_token(&self, zid: &str, k: u32, ns: &str, node: &str, team: &str) -> String {
        let n = graph::Node {
            domain: self.domain_id,
            zid: zid.into(),
            nid: 3 * k,
            namespace: ns.into(),
            name: node.into(),
        };
        let (id, t) = (Endpoint::Goal { k }.id(), PoseType::PoseStamped);
        n.endpoint(graph::Endpoint::Subscription, id, &self.goal_topic_of(team), t.dds(), t.hash(self.type_hash))
    }

    /// Robot `i`'s namespace, `/robot3`.
    pub fn namespace_of(&self, i: u32) -> String {
        self.namespace.replace("{i}", &i.to_string())
    }

    /// Robot `i`'s fully qualified pose topic, `/robot3/odom`.
    pub fn pose_topic_of(&self, i: u32) -> String {
        format!("{}/{}", self.namespace_of(i), self.pose_topic)
    }

    /// Robot `i`'s fully qualified velocity topic, `/robot3/cmd_vel`.
    pub fn cmd_topic_of(&self, i: u32) -> String {
        format!("{}/{}", self.namespace_of(i), self.cmd_topic)
    }

    /// The Zenoh key of robot `i`'s pose samples.
    pub fn pose_key(&self, i: u32) -> String {
        keys::topic_key(
            self.domain_id,
            &self.pose_topic_of(i),
            self.pose_type.dds(),
            self.pose_type.hash(self.type_hash),
        )
    }

    /// The goal topic of team `team`: `[robots] goal_topic`, or `/<team>/goal_pose`.
    pub fn goal_topic_of(&self, team: &str) -> String {
        self.goal_topic.clone().unwrap_or_else(|| format!("{}/goal_pose", team::team_namespace(team)))
    }

    /// The Zenoh key of team `team`'s goals.
    pub fn goal_key(&self, team: &str) -> String {
        let t = PoseType::PoseStamped;
        keys::topic_key(self.domain_id, &self.goal_topic_of(team), t.dds(), t.hash(self.type_hash))
    }

    /// The Zenoh key of robot `i`'s velocity commands.
    pub fn cmd_key(&self, i: u32) -> String {
        keys::topic_key(self.domain_id, &self.cmd_topic_of(i), self.cmd_type.dds(), self.cmd_type.hash(self.type_hash))
    }
}

/// Why a ROS name is not one (rcl's rules for topic names and namespaces).
pub fn check_name(name: &str, absolute: bool) -> Result<(), String> {
    if name.is_empty() {
        return Err("is empty".into());
    }
    let body = match (absolute, name.strip_prefix('/')) {
        (true, Some(rest)) => rest,
        (true, None) => return Err(format!("{name:?} must start with '/'")),
        (false, Some(_)) => return Err(format!("{name:?} must be relative to the robot's namespace (no leading '/')")),
        (false, None) => name,
    };
    if body.is_empty() {
        return if absolute {
            Err("\"/\", the root namespace, is shared by all robots".into())
        } else {
            Err("is empty".into())
        };
    }
    for token in body.split('/') {
        if token.is_empty() {
            return Err(format!("{name:?} has an empty token ('//' or a trailing '/')"));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(format!("{name:?}: the token {token:?} starts with a digit"));
        }
        if let Some(c) = token.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '_')) {
            return Err(format!("{name:?}: {c:?} is not allowed (letters, digits and '_' only)"));
        }
        if token.contains("__") {
            return Err(format!("{name:?}: '__' is reserved"));
        }
    }
    Ok(())
}

/// Why `pattern` is not a namespace pattern: it must hold `{i}` once and, with an id in its
/// place, be an absolute ROS namespace.
pub fn check_namespace_pattern(pattern: &str) -> Result<(), String> {
    match pattern.matches("{i}").count() {
        0 => return Err(format!("{pattern:?} has no {{i}}: every robot would share one namespace")),
        1 => {}
        _ => return Err(format!("{pattern:?} has {{i}} more than once")),
    }
    // `{i}` may begin a token (`/r/{i}`): a name token cannot start with a digit, so say so.
    check_name(&pattern.replace("{i}", "0"), true).map_err(|e| e.replace("\"0\"", "\"{i}\""))?;
    check_name(&pattern.replace("{i}", "x"), true)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The bytes of a fixture's hex line.
    pub(crate) fn hex(s: &str) -> Vec<u8> {
        let s = s.trim();
        (0..s.len() / 2).map(|k| u8::from_str_radix(&s[2 * k..2 * k + 2], 16).unwrap()).collect()
    }

    /// One id scheme for the graph's tokens (issue 33): node 3k, the pose endpoint 3k + 1, the
    /// velocity endpoint 3k + 2, publisher and subscription swapped between a robot and its
    /// agent.
    #[test]
    fn graph_tokens_have_one_id_scheme_and_the_two_sides_mirror_each_other() {
        let r = Ros2Robots::default();
        let robot = r.graph_tokens("ab", 2, 2, GraphSide::Robot);
        let agent = r.graph_tokens("cd", 0, 2, GraphSide::Agent);
        assert!(robot[0].contains("/ab/6/6/NN/") && robot[0].ends_with("/%robot2/sim_robot"), "{}", robot[0]);
        assert!(robot[1].contains("/ab/6/7/MP/") && robot[1].contains("%robot2%odom"), "{}", robot[1]);
        assert!(robot[2].contains("/ab/6/8/MS/") && robot[2].contains("%robot2%cmd_vel"), "{}", robot[2]);
        assert!(agent[0].contains("/cd/0/0/NN/") && agent[0].ends_with("/deformo_agent"), "{}", agent[0]);
        assert!(agent[1].contains("/cd/0/1/MS/") && agent[1].contains("%robot2%odom"), "{}", agent[1]);
        assert!(agent[2].contains("/cd/0/2/MP/") && agent[2].contains("%robot2%cmd_vel"), "{}", agent[2]);
    }

    #[test]
    fn ros_names_follow_rcls_rules() {
        assert!(check_name("odom", false).is_ok());
        assert!(check_name("sensors/odom_1", false).is_ok());
        assert!(check_name("/odom", false).is_err());
        assert!(check_name("odom/", false).is_err());
        assert!(check_name("a//b", false).is_err());
        assert!(check_name("1odom", false).is_err());
        assert!(check_name("cmd-vel", false).is_err());
        assert!(check_name("", false).is_err());
        assert!(check_name("/robot0", true).is_ok());
        assert!(check_name("robot0", true).is_err());
        assert!(check_name("/", true).is_err());
        assert!(check_namespace_pattern("/robot{i}").is_ok());
        assert!(check_namespace_pattern("/team/tb_{i}").is_ok());
        assert!(check_namespace_pattern("/robot").unwrap_err().contains("{i}"));
        assert!(check_namespace_pattern("/r{i}/{i}").is_err());
        assert!(check_namespace_pattern("/r/{i}").unwrap_err().contains("digit"));
        assert!(check_namespace_pattern("robot{i}").is_err());
    }

    #[test]
    fn a_robots_keys_are_rmw_zenohs() {
        let r = Ros2Robots::default();
        assert_eq!(r.namespace_of(3), "/robot3");
        assert_eq!(
            r.cmd_key(0),
            "0/robot0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
        );
        assert_eq!(
            r.pose_key(5),
            "0/robot5/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
        );
        let humble = Ros2Robots { type_hash: TypeHash::NotSupported, domain_id: 7, ..Ros2Robots::default() };
        assert_eq!(humble.cmd_key(1), "7/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported");
    }
}
