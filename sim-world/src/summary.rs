//! `summary.json` and the status line: the typed contract between the world (which alone writes
//! them) and `mission run`, `mission bench` and the experiments (which read them back).

use std::collections::BTreeMap;

use mission::event::{Event, EventRecord, Source};
use mission::law::Metrics;
use mission::wire::Counters;
use mission::FaultSpec;
use mission::{FaultAction, FaultKind};
use serde::{Deserialize, Serialize};

use crate::reach::{Sample, TargetOutcome};

/// How a run was computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The closed form Q_{k+1} = Q_k + dt · U(Q_k) in one process.
    Ideal,
    /// Tick k is integrated once every live robot's tick-k command is in.
    Lockstep,
    /// Every process on its own clock, as robots are.
    FreeRunning,
}

/// The final errors of a run.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FinalErrors {
    pub gamma: f64,
    pub e0: f64,
    pub e_theta: f64,
    pub e_s: f64,
}

impl From<&Metrics> for FinalErrors {
    fn from(m: &Metrics) -> Self {
        FinalErrors { gamma: m.gamma, e0: m.e_0.norm(), e_theta: m.e_theta, e_s: m.e_s }
    }
}

/// The world's message counters for `summary.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WorldStats {
    pub counters: Counters,
    /// Dropped messages by reason.
    pub dropped_by_reason: BTreeMap<String, u64>,
    /// The latest counters each agent reported.
    pub agents: BTreeMap<u32, Counters>,
    /// The messages each agent dropped, by reason, as it last reported them (the agent's own
    /// claim: anyone can publish on its stats key, and a forged report lasts until its next).
    #[serde(default)]
    pub agents_dropped_by_reason: BTreeMap<u32, BTreeMap<String, u64>>,
}

/// A period during which the world process was down.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Outage {
    /// The last checkpoint before the crash (ms since the Unix epoch).
    pub last_checkpoint_unix_ms: u64,
    /// When the resumed world started (ms since the Unix epoch).
    pub resumed_unix_ms: u64,
    /// Upper bound of the outage (s): resume minus last checkpoint.
    pub duration_s: f64,
    /// The tick the run resumed from.
    pub resumed_at_k: u64,
}

/// Loop latency: from the world publishing a robot's sensing to that robot's command for it
/// arriving back (ms).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Latency {
    pub samples: usize,
    pub p50: Option<f64>,
    pub p99: Option<f64>,
}

impl Latency {
    /// The percentiles of `seconds`, in ms.
    pub fn of(seconds: &[f64]) -> Latency {
        let p = |q| (!seconds.is_empty()).then(|| percentile(seconds, q) * 1e3);
        Latency { samples: seconds.len(), p50: p(50.0), p99: p(99.0) }
    }
}

/// `summary.json`: one type for the simulator, the world process and `mission run`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    pub mission: String,
    pub law: String,
    pub n: usize,
    pub dim: usize,
    pub mode: Mode,
    /// Every target reached.
    pub converged: bool,
    pub interrupted: bool,
    pub targets: Vec<TargetOutcome>,
    #[serde(rename = "final")]
    pub final_errors: FinalErrors,
    pub final_live: Vec<u32>,
    /// Control ticks stepped.
    pub steps: u64,
    pub dt: f64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    /// Seconds from the world's start to its first step: the team's startup (processes up,
    /// ids claimed, every robot live), or the wait for them running out.
    #[serde(default)]
    pub startup_s: Option<f64>,
    #[serde(default)]
    pub messages: WorldStats,
    /// Periods the world process was down (crash, then `--resume`).
    #[serde(default)]
    pub outages: Vec<Outage>,
    pub loop_latency_ms: Option<Latency>,
    /// Per fault of the schedule applied, what it did (the world reads its events for it).
    #[serde(default)]
    pub faults: Vec<FaultReport>,
    /// Faults of the schedule that never fired because the run ended first.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults_not_applied: Vec<NotApplied>,
    /// How the world's network was secured (set by the networked world; absent in the
    /// in-process simulator, which has no network).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub security: Option<Security>,
    /// Robots with bodies (`[safety]`, issue 31): the smallest body-to-body gap of the run (m,
    /// negative: the deepest overlap), from the true positions at the physics rate.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_gap_m: Option<f64>,
    /// Robots with bodies: how many contacts began.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contacts: Option<u64>,
}

impl Summary {
    /// A run succeeded when every target was reached and no two bodies touched on the way.
    pub fn success(&self) -> bool {
        self.converged && self.contacts.unwrap_or(0) == 0
    }

    /// The bodies' part of a run's closing line (`min gap 0.0312 m, 0 contacts`), if they
    /// have bodies.
    pub fn contact_line(&self) -> Option<String> {
        let (gap, n) = (self.min_gap_m?, self.contacts?);
        Some(format!("min gap {gap:.4} m, {n} contact{}", if n == 1 { "" } else { "s" }))
    }
}

/// How a networked run's links were secured (README, "Security").
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Security {
    /// No credentials: anyone who reached an endpoint could read and drive the team.
    Open,
    /// Mutual TLS with the team's CA and the team's access rules (`--tls`).
    MutualTls,
}

/// A fault of the schedule that never fired.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct NotApplied {
    pub action: FaultKind,
    pub robot: Option<u32>,
    pub at_s: f64,
}

impl From<&mission::FaultSpec> for NotApplied {
    fn from(f: &mission::FaultSpec) -> NotApplied {
        NotApplied { action: f.action.kind(), robot: f.action.robot(), at_s: f.at_s }
    }
}

