//! End-to-end tests of the distributed runtime: real `sim-world` and `agent` processes on
//! loopback, each test with its own team name and ports and multicast scouting off.

use std::path::Path;
use std::time::Duration;

use deformo_tests::*;
use mission::Mission;

/// Relative agreement of two numbers: |a − b| ≤ tol · max(1, |b|).
fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

/// `mission run --lockstep` must record exactly the trajectory `mission simulate` computes:
/// the distributed team computes the paper's centralized controller.
fn lockstep_equals_simulate(base: &str, name: &str) {
    lockstep_equals_simulate_in(base, name, "duration_s = 3.0");
}

/// [`lockstep_equals_simulate`] with the `[world]` keys `world`.
fn lockstep_equals_simulate_in(base: &str, name: &str, world: &str) {
    lockstep_equals_simulate_with(base, name, world, &[]);
}

/// [`lockstep_equals_simulate_in`], with more arguments of `mission run` (faults); returns
/// the run's summary.
fn lockstep_equals_simulate_with(base: &str, name: &str, world: &str, run_args: &[&str]) -> serde_json::Value {
    let dir = test_dir(name);
    let team = team(name);
    let file = mission_file(&dir, base, &team, world);
    lockstep_equals_simulate_of(&dir, &file, run_args)
}

/// [`lockstep_equals_simulate_with`] of the mission file `file`, in `dir`.
fn lockstep_equals_simulate_of(dir: &std::path::Path, file: &std::path::Path, run_args: &[&str]) -> serde_json::Value {
    let sim_out = dir.join("sim");
    let (st, out) = run_to_end(
        "simulate",
        &bin("mission"),
        &["simulate".into(), file.display().to_string(), "--out".into(), sim_out.display().to_string()],
        dir,
        Duration::from_secs(60),
    );
    assert!(st.code().is_some(), "simulate crashed: {out}");
    let run_out = dir.join("run");
    let (st, out) = run_to_end(
        "run",
        &bin("mission"),
        &[
            "run".into(),
            file.display().to_string(),
            "--out".into(),
            run_out.display().to_string(),
            "--lockstep".into(),
            "--full-duration".into(),
            "--quiet".into(),
        ]
        .into_iter()
        .chain(run_args.iter().map(|a| a.to_string()))
        .collect::<Vec<String>>(),
        dir,
        Duration::from_secs(120),
    );
    assert!(st.code().is_some(), "mission run crashed: {out}");
    let mut files = vec!["trajectory.csv", "metrics.csv"];
    if sim_out.join("object.csv").exists() {
        files.extend(["object.csv", "object_metrics.csv"]);
    }
    for file in files {
        let (h1, a) = read_csv(&sim_out.join(file));
        let (h2, b) = read_csv(&run_out.join(file));
        assert_eq!(h1, h2, "{file}: headers differ");
        assert_eq!(a.len(), b.len(), "{file}: {} rows simulated, {} recorded by the runtime\n{out}", a.len(), b.len());
        assert!(a.len() > 300, "{file}: too few rows ({})", a.len());
        for (r, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(x.len(), y.len());
            for (c, (u, v)) in x.iter().zip(y).enumerate() {
                assert!(close(*v, *u, 1e-9), "{file} row {r} column {c}: runtime {v} vs simulate {u}");
            }
        }
    }
    read_json(&run_out.join("summary.json"))
}

