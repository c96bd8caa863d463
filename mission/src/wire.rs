//! The wire format: every message robots and the world exchange, and the only types here that
//! derive the serialisation traits.
//!
//! A message is `version: u16` then an [`Envelope`] (team name and [`Body`]), encoded with
//! bincode 2 (standard configuration: little-endian varints). The version is decoded on its own
//! first, so a peer speaking another version is recognised as such, not as garbage. Anyone can
//! publish on a key: [`decode`] checks the version, the team, the robot id against the mission
//! and that every number is finite, and the receiver drops (and counts) what fails.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::event::{Event, EventRecord, RetargetBy};
pub use crate::goal::{from_wire, to_wire, WireTarget};
use crate::law::Vec3;
use crate::spec::limits;

/// The protocol version this build speaks. Bump it on any change of [`Envelope`] or [`Body`].
pub const WIRE_VERSION: u16 = 6;

/// A shared list of ids as serde sees a `Vec<u32>`: the same bytes on the wire.
mod shared_ids {
    use std::sync::Arc;

    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(ids: &Arc<[u32]>, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(ids.iter())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Arc<[u32]>, D::Error> {
        Vec::<u32>::deserialize(d).map(Arc::from)
    }
}

/// Commands faster than this (m/s) are implausible and dropped: the missions' speed bound,
/// [`limits::MAX_SPEED`] (which says how it was chosen).
pub const MAX_PLAUSIBLE_SPEED: f64 = limits::MAX_SPEED;

/// Positions farther than this from the origin (m) are implausible and dropped: the missions'
/// coordinate bound, [`limits::MAX_COORD_M`].
pub const MAX_PLAUSIBLE_COORD: f64 = limits::MAX_COORD_M;

/// A message with its team namespace.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    pub team: String,
    pub body: Body,
}

/// What a message says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Body {
    /// World → robot `id`: its sensed position at world tick `tick` (sim time `t`), the active
    /// target, and (lockstep) the robots the world counts as live, in id order. `epoch` names
    /// the world's incarnation (a resumed world is a new one): ticks are compared only within
    /// an epoch, so a resumed world's ticks, which restart at its checkpoint, are not taken for
    /// old ones, and a forged tick cannot outlive the epoch it was forged in. Version 3.
    /// `goal` is the active target itself (version 4): the agents steer by what the world
    /// says this tick, so a retarget takes effect for everyone at the tick the world chose,
    /// whatever the order in which other messages arrive. `held` (version 5) is the tick of
    /// this robot's command the world held when it sensed (none yet: `None`): the loop's delay
    /// in the world's own ticks, for the agents' prediction (`agent::predict`). `silent`
    /// (version 6, issue 32): the members whose pose of this tick will not come — robots the
    /// schedule hung, which a lockstep team keeps, with their last pose, until `stale_after`
    /// of simulated time has passed, as free-running peers do; a lockstep agent does not wait
    /// for them.
    Sensed {
        id: u32,
        epoch: u64,
        tick: u64,
        t: f64,
        pos: [f64; 3],
        target: u32,
        goal: WireTarget,
        lockstep: bool,
        /// Shared, not copied: one list for the N sensings of a tick (the world's, and each
        /// agent's as long as it is the same; issue 35). On the wire, a sequence as before.
        #[serde(with = "shared_ids")]
        members: Arc<[u32]>,
        held: Option<u64>,
        silent: Vec<u32>,
    },
    /// Robot `id` → team: its position as sensed at world tick `tick` of world epoch `epoch`.
    /// Version 5, for the peers' prediction (`agent::predict`): `vel`, the command it sent
    /// last, and `ahead`: with `predict = "full"` the position is the robot's own prediction for
    /// tick `tick + ahead`, when that command starts acting (0: as sensed).
    Pose { id: u32, epoch: u64, tick: u64, pos: [f64; 3], vel: [f64; 3], ahead: u32 },
    /// Robot `id` → world: its velocity command computed from its sensing of tick `tick` of
    /// world epoch `epoch`.
    Command { id: u32, epoch: u64, tick: u64, vel: [f64; 3] },
    /// Robot `id` → world: something the robot observed (membership change, hold, …), stamped
    /// with the robot's own clock (ms since the Unix epoch). Version 2 (version 1 carried the
    /// event as a kind string and a JSON text).
    Event {
        id: u32,
        unix_ms: u64,
        #[serde(with = "event_as_json")]
        event: Event,
    },
    /// Robot `id` → world: its message counters so far, and the messages it dropped by reason
    /// (at most [`MAX_REASONS`] reasons, each name at most [`MAX_REASON_LEN`] bytes). Version 3.
    Stats { id: u32, counters: Counters, dropped_by_reason: BTreeMap<String, u64> },
    /// World → robot (query reply): the mission file's text.
    Mission { toml: String },
    /// Operator → world, on `target` (`mission target`): switch to `goal` as soon as you can.
    /// `nonce` is echoed in the world's [`Body::Retargeted`], so the operator knows its own.
    Retarget { nonce: u64, goal: WireTarget },
    /// World → anyone, on `target/now`: target `index` is active from tick `tick` (sim time
    /// `t`) of epoch `epoch`; `nonce` is the operator request it answers (0: the schedule).
    Retargeted { epoch: u64, nonce: u64, index: u32, tick: u64, t: f64, goal: WireTarget },
    /// World → observers, on `frame` (a few per second, for `mission view`): tick `tick`'s true
    /// positions `q` (one per robot), the active target, who is live and who the watchdog
    /// stopped, and the sample's errors γ, ‖e_0‖, e_θ, e_s (`metrics`, in that order).
    /// Version 6, for robots with bodies (issue 31): unicycles' `headings` (empty for
    /// holonomic robots: a body's centre is `mission::safety::centres`'), the smallest
    /// body-to-body gap since the previous frame (`min_gap`; none for point robots) and the
    /// pairs `a < b` in contact now.
    /// Boxed: the largest message by far, and the rarest; the others stay small to move.
    Frame(Box<Frame>),
    /// World → observers, on `log`: a line the world wrote to `events.jsonl`.
    Log {
        #[serde(with = "record_as_json")]
        record: EventRecord,
    },
    /// World → the agents of ROS 2 robots, on `goal` (issue 34, `mission::switch`): `goal` is
    /// the active target from tick `tick` of the Unix clock's grid; announced ahead of it and
    /// re-announced for the rest of the run. `nonce` and `by` name the switch.
    Switch { tick: u64, nonce: u64, by: RetargetBy, goal: WireTarget },
}

