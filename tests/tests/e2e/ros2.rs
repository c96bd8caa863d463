//! Issue 22: the team drives ROS 2 robots over rmw_zenoh, checked against peers the project did
//! not write. `tests/peer/ros2_fleet.py` is a fleet of differential-drive robots on PyPI's
//! `zenoh-ros2-sdk` (its own unicycle integration; every command decoded by `rosbags` and its
//! attachment parsed from the raw sample), and `tests/peer/ros2_graph.py` reads the ROS graph
//! from the liveliness tokens as `ros2 node list` would (the sdk's own token parser). The
//! simulated fleet (`sim-world` playing the robots) is driven through `mission run`, and the
//! dead man's switch stops a `kill -9`'d agent's robot that would otherwise drive on.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use deformo_tests::*;
use mission::event::Event;
use mission::{FaultKind, Mission, Vec3};
use serde_json::Value;

pub(crate) fn python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(peer_python)
}

/// `missions/turtlebots.toml` as this test's own team, on its own ROS domain.
fn turtlebots(dir: &Path, name: &str, domain: u32, extra_robots: &str) -> (PathBuf, Mission) {
    shipped(dir, "turtlebots", name, domain, extra_robots)
}

/// `missions/FILE.toml` (a ROS 2 mission) as this test's own team, on its own ROS domain.
pub(crate) fn shipped(dir: &Path, file: &str, name: &str, domain: u32, extra_robots: &str) -> (PathBuf, Mission) {
    let path = format!("missions/{file}.toml");
    let text = std::fs::read_to_string(workspace().join(&path)).expect("the shipped mission");
    let text = text
        .replace(&format!("name = \"{file}\""), &format!("name = \"{}\"", team(name)))
        .replace("domain_id = 0", &format!("domain_id = {domain}\n{extra_robots}"));
    let file = dir.join(format!("{file}.toml"));
    std::fs::write(&file, &text).expect("writing the mission");
    let m = Mission::load(&file).expect("the test's mission is valid");
    (file, m)
}

/// The look-ahead points of the independent fleet's final line (its `poses`: axle and heading
/// of each robot, by its own integration).
pub(crate) fn final_points(fin: &Value, m: &Mission) -> Vec<Vec3> {
    let l = m.world.unicycle.expect("unicycles").lookahead_m;
    fin["poses"]
        .as_array()
        .expect("poses")
        .iter()
        .map(|p| {
            let (x, y, th) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap());
            Vec3::new(x + l * th.cos(), y + l * th.sin(), 0.0)
        })
        .collect()
}

pub(crate) fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Whether the look-ahead points `q` are in the mission's target, by the world's own test.
fn in_target(m: &Mission, q: &[Vec3]) -> bool {
    in_target_of(m, q, &m.targets[0])
}

/// Whether the look-ahead points `q` are in target `t`, by the world's own test.
pub(crate) fn in_target_of(m: &Mission, q: &[Vec3], t: &mission::TargetSpec) -> bool {
    let f = m.formation();
    let metrics = f.snapshot(q, &t.target).metrics(q);
    sim_world::reach::within(&metrics, m.n(), sim_world::reach::shape_size(&f), t, &m.reach_tolerance())
}

/// The ROS 2 network's router: ours (no rmw_zenohd on these machines), and its endpoint.
pub(crate) fn router(dir: &Path) -> (Proc, String) {
    let ep = format!("tcp/127.0.0.1:{}", ports(1)[0]);
    let router_args = vec!["--listen".into(), ep.clone(), "--no-multicast-scouting".into()];
    let router = Proc::spawn("router", &bin("deformo-router"), &router_args, dir.join("router.log"));
    assert!(wait_until(Duration::from_secs(10), || router.output().contains("ready")), "{}", router.output());
    (router, ep)
}

/// The independent fleet of mission `m`'s robots on the router at `ep`, started where the
/// mission says its look-ahead points are (the axles behind them), its bodies measured, with
/// `extra` arguments; ready. Returns it and its log.
pub(crate) fn fleet(dir: &Path, name: &str, m: &Mission, ep: &str, domain: u32, extra: &[&str]) -> (Proc, PathBuf) {
    let radius = m.safety.expect("the TurtleBots have bodies").radius_m;
    let uni = m.world.unicycle.expect("unicycles");
    let start: Vec<String> = m
        .start
        .iter()
        .zip(&m.start_headings)
        .map(|(p, th)| {
            let a = uni.axle(*p, *th);
            format!("{},{},{}", a.x, a.y, th)
        })
        .collect();
    let log = dir.join(format!("{name}.jsonl"));
    let mut fleet_args: Vec<String> = vec![
        s(&workspace().join("tests/peer/ros2_fleet.py")),
        "--router".into(),
        ep.into(),
        "--domain".into(),
        domain.to_string(),
        "--namespace".into(),
        "/robot{i}".into(),
        // One argument, `=`-joined: a start's first coordinate may be negative (the lined-up
        // robots), which argparse would take for an option.
        format!("--start={}", start.join(";")),
        // Odometry at 25 Hz, a TurtleBot 3's rate, and light on this 2-core machine's CPU.
        "--rate-hz".into(),
        "25".into(),
        "--hold-last".into(),
        "--log".into(),
        s(&log),
        "--radius".into(),
        radius.to_string(),
    ];
    fleet_args.extend(extra.iter().map(|a| a.to_string()));
    let fleet = Proc::spawn(name, python(), &fleet_args, dir.join(format!("{name}.log")));
    assert!(wait_until(Duration::from_secs(30), || fleet.output().contains("ready")), "{}", fleet.output());
    (fleet, log)
}

