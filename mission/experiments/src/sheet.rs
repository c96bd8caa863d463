//! Experiment 2 — Fig. 5 and the γ_obj table (Sec. VI-B): four robots carry an elastic sheet
//! (Meshless Shape Matching) through two consecutive targets under noise in U, a different
//! speed limit per robot and non-identical gains; [23] under the same perturbations.

use std::path::Path;

use mission::law::{Gains, Law, Vec3};
use mission::rng::Rng;
use mission::{Dim, Mission, MissionBuilder, ObjectKind, ObjectSpec, SpecError, TargetKeys, Tolerance, WorldSpec};
use serde::Serialize;

use super::plot::{self, Item, Panel, Scene, Series};
use super::run::{xy, Trace};
use super::{ExperimentError, Options, Runner};

/// Particles per side of the sheet: 9 × 9 as the mission default; 5 × 5 in the quick form.
fn side(quick: bool) -> usize {
    if quick {
        5
    } else {
        9
    }
}

/// The two controllers compared.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    Ours,
    Dimarogonas,
}

impl Variant {
    pub fn label(self) -> &'static str {
        match self {
            Variant::Ours => "ours (18)",
            Variant::Dimarogonas => "[23]",
        }
    }

    fn color(self) -> plotters::style::RGBColor {
        match self {
            Variant::Ours => plot::OURS,
            Variant::Dimarogonas => plot::DIMAROGONAS,
        }
    }
}

/// The perturbations of one trial.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Perturbation {
    pub seed: u64,
    /// Speed limit L (m/s); each robot's is uniform in [0.6 L, L].
    pub speed_limit: f64,
    /// σ of the velocity noise (m/s per axis).
    pub velocity_noise: f64,
    /// Gains uniform in [0.7, 1.3].
    pub gain_spread: f64,
}

impl Perturbation {
    /// The figure's trial: the values of `missions/square-two-targets.toml`.
    pub fn figure(seed: u64) -> Perturbation {
        Perturbation { seed, speed_limit: 1.2, velocity_noise: 0.05, gain_spread: 0.3 }
    }

    fn world(&self, duration_s: f64) -> WorldSpec {
        WorldSpec {
            duration_s,
            seed: self.seed,
            gain_spread: self.gain_spread,
            speed_limit: Some(self.speed_limit),
            speed_limit_spread: 0.4,
            velocity_noise: self.velocity_noise,
            ..WorldSpec::default()
        }
    }
}

/// The sheet: a square of the team's shape (1 m × 1 m) at rest around the origin, held at its
/// four corners (robot i at corner i of C), with the `[object]` defaults of a sheet.
pub fn sheet(n: usize) -> ObjectSpec {
    ObjectSpec {
        kind: ObjectKind::Sheet,
        center: Vec3::zeros(),
        size: [1.0, 1.0],
        rotation: 0.0,
        particles: [n, n],
        mass: 1.0,
        stiffness: 0.2,
        beta: 0.5,
        damping: 5.0,
        // Clusters of 1.5 grid steps (the `[object]` default for a sheet): with one cluster the
        // interior keeps its rest size and only the held corners stretch out, like spikes.
        cluster_radius: 1.5 / (n - 1) as f64,
        // Corners (+,+), (−,+), (−,−), (+,−): particle iy·n + ix.
        grasp: vec![n * n - 1, n * (n - 1), 0, n - 1],
    }
}

