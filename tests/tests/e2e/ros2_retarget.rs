//! Issue 34: live retargeting of real ROS 2 robots. The independent Python fleet
//! (`tests/peer/ros2_fleet.py`) plays six TurtleBots; `mission run --real-robots` drives them.
//! The team is moved three times while it runs: by `mission target`, by a
//! `geometry_msgs/msg/PoseStamped` on the goal topic sent through `zenoh-ros2-sdk`
//! (`tests/peer/ros2_goal.py`, as RViz2's "2D Goal Pose" would), and by the mission's
//! `[[retarget]]`. Each time every agent switches at one tick of the Unix clock's grid (their
//! events), and the fleet's own positions, by its own integration, reach the new target.

use std::time::Duration;

use deformo_tests::*;
use mission::event::{Event, EventRecord, RetargetBy, Source};
use mission::{Mission, TargetSpec, Vec3};
use serde_json::Value;

use crate::ros2::{final_points, fleet, fleet_log, in_target_of, python, router, shipped};

/// Waits until the recorder's events say target `j` was reached.
fn reached(out: &std::path::Path, j: usize, within: Duration, run: &Proc) {
    let done =
        || events(out).iter().any(|e| e.source == Source::World && e.event == Event::TargetReached { target: j });
    assert!(wait_until(within, done), "target {j} not reached within {within:?}:\n{}", run.output());
}

/// The agents' switch events of one switch (by `by`): agent → (announced tick, tick switched at).
fn switched(events: &[EventRecord], by: RetargetBy) -> std::collections::BTreeMap<u32, (u64, u64)> {
    events
        .iter()
        .filter_map(|e| match (&e.event, e.source, e.id) {
            (Event::GoalSwitch { tick, at_tick, by: b, .. }, Source::Agent, Some(i)) if *b == by => {
                Some((i, (*tick, *at_tick)))
            }
            _ => None,
        })
        .collect()
}

/// The fleet's own look-ahead points at Unix time `t_s` (its pose lines, every 0.1 s).
fn fleet_at(lines: &[Value], m: &Mission, t_s: f64) -> Vec<Vec3> {
    let l = m.world.unicycle.expect("unicycles").lookahead_m;
    (0..m.n() as u64)
        .map(|i| {
            let p = lines
                .iter()
                .rfind(|x| x["kind"] == "pose" && x["robot"] == i && x["t"].as_f64().is_some_and(|t| t <= t_s + 0.15))
                .unwrap_or_else(|| panic!("robot {i}: no pose near {t_s}"));
            let (x, y, th) = (p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["theta"].as_f64().unwrap());
            Vec3::new(x + l * th.cos(), y + l * th.sin(), 0.0)
        })
        .collect()
}

fn spec(x: f64, y: f64, deg: f64) -> TargetSpec {
    TargetSpec::from_keys("test", mission::Dim::D2, &[x, y], deg, None, 1.0, 0.0).unwrap()
}

