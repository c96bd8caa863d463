//! The one fault engine: when each fault of a `[[fault]]` schedule is due, what the runner must
//! do, and what was done — sans I/O, in simulated time.
//!
//! A fault's `at_s` is simulated time, t = k · dt, in every runner: fault j is due before the
//! first tick whose t ≥ at_j. The [`Supervisor`] lives in the world node, which alone knows t:
//! at each tick's start it hands out the faults due ([`Due`]); the runner — the in-process
//! [`crate::team::Team`], or `mission run` with signals — applies them and reports each back
//! ([`Supervisor::applied`]), which makes the fault's one [`EventRecord`]. In lockstep the
//! world holds the tick until then, so a lockstep run applies every fault at its tick whatever
//! the wall clock does.
//!
//! Simulated time stands still while the world is down (a world crash). The faults that fall in
//! such a stretch are counted on the runner's clock from where simulated time stopped: fault j
//! fires (at_j − t_crash) after it. A world crash's [`Due`] carries the faults up to its
//! `resume-world` with those delays ([`Due::outage`]), since no world is there to hand them out.
//!
//! A hang (`stop`) does not stop simulated time, in lockstep either (issue 32): the engine
//! knows since when each robot is hung ([`Supervisor::hung_since`]), and the lockstep world
//! stops waiting for it, lets the watchdog stop it and drops it from the team after
//! `stale_after` of simulated time, as the peers and the watchdog do free-running.

use std::collections::BTreeMap;

use mission::event::{Event, EventRecord, Source};
use mission::{FaultAction, FaultError, FaultKind, FaultSpec};
use serde::{Deserialize, Serialize};

use crate::summary::{fault_reports, Applied, FaultReport, NotApplied, ReportClock};

/// How often a fault handed out but not reported applied is handed out again (the driver's
/// progress pipe may drop a line when its reader falls behind; a repeat is harmless).
pub const REANNOUNCE_S: f64 = 0.5;

/// A fault the runner must apply now.
#[derive(Clone, Debug, PartialEq)]
pub struct Due {
    /// Its place in the sorted schedule (what the runner reports back).
    pub index: usize,
    pub fault: FaultSpec,
    /// The simulated time it is applied at.
    pub t: f64,
    /// For a world crash: the faults of the outage, up to and including the `resume-world`,
    /// each `(delay_s, index, fault)` after the crash on the runner's clock.
    pub outage: Vec<(f64, usize, FaultSpec)>,
}

/// A fault as applied: which one, at what simulated time, when on the events' clock. Kept in
/// checkpoints, so a resumed world knows what was done before.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stamp {
    pub index: usize,
    pub t: f64,
    pub unix_ms: u64,
}

/// The schedule's state: what was handed out, what was applied, whether time stands still.
#[derive(Clone, Debug)]
pub struct Supervisor {
    schedule: Vec<FaultSpec>,
    source: Source,
    /// The first fault not yet handed out.
    next: usize,
    /// Handed out, not yet reported applied.
    handed: BTreeMap<usize, Due>,
    next_announce: f64,
    applied: Vec<Stamp>,
    /// Robots the schedule stopped and has not continued, with the simulated time of the stop.
    hung: BTreeMap<u32, f64>,
}

/// Sorts a schedule by time (stable: equal times keep their order) and checks it.
pub fn schedule(mut faults: Vec<FaultSpec>, n: usize, duration_s: f64) -> Result<Vec<FaultSpec>, FaultError> {
    faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    FaultSpec::validate_schedule(&faults, n, duration_s)?;
    Ok(faults)
}

/// Tolerance on "t ≥ at_s": ticks are k · dt in floating point.
const EPS: f64 = 1e-9;

impl Supervisor {
    /// The engine of a schedule (sorted and checked by [`schedule`]); `source` is who applies
    /// it, as its events say.
    pub fn new(schedule: Vec<FaultSpec>, source: Source) -> Supervisor {
        Supervisor {
            schedule,
            source,
            next: 0,
            handed: BTreeMap::new(),
            next_announce: f64::INFINITY,
            applied: Vec::new(),
            hung: BTreeMap::new(),
        }
    }

    pub fn schedule(&self) -> &[FaultSpec] {
        &self.schedule
    }

    pub fn is_empty(&self) -> bool {
        self.schedule.is_empty()
    }

