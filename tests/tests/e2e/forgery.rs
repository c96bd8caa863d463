//! A hostile peer the project did not write: `tests/peer/forger.py`, on the independent
//! `eclipse-zenoh` Python package, encodes the wire format by hand and sends well-formed
//! forgeries of every message kind and declares forged tokens of every kind while a real team
//! (`mission run`, router topology) runs. The team must still converge, nothing may panic,
//! and `summary.json` must count each forgery by its reason.

use std::collections::BTreeMap;
use std::time::Duration;

use deformo_tests::*;

#[test]
fn forgeries_of_every_kind_leave_the_team_converging_and_are_counted_by_reason() {
    let python = peer_python();
    let dir = test_dir("forgery");
    let team = team("forgery");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 14.0");
    let base = consecutive_ports(7);
    let out = dir.join("run");
    let base_port = base.to_string();
    let args = run_args(
        &file,
        &out,
        &[
            "--full-duration",
            "--quiet",
            "--base-port",
            &base_port,
            // A robot restarted while the forgeries fly: it fetches the mission (the forger
            // answers too) and claims its id (the forger claims every id).
            "--fault",
            "restart:2@3s",
        ],
    );
    let mut run = Proc::spawn("run", &bin("mission"), &args, dir.join("run.log"));
    let peer_args: Vec<String> = [
        workspace().join("tests/peer/forger.py").display().to_string(),
        "--connect".into(),
        format!("tcp/127.0.0.1:{base}"),
        "--team".into(),
        team.clone(),
        "--n".into(),
        "6".into(),
        "--seconds".into(),
        "5".into(),
        "--spare".into(),
        "2".into(),
    ]
    .into();
    let mut peer = Proc::spawn("forger", &python, &peer_args, dir.join("forger.log"));
    let st =
        peer.wait_timeout(Duration::from_secs(90)).unwrap_or_else(|| panic!("the forger hung:\n{}", peer.output()));
    let said = peer.output();
    assert!(st.success(), "the forger failed:\n{said}");
    let sent: BTreeMap<String, u64> = serde_json::from_str(said.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("the forger's counts: {e}\n{said}"));
    for kind in ["cmd-unsensed-tick", "pose-future-tick", "sense-future-tick", "event-flood", "token", "too-large"] {
        assert!(sent.get(kind).is_some_and(|&n| n > 0), "the forger sent no {kind}: {sent:?}");
    }

    let st =
        run.wait_timeout(Duration::from_secs(120)).unwrap_or_else(|| panic!("mission run hung:\n{}", run.output()));
    let log = run.output();
    assert!(!log.contains("panicked"), "something panicked:\n{log}");
    for p in std::fs::read_dir(out.join("logs")).expect("logs").flatten() {
        let text = std::fs::read_to_string(p.path()).unwrap_or_default();
        assert!(!text.contains("panicked"), "{} panicked:\n{text}", p.path().display());
    }
    assert_eq!(st.code(), Some(0), "the team did not converge under forgery:\n{log}");
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["security"], "open", "the records do not say the run was open");
    assert_eq!(s["final_live"].as_array().map(Vec::len), Some(6), "a robot was lost: {}", s["final_live"]);
    let world = s["messages"]["dropped_by_reason"].as_object().expect("world reasons");
    for reason in ["unsensed-tick", "epoch", "key-mismatch", "version", "event-rate", "implausible", "too-large"] {
        assert!(
            world.get(reason).and_then(|v| v.as_u64()).is_some_and(|n| n > 0),
            "world counted no {reason}: {world:?}"
        );
    }
    let mut agents: BTreeMap<String, u64> = BTreeMap::new();
    for reasons in s["messages"]["agents_dropped_by_reason"].as_object().expect("agents' reasons").values() {
        for (r, n) in reasons.as_object().expect("reasons") {
            *agents.entry(r.clone()).or_default() += n.as_u64().unwrap_or(0);
        }
    }
    for reason in ["future-tick", "epoch", "team", "own-id"] {
        assert!(agents.get(reason).is_some_and(|&n| n > 0), "no agent counted {reason}: {agents:?}");
    }
    // The restarted robot came back: through the forged claims and the forged missions.
    let f = &s["faults"][0];
    assert!(f["detection_s"].as_f64().is_some(), "the restarted robot did not come back: {f}");
    let agent2 = std::fs::read_to_string(out.join("logs/agent-2.log")).unwrap_or_default();
    assert!(
        agent2.contains("does not validate: refused") && agent2.contains("another name: refused"),
        "the restarted agent did not refuse the forged missions:\n{agent2}"
    );
}

/// The forger's hand-written encoders (tests/peer/forger.py) byte for byte against the wire
/// they forge, for the messages version 5 changed: a peer that fell a version behind would
/// only be "counted as undecodable", and the forgery test above would prove nothing.
#[test]
fn the_forgers_encoders_speak_this_builds_wire() {
    use mission::wire::{self, Body, WireTarget};
    let python = peer_python();
    let script = "import sys; sys.path.insert(0, sys.argv[1]); import forger as f; \
                  print(f.pose('t', 1, 2, 300, (0.5, -1.0, 0.0), (0.25, 0.0, -0.5), 41).hex()); \
                  print(f.sensed('t', 3, 2, 7, (1.0, 2.0, 0.0), (0, 3), 5).hex()); \
                  print(f.sensed('t', 3, 2, 7).hex())";
    let out = std::process::Command::new(&python)
        .args(["-c", script])
        .arg(workspace().join("tests/peer"))
        .output()
        .expect("running the peer's python");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let got: Vec<String> = String::from_utf8_lossy(&out.stdout).lines().map(str::to_string).collect();
    let hex = |b: Vec<u8>| b.iter().map(|x| format!("{x:02x}")).collect::<String>();
    let goal = WireTarget { centroid: [0.0; 3], theta: 0.0, axis: [0.0, 0.0, 1.0], scale: 1.0, hold_s: 0.0 };
    let sensed = |pos: [f64; 3], members: Vec<u32>, held| Body::Sensed {
        id: 3,
        epoch: 2,
        tick: 7,
        t: 0.0,
        pos,
        target: 0,
        goal,
        lockstep: false,
        members: members.into(),
        held,
        silent: vec![],
    };
    let want = [
        hex(wire::encode(
            "t",
            &Body::Pose { id: 1, epoch: 2, tick: 300, pos: [0.5, -1.0, 0.0], vel: [0.25, 0.0, -0.5], ahead: 41 },
        )),
        hex(wire::encode("t", &sensed([1.0, 2.0, 0.0], vec![0, 3], Some(5)))),
        hex(wire::encode("t", &sensed([0.0; 3], vec![], None))),
    ];
    assert_eq!(got, want);
}