/// The independent fleet's log (`--log`): one JSON object a line.
pub(crate) fn fleet_log(log: &Path) -> Vec<Value> {
    std::fs::read_to_string(log)
        .expect("the fleet's log")
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("fleet log line {l:?}: {e}")))
        .collect()
}

/// The ROS graph the independent reader sees through the router at `port`.
fn graph(port: u16, domain: u32) -> Value {
    let out = std::process::Command::new(python())
        .arg(workspace().join("tests/peer/ros2_graph.py"))
        .args(["--router", &format!("tcp/127.0.0.1:{port}"), "--domain", &domain.to_string()])
        .output()
        .expect("running ros2_graph.py");
    assert!(out.status.success(), "ros2_graph.py failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("ros2_graph.py prints JSON")
}

/// The records in `out` exported for Foxglove (`mission export --mcap DIR/NAME`), as the
/// independent reader (`tests/peer/read_mcap.py`, PyPI's `mcap`) reads them back.
fn exported(dir: &Path, out: &Path, name: &str) -> Value {
    let mcap = dir.join(name);
    let export = vec!["export".into(), s(out), "--mcap".into(), s(&mcap)];
    let (st, said) = run_to_end("export", &bin("mission"), &export, dir, Duration::from_secs(60));
    assert!(st.success(), "mission export: {said}");
    let read = std::process::Command::new(python())
        .arg(workspace().join("tests/peer/read_mcap.py"))
        .arg(&mcap)
        .output()
        .expect("running read_mcap.py");
    assert!(read.status.success(), "read_mcap.py: {}", String::from_utf8_lossy(&read.stderr));
    serde_json::from_slice(&read.stdout).expect("read_mcap.py prints JSON")
}

fn has(list: &Value, pred: impl Fn(&Value) -> bool) -> bool {
    list.as_array().is_some_and(|a| a.iter().any(pred))
}

#[test]
fn the_simulated_fleet_reaches_the_hexagon_and_the_ros_graph_shows_the_agents() {
    let dir = test_dir("ros2-sim");
    let domain = 21;
    // From the lined-up start (issue 31): without the safety filter two look-ahead points met
    // within 2 cm.
    let (file, m) = shipped(&dir, "turtlebots-lineup", "ros2-sim", domain, "");
    let out = dir.join("run");
    let base = consecutive_ports(m.n() as u16 + 1);
    let args = run_args(&file, &out, &["--base-port", &base.to_string(), "-q"]);
    let mut run = Proc::spawn("mission run", &bin("mission"), &args, dir.join("run.log"));
    // Once the team is moving, the graph as `ros2 node list` would show it.
    let moving = wait_until(Duration::from_secs(60), || {
        std::fs::read_to_string(out.join("trajectory.csv")).is_ok_and(|t| t.lines().count() > 10 * m.n())
    });
    assert!(moving, "the team never started:\n{}", run.output());
    let g = graph(base, domain);
    for i in 0..m.n() {
        let ns = format!("/robot{i}");
        for node in ["deformo_agent", "sim_robot"] {
            assert!(
                has(&g["nodes"], |n| n["namespace"] == ns.as_str() && n["name"] == node),
                "no node {ns}/{node}: {g:#}"
            );
        }
        let cmd = format!("{ns}/cmd_vel");
        let odom = format!("{ns}/odom");
        // The sdk's parser reads the token's DDS type back as the ROS type.
        let (twist, hash) = ("geometry_msgs/msg/Twist", m.robots.as_ref().unwrap().cmd_type.hash(Default::default()));
        assert!(
            has(&g["publishers"], |p| {
                p["node"] == format!("{ns}/deformo_agent").as_str()
                    && p["topic"] == cmd.as_str()
                    && p["type"] == twist
                    && p["hash"] == hash
                    && p["qos"] == "::,10:,:,:,,"
            }),
            "agent {i} publishes no {cmd}: {g:#}"
        );
        assert!(
            has(&g["subscriptions"], |p| p["node"].as_str().is_some_and(|n| n.ends_with("deformo_agent"))
                && p["topic"] == odom.as_str()),
            "agent {i} subscribes no {odom}: {g:#}"
        );
        assert!(
            has(&g["subscriptions"], |p| p["node"].as_str().is_some_and(|n| n.ends_with("sim_robot"))
                && p["topic"] == cmd.as_str()),
            "robot {i} subscribes no {cmd}: {g:#}"
        );
    }
    assert_eq!(g["invalid"].as_array().map(Vec::len), Some(0), "malformed tokens: {g:#}");
    team_topics(&g, &m, base, domain);
    let st =
        run.wait_timeout(Duration::from_secs(180)).unwrap_or_else(|| panic!("mission run hung:\n{}", run.output()));
    assert!(st.success(), "mission run exited {st}:\n{}", run.output());
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["converged"], true, "{summary:#}");
    // The world measured the bodies at its physics rate: never in contact.
    assert_eq!(summary["contacts"], 0, "{summary:#}");
    assert_eq!(summary["safety"], "on", "{summary:#}");
    assert!(summary["min_gap_m"].as_f64().is_some_and(|g| g > 0.0), "{summary:#}");
    // The world took the agents' commands from their ROS topics: as many as it sensed, less the
    // few sent before a robot's first pose.
    let c = &summary["messages"]["counters"];
    assert!(c["received"].as_u64().unwrap() * 10 >= c["sent"].as_u64().unwrap() * 9, "{c}");
    let reasons = &summary["messages"]["dropped_by_reason"];
    assert!(reasons.get("ros2-cdr").is_none() && reasons.get("ros2-encapsulation").is_none(), "{reasons}");
}