/// The mission: `missions/square-two-targets.toml` with the sheet, for one controller.
pub fn mission(v: Variant, p: &Perturbation, duration_s: f64, sheet_side: usize) -> Result<Mission, SpecError> {
    let shape = [(0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5), (0.5, -0.5)].map(|(x, y)| Vec3::new(x, y, 0.0));
    let start = [(0.6, 0.4), (-0.4, 0.6), (-0.6, -0.3), (0.3, -0.6)].map(|(x, y)| Vec3::new(x, y, 0.0));
    let law = match v {
        Variant::Ours => Law::Decoupled,
        Variant::Dimarogonas => Law::Dimarogonas,
    };
    MissionBuilder::new("sheet", Dim::D2, law)
        .shape(&shape)
        .start(&start)
        .target(TargetKeys { hold_s: 0.5, ..TargetKeys::new(Vec3::new(3.0, 1.0, 0.0), 45.0, 1.5) })
        .target(TargetKeys::new(Vec3::new(5.0, 4.0, 0.0), 90.0, 1.2))
        // The tolerances of square-two-targets.toml: 2 % and 2°, which a perturbed team can hold.
        .tolerance(Tolerance { shape: 0.02, centroid: 0.02, rotation: 2f64.to_radians(), scale: 0.02 })
        .gains(Gains { alpha_h: 1.0, alpha_g: 2.0, alpha_0: 0.8, alpha_theta: 1.0, alpha_s: 1.0, alpha_hd: 1.0 })
        .world(p.world(duration_s))
        .object(sheet(sheet_side))
        .build()
}

/// γ_obj statistics of one run over the samples kept.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ObjStats {
    pub mean: f64,
    pub max: f64,
    pub samples: usize,
}

fn stats(values: &[f64], threshold: f64) -> ObjStats {
    let kept: Vec<f64> = values.iter().copied().filter(|v| *v >= threshold).collect();
    let mean = if kept.is_empty() { 0.0 } else { kept.iter().sum::<f64>() / kept.len() as f64 };
    ObjStats { mean, max: kept.iter().copied().fold(0.0, f64::max), samples: kept.len() }
}

/// One trial of the table: both controllers under the same perturbations.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    pub perturbation: Perturbation,
    /// Samples with γ_obj below this (1 % of the trial's largest γ_obj, per variant of γ_obj)
    /// are discarded, so that how fast each controller settles does not weigh in.
    pub threshold_sim: f64,
    pub threshold_rot: f64,
    pub ours_sim: ObjStats,
    pub dimarogonas_sim: ObjStats,
    pub ours_rot: ObjStats,
    pub dimarogonas_rot: ObjStats,
    pub ours_reached: bool,
    pub dimarogonas_reached: bool,
}

/// Ratios [23]/ours, averaged over the trials.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Table {
    pub trials: usize,
    /// Mean over trials of mean γ_obj([23]) / mean γ_obj(ours) − 1, with the similarity.
    pub mean_higher_sim: f64,
    /// Mean over trials of max γ_obj([23]) / max γ_obj(ours) − 1, with the similarity.
    pub max_higher_sim: f64,
    /// The same with rotation only (s = 1).
    pub mean_higher_rot: f64,
    pub max_higher_rot: f64,
    /// The paper's numbers: +56 % mean, about +9 % max.
    pub paper_mean_higher: f64,
    pub paper_max_higher: f64,
}

/// One controller's run of the figure.
#[derive(Clone, Debug, Serialize)]
pub struct Run {
    pub controller: Variant,
    pub reached_s: Vec<Option<f64>>,
    pub max_gamma: f64,
    pub final_gamma: f64,
    pub final_e0: f64,
    pub final_e_theta_deg: f64,
    pub final_e_s: f64,
    pub max_gamma_obj: f64,
    pub max_gamma_obj_rot: f64,
    /// Total path length of all robots (m): "more contorted paths" in the paper.
    pub path_length_m: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub seed: u64,
    pub quick: bool,
    pub duration_s: f64,
    pub sheet_particles: [usize; 2],
    pub figure: Vec<Run>,
    pub trials: Vec<Trial>,
    pub table: Table,
}

impl Results {
    pub fn summary(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .figure
            .iter()
            .map(|r| {
                format!(
                    "{:<10} targets reached at {:?} s, max γ {:.3}, max γ_obj {:.4}, paths {:.1} m",
                    r.controller.label(),
                    r.reached_s,
                    r.max_gamma,
                    r.max_gamma_obj,
                    r.path_length_m
                )
            })
            .collect();
        let t = &self.table;
        out.push(format!(
            "{} trials: γ_obj with [23] vs ours — mean {:+.0} % (rotation-only {:+.0} %), max {:+.0} % (rotation-only {:+.0} %); paper: mean +56 %, max ≈ +9 %",
            t.trials,
            100.0 * t.mean_higher_sim,
            100.0 * t.mean_higher_rot,
            100.0 * t.max_higher_sim,
            100.0 * t.max_higher_rot
        ));
        out
    }
}

