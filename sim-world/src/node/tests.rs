//! The world node's unit tests.

use super::*;

fn mission(world: &str) -> Mission {
    let text = format!(
        "name = \"t\"\n[shape]\npoints = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\n[[target]]\ncentroid = [2.0, 0.0]\n\
         [control]\nlaw = \"decoupled\"\nrate_hz = 100.0\n[world]\n{world}\n"
    );
    Mission::parse("t.toml", &text).unwrap()
}

fn cfg(lockstep: bool) -> WorldConfig {
    WorldConfig { wait_agents_s: 0.0, ..WorldConfig::process(lockstep, true, 0) }
}

fn outputs(w: &mut WorldNode) -> Vec<Output> {
    std::iter::from_fn(|| w.poll_output()).collect()
}

#[test]
fn a_checkpoint_comes_every_quarter_second_of_simulated_time_before_its_ticks_record() {
    let mut w = WorldNode::new(mission("duration_s = 1.0"), cfg(false), 0.0).unwrap();
    let mut seen = Vec::new();
    let mut now = 0.0;
    while !w.is_done() {
        w.handle_timeout(now);
        for o in outputs(&mut w) {
            match o {
                Output::Checkpoint(ck) => seen.push(format!("ck{}", ck.world.k)),
                Output::Record(r) if r.sample.k % 25 == 0 => seen.push(format!("rec{}", r.sample.k)),
                _ => {}
            }
        }
        while w.poll_transmit().is_some() {}
        now = w.poll_timeout().unwrap_or(now);
    }
    assert_eq!(seen, ["ck0", "rec0", "ck25", "rec25", "ck50", "rec50", "ck75", "rec75", "ck100", "rec100"]);
}

#[test]
fn what_cannot_be_trusted_is_dropped_and_counted_by_reason() {
    let m = mission("");
    let mut w = WorldNode::new(m.clone(), cfg(false), 0.0).unwrap();
    let e = w.epoch();
    let cmd = |id, tick| wire::encode("t", &Body::Command { id, epoch: e, tick, vel: [0.1, 0.0, 0.0] });
    w.handle(0.0, Input::Message { key: "deformo/t/cmd/1", payload: &[0xff; 9] });
    w.handle(0.0, Input::Message { key: "deformo/t/cmd/2", payload: &cmd(1, 0) });
    w.handle(0.0, Input::Message { key: "deformo/t/stats/1", payload: &cmd(1, 0) });
    w.handle(0.0, Input::Message { key: "deformo/t/nonsense", payload: &cmd(1, 0) });
    w.handle(
        0.0,
        Input::Message {
            key: "deformo/t/cmd/1",
            payload: &wire::encode("other", &Body::Command { id: 1, epoch: e, tick: 0, vel: [0.0; 3] }),
        },
    );
    let r = &w.stats().dropped_by_reason;
    assert_eq!(r.get("key-mismatch"), Some(&1));
    assert_eq!(r.get("wrong-body-for-key"), Some(&1));
    assert_eq!(r.get("bad-key"), Some(&1));
    assert_eq!(r.get("team"), Some(&1));
    assert_eq!(w.stats().counters.dropped, 5);
    assert!(matches!(WorldNode::new(mission("dropout = 0.1"), cfg(true), 0.0), Err(WorldError::LockstepLink)));
}

/// Issue 11: `Command { tick: u64::MAX }` used to lock robot i out of its own agent's
/// commands for good (a newer tick always won). A command is now taken only for a tick the
/// world has sensed for that robot, in the world's own epoch.
#[test]
fn a_forged_tick_or_epoch_cannot_lock_a_robot_out() {
    let m = mission("duration_s = 1.0");
    let keys = Keys::new("t");
    let mut w = WorldNode::new(m, cfg(false), 0.0).unwrap();
    for i in 0..3 {
        w.handle(0.0, Input::Liveliness { key: &keys.alive(i, "z"), up: true });
    }
    while w.poll_transmit().is_some() {}
    let e = w.epoch();
    let msg = |epoch, tick, vx| wire::encode("t", &Body::Command { id: 1, epoch, tick, vel: [vx, 0.0, 0.0] });
    w.handle(0.001, Input::Message { key: "deformo/t/cmd/1", payload: &msg(e, u64::MAX, 5.0) });
    w.handle(0.001, Input::Message { key: "deformo/t/cmd/1", payload: &msg(e, 1, 5.0) });
    w.handle(0.001, Input::Message { key: "deformo/t/cmd/1", payload: &msg(e + 1, 0, 5.0) });
    // The real agent's command for tick 0 is taken, and moves robot 1 as it says.
    w.handle(0.002, Input::Message { key: "deformo/t/cmd/1", payload: &msg(e, 0, 1.0) });
    let x0 = w.world().positions()[1].x;
    w.handle_timeout(0.01);
    assert_eq!(w.k(), 1);
    assert!((w.world().positions()[1].x - x0 - 0.01).abs() < 1e-12, "robot 1 did not follow its command");
    let r = &w.stats().dropped_by_reason;
    assert_eq!(r.get("unsensed-tick"), Some(&2));
    assert_eq!(r.get("epoch"), Some(&1));
    // Tick 1's sensing is out: a command for tick 1 is now a sensed tick.
    while w.poll_transmit().is_some() {}
    w.handle(0.011, Input::Message { key: "deformo/t/cmd/1", payload: &msg(e, 1, 2.0) });
    assert_eq!(w.stats().dropped_by_reason.get("unsensed-tick"), Some(&2));
}

