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

#[cfg(test)]
mod tests {
    use super::*;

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
