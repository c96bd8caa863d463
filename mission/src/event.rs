//! What happened during a run: one typed event for the agent that observes it, the world that
//! records it, the `events.jsonl` writer and the fault report that reads it back.
//!
//! A line of `events.jsonl` is an [`EventRecord`]:
//! `{"t": 1.23, "unix_ms": …, "source": "agent", "id": 3, "kind": "membership", "detail": {…}}`,
//! where `kind` and `detail` are the [`Event`]'s tag and fields (kebab-case kinds). Agents send
//! their events to the world in the wire's `Event` body, stamped with their own clock.

use serde::{Deserialize, Serialize};

use crate::goal::WireTarget;
use crate::spec::FaultKind;

/// Something an agent, the world or `mission run` observed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "detail", rename_all = "kebab-case")]
pub enum Event {
    // ---- observed by an agent
    /// The live sub-team this agent computes with changed (`t_agent`: its own clock, s).
    Membership { members: Vec<u32>, joined: Vec<u32>, left: Vec<u32>, t_agent: f64 },
    /// The live sub-shape is not of full rank: the affine term U_G is dropped (logged once).
    AffineDropped { members: Vec<u32>, why: String },
    /// The agent moves its robot again.
    Moving { members: Vec<u32> },
    /// Holding still: no fresh sensing from the world.
    HoldNoSensing { members: Vec<u32> },
    /// Holding still: fewer than 2 live robots.
    HoldTooFewLive { members: Vec<u32> },
    /// Holding still: the live sub-shape is degenerate.
    HoldDegenerateSubShape { members: Vec<u32> },
    /// The agent saw the world's liveliness token appear.
    WorldUp {},
    /// The agent saw the world's liveliness token vanish.
    WorldDown {},
    /// The agent of a ROS 2 robot switched to `goal`, announced for grid tick `tick`, at its
    /// sensing of grid tick `at_tick` (issue 34: `mission::switch`; later than `tick` when the
    /// announcement came late); `nonce` and `by` name the switch, so the agents' events of one
    /// switch can be told from another's.
    GoalSwitch { tick: u64, at_tick: u64, nonce: u64, by: RetargetBy, goal: WireTarget },

    // ---- observed by the world
    /// The world process started (fresh or resumed).
    WorldStart { lockstep: bool },
    /// The world continued from a checkpoint at tick `k`.
    WorldResumed { k: u64, outage_upper_bound_s: f64 },
    /// A robot's liveliness token appeared.
    AgentUp {},
    /// A robot's liveliness token vanished.
    AgentDown {},
    /// The watchdog stopped a robot whose last command was `command_age_s` old.
    WatchdogStop { command_age_s: f64 },
    /// Fresh commands came again for a robot the watchdog had stopped.
    WatchdogResume {},
    /// The robots the world counts as live changed.
    LiveSet { live: Vec<u32> },
    /// The live sub-team entered the tolerance of the active target.
    FormationIn { live: Vec<u32>, target: usize },
    /// The live sub-team left it.
    FormationOut { live: Vec<u32>, target: usize },
    /// Target `target` counted as reached (after its hold).
    TargetReached { target: usize },
    /// The active target became `target` (its index in the run's target list, which a
    /// retarget extends) from tick `tick` on, for the world and every agent alike: the goal is
    /// carried in each tick's sensing. `by` says who asked: the mission's `[[retarget]]`
    /// schedule or an operator's `mission target` (whose request `nonce` it answers).
    Retarget { target: usize, tick: u64, by: RetargetBy, nonce: u64, goal: WireTarget },
    /// The run ended.
    WorldEnd { converged: bool, interrupted: bool },
    /// The bodies of robots `a` < `b` began to overlap, `depth` m deep (measured from the true
    /// positions at the physics rate; issue 31). The record's `t` is the tick it happened in.
    Contact { a: u32, b: u32, depth: f64 },
    /// Robots `a` and `b` parted again; `depth` is the deepest their overlap got.
    Parted { a: u32, b: u32, depth: f64 },

    // ---- applied by `mission run` (or the simulator's fault schedule)
    /// A fault of the schedule was applied (`at_s`: its time in the schedule, simulated
    /// seconds; the record's `t` says when it was applied).
    Fault { action: FaultKind, at_s: f64 },
}

impl Event {
    /// The event's kind as written in `events.jsonl` (`hold-no-sensing`, …).
    pub fn kind(&self) -> String {
        match serde_json::to_value(self) {
            Ok(serde_json::Value::Object(m)) => m.get("kind").and_then(|k| k.as_str()).unwrap_or("?").to_string(),
            _ => "?".into(),
        }
    }