#[test]
fn an_agents_events_are_rate_limited() {
    let mut w = WorldNode::new(mission(""), WorldConfig { wait_agents_s: 30.0, ..cfg(false) }, 0.0).unwrap();
    outputs(&mut w);
    let ev = wire::encode("t", &Body::Event { id: 2, unix_ms: 1, event: Event::WorldUp {} });
    for _ in 0..(EVENT_BURST as usize + 10) {
        w.handle(0.0, Input::Message { key: "deformo/t/event/2", payload: &ev });
    }
    let recorded = outputs(&mut w).iter().filter(|o| matches!(o, Output::Event(r) if r.id == Some(2))).count();
    assert_eq!(recorded, EVENT_BURST as usize);
    assert_eq!(w.stats().dropped_by_reason.get("event-rate"), Some(&10));
    // A second later the allowance has grown back by the sustained rate.
    for _ in 0..(EVENT_RATE_PER_S as usize + 5) {
        w.handle(1.0, Input::Message { key: "deformo/t/event/2", payload: &ev });
    }
    assert_eq!(w.stats().dropped_by_reason.get("event-rate"), Some(&15));
}

#[test]
fn lockstep_waits_for_every_members_command_and_resends_to_latecomers() {
    let m = mission("");
    let keys = Keys::new("t");
    let mut w = WorldNode::new(m, WorldConfig { wait_agents_s: 30.0, ..cfg(true) }, 0.0).unwrap();
    for i in 0..3 {
        w.handle(0.0, Input::Liveliness { key: &keys.alive(i, "z"), up: true });
    }
    assert!(w.is_stepping());
    let sense = |w: &mut WorldNode| {
        std::iter::from_fn(|| w.poll_transmit()).filter(|t| matches!(t.topic, Topic::Sense(_))).count()
    };
    assert_eq!(sense(&mut w), 3);
    let e = w.epoch();
    let cmd = |id| Input::Typed { topic: Topic::Cmd(id), body: Body::Command { id, epoch: e, tick: 0, vel: [0.0; 3] } };
    w.handle(0.01, cmd(0));
    w.handle(0.01, cmd(1));
    assert_eq!(w.k(), 0, "stepped without robot 2's command");
    // Nobody answers for a while: tick 0's sensing goes out again (a latecomer hears it).
    let due = w.poll_timeout().unwrap();
    assert!(due <= LOCKSTEP_RESEND_S + 1e-9, "{due}");
    w.handle_timeout(due);
    assert_eq!(sense(&mut w), 3);
    w.handle(0.3, cmd(2));
    assert_eq!(w.k(), 1);
}

/// `sim-world --expect-agents 9` for a mission of three robots waits for the three, not for
/// `wait_agents_s`.
#[test]
fn a_world_told_to_expect_more_agents_than_robots_starts_with_all_of_them() {
    let keys = Keys::new("t");
    let mut w = WorldNode::new(mission(""), WorldConfig { wait_agents_s: 30.0, ..cfg(false) }, 0.0).unwrap();
    w.expect_agents(9);
    for i in 0..3 {
        assert!(!w.is_stepping(), "started with {i} agents of 3");
        w.handle(0.0, Input::Liveliness { key: &keys.alive(i, "z"), up: true });
    }
    assert!(w.is_stepping());
}

/// An operator's retargets.
mod retarget {
    use super::*;

    fn world() -> WorldNode {
        let text =
            "name = \"t\"\n[shape]\npoints = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\n[[target]]\ncentroid = [2.0, 0.0]\n\
                    [control]\nlaw = \"decoupled\"\nrate_hz = 100.0\n";
        let m = Mission::parse("t.toml", text).unwrap();
        let mut w =
            WorldNode::new(m, WorldConfig { wait_agents_s: 0.0, ..WorldConfig::process(false, true, 0) }, 0.0).unwrap();
        w.handle(0.0, Input::Liveliness { key: "deformo/t/alive/0/z", up: true });
        w
    }