/// Issue 11: `mission run` had no overall deadline: a lockstep tick that never completes held
/// it for ever. It now gives up after `--stall-timeout-s`, exit 1, saying what the world waited
/// for; the fault it never reached is reported, not dropped. (A hang of the schedule no longer
/// stalls a lockstep team, issue 32: here an agent is stopped behind the world's back, with
/// SIGSTOP from the test, so the world waits for a robot it believes awake.)
#[test]
fn a_run_that_makes_no_progress_ends_with_exit_1_and_reports_the_faults_it_never_reached() {
    let dir = test_dir("stall");
    let team = team("stall");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 30.0");
    let out = dir.join("run");
    let args = run_args(
        &file,
        &out,
        &["--lockstep", "--full-duration", "--quiet", "--stall-timeout-s", "3", "--fault", "kill:3@25s"],
    );
    let mut run = Proc::spawn("mission run", &bin("mission"), &args, dir.join("run.log"));
    let stepping = wait_until(Duration::from_secs(60), || {
        std::fs::read_to_string(out.join("trajectory.csv")).is_ok_and(|t| t.lines().count() > 6 * 20)
    });
    assert!(stepping, "the run never stepped: {}", run.output());
    // Agent 2, a child of mission run, by its command line.
    let children = std::process::Command::new("pgrep")
        .args(["-P", &run.pid().to_string(), "-f", "--", "--id 2( |$)"])
        .output()
        .unwrap();
    let pid: u32 = String::from_utf8_lossy(&children.stdout).trim().parse().expect("agent 2's pid");
    // Killed by pid whatever happens (a stopped process cannot notice its parent is gone).
    struct Thaw(u32);
    impl Drop for Thaw {
        fn drop(&mut self) {
            let _ = std::process::Command::new("kill").args(["-KILL", &self.0.to_string()]).status();
        }
    }
    let _thaw = Thaw(pid);
    assert!(std::process::Command::new("kill").args(["-STOP", &pid.to_string()]).status().unwrap().success());
    let st = run.wait_timeout(Duration::from_secs(60));
    let said = run.output();
    assert_eq!(st.and_then(|s| s.code()), Some(1), "{said}");
    assert!(said.contains("made no progress for 3 s while waiting for the commands of a tick"), "{said}");
    assert!(said.contains("fault kill@25s was not applied"), "{said}");
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["interrupted"], true, "{s}");
    let na = s["faults_not_applied"].as_array().expect("faults_not_applied");
    assert_eq!(na.len(), 1, "{s}");
    assert_eq!(na[0]["action"], "kill");
}

/// Issue 32: a hang, a kill and a world crash in one schedule: lockstep processes still
/// record exactly what the simulator computes, and the hang is detected, stopped by the
/// watchdog and taken back at the same simulated times in both.
#[test]
fn lockstep_with_a_hang_a_kill_and_a_world_crash_still_equals_simulate() {
    let faults = [
        "--fault",
        "stop:4@0.5s",
        "--fault",
        "cont:4@1.5s",
        "--fault",
        "kill:1@2s",
        "--fault",
        "restart:1@2.6s",
        "--fault",
        "kill-world@3.2s",
        "--fault",
        "resume-world@3.7s",
    ];
    // In the mission file, so that the simulator runs the same schedule.
    let dir = test_dir("ls-hang");
    let mut m = mission_for("hexagon.toml", &team("ls-hang"), "duration_s = 8.0");
    m.faults = faults.iter().skip(1).step_by(2).map(|f| mission::FaultSpec::parse(f).unwrap()).collect();
    let file = write_mission(&dir, &m);
    let s = lockstep_equals_simulate_of(&dir, &file, &[]);
    assert!(s["faults_not_applied"].is_null(), "{s}");
    let f = s["faults"].as_array().expect("faults");
    assert_eq!(f.len(), 6, "{s}");
    let stop = &f[0];
    assert_eq!(stop["action"], "stop");
    let d = stop["detection_s"].as_f64().expect("the hang detected");
    assert!((d - 0.25).abs() < 0.011, "detected after {d} s: {stop}");
    let w = stop["watchdog_stop_s"].as_f64().expect("stopped by the watchdog");
    assert!((w - 0.1).abs() < 0.011, "watchdog after {w} s: {stop}");
    assert!(f[1]["detection_s"].as_f64().is_some(), "taken back: {}", f[1]);
}

