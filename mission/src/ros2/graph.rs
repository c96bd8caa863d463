//! The ROS graph as rmw_zenoh builds it from liveliness tokens (`liveliness_utils.cpp`):
//! `ros2 node list` and `ros2 topic list` show a node, publisher or subscription while its
//! token is alive.
//!
//! - node: `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>`;
//! - endpoint: `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<MP|MS>/<enclave>/<namespace>/<node>/<topic>/<dds type>/<hash>/<qos>`,
//!
//! every field mangled ([`super::keys::mangle`]), the topic with its leading slash.

use super::keys::mangle;

/// The liveliness prefix of the ROS graph.
pub const PREFIX: &str = "@ros2_lv";

/// The QoS field of rmw_zenoh's default profile with history depth 10 (reliable, volatile,
/// keep-last 10, no deadline, lifespan or liveliness lease): a part equal to the default is
/// left empty, as rmw_zenoh writes it.
pub const DEFAULT_QOS: &str = "::,10:,:,:,,";

/// A ROS node of ours: where its tokens live.
#[derive(Clone, Debug)]
pub struct Node {
    pub domain: u32,
    /// The session's id, as Zenoh prints it.
    pub zid: String,
    /// The node's id within the session.
    pub nid: u32,
    pub namespace: String,
    pub name: String,
}

/// Publisher (`MP`) or subscription (`MS`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Endpoint {
    Publisher,
    Subscription,
}

impl Node {
    /// The node's own token.
    pub fn token(&self) -> String {
        let Node { domain, zid, nid, .. } = self;
        format!("{PREFIX}/{domain}/{zid}/{nid}/{nid}/NN/%/{}/{}", mangle(&self.namespace), mangle(&self.name))
    }

    /// The token of endpoint `eid` (unique within the session) on `topic` (fully qualified).
    pub fn endpoint(&self, kind: Endpoint, eid: u32, topic: &str, dds_type: &str, hash: &str) -> String {
        let Node { domain, zid, nid, .. } = self;
        let k = match kind {
            Endpoint::Publisher => "MP",
            Endpoint::Subscription => "MS",
        };
        let (ns, name, topic) = (mangle(&self.namespace), mangle(&self.name), mangle(topic));
        format!("{PREFIX}/{domain}/{zid}/{nid}/{eid}/{k}/%/{ns}/{name}/{topic}/{dds_type}/{hash}/{DEFAULT_QOS}")
    }
}

/// An endpoint token of the ROS graph, read back (anyone's: a robot's driver, rmw_zenohd's
/// tools), its fields demangled.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EndpointToken {
    pub kind: Endpoint,
    pub namespace: String,
    pub node: String,
    /// Fully qualified (`/robot0/odom`).
    pub topic: String,
    pub dds_type: String,
    pub hash: String,
}

fn demangle(field: &str) -> String {
    if field == "%" {
        "/".into()
    } else {
        field.replace('%', "/")
    }
}

impl EndpointToken {
    /// A publisher or subscription token of `domain` (`None` for anything else: a node,
    /// a service, another domain, or not a token of this form).
    pub fn parse(key: &str, domain: u32) -> Option<EndpointToken> {
        let parts: Vec<&str> = key.split('/').collect();
        let [prefix, d, _zid, _nid, _eid, kind, _enclave, ns, node, topic, dds, hash, _qos] = parts[..] else {
            return None;
        };
        if prefix != PREFIX || d != domain.to_string() {
            return None;
        }
        let kind = match kind {
            "MP" => Endpoint::Publisher,
            "MS" => Endpoint::Subscription,
            _ => return None,
        };
        Some(EndpointToken {
            kind,
            namespace: demangle(ns),
            node: demangle(node),
            topic: demangle(topic),
            dds_type: dds.into(),
            hash: hash.into(),
        })
    }
}