/// A [`Body::Frame`]'s content (bincode encodes it exactly as the variant's fields).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    pub epoch: u64,
    pub tick: u64,
    pub t: f64,
    pub target: u32,
    pub goal: WireTarget,
    pub live: Vec<u32>,
    pub stopped: Vec<u32>,
    pub inside: bool,
    pub q: Vec<[f64; 3]>,
    pub metrics: [f64; 4],
    pub headings: Vec<f64>,
    pub min_gap: Option<f64>,
    pub touching: Vec<[u32; 2]>,
}

/// The check of a decoded target is the wire's, beside the other checks of a message (the
/// type itself is in `goal`, which `event` can import).
impl WireTarget {
    /// Finite, a centroid within [`MAX_PLAUSIBLE_COORD`], a unit axis, a scale in (0, 10⁶]
    /// and a hold in [0, 10⁶] s: the bounds a mission file's targets have.
    pub fn check(&self) -> Result<(), WireError> {
        check_pos(&self.centroid)?;
        let all = [self.theta, self.scale, self.hold_s].into_iter().chain(self.axis);
        if !all.clone().all(f64::is_finite) {
            return Err(WireError::NotFinite);
        }
        if (from_wire(self.axis).norm() - 1.0).abs() > 1e-9 {
            return Err(WireError::Implausible("target axis not a unit vector"));
        }
        if !(self.scale > 0.0 && self.scale <= limits::MAX_SCALE) {
            return Err(WireError::Implausible("target scale out of range"));
        }
        if !(0.0..=limits::MAX_DURATION_S).contains(&self.hold_s) || self.theta.abs() > 1e3 {
            return Err(WireError::Implausible("target hold or angle out of range"));
        }
        Ok(())
    }
}

/// The records' event line travels as its JSON text, like [`Body::Event`]'s event.
mod record_as_json {
    use serde::{de::Error as _, Deserialize, Deserializer, Serializer};

    use crate::event::EventRecord;

    pub fn serialize<S: Serializer>(e: &EventRecord, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&serde_json::to_string(e).map_err(serde::ser::Error::custom)?)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<EventRecord, D::Error> {
        let text = String::deserialize(d)?;
        serde_json::from_str(&text).map_err(D::Error::custom)
    }
}

