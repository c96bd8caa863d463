//! Faults on real processes: agents killed, restarted, hung and continued; duplicate ids; the
//! world killed and resumed; hostile traffic on every key of the team.

use std::path::Path;
use std::time::Duration;

use deformo_tests::*;
use mission::{Mission, Vec3};

/// `mission run` with a fault schedule; returns the run directory and its summary.
fn run_with_faults(name: &str, world: &str, faults: &[&str]) -> (std::path::PathBuf, serde_json::Value, String) {
    let dir = test_dir(name);
    let team = team(name);
    let file = mission_file(&dir, "hexagon.toml", &team, world);
    let out = dir.join("out");
    let mut args =
        vec!["run".into(), file.display().to_string(), "--out".into(), out.display().to_string(), "-q".into()];
    for f in faults {
        args.push("--fault".into());
        args.push(f.to_string());
    }
    let (st, log) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(90));
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(st.code(), Some(0), "the run did not reach its target: {summary:#}\n{log}");
    (out, summary, log)
}

fn faults(s: &serde_json::Value) -> Vec<serde_json::Value> {
    s["faults"].as_array().cloned().unwrap_or_default()
}

/// The last recorded position of every robot.
fn final_positions(out: &Path, n: usize) -> Vec<Vec3> {
    let (_, rows) = read_csv(&out.join("trajectory.csv"));
    let last = &rows[rows.len() - n..];
    last.iter().map(|r| Vec3::new(r[2], r[3], 0.0)).collect()
}

#[test]
fn killing_agents_one_at_a_time_and_two_at_once_leaves_survivors_in_their_places() {
    // N − 2 = 4 of 6 robots die: one, then two at once, then one more.
    let (out, s, log) =
        run_with_faults("kill", "duration_s = 40.0", &["kill:0@1.5s", "kill:2@2.5s", "kill:3@2.5s", "kill:5@3.5s"]);
    assert_eq!(s["final_live"], serde_json::json!([1, 4]), "{s:#}\n{log}");
    let fs = faults(&s);
    assert_eq!(fs.len(), 4, "{s:#}");
    for f in &fs {
        let detect = f["detection_s"].as_f64().unwrap_or_else(|| panic!("not detected: {f}"));
        assert!(detect < 1.5, "detection took {detect} s: {f}");
        let stop = f["watchdog_stop_s"].as_f64().unwrap_or_else(|| panic!("no watchdog stop: {f}"));
        assert!(stop < 1.0, "the watchdog took {stop} s: {f}");
        assert!(f["reformation_s"].as_f64().is_some(), "never re-formed: {f}");
    }
    // Each survivor holds its own place in the full target.
    let m = Mission::load(&out.join("mission.toml")).unwrap();
    let f = m.formation();
    let q = final_positions(&out, 6);
    let size = f.rms_radius() * m.targets[0].target.scale;
    for i in [1usize, 4] {
        let err = (q[i] - f.target_position(&m.targets[0].target, i)).norm();
        assert!(err < 0.03 * size, "robot {i} is {err} m from its place");
    }
    // Two robots are collinear: the affine term had to go, and the agents said so.
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    assert!(events.contains("\"affine-dropped\""), "no affine-dropped event");
    // The killed robots stopped where the watchdog caught them and never moved again.
    let (_, rows) = read_csv(&out.join("trajectory.csv"));
    let robot0: Vec<&Vec<f64>> = rows.iter().filter(|r| r[1] == 0.0).collect();
    let late = &robot0[robot0.len() - 100..];
    assert!(late.windows(2).all(|w| w[0][2] == w[1][2] && w[0][3] == w[1][3]), "a dead robot drifted");
}

#[test]
fn a_killed_agent_restarted_with_its_id_rejoins_and_the_full_team_reforms() {
    let (_, s, log) = run_with_faults("restart", "duration_s = 40.0", &["kill:2@1.5s", "restart:2@3s"]);
    assert_eq!(s["final_live"].as_array().map(Vec::len), Some(6), "{s:#}\n{log}");
    let fs = faults(&s);
    assert!(fs[1]["detection_s"].as_f64().is_some(), "the restarted agent was not taken back: {}", fs[1]);
    assert!(fs[1]["reformation_s"].as_f64().is_some(), "the full team never re-formed: {}", fs[1]);
}