    /// The next fault due at simulated time `t` (runner's clock `clock`), handed out once.
    pub fn poll_due(&mut self, t: f64, clock: f64) -> Option<Due> {
        let f = *self.schedule.get(self.next)?;
        if f.at_s > t + EPS {
            return None;
        }
        let index = self.next;
        self.next += 1;
        let mut outage = Vec::new();
        if f.action == FaultAction::KillWorld {
            for (j, g) in self.schedule.iter().enumerate().skip(index + 1) {
                outage.push(((g.at_s - f.at_s).max(0.0), j, *g));
                self.next = j + 1;
                if g.action == FaultAction::ResumeWorld {
                    break;
                }
            }
        }
        let d = Due { index, fault: f, t, outage };
        self.handed.insert(index, d.clone());
        self.next_announce = clock + REANNOUNCE_S;
        Some(d)
    }

    /// The faults handed out and still not reported applied, once every [`REANNOUNCE_S`].
    pub fn reannounce(&mut self, clock: f64) -> Vec<Due> {
        if self.handed.is_empty() || clock < self.next_announce {
            return Vec::new();
        }
        self.next_announce = clock + REANNOUNCE_S;
        self.handed.values().cloned().collect()
    }

    /// When the runner's clock must next look at the schedule (`None`: only simulated time can
    /// make a fault due).
    pub fn poll_timeout(&self) -> Option<f64> {
        (!self.handed.is_empty()).then_some(self.next_announce)
    }

    /// The runner applied fault `index` at simulated time `t`, `unix_ms` on the events' clock:
    /// its event, or `None` if it was reported before (or is not in the schedule).
    pub fn applied(&mut self, index: usize, t: f64, unix_ms: u64) -> Option<EventRecord> {
        let f = *self.schedule.get(index)?;
        if self.applied.iter().any(|s| s.index == index) {
            return None;
        }
        self.handed.remove(&index);
        self.next = self.next.max(index + 1);
        self.applied.push(Stamp { index, t, unix_ms });
        match f.action {
            FaultAction::Stop(i) => {
                self.hung.insert(i, t);
            }
            FaultAction::Cont(i) | FaultAction::Kill(i) | FaultAction::Restart(i) => {
                self.hung.remove(&i);
            }
            FaultAction::KillWorld | FaultAction::ResumeWorld => {}
        }
        Some(EventRecord {
            t: Some(t),
            unix_ms,
            source: self.source,
            id: f.action.robot(),
            event: Event::Fault { action: f.action.kind(), at_s: f.at_s },
        })
    }

    /// Continues from `stamps` (a checkpoint's): those faults were applied, the rest not.
    pub fn restore(&mut self, stamps: &[Stamp]) {
        for s in stamps {
            self.applied(s.index, s.t, s.unix_ms);
        }
    }

    /// Takes the faults an earlier incarnation of the world recorded in `events` as applied
    /// (matched to the schedule by action, robot and time), returning how many were new.
    pub fn adopt(&mut self, events: &[EventRecord]) -> usize {
        let mut n = 0;
        for e in events {
            let Event::Fault { action, at_s } = e.event else { continue };
            let found = self.schedule.iter().enumerate().position(|(j, f)| {
                f.action.kind() == action
                    && f.action.robot() == e.id
                    && f.at_s == at_s
                    && self.applied.iter().all(|s| s.index != j)
            });
            if let Some(j) = found {
                self.applied(j, e.t.unwrap_or(at_s), e.unix_ms);
                n += 1;
            }
        }
        n
    }

    /// Whether fault `index` was reported applied.
    pub fn is_applied(&self, index: usize) -> bool {
        self.applied.iter().any(|s| s.index == index)
    }

    /// The stamps so far (for a checkpoint).
    pub fn stamps(&self) -> &[Stamp] {
        &self.applied
    }

    /// Whether the schedule stopped robot `i` and has not continued it.
    pub fn is_hung(&self, i: u32) -> bool {
        self.hung.contains_key(&i)
    }

    /// The simulated time robot `i` was stopped at, while it is hung.
    pub fn hung_since(&self, i: u32) -> Option<f64> {
        self.hung.get(&i).copied()
    }

    /// The applied faults for the reports, in schedule terms.
    pub fn applied_faults(&self) -> Vec<Applied> {
        self.applied.iter().map(|s| Applied { fault: self.schedule[s.index], t: s.t, unix_ms: s.unix_ms }).collect()
    }

    /// Each applied fault's report, read from the run's `events` with `clock`.
    pub fn reports(&self, events: &[EventRecord], clock: ReportClock) -> Vec<FaultReport> {
        fault_reports(&self.applied_faults(), events, clock)
    }

