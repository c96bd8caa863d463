//! A 50-robot team of real processes on loopback, through `mission run` and its default
//! topology (one `deformo-router`, the world and the agents its clients), at a rate this
//! 2-core machine carries with room to spare. Not timed: it checks that the team converges
//! and that every sensing the world sent came back as a command. The 100-robot team and the
//! rates are `mission bench`'s (BENCHMARKS.md). And a 100-robot team's start-up as the world
//! sees it: a hundred mission fetches at once.

use std::time::Duration;

use deformo_tests::{bin, peer_python, ports, team, test_dir, workspace, write_mission, zenoh_args, Proc};
use mission::{Dim, Gains, Law, MissionBuilder, TargetKeys, Vec3};

fn ring(r: f64, phase: f64, n: usize) -> Vec<Vec3> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64 + phase;
            Vec3::new(r * a.cos(), r * a.sin(), 0.0)
        })
        .collect()
}

/// A 100-robot team's start-up, as the world sees it: a hundred fetches of its 9 KB mission at
/// once, from the independent `eclipse-zenoh` package (`tests/peer/asker.py`), each a `get`
/// with Zenoh's default congestion control for a query (block), which its reply inherits. The
/// world answered them on Zenoh's one thread, where its transmit task also runs: the queue
/// filled after ten replies, the thread waited for itself until Zenoh closed the world's link
/// (5 s), and in `mission bench --sizes 100` half the agents gave up on the mission after 30 s.
/// Every query must be answered, twice over, and the link must stay up.
#[test]
fn a_hundred_mission_fetches_at_once_are_all_answered_and_the_world_keeps_its_link() {
    const N: usize = 100;
    let python = peer_python();
    let dir = test_dir("fetch-burst");
    let team = team("fetch-burst");
    let m = MissionBuilder::new(team.clone(), Dim::D2, Law::Decoupled)
        .shape(&ring(1.0, 0.0, N))
        .start(&ring(1.6, 0.3, N))
        .target(TargetKeys::new(Vec3::new(3.0, 1.0, 0.0), 40.0, 1.2))
        .rate_hz(100.0)
        .duration_s(10.0)
        .build()
        .expect("a valid mission");
    let file = write_mission(&dir, &m);
    let port = ports(1)[0];
    let mut args = vec![file.display().to_string(), "--out".into(), dir.join("out").display().to_string()];
    // No agent comes: the world waits for them, serving its mission meanwhile.
    args.extend(["--wait-agents-s".into(), "120".into()]);
    args.extend(zenoh_args(port, None));
    let mut world = Proc::spawn("world", &bin("sim-world"), &args, dir.join("world.log"));
    let asker = [
        workspace().join("tests/peer/asker.py").display().to_string(),
        "--connect".into(),
        format!("tcp/127.0.0.1:{port}"),
        "--team".into(),
        team,
        "--queries".into(),
        N.to_string(),
        "--rounds".into(),
        "2".into(),
        "--timeout".into(),
        "10".into(),
    ];
    let mut peer = Proc::spawn("asker", &python, &asker, dir.join("asker.log"));
    let st = peer.wait_timeout(Duration::from_secs(90)).unwrap_or_else(|| panic!("the asker hung:\n{}", peer.output()));
    let said = peer.output();
    assert!(st.success(), "the asker failed:\n{said}\n--- world\n{}", world.output());
    let report: serde_json::Value = serde_json::from_str(said.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("the asker's report: {e}\n{said}"));
    assert!(report["bytes"].as_u64().is_some_and(|b| b > 8_000), "the mission is not a large one: {report}");
    let rounds = report["rounds"].as_array().expect("rounds");
    assert_eq!(rounds.len(), 2, "{report}");
    for r in rounds {
        assert_eq!(r["answered"], N, "queries left unanswered: {report}\n--- world\n{}", world.output());
    }
    assert!(world.child.try_wait().expect("polling the world").is_none(), "the world ended:\n{}", world.output());
    let log = world.output();
    assert!(!log.contains("Closing transport"), "the world's link was closed:\n{log}");
}