#[test]
fn a_hung_agent_is_treated_as_gone_and_taken_back_when_it_continues() {
    let (out, s, log) = run_with_faults("stop", "duration_s = 40.0", &["stop:4@1.5s", "cont:4@3.5s"]);
    assert_eq!(s["final_live"].as_array().map(Vec::len), Some(6), "{s:#}\n{log}");
    let fs = faults(&s);
    // Its token lives on while it is stopped: only the staleness of its positions can tell.
    let d = fs[0]["detection_s"].as_f64().unwrap_or_else(|| panic!("stop not detected: {}", fs[0]));
    assert!(d < 1.5, "stale detection took {d} s");
    assert!(fs[0]["watchdog_stop_s"].as_f64().is_some(), "the hung robot was not stopped: {}", fs[0]);
    assert!(fs[1]["detection_s"].as_f64().is_some(), "the continued agent was not taken back: {}", fs[1]);
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    assert!(events.contains("\"watchdog-resume\""), "the robot never resumed");
}

#[test]
fn a_second_agent_with_a_taken_id_refuses_and_the_first_runs_on() {
    let mut t = Team::new("dup", "hexagon.toml", "duration_s = 40.0", 6);
    t.world(&[]);
    for i in 0..6 {
        t.agent(i);
    }
    let up = wait_until(Duration::from_secs(20), || t.proc("agent 3").output().contains("agent up"));
    assert!(up, "agent 3 did not start{}", t.procs.report());
    let zid = {
        let out = t.proc("agent 3").output();
        let line = out.lines().find(|l| l.contains("agent up")).unwrap().to_string();
        line.split("zid=").nth(1).unwrap().split_whitespace().next().unwrap().to_string()
    };
    let port = ports(1)[0];
    t.agent_with("duplicate", "3", port);
    // Issue 33: SIGTERM ends an agent still waiting in its claim at once, with a clean exit.
    t.agent_with("patient", "3", ports(1)[0]);
    let waiting = wait_until(Duration::from_secs(20), || t.proc("patient").output().contains("waiting for it to go"));
    assert!(waiting, "the second duplicate never waited: {}", t.proc("patient").output());
    t.proc("patient").signal("TERM");
    let st = t.proc("patient").wait_timeout(Duration::from_secs(3));
    let out = t.proc("patient").output();
    assert_eq!(st.and_then(|s| s.code()), Some(0), "SIGTERM in the claim: {out}");
    assert!(out.contains("stopped while claiming an id"), "{out}");
    let st = t.proc("duplicate").wait_timeout(Duration::from_secs(20));
    let out = t.proc("duplicate").output();
    assert_eq!(st.and_then(|s| s.code()), Some(2), "{out}");
    assert!(out.contains("robot id 3 is already taken") && out.contains(&zid), "{out}\n(holder zid {zid})");
    let s = t.finish(Duration::from_secs(60));
    assert_eq!(s["final_live"].as_array().map(Vec::len), Some(6), "{s}");
    assert!(t.proc("agent 3").output().lines().all(|l| !l.contains("ERROR")), "the first agent was disturbed");
}

#[test]
fn agents_started_at_once_with_id_auto_take_distinct_ids() {
    let mut t = Team::new("auto", "hexagon.toml", "duration_s = 40.0", 6);
    t.world(&[]);
    let ps = t.agent_ports.clone();
    for (k, p) in ps.iter().enumerate() {
        t.agent_with(&format!("auto {k}"), "auto", *p);
    }
    let s = t.finish(Duration::from_secs(60));
    assert_eq!(s["final_live"], serde_json::json!([0, 1, 2, 3, 4, 5]), "{s}");
    let mut ids: Vec<u32> = (0..6)
        .map(|k| {
            let out = t.proc(&format!("auto {k}")).output();
            let line = out.lines().find(|l| l.contains("agent up")).unwrap_or_else(|| panic!("{out}")).to_string();
            line.split(" id=").nth(1).unwrap().split_whitespace().next().unwrap().parse().unwrap()
        })
        .collect();
    ids.sort_unstable();
    assert_eq!(ids, vec![0, 1, 2, 3, 4, 5]);
}

