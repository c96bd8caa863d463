//! The wire decoders on arbitrary and mutated bytes: they never panic, and what they accept is
//! always valid (finite, in range, of the right team). Run with more cases by setting
//! `PROPTEST_CASES=100000 cargo test -p mission --test wire_fuzz`.

use mission::wire::{self, Body, Counters, WireError, WireTarget};
use proptest::prelude::*;

const TEAM: &str = "fuzz-team";
const N: usize = 6;

fn valid_bodies() -> Vec<Body> {
    vec![
        Body::Sensed {
            id: 2,
            epoch: 1,
            tick: 7,
            t: 0.07,
            pos: [1.0, -2.0, 0.0],
            target: 0,
            goal: GOAL,
            lockstep: true,
            members: vec![0, 2, 5].into(),
            held: Some(3),
            silent: vec![5],
        },
        Body::Pose { id: 5, epoch: 1, tick: 1, pos: [0.5, 0.25, 3.0], vel: [0.3, -0.2, 0.1], ahead: 41 },
        Body::Command { id: 0, epoch: 1, tick: 99, vel: [0.1, 0.2, -0.3] },
        Body::Event { id: 1, unix_ms: 5, event: mission::event::Event::HoldTooFewLive { members: vec![0, 1] } },
        Body::Stats {
            id: 3,
            counters: Counters { sent: 1, received: 2, dropped: 3, delayed: 4 },
            dropped_by_reason: Default::default(),
        },
        Body::Mission { toml: "name = \"x\"".into() },
        Body::Retarget { nonce: 7, goal: GOAL },
        Body::Retargeted { epoch: 1, nonce: 7, index: 1, tick: 8, t: 0.08, goal: GOAL },
        Body::Frame(Box::new(wire::Frame {
            epoch: 1,
            tick: 8,
            t: 0.08,
            target: 1,
            goal: GOAL,
            live: vec![0, 1],
            stopped: vec![2],
            inside: false,
            q: vec![[0.0, 1.0, 0.0]; N],
            metrics: [0.1, 0.2, 0.3, 0.4],
            headings: vec![0.5; N],
            min_gap: Some(-0.01),
            touching: vec![[0, 2]],
        })),
    ]
}

const GOAL: WireTarget =
    WireTarget { centroid: [1.0, 2.0, 0.0], theta: 0.5, axis: [0.0, 0.0, 1.0], scale: 1.5, hold_s: 0.0 };

fn goal_ok(g: &WireTarget) {
    assert!(g.check().is_ok(), "{g:?}");
}

