//! Experiment 1 — Fig. 4 (Sec. VI-A): six robots to a regular hexagon from a large initial
//! deformation, with ours (18) at α_G = 10 α_H, [23], [26] and ours at α_G = 0.
//!
//! Measured per controller: how often the robot polygon (ids in order) self-intersects, the
//! final γ and whether the target is reached; then the same over a batch of random large
//! deformations, which the paper does not report.

use std::f64::consts::PI;
use std::path::Path;

use mission::law::{Gains, Law, Vec3};
use mission::rng::Rng;
use mission::{Dim, Formation, Mission, MissionBuilder, SpecError, TargetKeys};
use serde::Serialize;

use super::plot::{self, Item, Panel, Scene, Series};
use super::polygon::self_intersects;
use super::run::{xy, Trace};
use super::{ExperimentError, Options};

/// The target of Fig. 4's setup (as `missions/hexagon.toml`): centroid (4, 2), θ_d = 30°,
/// s_d = 1.5.
const TARGET_CENTROID: (f64, f64) = (4.0, 2.0);
const TARGET_DEG: f64 = 30.0;
const TARGET_SCALE: f64 = 1.5;

/// The four controllers of Fig. 4, one per row.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// (18) with α_G = 10 α_H.
    Ours,
    /// [23] on the complete graph.
    Dimarogonas,
    /// [26] on the complete graph.
    Krick,
    /// (18) with α_G = 0.
    OursNoAffine,
}

impl Variant {
    pub const ALL: [Variant; 4] = [Variant::Ours, Variant::Dimarogonas, Variant::Krick, Variant::OursNoAffine];

    pub fn label(self) -> &'static str {
        match self {
            Variant::Ours => "ours (18), α_G = 10 α_H",
            Variant::Dimarogonas => "[23] Dimarogonas",
            Variant::Krick => "[26] Krick",
            Variant::OursNoAffine => "ours (18), α_G = 0",
        }
    }

    pub fn color(self) -> plotters::style::RGBColor {
        match self {
            Variant::Ours => plot::OURS,
            Variant::Dimarogonas => plot::DIMAROGONAS,
            Variant::Krick => plot::KRICK,
            Variant::OursNoAffine => plot::OURS_NO_AFFINE,
        }
    }

    /// The law and gains. α_H = 1/s for every controller except [26], whose command is cubic
    /// in the distances: its α_H is divided by N s_d² ρ² (ρ the shape's RMS radius), which
    /// gives its linearisation at the target rates of the same order as the others' (without
    /// it, the 0.01 s explicit step of [26] is unstable from this start).
    pub fn controller(self, n: usize, rho: f64) -> (Law, Gains) {
        let base = Gains { alpha_h: 1.0, alpha_g: 0.0, alpha_0: 1.0, alpha_theta: 1.0, alpha_s: 1.0, alpha_hd: 1.0 };
        match self {
            Variant::Ours => (Law::Decoupled, Gains { alpha_g: 10.0, ..base }),
            Variant::Dimarogonas => (Law::Dimarogonas, base),
            Variant::Krick => {
                (Law::Krick, Gains { alpha_h: 1.0 / (n as f64 * TARGET_SCALE * TARGET_SCALE * rho * rho), ..base })
            }
            Variant::OursNoAffine => (Law::Decoupled, base),
        }
    }
}

/// The desired shape C: a regular hexagon of unit radius, robots counter-clockwise.
pub fn hexagon() -> Vec<Vec3> {
    (0..6)
        .map(|i| {
            let a = PI / 3.0 * i as f64;
            Vec3::new(a.cos(), a.sin(), 0.0)
        })
        .collect()
}

/// A star-shaped start: robot i at radius `radii[i]` and angle 60° i + `jitter[i]` (degrees)
/// about `centroid`, the whole turned by `rotation_deg`. Angles stay in increasing order, so
/// the polygon is simple; alternating radii make it strongly non-affine.
pub fn star(radii: &[f64], jitter_deg: &[f64], rotation_deg: f64, centroid: Vec3) -> Vec<Vec3> {
    radii
        .iter()
        .zip(jitter_deg)
        .enumerate()
        .map(|(i, (r, j))| {
            let a = (60.0 * i as f64 + j + rotation_deg).to_radians();
            centroid + Vec3::new(a.cos(), a.sin(), 0.0) * *r
        })
        .collect()
}

/// The start of the figure: a six-pointed star of alternating long and short arms, turned by
/// 170° against the shape, so that the target is 140° away in rotation and the deformation is
/// far from any similarity or affinity of the hexagon.
pub fn figure_start() -> Vec<Vec3> {
    star(&[2.0, 0.5, 1.7, 0.6, 2.2, 0.45], &[0.0, 10.0, -5.0, 12.0, 0.0, -10.0], 170.0, Vec3::new(-1.0, -0.5, 0.0))
}