/// Checks that records are whole: every step has every robot in order, times never go back,
/// metrics has one row per step.
fn assert_records_whole(out: &Path, n: usize) {
    let (_, traj) = read_csv(&out.join("trajectory.csv"));
    let (_, met) = read_csv(&out.join("metrics.csv"));
    assert_eq!(traj.len() % n, 0, "a step is incomplete");
    assert_eq!(traj.len() / n, met.len(), "trajectory and metrics disagree on the steps");
    for (k, step) in traj.chunks(n).enumerate() {
        for (i, r) in step.iter().enumerate() {
            assert_eq!(r[1] as usize, i, "step {k}: robot order broken");
            assert_eq!(r[0], step[0][0], "step {k}: mixed times");
        }
        if k > 0 {
            assert!(step[0][0] > traj[(k - 1) * n][0], "step {k}: time went back");
        }
    }
    for l in std::fs::read_to_string(out.join("events.jsonl")).unwrap().lines() {
        serde_json::from_str::<serde_json::Value>(l).unwrap_or_else(|e| panic!("bad event line {l:?}: {e}"));
    }
}

#[test]
fn the_world_killed_and_resumed_loses_no_record_and_the_agents_hold_meanwhile() {
    let (out, s, log) = run_with_faults("world", "duration_s = 40.0", &["kill-world@1.5s", "resume-world@3.5s"]);
    assert_records_whole(&out, 6);
    let outages = s["outages"].as_array().expect("outages");
    assert_eq!(outages.len(), 1, "{s:#}");
    let fs = faults(&s);
    assert!(fs[0]["detection_s"].as_f64().is_some(), "no agent noticed the world go: {}\n{log}", fs[0]);
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    assert!(events.contains("\"hold-no-sensing\""), "agents did not say they hold still");
    // While the world was down no agent sent a command it could compute from fresh sensing:
    // the robots' recorded motion resumes only after the resume (checked by the whole records
    // above and the outage's tick continuity below).
    let k = outages[0]["resumed_at_k"].as_u64().unwrap() as usize;
    let (_, met) = read_csv(&out.join("metrics.csv"));
    assert!(met.len() > k, "no row after the resume");
    assert!((met[k][0] - k as f64 * 0.01).abs() < 1e-9, "the resumed run does not continue at its tick");
}

/// A 6-robot hexagon team started by hand whose world is SIGKILLed once its checkpoint is at
/// tick `k` or later (the agents run on).
fn world_killed_after(name: &str, k: u64) -> Team {
    let mut t = Team::new(name, "hexagon.toml", "duration_s = 40.0", 6);
    t.world(&[]);
    for i in 0..6 {
        t.agent(i);
    }
    let out = t.out.clone();
    let moving = wait_until(Duration::from_secs(30), || {
        std::fs::read_to_string(out.join("checkpoint.json"))
            .ok()
            .and_then(|c| serde_json::from_str::<serde_json::Value>(&c).ok())
            .is_some_and(|c| c["k"].as_u64().unwrap_or(0) >= k)
    });
    assert!(moving, "no checkpoint was written{}", t.procs.report());
    t.proc("world").signal("KILL");
    let _ = t.proc("world").wait_timeout(Duration::from_secs(10));
    t
}

#[test]
fn a_torn_last_line_is_cut_on_resume() {
    let mut t = world_killed_after("torn", 100);
    let out = t.out.clone();
    // What a crash in mid-write leaves behind.
    use std::io::Write;
    for f in ["trajectory.csv", "metrics.csv", "events.jsonl"] {
        let mut file = std::fs::OpenOptions::new().append(true).open(out.join(f)).unwrap();
        file.write_all(b"12.34,5,0.12").unwrap();
    }
    let mut args = vec!["--resume".into(), out.display().to_string()];
    args.extend(zenoh_args(t.world_port, None));
    let log = t.dir.join("world-resumed.log");
    t.procs.0.retain(|p| p.name != "world");
    t.procs.0.push(Proc::spawn("world", &bin("sim-world"), &args, log));
    let s = t.finish(Duration::from_secs(60));
    assert_records_whole(&out, 6);
    assert_eq!(s["outages"].as_array().map(Vec::len), Some(1));
}