/// What an accepted message must satisfy, whatever bytes produced it.
fn assert_trustworthy(b: &Body) {
    let finite = |p: &[f64; 3]| p.iter().all(|x| x.is_finite());
    match b {
        Body::Sensed { id, pos, t, members, goal, silent, .. } => {
            assert!(silent.iter().all(|s| members.contains(s)));
            goal_ok(goal);
            assert!((*id as usize) < N && finite(pos) && t.is_finite());
            assert!(members.iter().all(|m| (*m as usize) < N));
        }
        Body::Pose { id, pos, vel, .. } => {
            assert!((*id as usize) < N && finite(pos) && finite(vel));
            assert!(vel.iter().map(|v| v * v).sum::<f64>().sqrt() <= wire::MAX_PLAUSIBLE_SPEED);
        }
        Body::Command { id, vel, .. } => {
            assert!((*id as usize) < N && finite(vel));
            assert!(vel.iter().map(|v| v * v).sum::<f64>().sqrt() <= wire::MAX_PLAUSIBLE_SPEED);
        }
        Body::Event { id, .. } | Body::Stats { id, .. } => assert!((*id as usize) < N),
        Body::Mission { .. } | Body::Log { .. } => {}
        Body::Retarget { goal, .. } | Body::Retargeted { goal, .. } | Body::Switch { goal, .. } => goal_ok(goal),
        Body::Frame(f) => {
            let wire::Frame { goal, q, live, stopped, metrics, headings, min_gap, touching, .. } = &**f;
            goal_ok(goal);
            assert!(q.len() == N && q.iter().all(finite) && metrics.iter().all(|x| x.is_finite()));
            assert!(live.iter().chain(stopped).chain(touching.iter().flatten()).all(|&i| (i as usize) < N));
            assert!(
                (headings.is_empty() || headings.len() == N) && headings.iter().chain(min_gap).all(|x| x.is_finite())
            );
            assert!(touching.iter().all(|[a, b]| a < b));
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(2000),
        ..ProptestConfig::default()
    })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        if let Ok(b) = wire::decode(&bytes, TEAM, N) {
            assert_trustworthy(&b);
        }
    }

    #[test]
    fn mutated_valid_messages_never_panic(which in 0usize..9, flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6), cut in any::<usize>()) {
        let mut bytes = wire::encode(TEAM, &valid_bodies()[which]);
        for (at, x) in flips {
            let i = at % bytes.len();
            bytes[i] ^= x;
        }
        let len = bytes.len();
        bytes.truncate(1 + cut % len);
        if let Ok(b) = wire::decode(&bytes, TEAM, N) {
            assert_trustworthy(&b);
        }
    }

    #[test]
    fn any_finite_pose_in_range_round_trips(id in 0u32..6, tick in any::<u64>(), x in -1e5f64..1e5, y in -1e5f64..1e5, z in -1e5f64..1e5, v in -500f64..500.0, ahead in any::<u32>()) {
        let b = Body::Pose { id, epoch: tick ^ 1, tick, pos: [x, y, z], vel: [v, -v / 2.0, 0.0], ahead };
        prop_assert_eq!(wire::decode(&wire::encode(TEAM, &b), TEAM, N), Ok(b));
    }

    /// Version 5's fields: any `held` stamp round-trips; a pose's velocity is checked as a
    /// command's is.
    #[test]
    fn version_5_fields_round_trip_and_a_pose_velocity_is_checked(held in proptest::option::of(any::<u64>()), fast in 1001f64..1e9, bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY)]) {
        let b = Body::Sensed { id: 1, epoch: 2, tick: 3, t: 0.03, pos: [0.0; 3], target: 0, goal: GOAL, lockstep: false, members: Default::default(), held, silent: vec![] };
        prop_assert_eq!(wire::decode(&wire::encode(TEAM, &b), TEAM, N), Ok(b));
        let p = |vel| wire::encode(TEAM, &Body::Pose { id: 1, epoch: 1, tick: 0, pos: [0.0; 3], vel, ahead: 0 });
        prop_assert!(matches!(wire::decode(&p([fast, 0.0, 0.0]), TEAM, N), Err(WireError::Implausible(_))));
        prop_assert_eq!(wire::decode(&p([0.0, bad, 0.0]), TEAM, N), Err(WireError::NotFinite));
    }

    #[test]
    fn out_of_range_ids_and_non_finite_numbers_are_refused(id in 6u32.., bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]) {
        let far = wire::encode(TEAM, &Body::Pose { id, epoch: 1, tick: 0, pos: [0.0; 3], vel: [0.0; 3], ahead: 0 });
        prop_assert!(matches!(wire::decode(&far, TEAM, N), Err(WireError::IdOutOfRange { .. })), "id {} accepted", id);
        let nan = wire::encode(TEAM, &Body::Command { id: 0, epoch: 1, tick: 0, vel: [bad, 0.0, 0.0] });
        prop_assert_eq!(wire::decode(&nan, TEAM, N), Err(WireError::NotFinite));
    }
}

#[test]
fn every_valid_body_round_trips() {
    for b in valid_bodies() {
        assert_eq!(wire::decode(&wire::encode(TEAM, &b), TEAM, N), Ok(b));
    }
}
