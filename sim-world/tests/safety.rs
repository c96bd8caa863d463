//! Issue 31 in memory: the agents' safety filter and the world's contact measurement, on the
//! in-process team — the same nodes the processes run — with lined-up starts, kills, delay and
//! loss, unicycles, and a deadlock left by the right-hand rule.

use mission::event::Event;
use mission::safety::{Deadlock, Safety};
use mission::{FaultSpec, Mission};
use sim_world::node::Output;
use sim_world::summary::{SafetyFilter, Summary};
use sim_world::team::Team;

fn shipped(file: &str) -> Mission {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions").join(file);
    Mission::load(&path).unwrap()
}

fn with_safety(m: &Mission, f: impl FnOnce(&mut Safety)) -> Mission {
    let mut s = m.safety.expect("a mission with bodies");
    f(&mut s);
    Mission { safety: Some(s), ..m.clone() }
}

fn simulate(m: &Mission) -> Summary {
    sim_world::simulate(m, None).unwrap()
}

/// Runs the team to its end: the summary, and the contact events the world recorded.
fn team(m: &Mission, lockstep: bool) -> (Summary, Vec<Event>) {
    run_team(&mut Team::new(m, lockstep).unwrap())
}

fn run_team(team: &mut Team) -> (Summary, Vec<Event>) {
    let mut contacts = Vec::new();
    loop {
        while let Some(o) = team.poll_output() {
            match o {
                Output::Event(e) if matches!(e.event, Event::Contact { .. } | Event::Parted { .. }) => {
                    contacts.push(e.event)
                }
                Output::Done(s) => return (*s, contacts),
                _ => {}
            }
        }
        team.step();
    }
}

#[test]
fn lined_up_robots_touch_without_the_filter_and_never_with_it() {
    let m = shipped("hexagon-lineup.toml");
    let on = simulate(&m);
    assert!(on.success(), "{on:?}");
    assert_eq!(on.contacts, Some(0));
    assert_eq!(on.safety, Some(SafetyFilter::On));
    let margin = m.safety.unwrap().margin_m;
    assert!(on.min_gap_m.unwrap() >= margin - 1e-6, "{on:?}");
    // The certificate alone (no giving way, which steps robots aside before they press against
    // the margin): it keeps the margin and uses it — the filter, not luck, keeps them apart.
    let plain = simulate(&with_safety(&m, |s| s.deadlock = Deadlock::None));
    assert_eq!(plain.contacts, Some(0), "{plain:?}");
    let gap = plain.min_gap_m.unwrap();
    assert!((0.0..0.05).contains(&gap), "the filter keeps the margin (0.02 m) and uses it: {gap}");
    // The same start with the bodies measured but not protected: the law runs them together.
    let off = with_safety(&m, |s| s.enabled = false);
    let (s, events) = team(&off, true);
    assert!(s.converged && !s.success(), "reached, but through contact: {s:?}");
    // The records say the robots were unprotected on purpose, and the closing line too.
    assert_eq!(s.safety, Some(SafetyFilter::Off));
    let line = s.bodies_line().unwrap();
    assert!(line.contains("safety filter OFF") && line.ends_with("CONTACT (the run failed)"), "{line}");
    let n = s.contacts.unwrap();
    assert!(n > 0 && s.min_gap_m.unwrap() < 0.0);
    // Every contact that began is an event, and so is every parting.
    let began = events.iter().filter(|e| matches!(e, Event::Contact { .. })).count();
    let parted = events.iter().filter(|e| matches!(e, Event::Parted { .. })).count();
    assert_eq!(began as u64, n, "{events:?}");
    assert_eq!(parted, began, "every contact parted again: {events:?}");
}