#[test]
fn a_fifty_robot_team_converges_with_every_command_accounted_for() {
    const N: usize = 50;
    let dir = test_dir("fifty");
    let m = MissionBuilder::new(team("fifty"), Dim::D2, Law::Decoupled)
        .shape(&ring(1.0, 0.0, N))
        .start(&ring(1.6, 0.3, N))
        .target(TargetKeys::new(Vec3::new(3.0, 1.0, 0.0), 40.0, 1.2))
        .gains(Gains { alpha_g: 2.0, ..Gains::default() })
        .rate_hz(5.0)
        .duration_s(60.0)
        .build()
        .expect("a valid mission");
    let file = write_mission(&dir, &m);
    let out = dir.join("run");
    let args: Vec<String> =
        vec!["run".into(), file.display().to_string(), "--out".into(), out.display().to_string(), "-q".into()];
    let mut run = Proc::spawn("mission run", &bin("mission"), &args, dir.join("run.log"));
    let status = run.wait_timeout(Duration::from_secs(150));
    let report = || {
        let logs = out.join("logs");
        let tail = |f: &str| std::fs::read_to_string(logs.join(f)).unwrap_or_default();
        format!("{}\n--- world.log\n{}\n--- router.log\n{}", run.output(), tail("world.log"), tail("router.log"))
    };
    let status = status.unwrap_or_else(|| panic!("mission run did not end within 150 s:\n{}", report()));
    assert!(status.success(), "mission run exited with {status}:\n{}", report());

    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    let s: serde_json::Value = serde_json::from_str(&text).expect("summary.json is JSON");
    assert_eq!(s["n"], N, "{s}");
    assert_eq!(s["converged"], true, "{s}");
    assert_eq!(s["final_live"].as_array().map(Vec::len), Some(N), "not every robot live at the end: {s}");
    let c = &s["messages"]["counters"];
    let sent = c["sent"].as_u64().expect("sensing sent");
    let received = c["received"].as_u64().expect("commands received");
    assert_eq!(c["dropped"], 0, "the world dropped messages: {}", s["messages"]);
    // One command per sensing: only the last tick's, in flight when the world stopped, may
    // be missing.
    assert!(sent >= 10 * N as u64, "too few ticks to tell anything: {c}");
    assert!(received <= sent && received + N as u64 >= sent, "commands lost: {received} of {sent} sensings: {c}");
    // Every agent ran and reported its counters; none dropped anything it received.
    let agents = s["messages"]["agents"].as_object().expect("agents' counters");
    assert_eq!(agents.len(), N, "not every agent reported: {}", s["messages"]);
    for (id, a) in agents {
        assert_eq!(a["dropped"], 0, "agent {id} dropped messages: {a}");
        assert!(a["received"].as_u64().unwrap_or(0) > 0, "agent {id} received nothing: {a}");
    }
    // The startup of the team is measured, and it is the team's, not the wait running out.
    let startup = s["startup_s"].as_f64().expect("startup_s");
    assert!(startup < 30.0, "the world started stepping only when its wait for the team ran out: {startup} s");
}

/// `mission bench --simulate` (issue 35) on tiny rings: every way of running a size — the closed
/// form, the nodes on one thread and on two, and a "baseline" binary (this one again) — as
/// processes of their own, measured; every nodes run of a size wrote the same records; the
/// breakdown's parts are there. Bad input is exit 2, naming it.
#[test]
fn bench_simulate_measures_every_way_and_compares_their_records() {
    let dir = test_dir("bench-simulate");
    let out = dir.join("out");
    let mission = bin("mission");
    let args: Vec<String> = ["bench", "--simulate", "--sizes", "3,8", "--seconds", "0.3", "--rounds", "1"]
        .iter()
        .map(|s| s.to_string())
        .chain(["--threads".into(), "1,2".into(), "--out".into(), out.display().to_string()])
        .chain(["--baseline".into(), mission.display().to_string()])
        .collect();
    let (st, said) = deformo_tests::run_to_end("bench-simulate", &mission, &args, &dir, Duration::from_secs(120));
    assert!(st.success(), "{said}");
    assert!(said.contains("the 3 nodes runs' records (trajectory, metrics, events) are identical"), "{said}");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("bench-simulate.json")).expect("bench-simulate.json")).unwrap();
    let runs = json["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 2 * 4, "two sizes, four ways each: {json}");
    for r in runs {
        assert!(r["wall_median_s"].as_f64().is_some_and(|w| w > 0.0), "{r}");
        // A process of its own: at least the binary's own pages.
        assert!(r["peak_mb"].as_f64().is_some_and(|m| m > 1.0), "{r}");
    }
    assert_eq!(json["records_identical"], serde_json::json!({"3": true, "8": true}));
    let b = &json["breakdown"];
    assert_eq!(b["n"], 8);
    let part = |k: &str| b[k].as_f64().unwrap_or(-1.0);
    assert!(part("agents_s") > 0.0 && part("world_s") > 0.0 && part("law_s") > 0.0, "{b}");
    assert!(part("agents_s") + part("world_s") + part("records_s") <= part("total_s") * 1.0001, "{b}");
    // Each nodes run wrote its records where the table says.
    assert!(out.join("n8-t2-0/trajectory.csv").is_file() && out.join("n8-baseline-0/trajectory.csv").is_file());

    for (bad, names) in [
        (&["--threads", "0"][..], "--threads"),
        (&["--sizes", "2"][..], "--sizes"),
        (&["--baseline", "/no/such/mission"][..], "/no/such/mission"),
        (&["--seconds=-1"][..], "--seconds"),
    ] {
        let args: Vec<String> = ["bench", "--simulate", "--out", &out.display().to_string()]
            .iter()
            .chain(bad)
            .map(|s| s.to_string())
            .collect();
        let (st, said) =
            deformo_tests::run_to_end("bench-simulate-bad", &mission, &args, &dir, Duration::from_secs(30));
        assert_eq!(st.code(), Some(2), "{bad:?}: {said}");
        assert!(said.contains(names), "{bad:?}: {said}");
    }
}
