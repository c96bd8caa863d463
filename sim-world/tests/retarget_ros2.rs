//! Issue 34: live retargeting of ROS 2 robots, in memory — the simulated fleet's six TurtleBots
//! driven through their ROS 2 ports, retargeted three ways: an operator's `mission target`, a
//! `PoseStamped` on the goal topic (RViz2's "2D Goal Pose"), and the mission's `[[retarget]]`
//! schedule. Every agent switches at one tick of the Unix clock's grid, the world's records
//! show each switch, and the team reaches each target.

use mission::event::{Event, EventRecord, RetargetBy, Source};
use mission::law::Vec3;
use mission::ros2::{PoseType, RobotPose};
use mission::wire::WireTarget;
use mission::{Mission, Retarget, TargetSpec};
use sim_world::node::Output;
use sim_world::team::Team;

fn turtlebots() -> Mission {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions/turtlebots.toml");
    Mission::load(&path).unwrap()
}

fn target(x: f64, y: f64, deg: f64) -> WireTarget {
    WireTarget { centroid: [x, y, 0.0], theta: deg.to_radians(), axis: [0.0, 0.0, 1.0], scale: 1.0, hold_s: 0.0 }
}

/// A goal as RViz2 sends it: a PoseStamped in `frame`, stamped with the clock (the in-process
/// team's Unix clock starts at 0).
fn goal_pose(team: &Team, x: f64, y: f64, deg: f64, frame: &str) -> Vec<u8> {
    let ns = (team.now() * 1e9) as i64;
    let p =
        RobotPose { position: Vec3::new(x, y, 0.0), yaw: deg.to_radians(), stamp_ns: ns, linear: 0.0, angular: 0.0 };
    PoseType::PoseStamped.encode(&p, ns, frame, "")
}

/// Steps `team` until `t` (simulated seconds), keeping every event.
fn run_until(team: &mut Team, t: f64, events: &mut Vec<EventRecord>) {
    while team.now() < t && !team.world().is_done() {
        team.step();
        while let Some(o) = team.poll_output() {
            if let Output::Event(e) = o {
                events.push(e);
            }
        }
    }
}

/// The agents' `goal-switch` events of the switch `nonce`: (agent, the grid tick it switched
/// at), after checking that they all name one announced tick.
fn switches(events: &[EventRecord], nonce: u64) -> Vec<(u32, u64)> {
    let mut announced = std::collections::BTreeSet::new();
    let mut v: Vec<(u32, u64)> = events
        .iter()
        .filter_map(|e| match (&e.event, e.source, e.id) {
            (Event::GoalSwitch { tick, at_tick, nonce: n, .. }, Source::Agent, Some(i)) if *n == nonce => {
                announced.insert(*tick);
                assert!(at_tick >= tick, "agent {i} switched before the tick: {e:?}");
                Some((i, *at_tick))
            }
            _ => None,
        })
        .collect();
    assert!(announced.len() <= 1, "one switch, several ticks: {announced:?}");
    v.sort();
    v
}

fn in_target(team: &Team, m: &Mission, t: &WireTarget) -> bool {
    let (f, t) = (m.formation(), t.spec().target);
    let q = team.world().world().positions();
    (0..m.n()).all(|i| (q[i] - f.target_position(&t, i)).norm() < 0.05 * f.rms_radius())
}

