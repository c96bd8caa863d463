//! Experiment 9 — beyond the paper (issue 31): robots with bodies. Random packed starts (no two
//! controlled points closer than the separation the filter keeps, in a square — a cube's lower
//! half in 3D — about 3·separation·√N on a side) head for a ring whose neighbours are 1.25
//! separations apart, each start run with the safety filter off (`[safety] enabled = false`:
//! bodies measured, not protected) and on. Three kinds of robots: holonomic in 2D, TurtleBot 3
//! Burger-limited unicycles, and holonomic in 3D (the ring rises and falls, so the shape is of
//! full rank), for N = 6, 12 and 20. Then the same with the filter on at 200 ± 50 ms of delay
//! with half the messages lost (`predict = "full"`), with one robot killed at 1.5 s, and under
//! random fault schedules (kills, restarts, hangs).
//!
//! Per cell: runs, runs with a contact (and contacts), the smallest gap, the share that reached
//! the ring within the duration, and the median ratio of the convergence time to the same
//! start's with the filter off. Drawn: the histogram of every run's smallest gap, off and on.

use std::path::Path;

use mission::law::{Dim, Gains, Law, Vec3};
use mission::rng::Rng;
use mission::safety::Safety;
use mission::spec::TargetKeys;
use mission::unicycle::Unicycle;
use mission::{FaultAction, FaultKind, FaultSpec, Mission, MissionBuilder, Predict, Prediction, Tolerance, WorldSpec};
use serde::Serialize;

use super::plot::{self, Panel, Series};
use super::{ExperimentError, Options};

/// The robots' kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// q̇_i = u_i in the plane, radius 0.2 m, no speed limit.
    Holonomic,
    /// TurtleBot 3 Burgers: radius 0.105 m, look-ahead 0.1 m, 0.22 m/s, 2.84 rad/s.
    Turtlebot,
    /// q̇_i = u_i in space, radius 0.2 m.
    Space,
}

/// What the robots face.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Condition {
    /// Perfect links (lockstep in the simulator).
    Ideal,
    /// 200 ± 50 ms one way, half the messages lost, `predict = "full"`.
    Delay,
    /// One robot killed at 1.5 s (never restarted): the others keep clear of its body.
    Kill,
    /// A random schedule of kills, restarts, hangs and continues.
    Faults,
}

impl Kind {
    const ALL: [Kind; 3] = [Kind::Holonomic, Kind::Turtlebot, Kind::Space];

    fn label(self) -> &'static str {
        match self {
            Kind::Holonomic => "holonomic 2D",
            Kind::Turtlebot => "TurtleBot unicycles",
            Kind::Space => "holonomic 3D",
        }
    }

    fn safety(self, enabled: bool) -> Safety {
        let radius_m = if self == Kind::Turtlebot { 0.105 } else { 0.2 };
        Safety { enabled, ..Safety::with_radius(radius_m) }
    }

    fn unicycle(self) -> Option<Unicycle> {
        (self == Kind::Turtlebot).then_some(Unicycle {
            lookahead_m: 0.1,
            max_linear_mps: Some(0.22),
            max_angular_rps: Some(2.84),
        })
    }

    fn separation(self) -> f64 {
        self.safety(true).separation(self.unicycle().map(|u| u.lookahead_m))
    }

    fn duration_s(self) -> f64 {
        if self == Kind::Turtlebot {
            120.0
        } else {
            30.0
        }
    }
}

/// One start: where the robots are, and which way the unicycles face.
#[derive(Clone, Debug)]
struct Start {
    q: Vec<Vec3>,
    headings: Vec<f64>,
}

/// Random packed starts: uniform in the square (3D: a box of half the side's height), redrawn
/// until no two points are closer than the separation.
fn start(kind: Kind, n: usize, rng: &mut Rng) -> Start {
    let sep = kind.separation();
    let side = 3.0 * sep * (n as f64).sqrt();
    let mut q: Vec<Vec3> = Vec::with_capacity(n);
    while q.len() < n {
        let z = if kind == Kind::Space { rng.range(0.0, side / 2.0) } else { 0.0 };
        let p = Vec3::new(rng.range(-side / 2.0, side / 2.0), rng.range(-side / 2.0, side / 2.0), z);
        if q.iter().all(|o| (o - p).norm() >= sep * 1.001) {
            q.push(p);
        }
    }
    let headings = if kind == Kind::Turtlebot { (0..n).map(|_| rng.range(-180.0, 180.0)).collect() } else { vec![] };
    Start { q, headings }
}

