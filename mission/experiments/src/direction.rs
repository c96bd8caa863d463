//! Experiment 5 — Sec. V-E: robustness to direction errors. Every tick, every robot's command
//! is rotated by an angle uniform in [−b, b]; b sweeps 0° to 120°.
//!
//! The claim is about a gradient controller: with U_H = −∇γ (9), each robot's executed motion
//! stays in the half-plane of its own −∇_i γ while b < 90°, so γ keeps decreasing. In the
//! sampled-data system the step adds a second-order term: γ is quadratic with Hessian ≤ I, so
//! `γ_{k+1} − γ_k ≤ −dt α_H (cos b − dt α_H / 2) Σ‖∇_i γ‖²` — still a decrease for
//! cos b > dt α_H / 2 (b < 89.7° at dt = 0.01 s, α_H = 1/s). On average the rate of decrease
//! is E[cos θ] = sin b / b of the ideal one, so convergence is b / sin b times slower.
//! The full controller (18) with the affine term is measured too, beyond what the paper
//! claims: its U_0, U_θ, U_s and U_G are not gradients of γ, and rotated they can raise it.

use std::path::Path;

use mission::law::{Gains, Law};
use mission::{Mission, SpecError};
use serde::Serialize;

use super::large_deformation::{self, figure_start, Variant as Fig4};
use super::plot::{self, Panel, Series};
use super::run::Trace;
use super::{ExperimentError, Options, Runner};

/// γ must fall to this fraction of γ(0) for "converged".
const CONVERGED: f64 = 1e-3;
/// Below this fraction of γ(0) rounding dominates and rises are not counted.
const FLOOR: f64 = 1e-9;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Controller {
    /// U_H alone (9), the gradient of γ: α_H = 1, everything else 0.
    Gradient,
    /// The full controller (18) with α_G = 10 α_H, as in Fig. 4.
    Full,
}

impl Controller {
    fn label(self) -> &'static str {
        match self {
            Controller::Gradient => "U_H = −∇γ (9)",
            Controller::Full => "U_f (18), α_G = 10 α_H",
        }
    }
}

pub fn mission(c: Controller, bound_deg: f64, seed: u64, duration_s: f64) -> Result<Mission, SpecError> {
    let mut m = large_deformation::mission(Fig4::Ours, &figure_start(), duration_s)?;
    if c == Controller::Gradient {
        // Validation asks for positive gains; the experiment zeroes them on purpose to isolate
        // the gradient term.
        m.controller.law = Law::Similarity;
        m.controller.gains =
            Gains { alpha_h: 1.0, alpha_g: 0.0, alpha_0: 0.0, alpha_theta: 0.0, alpha_s: 0.0, alpha_hd: 0.0 };
    }
    m.world.direction_error_deg = bound_deg;
    m.world.seed = seed;
    Ok(m)
}

/// One run's γ record, reduced.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct RunStats {
    /// Ticks at which γ rose by more than 1e-12 γ(0) (above the rounding floor).
    pub increases: usize,
    /// The largest rise, relative to γ(0).
    pub max_rise: f64,
    /// Time for γ to fall below 1e-3 γ(0), if it did.
    pub converge_s: Option<f64>,
}

pub fn stats(runner: &Runner, m: &Mission) -> Result<RunStats, ExperimentError> {
    // Through `Trace::record`, so that these could run through the runtime too.
    let tr = Trace::record(runner, m)?;
    let mut prev: Option<f64> = None;
    let mut g0 = 0.0;
    let mut increases = 0;
    let mut max_rise: f64 = 0.0;
    let mut converge_s = None;
    for (t, metrics) in tr.t.iter().zip(&tr.metrics) {
        let g = metrics.gamma;
        match prev {
            None => g0 = g,
            Some(p) => {
                if p > FLOOR * g0 && g - p > 1e-12 * g0 {
                    increases += 1;
                    max_rise = max_rise.max((g - p) / g0);
                }
            }
        }
        if converge_s.is_none() && g <= CONVERGED * g0 {
            converge_s = Some(*t);
        }
        prev = Some(g);
    }
    Ok(RunStats { increases, max_rise, converge_s })
}

/// One bound, one controller, over the seeds.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub controller: Controller,
    pub bound_deg: f64,
    pub runs: usize,
    /// Runs in which γ never rose.
    pub monotone_runs: usize,
    pub total_increases: usize,
    pub max_rise: f64,
    pub converged_runs: usize,
    /// Mean time to 1e-3 γ(0) over the runs that got there.
    pub mean_converge_s: Option<f64>,
    /// That time over the error-free one.
    pub slowdown: Option<f64>,
    /// b / sin b, the slowdown the mean rate predicts for the gradient (Sec. V-E reasoning).
    pub predicted_slowdown: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub seed: u64,
    pub quick: bool,
    pub duration_s: f64,
    pub rows: Vec<Row>,
}

impl Results {
    pub fn summary(&self) -> Vec<String> {
        self.rows
            .iter()
            .map(|r| {
                format!(
                    "{:<24} b = {:>5.1}°: monotone {}/{}, converged {}/{}, slowdown {} (b/sin b = {:.2})",
                    r.controller.label(),
                    r.bound_deg,
                    r.monotone_runs,
                    r.runs,
                    r.converged_runs,
                    r.runs,
                    r.slowdown.map_or("—".into(), |s| format!("{s:.2}")),
                    r.predicted_slowdown
                )
            })
            .collect()
    }
}

