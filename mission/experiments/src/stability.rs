//! Experiment 7 — beyond the paper: the stability map over a slow, lossy radio (issue 23).
//! One-way delay (with a jitter of a quarter of it) × dropout × the agents' prediction
//! (`[control] predict`: none, peers, full), on the hexagon of Fig. 4 and the 3D fingertips of
//! Sec. VI-D (without the hand's limits: this map is about the network). Each cell: reached or
//! not, diverged or not, and the time to the target. The runs are the runtime's own world and
//! agent nodes on the simulator's in-process network, free-running on a virtual clock, so each
//! cell is reproducible from the seed.
//!
//! The theory line: the law's fastest mode ẋ = −a·x(t − τ) is stable only while a·τ < π/2.
//! Its rate a is that of the non-affine deformation modes, which every deformation term pulls
//! in: α_H + α_G (the paper's U_H and U_G, Eqs. (9) and (11), at unit scale), plus α_Hd for a
//! law with U_Hd (Eq. (21): `similarity`, the fingertips'), whose pull acts on every mode. The
//! loop delay of a one-way delay d is τ = 2d + dt/2 — the
//! sensing and the command each cross the link once, and the zero-order hold of a sampled loop
//! adds half a period. So the law alone holds up to d* = (π/(2a) − dt/2)/2, drawn on each map.

use std::path::Path;

use mission::{Mission, Predict, Prediction, SpecError};
use serde::Serialize;

use super::large_deformation::{self, figure_start, Variant as Fig4};
use super::network::{cell, Cell};
use super::{fingertips, plot};
use super::{ExperimentError, Options};

/// The command watchdog of the map (ms): longer than any loop of the sweep, so that the
/// control law, not the watchdog, decides (as in the network experiment).
const WATCHDOG_MS: f64 = 1000.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    Hexagon,
    Fingertips,
}

impl Scenario {
    fn name(self) -> &'static str {
        match self {
            Scenario::Hexagon => "hexagon",
            Scenario::Fingertips => "fingertips",
        }
    }

    fn mission(self, quick: bool, seed: u64) -> Result<Mission, SpecError> {
        let mut m = match self {
            Scenario::Hexagon => {
                large_deformation::mission(Fig4::Ours, &figure_start(), if quick { 12.0 } else { 20.0 })?
            }
            Scenario::Fingertips => fingertips::similarity(seed, if quick { 8.0 } else { 15.0 })?,
        };
        m.world.seed = seed;
        m.world.watchdog_ms = Some(WATCHDOG_MS);
        Ok(m)
    }
}

/// The theory's largest one-way delay (ms) for a mission: d* = (π/(2a) − dt/2)/2, with a the
/// fastest mode's rate (α_H + α_G, + α_Hd with U_Hd).
pub fn theory_delay_ms(m: &Mission) -> f64 {
    let g = &m.controller.gains;
    let hd = if m.controller.law == mission::Law::Similarity { g.alpha_hd } else { 0.0 };
    let a = g.alpha_h + g.alpha_g + hd;
    1000.0 * (std::f64::consts::FRAC_PI_2 / a - m.dt() / 2.0) / 2.0
}

/// One map: a scenario under one kind of prediction.
#[derive(Clone, Debug, Serialize)]
pub struct Map {
    pub scenario: Scenario,
    pub predict: &'static str,
    pub law: &'static str,
    pub alpha_h: f64,
    pub alpha_g: f64,
    pub duration_s: f64,
    pub theory_delay_ms: f64,
    pub delays_ms: Vec<f64>,
    pub dropouts: Vec<f64>,
    /// cells[j][i]: dropout j, delay i.
    pub cells: Vec<Vec<Cell>>,
    /// The time to the target without delay or loss.
    pub undelayed_s: Option<f64>,
}