#[test]
fn a_real_robots_team_is_moved_by_mission_target_by_a_goal_pose_and_by_its_schedule() {
    let dir = test_dir("ros2-retarget");
    let domain = 23;
    let (file, _) = shipped(&dir, "turtlebots", "ros2-move", domain, "");
    // The schedule's retarget keeps the run open while the other two are tried, and is the
    // third.
    let text = std::fs::read_to_string(&file).unwrap()
        + "\n[[retarget]]\nat_s = 32.0\ncentroid = [1.0, 0.3]\nrotation_deg = 0.0\n";
    std::fs::write(&file, text.replace("duration_s = 60.0", "duration_s = 90.0")).unwrap();
    let m = Mission::load(&file).unwrap();
    let (_router, ep) = router(&dir);
    let (mut fleet, log) = fleet(&dir, "fleet", &m, &ep, domain, &[]);
    let out = dir.join("run");
    let args = run_args(&file, &out, &["--real-robots", "--ros2-router", &ep, "-q"]);
    let run = Proc::spawn("mission run", &bin("mission"), &args, dir.join("run.log"));
    let moving = wait_until(Duration::from_secs(60), || {
        std::fs::read_to_string(out.join("trajectory.csv")).is_ok_and(|t| t.lines().count() > 10 * m.n())
    });
    assert!(moving, "the team never started:\n{}", run.output());

    // 1. The operator.
    let ask = ["target", "--team", &m.name, "--no-multicast-scouting", "-e", &ep, "--centroid", "1.3,0.6"];
    let mut ask: Vec<String> = ask.iter().map(|a| a.to_string()).collect();
    ask.extend(["--rotation-deg".into(), "30".into()]);
    let (st, said) = run_to_end("target", &bin("mission"), &ask, &dir, Duration::from_secs(30));
    assert!(st.success(), "mission target: {said}");
    assert!(said.contains("target 1 active from tick"), "{said}");
    reached(&out, 1, Duration::from_secs(30), &run);
    // The team holds target 1 until the goal's switch: the fleet is checked just before.
    let before_goal = unix_s();

    // 2. A goal pose, as RViz2 sends it, on the team's own goal topic.
    let topic = m.robots.as_ref().unwrap().goal_topic_of(&m.name);
    let goal = std::process::Command::new(python())
        .arg(workspace().join("tests/peer/ros2_goal.py"))
        .args(["--router", &ep, "--domain", &domain.to_string(), "--topic", &topic, "--goal=0.9,0.8,0"])
        .output()
        .expect("running ros2_goal.py");
    assert!(goal.status.success(), "ros2_goal.py: {}", String::from_utf8_lossy(&goal.stderr));
    reached(&out, 2, Duration::from_secs(30), &run);

    // 3. The schedule, then the run ends, reached.
    let mut run = run;
    let st = run.wait_timeout(Duration::from_secs(90)).unwrap_or_else(|| panic!("mission run hung:\n{}", run.output()));
    assert!(st.success(), "mission run exited {st}:\n{}", run.output());
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["converged"], true, "{summary:#}");
    assert_eq!(summary["contacts"], 0, "{summary:#}");
    reached(&out, 3, Duration::from_secs(1), &run);
    fleet.signal("TERM");
    assert!(fleet.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "{}", fleet.output());

    // Every agent switched once per switch, all for one announced tick, at their first sensing
    // from it on: the announced tick itself, or a tick or two later when the fleet's odometry
    // (one Python process for the six robots) missed that tick on a loaded machine. The CI
    // machine saw all six switch one tick late, together.
    let ev = events(&out);
    for by in [RetargetBy::Operator, RetargetBy::GoalTopic, RetargetBy::Schedule] {
        let sw = switched(&ev, by);
        assert_eq!(sw.len(), m.n(), "{by:?}: {sw:?}");
        let (tick, _) = sw[&0];
        assert!(sw.values().all(|&(t, _)| t == tick), "{by:?}: not one announced tick for all: {sw:?}");
        assert!(sw.values().all(|&(_, at)| (tick..=tick + 2).contains(&at)), "{by:?}: switched late: {sw:?}");
    }
    let world: Vec<(RetargetBy, usize)> = ev
        .iter()
        .filter_map(|e| match &e.event {
            Event::Retarget { by, target, .. } if e.source == Source::World => Some((*by, *target)),
            _ => None,
        })
        .collect();
    assert_eq!(world, [(RetargetBy::Operator, 1), (RetargetBy::GoalTopic, 2), (RetargetBy::Schedule, 3)]);

    // And the fleet's own positions were in each new target when the recorder said so.
    let lines = fleet_log(&log);
    let schedule_s = switched(&ev, RetargetBy::Schedule)[&0].0 as f64 / m.rate_hz;
    for (at, t) in [(before_goal, spec(1.3, 0.6, 30.0)), (schedule_s - 0.1, spec(0.9, 0.8, 0.0))] {
        let q = fleet_at(&lines, &m, at);
        assert!(in_target_of(&m, &q, &t), "the fleet's own positions at {at} s are not in {t:?}: {q:?}");
    }
    let fin = lines.iter().rfind(|l| l["kind"] == "final").expect("the fleet's final line");
    assert!(fin["min_gap"].as_f64().is_some_and(|g| g > 0.0), "the fleet's robots touched: {fin}");
    let q = final_points(fin, &m);
    assert!(in_target_of(&m, &q, &spec(1.0, 0.3, 0.0)), "the fleet's final positions are not in the schedule's target");
}

fn unix_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64()
}