    /// The faults never applied (the run ended first).
    pub fn not_applied(&self) -> Vec<NotApplied> {
        (0..self.schedule.len()).filter(|&j| !self.is_applied(j)).map(|j| (&self.schedule[j]).into()).collect()
    }
}

/// Whether an event is one the fault reports read (the world keeps only these for them).
pub fn is_reported(e: &EventRecord) -> bool {
    matches!(
        e.event,
        Event::Membership { .. }
            | Event::WatchdogStop { .. }
            | Event::FormationIn { .. }
            | Event::WorldDown {}
            | Event::WorldUp {}
            | Event::Fault { .. }
    )
}

// ---- random schedules (`mission campaign`)

/// What a random schedule may contain.
#[derive(Clone, Copy, Debug)]
pub struct Draw {
    /// How many faults (an even number is drawn: each fault is undone by the next of its pair).
    pub faults: (usize, usize),
    /// Every fault is undone by then (simulated s).
    pub deadline_s: f64,
    /// Whether world crashes are drawn.
    pub world: bool,
}

/// Draws a schedule of kill/restart, stop/cont and (with `draw.world`) kill-world/resume-world
/// pairs for a team of `n` robots, each pair undone before `draw.deadline_s`, at most n − 2
/// robots down at once and a world crash overlapping no other fault. Times are whole ticks of
/// `dt`. The same `seed` gives the same schedule.
pub fn draw_schedule(n: usize, dt: f64, draw: Draw, seed: u64) -> Vec<FaultSpec> {
    let mut rng = mission::rng::Rng::stream(seed, 0xFA17);
    let pick =
        |rng: &mut mission::rng::Rng, lo: usize, hi: usize| lo + (rng.next_u64() % (hi - lo + 1) as u64) as usize;
    let want = pick(&mut rng, draw.faults.0, draw.faults.1) / 2;
    let tick = |x: f64| (x / dt).round() * dt;
    // Each pair: (from, to, robot or None for the world).
    let mut pairs: Vec<(f64, f64, Option<u32>, bool)> = Vec::new();
    let overlaps = |a: (f64, f64), b: (f64, f64)| a.0 <= b.1 + dt && b.0 <= a.1 + dt;
    let mut tries = 0;
    while pairs.len() < want && tries < 10_000 {
        tries += 1;
        let world = draw.world && rng.chance(0.15);
        let kill = rng.chance(0.5);
        let len = tick(if world {
            rng.range(0.3, 1.0)
        } else if kill {
            rng.range(0.3, 1.5)
        } else {
            rng.range(0.1, 0.8)
        });
        let from = tick(rng.range(0.2, (draw.deadline_s - len).max(0.3)));
        let span = (from, from + len);
        if span.1 > draw.deadline_s || len < dt {
            continue;
        }
        if world {
            if pairs.iter().all(|p| !overlaps(span, (p.0, p.1))) {
                pairs.push((span.0, span.1, None, false));
            }
            continue;
        }
        let robot = pick(&mut rng, 0, n - 1) as u32;
        let clash = pairs.iter().any(|p| overlaps(span, (p.0, p.1)) && (p.2.is_none() || p.2 == Some(robot)));
        // At most n − 2 down at once: count those down at any instant of the span.
        let down = |x: f64| pairs.iter().filter(|p| p.2.is_some() && p.0 <= x + dt && x <= p.1 + dt).count();
        let crowded = pairs
            .iter()
            .map(|p| p.0)
            .chain([span.0])
            .filter(|&x| x >= span.0 && x <= span.1)
            .any(|x| down(x) + 1 > n - 2);
        if !clash && !crowded && down(span.0) < n - 2 {
            pairs.push((span.0, span.1, Some(robot), kill));
        }
    }
    let mut out = Vec::new();
    for (from, to, robot, kill) in pairs {
        let (a, b) = match robot {
            None => (FaultAction::KillWorld, FaultAction::ResumeWorld),
            Some(i) if kill => (FaultAction::Kill(i), FaultAction::Restart(i)),
            Some(i) => (FaultAction::Stop(i), FaultAction::Cont(i)),
        };
        out.push(FaultSpec { at_s: from, action: a });
        out.push(FaultSpec { at_s: to, action: b });
    }
    out.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    out
}

// ---- the lines between the world process and `mission run`

/// A fault in a pipe's line.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
struct WireFault {
    index: usize,
    action: FaultKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    robot: Option<u32>,
    at_s: f64,
    #[serde(default)]
    after_s: f64,
}

#[derive(Serialize, Deserialize)]
struct WireDue {
    #[serde(flatten)]
    fault: WireFault,
    t: f64,
    #[serde(default)]
    outage: Vec<WireFault>,
}