/// Issue 11: a lockstep run whose world was killed and resumed stood still at the resumed tick
/// for ever (the agents took the resumed world's ticks, which restart at its checkpoint, for
/// old ones). The resumed world is a new epoch: the run finishes, and its trajectory is still
/// exactly the simulator's.
#[test]
fn lockstep_with_a_world_crash_resumes_and_still_equals_simulate() {
    let faults = ["--fault", "kill-world@0.3s", "--fault", "resume-world@0.8s"];
    let s = lockstep_equals_simulate_with("hexagon.toml", "ls-crash", "duration_s = 12.0", &faults);
    let outages = s["outages"].as_array().expect("outages");
    assert_eq!(outages.len(), 1, "the world was not killed and resumed once: {s}");
    assert!(s["faults_not_applied"].is_null(), "{s}");
    assert_eq!(s["faults"].as_array().map(Vec::len), Some(2), "{s}");
}

#[test]
fn lockstep_equals_simulate_hexagon_2d() {
    lockstep_equals_simulate("hexagon.toml", "ls-hex");
}

/// The simulator runs a perturbed mission through the same world and agent nodes as the
/// processes, in lockstep: every physical perturbation gives the same trajectory both ways.
#[test]
fn lockstep_equals_simulate_under_every_physical_perturbation() {
    lockstep_equals_simulate_in(
        "hexagon.toml",
        "ls-perturbed",
        "duration_s = 3.0\nseed = 11\nphysics_hz = 200.0\ngain_spread = 0.2\nspeed_limit = 0.8\n\
         speed_limit_spread = 0.3\nvelocity_noise = 0.01\nsensing_noise = 0.005\ndead_zone = 0.002\n\
         direction_error_deg = 10.0",
    );
}

/// Lockstep cannot emulate a lossy or slow link in wall-clock time (a lost command would stall
/// it): it refuses, it does not ignore.
#[test]
fn lockstep_refuses_emulated_delay_and_dropout_with_exit_2() {
    let dir = test_dir("ls-refuse");
    let file = mission_file(&dir, "hexagon.toml", &team("ls-refuse"), "duration_s = 1.0\ndelay_ms = 20.0");
    let args = [
        "run".into(),
        file.display().to_string(),
        "--out".into(),
        dir.join("run").display().to_string(),
        "--lockstep".into(),
    ];
    let (st, out) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{out}");
    assert!(out.contains("lockstep cannot emulate"), "{out}");
    let (st, out) = run_to_end(
        "world",
        &bin("sim-world"),
        &[file.display().to_string(), "--out".into(), dir.join("w").display().to_string(), "--lockstep".into()],
        &dir,
        Duration::from_secs(30),
    );
    assert_eq!(st.code(), Some(2), "{out}");
}

/// A fault schedule tried in `mission simulate` gives the same membership changes, agent by
/// agent, as the same schedule on real processes in lockstep.
#[test]
fn a_kill_and_restart_schedule_gives_the_same_membership_events_in_simulate_and_run() {
    let dir = test_dir("faults-sim-run");
    let team = team("faults-sim-run");
    // Lockstep runs a tick in a few ms of wall time, so the run lasts long enough (simulated
    // 40 s) for the restart, which takes the agent process about a second to come up.
    let mut m = mission_for("hexagon.toml", &team, "duration_s = 40.0");
    m.faults = ["kill:2@0.5s", "restart:2@1.5s"].iter().map(|f| mission::FaultSpec::parse(f).unwrap()).collect();
    let file = write_mission(&dir, &m);
    let sim_out = dir.join("sim");
    let (st, out) = run_to_end(
        "simulate",
        &bin("mission"),
        &["simulate".into(), file.display().to_string(), "--out".into(), sim_out.display().to_string()],
        &dir,
        Duration::from_secs(120),
    );
    assert!(st.code().is_some(), "simulate crashed: {out}");
    let run_out = dir.join("run");
    let args = [
        "run".into(),
        file.display().to_string(),
        "--out".into(),
        run_out.display().to_string(),
        "--lockstep".into(),
        "--full-duration".into(),
        "--quiet".into(),
    ];
    let (st, out) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(180));
    assert!(st.code().is_some(), "mission run crashed: {out}");
    let (a, b) = (memberships(&events(&sim_out)), memberships(&events(&run_out)));
    let all: Vec<u32> = (0..6).collect();
    assert_eq!(a[&0], vec![all.clone(), vec![0, 1, 3, 4, 5], all.clone()], "simulate: {a:?}");
    assert_eq!(a, b, "membership differs: simulate {a:?}\nrun {b:?}\n{out}");
}