/// The status line the world prints (`STATUS {json}`) and `mission run` shows.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Status {
    pub t: f64,
    pub gamma: f64,
    pub e0: f64,
    pub e_theta: f64,
    pub e_s: f64,
    pub live: usize,
    pub n: usize,
    pub target: usize,
}

impl Status {
    pub fn of(s: &Sample, n: usize) -> Status {
        let m = &s.metrics;
        Status {
            t: s.t,
            gamma: m.gamma,
            e0: m.e_0.norm(),
            e_theta: m.e_theta,
            e_s: m.e_s,
            live: s.live.len(),
            n,
            target: s.target,
        }
    }
}

/// One fault's outcome in `summary.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FaultReport {
    pub action: FaultKind,
    pub robot: Option<u32>,
    pub at_s: f64,
    pub unix_ms: u64,
    /// Seconds until the first survivor noticed (membership change, or world down/up).
    pub detection_s: Option<f64>,
    /// The agent that noticed first.
    pub detected_by: Option<u32>,
    /// Seconds until the world's watchdog stopped the robot (kill, stop).
    pub watchdog_stop_s: Option<f64>,
    /// Seconds until the live sub-team was back within tolerance of its target.
    pub reformation_s: Option<f64>,
}

/// A fault as it happened: when (ms since the Unix epoch, on the clock of the events).
#[derive(Clone, Copy, Debug)]
pub struct Applied {
    pub fault: FaultSpec,
    pub unix_ms: u64,
}

/// Each fault's report, read from the run's events: when the first survivor noticed, when the
/// watchdog stopped the robot, when the live sub-team was back in formation.
pub fn fault_reports(applied: &[Applied], events: &[EventRecord]) -> Vec<FaultReport> {
    // Agents hold their events while the world is down and send them, with their own
    // timestamps, when it is back: the file is not in time order, the timestamps are.
    let mut evs: Vec<&EventRecord> = events.iter().collect();
    evs.sort_by_key(|e| e.unix_ms);
    let secs = |from: u64, to: u64| to.saturating_sub(from) as f64 / 1000.0;
    applied
        .iter()
        .map(|a| {
            let after = || evs.iter().copied().filter(move |e| e.unix_ms >= a.unix_ms);
            let by_agent = |e: &&EventRecord| e.source == Source::Agent;
            let left = |i: u32| move |e: &&EventRecord| matches!(&e.event, Event::Membership { left, .. } if left.contains(&i));
            let joined = |i: u32| {
                move |e: &&EventRecord| {
                    e.id != Some(i) && matches!(&e.event, Event::Membership { joined, .. } if joined.contains(&i))
                }
            };
            let formed = |pred: &dyn Fn(&[u32]) -> bool| {
                after().find(|e| matches!(&e.event, Event::FormationIn { live, .. } if pred(live)))
            };
            let (detect, watchdog, reform) = match a.fault.action {
                FaultAction::Kill(i) | FaultAction::Stop(i) => (
                    after().filter(by_agent).find(left(i)),
                    after().find(|e| matches!(e.event, Event::WatchdogStop { .. }) && e.id == Some(i)),
                    formed(&|live| !live.contains(&i)),
                ),
                FaultAction::Restart(i) | FaultAction::Cont(i) => {
                    (after().filter(by_agent).find(joined(i)), None, formed(&|live| live.contains(&i)))
                }
                FaultAction::KillWorld => {
                    (after().filter(by_agent).find(|e| matches!(e.event, Event::WorldDown {})), None, None)
                }
                FaultAction::ResumeWorld => (
                    after().filter(by_agent).find(|e| matches!(e.event, Event::WorldUp {})),
                    None,
                    formed(&|_| true),
                ),
            };
            FaultReport {
                action: a.fault.action.kind(),
                robot: a.fault.action.robot(),
                at_s: a.fault.at_s,
                unix_ms: a.unix_ms,
                detection_s: detect.map(|e| secs(a.unix_ms, e.unix_ms)),
                detected_by: detect.and_then(|e| e.id),
                watchdog_stop_s: watchdog.map(|e| secs(a.unix_ms, e.unix_ms)),
                reformation_s: reform.map(|e| secs(a.unix_ms, e.unix_ms)),
            }
        })
        .collect()
}

/// p-th percentile (0..=100) of `xs` by nearest rank, or NaN when empty.
pub fn percentile(xs: &[f64], p: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(unix_ms: u64, source: Source, id: Option<u32>, event: Event) -> EventRecord {
        EventRecord { t: None, unix_ms, source, id, event }
    }

    #[test]
    fn report_reads_detection_and_reformation_from_events() {
        let evs = [
            ev(900, Source::World, None, Event::FormationIn { live: vec![0, 1, 2], target: 0 }),
            ev(
                1200,
                Source::Agent,
                Some(0),
                Event::Membership { members: vec![0, 1], joined: vec![], left: vec![2], t_agent: 0.0 },
            ),
            ev(1150, Source::World, Some(2), Event::WatchdogStop { command_age_s: 0.1 }),
            ev(2500, Source::World, None, Event::FormationIn { live: vec![0, 1], target: 0 }),
        ];
        let r = fault_reports(&[Applied { fault: FaultSpec::parse("kill:2@1s").unwrap(), unix_ms: 1000 }], &evs);
        assert_eq!(r[0].detection_s, Some(0.2));
        assert_eq!(r[0].detected_by, Some(0));
        assert_eq!(r[0].watchdog_stop_s, Some(0.15));
        assert_eq!(r[0].reformation_s, Some(1.5));
    }
}
