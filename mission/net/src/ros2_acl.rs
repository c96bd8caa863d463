//! Secure mode on the ROS 2 side (issue 34): who may put and subscribe which of a ROS 2
//! mission's topics, as rules of the router's access control ([`crate::tls::acl`]).
//!
//! With `--real-robots` every process is a client of the robots' router (`rmw_zenohd`, or
//! `deformo-router --mission` standing in for it), and only the router receives from the
//! clients, so the router's rules are the ones that count: robot `i` may put only its own
//! `cmd_vel` and pose topic (its agent and its base share the robot's identity: they run on
//! it) and subscribe only to its own topics and the goals; the world (the recorder) may
//! publish the team's topics and subscribe to every pose; the operator may put goals (RViz2's
//! "2D Goal Pose"); the observer may subscribe to the team's topics; `fleet` — one process
//! that is every robot's base, as a simulator or a lab's bridge — may put every pose and
//! subscribe to every `cmd_vel`. Everyone may watch the ROS graph (`@ros2_lv`, what `ros2
//! topic list` reads); each may declare graph tokens only in its own namespace (the operator
//! and the fleet in any).

use mission::ros2::graph::PREFIX;
use mission::ros2::keys::{mangle, topic_key};
use mission::ros2::team::TeamLook;
use mission::Mission;
use serde_json::{json, Value};

use crate::tls::Identity;

/// A ROS 2 mission's topics, as the access rules name them.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Acl {
    domain: u32,
    /// Per robot: its pose key, its velocity key, its namespace (mangled, as tokens have it).
    robots: Vec<(String, String, String)>,
    goal: String,
    /// The team's topics (markers, target, status) and their namespace (mangled).
    team: Vec<String>,
    team_ns: String,
}

impl Ros2Acl {
    /// The rules of `m`'s ROS 2 topics; `None` for a mission without ROS 2 robots.
    pub fn of(m: &Mission) -> Option<Ros2Acl> {
        let r = m.robots.as_ref()?;
        let look = TeamLook::new(m);
        Some(Ros2Acl {
            domain: r.domain_id,
            robots: (0..m.n() as u32).map(|i| (r.pose_key(i), r.cmd_key(i), mangle(&r.namespace_of(i)))).collect(),
            goal: r.goal_key(&m.name),
            team: look
                .topics()
                .iter()
                .map(|(topic, ty)| topic_key(r.domain_id, topic, &ty.dds(), ty.hash(r.type_hash)))
                .collect(),
            team_ns: mangle(&look.ns),
        })
    }

    /// Graph tokens of the nodes in namespace `ns` (mangled): `@ros2_lv/<domain>/<zid>/<nid>/
    /// <eid>/<kind>/<enclave>/<ns>/…`.
    fn tokens_in(&self, ns: &str) -> String {
        format!("{PREFIX}/{}/*/*/*/*/*/{ns}/**", self.domain)
    }

    /// The rules, each named; [`Ros2Acl::rules_of`] says who gets which.
    pub(crate) fn rules(&self) -> Vec<Value> {
        let rule = |id: String, messages: &[&str], keys: Vec<String>| json!({"id": id, "messages": messages, "flows": ["ingress"], "permission": "allow", "key_exprs": keys});
        let (put, sub, token) = (&["put"][..], &["declare_subscriber"][..], &["liveliness_token"][..]);
        let all_poses: Vec<String> = self.robots.iter().map(|r| r.0.clone()).collect();
        let all_cmds: Vec<String> = self.robots.iter().map(|r| r.1.clone()).collect();
        let any_token = format!("{PREFIX}/{}/**", self.domain);
        let mut out = vec![
            rule(
                "ros2-graph".into(),
                &["declare_liveliness_subscriber", "liveliness_query"],
                vec![format!("{PREFIX}/**")],
            ),
            rule("ros2-world-put".into(), put, self.team.clone()),
            rule("ros2-world-sub".into(), sub, all_poses.iter().cloned().chain([self.goal.clone()]).collect()),
            rule("ros2-world-token".into(), token, vec![self.tokens_in(&self.team_ns)]),
            rule("ros2-operator-put".into(), put, vec![self.goal.clone()]),
            rule("ros2-any-token".into(), token, vec![any_token]),
            rule("ros2-observer-sub".into(), sub, self.team.iter().cloned().chain([self.goal.clone()]).collect()),
            rule("ros2-fleet-put".into(), put, all_poses),
            rule("ros2-fleet-sub".into(), sub, all_cmds),
        ];
        for (i, (pose, cmd, ns)) in self.robots.iter().enumerate() {
            out.push(rule(format!("ros2-robot-{i}-put"), put, vec![pose.clone(), cmd.clone()]));
            out.push(rule(format!("ros2-robot-{i}-sub"), sub, vec![pose.clone(), cmd.clone(), self.goal.clone()]));
            out.push(rule(format!("ros2-robot-{i}-token"), token, vec![self.tokens_in(ns)]));
        }
        out
    }

