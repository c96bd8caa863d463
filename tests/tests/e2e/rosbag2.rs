//! rosbag2 recordings (`mission export --rosbag2`, `mission simulate --rosbag2`, issue 34),
//! read back by a reader the project did not write: `tests/peer/read_rosbag2.py`, on
//! `rosbags`' `Reader` (PyPI). What it finds must be the records: every topic with its ROS 2
//! type and Jazzy hash, as many messages as metadata.yaml says, every message decoding with
//! rosbags' own Jazzy types and every schema parsing to them, and each robot's pose at every
//! sample equal to `trajectory.csv` (a unicycle's frame at its axle, with its heading).

use std::path::Path;
use std::time::Duration;

use deformo_tests::*;
use mission::ros2::team;
use serde_json::Value;

/// What `read_rosbag2.py` reads in `dir`.
pub fn read_rosbag2(dir: &Path) -> Value {
    let out = std::process::Command::new(peer_python())
        .arg(workspace().join("tests/peer/read_rosbag2.py"))
        .arg(dir)
        .output()
        .unwrap_or_else(|e| panic!("running read_rosbag2.py: {e}"));
    assert!(out.status.success(), "read_rosbag2.py {} failed: {}", dir.display(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("read_rosbag2.py's output: {e}"))
}

fn s(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}

fn mission(dir: &Path, name: &str, args: &[&str]) -> (Option<i32>, String) {
    let args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
    let (st, out) = run_to_end(name, &bin("mission"), &args, dir, Duration::from_secs(300));
    (st.code(), out)
}

/// Checks the bag `bag` read back against the records in `out`, of mission `m`; returns the
/// number of samples. `unix`: the bag is on the Unix clock (a live run), else on simulated time.
pub fn check_bag(bag: &Value, out: &Path, m: &mission::Mission, unix: bool) -> usize {
    let n = m.n();
    let ns = team::team_namespace(&m.name);
    let pose_type = m.robots.as_ref().map_or(team::POSE_STAMPED, |r| *r.pose_type.ros_type());
    let pose_topic = |i: u32| match &m.robots {
        Some(r) => r.pose_topic_of(i),
        None => format!("{ns}/robot{i}/pose"),
    };
    let mut want: Vec<(String, team::RosType)> = (0..n as u32).map(|i| (pose_topic(i), pose_type)).collect();
    for (t, ty) in [
        ("markers", team::MARKER_ARRAY),
        ("target", team::POSE_ARRAY),
        ("status", team::DIAGNOSTIC_ARRAY),
        ("events", team::LOG),
    ] {
        want.push((format!("{ns}/{t}"), ty));
    }
    let topics = bag["topics"].as_array().expect("topics");
    assert_eq!(topics.len(), want.len(), "{topics:?}");
    let mut total = 0;
    for (t, (name, ty)) in topics.iter().zip(&want) {
        assert_eq!(t["name"], name.as_str(), "{t}");
        assert_eq!(t["type"], ty.name, "{t}");
        assert_eq!(t["hash"], ty.rihs01, "{t}");
        // metadata.yaml's count is what the MCAP file holds.
        assert_eq!(bag["counted"][name.as_str()].as_u64().unwrap_or(0), t["count"].as_u64().unwrap(), "{name}");
        total += t["count"].as_u64().unwrap();
        let defs = &bag["msgdef_types"][name.as_str()];
        assert_eq!(defs["same_as_jazzy"], true, "{name}'s schema parses to Jazzy's types: {defs}");
        assert_eq!(defs["format"], "MessageDefinitionFormat.MSG", "{name}");
    }
    assert_eq!(bag["decoded"].as_u64(), Some(total), "every message decodes with rosbags' Jazzy types");

    let (header, traj) = read_csv(&out.join("trajectory.csv"));
    let cols: Vec<&str> = header.split(',').collect();
    let theta = cols.iter().position(|c| *c == "theta");
    let samples = traj.len() / n;
    let lookahead = m.world.unicycle.map(|u| u.lookahead_m);
    let mut origin = None;
    for i in 0..n {
        let poses = bag["poses"][pose_topic(i as u32).as_str()].as_array().expect("the robot's poses");
        // A recorder's robot that has not published yet has no position (NaN), and no message.
        let rows: Vec<&Vec<f64>> = traj.iter().filter(|r| r[1] == i as f64 && r[2].is_finite()).collect();
        assert_eq!(poses.len(), rows.len(), "robot {i}: one pose per sample");
        for (p, row) in poses.iter().zip(&rows) {
            let p = p.as_array().unwrap();
            // Nanoseconds since the epoch are past f64's integers: read as integers.
            let (stamp, log_time) = (p[0].as_i64().unwrap(), p[1].as_i64().unwrap());
            let p: Vec<f64> = p.iter().map(|v| v.as_f64().unwrap()).collect();
            let (x, y, z, yaw) = (p[2], p[3], p[4], p[5]);
            assert_eq!(stamp, log_time, "the header's stamp is the log time");
            let at = (row[0] * 1e9).round() as i64;
            let o = *origin.get_or_insert(stamp - at);
            assert_eq!(stamp - o, at, "robot {i} at t = {}: stamp {stamp}, origin {o}", row[0]);
            let (qx, qy, qz) = match (lookahead, theta) {
                (Some(l), Some(k)) => {
                    let th = row[k];
                    let d = (yaw - th).rem_euclid(std::f64::consts::TAU);
                    assert!(d.min(std::f64::consts::TAU - d) < 1e-9, "robot {i}: yaw {yaw} vs θ {th}");
                    (x + l * th.cos(), y + l * th.sin(), z)
                }
                _ => (x, y, z),
            };
            let want_z = if cols.len() > 4 && theta.is_none() { row[4] } else { 0.0 };
            let d = (qx - row[2]).abs().max((qy - row[3]).abs()).max((qz - want_z).abs());
            assert!(d < 1e-9, "robot {i} at t = {}: ({qx}, {qy}, {qz}) vs {row:?}", row[0]);
        }
    }
    let origin = origin.expect("a pose");
    if unix {
        assert!(origin > 1_700_000_000_000_000_000, "a live run's bag is on the Unix clock: origin {origin} ns");
    } else {
        assert_eq!(origin, 0, "the simulator's bag is on simulated time");
    }
    // The team's topics at 10 Hz: one message per 0.1 s of the run, give or take the ends.
    let duration = traj.last().unwrap()[0] - traj[0][0];
    let markers = bag["counted"][format!("{ns}/markers").as_str()].as_u64().unwrap() as f64;
    assert!((markers - (duration * 10.0 + 1.0)).abs() <= 2.0, "{markers} MarkerArrays over {duration} s");
    assert_eq!(bag["markers"]["robots"]["count"].as_f64(), Some(markers), "{}", bag["markers"]);
    assert_eq!(bag["targets"], serde_json::json!([n]), "the target has n points");
    let events = std::fs::read_to_string(out.join("events.jsonl")).map(|t| t.lines().count()).unwrap_or(0);
    assert_eq!(bag["events"].as_u64(), Some(events as u64), "one Log per line of events.jsonl");
    let (_, metrics) = read_csv(&out.join("metrics.csv"));
    let last = &bag["status_last"][format!("{ns}/team").as_str()];
    let g: f64 = last[2]["gamma"].as_str().expect("gamma").parse().unwrap();
    assert!(metrics.iter().any(|r| r[1] == g), "the status's γ {g} is one of metrics.csv's");
    samples
}

#[test]
fn a_rosbag2_of_simulate_runs_is_read_whole_by_rosbags_with_the_positions_of_trajectory_csv() {
    let dir = test_dir("rosbag2-sim");
    // TurtleBots on their ROS topics with bodies, and holonomic robots in 3D without.
    for (file, bodies) in [("turtlebots-lineup", true), ("fingertips-3d", false)] {
        let out = dir.join(file);
        let bag = dir.join(format!("{file}-bag"));
        let path = workspace().join(format!("missions/{file}.toml"));
        let (code, said) = mission(&dir, file, &["simulate", s(&path), "--out", s(&out), "--rosbag2", s(&bag)]);
        assert_eq!(code, Some(0), "{said}");
        assert!(said.contains(&format!("rosbag2: {}", bag.display())), "{said}");
        let m = mission::Mission::load(&out.join("mission.toml")).unwrap();
        let read = read_rosbag2(&bag);
        let samples = check_bag(&read, &out, &m, false);
        assert!(samples > 100, "{samples}");
        let ns = &read["markers"];
        assert_eq!(ns.get("bodies").is_some(), bodies, "{ns}");
        assert_eq!(ns.get("separation").is_some(), bodies, "{ns}");
        let robots = read["status_last"].as_object().unwrap().len();
        assert_eq!(robots, m.n() + 1, "a status per robot and the team's");

        // `mission export` of the same records writes the same bag, and replaces it.
        let again = dir.join(format!("{file}-again"));
        let (code, said) = mission(&dir, "export", &["export", s(&out), "--rosbag2", s(&again)]);
        assert_eq!(code, Some(0), "{said}");
        let (code, said) = mission(&dir, "export", &["export", s(&out), "--rosbag2", s(&again)]);
        assert_eq!(code, Some(0), "an earlier rosbag2 is replaced: {said}");
        let mcap = |d: &Path, name: &str| std::fs::read(d.join(format!("{name}_0.mcap"))).unwrap();
        assert_eq!(mcap(&bag, &format!("{file}-bag")), mcap(&again, &format!("{file}-again")), "the same messages");
    }
}

#[test]
fn a_rosbag2_export_refuses_what_it_must_not_overwrite_and_needs_a_format() {
    let dir = test_dir("rosbag2-bad");
    let out = dir.join("run");
    let file = workspace().join("missions/hexagon.toml");
    let (code, said) = mission(&dir, "simulate", &["simulate", s(&file), "--out", s(&out)]);
    assert_eq!(code, Some(0), "{said}");
    // A directory that is not a bag, and a plain file, are the user's: never replaced.
    let mine = dir.join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "keep").unwrap();
    for target in [mine.clone(), mine.join("notes.txt")] {
        let (code, said) = mission(&dir, "export", &["export", s(&out), "--rosbag2", s(&target)]);
        assert_eq!(code, Some(2), "{said}");
        assert!(said.contains("is not a rosbag2 directory") && said.contains(s(&target)), "{said}");
        assert!(!said.contains("panicked"), "{said}");
    }
    assert_eq!(std::fs::read_to_string(mine.join("notes.txt")).unwrap(), "keep");
    let (code, said) = mission(&dir, "export", &["export", s(&out)]);
    assert_eq!(code, Some(2), "no format asked: {said}");
    assert!(said.contains("--mcap") && said.contains("--rosbag2"), "{said}");
    // A torn record leaves no bag behind.
    let traj = out.join("trajectory.csv");
    let text = std::fs::read_to_string(&traj).unwrap();
    let cut = text.trim_end().rfind('\n').unwrap() + 1;
    std::fs::write(&traj, &text[..cut]).unwrap();
    let bag = dir.join("torn");
    let (code, said) = mission(&dir, "export", &["export", s(&out), "--rosbag2", s(&bag)]);
    assert_eq!(code, Some(2), "{said}");
    assert!(said.contains(s(&traj)), "{said}");
    assert!(!bag.exists() && !dir.join("torn.tmp").exists(), "a failed export leaves nothing");
}