/// The bounds swept (degrees).
pub fn bounds(quick: bool) -> Vec<f64> {
    if quick {
        vec![0.0, 45.0, 85.0, 120.0]
    } else {
        vec![0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 85.0, 89.0, 90.0, 95.0, 105.0, 120.0]
    }
}

pub fn run(opts: &Options, dir: &Path) -> Result<Results, ExperimentError> {
    let duration_s = if opts.quick { 12.0 } else { 30.0 };
    let seeds = if opts.quick { 2 } else { 10 };
    let mut rows = Vec::new();
    for c in [Controller::Gradient, Controller::Full] {
        let mut base_time = None;
        for b in bounds(opts.quick) {
            let all: Vec<RunStats> = (0..seeds)
                .map(|k| stats(&opts.runner, &mission(c, b, opts.seed.wrapping_mul(100).wrapping_add(k), duration_s)?))
                .collect::<Result<_, _>>()?;
            let times: Vec<f64> = all.iter().filter_map(|s| s.converge_s).collect();
            let mean = (!times.is_empty()).then(|| times.iter().sum::<f64>() / times.len() as f64);
            if b == 0.0 {
                base_time = mean;
            }
            let br = b.to_radians();
            rows.push(Row {
                controller: c,
                bound_deg: b,
                runs: all.len(),
                monotone_runs: all.iter().filter(|s| s.increases == 0).count(),
                total_increases: all.iter().map(|s| s.increases).sum(),
                max_rise: all.iter().map(|s| s.max_rise).fold(0.0, f64::max),
                converged_runs: times.len(),
                mean_converge_s: mean,
                slowdown: mean.zip(base_time).map(|(t, t0)| t / t0),
                predicted_slowdown: if b == 0.0 { 1.0 } else { br / br.sin() },
            });
        }
    }
    draw(dir, opts, duration_s, &rows)?;
    let results = Results { seed: opts.seed, quick: opts.quick, duration_s, rows };
    plot::write_json(&dir.join("results.json"), &results)?;
    Ok(results)
}

fn draw(dir: &Path, opts: &Options, duration_s: f64, rows: &[Row]) -> Result<(), ExperimentError> {
    // γ(t) of one seed for a few bounds, for each controller.
    let shown = if opts.quick { vec![0.0, 85.0, 120.0] } else { vec![0.0, 45.0, 85.0, 105.0, 120.0] };
    let mut panels = Vec::new();
    for c in [Controller::Gradient, Controller::Full] {
        let mut p = Panel::new(format!("γ(t), {}", c.label()), "t (s)", "γ (m²)").log();
        for (j, &b) in shown.iter().enumerate() {
            let tr = Trace::record(&opts.runner, &mission(c, b, opts.seed.wrapping_mul(100), duration_s)?)?;
            p = p.with(Series::new(format!("b = {b}°"), plot::robot_color(j), tr.series(|m| m.gamma)));
        }
        panels.push(p);
    }
    let mut mono = Panel::new("runs with γ monotone (fraction)", "bound b (°)", "fraction");
    let mut slow = Panel::new("slowdown to γ = 1e-3 γ(0)", "bound b (°)", "× error-free time");
    for c in [Controller::Gradient, Controller::Full] {
        let rs: Vec<&Row> = rows.iter().filter(|r| r.controller == c).collect();
        let color = if c == Controller::Gradient { plot::OURS } else { plot::KRICK };
        mono = mono.with(Series::new(
            c.label(),
            color,
            rs.iter().map(|r| (r.bound_deg, r.monotone_runs as f64 / r.runs as f64)).collect(),
        ));
        slow = slow.with(Series::new(
            c.label(),
            color,
            rs.iter().filter_map(|r| r.slowdown.map(|s| (r.bound_deg, s))).collect(),
        ));
    }
    let predicted: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.controller == Controller::Gradient)
        .map(|r| (r.bound_deg, r.predicted_slowdown))
        .collect();
    slow = slow.with(Series::new("b / sin b", plot::GREY, predicted).dashed());
    panels.push(mono);
    panels.push(slow);
    plot::panels(&dir.join("direction-errors.svg"), "Sec. V-E — commands rotated by up to ±b every tick", 2, &panels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gradient_keeps_gamma_decreasing_under_direction_errors_below_90_degrees() {
        for b in [30.0, 60.0, 85.0] {
            for seed in 0..2 {
                let s = stats(&Runner::Centralized, &mission(Controller::Gradient, b, seed, 6.0).unwrap()).unwrap();
                assert_eq!(s.increases, 0, "b = {b}°, seed {seed}: {s:?}");
            }
        }
    }

    #[test]
    fn beyond_90_degrees_gamma_does_rise() {
        // The test of the test: the monotonicity check can fail.
        let s = stats(&Runner::Centralized, &mission(Controller::Gradient, 150.0, 0, 3.0).unwrap()).unwrap();
        assert!(s.increases > 0, "{s:?}");
    }

    #[test]
    fn the_sweep_writes_its_figure_and_numbers() {
        let d = super::super::TestDir::new("direction");
        let r = run(&d.opts(), &d.0).expect("experiment runs");
        let grad_0 = r.rows.iter().find(|r| r.controller == Controller::Gradient && r.bound_deg == 0.0).expect("row");
        assert_eq!(grad_0.monotone_runs, grad_0.runs);
        assert!(d.0.join("direction-errors.svg").exists() && d.0.join("results.json").exists());
    }
}