    /// The ids of [`Ros2Acl::rules`] that `id` gets.
    pub(crate) fn rules_of(&self, id: Identity) -> Vec<String> {
        let ids: &[&str] = match id {
            Identity::World => &["ros2-graph", "ros2-world-put", "ros2-world-sub", "ros2-world-token"],
            Identity::Operator => &["ros2-graph", "ros2-operator-put", "ros2-any-token"],
            Identity::Observer => &["ros2-graph", "ros2-observer-sub"],
            Identity::Fleet => &["ros2-graph", "ros2-fleet-put", "ros2-fleet-sub", "ros2-any-token"],
            Identity::Router => &[],
            Identity::Robot(i) if (i as usize) < self.robots.len() => {
                return ["ros2-graph".to_string()]
                    .into_iter()
                    .chain(["put", "sub", "token"].map(|k| format!("ros2-robot-{i}-{k}")))
                    .collect()
            }
            Identity::Robot(_) => &["ros2-graph"],
        };
        ids.iter().map(|s| s.to_string()).collect()
    }
}

/// A configuration for the robots' router (`rmw_zenohd`, `ZENOH_ROUTER_CONFIG_URI`) in secure
/// mode, as JSON5 text: listening on `listen` with the `router` identity's certificates in
/// `router_dir`, mutual TLS, and [`crate::tls::acl`] with `ros2`'s rules — the rules
/// `deformo-router --tls … --mission …` applies. Zenoh's other settings keep their defaults.
pub fn router_config(
    team: &crate::tls::TeamInfo,
    ros2: &Ros2Acl,
    router_dir: &std::path::Path,
    listen: &str,
) -> String {
    let file = |name: &str| router_dir.join(name).to_string_lossy().to_string();
    let config = json!({
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "transport": {"link": {"tls": {
            "root_ca_certificate": file("ca.pem"),
            "listen_certificate": file("cert.pem"),
            "listen_private_key": file("key.pem"),
            "connect_certificate": file("cert.pem"),
            "connect_private_key": file("key.pem"),
            "enable_mtls": true,
            "verify_name_on_connect": false,
            "close_link_on_expiration": true,
        }}},
        "access_control": crate::tls::acl(team, Some(ros2)),
    });
    let mut text = String::from(
        "// The robots' Zenoh router in deformo's secure mode (issue 34, docs/ROS2.md): written by\n\
         // `mission certs --mission`. Start rmw_zenohd with ZENOH_ROUTER_CONFIG_URI=<this file>.\n",
    );
    text.push_str(&serde_json::to_string_pretty(&config).expect("JSON serialises"));
    text.push('\n');
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tls::{acl, TeamInfo};

    fn mission() -> Mission {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../missions/turtlebots.toml")).unwrap();
        Mission::parse("turtlebots.toml", &text).unwrap()
    }

    #[test]
    fn each_robot_may_put_only_its_own_topics_and_the_file_is_a_zenoh_router_config() {
        let m = mission();
        let r = Ros2Acl::of(&m).unwrap();
        let info = TeamInfo { team: m.name.clone(), robots: m.n() as u32 };
        let a = acl(&info, Some(&r));
        let rule = |id: &str| a["rules"].as_array().unwrap().iter().find(|x| x["id"] == id).unwrap().clone();
        let robots = m.robots.as_ref().unwrap();
        let put3 = rule("ros2-robot-3-put");
        assert_eq!(put3["key_exprs"], json!([robots.pose_key(3), robots.cmd_key(3)]));
        let policy3 = a["policies"].as_array().unwrap().iter().find(|p| p["id"] == "robot-3").unwrap();
        let names: Vec<&str> = policy3["rules"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
        assert!(names.contains(&"ros2-robot-3-put") && !names.iter().any(|n| n.starts_with("ros2-robot-4")));
        assert!(!names.contains(&"ros2-fleet-put") && !names.contains(&"ros2-operator-put"));
        // Every rule a policy names exists.
        for p in a["policies"].as_array().unwrap() {
            for n in p["rules"].as_array().unwrap() {
                rule(n.as_str().unwrap());
            }
        }
        let dir = std::env::temp_dir().join(format!("deformo-rmw-zenohd-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rmw_zenohd.json5");
        std::fs::write(&path, router_config(&info, &r, &dir.join("router"), "tls/0.0.0.0:7447")).unwrap();
        let c = zenoh::Config::from_file(&path).expect("a Zenoh configuration");
        let back: serde_json::Value = serde_json::from_str(&c.get_json("access_control").unwrap()).unwrap();
        assert_eq!(back["rules"].as_array().unwrap().len(), a["rules"].as_array().unwrap().len());
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