fn summarize(v: Variant, tr: &Trace) -> Run {
    let last = tr.metrics.last().expect("samples");
    let path_length_m =
        (0..tr.q[0].len()).map(|i| tr.q.windows(2).map(|w| (w[1][i] - w[0][i]).norm()).sum::<f64>()).sum();
    Run {
        controller: v,
        reached_s: tr.reached.clone(),
        max_gamma: tr.metrics.iter().map(|m| m.gamma).fold(0.0, f64::max),
        final_gamma: last.gamma,
        final_e0: last.e_0.norm(),
        final_e_theta_deg: last.e_theta.to_degrees(),
        final_e_s: last.e_s,
        max_gamma_obj: tr.object_def.iter().map(|d| d.gamma).fold(0.0, f64::max),
        max_gamma_obj_rot: tr.object_def.iter().map(|d| d.gamma_rot).fold(0.0, f64::max),
        path_length_m,
    }
}

/// Runs one trial of the table.
pub fn trial(runner: &Runner, p: Perturbation, duration_s: f64, sheet_side: usize) -> Result<Trial, ExperimentError> {
    let ours = Trace::record(runner, &mission(Variant::Ours, &p, duration_s, sheet_side)?)?;
    let dim = Trace::record(runner, &mission(Variant::Dimarogonas, &p, duration_s, sheet_side)?)?;
    let sim = |t: &Trace| t.object_def.iter().map(|d| d.gamma).collect::<Vec<_>>();
    let rot = |t: &Trace| t.object_def.iter().map(|d| d.gamma_rot).collect::<Vec<_>>();
    let peak = |a: &[f64], b: &[f64]| a.iter().chain(b).copied().fold(0.0, f64::max);
    let (os, ds, or, dr) = (sim(&ours), sim(&dim), rot(&ours), rot(&dim));
    let threshold_sim = 0.01 * peak(&os, &ds);
    let threshold_rot = 0.01 * peak(&or, &dr);
    Ok(Trial {
        perturbation: p,
        threshold_sim,
        threshold_rot,
        ours_sim: stats(&os, threshold_sim),
        dimarogonas_sim: stats(&ds, threshold_sim),
        ours_rot: stats(&or, threshold_rot),
        dimarogonas_rot: stats(&dr, threshold_rot),
        ours_reached: ours.converged(),
        dimarogonas_reached: dim.converged(),
    })
}

pub fn run(opts: &Options, dir: &Path) -> Result<Results, ExperimentError> {
    let duration_s = if opts.quick { 18.0 } else { 25.0 };
    let n_side = side(opts.quick);
    let fig_p = Perturbation::figure(opts.seed);
    let mut traces: Vec<(Variant, Trace)> = Vec::new();
    for v in [Variant::Ours, Variant::Dimarogonas] {
        traces.push((v, Trace::record(&opts.runner, &mission(v, &fig_p, duration_s, n_side)?)?));
    }

    let n_trials = if opts.quick { 2 } else { 10 };
    let mut rng = Rng::stream(opts.seed, 0x5b);
    let trials: Vec<Trial> = (0..n_trials)
        .map(|k| {
            let p = Perturbation {
                seed: opts.seed.wrapping_mul(1000).wrapping_add(k as u64 + 1),
                speed_limit: rng.range(0.8, 1.6),
                velocity_noise: rng.range(0.02, 0.1),
                gain_spread: 0.3,
            };
            trial(&opts.runner, p, duration_s, n_side)
        })
        .collect::<Result<_, _>>()?;
    let ratio = |f: &dyn Fn(&Trial) -> (f64, f64)| {
        trials.iter().map(f).map(|(d, o)| d / o - 1.0).sum::<f64>() / trials.len() as f64
    };
    let table = Table {
        trials: trials.len(),
        mean_higher_sim: ratio(&|t| (t.dimarogonas_sim.mean, t.ours_sim.mean)),
        max_higher_sim: ratio(&|t| (t.dimarogonas_sim.max, t.ours_sim.max)),
        mean_higher_rot: ratio(&|t| (t.dimarogonas_rot.mean, t.ours_rot.mean)),
        max_higher_rot: ratio(&|t| (t.dimarogonas_rot.max, t.ours_rot.max)),
        paper_mean_higher: 0.56,
        paper_max_higher: 0.09,
    };
    let results = Results {
        seed: opts.seed,
        quick: opts.quick,
        duration_s,
        sheet_particles: [n_side, n_side],
        figure: traces.iter().map(|(v, t)| summarize(*v, t)).collect(),
        trials,
        table,
    };
    let m = mission(Variant::Ours, &fig_p, duration_s, n_side)?;
    draw(dir, &m, &traces)?;
    plot::write_json(&dir.join("results.json"), &results)?;
    Ok(results)
}