/// The ring: neighbours 1.25 separations apart (3D: alternately up and down by a fifth of the
/// spacing, so that the shape is of full rank and the affine term α_G acts).
fn ring(kind: Kind, n: usize) -> Vec<Vec3> {
    let spacing = 1.25 * kind.separation();
    let radius = spacing / (2.0 * (std::f64::consts::PI / n as f64).sin());
    (0..n)
        .map(|i| {
            let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
            let z = if kind == Kind::Space { 0.2 * spacing * if i % 2 == 0 { 1.0 } else { -1.0 } } else { 0.0 };
            Vec3::new(radius * a.cos(), radius * a.sin(), z)
        })
        .collect()
}

fn mission(
    kind: Kind,
    n: usize,
    s: &Start,
    enabled: bool,
    cond: Condition,
    seed: u64,
) -> Result<Mission, ExperimentError> {
    let dim = if kind == Kind::Space { Dim::D3 } else { Dim::D2 };
    let law = if dim == Dim::D3 { Law::Similarity } else { Law::Decoupled };
    let rate_hz = if kind == Kind::Turtlebot { 20.0 } else { 50.0 };
    let mut world = WorldSpec {
        duration_s: kind.duration_s(),
        seed,
        unicycle: kind.unicycle(),
        physics_hz: kind.unicycle().map(|_| 200.0),
        ..WorldSpec::default()
    };
    if cond == Condition::Delay {
        world.delay_ms = 200.0;
        world.jitter_ms = 50.0;
        world.dropout = 0.5;
    }
    // Under delay, and for a robot killed or hung (it drives on blind at the command it sent
    // last, which its mates have not seen), only a speed bound bounds how far the positions an
    // agent has can be off: a lab robot's 0.5 m/s (the TurtleBots have theirs).
    if cond != Condition::Ideal && kind != Kind::Turtlebot {
        world.speed_limit = Some(0.5);
    }
    let mut b = MissionBuilder::new(format!("safety-{n}"), dim, law)
        .shape(&ring(kind, n))
        .start(&s.q)
        .target(TargetKeys::new(Vec3::zeros(), 0.0, 1.0))
        // The scale held as firmly as the shape (α_s = α_G): with α_s = 1 the held-back robots
        // shrink the team's fitted scale (e_s near −0.9), the ring at that scale cannot hold the
        // separation, and the team swirls instead of arriving (EXPERIMENTS.md §9).
        .gains(Gains { alpha_h: 1.0, alpha_g: 10.0, alpha_s: 10.0, ..Gains::default() })
        .rate_hz(rate_hz)
        .tolerance(Tolerance { shape: 0.02, centroid: 0.02, ..Tolerance::default() })
        .world(world)
        .safety(kind.safety(enabled));
    if !s.headings.is_empty() {
        b = b.headings_deg(&s.headings);
    }
    if cond == Condition::Delay {
        b = b.prediction(Prediction { mode: Predict::Full, ..Prediction::default() });
    }
    match cond {
        Condition::Kill => {
            b = b.fault(FaultSpec {
                at_s: 1.5,
                action: FaultAction::new(FaultKind::Kill, Some(0)).expect("kill a robot"),
            });
        }
        Condition::Faults => {
            let draw = sim_world::faults::Draw { faults: (2, 6), deadline_s: 8.0, world: false };
            for f in sim_world::faults::draw_schedule(n, 1.0 / rate_hz, draw, seed) {
                b = b.fault(f);
            }
        }
        _ => {}
    }
    Ok(b.build()?)
}

/// One run's outcome.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Run {
    pub reached_s: Option<f64>,
    pub min_gap_m: f64,
    pub contacts: u64,
}

fn simulate(m: &Mission) -> Result<Run, ExperimentError> {
    let s = sim_world::simulate(m, None).map_err(|e| match e {
        sim_world::SimulateError::Mission(e) => ExperimentError::Simulate(e),
        sim_world::SimulateError::Io { dir, source } => ExperimentError::Io { action: "writing", path: dir, source },
    })?;
    Ok(Run {
        reached_s: s.converged.then(|| s.targets.last().and_then(|t| t.time_s)).flatten(),
        min_gap_m: s.min_gap_m.unwrap_or(f64::INFINITY),
        contacts: s.contacts.unwrap_or(0),
    })
}

