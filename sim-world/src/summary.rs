//! `summary.json` and the status line: the typed contract between the world (which alone writes
//! them) and `mission run`, `mission bench` and the experiments (which read them back).

use std::collections::BTreeMap;

use mission::event::{Event, EventRecord, Source};
use mission::law::Metrics;
use mission::wire::Counters;
use mission::{FaultAction, FaultKind, FaultSpec, Mission};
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
    /// A recorder of real robots: the robots that never published a pose (not live, and
    /// their rows of trajectory.csv are their `[start]` points, never observed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub no_pose: Vec<u32>,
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
    /// Whether the agents' safety filter ran: absent for point robots with no `[safety]`, as
    /// in the paper; `off` where the mission says `enabled = false`, so that a run with robots
    /// unprotected on purpose says so in its own records.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub safety: Option<SafetyFilter>,
}

/// The safety filter of a run (`summary.json`'s `safety`).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SafetyFilter {
    /// Every agent filtered its commands (`[safety]` with a `radius_m`).
    On,
    /// `[safety] enabled = false`: bodies, if the mission gives them a size, measured and not
    /// protected; without one, point robots and nothing measured.
    Off,
}

impl SafetyFilter {
    /// What `mission`'s `[safety]` table makes of the run; `None` without one.
    pub fn of(mission: &Mission) -> Option<SafetyFilter> {
        match (mission.filter(), mission.safety.is_some() || mission.safety_off) {
            (Some(_), _) => Some(SafetyFilter::On),
            (None, true) => Some(SafetyFilter::Off),
            (None, false) => None,
        }
    }
}

impl Summary {
    /// A run succeeded when every target was reached and no two bodies touched on the way.
    pub fn success(&self) -> bool {
        self.converged && self.contacts.unwrap_or(0) == 0
    }