/// An [`Event`] travels as its JSON text (the `events.jsonl` form): bincode cannot carry the
/// tagged representation, and one form of the event is better than two.
mod event_as_json {
    use serde::{de::Error as _, Deserialize, Deserializer, Serializer};

    use crate::event::Event;

    pub fn serialize<S: Serializer>(e: &Event, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&serde_json::to_string(e).map_err(serde::ser::Error::custom)?)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Event, D::Error> {
        let text = String::deserialize(d)?;
        serde_json::from_str(&text).map_err(D::Error::custom)
    }
}

/// The most refusal reasons a stats report may carry, and the longest name of one: every
/// reason this build counts is a short fixed name; anything larger is a forgery.
pub const MAX_REASONS: usize = 32;
pub const MAX_REASON_LEN: usize = 40;

/// The largest event an agent may report (bytes of its JSON text): a membership change of a
/// 1 000-robot team lists ~10 kB of ids; a forged event cannot fill the records faster than
/// this times the world's event rate limit.
pub const MAX_EVENT_BYTES: usize = 16 * 1024;

/// Message counters of one process.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    pub sent: u64,
    pub received: u64,
    /// Dropped: failed to decode or validate, or lost by the emulated network.
    pub dropped: u64,
    /// Held back by the emulated network delay.
    pub delayed: u64,
}

/// Why a message was dropped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error("message does not decode: {0}")]
    Decode(String),
    #[error("wire version {got}, this build speaks {WIRE_VERSION}")]
    Version { got: u16 },
    #[error("message of team {got:?}")]
    Team { got: String },
    #[error("robot id {id} outside the mission's 0..{n}")]
    IdOutOfRange { id: u32, n: usize },
    #[error("non-finite number in message")]
    NotFinite,
    #[error("implausible value in message: {0}")]
    Implausible(&'static str),
    #[error("message id {body} does not match its key's id {key}")]
    KeyMismatch { key: u32, body: u32 },
}

impl WireError {
    /// A short stable name for counters.
    pub fn reason(&self) -> &'static str {
        match self {
            WireError::Decode(_) => "decode",
            WireError::Version { .. } => "version",
            WireError::Team { .. } => "team",
            WireError::IdOutOfRange { .. } => "id-out-of-range",
            WireError::NotFinite => "not-finite",
            WireError::Implausible(_) => "implausible",
            WireError::KeyMismatch { .. } => "key-mismatch",
        }
    }
}

/// The largest message we decode (bytes). A length prefix claiming more is refused before any
/// allocation: without this limit, one mutated byte in a string's length makes the decoder try
/// to allocate exabytes and abort the process (found by `tests/wire_fuzz.rs`). 1 MiB holds any
/// mission file with room to spare.
pub const MAX_MESSAGE_BYTES: usize = 1 << 20;

type Config = bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Varint,
    bincode::config::Limit<MAX_MESSAGE_BYTES>,
>;

fn config() -> Config {
    bincode::config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

/// Encodes a message of `team`.
pub fn encode(team: &str, body: &Body) -> Vec<u8> {
    let mut out = bincode::serde::encode_to_vec(WIRE_VERSION, config()).expect("u16 encodes");
    let env = EnvelopeRef { team, body };
    out.extend(bincode::serde::encode_to_vec(&env, config()).expect("envelope encodes"));
    out
}

#[derive(Serialize)]
struct EnvelopeRef<'a> {
    team: &'a str,
    body: &'a Body,
}

/// Decodes and validates a message for `team`, whose mission has `n` robots.
pub fn decode(bytes: &[u8], team: &str, n: usize) -> Result<Body, WireError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Decode(format!("{} bytes is over the {MAX_MESSAGE_BYTES}-byte limit", bytes.len())));
    }
    let (version, used): (u16, usize) =
        bincode::serde::decode_from_slice(bytes, config()).map_err(|e| WireError::Decode(e.to_string()))?;
    if version != WIRE_VERSION {
        return Err(WireError::Version { got: version });
    }
    let (env, used2): (Envelope, usize) =
        bincode::serde::decode_from_slice(&bytes[used..], config()).map_err(|e| WireError::Decode(e.to_string()))?;
    if used + used2 != bytes.len() {
        return Err(WireError::Decode(format!("{} trailing bytes", bytes.len() - used - used2)));
    }
    if env.team != team {
        return Err(WireError::Team { got: env.team });
    }
    validate(&env.body, n)?;
    Ok(env.body)
}

fn check_id(id: u32, n: usize) -> Result<(), WireError> {
    if (id as usize) < n {
        Ok(())
    } else {
        Err(WireError::IdOutOfRange { id, n })
    }
}