fn wire_fault(index: usize, f: &FaultSpec, after_s: f64) -> WireFault {
    WireFault { index, action: f.action.kind(), robot: f.action.robot(), at_s: f.at_s, after_s }
}

fn spec(w: &WireFault) -> Option<FaultSpec> {
    Some(FaultSpec { at_s: w.at_s, action: FaultAction::new(w.action, w.robot).ok()? })
}

impl Due {
    /// The world's line to `mission run`: `FAULT {json}` (no newline).
    pub fn to_line(&self) -> String {
        let w = WireDue {
            fault: wire_fault(self.index, &self.fault, 0.0),
            t: self.t,
            outage: self.outage.iter().map(|(d, j, f)| wire_fault(*j, f, *d)).collect(),
        };
        format!("FAULT {}", serde_json::to_string(&w).expect("a fault serialises"))
    }

    /// Reads [`Due::to_line`]'s line back; `None` for any other line.
    pub fn parse_line(line: &str) -> Option<Due> {
        let w: WireDue = serde_json::from_str(line.strip_prefix("FAULT ")?).ok()?;
        let outage = w.outage.iter().map(|o| Some((o.after_s, o.index, spec(o)?))).collect::<Option<Vec<_>>>()?;
        Some(Due { index: w.fault.index, fault: spec(&w.fault)?, t: w.t, outage })
    }
}

impl Stamp {
    /// `mission run`'s line to the world: `APPLIED {json}` (no newline).
    pub fn to_line(&self) -> String {
        format!("APPLIED {}", serde_json::to_string(self).expect("a stamp serialises"))
    }