/// Issue 34, item 2: the world publishes the team on ROS 2 topics, as RViz2 and Foxglove read
/// them: zenoh-ros2-sdk subscribes each by its own keys and hashes and decodes it with its own
/// types, `rosbags` decodes the same bytes, every sample carries rmw_zenoh's attachment numbered
/// from 1, at 5 Hz; the graph (`g`, read by the sdk's parser) lists their publisher.
fn team_topics(g: &Value, m: &Mission, port: u16, domain: u32) {
    let ns = mission::ros2::team::team_namespace(&m.name);
    let node = format!("{ns}/deformo_world");
    assert!(has(&g["nodes"], |n| n["namespace"] == ns.as_str() && n["name"] == "deformo_world"), "no {node}: {g:#}");
    for (topic, ty) in [
        ("markers", mission::ros2::team::MARKER_ARRAY),
        ("target", mission::ros2::team::POSE_ARRAY),
        ("status", mission::ros2::team::DIAGNOSTIC_ARRAY),
    ] {
        let full = format!("{ns}/{topic}");
        assert!(
            has(&g["publishers"], |p| p["node"] == node.as_str()
                && p["topic"] == full.as_str()
                && p["type"] == ty.name
                && p["hash"] == ty.rihs01),
            "no publisher of {full}: {g:#}"
        );
    }
    // It and every agent hear the team's goal topic (issue 34), as `ros2 topic info` would show.
    let goal = m.robots.as_ref().unwrap().goal_topic_of(&m.name);
    let pose = mission::ros2::PoseType::PoseStamped;
    let agents = (0..m.n()).map(|i| format!("/robot{i}/deformo_agent"));
    for who in std::iter::once(node.clone()).chain(agents) {
        assert!(
            has(&g["subscriptions"], |p| p["node"] == who.as_str()
                && p["topic"] == goal.as_str()
                && p["type"] == pose.name()
                && p["hash"] == pose.hash(Default::default())),
            "{who} subscribes no {goal}: {g:#}"
        );
    }
    let secs = 3.0;
    let out = std::process::Command::new(python())
        .arg(workspace().join("tests/peer/ros2_team_listener.py"))
        .args(["--router", &format!("tcp/127.0.0.1:{port}"), "--domain", &domain.to_string()])
        .args(["--team-ns", &ns, "--duration-s", &secs.to_string()])
        .output()
        .expect("running ros2_team_listener.py");
    assert!(out.status.success(), "ros2_team_listener.py: {}", String::from_utf8_lossy(&out.stderr));
    let heard: Value = serde_json::from_slice(&out.stdout).expect("the listener prints JSON");
    for topic in ["markers", "target", "status"] {
        let h = &heard[topic];
        let raw = h["raw"].as_u64().unwrap();
        // 5 Hz over the listening window (the sdk's session takes a moment to subscribe).
        assert!((8..=17).contains(&raw), "{topic}: {raw} samples in {secs} s: {h}");
        assert!(h["sdk"].as_u64().unwrap() + 1 >= raw, "the sdk decoded fewer: {h}");
        for k in ["attachment_ok", "seq_ok", "rosbags_ok"] {
            assert_eq!(h[k], true, "{topic}: {k}: {h}");
        }
        let times: Vec<f64> = h["times"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let gaps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        assert!((0.15..0.3).contains(&mean), "{topic}: one every {mean} s, not 0.2");
    }
    let markers = &heard["markers"]["last"];
    for ns in ["robots", "team", "target", "labels", "bodies", "separation"] {
        assert!(markers.get(ns).is_some(), "no {ns} markers: {markers}");
    }
    assert_eq!(markers["bodies"], m.n(), "a body per robot: {markers}");
    let goal = &m.targets[0].target;
    let f = m.formation();
    let target = heard["target"]["last"].as_array().expect("the target's points");
    assert_eq!(target.len(), m.n());
    for (i, p) in target.iter().enumerate() {
        let want = f.target_position(goal, i);
        let d = (0..2).map(|k| (p[k].as_f64().unwrap() - want[k]).abs()).fold(0.0, f64::max);
        assert!(d < 1e-9, "target point {i}: {p} vs {want:?}");
    }
    let status = heard["status"]["last"].as_object().expect("the status");
    assert_eq!(status.len(), m.n() + 1, "a status per robot and the team's: {status:?}");
    let team = &status[&format!("{ns}/team")];
    assert!(team[2]["gamma"].as_str().unwrap().parse::<f64>().is_ok_and(|g| g.is_finite()), "{team}");
    assert_eq!(status[&format!("{ns}/robot0")][1], "live", "{status:?}");
}

#[test]
fn an_independent_python_fleet_reaches_the_hexagon_driven_as_real_robots() {
    let dir = test_dir("ros2-real");
    let domain = 22;
    let (file, m) = shipped(&dir, "turtlebots-lineup", "ros2-real", domain, "");
    let (_router, ep) = router(&dir);
    // Robot 2's odometry goes silent for 2 s: it must leave the team and come back.
    let (mut fleet, log) = fleet(&dir, "fleet", &m, &ep, domain, &["--silence", "2:2:4"]);

    let out = dir.join("run");
    let bag = dir.join("bag");
    let args = run_args(&file, &out, &["--real-robots", "--ros2-router", &ep, "-q", "--rosbag2", &s(&bag)]);
    let (st, said) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(200));
    assert!(st.success(), "mission run --real-robots exited {st}:\n{said}\n{}", fleet.output());
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["converged"], true, "{summary:#}");
    fleet.signal("TERM");
    assert!(fleet.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "{}", fleet.output());

    let lines = fleet_log(&log);
    // The fleet's own final positions, as look-ahead points, are in the target.
    let fin = lines.iter().rfind(|l| l["kind"] == "final").expect("the fleet's final line");
    // No two bodies touched, by the fleet's own integration and by the recorder's measure.
    let gap = fin["min_gap"].as_f64().expect("the fleet measured its gaps");
    assert!(gap > 0.0, "the fleet's robots touched: smallest gap {gap} m");
    assert_eq!(summary["contacts"], 0, "{summary:#}");
    let q = final_points(fin, &m);
    assert!(in_target(&m, &q), "the fleet's own final positions are not in the target: {q:?}");
    // Every command it received had a well-formed attachment, numbered upwards per publisher,
    // and decoded (rosbags) to finite speeds within the TurtleBot's limits.
    let cmds: Vec<&Value> = lines.iter().filter(|l| l["kind"] == "cmd").collect();
    assert!(cmds.len() >= 6 * 50, "only {} commands", cmds.len());
    let mut last = std::collections::BTreeMap::<(u64, String), i64>::new();
    for c in &cmds {
        assert_eq!(c["attachment_ok"], true, "{c}");
        let (v, w) = (c["v"].as_f64().unwrap(), c["w"].as_f64().unwrap());
        assert!(v.abs() <= 0.22 + 1e-9 && w.abs() <= 2.84 + 1e-9, "{c}");
        let key = (c["robot"].as_u64().unwrap(), c["gid"].as_str().unwrap().to_string());
        let seq = c["seq"].as_i64().unwrap();
        if let Some(prev) = last.insert(key.clone(), seq) {
            assert!(seq > prev, "sequence {seq} after {prev} from {key:?}");
        } else {
            assert_eq!(seq, 1, "a publisher's first sample is numbered 1: {c}");
        }
    }
    for i in 0..m.n() as u64 {
        assert!(last.keys().any(|(r, _)| *r == i), "robot {i} received nothing");
    }
    // While robot 2's pose was silent its agent sent it zeros, and its peers took it out of the
    // team; with its pose back it rejoined.
    let when = |k: &str| lines.iter().find(|l| l["kind"] == k && l["robot"] == 2).and_then(|l| l["t"].as_f64());
    let (quiet, back) = (when("silence").expect("robot 2 fell silent"), when("speak").expect("and spoke again"));
    let zeros = cmds.iter().filter(|c| {
        let t = c["t"].as_f64().unwrap();
        c["robot"] == 2 && t > quiet + 0.4 && t < back && c["v"] == 0.0 && c["w"] == 0.0
    });
    assert!(zeros.count() >= 10, "robot 2 was not sent zeros while its pose was stale");
    let memberships = memberships(&events(&out));
    let peer = &memberships[&0];
    let full = peer.iter().position(|m| m.len() == 6).expect("robot 0's agent never saw the whole team");
    let left = full + peer[full..].iter().position(|m| !m.contains(&2)).expect("robot 2 never left robot 0's team");
    assert!(peer[left..].iter().any(|m| m.len() == 6), "robot 2 never rejoined: {peer:?}");
    // The recorder's records are any run's: exported for Foxglove, read by PyPI's `mcap`.
    let rec = exported(&dir, &out, "real.mcap");
    let samples = read_csv(&out.join("metrics.csv")).1.len() as u64;
    assert!(samples > 20, "{samples} samples");
    assert_eq!(rec["counts"]["/robots/poses"].as_u64(), Some(samples), "{}", rec["counts"]);
    // And `--rosbag2` wrote them for `ros2 bag`, on the Unix clock, read whole by `rosbags`.
    assert!(said.contains(&format!("rosbag2: {}", bag.display())), "{said}");
    crate::rosbag2::check_bag(&crate::rosbag2::read_rosbag2(&bag), &out, &m, true);
}