/// One cell: a kind of robot, a team size, a condition, the filter off or on.
#[derive(Clone, Debug, Serialize)]
pub struct Cell {
    pub kind: Kind,
    pub n: usize,
    pub condition: Condition,
    pub filter: bool,
    pub runs: usize,
    /// Runs in which two bodies touched, and the contacts in all.
    pub runs_with_contact: usize,
    pub contacts: u64,
    pub min_gap_m: f64,
    /// Share of the runs that reached the ring within the duration.
    pub reached: f64,
    /// Median, over the runs that reached it with the filter on and off, of time on / time off.
    pub median_time_ratio: Option<f64>,
    /// Every such run's time on / time off (filter on only).
    pub time_ratios: Vec<f64>,
    /// Every run's smallest gap (the histogram's data).
    pub gaps: Vec<f64>,
}

fn median(mut x: Vec<f64>) -> Option<f64> {
    if x.is_empty() {
        return None;
    }
    x.sort_by(f64::total_cmp);
    Some(x[x.len() / 2])
}

fn cell(kind: Kind, n: usize, condition: Condition, filter: bool, runs: &[Run], off: &[Run]) -> Cell {
    let ratios: Vec<f64> = if filter {
        runs.iter().zip(off).filter_map(|(a, b)| Some(a.reached_s? / b.reached_s?.max(1e-9))).collect()
    } else {
        Vec::new()
    };
    Cell {
        kind,
        n,
        condition,
        filter,
        runs: runs.len(),
        runs_with_contact: runs.iter().filter(|r| r.contacts > 0).count(),
        contacts: runs.iter().map(|r| r.contacts).sum(),
        min_gap_m: runs.iter().map(|r| r.min_gap_m).fold(f64::INFINITY, f64::min),
        reached: runs.iter().filter(|r| r.reached_s.is_some()).count() as f64 / runs.len().max(1) as f64,
        median_time_ratio: median(ratios.clone()),
        time_ratios: ratios,
        gaps: runs.iter().map(|r| r.min_gap_m).collect(),
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub cells: Vec<Cell>,
}

impl Results {
    pub fn summary(&self) -> Vec<String> {
        let mut lines: Vec<String> = self
            .cells
            .iter()
            .map(|c| {
                format!(
                    "{} N = {} {:?} filter {}: {} runs, {} with contact ({} contacts), min gap {:.4} m, reached {:.1} %{}",
                    c.kind.label(),
                    c.n,
                    c.condition,
                    if c.filter { "on" } else { "off" },
                    c.runs,
                    c.runs_with_contact,
                    c.contacts,
                    c.min_gap_m,
                    100.0 * c.reached,
                    c.median_time_ratio.map(|r| format!(", median time ×{r:.2} of off")).unwrap_or_default()
                )
            })
            .collect();
        // The measure: every ideal start of every kind and size together.
        let ideal =
            |filter: bool| self.cells.iter().filter(move |c| c.condition == Condition::Ideal && c.filter == filter);
        let runs: usize = ideal(true).map(|c| c.runs).sum();
        let reached: f64 = ideal(true).map(|c| c.reached * c.runs as f64).sum();
        let ratio = median(ideal(true).flat_map(|c| c.time_ratios.iter().copied()).collect());
        lines.push(format!(
            "all ideal starts: filter off {} of {} with contact (min gap {:.4} m); on {} contacts (min gap {:.4} m), reached {:.0} of {runs} ({:.1} %), median time ×{} of off",
            ideal(false).map(|c| c.runs_with_contact).sum::<usize>(),
            ideal(false).map(|c| c.runs).sum::<usize>(),
            ideal(false).map(|c| c.min_gap_m).fold(f64::INFINITY, f64::min),
            ideal(true).map(|c| c.contacts).sum::<u64>(),
            ideal(true).map(|c| c.min_gap_m).fold(f64::INFINITY, f64::min),
            reached.round(),
            100.0 * reached / runs.max(1) as f64,
            ratio.map_or("–".to_string(), |r| format!("{r:.2}")),
        ));
        lines
    }
}

/// How many starts per (kind, N) for each condition: (ideal, delay, kill, faults).
fn counts(quick: bool) -> (usize, usize, usize, usize) {
    if quick {
        (2, 1, 1, 1)
    } else {
        // 3 kinds × 3 sizes × 112 = 1008 ideal starts; 3 × 3 × 23 = 207 delayed; 3 × 3 × 12 =
        // 108 random fault schedules, and as many single kills.
        (112, 23, 12, 12)
    }
}

/// Runs `f` over `items` on two threads (this machine's cores), results in item order.
fn parallel<T: Sync, R: Send>(
    items: &[T],
    f: impl Fn(&T) -> Result<R, ExperimentError> + Sync,
) -> Result<Vec<R>, ExperimentError> {
    let half = items.len().div_ceil(2);
    let (a, b) = items.split_at(half);
    std::thread::scope(|s| {
        let h = s.spawn(|| b.iter().map(&f).collect::<Result<Vec<R>, _>>());
        let mut out: Vec<R> = a.iter().map(&f).collect::<Result<_, _>>()?;
        out.extend(h.join().expect("a simulation thread panicked")?);
        Ok(out)
    })
}

pub fn run(opts: &Options, dir: &Path) -> Result<Results, ExperimentError> {
    let (ideal, delay, kill, faults) = counts(opts.quick);
    let sizes: &[usize] = if opts.quick { &[6] } else { &[6, 12, 20] };
    let mut cells = Vec::new();
    for kind in Kind::ALL {
        for &n in sizes {
            let mut rng = Rng::stream(opts.seed, 0x5AFE + n as u64 + 100 * kind as u64);
            let starts: Vec<(u64, Start)> =
                (0..ideal.max(delay).max(kill).max(faults)).map(|k| (k as u64, start(kind, n, &mut rng))).collect();
            let each = |count: usize, cond: Condition, filter: bool| -> Result<Vec<Run>, ExperimentError> {
                parallel(&starts[..count], |(k, s)| simulate(&mission(kind, n, s, filter, cond, opts.seed ^ k)?))
            };
            let off = each(ideal, Condition::Ideal, false)?;
            let on = each(ideal, Condition::Ideal, true)?;
            cells.push(cell(kind, n, Condition::Ideal, false, &off, &off));
            cells.push(cell(kind, n, Condition::Ideal, true, &on, &off));
            for (cond, count) in [(Condition::Delay, delay), (Condition::Kill, kill), (Condition::Faults, faults)] {
                let runs = each(count, cond, true)?;
                cells.push(cell(kind, n, cond, true, &runs, &off[..count]));
            }
        }
    }
    draw(dir, &cells)?;
    let results = Results { cells };
    plot::write_json(&dir.join("results.json"), &results)?;
    Ok(results)
}

/// The histogram of every ideal run's smallest gap, per kind, off and on.
fn draw(dir: &Path, cells: &[Cell]) -> Result<(), ExperimentError> {
    let mut panels = Vec::new();
    for kind in Kind::ALL {
        let mut p = Panel::new(kind.label(), "smallest gap between bodies (m)", "runs");
        for (filter, color, label) in [(false, plot::DIMAROGONAS, "filter off"), (true, plot::OURS, "filter on")] {
            let gaps: Vec<f64> = cells
                .iter()
                .filter(|c| c.kind == kind && c.condition == Condition::Ideal && c.filter == filter)
                .flat_map(|c| c.gaps.iter().copied())
                .collect();
            p = p.with(Series::new(label, color, histogram(&gaps, -0.4, 0.2, 30)));
        }
        p = p.with(Series::new("contact", plot::GREY, vec![(0.0, 0.0), (0.0, 1.0)]).dashed());
        panels.push(p);
    }
    plot::panels(&dir.join("min-gap.svg"), "Smallest gap between bodies per run: filter off and on", 3, &panels)
}

/// A histogram as a step line: bins of [lo, hi] (values outside go to the end bins).
fn histogram(x: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<(f64, f64)> {
    let w = (hi - lo) / bins as f64;
    let mut count = vec![0usize; bins];
    for &v in x {
        let b = (((v - lo) / w).floor().max(0.0) as usize).min(bins - 1);
        count[b] += 1;
    }
    let mut out = Vec::with_capacity(2 * bins);
    for (b, &c) in count.iter().enumerate() {
        out.push((lo + b as f64 * w, c as f64));
        out.push((lo + (b + 1) as f64 * w, c as f64));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TestDir;

    #[test]
    fn the_quick_form_keeps_bodies_apart_with_the_filter_and_not_without() {
        let d = TestDir::new("safety");
        let r = run(&d.opts(), &d.0).unwrap();
        assert!(d.0.join("min-gap.svg").exists() && d.0.join("results.json").exists());
        for c in r.cells.iter().filter(|c| c.filter) {
            assert_eq!(c.contacts, 0, "{c:?}");
            assert!(c.min_gap_m >= 0.0, "{c:?}");
        }
        // Packed starts without the filter touch: the "off" column is not vacuous.
        assert!(r.cells.iter().any(|c| !c.filter && c.contacts > 0), "{:?}", r.summary());
    }
}