    /// Logs the event on one line, `kind="…" detail={…}` (the form people grep a log for).
    pub fn log(&self, source: Source, id: Option<u32>) {
        let v = serde_json::to_value(self).unwrap_or_default();
        let kind = v.get("kind").and_then(|k| k.as_str()).unwrap_or("?");
        let detail = v.get("detail").cloned().unwrap_or_default();
        tracing::info!(source = ?source, ?id, kind, %detail, "event");
    }

    /// Whether this is an event an agent observes (the only kinds the world takes from the
    /// network: an agent cannot speak for the world).
    pub fn is_agents(&self) -> bool {
        matches!(
            self,
            Event::Membership { .. }
                | Event::AffineDropped { .. }
                | Event::Moving { .. }
                | Event::HoldNoSensing { .. }
                | Event::HoldTooFewLive { .. }
                | Event::HoldDegenerateSubShape { .. }
                | Event::WorldUp {}
                | Event::WorldDown {}
                | Event::GoalSwitch { .. }
        )
    }

    /// The robot ids an agent's event names (its member lists), for validation.
    pub fn ids(&self) -> impl Iterator<Item = u32> + '_ {
        let lists: [&[u32]; 3] = match self {
            Event::Membership { members, joined, left, .. } => [members, joined, left],
            Event::AffineDropped { members, .. }
            | Event::Moving { members }
            | Event::HoldNoSensing { members }
            | Event::HoldTooFewLive { members }
            | Event::HoldDegenerateSubShape { members } => [members, &[], &[]],
            _ => [&[], &[], &[]],
        };
        lists.into_iter().flatten().copied()
    }
}

/// Who asked for a retarget.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RetargetBy {
    /// The mission file's `[[retarget]]` schedule.
    Schedule,
    /// `mission target` (the operator).
    Operator,
    /// A `geometry_msgs/msg/PoseStamped` on a ROS 2 team's goal topic (RViz2's "2D Goal
    /// Pose", issue 34).
    GoalTopic,
}

/// Who observed an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    World,
    Agent,
    /// `mission run`, which applies the fault schedule to processes with signals.
    MissionRun,
    /// The in-process team of `mission simulate`, which applies the fault schedule itself.
    Simulator,
}

/// One line of `events.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// Simulated time when the world recorded it (for a fault, when it was applied).
    pub t: Option<f64>,
    /// When the observer saw it: ms since the Unix epoch on the observer's clock.
    pub unix_ms: u64,
    pub source: Source,
    /// The robot it is about (or, for an agent's event, the agent that saw it).
    pub id: Option<u32>,
    #[serde(flatten)]
    pub event: Event,
}

impl EventRecord {
    /// The line as written to `events.jsonl` (with its newline).
    pub fn to_line(&self) -> String {
        let mut s = serde_json::to_string(self).expect("events serialise");
        s.push('\n');
        s
    }

    /// Reads every whole line of an `events.jsonl` text; lines that do not parse (a torn last
    /// line, another version's kind) are skipped and counted.
    pub fn parse_lines(text: &str) -> (Vec<EventRecord>, usize) {
        let mut bad = 0;
        let evs = text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .filter_map(|l| serde_json::from_str(l).map_err(|_| bad += 1).ok())
            .collect();
        (evs, bad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_format_is_the_documented_one_and_reads_back() {
        let r = EventRecord {
            t: Some(1.5),
            unix_ms: 7,
            source: Source::Agent,
            id: Some(3),
            event: Event::Membership { members: vec![0, 3], joined: vec![], left: vec![1], t_agent: 0.25 },
        };
        let line = r.to_line();
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["kind"], "membership");
        assert_eq!(v["source"], "agent");
        assert_eq!(v["detail"]["left"], serde_json::json!([1]));
        let w = EventRecord { t: None, unix_ms: 1, source: Source::World, id: None, event: Event::WorldDown {} };
        assert_eq!(serde_json::to_value(&w).unwrap()["detail"], serde_json::json!({}));
        assert_eq!(r.event.kind(), "membership");
        assert_eq!(Event::HoldNoSensing { members: vec![] }.kind(), "hold-no-sensing");
        let (back, bad) = EventRecord::parse_lines(&format!("{line}{}{{\"torn", w.to_line()));
        assert_eq!(back, vec![r, w]);
        assert_eq!(bad, 1);
    }
}
