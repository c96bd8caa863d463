//! Issue 13: live retargeting on the process runtime. `mission target` sends a running team a
//! new target; the world picks the tick, announces it, and every robot steers to it from that
//! tick (the target travels in each tick's sensing). Bad input is exit 2 before any network;
//! a team that does not answer is exit 1 within a few seconds.

use std::time::{Duration, Instant};

use deformo_tests::*;

fn target_args(team: &str, port: u16, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = ["target", "--team", team, "--no-multicast-scouting", "-e"].map(String::from).to_vec();
    a.push(format!("tcp/127.0.0.1:{port}"));
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

#[test]
fn an_operator_retargets_a_running_team_and_every_record_says_from_which_tick() {
    let mut t = Team::new("retarget-op", "hexagon.toml", "duration_s = 40.0", 6);
    t.world(&[]);
    for i in 0..6 {
        t.agent(i);
    }
    // Once the team is moving (half a second of records: a row per robot per tick), retarget it.
    let traj = t.out.join("trajectory.csv");
    let moving = wait_until(Duration::from_secs(60), || {
        std::fs::read_to_string(&traj).is_ok_and(|s| s.lines().count() > 6 * 50)
    });
    assert!(moving, "the team never started{}", t.procs.report());
    let asked = Instant::now();
    let args = target_args(
        &t.team,
        t.world_port,
        &["--centroid", "-1.5,3", "--rotation-deg", "-60", "--scale", "1.2", "--hold-s", "0.5"],
    );
    let (st, out) = run_to_end("target", &bin("mission"), &args, &t.dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(0), "mission target failed: {out}{}", t.procs.report());
    assert!(asked.elapsed() < Duration::from_secs(10), "the retarget took {:?}", asked.elapsed());
    // "team …: target 1 active from tick K (t = … s)"
    let tick: u64 = out
        .split("active from tick ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|k| k.parse().ok())
        .unwrap_or_else(|| panic!("no tick in mission target's answer: {out}"));
    assert!(out.contains("target 1 active"), "{out}");

    let s = t.finish(Duration::from_secs(90));
    let targets = s["targets"].as_array().expect("targets");
    assert_eq!(targets.len(), 2, "{s:#}");
    assert_eq!(targets[1]["reached"], true, "the new target was not reached: {s:#}");
    assert!(targets[1]["time_s"].as_f64().unwrap() > tick as f64 / 100.0);

    // The event, by the operator, at the tick it announced.
    let events = std::fs::read_to_string(t.out.join("events.jsonl")).unwrap();
    let retargets: Vec<serde_json::Value> = events
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|e| e["kind"] == "retarget")
        .collect();
    assert_eq!(retargets.len(), 1, "{events}");
    let d = &retargets[0]["detail"];
    assert_eq!((d["target"].as_u64(), d["tick"].as_u64(), d["by"].as_str()), (Some(1), Some(tick), Some("operator")));
    assert!((d["goal"]["centroid"][0].as_f64().unwrap() + 1.5).abs() < 1e-12, "{d}");
    assert!((d["goal"]["theta"].as_f64().unwrap() - (-60f64).to_radians()).abs() < 1e-12, "{d}");

    // metrics.csv: target 0 up to tick K − 1, target 1 from tick K on.
    let (header, rows) = read_csv(&t.out.join("metrics.csv"));
    let col = header.split(',').position(|c| c == "target").expect("a target column");
    let t_col = header.split(',').position(|c| c == "t").expect("a t column");
    let switch = rows.iter().position(|r| r[col] == 1.0).expect("target 1 in the records");
    assert!((rows[switch][t_col] - tick as f64 / 100.0).abs() < 1e-9, "switch at row {switch}: {:?}", rows[switch]);
    assert!(rows[..switch].iter().all(|r| r[col] == 0.0) && rows[switch..].iter().all(|r| r[col] == 1.0));

    // Where the robots ended: the new target's places, c + s·R(θ)·(C_i − c̄) (the hexagon's c̄
    // is the origin), within the tolerance that counted it reached.
    let (_, traj) = read_csv(&t.out.join("trajectory.csv")); // t,robot,x,y
    let last = &traj[traj.len() - 6..];
    let m = mission::Mission::load(&t.file).unwrap();
    let (c, s_d, th) = ([-1.5, 3.0], 1.2, (-60f64).to_radians());
    for (i, p) in m.shape.iter().enumerate() {
        let want = [c[0] + s_d * (th.cos() * p.x - th.sin() * p.y), c[1] + s_d * (th.sin() * p.x + th.cos() * p.y)];
        assert_eq!(last[i][1], i as f64);
        let got = [last[i][2], last[i][3]];
        let err = ((got[0] - want[0]).powi(2) + (got[1] - want[1]).powi(2)).sqrt();
        assert!(err < 0.05, "robot {i} ended at {got:?}, its place in the new target is {want:?}");
    }
}

#[test]
fn a_bad_target_is_exit_2_naming_the_option_and_needs_no_team() {
    let dir = test_dir("retarget-bad");
    let port = ports(1)[0]; // nobody listens: the arguments are refused before any network
    for (extra, names) in [
        (&["--centroid", "1,2", "--scale", "0"][..], "--scale"),
        (&["--centroid", "1,2", "--scale", "1e9"][..], "--scale"),
        (&["--centroid", "1"][..], "--centroid"),
        (&["--centroid", "1,x"][..], "--centroid"),
        (&["--centroid", "1,2", "--axis", "0,0,1"][..], "--axis"),
        (&["--centroid", "1,2,3", "--axis", "0,0,0"][..], "--axis"),
        (&["--centroid", "1,2", "--hold-s", "-1"][..], "--hold-s"),
        (&["--centroid", "1,2", "--rotation-deg", "nan"][..], "--rotation-deg"),
    ] {
        let args = target_args("nobody", port, extra);
        let mission = bin("mission"); // built (once) before the clock starts
        let started = Instant::now();
        let (st, out) = run_to_end("target", &mission, &args, &dir, Duration::from_secs(20));
        assert_eq!(st.code(), Some(2), "{extra:?}: {out}");
        assert!(out.contains(names), "{extra:?}: the error does not name {names}: {out}");
        assert!(!out.contains("panicked"), "{out}");
        assert!(started.elapsed() < Duration::from_secs(5), "{extra:?} took {:?}", started.elapsed());
    }
}

#[test]
fn a_target_for_a_team_that_does_not_answer_is_exit_1_within_seconds() {
    let dir = test_dir("retarget-none");
    let port = ports(1)[0];
    let args = target_args("nobody-here", port, &["--centroid", "1,2", "--timeout-s", "2"]);
    let mission = bin("mission");
    let started = Instant::now();
    let (st, out) = run_to_end("target", &mission, &args, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(1), "{out}");
    assert!(out.contains("nobody-here") && out.contains("does not answer"), "{out}");
    assert!(started.elapsed() < Duration::from_secs(8), "took {:?}", started.elapsed());
}