    fn goal(x: f64, z: f64) -> WireTarget {
        WireTarget { centroid: [x, 1.0, z], theta: 0.3, axis: [0.0, 0.0, 1.0], scale: 2.0, hold_s: 0.0 }
    }

    fn drain(w: &mut WorldNode) -> Vec<Transmit> {
        std::iter::from_fn(|| w.poll_transmit()).collect()
    }

    /// ROS 2 robots' agents hear no sensing (issue 34): the world announces an operator's
    /// retarget on `goal` for a tick of the Unix clock's grid `switch::LEAD_S` ahead, again
    /// every `switch::RESEND_S`, and switches itself (answering the operator) at that tick; a
    /// repeated request is the same switch.
    #[test]
    fn a_world_of_ros2_robots_announces_a_retarget_ahead_and_takes_it_at_its_tick() {
        let text = "name = \"t\"\n[shape]\npoints = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]\n[[target]]\n\
                    centroid = [2.0, 0.0]\n[control]\nlaw = \"decoupled\"\nrate_hz = 100.0\n[robots]\nkind = \"ros2\"\n[safety]\nenabled = false\n";
        let m = Mission::parse("t.toml", text).unwrap();
        let cfg = WorldConfig { wait_agents_s: 0.0, ..WorldConfig::process(false, true, 0) };
        let mut w = WorldNode::new(m, cfg, 0.0).unwrap();
        w.handle(0.0, Input::Liveliness { key: "deformo/t/alive/0/z", up: true });
        drain(&mut w);
        let payload = wire::encode("t", &Body::Retarget { nonce: 7, goal: goal(3.0, 0.0) });
        w.handle(0.001, Input::Message { key: "deformo/t/target", payload: &payload });
        let first = drain(&mut w);
        let switch = |t: &Transmit| match (t.topic, &t.body) {
            (Topic::Goal, Body::Switch { tick, nonce, by, goal }) => Some((*tick, *nonce, *by, *goal)),
            _ => None,
        };
        let announced: Vec<_> = first.iter().filter_map(switch).collect();
        // 1 ms into the grid's tick 0, 25 ticks of lead at 100 Hz.
        assert_eq!(announced, [(25, 7, RetargetBy::Operator, goal(3.0, 0.0))], "{first:?}");
        w.handle(0.002, Input::Message { key: "deformo/t/target", payload: &payload });
        assert!(drain(&mut w).iter().all(|t| switch(t).is_none()), "asked again: no second switch");
        let (mut resent, mut answer) = (0, None);
        let mut now = 0.0;
        while now < 0.4 {
            now += 0.0025;
            w.handle_timeout(now);
            for t in drain(&mut w) {
                resent += switch(&t).is_some() as usize;
                if let (Topic::TargetNow, Body::Retargeted { nonce: 7, index, tick, .. }) = (t.topic, &t.body) {
                    answer.get_or_insert((now, *index, *tick));
                }
            }
        }
        let (at, index, _) = answer.expect("the operator was answered");
        assert_eq!(index, 1);
        assert!((0.25..0.27).contains(&at), "taken at {at} s, not at the grid's tick 25");
        assert!((3..=5).contains(&resent), "{resent} re-announcements in 0.4 s, one every 0.1 s");
        assert_eq!(w.progress().reached_at.len(), 2, "one retarget, not two");
    }