/// The mission of one controller from `start`.
pub fn mission(v: Variant, start: &[Vec3], duration_s: f64) -> Result<Mission, SpecError> {
    let shape = hexagon();
    let rho = Formation::new(Dim::D2, &shape).expect("a regular hexagon is not degenerate").rms_radius();
    let (law, gains) = v.controller(shape.len(), rho);
    let target = Vec3::new(TARGET_CENTROID.0, TARGET_CENTROID.1, 0.0);
    MissionBuilder::new("large-deformation", Dim::D2, law)
        .shape(&shape)
        .start(start)
        .target(TargetKeys::new(target, TARGET_DEG, TARGET_SCALE))
        .gains(gains)
        .duration_s(duration_s)
        .build()
}

/// What one controller did from one start.
#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    pub controller: Variant,
    pub label: &'static str,
    pub law: &'static str,
    pub alpha_h: f64,
    pub alpha_g: f64,
    /// Whether the polygon self-intersected at any sample after t = 0.
    pub self_intersects: bool,
    /// Fraction of the samples at which it did.
    pub self_intersecting_fraction: f64,
    /// Number of separate episodes (simple → self-intersecting transitions).
    pub self_intersection_episodes: usize,
    pub first_self_intersection_s: Option<f64>,
    pub final_gamma: f64,
    pub final_e0: f64,
    pub final_e_theta_deg: f64,
    pub final_e_s: f64,
    /// The shape alone reached: √(2γ/N)/(s_d ρ) within the shape tolerance (1 %) at the end.
    /// [26] controls no rotation, so this is its fair criterion.
    pub shape_reached: bool,
    /// The full target reached (shape, centroid, rotation and scale within tolerance).
    pub reached: bool,
    pub reach_time_s: Option<f64>,
}

fn outcome(v: Variant, m: &Mission, tr: &Trace) -> Outcome {
    let flags: Vec<bool> = tr.q.iter().map(|q| self_intersects(q)).collect();
    let crossing = flags.iter().skip(1).filter(|&&f| f).count();
    let episodes = flags.windows(2).filter(|w| !w[0] && w[1]).count();
    let first = flags.iter().skip(1).position(|&f| f).map(|k| tr.t[k + 1]);
    let last = tr.metrics.last().expect("samples");
    Outcome {
        controller: v,
        label: v.label(),
        law: m.controller.law.name(),
        alpha_h: m.controller.gains.alpha_h,
        alpha_g: m.controller.gains.alpha_g,
        self_intersects: crossing > 0,
        self_intersecting_fraction: crossing as f64 / (flags.len() - 1).max(1) as f64,
        self_intersection_episodes: episodes,
        first_self_intersection_s: first,
        final_gamma: last.gamma,
        final_e0: last.e_0.norm(),
        final_e_theta_deg: last.e_theta.to_degrees(),
        final_e_s: last.e_s,
        shape_reached: {
            let len = TARGET_SCALE * m.formation().rms_radius();
            (2.0 * last.gamma / m.n() as f64).sqrt() / len <= m.tolerance.shape
        },
        reached: tr.converged(),
        reach_time_s: tr.reached[0],
    }
}

/// One controller over the batch of random starts.
#[derive(Clone, Debug, Serialize)]
pub struct BatchOutcome {
    pub controller: Variant,
    pub runs: usize,
    /// Runs whose polygon self-intersected at some point.
    pub self_intersecting_runs: usize,
    /// Runs that end in the desired shape (any rotation).
    pub shape_reached_runs: usize,
    /// Runs that reach the full target.
    pub reached_runs: usize,
    /// Median final γ.
    pub median_final_gamma: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub seed: u64,
    pub quick: bool,
    pub duration_s: f64,
    pub start: Vec<[f64; 2]>,
    pub start_self_intersects: bool,
    pub figure: Vec<Outcome>,
    /// Random star-shaped starts: radii in [0.3, 2.2], angular jitter ±20°, any rotation.
    pub batch: Vec<BatchOutcome>,
    pub snapshot_times_s: Vec<f64>,
}

impl Results {
    pub fn summary(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .figure
            .iter()
            .map(|o| {
                format!(
                    "{:<26} self-intersects: {:<5} ({:.1} % of samples, {} episodes), final γ {:.2e}, shape reached: {}, target reached: {}",
                    o.label,
                    o.self_intersects,
                    100.0 * o.self_intersecting_fraction,
                    o.self_intersection_episodes,
                    o.final_gamma,
                    o.shape_reached,
                    o.reached
                )
            })
            .collect();
        for b in &self.batch {
            out.push(format!(
                "batch {:?}: {}/{} runs self-intersect, {}/{} reach the shape, {}/{} the target",
                b.controller, b.self_intersecting_runs, b.runs, b.shape_reached_runs, b.runs, b.reached_runs, b.runs
            ));
        }
        out
    }
}