#[test]
fn a_killed_agents_robot_that_keeps_its_last_command_is_stopped_by_the_dead_mans_switch() {
    let dir = test_dir("ros2-deadman");
    let (file, m) = turtlebots(&dir, "ros2-deadman", 23, "keep_last_command = true");
    let out = dir.join("run");
    let base = consecutive_ports(m.n() as u16 + 1);
    let args = run_args(
        &file,
        &out,
        &["--base-port", &base.to_string(), "-q", "--fault", "kill:2@2s", "--fault", "restart:2@6s"],
    );
    let (st, said) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(150));
    assert!(st.success(), "mission run exited {st}:\n{said}");
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["converged"], true, "the team did not re-form after the restart: {summary:#}");
    let faults: Vec<(FaultKind, f64)> = events(&out)
        .into_iter()
        .filter_map(|e| match e.event {
            Event::Fault { action, .. } => Some((action, e.t.expect("a fault's time"))),
            _ => None,
        })
        .collect();
    let at = |k: FaultKind| faults.iter().find(|(a, _)| *a == k).map(|(_, t)| *t).expect("fault applied");
    let (killed, restarted) = (at(FaultKind::Kill), at(FaultKind::Restart));
    // trajectory.csv: t, robot, x, y; robot 2's rows.
    let (_, rows) = read_csv(&out.join("trajectory.csv"));
    let rows: Vec<Vec<f64>> = rows.into_iter().filter(|r| r[1] == 2.0).collect();
    let p2 = |r: &Vec<f64>| Vec3::new(r[2], r[3], 0.0);
    let before: Vec<&Vec<f64>> = rows.iter().filter(|r| r[0] > killed - 0.5 && r[0] <= killed).collect();
    let moved = (p2(before.last().unwrap()) - p2(before[0])).norm();
    assert!(moved > 0.02, "robot 2 was not moving before the kill ({moved} m in 0.5 s): the test would prove nothing");
    // Within 0.5 s of the kill it stands still, and stays so until its agent is back.
    let stopped: Vec<&Vec<f64>> = rows.iter().filter(|r| r[0] >= killed + 0.5 && r[0] < restarted).collect();
    assert!(stopped.len() >= 20, "too few samples between kill and restart");
    let still = stopped.iter().map(|r| (p2(r) - p2(stopped[0])).norm()).fold(0.0, f64::max);
    assert!(still < 1e-9, "robot 2 drove on {still} m after its agent was killed");
    // Its agent back, it moves again.
    let after: Vec<&Vec<f64>> = rows.iter().filter(|r| r[0] > restarted + 1.0).collect();
    assert!((p2(after.last().unwrap()) - p2(stopped[0])).norm() > 0.01, "robot 2 never moved again");
}