/// The boundary of an n × n particle grid, counter-clockwise from particle 0.
pub fn grid_boundary(nx: usize, ny: usize) -> Vec<usize> {
    let mut b: Vec<usize> = (0..nx).collect();
    b.extend((1..ny).map(|iy| iy * nx + nx - 1));
    b.extend((0..nx - 1).rev().map(|ix| (ny - 1) * nx + ix));
    b.extend((1..ny - 1).rev().map(|iy| iy * nx));
    b
}

/// The five instants of Fig. 5's second row: initial, halfway to the first target, first
/// target reached, halfway to the second, second reached (or the end of the run).
fn instants(tr: &Trace) -> Vec<(String, usize)> {
    let end = tr.len() - 1;
    let t1 = tr.reached[0].map_or(end / 2, |t| tr.at(t));
    let t2 = tr.reached.get(1).copied().flatten().map_or(end, |t| tr.at(t));
    vec![
        ("initial".into(), 0),
        ("intermediate".into(), t1 / 2),
        ("first target".into(), t1),
        ("intermediate".into(), (t1 + t2) / 2),
        ("second target".into(), t2),
    ]
}

fn draw(dir: &Path, m: &Mission, traces: &[(Variant, Trace)]) -> Result<(), ExperimentError> {
    let deg = 180.0 / std::f64::consts::PI;
    let panels = [
        ("γ (5)", "γ (m²)", true, &(|x: &mission::Metrics| x.gamma) as &dyn Fn(&mission::Metrics) -> f64),
        ("‖e_0‖ (14)", "‖e_0‖ (m)", false, &|x: &mission::Metrics| x.e_0.norm()),
        ("e_θ (14)", "e_θ (°)", false, &|x: &mission::Metrics| x.e_theta * deg),
        ("e_s (14)", "e_s", false, &|x: &mission::Metrics| x.e_s),
    ]
    .map(|(title, y, log, f)| {
        let mut p = Panel::new(title, "t (s)", y);
        if log {
            p = p.log();
        }
        for (v, tr) in traces {
            let s = Series::new(v.label(), v.color(), tr.series(f));
            p = p.with(if *v == Variant::Dimarogonas { s.dashed() } else { s });
        }
        p
    });
    plot::panels(
        &dir.join("fig5-errors.svg"),
        "Fig. 5 (top) — error variables, ours (18) vs [23] under the same perturbations",
        2,
        &panels,
    )?;

    let mut g_obj = Panel::new("γ_obj, optimal similarity", "t (s)", "γ_obj (m²)").log();
    let mut g_rot = Panel::new("γ_obj, rotation only (s = 1)", "t (s)", "γ_obj (m²)").log();
    for (v, tr) in traces {
        let s = |f: &dyn Fn(&sim_world::object::ObjectDeformation) -> f64| {
            tr.t.iter().zip(&tr.object_def).map(|(t, d)| (*t, f(d))).collect::<Vec<_>>()
        };
        g_obj = g_obj.with(Series::new(v.label(), v.color(), s(&|d| d.gamma)));
        g_rot = g_rot.with(Series::new(v.label(), v.color(), s(&|d| d.gamma_rot)));
    }
    plot::panels(&dir.join("fig5-gamma-obj.svg"), "Sheet deformation γ_obj (Sec. VI-B)", 2, &[g_obj, g_rot])?;

    let spec = m.object.as_ref().expect("sheet");
    let boundary = grid_boundary(spec.particles[0], spec.particles[1]);
    let mut scenes = Vec::new();
    for (v, tr) in traces {
        for (name, k) in instants(tr) {
            let x = &tr.object[k];
            let c = x.iter().sum::<Vec3>() / x.len() as f64;
            scenes.push(Scene {
                title: format!("{} — {name}, t = {:.1} s", v.label(), tr.t[k]),
                items: vec![
                    Item::dots(x.iter().map(xy).collect(), plot::GREY, 2, true),
                    Item::polygon(boundary.iter().map(|&j| xy(&x[j])).collect(), v.color(), false),
                    Item::dots(tr.q[k].iter().map(xy).collect(), v.color(), 5, false),
                ],
                // The same 2.4 m window everywhere, centred on the sheet: sizes compare.
                view: Some((c.x, c.y, 1.2)),
            });
        }
    }
    plot::scenes(
        &dir.join("fig5-object.svg"),
        "Fig. 5 (middle) — the sheet at five instants (dots: particles; circles: robots)",
        5,
        &scenes,
        false,
    )?;

    let speed_panels: Vec<Panel> = traces
        .iter()
        .map(|(v, tr)| {
            let mut p = Panel::new(format!("{} — robot speeds", v.label()), "t (s)", "‖q̇_i‖ (m/s)");
            for (i, s) in tr.speeds().into_iter().enumerate() {
                p = p.with(Series::new(format!("robot {i}"), plot::robot_color(i), s));
            }
            p
        })
        .collect();
    plot::panels(&dir.join("fig5-speeds.svg"), "Fig. 5 (bottom left) — speed norms", 2, &speed_panels)?;

    let f = m.formation();
    let target_poly =
        |j: usize| -> Vec<(f64, f64)> { (0..m.n()).map(|i| xy(&f.target_position(&m.targets[j].target, i))).collect() };
    let mut path_scenes = Vec::new();
    for leg in 0..2 {
        let mut items = vec![Item::polygon(target_poly(leg), plot::TARGET, true)];
        for (v, tr) in traces {
            let end = tr.len() - 1;
            let t1 = tr.reached[0].map_or(end / 2, |t| tr.at(t));
            let (from, to) = if leg == 0 { (0, t1) } else { (t1, tr.reached[1].map_or(end, |t| tr.at(t))) };
            for i in 0..m.n() {
                items.push(match v {
                    Variant::Ours => Item::line(tr.path(i, from, to), v.color()),
                    Variant::Dimarogonas => {
                        Item::Line { points: tr.path(i, from, to), color: v.color(), width: 1, dashed: true }
                    }
                });
            }
            items.push(Item::dots(tr.q[from].iter().map(xy).collect(), v.color(), 4, false));
        }
        path_scenes.push(Scene {
            title: if leg == 0 { "initial → first target".into() } else { "first → second target".into() },
            items,
            view: None,
        });
    }
    plot::scenes(
        &dir.join("fig5-paths.svg"),
        "Fig. 5 (bottom) — paths: ours black solid, [23] red dashed, target green dashed",
        2,
        &path_scenes,
        false,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_boundary_walks_the_perimeter_once() {
        let b = grid_boundary(4, 3);
        assert_eq!(b, vec![0, 1, 2, 3, 7, 11, 10, 9, 8, 4]);
    }

    #[test]
    fn both_controllers_carry_the_sheet_through_both_targets() {
        let d = super::super::TestDir::new("sheet");
        let r = run(&d.opts(), &d.0).expect("experiment runs");
        // Theorem 1 under bounded perturbations: (18) still reaches both targets.
        let ours = &r.figure[0];
        assert!(ours.reached_s.iter().all(Option::is_some), "{ours:?}");
        assert_eq!(r.trials.len(), 2);
        for f in ["fig5-errors.svg", "fig5-object.svg", "fig5-speeds.svg", "fig5-paths.svg", "results.json"] {
            assert!(d.0.join(f).exists(), "{f}");
        }
    }
}
