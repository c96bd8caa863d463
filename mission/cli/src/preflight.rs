//! Before `mission run --real-robots` starts anything (issue 34, item 6): is the ROS 2 network
//! there, and does it have the mission's robots on the mission's topics, types and hashes? Each
//! problem is one line naming the endpoint or topic and what to check, with none of Zenoh's
//! words: exit 1 where the network is wrong (no router), exit 2 where the mission or the robot
//! is (another type or hash: the run would never hear that robot). A robot whose topics are not
//! there yet is said and the run goes on: the recorder waits `--wait-robots-s` for it.

use std::time::Duration;

use anyhow::bail;
use mission::exit::BadInput;
use mission::ros2::graph;
use mission::Mission;

/// Whether the ROS 2 network's router at `ep` (`tcp/HOST:PORT`, `run::parse_router`) takes a TCP
/// connection, before any process is started: otherwise every process would fail with Zenoh's
/// own words (paths into the crate registry) and nothing that says what to do. A network that
/// is not there is exit 1, not bad input.
pub fn reach_router(ep: &str) -> anyhow::Result<()> {
    use std::net::{TcpStream, ToSocketAddrs};
    let addr = ep.split_once('/').map_or(ep, |(_, a)| a);
    let hint = "start rmw_zenohd there (`ros2 run rmw_zenoh_cpp rmw_zenohd`), or give its address with --ros2-router";
    let addrs: Vec<_> = match addr.to_socket_addrs() {
        Ok(a) => a.collect(),
        Err(e) => bail!("the ROS 2 router's host in {ep} does not resolve ({e}): check the name, or {hint}"),
    };
    let mut last = None;
    for a in &addrs {
        match TcpStream::connect_timeout(a, Duration::from_secs(3)) {
            Ok(_) => return Ok(()),
            Err(e) => last = Some(e),
        }
    }
    let why = last.map_or_else(|| "no address".to_string(), |e| e.to_string());
    bail!("no ROS 2 router answers at {ep} ({why}): {hint}")
}

/// How long the router has to answer the graph's tokens.
const GRAPH_TIMEOUT: Duration = Duration::from_secs(3);

/// Reads the ROS graph's endpoint tokens on `ep`'s router (a client session, as `ros2 topic
/// list` would; in secure mode as the team's `world`, from the team's certificates in `tls`)
/// and checks the mission's robots' topics against them (`graph::check`).
pub async fn check_graph(ep: &str, mission: &Mission, tls: Option<&std::path::Path>) -> anyhow::Result<()> {
    let Some(robots) = &mission.robots else { return Ok(()) };
    let mut zenoh = mission_net::ZenohArgs {
        mode: Some(mission_net::Mode::Client),
        connect: vec![ep.to_string()],
        no_multicast_scouting: true,
        tls: tls.map(std::path::Path::to_path_buf),
        ..Default::default()
    };
    let world = mission_net::tls::Want::Exactly(mission_net::tls::Identity::World);
    zenoh.secure(world, Some(&mission.name))?;
    let session = zenoh.open().await?;
    let selector = format!("{}/{}/**", graph::PREFIX, robots.domain_id);
    let replies = session.liveliness().get(selector).timeout(GRAPH_TIMEOUT).await;
    let mut keys = Vec::new();
    if let Ok(replies) = replies {
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result() {
                keys.push(s.key_expr().as_str().to_string());
            }
        }
    }
    let _ = session.close().await;
    let n = mission.n() as u32;
    let findings = graph::check(robots, n, keys.iter().map(String::as_str));
    let domain = robots.domain_id;
    if let Some(m) = findings.iter().find(|f| f.is_mismatch()) {
        return Err(BadInput(m.line(domain)).into());
    }
    if findings.len() == n as usize && n > 0 {
        bail!(
            "no robot is on the ROS 2 network at {ep} (ROS_DOMAIN_ID {domain}): nothing publishes {} … {}; start \
             the robots' bringup with RMW_IMPLEMENTATION=rmw_zenoh_cpp and ROS_DOMAIN_ID={domain}, in the \
             namespaces of [robots] namespace",
            robots.pose_topic_of(0),
            robots.pose_topic_of(n - 1)
        );
    }
    for f in &findings {
        eprintln!("warning: {}; the recorder waits --wait-robots-s for it", f.line(domain));
    }
    Ok(())
}