/// What the graph says is wrong with one robot's topics before a run (issue 34, item 6): one
/// line each, naming the topic and what to check.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Finding {
    /// Nothing publishes the robot's pose topic (nor subscribes its velocity topic).
    Absent { robot: u32, topic: String },
    /// Someone publishes (or subscribes) the topic, with another type or hash than the
    /// mission's: the mission is wrong, or the robot.
    Mismatch { robot: u32, topic: String, found_type: String, found_hash: String, want_type: String, want_hash: String },
}

impl Finding {
    /// Whether the mission (or the robot) must change: a run would never hear that robot.
    pub fn is_mismatch(&self) -> bool {
        matches!(self, Finding::Mismatch { .. })
    }

    /// The one line a user reads, with what to check.
    pub fn line(&self, domain: u32) -> String {
        match self {
            Finding::Absent { robot, topic } => format!(
                "robot {robot}: nothing on the ROS 2 network publishes {topic} (ROS_DOMAIN_ID {domain}): check that \
                 the robot runs with RMW_IMPLEMENTATION=rmw_zenoh_cpp, ROS_DOMAIN_ID={domain} and the namespace of \
                 [robots] namespace, connected to this router"
            ),
            Finding::Mismatch { robot, topic, found_type, found_hash, want_type, want_hash } => {
                let hint = if found_type != want_type {
                    format!("set [robots] pose_type/cmd_type to the robot's type ({found_type})")
                } else if found_hash == super::TYPE_HASH_NOT_SUPPORTED {
                    "a Humble robot: set [robots] type_hash = \"humble\"".to_string()
                } else if want_hash == super::TYPE_HASH_NOT_SUPPORTED {
                    "a robot newer than Humble: set [robots] type_hash = \"rihs01\" (or leave it out)".to_string()
                } else {
                    "the robot's message definition differs from Jazzy's: check its ROS 2 distro".to_string()
                };
                format!(
                    "robot {robot}: {topic} is {found_type} with hash {found_hash} on the network, the mission \
                     expects {want_type} with {want_hash}: {hint}"
                )
            }
        }
    }
}

/// The graph's endpoint tokens (`keys`) checked against robot `i`'s two topics for each of
/// the `n` robots of `robots`: a robot whose pose topic no one publishes and whose velocity
/// topic no one subscribes is [`Finding::Absent`]; an endpoint on either topic with another
/// type or hash is a [`Finding::Mismatch`] (our own agents' endpoints are ours: left out by
/// node name). A robot that is fine gives nothing.
pub fn check<'a>(robots: &super::Ros2Robots, n: u32, keys: impl IntoIterator<Item = &'a str>) -> Vec<Finding> {
    let tokens: Vec<EndpointToken> = keys
        .into_iter()
        .filter_map(|k| EndpointToken::parse(k, robots.domain_id))
        .filter(|t| t.node != "deformo_agent" && t.node != "deformo_world")
        .collect();
    let mut out = Vec::new();
    for i in 0..n {
        let sides = [
            (
                robots.pose_topic_of(i),
                Endpoint::Publisher,
                robots.pose_type.name(),
                robots.pose_type.dds(),
                robots.pose_type.hash(robots.type_hash),
            ),
            (
                robots.cmd_topic_of(i),
                Endpoint::Subscription,
                robots.cmd_type.name(),
                robots.cmd_type.dds(),
                robots.cmd_type.hash(robots.type_hash),
            ),
        ];
        let mut seen = false;
        let mut wrong = None;
        for (topic, kind, name, dds, hash) in &sides {
            for t in tokens.iter().filter(|t| t.topic == *topic && t.kind == *kind) {
                seen = true;
                if t.dds_type != *dds || t.hash != *hash {
                    wrong.get_or_insert(Finding::Mismatch {
                        robot: i,
                        topic: topic.clone(),
                        found_type: ros_name(&t.dds_type),
                        found_hash: t.hash.clone(),
                        want_type: name.to_string(),
                        want_hash: hash.to_string(),
                    });
                }
            }
        }
        if let Some(w) = wrong {
            out.push(w);
        } else if !seen {
            out.push(Finding::Absent { robot: i, topic: robots.pose_topic_of(i) });
        }
    }
    out
}