#[test]
fn lockstep_equals_simulate_sheet_with_its_elastic_object() {
    lockstep_equals_simulate("sheet.toml", "ls-sheet");
}

/// Issue 22: differential-drive robots step through one integrator in every runner — the
/// world process in lockstep equals `mission simulate` for the unicycle hexagon.
#[test]
fn lockstep_equals_simulate_with_unicycles() {
    lockstep_equals_simulate_in(
        "hexagon-unicycle.toml",
        "lock-unicycle",
        "duration_s = 3.0\nkinematics = \"unicycle\"\nlookahead_m = 0.1\nmax_linear_mps = 0.22\nmax_angular_rps = 2.84",
    );
}

/// Issue 31: the safety filter is the agents' own, so the world process in lockstep equals
/// `mission simulate` with it on (min_gap in metrics.csv included).
#[test]
fn lockstep_equals_simulate_with_the_safety_filter() {
    lockstep_equals_simulate("hexagon-lineup.toml", "ls-safety");
}

#[test]
fn lockstep_equals_simulate_fingertips_3d() {
    lockstep_equals_simulate("fingertips-3d-similarity.toml", "ls-finger");
}

#[test]
fn free_running_hexagon_converges_under_delay_dropout_and_heterogeneity() {
    let world = "duration_s = 40.0\nseed = 3\ndelay_ms = 20.0\njitter_ms = 10.0\ndropout = 0.1\n\
                 gain_spread = 0.3\nspeed_limit = 4.0\nspeed_limit_spread = 0.5";
    let mut t = Team::new("free-hex", "hexagon.toml", world, 6);
    t.world(&[]);
    for i in 0..6 {
        t.agent(i);
    }
    let s = t.finish(Duration::from_secs(90));
    let m = &s["messages"];
    assert!(m["counters"]["delayed"].as_u64().unwrap_or(0) > 0, "no message was delayed: {m}");
    assert!(m["dropped_by_reason"]["emulated-loss"].as_u64().unwrap_or(0) > 0, "no message was lost: {m}");
    let fe = &s["final"];
    assert!(fe["gamma"].as_f64().unwrap() < 1e-2, "final γ too large: {fe}");
    assert!(s["loop_latency_ms"]["samples"].as_u64().unwrap_or(0) > 100);
}

#[test]
fn free_running_square_reaches_two_targets_in_a_row() {
    let world = "duration_s = 40.0\nseed = 7\ngain_spread = 0.3\nspeed_limit = 1.2\nspeed_limit_spread = 0.4\n\
                 velocity_noise = 0.05";
    let mut t = Team::new("two-targets", "square-two-targets.toml", world, 4);
    t.world(&[]);
    for i in 0..4 {
        t.agent(i);
    }
    let s = t.finish(Duration::from_secs(90));
    let targets = s["targets"].as_array().expect("targets");
    assert_eq!(targets.len(), 2);
    let t0 = targets[0]["time_s"].as_f64().expect("target 0 reached");
    let t1 = targets[1]["time_s"].as_f64().expect("target 1 reached");
    assert!(t1 > t0, "targets reached out of order: {t0} then {t1}");
    let events = std::fs::read_to_string(t.out.join("events.jsonl")).unwrap();
    assert_eq!(events.lines().filter(|l| l.contains("\"target-reached\"")).count(), 2, "{events}");
}