    /// The bodies' part of a run's closing line (`min gap 0.0312 m, 0 contacts`, a contact
    /// saying the run failed, and whether the filter was off), if the mission has `[safety]`.
    pub fn bodies_line(&self) -> Option<String> {
        let off = self.safety == Some(SafetyFilter::Off);
        let Some((gap, n)) = self.min_gap_m.zip(self.contacts) else {
            return off.then(|| "none (point robots), safety filter OFF (enabled = false)".to_string());
        };
        Some(format!(
            "min gap {gap:.4} m, {n} contact{}{}{}",
            if n == 1 { "" } else { "s" },
            if off { ", safety filter OFF (enabled = false)" } else { "" },
            if n > 0 { ": CONTACT (the run failed)" } else { "" }
        ))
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

impl Security {
    /// A session with the team's credentials (`--tls DIR`) is mutual TLS; one without is open.
    pub fn of(credentials: bool) -> Security {
        if credentials {
            Security::MutualTls
        } else {
            Security::Open
        }
    }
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
    /// A recorder of real robots: the robots that have never published a pose (issue 33), told
    /// apart from a robot that reported and then stopped (which is only not live).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub no_pose: Vec<u32>,
}

impl Status {
    /// The world's line to `mission run`: `STATUS {json}` (no newline; issue 33: one encoder
    /// and one decoder, side by side, as `faults::Due`'s and `Stamp`'s).
    pub fn to_line(&self) -> String {
        format!("STATUS {}", serde_json::to_string(self).expect("a status serialises"))
    }

    /// Reads [`Status::to_line`]'s line back: `None` for another kind of line, an error for a
    /// `STATUS` line that does not parse.
    pub fn parse_line(line: &str) -> Option<Result<Status, serde_json::Error>> {
        Some(serde_json::from_str(line.trim_end().strip_prefix("STATUS ")?))
    }

    /// The status of sample `s` of `n` robots, `no_pose` of which never reported.
    pub fn of(s: &Sample, n: usize, no_pose: Vec<u32>) -> Status {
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
            no_pose,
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
    /// Simulated time the fault took effect at (older summaries: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// Seconds until the first survivor noticed (a peer's membership without the robot, or —
    /// for a fault during a world outage — the resumed world's; a cont or restart: a peer that
    /// had dropped the robot taking it back; world down/up).
    pub detection_s: Option<f64>,
    /// The agent that noticed first (none: the world).
    pub detected_by: Option<u32>,
    /// Seconds until the world's watchdog stopped the robot (kill, stop).
    pub watchdog_stop_s: Option<f64>,
    /// Seconds until the live sub-team was back within tolerance of its target.
    pub reformation_s: Option<f64>,
    /// Why a figure is missing when it could not be (a hang shorter than `stale_after`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl FaultReport {
    /// The report in words, as the runs print it.
    pub fn line(&self) -> String {
        let secs = |v: f64| format!("{v:.3} s");
        let robot = self.robot.map(|r| format!(":{r}")).unwrap_or_default();
        let mut parts = vec![match (self.detection_s, self.detected_by) {
            (Some(d), Some(j)) => format!("detected after {} by agent {j}", secs(d)),
            (Some(d), None) => format!("detected after {}", secs(d)),
            (None, _) => "NOT detected".to_string(),
        }];
        if matches!(self.action, FaultKind::Kill | FaultKind::Stop) {
            parts.push(
                self.watchdog_stop_s.map_or("no watchdog stop".into(), |w| format!("watchdog stop after {}", secs(w))),
            );
        }
        parts.push(self.reformation_s.map_or("not re-formed".into(), |r| format!("re-formed after {}", secs(r))));
        if let Some(n) = &self.note {
            parts.push(n.clone());
        }
        format!("fault {}{robot} @ {} s: {}", self.action.name(), self.at_s, parts.join(", "))
    }
}

/// A fault as it happened: when, in simulated time and on the clock of the events (ms since
/// the Unix epoch).
#[derive(Clone, Copy, Debug)]
pub struct Applied {
    pub fault: FaultSpec,
    pub t: f64,
    pub unix_ms: u64,
}

/// What the reports measure with.
#[derive(Clone, Copy, Debug)]
pub struct ReportClock {
    /// Lockstep: simulated time, which every event carries, so that a run at any wall-clock
    /// pace reports the same figures; free-running: the events' clock (agents hold their
    /// events while the world is down and send them later with their own timestamps). A world
    /// crash is measured on the events' clock in both: simulated time stands still meanwhile.
    pub simulated: bool,
    /// How long a silent peer stays a member (s): a shorter hang cannot be seen by the peers.
    pub stale_after_s: f64,
    /// One control period (s).
    pub dt: f64,
}

/// Each fault's report, read from the run's events: when the first survivor noticed, when the
/// watchdog stopped the robot, when the live sub-team was back in formation.
pub fn fault_reports(applied: &[Applied], events: &[EventRecord], clock: ReportClock) -> Vec<FaultReport> {
    // Agents hold their events while the world is down and send them, with their own
    // timestamps, when it is back: the file is not in time order, the timestamps are.
    let wall = |e: &EventRecord| e.unix_ms as f64 / 1000.0;
    let mut by_wall: Vec<&EventRecord> = events.iter().collect();
    by_wall.sort_by(|a, b| wall(a).total_cmp(&wall(b)));
    // Lockstep: the world's own order, which is causal; a resumed world's simulated time starts
    // again at its checkpoint, so "after" is a place in the record, not a time.
    let sim = |e: &EventRecord| e.t.unwrap_or(f64::NAN);
    let by_sim: Vec<&EventRecord> = events.iter().filter(|e| e.t.is_some()).collect();
    let excludes = |e: &EventRecord, i: u32| {
        e.source == Source::Agent
            && e.id != Some(i)
            && matches!(&e.event, Event::Membership { members, .. } if !members.contains(&i))
    };
    applied
        .iter()
        .enumerate()
        .map(|(n, a)| {
            let world_fault = matches!(a.fault.action, FaultAction::KillWorld | FaultAction::ResumeWorld);
            let simulated = clock.simulated && !world_fault;
            let at = |e: &EventRecord| if simulated { sim(e) } else { wall(e) };
            let a_at = |a: &Applied| if simulated { a.t } else { a.unix_ms as f64 / 1000.0 };
            let evs = if simulated { &by_sim } else { &by_wall };
            // Where fault `b` stands in `evs`: its own event (lockstep), else its time.
            let start = |b: &Applied| {
                let own = |e: &&EventRecord| {
                    matches!(e.event, Event::Fault { action, at_s } if action == b.fault.action.kind() && at_s == b.fault.at_s)
                        && e.id == b.fault.action.robot()
                };
                let by_time = || evs.iter().position(|e| at(e) >= a_at(b) - 1e-9).unwrap_or(evs.len());
                if simulated { evs.iter().position(own).unwrap_or_else(by_time) } else { by_time() }
            };
            let from = a_at(a);
            let first = start(a);
            let after = || evs[first..].iter().copied();
            // During a world outage (a kill-world applied before, its resume not yet).
            let outage = applied[..n].iter().rev().find_map(|b| match b.fault.action {
                FaultAction::KillWorld => Some(true),
                FaultAction::ResumeWorld => Some(false),
                _ => None,
            }) == Some(true);
            let formed = |pred: &dyn Fn(&[u32]) -> bool| {
                after().find(|e| matches!(&e.event, Event::FormationIn { live, .. } if pred(live)))
            };
            let mut note = None;
            let (detect, watchdog, reform) = match a.fault.action {
                FaultAction::Kill(i) | FaultAction::Stop(i) => {
                    // A peer's membership without the robot; in an outage also the resumed
                    // world's live set (the peers may have dropped everyone while no one
                    // sensed, and then form without it: no "left" to read).
                    let world = |e: &EventRecord| {
                        outage && matches!(&e.event, Event::LiveSet { live } if !live.contains(&i))
                    };
                    if let FaultAction::Stop(_) = a.fault.action {
                        let cont = applied[n + 1..].iter().find(|b| b.fault.action == FaultAction::Cont(i));
                        let hang = cont.map(|c| a_at(c) - from);
                        if let Some(h) = hang.filter(|&h| h < clock.stale_after_s + clock.dt - 1e-9) {
                            note = Some(format!(
                                "a hang of {h:.3} s, not longer than stale_after ({:.3} s) and a tick: no peer can tell it \
                                 from a slow link",
                                clock.stale_after_s
                            ));
                        }
                    }
                    (
                        after().find(|e| excludes(e, i) || world(e)),
                        after().find(|e| matches!(e.event, Event::WatchdogStop { .. }) && e.id == Some(i)),
                        formed(&|live| !live.contains(&i)),
                    )
                }
                FaultAction::Restart(i) | FaultAction::Cont(i) => {
                    // Only a peer that had dropped the robot taking it back: a fresh agent's
                    // first membership, or another robot's return, is not this robot's.
                    let back = evs.iter().enumerate().skip(first).find(|(k, e)| {
                        matches!(&e.event, Event::Membership { joined, .. } if joined.contains(&i))
                            && e.id != Some(i)
                            && evs[..*k].iter().any(|d| d.id == e.id && excludes(d, i))
                    });
                    let back = back.map(|(_, e)| *e);
                    // The peers' view of the robot when the fault came: dropped by none of them
                    // since its own last fault, there is nothing to take back.
                    let last = applied[..n].iter().rev().find(|b| b.fault.action.robot() == Some(i));
                    let dropped = last.is_some_and(|b| evs[start(b).min(first)..first].iter().any(|d| excludes(d, i)));
                    if back.is_none() && !dropped {
                        note = Some("no peer had dropped the robot: nothing to take back".into());
                    }
                    (back, None, formed(&|live| live.contains(&i)))
                }
                FaultAction::KillWorld => (
                    after().filter(|e| e.source == Source::Agent).find(|e| matches!(e.event, Event::WorldDown {})),
                    None,
                    None,
                ),
                FaultAction::ResumeWorld => (
                    after().filter(|e| e.source == Source::Agent).find(|e| matches!(e.event, Event::WorldUp {})),
                    None,
                    formed(&|_| true),
                ),
            };
            // (A resumed world's times may come before the fault's: it detected it at once.)
            let since = |e: &EventRecord| ((at(e) - from) * 1e6).round().max(0.0) / 1e6;
            FaultReport {
                action: a.fault.action.kind(),
                robot: a.fault.action.robot(),
                at_s: a.fault.at_s,
                unix_ms: a.unix_ms,
                t: Some(a.t),
                detection_s: detect.map(since),
                detected_by: detect.and_then(|e| if e.source == Source::Agent { e.id } else { None }),
                watchdog_stop_s: watchdog.map(since),
                reformation_s: reform.map(since),
                note,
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

    fn membership(unix_ms: u64, id: u32, members: &[u32], joined: &[u32], left: &[u32]) -> EventRecord {
        let (members, joined, left) = (members.to_vec(), joined.to_vec(), left.to_vec());
        ev(unix_ms, Source::Agent, Some(id), Event::Membership { members, joined, left, t_agent: 0.0 })
    }

    fn applied(f: &str, unix_ms: u64) -> Applied {
        Applied { fault: FaultSpec::parse(f).unwrap(), t: unix_ms as f64 / 1000.0, unix_ms }
    }

    const WALL: ReportClock = ReportClock { simulated: false, stale_after_s: 0.25, dt: 0.01 };

    /// Issue 32: a hang that begins while the world is down (the peers dropped everyone when
    /// sensing stopped, and form again without it: no "left" to read) is detected when the
    /// peers first form without it, or the resumed world's live set leaves it out.
    #[test]
    fn a_hang_during_a_world_outage_is_detected_when_it_is_first_left_out() {
        let evs = [
            membership(1300, 0, &[0], &[], &[1, 2]),
            ev(2100, Source::World, None, Event::LiveSet { live: vec![0, 1] }),
            membership(2150, 0, &[0, 1], &[1], &[]),
        ];
        let faults = [applied("kill-world@1s", 1000), applied("stop:2@1.5s", 1500), applied("resume-world@2s", 2000)];
        let r = fault_reports(&faults, &evs, WALL);
        assert_eq!(r[1].detection_s, Some(0.6), "the resumed world left robot 2 out: {:?}", r[1]);
        assert_eq!(r[1].detected_by, None, "by the world");
        // Without the outage, the world's live set is not a detection (the watchdog's is not
        // the peers'): the peer's membership is.
        let r = fault_reports(&[applied("stop:2@1.5s", 1500)], &evs, WALL);
        assert_eq!((r[0].detection_s, r[0].detected_by), (Some(0.65), Some(0)));
    }

    /// A cont or restart is credited only to a peer that had dropped its robot taking it
    /// back: not to a fresh agent's first membership, nor to another robot's return.
    #[test]
    fn a_cont_is_credited_only_with_its_own_robots_return() {
        let evs = [
            membership(1300, 0, &[0, 1, 3], &[], &[2]),
            // Robot 3 restarts: its first membership lists robot 2 as joined.
            membership(2100, 3, &[0, 1, 2, 3], &[0, 1, 2, 3], &[]),
            membership(2400, 0, &[0, 1, 2, 3], &[2], &[]),
        ];
        let r = fault_reports(&[applied("stop:2@1s", 1000), applied("cont:2@2s", 2000)], &evs, WALL);
        assert_eq!((r[1].detection_s, r[1].detected_by), (Some(0.4), Some(0)), "{:?}", r[1]);
        // A hang no peer saw (0.1 s): nothing to take back, and both reports say so in words.
        let r = fault_reports(&[applied("stop:2@1s", 1000), applied("cont:2@1.1s", 1100)], &evs[1..], WALL);
        assert!(r[0].note.as_deref().is_some_and(|n| n.contains("stale_after")), "{:?}", r[0]);
        assert_eq!(r[1].detection_s, None);
        assert!(r[1].note.as_deref().is_some_and(|n| n.contains("nothing to take back")), "{:?}", r[1]);
        assert!(r[1].line().contains("NOT detected") && r[1].line().contains("nothing to take back"));
    }

    #[test]
    fn the_status_line_reads_back_and_other_lines_do_not() {
        let st =
            Status { t: 1.5, gamma: 0.1, e0: 0.2, e_theta: -0.3, e_s: 0.4, live: 5, n: 6, target: 1, no_pose: vec![] };
        assert_eq!(Status::parse_line(&st.to_line()).unwrap().unwrap(), st);
        // A robot that never reported is said (issue 33), and read back.
        let silent = Status { no_pose: vec![5], ..st.clone() };
        assert!(silent.to_line().contains("\"no_pose\":[5]"), "{}", silent.to_line());
        assert_eq!(Status::parse_line(&silent.to_line()).unwrap().unwrap(), silent);
        assert!(Status::parse_line("FAULT {}").is_none());
        assert!(Status::parse_line("STATUS {\"t\": 1").unwrap().is_err(), "a torn line is an error");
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
        let clock = ReportClock { simulated: false, stale_after_s: 0.25, dt: 0.01 };
        let r = fault_reports(
            &[Applied { fault: FaultSpec::parse("kill:2@1s").unwrap(), t: 1.0, unix_ms: 1000 }],
            &evs,
            clock,
        );
        assert_eq!(r[0].detection_s, Some(0.2));
        assert_eq!(r[0].detected_by, Some(0));
        assert_eq!(r[0].watchdog_stop_s, Some(0.15));
        assert_eq!(r[0].reformation_s, Some(1.5));
    }
}
