//! Experiment 6 — beyond the paper: message delay and dropout. The simulator runs the
//! runtime's world and agent nodes, whose emulated links (`mission::link`) delay every
//! message — world → robot sensing, robot → robot broadcasts, robot → world commands — by a
//! fixed time and drop each with a probability, free-running on a virtual clock. Swept for the hexagon of Fig. 4 and the sheet
//! of Sec. VI-B; per cell: reached or not, time to the (last) target, the worst excursion of an
//! inter-robot distance outside the bounds of Prop. 3, and for the sheet the largest γ_obj.

use std::path::Path;

use mission::law::DistanceBounds;
use mission::{Mission, SpecError};
use serde::Serialize;

use super::large_deformation::{self, figure_start, Variant as Fig4};
use super::plot;
use super::run::run_with;
use super::sheet::{self, Perturbation, Variant as Sheet};
use super::{ExperimentError, Options};

/// The command watchdog of the sweep (ms). The default (5 control periods, ≥ 100 ms) stops
/// every robot once the command loop's age passes it — at 100 ms one-way delay nothing would
/// move at all. 1 s lets the sweep measure the control law, not the watchdog.
const WATCHDOG_MS: f64 = 1000.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    Hexagon,
    Sheet,
}

impl Scenario {
    fn name(self) -> &'static str {
        match self {
            Scenario::Hexagon => "hexagon",
            Scenario::Sheet => "sheet",
        }
    }

    fn mission(self, quick: bool, seed: u64) -> Result<Mission, SpecError> {
        let mut m = match self {
            Scenario::Hexagon => {
                large_deformation::mission(Fig4::Ours, &figure_start(), if quick { 10.0 } else { 20.0 })?
            }
            Scenario::Sheet => {
                // The sheet mission without its actuation perturbations: this sweep isolates the
                // network.
                let p = Perturbation { seed, speed_limit: 1.2, velocity_noise: 0.0, gain_spread: 0.0 };
                let mut m =
                    sheet::mission(Sheet::Ours, &p, if quick { 16.0 } else { 30.0 }, if quick { 5 } else { 9 })?;
                m.world.speed_limit = None;
                m.world.speed_limit_spread = 0.0;
                m
            }
        };
        m.world.seed = seed;
        m.world.watchdog_ms = Some(WATCHDOG_MS);
        Ok(m)
    }
}

/// One cell of the sweep.
#[derive(Clone, Debug, Serialize)]
pub struct Cell {
    pub delay_ms: f64,
    pub dropout: f64,
    /// Every target reached.
    pub reached: bool,
    /// When the last target was reached.
    pub time_s: Option<f64>,
    /// The run left the 10 km box or produced a non-finite γ: the loop went unstable.
    pub diverged: bool,
    /// max over time and pairs of the distance outside the Prop. 3 interval, in m (≤ 0: all
    /// distances stayed inside their bounds). Bounds restart at each target switch.
    pub worst_bound_violation_m: f64,
    /// The smallest inter-robot distance seen (m).
    pub min_distance_m: f64,
    /// Largest γ_obj (similarity) of the sheet; 0 for the hexagon.
    pub max_gamma_obj: f64,
}

pub(super) fn cell(m: &Mission) -> Result<Cell, ExperimentError> {
    let shape = m.shape.clone();
    let mut bounds: Option<(usize, DistanceBounds)> = None;
    let mut worst = f64::NEG_INFINITY;
    let mut min_d = f64::INFINITY;
    let mut max_obj: f64 = 0.0;
    let mut reached_at = vec![None; m.targets.len()];
    let diverged = run_with(m, |sim, s| {
        if bounds.as_ref().is_none_or(|(k, _)| *k != s.target) {
            let s_d = m.targets[s.target].target.scale;
            bounds = Some((s.target, DistanceBounds::new(m.n(), &s.metrics, s_d)));
        }
        let q = sim.positions();
        if let Some((_, b)) = &bounds {
            worst = worst.max(b.worst_violation(&shape, q));
        }
        for i in 0..q.len() {
            for j in i + 1..q.len() {
                min_d = min_d.min((q[i] - q[j]).norm());
            }
        }
        if let Some(d) = sim.object_deformation() {
            max_obj = max_obj.max(d.gamma);
        }
        if let Some(k) = s.reached {
            reached_at[k] = Some(s.t);
        }
        true
    })?;
    let reached = !diverged && reached_at.iter().all(Option::is_some);
    Ok(Cell {
        delay_ms: m.world.delay_ms,
        dropout: m.world.dropout,
        reached,
        time_s: if reached { reached_at.last().copied().flatten() } else { None },
        diverged,
        worst_bound_violation_m: worst,
        min_distance_m: min_d,
        max_gamma_obj: max_obj,
    })
}

#[derive(Clone, Debug, Serialize)]
pub struct Sweep {
    pub scenario: Scenario,
    pub law: &'static str,
    pub alpha_g: f64,
    pub duration_s: f64,
    pub delays_ms: Vec<f64>,
    pub dropouts: Vec<f64>,
    /// cells[j][i]: dropout j, delay i.
    pub cells: Vec<Vec<Cell>>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub seed: u64,
    pub quick: bool,
    pub watchdog_ms: f64,
    pub sweeps: Vec<Sweep>,
}