#[test]
fn agents_started_before_the_world_and_in_any_order_wait_for_it() {
    let mut t = Team::new("order", "hexagon.toml", "duration_s = 30.0", 6);
    for i in [5, 2, 0, 4, 1, 3] {
        t.agent(i);
    }
    // Every agent must say, in its log, that it waits for the world.
    let waiting = wait_until(Duration::from_secs(20), || {
        t.procs.0.iter().all(|p| p.output().contains("waiting for the world to serve the mission"))
    });
    assert!(waiting, "agents did not report waiting for the world{}", t.procs.report());
    t.world(&[]);
    let s = t.finish(Duration::from_secs(60));
    assert_eq!(s["final_live"].as_array().map(Vec::len), Some(6), "{s}");
}

#[test]
fn an_agent_id_outside_the_mission_is_refused() {
    let dir = test_dir("bad-id");
    let team = team("bad-id");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 1.0");
    let p = ports(1);
    let mut args = vec!["--id".into(), "9".into(), "--mission".into(), file.display().to_string()];
    args.extend(zenoh_args(p[0], None));
    let (st, out) = run_to_end("agent", &bin("agent"), &args, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{out}");
    assert!(out.contains("agent id 9 is outside the mission"), "{out}");
    assert!(!out.contains("panicked"), "{out}");
}

#[test]
fn an_unreachable_mission_fails_with_the_key_it_asked() {
    let dir = test_dir("no-world");
    let team = team("no-world");
    let p = ports(2);
    let mut args =
        vec!["--id".into(), "0".into(), "--team".into(), team.clone(), "--mission-timeout-s".into(), "2".into()];
    // Connect to a port nobody listens on.
    args.extend(zenoh_args(p[0], Some(p[1])));
    let (st, out) = run_to_end("agent", &bin("agent"), &args, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(1), "{out}");
    assert!(out.contains(&format!("deformo/{team}/mission")), "{out}");
    assert!(out.contains("could not fetch the mission"), "{out}");
}

#[test]
fn durations_on_the_command_line_are_bounded_and_a_bad_one_is_exit_2() {
    let dir = test_dir("bad-durations");
    let team = team("bad-durations");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 1.0");
    let world = |extra: &[&str]| -> Vec<String> {
        let mut a = vec![file.display().to_string(), "--out".into(), dir.join("o").display().to_string()];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let agent = |extra: &[&str]| -> Vec<String> {
        let mut a = vec!["--team".to_string(), team.clone(), "--id".into(), "0".into()];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let cases: Vec<(&str, Vec<String>, &str)> = vec![
        ("sim-world", world(&["--wait-agents-s=-1"]), "--wait-agents-s"),
        ("sim-world", world(&["--wait-agents-s", "inf"]), "--wait-agents-s"),
        ("sim-world", world(&["--checkpoint-every-s", "1e30"]), "--checkpoint-every-s"),
        ("agent", agent(&["--mission-timeout-s=-5"]), "--mission-timeout-s"),
        ("agent", agent(&["--stale-ms", "NaN"]), "--stale-ms"),
        ("agent", agent(&["--stale-ms", "0"]), "--stale-ms"),
    ];
    for (program, args, flag) in cases {
        let (st, out) = run_to_end(program, &bin(program), &args, &dir, Duration::from_secs(30));
        assert_eq!(st.code(), Some(2), "{program} {args:?}: {out}");
        assert!(out.contains(flag) && !out.contains("panicked"), "{program} {args:?}: {out}");
    }
}

#[test]
fn a_malformed_endpoint_is_bad_input() {
    let dir = test_dir("bad-endpoint");
    let team = team("bad-endpoint");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 1.0");
    let args: Vec<String> = vec![
        file.display().to_string(),
        "--out".into(),
        dir.join("o").display().to_string(),
        "--connect".into(),
        "nowhere".into(),
    ];
    let (st, out) = run_to_end("world", &bin("sim-world"), &args, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{out}");
    assert!(out.contains("not a Zenoh endpoint"), "{out}");
}

#[test]
fn killing_mission_run_leaves_no_process_behind() {
    let dir = test_dir("orphans");
    let team = team("orphans");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 60.0");
    let out = dir.join("out");
    let args = vec![
        "run".into(),
        file.display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--full-duration".into(),
    ];
    let run = Proc::spawn("mission run", &bin("mission"), &args, dir.join("run.log"));
    let count = |pattern: &str| {
        let o = std::process::Command::new("pgrep").args(["-f", "--", pattern]).output().expect("pgrep");
        String::from_utf8_lossy(&o.stdout).lines().count()
    };
    let agents = format!("--team {team}");
    // The world is the process started with the mission file and `--status` (mission run's own
    // command line names the file too, but not `--status`).
    let world = format!("{team}\\.toml --out .*--status");
    let started = wait_until(Duration::from_secs(30), || count(&agents) == 6 && count(&world) == 1);
    assert!(started, "the team did not start ({} agents, {} world): {}", count(&agents), count(&world), run.output());
    // SIGKILL: mission run gets no chance to clean up; the children must notice on their own.
    run.signal("KILL");
    let gone = wait_until(Duration::from_secs(15), || count(&agents) == 0 && count(&world) == 0);
    let listing = |pattern: &str| {
        let o = std::process::Command::new("pgrep").args(["-a", "-f", "--", pattern]).output().expect("pgrep");
        String::from_utf8_lossy(&o.stdout).to_string()
    };
    assert!(
        gone,
        "{} agents and {} world outlived mission run:\n{}{}\nlogs in {}",
        count(&agents),
        count(&world),
        listing(&agents),
        listing(&world),
        out.display()
    );
}

#[test]
fn an_experiment_run_through_the_runtime_measures_what_the_simulator_measures() {
    let dir = test_dir("exp-distributed");
    let run = |extra: &[&str], out: &str| {
        let mut args: Vec<String> = vec!["experiment".into(), "bar".into(), "--quick".into(), "--out".into()];
        args.push(dir.join(out).display().to_string());
        args.extend(extra.iter().map(|s| s.to_string()));
        let (st, log) = run_to_end(out, &bin("mission"), &args, &dir, Duration::from_secs(120));
        assert_eq!(st.code(), Some(0), "{log}");
        read_json(&dir.join(out).join("bar").join("results.json"))
    };
    let centralized = run(&[], "centralized");
    let distributed = run(&["--distributed"], "distributed");
    assert_eq!(centralized, distributed, "the runtime's lockstep run measured something else");
    assert!(dir.join("distributed").join("bar-runtime-runs").exists(), "no runtime run was made");
}

#[test]
fn an_agent_still_waiting_for_its_mission_exits_when_its_parent_dies() {
    let dir = test_dir("orphan-waiting");
    let team = team("orphan-waiting");
    let p = ports(2);
    // A parent that only starts the agent (nobody serves the mission) and waits.
    let agent = format!(
        "{} --team {team} --id 0 --listen tcp/127.0.0.1:{} --connect tcp/127.0.0.1:{} --no-multicast-scouting \
         --exit-with-parent --mission-timeout-s 120",
        bin("agent").display(),
        p[0],
        p[1]
    );
    let parent =
        Proc::spawn("parent", Path::new("/bin/sh"), &["-c".into(), format!("{agent} & wait")], dir.join("parent.log"));
    let waiting = wait_until(Duration::from_secs(20), || parent.output().contains("waiting for the world"));
    assert!(waiting, "the agent did not start waiting: {}", parent.output());
    // The agent's own command line starts with its binary (the shell's starts with /bin/sh).
    let pattern = format!("^{} --team {team}", bin("agent").display());
    let count = || {
        let o = std::process::Command::new("pgrep").args(["-f", "--", &pattern]).output().expect("pgrep");
        String::from_utf8_lossy(&o.stdout).lines().count()
    };
    assert_eq!(count(), 1, "the agent is not running");
    parent.signal("KILL");
    assert!(wait_until(Duration::from_secs(10), || count() == 0), "the agent outlived its parent");
}

/// Issue 13: a scripted retarget (`[[retarget]]`) on real processes in lockstep equals the
/// simulator tick for tick: the world and every agent switch at the one tick the world chose.
#[test]
fn lockstep_with_scheduled_retargets_equals_simulate() {
    let s = lockstep_equals_simulate_with("hexagon-retarget.toml", "ls-retarget", "duration_s = 3.0", &[]);
    let targets = s["targets"].as_array().expect("targets");
    assert_eq!(targets.len(), 3, "the first target and two retargets: {s:#}");
}

/// Issue 23: real processes over a slow, lossy radio — 200 ms one-way on every link (the world's
/// sensing and the commands, emulated by the world; the agents' broadcasts, by each agent), 50 ms
/// jitter, half the messages lost. With the agents' prediction (`predict = "full"`) the hexagon
/// reaches its target; the paper's law alone diverges there (the in-process test and
/// EXPERIMENTS.md's stability map).
#[test]
fn mission_run_with_full_prediction_reaches_the_hexagon_at_200_ms_and_half_the_messages_lost() {
    let dir = test_dir("predict-run");
    let team = team("predict-run");
    let mut m = mission_for(
        "hexagon.toml",
        &team,
        "duration_s = 14.0\nseed = 5\ndelay_ms = 200.0\njitter_ms = 50.0\ndropout = 0.5\nwatchdog_ms = 1000.0",
    );
    m.prediction = mission::Prediction { mode: mission::Predict::Full, ..Default::default() };
    let file = write_mission(&dir, &m);
    let out = dir.join("out");
    let (st, said) =
        run_to_end("run", &bin("mission"), &run_args(&file, &out, &["--quiet"]), &dir, Duration::from_secs(120));
    let s = read_json(&out.join("summary.json"));
    assert_eq!(st.code(), Some(0), "{said}\n{s:#}");
    let reached = s["targets"][0]["time_s"].as_f64().unwrap_or_else(|| panic!("not reached: {s:#}"));
    assert_eq!(s["converged"], true, "{s:#}");
    let lost = s["messages"]["dropped_by_reason"]["emulated-loss"].as_u64().unwrap_or(0);
    assert!(lost > 1000, "the world's links lost only {lost} messages: {s:#}");
    // Against the same hexagon without delay or loss (simulated: the undelayed loop is the
    // closed form's).
    let ideal = Mission { world: mission::WorldSpec { duration_s: 14.0, ..Default::default() }, ..m.clone() };
    let ideal_file = dir.join("ideal.toml");
    std::fs::write(&ideal_file, ideal.to_toml()).unwrap();
    let ideal_out = dir.join("ideal");
    let args =
        ["simulate".to_string(), ideal_file.display().to_string(), "--out".into(), ideal_out.display().to_string()];
    let (st, said) = run_to_end("simulate", &bin("mission"), &args, &dir, Duration::from_secs(60));
    assert_eq!(st.code(), Some(0), "{said}");
    let undelayed = read_json(&ideal_out.join("summary.json"))["targets"][0]["time_s"].as_f64().expect("undelayed");
    eprintln!(
        "measured: the hexagon at 200 ± 50 ms one-way, 50 % loss, predict = full, on processes: reached at {reached:.2} s, \
         {:.2}× the undelayed {undelayed:.2} s",
        reached / undelayed
    );
    assert!(reached <= 2.0 * undelayed, "reached at {reached} s, undelayed at {undelayed} s");
}