#[test]
fn a_killed_robot_is_an_obstacle_its_peers_keep_clear_of() {
    // Robot 2 dies in the middle of the line, while the others rush past it to the hexagon.
    let mut m = shipped("hexagon-lineup.toml");
    m.faults = vec![FaultSpec::parse("kill:2@0.1s").unwrap()];
    let s = simulate(&m);
    assert_eq!(s.contacts, Some(0), "{s:?}");
    assert!(s.min_gap_m.unwrap() >= 0.0);
    // Without the filter someone runs into it, or into another.
    let off = with_safety(&m, |s| s.enabled = false);
    assert!(simulate(&off).contacts.unwrap() > 0);
}

#[test]
fn free_running_over_a_slow_lossy_link_keeps_bodies_apart() {
    let mut m = shipped("hexagon-lineup.toml");
    m.world.delay_ms = 100.0;
    m.world.jitter_ms = 30.0;
    m.world.dropout = 0.3;
    m.world.speed_limit = Some(0.5);
    m.world.duration_s = 40.0;
    let mut t = Team::new(&m, false).unwrap();
    let (s, _) = run_team(&mut t);
    assert_eq!(s.contacts, Some(0), "{s:?}");
    assert!(s.min_gap_m.unwrap() >= 0.0);
    // The agents did the work: each waited for its first loop, then its filter changed
    // commands on the way (the robots start 1.2 m apart, their bodies 0.8 m).
    for i in 0..6 {
        let st = t.agent(i).expect("no fault: every agent is up").core().safety_stats();
        assert!(st.waiting > 0 && st.active > 0, "agent {i}: {st:?}");
    }
}

#[test]
fn lined_up_turtlebots_reach_the_hexagon_without_touching() {
    let m = shipped("turtlebots-lineup.toml");
    let s = simulate(&m);
    assert!(s.success(), "{s:?}");
    assert!(s.min_gap_m.unwrap() > 0.0);
}

/// Two robots swapping places exactly head on: the certificate alone parks them nose to nose
/// for good; the right-hand rule takes them past each other.
#[test]
fn a_head_on_deadlock_is_left_by_the_right_hand_rule() {
    let text = r#"
        name = "swap"
        [shape]
        points = [[-1.0, 0.0], [1.0, 0.0], [0.0, 3.0]]
        [start]
        points = [[1.0, 0.0], [-1.0, 0.0], [0.0, 3.0]]
        [[target]]
        centroid = [0.0, 1.0]
        [control]
        law = "dimarogonas"
        alpha_h = 1.0
        [world]
        duration_s = 20.0
        [safety]
        radius_m = 0.2
        deadlock = "none"
    "#;
    let stuck = Mission::parse("swap", text).unwrap();
    let s = simulate(&stuck);
    assert_eq!(s.contacts, Some(0));
    assert!(!s.converged, "no deadlock without the rule: {s:?}");
    let resolved = with_safety(&stuck, |s| s.deadlock = Deadlock::RightHand);
    let s = simulate(&resolved);
    assert!(s.success(), "{s:?}");
}

#[test]
fn a_summary_says_whether_the_filter_ran() {
    // Point robots, as in the paper: nothing said, nothing measured.
    let paper = shipped("hexagon.toml");
    let s = simulate(&paper);
    assert_eq!((s.safety, s.min_gap_m, s.bodies_line()), (None, None, None), "{s:?}");
    // `[safety] enabled = false` without a size: off, said so, nothing measured.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions/hexagon.toml");
    let text = format!("{}\n[safety]\nenabled = false\n", std::fs::read_to_string(&path).unwrap());
    let off = Mission::parse("hexagon-off.toml", &text).unwrap();
    assert!(off.safety_off && off.safety.is_none());
    let s = simulate(&off);
    assert_eq!(s.safety, Some(SafetyFilter::Off));
    assert_eq!(s.min_gap_m, None);
    assert_eq!(s.bodies_line().as_deref(), Some("none (point robots), safety filter OFF (enabled = false)"));
    // The field survives summary.json: what the world writes, `mission run` reads.
    let back: Summary = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
    assert_eq!(back.safety, Some(SafetyFilter::Off));
}