impl Map {
    /// The largest delay reached at every dropout of the sweep (None: not even the first).
    fn largest_reached_at_every_dropout(&self) -> Option<f64> {
        (0..self.delays_ms.len())
            .take_while(|&i| self.cells.iter().all(|row| row[i].reached))
            .last()
            .map(|i| self.delays_ms[i])
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub seed: u64,
    pub quick: bool,
    pub watchdog_ms: f64,
    pub maps: Vec<Map>,
}

impl Results {
    pub fn summary(&self) -> Vec<String> {
        let mut out = Vec::new();
        for m in &self.maps {
            let total = m.cells.iter().flatten().count();
            let reached = m.cells.iter().flatten().filter(|c| c.reached).count();
            let diverged = m.cells.iter().flatten().filter(|c| c.diverged).count();
            let worst = m
                .cells
                .iter()
                .flatten()
                .filter_map(|c| Some(c.time_s? / m.undelayed_s?))
                .fold(f64::NEG_INFINITY, f64::max);
            out.push(format!(
                "{} with predict = {}: reached in {reached}/{total} cells, diverged in {diverged}; reached at every \
                 dropout up to {} ms (theory for the law alone: {:.0} ms); slowest reached cell {:.2}× the undelayed time",
                m.scenario.name(),
                m.predict,
                m.largest_reached_at_every_dropout().map_or("no".into(), |d| d.to_string()),
                m.theory_delay_ms,
                worst,
            ));
        }
        out
    }
}

pub fn run(opts: &Options, dir: &Path) -> Result<Results, ExperimentError> {
    let delays: Vec<f64> = if opts.quick {
        vec![0.0, 150.0, 250.0]
    } else {
        vec![0.0, 25.0, 50.0, 75.0, 100.0, 150.0, 200.0, 250.0, 300.0]
    };
    let dropouts: Vec<f64> = if opts.quick { vec![0.0, 0.5] } else { vec![0.0, 0.2, 0.4, 0.6] };
    let modes = [Predict::None, Predict::Peers, Predict::Full];
    let mut maps = Vec::new();
    for sc in [Scenario::Hexagon, Scenario::Fingertips] {
        let base = sc.mission(opts.quick, opts.seed)?;
        let undelayed = cell(&base)?.time_s;
        for mode in modes {
            let cells: Vec<Vec<Cell>> = dropouts
                .iter()
                .map(|&p| {
                    delays
                        .iter()
                        .map(|&d| {
                            let mut m = base.clone();
                            m.world.delay_ms = d;
                            m.world.jitter_ms = d / 4.0;
                            m.world.dropout = p;
                            m.prediction = Prediction { mode, ..Default::default() };
                            cell(&m)
                        })
                        .collect::<Result<_, _>>()
                })
                .collect::<Result<_, _>>()?;
            let g = base.controller.gains;
            maps.push(Map {
                scenario: sc,
                predict: mode.name(),
                law: base.controller.law.name(),
                alpha_h: g.alpha_h,
                alpha_g: g.alpha_g,
                duration_s: base.world.duration_s,
                theory_delay_ms: theory_delay_ms(&base),
                delays_ms: delays.clone(),
                dropouts: dropouts.clone(),
                cells,
                undelayed_s: undelayed,
            });
        }
    }
    for m in &maps {
        draw(dir, m)?;
    }
    let results = Results { seed: opts.seed, quick: opts.quick, watchdog_ms: WATCHDOG_MS, maps };
    plot::write_json(&dir.join("results.json"), &results)?;
    Ok(results)
}

fn draw(dir: &Path, m: &Map) -> Result<(), ExperimentError> {
    let xl: Vec<String> = m.delays_ms.iter().map(|d| format!("{d} ± {} ms", d / 4.0)).collect();
    let yl: Vec<String> = m.dropouts.iter().map(|p| format!("{:.0} %", 100.0 * p)).collect();
    // A diverged cell is NaN: grey like an unreached one, but said.
    let grid: Vec<Vec<Option<f64>>> = m
        .cells
        .iter()
        .map(|row| row.iter().map(|c| if c.diverged { Some(f64::NAN) } else { c.time_s }).collect())
        .collect();
    // The theory's delay as a column position (linear between the sweep's delays).
    let d = m.theory_delay_ms;
    let at = match m.delays_ms.windows(2).position(|w| d >= w[0] && d <= w[1]) {
        Some(i) => i as f64 + (d - m.delays_ms[i]) / (m.delays_ms[i + 1] - m.delays_ms[i]),
        None if d < m.delays_ms[0] => -0.5,
        None => m.delays_ms.len() as f64 - 0.5,
    };
    let label = format!("a·τ = π/2 ({d:.0} ms)");
    let name = m.scenario.name();
    let text = |v: Option<f64>| match v {
        None => "—".into(),
        Some(t) if t.is_nan() => "diverged".into(),
        Some(t) => format!("{t:.1}"),
    };
    plot::heatmap_marked(
        &dir.join(format!("{name}-{}.svg", m.predict)),
        &format!("{name}, predict = {}: time to the target (s); — = not reached in {} s", m.predict, m.duration_s),
        "one-way delay ± jitter",
        &xl,
        "dropout",
        &yl,
        &grid,
        &text,
        Some((at, &label)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quick map: the theory line where a·τ = π/2 says, the plain law diverging past it
    /// on the hexagon, and full prediction reaching every cell there, within 2× the
    /// undelayed time.
    #[test]
    fn past_the_theory_line_the_plain_law_diverges_and_full_prediction_reaches() {
        let d = super::super::TestDir::new("stability");
        let r = run(&d.opts(), &d.0).unwrap();
        let hex = |p: &str| r.maps.iter().find(|m| m.scenario == Scenario::Hexagon && m.predict == p).unwrap();
        let none = hex("none");
        // α_H + α_G = 11/s at 100 Hz: d* = (π/22 − 0.005)/2 s ≈ 68.9 ms.
        assert!((none.theory_delay_ms - 68.9).abs() < 0.1, "{}", none.theory_delay_ms);
        assert!(none.cells[0][0].reached, "the undelayed hexagon");
        for row in &none.cells {
            assert!(row[1..].iter().all(|c| !c.reached), "no prediction past the line: {row:?}");
        }
        let full = hex("full");
        for c in full.cells.iter().flatten() {
            let t = c.time_s.unwrap_or_else(|| panic!("full prediction, not reached: {c:?}"));
            assert!(t <= 2.0 * full.undelayed_s.unwrap(), "{c:?}");
        }
        for sc in ["hexagon", "fingertips"] {
            for p in ["none", "peers", "full"] {
                assert!(d.0.join(format!("{sc}-{p}.svg")).exists(), "{sc}-{p}.svg");
            }
        }
    }
}
