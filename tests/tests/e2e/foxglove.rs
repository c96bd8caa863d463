//! Live Foxglove (issue 34): `mission run --foxglove` and `mission view --team --foxglove` serve
//! a running team over Foxglove's WebSocket protocol, through Foxglove's own SDK. The client is
//! `tests/peer/foxglove_client.py`, written to the published protocol on PyPI's `websockets`:
//! it subscribes to every channel while the team runs, decodes the messages, and the positions
//! it received equal `trajectory.csv` at the same simulated times.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use deformo_tests::*;
use serde_json::Value;

fn python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(peer_python)
}

/// What the independent client receives from `url` in `secs` seconds.
fn client(url: &str, secs: f64) -> Value {
    let out = std::process::Command::new(python())
        .arg(workspace().join("tests/peer/foxglove_client.py"))
        .args(["--url", url, "--duration-s", &secs.to_string()])
        .output()
        .expect("running foxglove_client.py");
    assert!(out.status.success(), "foxglove_client.py: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("foxglove_client.py prints JSON")
}

/// The channels are the MCAP export's, each with its JSON schema, and the poses received equal
/// the run's `trajectory.csv` at their simulated times.
fn check(got: &Value, out: &Path, n: usize) {
    let ch = &got["channels"];
    for (topic, schema) in [
        ("/robots", "foxglove.SceneUpdate"),
        ("/robots/poses", "foxglove.PosesInFrame"),
        ("/metrics", "deformo.Metrics"),
        ("/events", "foxglove.Log"),
    ] {
        let c = &ch[topic];
        assert_eq!(c["schemaName"], schema, "{topic}: {ch:#}");
        assert_eq!((c["encoding"].as_str(), c["schemaEncoding"].as_str()), (Some("json"), Some("jsonschema")), "{c}");
        assert_eq!(c["schema_ok"], true, "{topic}'s schema is no JSON Schema object");
    }
    assert_eq!(got["bad"], 0, "messages that did not decode: {got}");
    for topic in ["/robots", "/robots/poses", "/metrics"] {
        assert!(got["counts"][topic].as_u64().is_some_and(|k| k >= 5), "few {topic} messages: {}", got["counts"]);
    }
    let (head, rows) = read_csv(&out.join("trajectory.csv"));
    let head: Vec<&str> = head.split(',').map(str::trim).collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no {name} in {head:?}"));
    let (t, robot, x, y) = (col("t"), col("robot"), col("x"), col("y"));
    // A 2D run's trajectory has no z: it is 0.
    let z = head.iter().position(|h| *h == "z");
    let poses = got["poses"].as_array().expect("poses");
    for p in poses {
        let at = p[0].as_f64().unwrap();
        let q = p[1].as_array().unwrap();
        assert_eq!(q.len(), n, "{p}");
        for (i, qi) in q.iter().enumerate() {
            let row = rows
                .iter()
                .find(|r| (r[t] - at).abs() < 1e-6 && r[robot] as usize == i)
                .unwrap_or_else(|| panic!("no trajectory row at t = {at} for robot {i}"));
            let want = [row[x], row[y], z.map_or(0.0, |z| row[z])];
            for (k, w) in want.into_iter().enumerate() {
                let d = (qi[k].as_f64().unwrap() - w).abs();
                assert!(d < 1e-9, "robot {i} at t = {at}: Foxglove says {qi}, trajectory.csv {want:?}");
            }
        }
    }
}

#[test]
fn foxglove_receives_the_scene_live_from_a_running_team() {
    let dir = test_dir("foxglove");
    let m = mission_for("hexagon.toml", &team("fox"), "duration_s = 12.0");
    let file = write_mission(&dir, &m);
    let out = dir.join("run");
    let base = consecutive_ports(m.n() as u16 + 1);
    let addr = format!("127.0.0.1:{}", ports(1)[0]);
    let args = run_args(&file, &out, &["--base-port", &base.to_string(), "-q", "--full-duration", "--foxglove", &addr]);
    let mut run = Proc::spawn("mission run", &bin("mission"), &args, dir.join("run.log"));
    let got = client(&format!("ws://{addr}"), 3.0);
    // A second observer of the same team: `mission view --team … --foxglove`.
    let addr2 = format!("127.0.0.1:{}", ports(1)[0]);
    let view_args: Vec<String> = [
        "view",
        "--team",
        &m.name,
        "-e",
        &format!("tcp/127.0.0.1:{base}"),
        "--no-multicast-scouting",
        "--addr",
        &format!("127.0.0.1:{}", ports(1)[0]),
        "--foxglove",
        &addr2,
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    let view = Proc::spawn("mission view", &bin("mission"), &view_args, dir.join("view.log"));
    let got2 = client(&format!("ws://{addr2}"), 3.0);
    drop(view);
    let st = run.wait_timeout(Duration::from_secs(60)).unwrap_or_else(|| panic!("mission run hung:\n{}", run.output()));
    assert!(st.success(), "mission run exited {st}:\n{}", run.output());
    assert!(run.output().contains(&format!("foxglove: ws://{addr}")), "{}", run.output());
    check(&got, &out, m.n());
    check(&got2, &out, m.n());
    assert!(got["counts"]["/events"].as_u64().is_some_and(|k| k > 0), "no event reached Foxglove: {}", got["counts"]);
}

#[test]
fn a_bad_foxglove_address_is_exit_2_naming_the_option() {
    let dir = test_dir("foxglove-bad");
    let m = mission_for("hexagon.toml", &team("fox-bad"), "duration_s = 5.0");
    let file = write_mission(&dir, &m);
    let args = run_args(&file, &dir.join("run"), &["--foxglove", "nowhere"]);
    let (st, said) = run_to_end("mission run", &bin("mission"), &args, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("--foxglove") && said.contains("HOST:PORT") && !said.contains("panicked"), "{said}");
    // Replaying a directory serves no Foxglove: the option needs --team.
    let view = ["view", ".", "--foxglove", "127.0.0.1:1"].map(String::from);
    let (st, said) = run_to_end("mission view", &bin("mission"), &view, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("--team"), "{said}");
}