    /// Reads [`Stamp::to_line`]'s line back; `None` for any other line.
    pub fn parse_line(line: &str) -> Option<Stamp> {
        serde_json::from_str(line.trim_end().strip_prefix("APPLIED ")?).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sup(specs: &[&str]) -> Supervisor {
        let f = specs.iter().map(|s| FaultSpec::parse(s).unwrap()).collect();
        Supervisor::new(schedule(f, 6, 30.0).unwrap(), Source::Simulator)
    }

    #[test]
    fn a_fault_is_due_at_the_first_tick_at_or_after_its_time_once() {
        let mut s = sup(&["kill:2@0.05s", "restart:2@0.1s"]);
        assert!(s.poll_due(0.04, 100.0).is_none(), "due before its time");
        // 0.05 in ticks of 0.01 is 5 · 0.01 = 0.05000000000000000277: due at that tick.
        let d = s.poll_due(5.0 * 0.01, 100.0).expect("due at its tick");
        assert_eq!((d.index, d.fault.action), (0, FaultAction::Kill(2)));
        assert!(s.poll_due(0.05, 100.0).is_none(), "handed out twice");
        // Not reported yet: handed out again after REANNOUNCE_S, not before.
        assert!(s.reannounce(100.1).is_empty());
        assert_eq!(s.reannounce(100.0 + REANNOUNCE_S).len(), 1);
        let e = s.applied(0, 0.05, 1234).expect("its event");
        assert_eq!(e.t, Some(0.05));
        assert_eq!(e.source, Source::Simulator);
        assert_eq!(e.id, Some(2));
        assert_eq!(e.event, Event::Fault { action: FaultKind::Kill, at_s: 0.05 });
        assert!(s.applied(0, 0.05, 1234).is_none(), "one event per fault");
        assert!(s.reannounce(200.0).is_empty());
        assert_eq!(s.not_applied().len(), 1);
    }

    #[test]
    fn a_hang_does_not_stop_simulated_time_and_the_engine_knows_since_when() {
        let mut s = sup(&["stop:1@1s", "kill:3@1.5s", "cont:1@2s", "kill:4@3s"]);
        let d = s.poll_due(1.0, 50.0).unwrap();
        s.applied(d.index, 1.0, 0);
        assert_eq!(s.hung_since(1), Some(1.0));
        // However long the runner's clock runs, the next fault waits for its simulated time.
        assert!(s.poll_due(1.49, 1e6).is_none());
        let d = s.poll_due(1.5, 0.0).unwrap();
        assert_eq!((d.fault.action, d.t), (FaultAction::Kill(3), 1.5));
        s.applied(d.index, d.t, 0);
        let d = s.poll_due(2.0, 0.0).unwrap();
        s.applied(d.index, d.t, 0);
        assert!(!s.is_hung(1) && s.hung_since(1).is_none());
        assert!(s.poll_due(2.99, 1000.0).is_none());
        assert!(s.poll_due(3.0, 0.0).is_some());
    }

    #[test]
    fn a_world_crash_hands_out_its_outage_and_a_restored_engine_skips_what_was_done() {
        let mut s = sup(&["kill:0@1s", "kill-world@2s", "restart:0@2.5s", "resume-world@3s", "stop:1@4s"]);
        let d = s.poll_due(1.0, 0.0).unwrap();
        s.applied(d.index, 1.0, 1000);
        let crash = s.poll_due(2.0, 0.0).unwrap();
        assert_eq!(crash.fault.action, FaultAction::KillWorld);
        let plan: Vec<(f64, usize)> = crash.outage.iter().map(|(d, j, _)| (*d, *j)).collect();
        assert_eq!(plan, [(0.5, 2), (1.0, 3)]);
        assert!(s.poll_due(3.5, 0.0).is_none(), "the outage's faults are the runner's");
        // The resumed world: its checkpoint knew fault 0; the runner reports the rest.
        let mut r = sup(&["kill:0@1s", "kill-world@2s", "restart:0@2.5s", "resume-world@3s", "stop:1@4s"]);
        r.restore(&s.stamps()[..1]);
        assert!(r.poll_due(1.5, 0.0).is_none(), "fault 0 again");
        for j in 1..=3 {
            assert!(r.applied(j, 2.0, 0).is_some());
        }
        assert!(r.poll_due(2.5, 0.0).is_none(), "an outage fault again");
        assert_eq!(r.poll_due(4.0, 0.0).map(|d| d.index), Some(4));
    }

    #[test]
    fn a_drawn_schedule_is_valid_undone_by_its_deadline_and_never_takes_more_than_n_minus_2() {
        let draw = Draw { faults: (12, 16), deadline_s: 4.0, world: true };
        let mut worlds = 0;
        for seed in 0..300 {
            let f = draw_schedule(8, 0.01, draw, seed);
            assert!((12..=16).contains(&f.len()), "seed {seed}: {} faults", f.len());
            assert_eq!(draw_schedule(8, 0.01, draw, seed), f, "seed {seed}: not a function of its seed");
            schedule(f.clone(), 8, 4.0).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            let mut down = std::collections::BTreeSet::new();
            let mut world_down = false;
            for x in &f {
                match x.action {
                    FaultAction::Kill(i) | FaultAction::Stop(i) => assert!(down.insert(i), "seed {seed}: {i} twice"),
                    FaultAction::Restart(i) | FaultAction::Cont(i) => assert!(down.remove(&i), "seed {seed}"),
                    FaultAction::KillWorld => {
                        worlds += 1;
                        assert!(down.is_empty(), "seed {seed}: a crash during another fault");
                        world_down = true;
                    }
                    FaultAction::ResumeWorld => world_down = false,
                }
                assert!(down.len() <= 6, "seed {seed}: {} down", down.len());
                assert!(!world_down || down.is_empty(), "seed {seed}: a fault during the outage");
            }
            assert!(down.is_empty() && !world_down, "seed {seed}: not undone");
        }
        assert!(worlds > 30, "world crashes are drawn ({worlds})");
    }

    #[test]
    fn the_pipe_lines_read_back_and_other_lines_do_not() {
        let mut s = sup(&["kill-world@2s", "kill:3@2.2s", "resume-world@3s"]);
        let d = s.poll_due(2.0, 0.0).unwrap();
        assert_eq!(Due::parse_line(&d.to_line()), Some(d));
        let st = Stamp { index: 4, t: 0.25, unix_ms: 17 };
        assert_eq!(Stamp::parse_line(&st.to_line()), Some(st));
        assert_eq!(Due::parse_line("STATUS {}"), None);
        assert_eq!(Stamp::parse_line("APPLIED {\"index\": 1}"), None);
    }

    #[test]
    fn faults_recorded_by_an_earlier_world_are_adopted_once() {
        let mut s = sup(&["kill:2@1s", "kill:2@1s", "restart:2@2s"]);
        let e = |t| EventRecord {
            t: Some(t),
            unix_ms: 5,
            source: Source::MissionRun,
            id: Some(2),
            event: Event::Fault { action: FaultKind::Kill, at_s: 1.0 },
        };
        assert_eq!(s.adopt(&[e(1.0)]), 1);
        assert!(s.is_applied(0) && !s.is_applied(1));
        assert_eq!(s.adopt(&[e(1.0), e(1.0)]), 1);
        assert!(s.is_applied(1));
        assert_eq!(s.poll_due(5.0, 0.0).map(|d| d.index), Some(2));
    }
}
