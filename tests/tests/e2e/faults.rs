//! Issue 21: one fault engine, one meaning of a fault's time. A random schedule run on real
//! processes in lockstep is applied whole, each fault at its simulated time, and gives the
//! same membership events, agent by agent, as the same schedule in `mission simulate`.

use std::time::Duration;

use deformo_tests::*;
use mission::event::{Event, EventRecord};
use mission::FaultAction;
use sim_world::faults::{draw_schedule, Draw};

/// Each fault's (kind, robot, at_s, t applied), in the order recorded.
fn faults(evs: &[EventRecord]) -> Vec<(String, Option<u32>, f64, Option<f64>)> {
    evs.iter()
        .filter_map(|e| match e.event {
            Event::Fault { action, at_s } => Some((action.name().to_string(), e.id, at_s, e.t)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_random_8_robot_schedule_is_applied_whole_in_lockstep_with_the_membership_of_simulate() {
    let dir = test_dir("faults-random");
    let team = team("faults-random");
    let mut m = mission_for("bar8.toml", &team, "duration_s = 12.0");
    assert_eq!(m.n(), 8);
    // The first seed whose 12–16 faults hold every kind: kills, restarts, hangs, a world crash.
    let draw = Draw { faults: (12, 16), deadline_s: 4.0, world: true };
    let schedule = (0..)
        .map(|seed| draw_schedule(8, m.dt(), draw, seed))
        .find(|f| {
            let has = |p: fn(&FaultAction) -> bool| f.iter().any(|x| p(&x.action));
            f.len() >= 12
                && has(|a| matches!(a, FaultAction::KillWorld))
                && has(|a| matches!(a, FaultAction::Stop(_)))
                && has(|a| matches!(a, FaultAction::Kill(_)))
        })
        .unwrap();
    m.faults = schedule.clone();
    let file = write_mission(&dir, &m);
    let sim_out = dir.join("sim");
    let (st, said) = run_to_end(
        "simulate",
        &bin("mission"),
        &["simulate".into(), file.display().to_string(), "--out".into(), sim_out.display().to_string()],
        &dir,
        Duration::from_secs(120),
    );
    assert!(st.code().is_some(), "simulate crashed: {said}");
    let run_out = dir.join("run");
    let args = run_args(&file, &run_out, &["--lockstep", "--full-duration", "--quiet"]);
    let (st, said) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(240));
    assert!(st.code().is_some(), "mission run crashed: {said}");
    let s = read_json(&run_out.join("summary.json"));
    assert!(s["faults_not_applied"].is_null(), "faults not applied: {s:#}\n{said}");
    assert_eq!(s["faults"].as_array().map(Vec::len), Some(schedule.len()), "{s:#}");
    let (a, b) = (events(&sim_out), events(&run_out));
    // Every fault at its simulated time in both, recorded once.
    assert_eq!(faults(&a), faults(&b), "the faults' times differ\n{said}");
    assert_eq!(faults(&a).len(), schedule.len());
    let (ma, mb) = (memberships(&a), memberships(&b));
    assert_eq!(ma, mb, "membership differs: simulate {ma:?}\nrun {mb:?}\n{said}");
}

/// Issue 21: the campaign on processes (a handful of seeds: each is a whole `mission run
/// --lockstep` of the hexagon) passes and prints one row per seed; in the simulator, a mission
/// too short to re-form after its faults fails, exit 1, naming every seed and how to replay one.
#[test]
fn a_campaign_on_processes_passes_and_a_failing_one_names_its_seeds() {
    let dir = test_dir("campaign");
    let team = team("campaign");
    let file = write_mission(&dir, &mission_for("hexagon.toml", &team, "duration_s = 9.0"));
    // Both modes (the default): each seed lockstep and free-running.
    let args: Vec<String> = ["campaign", &file.display().to_string(), "--runs", "2", "--seed", "40", "--processes"]
        .iter()
        .map(|s| s.to_string())
        .chain(["--out".into(), dir.join("runs").display().to_string()])
        .collect();
    let (st, said) = run_to_end("campaign", &bin("mission"), &args, &dir, Duration::from_secs(300));
    assert_eq!(st.code(), Some(0), "{said}");
    for seed in 40..42 {
        for mode in ["lockstep", "free"] {
            let ok = |l: &str| l.split_whitespace().take(2).eq([seed.to_string().as_str(), mode]) && l.ends_with("ok");
            assert!(said.lines().any(ok), "seed {seed} {mode}: {said}");
        }
    }
    assert!(said.contains("4 runs, all passed"), "{said}");
    let tested = said.lines().find(|l| l.starts_with("tested: ")).unwrap_or_else(|| panic!("no tally: {said}"));
    let kills: usize = tested["tested: ".len()..].split(' ').next().unwrap().parse().unwrap();
    assert!(kills > 0 && tested.contains("hangs"), "{tested}");

    let short = write_mission(&dir, &mission_for("hexagon.toml", &format!("{team}-short"), "duration_s = 1.5"));
    let args: Vec<String> = ["campaign", &short.display().to_string(), "--runs", "4", "--seed", "7"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let (st, said) = run_to_end("campaign-short", &bin("mission"), &args, &dir, Duration::from_secs(60));
    assert_eq!(st.code(), Some(1), "{said}");
    assert!(said.contains("8 of 8 runs failed, seeds: 7 (lockstep), 7 (free), 8 (lockstep)"), "{said}");
    assert!(said.contains("--runs 1 --seed 7 --mode lockstep"), "{said}");
    assert!(said.contains("not re-formed"), "{said}");

    // Bad input is exit 2, naming it.
    let args: Vec<String> = ["campaign", "/no/such/mission.toml"].iter().map(|s| s.to_string()).collect();
    let (st, said) = run_to_end("campaign-bad", &bin("mission"), &args, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("/no/such/mission.toml"), "{said}");
}
