//! MCAP recordings for Foxglove (`mission simulate --mcap`, `mission export`), read back by a
//! reader the project did not write: `tests/peer/read_mcap.py`, on the `mcap` package from
//! PyPI. What it finds must be the records: one message per sample on the sample channels, the
//! trajectory's positions to 1e-9, every line of `events.jsonl` in the log, the target's ghost
//! where the paper's Q_T = s_d R_d C_b + q_0d puts it.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use deformo_tests::*;
use serde_json::Value;

/// The peer's Python, made once per test process (the tests here would otherwise install into
/// one venv at the same time).
fn python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(peer_python)
}

/// What `read_mcap.py` reads in `file`.
fn read_mcap(file: &Path) -> Value {
    let out = std::process::Command::new(python())
        .arg(workspace().join("tests/peer/read_mcap.py"))
        .arg(file)
        .output()
        .unwrap_or_else(|e| panic!("running read_mcap.py: {e}"));
    assert!(out.status.success(), "read_mcap.py {} failed: {}", file.display(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("read_mcap.py's output: {e}"))
}

/// Runs `mission ARGS…` to its end; returns its exit code and output.
fn mission(dir: &Path, name: &str, args: &[&str]) -> (Option<i32>, String) {
    let args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
    let (st, out) = run_to_end(name, &bin("mission"), &args, dir, Duration::from_secs(300));
    (st.code(), out)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}

/// The non-empty lines of `events.jsonl` as JSON (none when the run wrote no such file).
fn event_lines(out: &Path) -> Vec<Value> {
    std::fs::read_to_string(out.join("events.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("events.jsonl line {l:?}: {e}")))
        .collect()
}

fn xyz(v: &Value) -> [f64; 3] {
    let c = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("no number {k} in {v}"));
    [c("x"), c("y"), c("z")]
}

fn assert_close(a: [f64; 3], b: [f64; 3], tol: f64, what: &str) {
    let d = (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max);
    assert!(d <= tol, "{what}: {a:?} vs {b:?} (off by {d:e})");
}

/// The channels every recording has, in order: (topic, message encoding, schema, schema
/// encoding).
const CHANNELS: [(&str, &str, &str, &str); 4] = [
    ("/robots", "json", "foxglove.SceneUpdate", "jsonschema"),
    ("/robots/poses", "json", "foxglove.PosesInFrame", "jsonschema"),
    ("/metrics", "json", "deformo.Metrics", "jsonschema"),
    ("/events", "json", "foxglove.Log", "jsonschema"),
];

/// What every recording of the records in `out` must hold: the channels, one message per
/// sample, the events, the positions of the first and last sample, the metrics.
fn check_against_records(rec: &Value, out: &Path, n: usize) -> usize {
    let channels: Vec<(String, String, String, String)> = rec["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .map(|c| {
            let f = |k: &str| c[k].as_str().unwrap_or_default().to_string();
            assert_eq!(c["schema_title"], c["schema_name"], "the schema's own title names it");
            (f("topic"), f("message_encoding"), f("schema_name"), f("schema_encoding"))
        })
        .collect();
    let want: Vec<(String, String, String, String)> =
        CHANNELS.iter().map(|(a, b, c, d)| (a.to_string(), b.to_string(), c.to_string(), d.to_string())).collect();
    assert_eq!(channels, want);

    let (header, traj) = read_csv(&out.join("trajectory.csv"));
    let dims = header.split(',').count() - 2;
    assert_eq!(traj.len() % n, 0, "trajectory.csv holds whole samples");
    let samples = traj.len() / n;
    assert!(samples > 100, "a run of many samples: {samples}");
    let events = event_lines(out).len();
    for (topic, count) in [("/robots", samples), ("/robots/poses", samples), ("/metrics", samples), ("/events", events)]
    {
        assert_eq!(rec["counts"][topic].as_u64(), Some(count as u64), "{topic} read in file order: {}", rec["counts"]);
        assert_eq!(
            rec["indexed"].get(topic).and_then(Value::as_u64).unwrap_or(0),
            count as u64,
            "{topic} by the index"
        );
    }
    assert_eq!(rec["time_ok"], true, "log time = publish time, in order");

    let pos = |row: &[f64]| [row[2], row[3], if dims == 3 { row[4] } else { 0.0 }];
    for (end, rows) in [("first", &traj[..n]), ("last", &traj[traj.len() - n..])] {
        let msg = &rec[end]["/robots/poses"];
        let poses = msg["poses"].as_array().expect("poses");
        assert_eq!(poses.len(), n);
        for (i, (p, row)) in poses.iter().zip(rows).enumerate() {
            assert_eq!(row[1], i as f64);
            assert_close(xyz(&p["position"]), pos(row), 1e-9, &format!("{end} sample, robot {i}"));
        }
        let t = rows[0][0];
        let ns =
            msg["timestamp"]["sec"].as_u64().unwrap() as f64 * 1e9 + msg["timestamp"]["nsec"].as_u64().unwrap() as f64;
        assert!((ns - t * 1e9).abs() < 1.0, "{end} sample at {ns} ns, t = {t} s");
    }

    let (mheader, metrics) = read_csv(&out.join("metrics.csv"));
    assert!(
        mheader == "t,gamma,e0,e_theta,e_s,target" || mheader == "t,gamma,e0,e_theta,e_s,target,min_gap",
        "{mheader}"
    );
    for (end, row) in [("first", &metrics[0]), ("last", &metrics[metrics.len() - 1])] {
        let m = &rec[end]["/metrics"];
        for (k, key) in ["t", "gamma", "e0", "etheta", "es", "target"].iter().enumerate() {
            assert_eq!(m[key].as_f64(), Some(row[k]), "{end} /metrics.{key}");
        }
    }
    samples
}

#[test]
fn simulate_and_export_write_one_recording_of_the_records_that_an_independent_reader_reads_back() {
    let dir = test_dir("mcap");
    let out = dir.join("run");
    let file = workspace().join("missions/hexagon.toml");
    let (run_mcap, again_mcap) = (out.join("run.mcap"), out.join("again.mcap"));
    let (code, said) = mission(&dir, "simulate", &["simulate", s(&file), "--out", s(&out), "--mcap", s(&run_mcap)]);
    assert_eq!(code, Some(0), "mission simulate --mcap: {said}");
    assert!(said.contains("recording: "), "it says where the recording is: {said}");
    let (code, said) = mission(&dir, "export", &["export", s(&out), "--mcap", s(&again_mcap)]);
    assert_eq!(code, Some(0), "mission export: {said}");

    let m = mission::Mission::load(&file).unwrap();
    let n = m.n();
    let rec = read_mcap(&run_mcap);
    check_against_records(&rec, &out, n);
    assert_eq!(rec["counts"]["/events"], 0, "the ideal simulator writes no events");
    let again = read_mcap(&again_mcap);
    assert_eq!(rec["digest"], again["digest"], "simulate --mcap and export carry the same messages");
    assert_eq!(rec["counts"], again["counts"]);

    // The scene of the last sample: N robot spheres (all live: coloured, opaque) and N ghost
    // spheres at the target, Q_T = s_d R_d (C − c_0) + q_0d — computed here from the mission's
    // numbers, not by the library the exporter uses.
    let (_, traj) = read_csv(&out.join("trajectory.csv"));
    let last_q: Vec<[f64; 3]> = traj[traj.len() - n..].iter().map(|r| [r[2], r[3], 0.0]).collect();
    let scene = &rec["last"]["/robots"];
    let entities = scene["entities"].as_array().expect("entities");
    assert_eq!(entities.len(), 1, "one entity per sample");
    let e = &entities[0];
    assert_eq!(e["frame_id"], "world");
    let spheres = e["spheres"].as_array().expect("spheres");
    assert_eq!(spheres.len(), 2 * n, "a sphere per robot and one per robot's place in the target");
    let t = &m.targets[0].target;
    for i in 0..n {
        let robot = &spheres[i];
        assert_close(xyz(&robot["pose"]["position"]), last_q[i], 1e-9, &format!("robot {i}'s sphere"));
        assert_eq!(robot["color"]["a"], 1.0, "robot {i} is drawn opaque");
        let (r, g, b) = (&robot["color"]["r"], &robot["color"]["g"], &robot["color"]["b"]);
        assert!(!(r == g && g == b), "live robot {i} is coloured, not grey: {}", robot["color"]);
        let want = place(&m, t, i);
        let ghost = &spheres[n + i];
        assert_close(xyz(&ghost["pose"]["position"]), want, 1e-9, &format!("robot {i}'s ghost"));
        assert!(ghost["color"]["a"].as_f64().unwrap() < 1.0, "the ghost is translucent");
        // The team converged (summary.json says so): it stands on its ghost.
        assert_close(last_q[i], want, 0.05, &format!("robot {i} at the end against its place in the target"));
    }
    let texts: Vec<&str> = e["texts"].as_array().expect("texts").iter().map(|x| x["text"].as_str().unwrap()).collect();
    assert_eq!(texts, (0..n).map(|i| i.to_string()).collect::<Vec<_>>(), "each robot labelled with its id");
    let polygon = &e["lines"][0];
    assert_eq!(polygon["type"], 1, "the team's polygon is closed (LINE_LOOP)");
    let corners: Vec<[f64; 3]> = polygon["points"].as_array().expect("points").iter().map(xyz).collect();
    assert_eq!(corners, last_q, "the polygon goes through the robots in id order");
    assert_eq!(rec["last"]["/metrics"]["live"], n as u64);
}

#[test]
fn every_event_line_is_in_the_log_and_a_killed_robot_is_not_live_while_it_is_down() {
    let dir = test_dir("mcap-events");
    let mut m = mission_for("hexagon.toml", &team("mcap-events"), "duration_s = 12.0");
    for f in ["kill:2@3s", "restart:2@6s"] {
        m.faults.push(mission::FaultSpec::parse(f).unwrap());
    }
    let file = write_mission(&dir, &m);
    let out = dir.join("run");
    let mcap = out.join("run.mcap");
    let (code, said) =
        mission(&dir, "simulate", &["simulate", s(&file), "--out", s(&out), "--free-running", "--mcap", s(&mcap)]);
    assert!(matches!(code, Some(0 | 1)), "mission simulate --mcap: {said}");
    let rec = read_mcap(&mcap);
    let samples = check_against_records(&rec, &out, m.n());

    let events = event_lines(&out);
    let warning = |e: &Value| matches!(e["kind"].as_str(), Some("watchdog-stop" | "fault"));
    let warnings = events.iter().filter(|e| warning(e)).count();
    assert!(warnings >= 3, "the kill, the restart and a watchdog stop: {warnings}");
    assert_eq!(rec["log_levels"]["3"].as_u64(), Some(warnings as u64), "watchdog stops and faults are warnings");
    assert_eq!(rec["log_levels"]["2"].as_u64(), Some((events.len() - warnings) as u64), "the rest is information");

    // The samples the world counted 5 live robots in, from its live-set lines: exactly the
    // /metrics messages with live = 5.
    let (_, metrics) = read_csv(&out.join("metrics.csv"));
    let sets: Vec<(f64, usize)> = events
        .iter()
        .filter(|e| e["kind"] == "live-set")
        .map(|e| (e["t"].as_f64().unwrap(), e["detail"]["live"].as_array().unwrap().len()))
        .collect();
    let live_at = |t: f64| sets.iter().rev().find(|(from, _)| *from <= t).map_or(m.n(), |(_, k)| *k);
    let five = metrics.iter().filter(|row| live_at(row[0]) == 5).count();
    assert!(five > 0 && five < samples, "robot 2 was down for part of the run: {five} of {samples}");
    assert_eq!(rec["live_counts"]["5"].as_u64(), Some(five as u64), "{}", rec["live_counts"]);
}

/// Robots with bodies (issue 31), the filter off so that they collide: every /metrics message
/// carries its sample's `min_gap` of metrics.csv, every /robots message names the pairs in
/// contact at its sample (as the world's `contact`/`parted` lines say) and draws each body,
/// a disc of the mission's radius around the robot, red while it touches another.
#[test]
fn a_recording_of_robots_with_bodies_carries_the_gap_and_the_contacts() {
    let dir = test_dir("mcap-bodies");
    let text = std::fs::read_to_string(workspace().join("missions/hexagon-lineup.toml")).unwrap();
    let file = dir.join("lineup-off.toml");
    std::fs::write(&file, text.replace("radius_m = 0.2\n", "radius_m = 0.2\nenabled = false\n")).unwrap();
    let out = dir.join("run");
    let mcap = out.join("run.mcap");
    let (code, said) =
        mission(&dir, "simulate", &["simulate", s(&file), "--out", s(&out), "--free-running", "--mcap", s(&mcap)]);
    assert_eq!(code, Some(1), "a run with contact fails: {said}");
    let rec = read_mcap(&mcap);
    let n = 6;
    let samples = check_against_records(&rec, &out, n);
    let (_, metrics) = read_csv(&out.join("metrics.csv"));
    let gaps: Vec<Option<f64>> = rec["min_gaps"].as_array().unwrap().iter().map(Value::as_f64).collect();
    assert_eq!(gaps, metrics.iter().map(|r| Some(r[6])).collect::<Vec<_>>(), "every sample's min_gap");
    assert!(gaps.iter().any(|g| g.unwrap() < 0.0), "the bodies overlapped");

    let events = event_lines(&out);
    let contacts: Vec<&str> = rec["contacts"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    assert_eq!(contacts.len(), samples);
    let mut touching: Vec<String> = Vec::new();
    let mut seen = 0;
    for (k, row) in metrics.iter().enumerate() {
        for e in events.iter().filter(|e| e["t"].as_f64() == Some(row[0])) {
            let pair = format!("{}-{}", e["detail"]["a"], e["detail"]["b"]);
            match e["kind"].as_str() {
                Some("contact") => touching.push(pair),
                Some("parted") => touching.retain(|p| *p != pair),
                _ => {}
            }
        }
        touching.sort();
        assert_eq!(contacts[k], touching.join(" "), "sample {k} (t = {})", row[0]);
        seen += usize::from(!touching.is_empty());
    }
    assert!(seen > 0, "some sample has a pair in contact");
    let e = &rec["last"]["/robots"]["entities"][0];
    let discs = e["cylinders"].as_array().expect("cylinders");
    assert_eq!(discs.len(), n, "a disc per body");
    let (_, traj) = read_csv(&out.join("trajectory.csv"));
    for (i, d) in discs.iter().enumerate() {
        assert_eq!(d["size"]["x"], 0.4, "a body's diameter");
        let row = &traj[traj.len() - n + i];
        assert_close(xyz(&d["pose"]["position"]), [row[2], row[3], 0.0], 1e-9, &format!("body {i}"));
    }
}

#[test]
fn export_of_a_directory_without_records_or_with_a_torn_one_is_bad_input_naming_the_file() {
    let dir = test_dir("mcap-bad");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let target = dir.join("x.mcap");
    let (code, said) = mission(&dir, "export-empty", &["export", s(&empty), "--mcap", s(&target)]);
    assert_eq!(code, Some(2), "{said}");
    assert!(said.contains(&format!("{}", empty.join("mission.toml").display())), "names the missing file: {said}");
    assert!(!said.contains("panicked"), "{said}");
    assert!(!target.exists(), "no recording of nothing");

    let (code, said) = mission(&dir, "export-none", &["export", s(&dir.join("nowhere")), "--mcap", s(&target)]);
    assert_eq!(code, Some(2), "{said}");
    assert!(said.contains("nowhere"), "names the directory: {said}");

    // A recording's name that is a directory is refused, the directory left as it was.
    std::fs::write(empty.join("keep.txt"), "keep").unwrap();
    let (code, said) = mission(&dir, "export-dir", &["export", s(&empty), "--mcap", s(&empty)]);
    assert_eq!(code, Some(2), "{said}");
    assert!(said.contains("is a directory") && said.contains(s(&empty)), "{said}");
    assert_eq!(std::fs::read_to_string(empty.join("keep.txt")).unwrap(), "keep");

    // Records whose trajectory lost its last row (a run cut short mid-sample).
    let out = dir.join("run");
    let file = workspace().join("missions/hexagon.toml");
    let (code, said) = mission(&dir, "simulate", &["simulate", s(&file), "--out", s(&out)]);
    assert_eq!(code, Some(0), "{said}");
    let traj = out.join("trajectory.csv");
    let text = std::fs::read_to_string(&traj).unwrap();
    let cut = text.trim_end().rfind('\n').unwrap() + 1;
    std::fs::write(&traj, &text[..cut]).unwrap();
    let (code, said) = mission(&dir, "export-torn", &["export", s(&out), "--mcap", s(&target)]);
    assert_eq!(code, Some(2), "{said}");
    assert!(said.contains(&format!("{}", traj.display())) && said.contains("robot 5 is missing"), "{said}");
    assert!(!target.exists() && !dir.join("x.mcap.tmp").exists(), "a failed export leaves no file");
}

/// Robot i's place in `t`: s_d R_d (C_i − c_0) + q_0d, for a 2D mission, by hand.
fn place(m: &mission::Mission, t: &mission::Target, i: usize) -> [f64; 3] {
    let n = m.n() as f64;
    let c0 = m.shape.iter().fold([0.0; 2], |a, p| [a[0] + p.x / n, a[1] + p.y / n]);
    let (sin, cos) = t.theta.sin_cos();
    let (dx, dy) = (m.shape[i].x - c0[0], m.shape[i].y - c0[1]);
    [t.centroid.x + t.scale * (cos * dx - sin * dy), t.centroid.y + t.scale * (sin * dx + cos * dy), 0.0]
}

#[test]
fn after_a_retarget_the_ghost_is_the_new_goal_with_or_without_events_to_say_so() {
    let dir = test_dir("mcap-retarget");
    let mut m = mission_for("hexagon.toml", &team("mcap-retarget"), "duration_s = 12.0");
    let goal = mission::Target::new(mission::Vec3::new(-1.0, 0.5, 0.0), (-45f64).to_radians(), mission::Vec3::z(), 0.8);
    m.retargets.push(mission::spec::Retarget { at_s: 6.0, spec: mission::TargetSpec { target: goal, hold_s: 0.0 } });
    let file = write_mission(&dir, &m);
    // The closed form (no events.jsonl: the ghost comes from the schedule) and the nodes
    // free-running (a `retarget` event names it).
    for (name, extra) in [("ideal", None), ("nodes", Some("--free-running"))] {
        let out = dir.join(name);
        let mcap = out.join("run.mcap");
        let mut args = vec!["simulate", s(&file), "--out", s(&out), "--mcap", s(&mcap)];
        args.extend(extra);
        let (code, said) = mission(&dir, name, &args);
        assert!(matches!(code, Some(0 | 1)), "{name}: mission simulate --mcap: {said}");
        let retargets = event_lines(&out).iter().filter(|e| e["kind"] == "retarget").count();
        assert_eq!(retargets, if extra.is_some() { 1 } else { 0 }, "{name}: retarget events");
        let rec = read_mcap(&mcap);
        check_against_records(&rec, &out, m.n());
        assert_eq!(rec["first"]["/metrics"]["target"], 0, "{name}");
        assert_eq!(rec["last"]["/metrics"]["target"], 1, "{name}: the retarget appended target 1");
        for (end, t) in [("first", &m.targets[0].target), ("last", &goal)] {
            let e = &rec[end]["/robots"]["entities"][0];
            assert_eq!(e["metadata"][0]["value"], if end == "first" { "0" } else { "1" }, "{name} {end}");
            let spheres = e["spheres"].as_array().expect("spheres");
            for i in 0..m.n() {
                let ghost = xyz(&spheres[m.n() + i]["pose"]["position"]);
                assert_close(ghost, place(&m, t, i), 1e-9, &format!("{name}: {end} sample, robot {i}'s ghost"));
            }
        }
    }
}