pub fn run(opts: &Options, dir: &Path) -> Result<Results, ExperimentError> {
    let duration_s = if opts.quick { 8.0 } else { 20.0 };
    let start = figure_start();
    let snapshot_times_s = vec![0.0, 0.4, 1.5, duration_s];
    let mut figure = Vec::new();
    let mut traces = Vec::new();
    for v in Variant::ALL {
        let m = mission(v, &start, duration_s)?;
        let tr = Trace::record(&opts.runner, &m)?;
        figure.push(outcome(v, &m, &tr));
        traces.push((v, m, tr));
    }

    let batch_runs = if opts.quick { 3 } else { 100 };
    let mut rng = Rng::stream(opts.seed, 0x1a);
    let starts: Vec<Vec<Vec3>> = (0..batch_runs)
        .map(|_| {
            let radii: Vec<f64> = (0..6).map(|_| rng.range(0.3, 2.2)).collect();
            let jitter: Vec<f64> = (0..6).map(|_| rng.range(-20.0, 20.0)).collect();
            star(&radii, &jitter, rng.range(-180.0, 180.0), Vec3::new(-1.0, -0.5, 0.0))
        })
        .collect();
    let mut batch = Vec::new();
    for v in Variant::ALL {
        let mut crossing = 0;
        let mut reached = 0;
        let mut shape_reached = 0;
        let mut finals = Vec::new();
        for s in &starts {
            let m = mission(v, s, duration_s)?;
            let tr = Trace::record(&opts.runner, &m)?;
            let o = outcome(v, &m, &tr);
            crossing += o.self_intersects as usize;
            reached += o.reached as usize;
            shape_reached += o.shape_reached as usize;
            finals.push(o.final_gamma);
        }
        finals.sort_by(f64::total_cmp);
        batch.push(BatchOutcome {
            controller: v,
            runs: starts.len(),
            self_intersecting_runs: crossing,
            shape_reached_runs: shape_reached,
            reached_runs: reached,
            median_final_gamma: finals[finals.len() / 2],
        });
    }

    let results = Results {
        seed: opts.seed,
        quick: opts.quick,
        duration_s,
        start: start.iter().map(|p| [p.x, p.y]).collect(),
        start_self_intersects: self_intersects(&start),
        figure,
        batch,
        snapshot_times_s: snapshot_times_s.clone(),
    };
    draw(dir, &traces, &snapshot_times_s)?;
    plot::write_json(&dir.join("results.json"), &results)?;
    Ok(results)
}

fn draw(dir: &Path, traces: &[(Variant, Mission, Trace)], times: &[f64]) -> Result<(), ExperimentError> {
    let mut scenes = Vec::new();
    for (v, m, tr) in traces {
        let f = m.formation();
        let target: Vec<(f64, f64)> = (0..m.n()).map(|i| xy(&f.target_position(&m.targets[0].target, i))).collect();
        for &t in times {
            let k = tr.at(t);
            let mut items = vec![Item::polygon(target.clone(), plot::GREY, true)];
            for i in 0..m.n() {
                items.push(Item::line(tr.path(i, 0, k), plot::OURS));
            }
            let q: Vec<(f64, f64)> = tr.q[k].iter().map(xy).collect();
            items.push(Item::polygon(q.clone(), v.color(), true));
            items.push(Item::dots(q.clone(), v.color(), 5, false));
            items.push(Item::dots(q[..1].to_vec(), v.color(), 3, true));
            let crossing = if self_intersects(&tr.q[k]) { " ✗ crossing" } else { "" };
            scenes
                .push(Scene { title: format!("{} — t = {:.1} s{crossing}", v.label(), tr.t[k]), items, view: None });
        }
    }
    plot::scenes(
        &dir.join("fig4-snapshots.svg"),
        "Fig. 4 — six robots to a hexagon (grey dashed: target; filled dot: robot 0)",
        times.len(),
        &scenes,
        true,
    )?;
    let mut gamma = Panel::new("γ (5)", "t (s)", "γ (m²)").log();
    for (v, _, tr) in traces {
        gamma = gamma.with(Series::new(v.label(), v.color(), tr.series(|m| m.gamma)));
    }
    plot::panels(&dir.join("fig4-gamma.svg"), "Fig. 4 — deformation γ", 1, &[gamma])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_affine_term_keeps_the_polygon_simple_and_reaches_the_hexagon() {
        let d = super::super::TestDir::new("large-deformation");
        let r = run(&d.opts(), &d.0).expect("experiment runs");
        assert!(!r.start_self_intersects, "the start must be a simple polygon");
        let ours = &r.figure[0];
        assert_eq!(ours.controller, Variant::Ours);
        assert!(!ours.self_intersects, "{ours:?}");
        assert!(ours.reached, "Theorem 1: (18) converges from any start: {ours:?}");
        assert!(d.0.join("fig4-snapshots.svg").exists());
        assert!(d.0.join("results.json").exists());
    }
}