/// Issue 11: a records directory is resumed only by its own mission, and only with a checkpoint
/// that fits its records; anything else is refused with exit 2 before a byte is cut, and
/// `--fresh` starts afresh on purpose.
#[test]
fn records_of_another_mission_or_a_checkpoint_that_does_not_fit_are_refused_before_anything_is_cut() {
    let t = world_killed_after("records", 50);
    let out = t.out.clone();
    let files = ["trajectory.csv", "metrics.csv", "events.jsonl", "mission.toml"];
    let snapshot = || files.map(|f| std::fs::read(out.join(f)).unwrap_or_default());
    let before = snapshot();
    let world = |name: &str, args: Vec<String>| {
        let log = t.dir.join(format!("{name}.log"));
        let mut p = Proc::spawn(name, &bin("sim-world"), &args, log);
        let st = p.wait_timeout(Duration::from_secs(20));
        (st.and_then(|s| s.code()), p.output())
    };
    // Another mission given, its records directory holding this run: refused, naming both.
    let other = mission_file(&t.dir, "square-two-targets.toml", &team("records-other"), "duration_s = 5.0");
    let o = out.display().to_string();
    let (code, said) =
        world("other", vec![other.display().to_string(), "--out".into(), o.clone(), "--resume".into(), o.clone()]);
    assert_eq!(code, Some(2), "{said}");
    assert!(said.contains("holds a run of another mission") && said.contains("--fresh"), "{said}");
    assert!(snapshot() == before, "a refused resume changed the records");
    // A checkpoint pointing past the records (another run's, or damaged): refused, nothing cut.
    let ck_path = out.join("checkpoint.json");
    let good_ck = std::fs::read_to_string(&ck_path).unwrap();
    let mut ck: serde_json::Value = serde_json::from_str(&good_ck).unwrap();
    let size = before[0].len() as u64;
    ck["trajectory_bytes"] = (size + 1000).into();
    std::fs::write(&ck_path, ck.to_string()).unwrap();
    let (code, said) = world("unfit", vec!["--resume".into(), o.clone()]);
    assert_eq!(code, Some(2), "{said}");
    assert!(said.contains("does not fit trajectory.csv"), "{said}");
    // One inside a row: refused too.
    ck["trajectory_bytes"] = (size - 3).into();
    std::fs::write(&ck_path, ck.to_string()).unwrap();
    let (code, said) = world("inside-a-row", vec!["--resume".into(), o.clone()]);
    assert_eq!(code, Some(2), "{said}");
    assert!(said.contains("inside a row"), "{said}");
    assert!(snapshot() == before, "a refused checkpoint cut the records");
    // --fresh: the other mission starts afresh there, on purpose.
    let mut args = vec![other.display().to_string(), "--out".into(), o.clone(), "--resume".into(), o, "--fresh".into()];
    args.extend(zenoh_args(ports(1)[0], None));
    let mut fresh = Proc::spawn("fresh", &bin("sim-world"), &args, t.dir.join("fresh.log"));
    let replaced = wait_until(Duration::from_secs(20), || {
        std::fs::read_to_string(out.join("mission.toml")).ok() == std::fs::read_to_string(&other).ok()
    });
    let _ = fresh.child.kill();
    assert!(replaced, "--fresh did not start the other mission afresh: {}", fresh.output());
}

#[test]
fn hostile_traffic_on_every_key_is_dropped_counted_and_harmless() {
    let mut t = Team::new("hostile", "hexagon.toml", "duration_s = 40.0", 6);
    t.world(&[]);
    for i in 0..6 {
        t.agent(i);
    }
    let noise_port = ports(1)[0];
    let team = t.team.clone();
    let world_port = t.world_port;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let noise = std::thread::spawn(move || hostile::publish(&team, noise_port, world_port, &stop2));
    let s = t.finish(Duration::from_secs(60));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let sent = noise.join().expect("the noise thread");
    assert!(sent > 500, "too little noise ({sent} messages)");
    for p in t.procs.0.iter_mut().filter(|p| p.name.starts_with("agent")) {
        assert!(p.child.try_wait().unwrap().is_none(), "{} died: {}", p.name, p.output());
    }
    let reasons = &s["messages"]["dropped_by_reason"];
    for r in ["decode", "version", "team", "id-out-of-range", "not-finite", "implausible", "key-mismatch"] {
        assert!(reasons[r].as_u64().unwrap_or(0) > 0, "the world counted no {r:?} drop: {reasons}");
    }
    let agents = s["messages"]["agents"].as_object().expect("agent counters");
    assert!(agents.values().all(|c| c["dropped"].as_u64().unwrap_or(0) > 0), "an agent counted no drop: {agents:?}");
    assert!(s["final"]["gamma"].as_f64().unwrap() < 1e-3, "the formation was disturbed: {}", s["final"]);
}

/// A session that publishes everything a broken or hostile peer could.
mod hostile {
    use std::sync::atomic::{AtomicBool, Ordering};

    use mission::wire::{self, Body};
    use zenoh::Wait;