    #[test]
    fn an_operator_request_takes_effect_at_the_next_tick_for_everyone_once() {
        let mut w = world();
        drain(&mut w);
        let ask = |w: &mut WorldNode, nonce, g| {
            let payload = wire::encode("t", &Body::Retarget { nonce, goal: g });
            w.handle(0.001, Input::Message { key: "deformo/t/target", payload: &payload });
        };
        ask(&mut w, 7, goal(3.0, 0.0));
        ask(&mut w, 7, goal(3.0, 0.0)); // asked again before the tick: still one request
        assert!(drain(&mut w).is_empty(), "nothing changes before the next tick");
        w.handle_timeout(0.0101);
        let out = drain(&mut w);
        let announced: Vec<&Body> = out.iter().filter(|t| t.topic == Topic::TargetNow).map(|t| &t.body).collect();
        assert!(
            matches!(announced[..], [Body::Retargeted { nonce: 7, index: 1, tick: 1, .. }]),
            "one announcement of target 1 from tick 1: {announced:?}"
        );
        // Tick 1's sensing carries the new goal and index.
        let sensed = out.iter().find(|t| t.topic == Topic::Sense(0)).expect("tick 1's sensing");
        assert!(matches!(&sensed.body, Body::Sensed { tick: 1, target: 1, goal: g, .. } if *g == goal(3.0, 0.0)));
        let events: Vec<Output> = std::iter::from_fn(|| w.poll_output()).collect();
        let retargets = events
            .iter()
            .filter(|o| {
                matches!(
                    o,
                    Output::Event(EventRecord {
                        event: Event::Retarget { target: 1, tick: 1, by: RetargetBy::Operator, nonce: 7, .. },
                        ..
                    })
                )
            })
            .count();
        assert_eq!(retargets, 1);
        // The operator did not hear the answer and asks again: the same answer, no new target.
        ask(&mut w, 7, goal(3.0, 0.0));
        let again = drain(&mut w);
        assert!(matches!(
            again[..],
            [Transmit { topic: Topic::TargetNow, body: Body::Retargeted { nonce: 7, index: 1, tick: 1, .. } }]
        ));
        w.handle_timeout(0.0201);
        assert_eq!(w.progress().reached_at.len(), 2, "one retarget, not two");
        // A goal off the plane of a 2D team is refused and counted.
        ask(&mut w, 8, goal(3.0, 1.0));
        w.handle_timeout(0.0301);
        assert_eq!(w.progress().reached_at.len(), 2);
        assert_eq!(w.stats().dropped_by_reason.get("target-not-planar"), Some(&1));
    }
}

/// Issue 33: a recorder of real robots counts a robot live only while its pose is fresh. One
/// robot of three never publishes: the other two, observed at their places in the target,
/// reach it as a live sub-team; the silent one is no member, and is named as never observed.
#[test]
fn a_recorder_judges_the_robots_that_report_and_names_the_one_that_never_did() {
    let m = mission("duration_s = 2.0");
    let keys = mission::keys::Keys::new("t");
    let target = m.targets[0].target;
    let places: Vec<Vec3> = (0..3).map(|i| m.formation().target_position(&target, i)).collect();
    let mut w = WorldNode::new(m, WorldConfig { observed: true, ..cfg(false) }, 0.0).unwrap();
    for i in 0..3 {
        w.handle(0.0, Input::Liveliness { key: &keys.alive(i, "z"), up: true });
    }
    let (mut now, mut summary, mut records) = (0.0, None, 0);
    while summary.is_none() && now < 10.0 {
        // Robots 0 and 1 report where they stand, every tick; robot 2 never does.
        w.observe(now, 0, places[0], 0.0);
        w.observe(now, 1, places[1], 0.0);
        w.handle_timeout(now);
        for o in outputs(&mut w) {
            match o {
                Output::Done(s) => summary = Some(s),
                // Issue 33: no phantom — robot 2 has no position in the records, not its start.
                Output::Record(r) => {
                    assert!(r.q[2].iter().all(|x| x.is_nan()), "robot 2 recorded at {:?}", r.q[2]);
                    // Robot 0 where it reported itself, once it has (a sample taken before its
                    // first pose has none for it either).
                    if r.q[0] == places[0] {
                        records += 1;
                    } else {
                        assert!(r.q[0].iter().all(|x| x.is_nan()) && records == 0, "robot 0 at {:?}", r.q[0]);
                    }
                }
                _ => {}
            }
        }
        while w.poll_transmit().is_some() {}
        now = w.poll_timeout().unwrap_or(now + 0.01).max(now + 1e-3);
    }
    let s = summary.expect("the recorder finished");
    assert_eq!(s.final_live, vec![0, 1], "{s:?}");
    assert_eq!(s.no_pose, vec![2]);
    assert!(s.converged, "judged on the two that report: {s:?}");
    assert!(records > 0, "no record was written");
}

/// Issue 33: the access control's refusals are counted by the node (the driver only reads the
/// process-wide total): the first total is the baseline, each increase is counted once.
#[test]
fn the_access_controls_refusals_are_counted_from_the_first_total_on() {
    let mut w = WorldNode::new(mission(""), cfg(false), 0.0).unwrap();
    w.handle_acl_total(0.0, 5);
    assert_eq!(w.stats().dropped_by_reason.get("acl"), None, "set-up refusals are not the team's");
    w.handle_acl_total(0.1, 5);
    w.handle_acl_total(0.2, 8);
    w.handle_acl_total(0.3, 8);
    w.handle_acl_total(0.4, 9);
    assert_eq!(w.stats().dropped_by_reason.get("acl"), Some(&4));
}