/// `pkg::msg::dds_::Type_` as `pkg/msg/Type`.
fn ros_name(dds: &str) -> String {
    match dds.split_once("::msg::dds_::") {
        Some((pkg, ty)) => format!("{pkg}/msg/{}", ty.strip_suffix('_').unwrap_or(ty)),
        None => dds.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A robot's driver's tokens as rmw_zenoh writes them, checked against the mission: right,
    /// a Humble robot, another type, nothing; our own agents' tokens never count.
    #[test]
    fn the_graph_says_which_robot_is_absent_or_speaks_another_type() {
        let r = super::super::Ros2Robots { domain_id: 7, ..Default::default() };
        let node = |ns: &str, name: &str| Node {
            domain: 7,
            zid: "ab".into(),
            nid: 1,
            namespace: ns.into(),
            name: name.into(),
        };
        let odom = |ns: &str, name: &str, dds: &str, hash: &str| {
            node(ns, name).endpoint(Endpoint::Publisher, 2, &format!("{ns}/odom"), dds, hash)
        };
        let (dds, hash) = (r.pose_type.dds(), r.pose_type.hash(r.type_hash));
        let good = odom("/robot0", "turtlebot3_node", dds, hash);
        let humble = odom("/robot1", "turtlebot3_node", dds, super::super::TYPE_HASH_NOT_SUPPORTED);
        let other = odom("/robot2", "mocap", "geometry_msgs::msg::dds_::PoseStamped_", "RIHS01_x");
        let ours = odom("/robot3", "deformo_agent", "x", "y");
        let elsewhere = odom("/robot3", "turtlebot3_node", dds, hash).replacen("/7/", "/8/", 1);
        let keys = [
            good.as_str(),
            humble.as_str(),
            other.as_str(),
            ours.as_str(),
            elsewhere.as_str(),
            "@ros2_lv/7/ab/1/1/NN/%/%robot0/x",
        ];
        let f = check(&r, 4, keys);
        assert_eq!(f.len(), 3, "{f:?}");
        assert!(
            matches!(&f[0], Finding::Mismatch { robot: 1, found_hash, .. } if found_hash == "TypeHashNotSupported"),
            "{f:?}"
        );
        assert!(
            f[0].line(7).contains("type_hash = \"humble\"") && f[0].line(7).contains("/robot1/odom"),
            "{}",
            f[0].line(7)
        );
        assert!(
            matches!(&f[1], Finding::Mismatch { robot: 2, found_type, .. } if found_type == "geometry_msgs/msg/PoseStamped"),
            "{f:?}"
        );
        assert!(f[1].line(7).contains("pose_type"), "{}", f[1].line(7));
        assert_eq!(f[2], Finding::Absent { robot: 3, topic: "/robot3/odom".into() });
        assert!(f[2].line(7).contains("ROS_DOMAIN_ID=7") && !f[2].is_mismatch());
    }

    #[test]
    fn tokens_have_the_designs_parts() {
        let n =
            Node { domain: 0, zid: "a1b2".into(), nid: 3, namespace: "/robot0".into(), name: "deformo_agent".into() };
        let t = n.token();
        assert_eq!(t, "@ros2_lv/0/a1b2/3/3/NN/%/%robot0/deformo_agent");
        assert_eq!(t.split('/').count(), 9);
        let e = n.endpoint(Endpoint::Publisher, 4, "/robot0/cmd_vel", "geometry_msgs::msg::dds_::Twist_", "RIHS01_x");
        assert_eq!(
            e,
            "@ros2_lv/0/a1b2/3/4/MP/%/%robot0/deformo_agent/%robot0%cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_x/::,10:,:,:,,"
        );
        assert_eq!(e.split('/').count(), 13);
        assert!(e.split('/').all(|p| !p.is_empty()));
    }
}