#[test]
fn ros2_missions_refuse_lockstep_and_real_robots_need_ros2_robots() {
    let dir = test_dir("ros2-bad");
    let (file, _) = turtlebots(&dir, "ros2-bad", 24, "");
    let out = dir.join("run");
    let (st, said) =
        run_to_end("lockstep", &bin("mission"), &run_args(&file, &out, &["--lockstep"]), &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("robots.kind") && said.contains("lockstep"), "{said}");
    let sim = workspace().join("missions/hexagon-unicycle.toml");
    let (st, said) =
        run_to_end("real", &bin("mission"), &run_args(&sim, &out, &["--real-robots"]), &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("robots.kind"), "{said}");
    let (st, said) = run_to_end(
        "router",
        &bin("mission"),
        &run_args(&file, &out, &["--real-robots", "--ros2-router", "localhost"]),
        &dir,
        Duration::from_secs(30),
    );
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("--ros2-router"), "{said}");
}

/// The type hashes are constants in `mission::ros2::msg`: here `rosbags` and `zenoh-ros2-sdk`
/// compute them from the message definitions, and the checked-in byte fixtures are regenerated
/// and compared (`make_ros2_fixtures.py --check`).
#[test]
fn the_type_hashes_and_fixtures_are_the_independent_packages_own() {
    use mission::ros2::{CmdType, PoseType, TypeHash};
    let out = std::process::Command::new(python())
        .arg(workspace().join("tests/peer/make_ros2_fixtures.py"))
        .arg("--check")
        .output()
        .expect("running make_ros2_fixtures.py");
    let said = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the fixtures or hashes differ:\n{said}");
    let ours = [
        (PoseType::Odometry.name(), PoseType::Odometry.hash(TypeHash::Rihs01)),
        (PoseType::PoseStamped.name(), PoseType::PoseStamped.hash(TypeHash::Rihs01)),
        (CmdType::Twist.name(), CmdType::Twist.hash(TypeHash::Rihs01)),
        (CmdType::TwistStamped.name(), CmdType::TwistStamped.hash(TypeHash::Rihs01)),
    ];
    for (ty, hash) in ours {
        let line = said
            .lines()
            .find(|l| l.starts_with("ok ") && l.contains(&format!(" {ty}:")))
            .unwrap_or_else(|| panic!("no hash line for {ty}:\n{said}"));
        assert!(line.contains(&format!("rosbags {hash}")) && line.contains(&format!("sdk {hash}")), "{line} vs {hash}");
    }
    // The types of a rosbag2 recording (issue 34): rosbags' own hash of each, and its schemas
    // (`msgdefs/`, compared above by --check).
    for ty in mission::ros2::team::ALL {
        let want = format!(" {}: rosbags {}", ty.name, ty.rihs01);
        assert!(said.lines().any(|l| l.starts_with("ok ") && l.contains(&want)), "no {want:?} in:\n{said}");
    }
}