    pub fn publish(team: &str, listen: u16, connect: u16, stop: &AtomicBool) -> usize {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"peer\"").unwrap();
        c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{listen}\"]")).unwrap();
        c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{connect}\"]")).unwrap();
        c.insert_json5("scouting/multicast/enabled", "false").unwrap();
        let s = zenoh::open(c).wait().expect("noise session");
        let k = |rest: &str| format!("deformo/{team}/{rest}");
        let mut x: u64 = 0x1234_5678;
        let mut rand = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let good_pose =
            wire::encode(team, &Body::Pose { id: 1, epoch: 1, tick: 1, pos: [0.0; 3], vel: [0.0; 3], ahead: 0 });
        let mut sent = 0;
        while !stop.load(Ordering::Relaxed) && sent < 20_000 {
            let i = (rand() % 6) as u32;
            let mut wrong_version = good_pose.clone();
            wrong_version[0] = 9;
            let garbage: Vec<u8> = (0..(rand() % 64)).map(|_| rand() as u8).collect();
            let msgs: Vec<(String, Vec<u8>)> = vec![
                (k(&format!("cmd/{i}")), garbage.clone()),
                (k(&format!("pose/{i}")), garbage.clone()),
                (k(&format!("sense/{i}")), garbage),
                (k(&format!("cmd/{i}")), good_pose[..good_pose.len() / 2].to_vec()),
                (k(&format!("pose/{i}")), wrong_version.clone()),
                (k(&format!("cmd/{i}")), wrong_version),
                (
                    k(&format!("cmd/{i}")),
                    wire::encode("another-team", &Body::Command { id: i, epoch: 1, tick: 1, vel: [0.0; 3] }),
                ),
                (
                    k(&format!("pose/{i}")),
                    wire::encode(
                        "another-team",
                        &Body::Pose { id: i, epoch: 1, tick: 1, pos: [9.0; 3], vel: [0.0; 3], ahead: 0 },
                    ),
                ),
                (k("cmd/77"), wire::encode(team, &Body::Command { id: 77, epoch: 1, tick: 1, vel: [0.1; 3] })),
                (
                    k("pose/77"),
                    wire::encode(
                        team,
                        &Body::Pose { id: 77, epoch: 1, tick: 1, pos: [0.1; 3], vel: [0.0; 3], ahead: 0 },
                    ),
                ),
                (
                    k(&format!("pose/{i}")),
                    wire::encode(
                        team,
                        &Body::Pose {
                            id: i,
                            epoch: 1,
                            tick: u64::MAX,
                            pos: [f64::NAN, 0.0, 0.0],
                            vel: [0.0; 3],
                            ahead: 0,
                        },
                    ),
                ),
                (
                    k(&format!("sense/{i}")),
                    wire::encode(
                        team,
                        &Body::Sensed {
                            id: i,
                            epoch: 1,
                            tick: u64::MAX,
                            t: 0.0,
                            pos: [f64::INFINITY, 0.0, 0.0],
                            target: 0,
                            goal: wire::WireTarget {
                                centroid: [0.0; 3],
                                theta: 0.0,
                                axis: [0.0, 0.0, 1.0],
                                scale: 1.0,
                                hold_s: 0.0,
                            },
                            lockstep: false,
                            members: Default::default(),
                            held: None,
                            silent: vec![],
                        },
                    ),
                ),
                (
                    k(&format!("cmd/{i}")),
                    wire::encode(team, &Body::Command { id: i, epoch: 1, tick: u64::MAX, vel: [1e12, 0.0, 0.0] }),
                ),
                (
                    k(&format!("cmd/{i}")),
                    wire::encode(
                        team,
                        &Body::Command { id: i, epoch: 1, tick: u64::MAX, vel: [f64::INFINITY, 0.0, 0.0] },
                    ),
                ),
                (
                    k(&format!("cmd/{}", (i + 1) % 6)),
                    wire::encode(team, &Body::Command { id: i, epoch: 1, tick: u64::MAX, vel: [0.5, 0.0, 0.0] }),
                ),
                (k(&format!("event/{i}")), vec![0xff; 7]),
                (k(&format!("stats/{i}")), vec![1, 2, 3]),
                (k("cmd/not-a-number"), vec![0]),
            ];
            for (key, bytes) in msgs {
                let _ = s.put(key, bytes).wait();
                sent += 1;
            }
            std::thread::park_timeout(std::time::Duration::from_millis(2));
        }
        let _ = s.close().wait();
        sent
    }
}
