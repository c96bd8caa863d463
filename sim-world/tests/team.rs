//! The world node and the agent nodes stepped in memory on the in-process network
//! (`sim_world::team`), on a virtual clock: fast, deterministic tests of the distributed
//! algorithm — the same code the processes run — without processes or sockets.

use mission::event::{Event, EventRecord, Source};
use mission::{FaultSpec, Mission};
use sim_world::node::Output;
use sim_world::team::{Team, TeamError};
use sim_world::Simulation;

fn mission(file: &str, duration_s: f64) -> Mission {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions").join(file);
    let mut m = Mission::load(&path).unwrap();
    m.world = mission::WorldSpec { duration_s, ..Default::default() };
    m.faults.clear();
    m
}

fn faults(specs: &[&str]) -> Vec<FaultSpec> {
    specs.iter().map(|s| FaultSpec::parse(s).unwrap()).collect()
}

/// Runs `team` to its end; returns every event it recorded.
fn run(team: &mut Team) -> Vec<EventRecord> {
    let mut events = Vec::new();
    loop {
        while let Some(o) = team.poll_output() {
            if let Output::Event(e) = o {
                events.push(e);
            }
        }
        if team.world().is_done() {
            return events;
        }
        team.step();
    }
}

/// Agent `id`'s membership events: the member lists it computed with, in order.
fn memberships(events: &[EventRecord], id: u32) -> Vec<Vec<u32>> {
    events
        .iter()
        .filter(|e| e.source == Source::Agent && e.id == Some(id))
        .filter_map(|e| match &e.event {
            Event::Membership { members, .. } => Some(members.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn a_lockstep_team_on_a_reordering_network_is_exactly_the_closed_form() {
    // Messages take 3 ± 2 ms, so they overtake each other; lockstep must not care. With
    // perfect links and an ideal world both paths compute Q_{k+1} = Q_k + dt·U(Q_k) with the
    // same arithmetic: equal bit for bit (a fortiori to the 1e-12 the issue asks).
    for file in ["hexagon.toml", "fingertips-3d-similarity.toml", "bar8.toml"] {
        let m = mission(file, 2.0);
        let mut team = Team::with_bus_delay(&m, true, 0.003, 0.002, 1).unwrap();
        let mut sim = Simulation::closed_form(&m);
        for k in 0..=m.steps() {
            let expected = sim.observe();
            assert_eq!(team.world().world().positions(), sim.positions(), "{file}: positions differ at step {k}");
            let mut got = None;
            while let Some(o) = team.poll_output() {
                if let Output::Record(r) = o {
                    got = Some(r.sample);
                }
            }
            let got = got.unwrap_or_else(|| panic!("{file}: no record of step {k}"));
            assert_eq!(got.metrics.gamma, expected.metrics.gamma, "{file}: γ differs at step {k}");
            if k == m.steps() {
                break;
            }
            assert!(team.step(), "{file}: lockstep stalled at tick {k}");
            sim.step();
        }
    }
}

#[test]
fn the_simulator_runs_perturbed_missions_through_the_nodes_in_lockstep() {
    let mut m = mission("hexagon.toml", 3.0);
    m.world.gain_spread = 0.2;
    m.world.velocity_noise = 0.01;
    m.world.sensing_noise = 0.005;
    let a = sim_world::simulate(&m, None).unwrap();
    assert_eq!(a.mode, sim_world::summary::Mode::Lockstep);
    // A seed is a run: the same mission gives the same numbers.
    let b = sim_world::simulate(&m, None).unwrap();
    assert_eq!(a.final_errors, b.final_errors);
    m.world.seed = 7;
    assert_ne!(sim_world::simulate(&m, None).unwrap().final_errors, a.final_errors);
}

#[test]
fn free_running_team_converges_with_emulated_latency_and_loss() {
    let mut m = mission("hexagon.toml", 30.0);
    m.world.delay_ms = 20.0;
    m.world.jitter_ms = 10.0;
    m.world.dropout = 0.1;
    let mut sim = Simulation::new(&m).unwrap();
    assert_eq!(sim.mode(), sim_world::summary::Mode::FreeRunning);
    let mut reached = None;
    for _ in 0..m.steps() {
        let s = sim.observe();
        if s.reached.is_some() {
            reached = Some(s.t);
            break;
        }
        sim.step();
    }
    let t = reached.expect("the hexagon was not reached with 20 ± 10 ms latency and 10 % loss");
    // The ideal system reaches it at ~5.6 s; a couple of control periods of delay must not
    // cost much.
    assert!(t < 15.0, "reached only at t = {t}");
    let team = sim.team_mut().expect("a team");
    let c = team.agent(0).unwrap().counters();
    assert!(c.dropped > 0 && c.delayed > 0, "agent 0's link emulation did nothing: {c:?}");
    assert!(team.world().stats().counters.delayed > 0);
}

#[test]
fn survivors_drop_a_dead_robot_and_reach_their_own_places() {
    let mut m = mission("hexagon.toml", 40.0);
    m.faults = faults(&["kill:2@2s", "kill:4@2s"]);
    let mut team = Team::with_bus_delay(&m, false, 0.005, 0.002, 3).unwrap();
    // Membership: every survivor must have dropped both within a second.
    let mut dropped_at = None;
    while !team.world().is_done() {
        team.step();
        let all = [0u32, 1, 3, 5].iter().all(|&i| team.agent(i).unwrap().core().members() == [0, 1, 3, 5]);
        if all && dropped_at.is_none() && team.now() >= 2.0 {
            dropped_at = Some(team.now());
        }
        if team.world().progress().done() {
            break;
        }
    }
    let dropped_at = dropped_at.expect("survivors never agreed on the new membership");
    assert!(dropped_at - 2.0 < 1.0, "membership took {} s", dropped_at - 2.0);
    assert!(team.world().progress().done(), "the sub-team did not reach its part of the target");
    // Each survivor sits at its own place of the full target (the object's contact points do
    // not move when a robot is lost).
    let f = m.formation();
    let target = m.targets[0].target;
    let size = f.rms_radius() * target.scale;
    for i in [0usize, 1, 3, 5] {
        let err = (team.world().world().positions()[i] - f.target_position(&target, i)).norm();
        assert!(err < 0.05 * size, "robot {i} is {err} m from its place in the full target");
    }
}

#[test]
fn lockstep_resends_the_tick_to_a_restarted_agent_and_never_stalls() {
    let mut m = mission("hexagon.toml", 4.0);
    m.faults = faults(&["kill:2@1s", "restart:2@2s"]);
    let mut team = Team::new(&m, true).unwrap();
    let events = run(&mut team);
    assert_eq!(team.world().k(), m.steps(), "the lockstep world stopped early");
    let all: Vec<u32> = (0..6).collect();
    let survivors: Vec<u32> = vec![0, 1, 3, 4, 5];
    for i in survivors.iter().copied() {
        assert_eq!(memberships(&events, i), vec![all.clone(), survivors.clone(), all.clone()], "agent {i}");
    }
    // Robot 2's first agent, then its restarted one, each computed with the whole team.
    assert_eq!(memberships(&events, 2), vec![all.clone(), all.clone()]);
    let done = events.iter().any(|e| matches!(&e.event, Event::WorldEnd { .. }));
    assert!(done);
    let live_sets: Vec<&Vec<u32>> = events
        .iter()
        .filter_map(|e| match &e.event {
            Event::LiveSet { live } => Some(live),
            _ => None,
        })
        .collect();
    assert_eq!(live_sets, vec![&all, &survivors, &all]);
}

#[test]
fn a_hung_agent_is_dropped_stopped_by_the_watchdog_and_taken_back() {
    let mut m = mission("hexagon.toml", 12.0);
    m.faults = faults(&["stop:3@2s", "cont:3@4s"]);
    let mut team = Team::new(&m, false).unwrap();
    let events = run(&mut team);
    let stop = events
        .iter()
        .find(|e| matches!(e.event, Event::WatchdogStop { .. }) && e.id == Some(3))
        .expect("the watchdog never stopped robot 3");
    let t = stop.unix_ms as f64 / 1000.0 - 2.0;
    assert!(t > 0.0 && t < 0.5, "watchdog stop {t} s after the hang");
    let back = events.iter().find(|e| matches!(e.event, Event::WatchdogResume {}) && e.id == Some(3));
    assert!(back.is_some_and(|e| e.unix_ms >= 4000), "robot 3 never moved again after cont");
    for i in [0u32, 1, 2, 4, 5] {
        let m = memberships(&events, i);
        assert!(m.iter().any(|x| !x.contains(&3)), "agent {i} never dropped the hung robot: {m:?}");
        assert!(m.last().is_some_and(|x| x.contains(&3)), "agent {i} never took it back: {m:?}");
    }
    assert!(team.world().progress().done(), "the team did not re-form");
}

#[test]
fn a_fault_schedule_the_simulator_cannot_run_is_refused() {
    let mut m = mission("hexagon.toml", 2.0);
    // A world crash is simulated (issue 21), but one never resumed would end nothing.
    m.faults = faults(&["kill-world@1s", "resume-world@1.5s", "kill-world@2s"]);
    assert!(matches!(Team::new(&m, true), Err(TeamError::WorldFault("kill-world", _))));
    m.faults = faults(&["kill-world@1s", "resume-world@2s"]);
    assert!(Team::new(&m, true).is_ok());
    m.faults = faults(&["cont:1@1s", "kill:9@2s"]);
    assert!(matches!(Team::new(&m, true), Err(TeamError::Schedule(_))));
    let mut m = mission("hexagon.toml", 2.0);
    m.world.delay_ms = 5.0;
    assert!(matches!(Team::new(&m, true), Err(TeamError::World(_))), "lockstep must refuse emulated delay");
}

#[test]
fn simulate_writes_events_and_fault_reports_for_a_fault_schedule() {
    let mut m = mission("hexagon.toml", 15.0);
    m.faults = faults(&["kill:2@3s"]);
    let dir = std::env::temp_dir().join(format!("sim-world-team-faults-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let s = sim_world::simulate(&m, Some(&dir)).unwrap();
    assert_eq!(s.faults.len(), 1);
    let f = &s.faults[0];
    // Lockstep (perfect links): the survivors learn of the kill at the next tick's sensing.
    assert!(f.detection_s.is_some_and(|d| d <= 0.011), "{f:?}");
    assert!(f.reformation_s.is_some(), "{f:?}");
    let text = std::fs::read_to_string(dir.join("events.jsonl")).unwrap();
    let (events, bad) = EventRecord::parse_lines(&text);
    assert_eq!(bad, 0);
    assert!(events.iter().any(|e| matches!(e.event, Event::Fault { .. })));
    let back: sim_world::summary::Summary =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(back, s);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn free_running_simulate_times_a_hang_as_the_processes_do() {
    let mut m = mission("hexagon.toml", 8.0);
    m.faults = faults(&["stop:4@3s", "cont:4@5s"]);
    let s =
        sim_world::simulate_as(&m, None, &sim_world::SimOptions { free_running: true, ..Default::default() }, &|| 0.0)
            .unwrap();
    assert_eq!(s.mode, sim_world::summary::Mode::FreeRunning);
    let stop = &s.faults[0];
    // The peers' stale timeout (250 ms) and the world's watchdog (100 ms), as measured on
    // processes (BENCHMARKS.md), here on the virtual clock.
    let near = |x: Option<f64>, want: f64| x.is_some_and(|x| (x - want).abs() <= 0.011);
    assert!(near(stop.detection_s, 0.25), "{stop:?}");
    assert!(near(stop.watchdog_stop_s, 0.1), "{stop:?}");
    assert!(s.faults[1].detection_s.is_some_and(|d| d <= 0.011), "{:?}", s.faults[1]);
}

#[test]
fn a_scheduled_retarget_switches_the_world_and_every_agent_at_one_tick() {
    // Two `[[retarget]]`s, 0.5 s apart, both before the first target is reached. The lockstep
    // team (every agent steering by the goal its tick-k sensing carries) must equal the closed
    // form (one process, one target table) bit for bit at every tick: an agent that switched a
    // tick early or late would show at once. Then the team reaches the last target.
    use mission::{Retarget, Target, TargetSpec, Vec3};
    for (file, axis) in [("hexagon.toml", Vec3::z()), ("fingertips-3d-similarity.toml", Vec3::new(1.0, 1.0, 0.5))] {
        let mut m = mission(file, 15.0);
        let first = m.targets[0].target;
        let goal = |dx: f64, theta: f64, scale: f64| TargetSpec {
            target: Target::new(first.centroid + Vec3::new(dx, -dx, 0.0), theta, axis, scale),
            hold_s: 0.0,
        };
        m.retargets = vec![
            Retarget { at_s: 1.0, spec: goal(1.5, 0.7, 1.4) },
            Retarget { at_s: 1.5, spec: goal(-0.5, -0.4, 0.8) },
        ];
        let mut team = Team::with_bus_delay(&m, true, 0.003, 0.002, 1).unwrap();
        let mut sim = Simulation::closed_form(&m);
        let mut switched = Vec::new();
        for k in 0..=m.steps() {
            let expected = sim.observe();
            assert_eq!(team.world().world().positions(), sim.positions(), "{file}: positions differ at step {k}");
            while let Some(o) = team.poll_output() {
                match o {
                    Output::Record(r) => assert_eq!(r.sample.target, expected.target, "{file}: target at {k}"),
                    Output::Event(EventRecord { event: Event::Retarget { target, tick, .. }, .. }) => {
                        switched.push((target, tick))
                    }
                    _ => {}
                }
            }
            if k == m.steps() || sim.progress().done() {
                break;
            }
            assert!(team.step(), "{file}: lockstep stalled at tick {k}");
            sim.step();
        }
        let n = m.targets.len();
        assert_eq!(switched, vec![(n, 100), (n + 1, 150)], "{file}: the world switched at its scheduled ticks");
        let p = sim.progress();
        assert!(p.done(), "{file}: the last target was not reached in 15 s: {p:?}");
        assert_eq!(p.reached_at.len(), n + 2);
        assert!(p.reached_at[n].is_none() && p.reached_at[n + 1].is_some(), "{file}: {p:?}");
    }
}

/// Every tick's N rows once, in order, and nothing else.
fn assert_records_whole(dir: &std::path::Path, n: usize, steps: u64) {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let rows: Vec<(f64, usize)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let mut c = l.split(',');
            (c.next().unwrap().parse().unwrap(), c.next().unwrap().parse().unwrap())
        })
        .collect();
    assert_eq!(rows.len() as u64, (steps + 1) * n as u64, "not every tick once");
    for (k, tick) in rows.chunks(n).enumerate() {
        assert!(tick.iter().enumerate().all(|(i, r)| r.1 == i && r.0 == tick[0].0), "tick {k} torn");
        assert!((tick[0].0 - k as f64 * 0.01).abs() < 1e-9, "row of tick {k} is at t = {}", tick[0].0);
    }
}

/// Issue 21: a world crash is simulated: the world node dropped at its fault's tick and rebuilt
/// from its last in-memory checkpoint, the records since then lost as a resumed process cuts
/// them, the outage's faults applied on the virtual clock; the summary the world writes is
/// whole.
#[test]
fn a_world_crash_in_memory_resumes_from_the_last_checkpoint_and_loses_no_record() {
    let mut m = mission("hexagon.toml", 4.0);
    m.faults = faults(&["kill-world@1s", "kill:2@1.2s", "resume-world@1.5s", "restart:2@2s"]);
    let dir = std::env::temp_dir().join(format!("sim-world-team-crash-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let s = sim_world::simulate(&m, Some(&dir)).unwrap();
    assert_records_whole(&dir, 6, m.steps());
    assert_eq!(s.steps, m.steps());
    // Held before tick 100 began, the world had last checkpointed at tick 75.
    assert_eq!(s.outages.len(), 1, "{s:?}");
    assert_eq!(s.outages[0].resumed_at_k, 75);
    assert!((s.outages[0].duration_s - 0.75).abs() < 1e-9, "{:?}", s.outages[0]);
    assert!(s.faults_not_applied.is_empty(), "{s:?}");
    assert_eq!(s.faults.len(), 4, "{s:?}");
    assert!(s.faults[0].detection_s.is_some(), "no agent saw the world go: {:?}", s.faults[0]);
    assert!(s.faults[2].detection_s.is_some(), "no agent saw it come back: {:?}", s.faults[2]);
    let (events, _) = EventRecord::parse_lines(&std::fs::read_to_string(dir.join("events.jsonl")).unwrap());
    let fault_ts: Vec<(Option<f64>, Source)> =
        events.iter().filter(|e| matches!(e.event, Event::Fault { .. })).map(|e| (e.t, e.source)).collect();
    // Simulated time stood still during the outage; the restart came at t = 2.0 of the
    // resumed world.
    let sim = Source::Simulator;
    assert_eq!(fault_ts, [(Some(1.0), sim), (Some(1.0), sim), (Some(1.0), sim), (Some(2.0), sim)]);
    assert_eq!(s.final_live, vec![0, 1, 2, 3, 4, 5]);
    let back: sim_world::summary::Summary =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(back, s);
    std::fs::remove_dir_all(&dir).ok();
}

/// Runs `team` to its end; returns its summary.
fn summary(team: &mut Team) -> sim_world::summary::Summary {
    loop {
        while let Some(o) = team.poll_output() {
            if let Output::Done(s) = o {
                return *s;
            }
        }
        team.step();
    }
}

/// Issue 32: in lockstep a hang is a hang, on simulated time. The world does not wait for the
/// hung robot; its watchdog stops it; the team drops it after `stale_after` and takes it back
/// after its `cont`; the other faults come at their own times. Each of the three figures of
/// the hang's report agrees with a free-running team's to within a tick.
#[test]
fn a_hang_in_lockstep_is_detected_stopped_and_taken_back_as_free_running() {
    let mut m = mission("hexagon.toml", 10.0);
    m.faults = faults(&["stop:3@1s", "cont:3@4s", "kill:1@4.5s", "restart:1@6s"]);
    let mut lock = Team::new(&m, true).unwrap();
    let events = run(&mut lock);
    assert_eq!(lock.world().k(), m.steps());
    let ts: Vec<f64> = events.iter().filter(|e| matches!(e.event, Event::Fault { .. })).map(|e| e.t.unwrap()).collect();
    assert_eq!(ts, [1.0, 4.0, 4.5, 6.0], "every fault at its own simulated time");
    let s = summary(&mut Team::new(&m, true).unwrap());
    let f = summary(&mut Team::new(&m, false).unwrap());
    let tick = m.dt();
    let (stop, free) = (&s.faults[0], &f.faults[0]);
    assert_eq!(stop.robot, Some(3));
    let d = stop.detection_s.expect("the hang detected in lockstep");
    assert!((d - m.stale_after_s()).abs() <= tick + 1e-9, "detected after {d} s, stale_after {}", m.stale_after_s());
    for (what, a, b) in [
        ("detection", stop.detection_s, free.detection_s),
        ("watchdog", stop.watchdog_stop_s, free.watchdog_stop_s),
        ("re-formation", stop.reformation_s, free.reformation_s),
    ] {
        match (a, b) {
            (Some(a), Some(b)) => {
                // Re-formation is the law's own convergence, whose free-running loop differs
                // by a tick of delay: within 20 %.
                let tol = if what == "re-formation" { 0.2 * b } else { tick + 1e-9 };
                assert!((a - b).abs() <= tol, "{what}: lockstep {a} s, free-running {b} s");
            }
            (None, None) => assert_eq!(what, "re-formation", "no {what} in either"),
            _ => panic!("{what}: lockstep {a:?}, free-running {b:?}"),
        }
    }
    // The team re-formed after the cont, in both.
    let (a, b) = (s.faults[1].reformation_s.unwrap(), f.faults[1].reformation_s.unwrap());
    assert!((a - b).abs() <= 0.2 * b, "re-formed after the cont: lockstep {a} s, free-running {b} s");
    let cont = &s.faults[1];
    assert!(cont.detection_s.is_some_and(|d| d <= 2.0 * tick), "taken back at once: {cont:?}");
    assert!(s.converged && lock.world().live() == vec![0, 1, 2, 3, 4, 5], "{:?}", lock.world().live());
}

#[test]
fn the_shipped_faults_demo_runs_in_simulate() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions/faults-demo.toml");
    let m = Mission::load(&path).unwrap();
    let s = sim_world::simulate(&m, None).unwrap();
    assert!(s.faults_not_applied.is_empty(), "{s:?}");
    assert_eq!(s.faults.len(), 6);
    assert!(s.converged, "{s:?}");
}

/// Issue 23: on the same seed, the hexagon at 150 ms one-way delay (a loop of ~300 ms: the
/// fastest mode's a·τ ≈ 3.3, past π/2) diverges with the paper's law on the positions as they
/// arrive, and reaches its target with the agents' prediction (`predict = "full"`), hardly later
/// than without any delay. Extrapolating the peers alone (`peers`) is not enough: our own
/// position's delay, the law's dominant term, remains — it diverges too.
#[test]
fn prediction_holds_the_hexagon_together_at_150_ms_where_the_plain_law_diverges() {
    let base = |predict: mission::Predict| {
        let mut m = mission("hexagon.toml", 12.0);
        m.world.delay_ms = 150.0;
        m.world.seed = 3;
        // The watchdog must outlast the loop, or it, not the law, decides.
        m.world.watchdog_ms = Some(1000.0);
        m.prediction = mission::Prediction { mode: predict, ..Default::default() };
        m
    };
    let reached = |m: &Mission| -> (Option<f64>, f64) {
        let s = sim_world::simulate(m, None).unwrap();
        (s.targets[0].time_s, s.final_errors.gamma)
    };
    let (undelayed, _) = reached(&Mission {
        world: mission::WorldSpec { delay_ms: 0.0, ..base(mission::Predict::None).world },
        ..base(mission::Predict::None)
    });
    let undelayed = undelayed.expect("the undelayed hexagon reaches its target");
    let (none, gamma_none) = reached(&base(mission::Predict::None));
    // Diverged: γ grew past any size (or is no number at all).
    assert!(
        none.is_none() && (gamma_none.is_nan() || gamma_none >= 1e3),
        "no prediction: reached {none:?}, γ = {gamma_none}"
    );
    let (peers, _) = reached(&base(mission::Predict::Peers));
    assert!(peers.is_none(), "peers only: reached at {peers:?}");
    let (full, gamma_full) = reached(&base(mission::Predict::Full));
    let full = full.unwrap_or_else(|| panic!("full prediction: not reached, γ = {gamma_full}"));
    assert!(full <= 1.5 * undelayed, "full prediction: reached at {full} s, undelayed at {undelayed} s");
    assert!(gamma_full < 1e-6, "γ = {gamma_full}");
}

/// Issue 23: with `predict = "full"` a lockstep team is still exactly the closed form (every
/// prediction is the identity there: the loop is one tick and every pose of the same tick).
#[test]
fn full_prediction_in_lockstep_is_still_exactly_the_closed_form() {
    let mut m = mission("hexagon.toml", 2.0);
    m.prediction = mission::Prediction { mode: mission::Predict::Full, ..Default::default() };
    let mut team = Team::with_bus_delay(&m, true, 0.003, 0.002, 1).unwrap();
    let mut sim = Simulation::closed_form(&m);
    for k in 0..=m.steps() {
        assert_eq!(team.world().world().positions(), sim.positions(), "positions differ at step {k}");
        while team.poll_output().is_some() {}
        if k == m.steps() {
            break;
        }
        assert!(team.step(), "lockstep stalled at tick {k}");
        sim.step();
    }
}

/// Issue 22: unicycles. The shipped hexagon of differential-drive robots (TurtleBot limits,
/// every robot starting turned away) reaches its target; and the nodes in lockstep step the
/// same unicycles as the closed form, bit for bit — one integrator (`World::step`), whichever
/// runner.
#[test]
fn unicycles_reach_the_hexagon_and_lockstep_steps_them_exactly_as_the_closed_form() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions/hexagon-unicycle.toml");
    let m = Mission::load(&path).unwrap();
    assert!(m.world.unicycle.is_some() && m.start_headings.len() == 6);
    let s = sim_world::simulate(&m, None).unwrap();
    assert!(s.converged, "the unicycle hexagon: {:?}", s.final_errors);
    let short = Mission { world: mission::WorldSpec { duration_s: 2.0, ..m.world.clone() }, ..m.clone() };
    let mut team = Team::with_bus_delay(&short, true, 0.003, 0.002, 1).unwrap();
    let mut sim = Simulation::closed_form(&short);
    for k in 0..=short.steps() {
        assert_eq!(team.world().world().positions(), sim.positions(), "positions differ at step {k}");
        assert_eq!(team.world().world().headings(), sim.world().headings(), "headings differ at step {k}");
        while team.poll_output().is_some() {}
        if k == short.steps() {
            break;
        }
        assert!(team.step(), "lockstep stalled at tick {k}");
        sim.step();
    }
    // The robots turned: a unicycle cannot move sideways.
    let turned =
        sim.world().headings().iter().zip(&short.start_headings).filter(|(a, b)| (*a - *b).abs() > 0.1).count();
    assert!(turned >= 3, "{:?}", sim.world().headings());
}

/// A shipped ROS 2 mission as it is (unicycles, `[robots] kind = "ros2"`, `[safety]`).
fn ros2_mission(file: &str) -> Mission {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions").join(file);
    let m = Mission::load(&path).unwrap();
    assert!(m.robots.is_some(), "{file} is a ROS 2 mission");
    m
}

/// Every record of a run: positions and headings, bit for bit.
type Rows = Vec<(Vec<mission::law::Vec3>, Vec<f64>)>;

/// Runs `team` to its end: every record and the summary.
fn records(team: &mut Team) -> (Rows, sim_world::summary::Summary) {
    let mut rows = Vec::new();
    loop {
        while let Some(o) = team.poll_output() {
            match o {
                Output::Record(r) => rows.push((r.q.clone(), r.headings.clone())),
                Output::Done(s) => return (rows, *s),
                _ => {}
            }
        }
        team.step();
    }
}

/// Issue 33: `mission simulate` of a ROS 2 mission runs the ROS 2 path in memory — each robot's
/// odometry as CDR with its attachment from the simulated fleet to its agent's port, the
/// agents' velocity samples back through the fleet — free-running, as the robots run, and the
/// same run twice.
#[test]
fn the_turtlebots_take_the_ros2_path_in_memory_and_reach_the_hexagon_reproducibly() {
    let m = ros2_mission("turtlebots.toml");
    assert_eq!(Simulation::new(&m).unwrap().mode(), sim_world::summary::Mode::FreeRunning);
    let mut team = Team::new(&m, false).unwrap();
    for i in 0..m.n() as u32 {
        assert!(team.robot(i).unwrap().port().is_some(), "robot {i}'s agent has no ROS 2 port");
    }
    let (rows, s) = records(&mut team);
    assert!(s.converged && s.contacts == Some(0), "{s:?}");
    // The world sensed the robots only through the fleet's pose samples, and took their
    // commands only from their velocity samples: none was refused.
    let refused = &s.messages.dropped_by_reason;
    assert!(refused.keys().all(|r| !r.starts_with("ros2")), "{refused:?}");
    let (again, s2) = records(&mut Team::new(&m, false).unwrap());
    assert!(rows == again, "two runs of one mission differ");
    assert_eq!(s.steps, s2.steps);
}

/// Issue 33: the dead man's switch, in memory and deterministic. A TurtleBot whose driver keeps
/// its last command (no watchdog would stop it) loses its agent to a `kill -9` while moving:
/// the lowest live agent publishes zeros on its velocity topic, and it stands still within a
/// period until its agent is restarted, then moves again.
#[test]
fn a_killed_agents_robot_is_stopped_by_the_dead_mans_switch_in_memory() {
    let mut m = ros2_mission("turtlebots.toml");
    m.robots.as_mut().unwrap().keep_last_command = true;
    assert_eq!(m.watchdog_s(), None, "the world itself would stop nothing");
    m.faults = faults(&["kill:2@2s", "restart:2@6s"]);
    m.world.duration_s = 12.0;
    let mut team = Team::new(&m, false).unwrap();
    let (mut traj, dt) = (Vec::new(), m.dt());
    let mut zeros_before_restart = 0;
    while !team.world().is_done() {
        team.step();
        while let Some(o) = team.poll_output() {
            if let Output::Record(r) = o {
                traj.push((r.sample.t, r.q[2]));
            }
        }
        if team.now() < 6.0 {
            zeros_before_restart = team.robot(0).unwrap().port().unwrap().zeros_switch;
        }
    }
    let at = |t: f64| traj.iter().find(|(s, _)| *s >= t - 1e-9).map(|(_, p)| *p).unwrap();
    assert!((at(2.0) - at(1.5)).norm() > 0.02, "robot 2 was not moving before the kill: the test proves nothing");
    // From a period after the kill to the restart: still, to the bit.
    let still =
        traj.iter().filter(|(t, _)| *t >= 2.0 + 2.0 * dt && *t < 6.0).map(|(_, p)| (p - at(2.0 + 2.0 * dt)).norm());
    assert_eq!(still.fold(0.0, f64::max), 0.0, "robot 2 drove on after its agent was killed");
    // Agent 0, the lowest live one, spoke for it: a zero every period of the outage.
    let periods = (4.0 / dt) as u64;
    assert!(zeros_before_restart + 2 >= periods && zeros_before_restart <= periods + 2, "{zeros_before_restart} zeros");
    assert!((at(11.0) - at(6.0)).norm() > 0.01, "robot 2 never moved again");
    let after = team.robot(0).unwrap().port().unwrap().zeros_switch;
    assert!(after <= zeros_before_restart + 2, "the switch went on speaking after the restart: {after}");
}

/// Issue 33, item 4: prediction reaches ROS 2 robots. The in-process bus delays every sample
/// by 0.2 s (the odometry on its way to the agents, their commands on the way back, the
/// agents' broadcasts): with no world to say which command the robot held, each port measures
/// the loop from the odometry's stamps, and `predict = "full"` reaches the hexagon within twice
/// the time it takes without latency, where the plain law does not reach it at all.
#[test]
fn prediction_reaches_ros2_robots_over_a_slow_bus() {
    let base = ros2_mission("turtlebots.toml");
    let reached = |latency: f64, mode: mission::Predict| {
        let mut m = base.clone();
        m.prediction.mode = mode;
        let mut team = match latency > 0.0 {
            true => Team::with_bus_delay(&m, false, latency, 0.0, 7).unwrap(),
            false => Team::new(&m, false).unwrap(),
        };
        let (_, s) = records(&mut team);
        assert_eq!(s.contacts, Some(0), "{s:?}");
        s.targets[0].time_s
    };
    let quick = reached(0.0, mission::Predict::None).expect("reached without latency");
    let full = reached(0.2, mission::Predict::Full);
    assert!(full.is_some_and(|t| t <= 2.0 * quick), "full prediction at 0.2 s each way: {full:?} against {quick} s");
    let plain = reached(0.2, mission::Predict::None);
    assert!(
        plain.is_none(),
        "the plain law reached the hexagon at 0.2 s each way ({plain:?}): the test proves nothing"
    );
}

/// Issue 33: a silent odometry, in memory. Six TurtleBots, robot 5's odometry never starts
/// (its driver failed to boot) while its agent runs. Its token says it is there, its pose
/// never comes: the others wait for it a bounded time (`PLACE_WAIT_STALES` × `stale_after`,
/// the safety filter's rule for a robot it cannot place), then form a team of five and reach
/// their own places of the target. Robot 5 never moves: its agent has nothing to steer by.
#[test]
fn a_robot_whose_odometry_never_starts_is_left_out_and_the_five_reach_their_places() {
    let mut m = ros2_mission("turtlebots.toml");
    m.world.duration_s = 40.0;
    let mut team = Team::with_silent_odometry(&m, &[5]).unwrap();
    let start5 = team.world().world().positions()[5];
    let five = [0u32, 1, 2, 3, 4];
    let (f, target) = (m.formation(), m.targets[0].target);
    let size = f.rms_radius() * target.scale;
    let placed = |team: &Team| {
        five.iter().all(|&i| {
            (team.world().world().positions()[i as usize] - f.target_position(&target, i as usize)).norm() < 0.05 * size
        })
    };
    let mut reached_at = None;
    while !team.world().is_done() && reached_at.is_none() {
        team.step();
        while team.poll_output().is_some() {}
        if placed(&team) {
            reached_at = Some(team.now());
        }
    }
    let t = reached_at.expect("the five never reached their places: a robot nobody can place held the team still");
    let wait = agent::core::PLACE_WAIT_STALES * m.stale_after_s();
    eprintln!("the five reached their places at {t} s");
    assert!(t > wait, "reached at {t} s, before the {wait} s wait for robot 5's pose: the test proves nothing");
    for &i in &five {
        let a = team.agent(i).unwrap();
        assert_eq!(a.core().members(), five, "agent {i}'s team");
        assert!(a.core().safety_stats().waiting > 0, "agent {i} never waited for robot 5's pose");
    }
    assert_eq!(team.world().world().positions()[5], start5, "robot 5 moved with no pose to steer by");
}

/// Issue 33: forged poses on a ROS 2 robot's odometry topic, in memory. From 2 s on, a hostile
/// publisher sends robot 2's agent a broken sample every period — a truncated CDR, a payload
/// with a wrong encapsulation header, a pose at a non-finite position. The port refuses each,
/// counted by reason, and the run is the same, bit for bit, as the run without them.
#[test]
fn forged_poses_on_a_ros2_robots_topic_are_refused_and_change_nothing() {
    use mission::ros2::{PoseType, RobotPose};
    let m = ros2_mission("turtlebots.toml");
    let (clean, _) = records(&mut Team::new(&m, false).unwrap());
    let good = |x: f64| {
        let p = RobotPose {
            position: mission::law::Vec3::new(x, 0.3, 0.0),
            yaw: 0.5,
            stamp_ns: 1,
            linear: 0.0,
            angular: 0.0,
        };
        PoseType::Odometry.encode(&p, 1, mission::ros2::ODOM_FRAME, mission::ros2::BASE_FRAME)
    };
    let truncated = good(1.0)[..20].to_vec();
    let mut wrong_header = good(1.0);
    wrong_header[1] = 0x07;
    let not_finite = good(f64::NAN);
    let mut team = Team::new(&m, false).unwrap();
    let (mut rows, mut forged, mut next) = (Vec::new(), 0u64, 2.0);
    let summary = loop {
        let mut done = None;
        while let Some(o) = team.poll_output() {
            match o {
                Output::Record(r) => rows.push((r.q.clone(), r.headings.clone())),
                Output::Done(s) => done = Some(*s),
                _ => {}
            }
        }
        if let Some(s) = done {
            break s;
        }
        if team.now() >= next {
            for p in [&truncated, &wrong_header, &not_finite] {
                team.forge_pose(2, p.clone());
                forged += 1;
            }
            next += m.dt();
        }
        team.step();
    };
    assert!(forged >= 3 * 20, "only {forged} forgeries sent");
    assert!(summary.converged, "{summary:?}");
    assert!(rows == clean, "the forgeries changed the run");
    let refused = team.agent(2).unwrap().dropped_by_reason();
    for reason in ["ros2-cdr", "ros2-encapsulation", "ros2-not-finite"] {
        assert!(refused.get(reason).is_some_and(|&n| n >= forged / 3), "{reason}: {refused:?}");
    }
}