/// Issue 33, item 4: prediction reaches real robots on a slow link. The independent fleet
/// delays its odometry and its commands by 0.2 s each way (`--latency-s`, stamping each pose
/// when it was measured): with `predict = "full"` the agents, which measure the loop from the
/// odometry's stamps, bring the six TurtleBots into the hexagon within twice the time they take
/// without latency; the plain law does not within that time.
#[test]
fn an_independent_fleet_on_a_slow_link_reaches_the_hexagon_with_full_prediction() {
    let dir = test_dir("ros2-latency");
    let (_router, ep) = router(&dir);
    let reached = |name: &str, domain: u32, latency: &str, predict: &str, duration_s: Option<f64>| {
        let (file, _) = shipped(&dir, "turtlebots", name, domain, "");
        let mut text = std::fs::read_to_string(&file).unwrap().replacen(
            "[control]\n",
            &format!("[control]\npredict = \"{predict}\"\n"),
            1,
        );
        if let Some(d) = duration_s {
            text = text.replace("duration_s = 60.0", &format!("duration_s = {d:.1}"));
        }
        std::fs::write(&file, text).unwrap();
        let m = Mission::load(&file).expect("the test's mission is valid");
        assert_eq!(m.prediction.mode.name(), predict);
        let (fleet, _) = fleet(&dir, &format!("{name}-fleet"), &m, &ep, domain, &["--latency-s", latency]);
        let out = dir.join(name);
        let args = run_args(&file, &out, &["--real-robots", "--ros2-router", &ep, "-q"]);
        let (_, said) = run_to_end(name, &bin("mission"), &args, &dir, Duration::from_secs(150));
        fleet.signal("TERM");
        let summary = read_json(&out.join("summary.json"));
        assert_eq!(summary["contacts"], 0, "{name}: {summary:#}\n{said}");
        summary["targets"][0]["time_s"].as_f64()
    };
    let quick =
        reached("ros2-lat-quick", 31, "0", "none", None).expect("the fleet reaches the hexagon without latency");
    let full = reached("ros2-lat-full", 32, "0.2", "full", None);
    assert!(full.is_some_and(|t| t <= 2.0 * quick), "full prediction at 0.2 s each way: {full:?} against {quick} s");
    let plain = reached("ros2-lat-plain", 33, "0.2", "none", Some(2.0 * quick + 2.0));
    assert!(
        plain.is_none(),
        "the plain law reached the hexagon at 0.2 s each way ({plain:?}): the test proves nothing"
    );
}