fn check_pos(p: &[f64; 3]) -> Result<(), WireError> {
    if !p.iter().all(|x| x.is_finite()) {
        return Err(WireError::NotFinite);
    }
    if p.iter().any(|x| x.abs() > MAX_PLAUSIBLE_COORD) {
        return Err(WireError::Implausible("position too far"));
    }
    Ok(())
}

fn check_vel(vel: &[f64; 3]) -> Result<(), WireError> {
    if !vel.iter().all(|x| x.is_finite()) {
        return Err(WireError::NotFinite);
    }
    if Vec3::from(*vel).norm() > MAX_PLAUSIBLE_SPEED {
        return Err(WireError::Implausible("velocity too large"));
    }
    Ok(())
}

fn validate(body: &Body, n: usize) -> Result<(), WireError> {
    match body {
        Body::Sensed { id, t, pos, members, goal, silent, .. } => {
            check_id(*id, n)?;
            check_pos(pos)?;
            goal.check()?;
            if !t.is_finite() {
                return Err(WireError::NotFinite);
            }
            if silent.iter().any(|s| !members.contains(s)) {
                return Err(WireError::Implausible("a silent robot that is no member"));
            }
            for m in members.iter() {
                check_id(*m, n)?;
            }
            if members.windows(2).any(|w| w[0] >= w[1]) {
                return Err(WireError::Implausible("members not sorted"));
            }
            Ok(())
        }
        Body::Pose { id, pos, vel, .. } => {
            check_id(*id, n)?;
            check_pos(pos)?;
            check_vel(vel)
        }
        Body::Command { id, vel, .. } => {
            check_id(*id, n)?;
            check_vel(vel)
        }
        Body::Event { id, event, .. } => {
            check_id(*id, n)?;
            if !event.is_agents() {
                return Err(WireError::Implausible("an event no agent observes"));
            }
            if serde_json::to_string(event).map_or(true, |t| t.len() > MAX_EVENT_BYTES) {
                return Err(WireError::Implausible("event too large"));
            }
            if let Event::Membership { t_agent, .. } = event {
                if !t_agent.is_finite() {
                    return Err(WireError::NotFinite);
                }
            }
            if let Event::GoalSwitch { goal, .. } = event {
                goal.check()?;
            }
            if !event.ids().all(|i| (i as usize) < n) {
                return Err(WireError::Implausible("event names a robot outside the mission"));
            }
            Ok(())
        }
        Body::Stats { id, dropped_by_reason, .. } => {
            check_id(*id, n)?;
            if dropped_by_reason.len() > MAX_REASONS || dropped_by_reason.keys().any(|r| r.len() > MAX_REASON_LEN) {
                return Err(WireError::Implausible("too many or too long refusal reasons"));
            }
            Ok(())
        }
        Body::Mission { .. } => Ok(()),
        Body::Retarget { goal, .. } => goal.check(),
        Body::Retargeted { goal, t, .. } => {
            if !t.is_finite() {
                return Err(WireError::NotFinite);
            }
            goal.check()
        }
        Body::Frame(f) => {
            let Frame { t, goal, live, stopped, q, metrics, headings, min_gap, touching, .. } = &**f;
            goal.check()?;
            let mut numbers = metrics.iter().chain(headings).chain(min_gap).chain([t]);
            if !numbers.all(|x| x.is_finite()) {
                return Err(WireError::NotFinite);
            }
            if q.len() != n || !(headings.is_empty() || headings.len() == n) {
                return Err(WireError::Implausible("frame of another team size"));
            }
            if touching.len() > n * n || touching.iter().any(|[a, b]| a >= b) {
                return Err(WireError::Implausible("frame's contacts not pairs a < b"));
            }
            q.iter().try_for_each(check_pos)?;
            live.iter().chain(stopped).chain(touching.iter().flatten()).try_for_each(|&i| check_id(i, n))
        }
        Body::Log { record } => {
            if serde_json::to_string(record).map_or(true, |t| t.len() > MAX_EVENT_BYTES) {
                return Err(WireError::Implausible("event too large"));
            }
            Ok(())
        }
        Body::Switch { goal, .. } => goal.check(),
    }
}