impl Results {
    pub fn summary(&self) -> Vec<String> {
        let mut out = Vec::new();
        for s in &self.sweeps {
            let total = s.cells.iter().flatten().count();
            let reached = s.cells.iter().flatten().filter(|c| c.reached).count();
            let diverged = s.cells.iter().flatten().filter(|c| c.diverged).count();
            let inside = s.cells.iter().flatten().filter(|c| c.worst_bound_violation_m <= 1e-6).count();
            out.push(format!(
                "{}: reached in {reached}/{total} cells, diverged in {diverged}, Prop. 3 bounds held in {inside}/{total}",
                s.scenario.name()
            ));
            let max_ok = s
                .cells
                .iter()
                .flatten()
                .filter(|c| c.dropout == 0.0 && c.reached)
                .map(|c| c.delay_ms)
                .fold(f64::NEG_INFINITY, f64::max);
            out.push(format!("{}: largest delay reached without dropout: {max_ok} ms", s.scenario.name()));
        }
        out
    }
}

pub fn run(opts: &Options, dir: &Path) -> Result<Results, ExperimentError> {
    let delays: Vec<f64> = if opts.quick { vec![0.0, 100.0] } else { vec![0.0, 25.0, 50.0, 100.0, 150.0, 200.0] };
    let dropouts: Vec<f64> = if opts.quick { vec![0.0, 0.3] } else { vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.5] };
    let mut sweeps = Vec::new();
    for sc in [Scenario::Hexagon, Scenario::Sheet] {
        let base = sc.mission(opts.quick, opts.seed)?;
        let cells: Vec<Vec<Cell>> = dropouts
            .iter()
            .map(|&p| {
                delays
                    .iter()
                    .map(|&d| {
                        let mut m = base.clone();
                        m.world.delay_ms = d;
                        m.world.dropout = p;
                        cell(&m)
                    })
                    .collect::<Result<_, _>>()
            })
            .collect::<Result<_, _>>()?;
        sweeps.push(Sweep {
            scenario: sc,
            law: base.controller.law.name(),
            alpha_g: base.controller.gains.alpha_g,
            duration_s: base.world.duration_s,
            delays_ms: delays.clone(),
            dropouts: dropouts.clone(),
            cells,
        });
    }
    for s in &sweeps {
        draw(dir, s)?;
    }
    let results = Results { seed: opts.seed, quick: opts.quick, watchdog_ms: WATCHDOG_MS, sweeps };
    plot::write_json(&dir.join("results.json"), &results)?;
    Ok(results)
}

fn draw(dir: &Path, s: &Sweep) -> Result<(), ExperimentError> {
    let xl: Vec<String> = s.delays_ms.iter().map(|d| format!("{d} ms")).collect();
    let yl: Vec<String> = s.dropouts.iter().map(|p| format!("{:.0} %", 100.0 * p)).collect();
    let grid = |f: &dyn Fn(&Cell) -> Option<f64>| -> Vec<Vec<Option<f64>>> {
        s.cells.iter().map(|row| row.iter().map(f).collect()).collect()
    };
    let name = s.scenario.name();
    plot::heatmap(
        &dir.join(format!("{name}-time.svg")),
        &format!("{name}: time to reach the target (s); grey = not reached in {} s", s.duration_s),
        "one-way delay",
        &xl,
        "dropout",
        &yl,
        &grid(&|c| c.time_s),
        &|v| v.map_or("—".into(), |t| format!("{t:.1}")),
    )?;
    plot::heatmap(
        &dir.join(format!("{name}-bounds.svg")),
        &format!("{name}: worst distance outside the Prop. 3 bounds (m; ≤ 0 inside)"),
        "one-way delay",
        &xl,
        "dropout",
        &yl,
        &grid(&|c| if c.diverged { None } else { Some(c.worst_bound_violation_m) }),
        &|v| v.map_or("diverged".into(), |x| format!("{x:+.2}")),
    )?;
    if s.scenario == Scenario::Sheet {
        plot::heatmap(
            &dir.join(format!("{name}-gamma-obj.svg")),
            &format!("{name}: largest γ_obj of the sheet (m²)"),
            "one-way delay",
            &xl,
            "dropout",
            &yl,
            &grid(&|c| if c.diverged { None } else { Some(c.max_gamma_obj) }),
            &|v| v.map_or("diverged".into(), |x| format!("{x:.3}")),
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mission::law::Vec3;

    #[test]
    fn an_ideal_network_keeps_prop3_and_reaches_and_the_sweep_writes_heat_maps() {
        let d = super::super::TestDir::new("network");
        let r = run(&d.opts(), &d.0).expect("experiment runs");
        for s in &r.sweeps {
            let ideal = &s.cells[0][0];
            assert!(ideal.reached, "{:?}: {ideal:?}", s.scenario);
            // Prop. 3 under (18) on an ideal network (up to the O(dt) of the sampled system).
            assert!(ideal.worst_bound_violation_m <= 1e-6, "{:?}: {ideal:?}", s.scenario);
        }
        for f in ["hexagon-time.svg", "hexagon-bounds.svg", "sheet-time.svg", "sheet-bounds.svg", "sheet-gamma-obj.svg"]
        {
            assert!(d.0.join(f).exists(), "{f}");
        }
    }

    #[test]
    fn the_bound_check_sees_a_violation() {
        let shape: Vec<Vec3> = large_deformation::hexagon();
        let m0 =
            mission::law::Metrics { gamma: 0.0, e_0: Vec3::zeros(), e_theta: 0.0, e_s: 0.0, s_h: 1.0, theta_h: 0.0 };
        let b = DistanceBounds::new(shape.len(), &m0, 1.0);
        let mut q = shape.clone();
        assert!(b.worst_violation(&shape, &q) <= 1e-12);
        q[0] *= 1.5;
        assert!(b.worst_violation(&shape, &q) > 0.1);
    }
}