/// Issue 33, item 3: one robot of six never boots. The independent fleet declares robot 5's
/// command topic but never publishes its odometry (`--no-odom 5`), while all six agents run.
/// The recorder starts without it after `--wait-robots-s`; the agents wait a bounded time for
/// a pose of robot 5 (the safety filter's rule for a robot it cannot place), then steer the
/// five into their places. The run ends reached, judged on the five; the summary names robot 5
/// as never observed and counts it out of the live team; no body touched another.
#[test]
fn a_robot_that_never_publishes_is_left_out_and_the_five_reach_their_places() {
    let dir = test_dir("ros2-five");
    let domain = 34;
    let (file, m) = shipped(&dir, "turtlebots", "ros2-five", domain, "");
    let (_router, ep) = router(&dir);
    let (mut fleet, log) = fleet(&dir, "fleet", &m, &ep, domain, &["--no-odom", "5"]);
    let out = dir.join("run");
    let args = run_args(&file, &out, &["--real-robots", "--ros2-router", &ep, "--wait-robots-s", "5", "-q"]);
    let (st, said) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(120));
    fleet.signal("TERM");
    assert!(fleet.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "{}", fleet.output());
    assert!(st.success(), "mission run --real-robots with a silent robot exited {st}:\n{said}\n{}", fleet.output());
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["converged"], true, "{summary:#}");
    assert_eq!(summary["no_pose"], serde_json::json!([5]), "{summary:#}");
    assert_eq!(summary["final_live"], serde_json::json!([0, 1, 2, 3, 4]), "{summary:#}");
    assert_eq!(summary["contacts"], 0, "{summary:#}");
    // No phantom: trajectory.csv has robot 5's row in every sample, with no position in it (not
    // its `[start]` point), and the other five at observed positions.
    let (_, rows) = read_csv(&out.join("trajectory.csv"));
    assert!(rows.len() >= 6 * 20, "{} rows", rows.len());
    for r in &rows {
        let none = r[2..].iter().all(|x| x.is_nan());
        assert_eq!(none, r[1] == 5.0, "row {r:?}");
    }
    // The Foxglove export (read by PyPI's `mcap`) draws five robots, nowhere a sixth.
    let rec = exported(&dir, &out, "run.mcap");
    let poses = &rec["last"]["/robots/poses"]["poses"];
    assert_eq!(poses.as_array().map(Vec::len), Some(5), "{poses}");
    // By the fleet's own integration: the five are at their places of the full target, robot 5
    // never moved, and no two bodies touched (robot 5's included).
    let lines = fleet_log(&log);
    assert!(!lines.iter().any(|l| l["kind"] == "pose" && l["robot"] == 5), "robot 5 published a pose");
    let fin = lines.iter().rfind(|l| l["kind"] == "final").expect("the fleet's final line");
    assert!(fin["min_gap"].as_f64().expect("the fleet measured its gaps") > 0.0, "{fin}");
    let uni = m.world.unicycle.expect("unicycles");
    let (f, target) = (m.formation(), m.targets[0].target);
    let size = f.rms_radius() * target.scale;
    for (i, p) in fin["poses"].as_array().expect("poses").iter().enumerate() {
        let (x, y, th) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap());
        let q = Vec3::new(x + uni.lookahead_m * th.cos(), y + uni.lookahead_m * th.sin(), 0.0);
        if i == 5 {
            assert!((q - m.start[5]).norm() < 1e-9, "robot 5 moved: {q:?} from {:?}", m.start[5]);
        } else {
            let err = (q - f.target_position(&target, i)).norm();
            assert!(err < 0.1 * size, "robot {i} is {err} m from its place");
        }
    }
}

/// Issue 33, item 2: a `mission run` of a ROS 2 mission with the simulated fleet (processes,
/// Zenoh, CDR, each agent on the Unix clock's tick grid) equals `mission simulate`'s ROS 2 path
/// in memory, to within what the ticks allow. The processes' agents and world each tick on
/// their own clock, so a command can act a tick or two later than in memory: measured, every
/// robot within 0.022 m at every common sample (1.2 ticks' travel at the look-ahead point's
/// speed bound, 0.36 m/s) and the target reached 2 ticks apart (9.65 s against 9.55 s).
/// Asserted with room for a scheduling stall on a loaded machine: 4 ticks' travel (0.072 m)
/// and 4 ticks (0.2 s). (With the safety filter active, as in
/// `turtlebots-lineup`, the filter's discrete choices let the paths part mid-run by up to
/// 0.4 m; the target is reached within a tick of each other there, and not asserted here.)
#[test]
fn a_run_of_the_simulated_fleet_equals_the_in_process_ros2_path_within_the_ticks() {
    let dir = test_dir("ros2-equal");
    let (file, m) = shipped(&dir, "turtlebots", "ros2-equal", 35, "");
    let sim = dir.join("sim");
    let simulate = ["simulate".to_string(), s(&file), "--out".into(), s(&sim)];
    let (st, said) = run_to_end("simulate", &bin("mission"), &simulate, &dir, Duration::from_secs(60));
    assert!(st.success(), "mission simulate exited {st}:\n{said}");
    let out = dir.join("run");
    let base = consecutive_ports(m.n() as u16 + 1);
    let args = run_args(&file, &out, &["--base-port", &base.to_string(), "-q"]);
    let (st, said) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(120));
    assert!(st.success(), "mission run exited {st}:\n{said}");
    let reach = |d: &Path| read_json(&d.join("summary.json"))["targets"][0]["time_s"].as_f64().expect("reached");
    let (in_memory, processes) = (reach(&sim), reach(&out));
    let tick = m.dt();
    let travel = m.max_speed().expect("the TurtleBots' speed bound") * tick;
    assert!(
        (in_memory - processes).abs() <= 4.0 * tick + 1e-9,
        "reached at {processes} s by processes, {in_memory} s in memory"
    );
    // Every sample both wrote (the run ends at its reach; simulate runs its whole duration).
    let rows = |d: &Path| {
        let (_, rows) = read_csv(&d.join("trajectory.csv"));
        rows.into_iter()
            .map(|r| ((r[0] / tick).round() as i64, r[1] as usize, Vec3::new(r[2], r[3], 0.0)))
            .collect::<Vec<_>>()
    };
    let mem: std::collections::HashMap<(i64, usize), Vec3> =
        rows(&sim).into_iter().map(|(k, i, p)| ((k, i), p)).collect();
    let mut compared = 0;
    for (k, i, p) in rows(&out) {
        if let Some(q) = mem.get(&(k, i)) {
            let d = (p - q).norm();
            assert!(d <= 4.0 * travel + 1e-9, "robot {i} at tick {k}: {d} m between processes and memory");
            compared += 1;
        }
    }
    assert!(compared >= m.n() * (processes / tick) as usize * 9 / 10, "only {compared} samples in common");
}