#[test]
fn a_ros2_team_is_retargeted_by_the_operator_a_goal_pose_and_the_schedule_all_at_one_tick() {
    let mut m = turtlebots();
    let last = target(1.2, 0.2, 0.0);
    m.retargets.push(Retarget { at_s: 45.0, spec: TargetSpec { target: last.spec().target, hold_s: 0.0 } });
    m.world.duration_s = 70.0;
    let mut team = Team::new(&m, false).unwrap();
    let mut events = Vec::new();
    let rate = m.rate_hz;

    // The operator, 2 s in.
    run_until(&mut team, 2.0, &mut events);
    let by_operator = target(1.3, 0.6, 30.0);
    team.retarget(77, by_operator);
    team.retarget(77, by_operator); // asked again before the answer: the same switch
    run_until(&mut team, 20.0, &mut events);
    let op = switches(&events, 77);
    assert_eq!(op.len(), m.n(), "every agent switches once: {op:?}");
    let tick = op[0].1;
    assert!(op.iter().all(|&(_, k)| k == tick), "one tick for all: {op:?}");
    let lead = (mission::switch::LEAD_S * rate).ceil() as u64;
    assert_eq!(tick, mission::switch::tick_at(2_000_000_000, rate) + lead, "announced LEAD_S ahead");
    assert!(in_target(&team, &m, &by_operator), "the team is not in the operator's target");

    // A goal on the goal topic, in the wrong frame first (refused, counted), then right.
    let wrong = goal_pose(&team, 0.8, 0.9, -45.0, "map");
    team.publish_goal(wrong);
    let pose = goal_pose(&team, 0.8, 0.9, -45.0, "world");
    let stamp = (team.now() * 1e9) as i64;
    team.publish_goal(pose);
    run_until(&mut team, 40.0, &mut events);
    let goal = switches(&events, stamp as u64);
    assert_eq!(goal.len(), m.n(), "{goal:?}");
    assert!(goal.iter().all(|&(_, k)| k == mission::switch::switch_tick(stamp, rate)), "{goal:?}");
    let by_goal = target(0.8, 0.9, -45.0);
    assert!(in_target(&team, &m, &by_goal), "the team is not at the goal pose");
    for i in 0..m.n() as u32 {
        let d = team.robot(i).unwrap().port().unwrap().dropped_by_reason();
        assert_eq!(d.get("goal-frame"), Some(&1), "agent {i}: {d:?}");
    }
    assert_eq!(team.world().stats().dropped_by_reason.get("goal-frame"), Some(&1));

    // The schedule at 45 s; agent 4 loses the first two announcements of it.
    run_until(&mut team, 44.5, &mut events);
    team.lose_switches(4, 2);
    run_until(&mut team, 70.0, &mut events);
    let sched = switches(&events, 1);
    assert_eq!(sched.len(), m.n(), "{sched:?}");
    let on_time = sched.iter().filter(|(i, _)| *i != 4).map(|s| s.1).collect::<Vec<_>>();
    assert!(on_time.iter().all(|&k| k == on_time[0]), "{sched:?}");
    // The one that missed them took a re-announcement: late by at most the two lost
    // re-announcements' period (here the first two came before the tick: it is not late).
    let late = sched[4].1 as i64 - on_time[0] as i64;
    let bound = (2.0 * mission::switch::RESEND_S * rate).ceil() as i64;
    assert!((0..=bound).contains(&late), "agent 4 switched {late} ticks late (bound {bound})");
    assert_eq!(on_time[0], mission::switch::tick_at(45_000_000_000, rate), "the schedule's time on the grid");
    assert!(in_target(&team, &m, &last), "the team is not in the schedule's target");

    // The world's own records: the three retargets, by whom, and no contact.
    let world: Vec<(RetargetBy, usize)> = events
        .iter()
        .filter_map(|e| match &e.event {
            Event::Retarget { by, target, .. } if e.source == Source::World => Some((*by, *target)),
            _ => None,
        })
        .collect();
    assert_eq!(world, [(RetargetBy::Operator, 1), (RetargetBy::GoalTopic, 2), (RetargetBy::Schedule, 3)]);
    let reached: Vec<usize> = events
        .iter()
        .filter_map(|e| match e.event {
            Event::TargetReached { target } => Some(target),
            _ => None,
        })
        .collect();
    assert!([1, 2, 3].iter().all(|t| reached.contains(t)), "reached: {reached:?}");
    assert!(!events.iter().any(|e| matches!(e.event, Event::Contact { .. })), "a contact");
}

/// The bound a lost announcement costs: an agent that loses the announcement and every
/// re-announcement before the tick switches at the first one after it, within
/// [`mission::switch::RESEND_S`] of its mates (plus a tick for the grid), not never.
#[test]
fn an_agent_that_lost_the_announcement_switches_within_a_resend_period() {
    let m = turtlebots();
    let rate = m.rate_hz;
    let mut team = Team::new(&m, false).unwrap();
    let mut events = Vec::new();
    run_until(&mut team, 3.0, &mut events);
    // The announcement and its re-announcements every RESEND_S until the tick LEAD_S later:
    // agent 2 loses all of them.
    let before = (mission::switch::LEAD_S / mission::switch::RESEND_S).ceil() as usize;
    team.lose_switches(2, before);
    team.retarget(5, target(1.2, 0.7, 10.0));
    run_until(&mut team, 6.0, &mut events);
    let s = switches(&events, 5);
    assert_eq!(s.len(), m.n(), "{s:?}");
    let others: Vec<u64> = s.iter().filter(|(i, _)| *i != 2).map(|x| x.1).collect();
    assert!(others.iter().all(|&k| k == others[0]), "{s:?}");
    let late = s[2].1 as i64 - others[0] as i64;
    // The first re-announcement after the tick, then the next sensing.
    let bound = (mission::switch::RESEND_S * rate).ceil() as i64 + 1;
    eprintln!("agent 2 switched {late} ticks after its mates (bound {bound})");
    assert!(late > 0, "agent 2 was not late: the test lost nothing");
    assert!(late <= bound, "agent 2 switched {late} ticks late (bound {bound})");
}