/// The robot id a body speaks for, if any.
pub fn body_id(body: &Body) -> Option<u32> {
    match body {
        Body::Sensed { id, .. }
        | Body::Pose { id, .. }
        | Body::Command { id, .. }
        | Body::Event { id, .. }
        | Body::Stats { id, .. } => Some(*id),
        Body::Mission { .. }
        | Body::Retarget { .. }
        | Body::Retargeted { .. }
        | Body::Frame(_)
        | Body::Log { .. }
        | Body::Switch { .. } => None,
    }
}

/// Decodes, validates, and checks that the body's id equals the id in its key (a key without
/// an id, such as `target`, takes only a body without one).
pub fn decode_for_key(bytes: &[u8], team: &str, n: usize, key_id: Option<u32>) -> Result<Body, WireError> {
    let body = decode(bytes, team, n)?;
    match (body_id(&body), key_id) {
        (Some(id), Some(key)) if id != key => Err(WireError::KeyMismatch { key, body: id }),
        (Some(id), None) => Err(WireError::KeyMismatch { key: u32::MAX, body: id }),
        _ => Ok(body),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose() -> Body {
        Body::Pose { id: 2, epoch: 1, tick: 7, pos: [1.0, -2.5, 0.0], vel: [0.0; 3], ahead: 0 }
    }

    #[test]
    fn round_trip_is_exact() {
        let b = Body::Sensed {
            id: 1,
            epoch: 1,
            tick: 9,
            t: 0.09,
            pos: [0.1 + 0.2, 1e-300, -0.0],
            target: 1,
            goal: WireTarget { centroid: [1.0, 2.0, 0.0], theta: 0.5, axis: [0.0, 0.0, 1.0], scale: 2.0, hold_s: 0.0 },
            lockstep: true,
            members: vec![0, 1, 3].into(),
            held: None,
            silent: vec![3],
        };
        assert_eq!(decode(&encode("t", &b), "t", 4).unwrap(), b);
        // A silent robot is a member the world keeps: one that is not is refused.
        let mut bad = b.clone();
        if let Body::Sensed { silent: s, .. } = &mut bad {
            s.push(2);
        }
        assert!(matches!(decode(&encode("t", &bad), "t", 4), Err(WireError::Implausible(_))));
    }

    #[test]
    fn every_bad_message_is_rejected_with_its_reason() {
        let good = encode("team", &pose());
        assert!(decode(&good, "team", 3).is_ok());
        assert!(matches!(decode(&good, "other", 3), Err(WireError::Team { .. })));
        assert!(matches!(decode(&good, "team", 2), Err(WireError::IdOutOfRange { id: 2, n: 2 })));
        assert!(matches!(decode(&good[..good.len() - 3], "team", 3), Err(WireError::Decode(_))));
        let mut trailing = good.clone();
        trailing.push(0);
        assert!(matches!(decode(&trailing, "team", 3), Err(WireError::Decode(_))));
        let mut v2 = bincode::serde::encode_to_vec(WIRE_VERSION + 1, config()).unwrap();
        v2.extend_from_slice(&good[1..]);
        assert!(matches!(decode(&v2, "team", 3), Err(WireError::Version { got }) if got == WIRE_VERSION + 1));
        let nan = encode(
            "team",
            &Body::Pose { id: 0, epoch: 1, tick: 0, pos: [f64::NAN, 0.0, 0.0], vel: [0.0; 3], ahead: 0 },
        );
        assert_eq!(decode(&nan, "team", 3), Err(WireError::NotFinite));
        let fast = encode("team", &Body::Command { id: 0, epoch: 1, tick: 0, vel: [1e9, 0.0, 0.0] });
        assert!(matches!(decode(&fast, "team", 3), Err(WireError::Implausible(_))));
        assert!(matches!(decode_for_key(&good, "team", 3, Some(1)), Err(WireError::KeyMismatch { key: 1, body: 2 })));
        assert!(decode(&[], "team", 3).is_err());
        let forged = encode(
            "team",
            &Body::Event { id: 1, unix_ms: 0, event: Event::WorldEnd { converged: true, interrupted: false } },
        );
        assert!(matches!(decode(&forged, "team", 3), Err(WireError::Implausible(_))));
    }

    #[test]
    fn typed_events_round_trip_through_bincode() {
        for event in [
            Event::Membership { members: vec![0, 2], joined: vec![2], left: vec![], t_agent: 1.5 },
            Event::WorldDown {},
            Event::HoldTooFewLive { members: vec![1] },
        ] {
            let b = Body::Event { id: 1, unix_ms: 99, event };
            assert_eq!(decode(&encode("t", &b), "t", 3).unwrap(), b);
        }
    }
}