/// Issue 34, item 6: a ROS 2 network that is not there is said in one line that names the
/// endpoint and what to do, with none of Zenoh's words (paths into the crate registry), before
/// any process is started; exit 1, as the network, not the mission, is wrong.
#[test]
fn an_unreachable_ros2_router_is_one_line_that_says_what_to_do() {
    let dir = test_dir("ros2-unreachable");
    let (file, _) = shipped(&dir, "turtlebots-lineup", "ros2-unreachable", 40, "");
    // A port nobody listens on: bound, then let go.
    let port = ports(1)[0];
    for (k, (ep, says)) in [
        (format!("tcp/127.0.0.1:{port}"), format!("no ROS 2 router answers at tcp/127.0.0.1:{port}")),
        ("tcp/nosuchhost.invalid:7447".to_string(), "does not resolve".to_string()),
    ]
    .into_iter()
    .enumerate()
    {
        let out = dir.join(format!("run{k}"));
        let args = run_args(&file, &out, &["--real-robots", "--ros2-router", &ep, "-q"]);
        let (st, said) = run_to_end(&format!("run{k}"), &bin("mission"), &args, &dir, Duration::from_secs(30));
        assert_eq!(st.code(), Some(1), "{said}");
        let lines: Vec<&str> = said.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "one line: {said}");
        assert!(
            lines[0].contains(&says) && lines[0].contains("rmw_zenohd") && lines[0].contains("--ros2-router"),
            "{said}"
        );
        assert!(!said.contains(".cargo") && !said.contains("zenoh-link"), "no crate paths: {said}");
        assert!(!out.join("logs").exists(), "nothing was started: {said}");
    }
}

/// Issue 34, item 6: a mission that does not match the robots on the network is said before
/// anything starts, in one line naming the topic and what to change: a Humble-hashed mission
/// against Jazzy robots, a pose type the robots do not publish (exit 2: the mission is wrong),
/// a namespace or a domain with no robot at all (exit 1: the network has none).
#[test]
fn a_mission_that_does_not_match_the_robots_on_the_network_says_what_to_change() {
    let dir = test_dir("ros2-mismatch");
    let domain = 41;
    let (_router, ep) = router(&dir);
    let (_, m) = shipped(&dir, "turtlebots", "ros2-mismatch", domain, "");
    let (_fleet, _) = fleet(&dir, "fleet", &m, &ep, domain, &[]);
    let d = format!("domain_id = {domain}");
    /// A case: its name, the mission's line replaced and by what, the exit status, what it says.
    type Case<'a> = (&'a str, &'a str, String, Option<i32>, &'a [&'a str]);
    let cases: [Case; 4] = [
        ("humble", &d, format!("{d}\ntype_hash = \"humble\""), Some(2), &["/robot0/odom", "type_hash = \"rihs01\""]),
        (
            "posestamped",
            "pose_type = \"nav_msgs/msg/Odometry\"",
            "pose_type = \"geometry_msgs/msg/PoseStamped\"".into(),
            Some(2),
            &["/robot0/odom is nav_msgs/msg/Odometry", "pose_type"],
        ),
        (
            "namespace",
            "namespace = \"/robot{i}\"",
            "namespace = \"/bot{i}\"".into(),
            Some(1),
            &["no robot", "/bot0/odom", "ROS_DOMAIN_ID=41"],
        ),
        ("domain", &d, "domain_id = 43".into(), Some(1), &["no robot", "ROS_DOMAIN_ID=43"]),
    ];
    for (name, from, to, code, says) in cases {
        let text = std::fs::read_to_string(workspace().join("missions/turtlebots.toml")).unwrap();
        let text =
            text.replace("name = \"turtlebots\"", &format!("name = \"{}\"", team(name))).replace("domain_id = 0", &d);
        assert!(text.contains(from), "{name}: the shipped mission has no {from:?}");
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, text.replace(from, &to)).unwrap();
        let out = dir.join(name);
        let args = run_args(&file, &out, &["--real-robots", "--ros2-router", &ep, "-q"]);
        let (st, said) = run_to_end(name, &bin("mission"), &args, &dir, Duration::from_secs(30));
        assert_eq!(st.code(), code, "{name}: {said}");
        let lines: Vec<&str> = said.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{name}: one line: {said}");
        for s in says {
            assert!(lines[0].contains(s), "{name}: {s:?} not in {said}");
        }
        assert!(!said.contains(".cargo") && !said.contains("zenoh-"), "{name}: no crate paths: {said}");
        assert!(!out.join("logs").exists(), "{name}: nothing was started");
    }
}
