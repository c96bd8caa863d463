//! Experiment 4 — Sec. VI-D: five fingertips in 3D (Kabsch, Sec. V-D) with U_γ + U_0 + U_sq and
//! U_γ + U_0 + U_Hd. A dead zone and a per-point speed saturation stand in for the hand's
//! inverse-kinematics limits (the paper's dead zones and joint-velocity saturation).

use std::path::Path;

use mission::law::Vec3;
use mission::{Mission, SpecError, WorldSpec};
use serde::Serialize;

use super::plot::{self, Item, Panel, Scene, Series};
use super::run::Trace;
use super::{ExperimentError, Options};

const CURRENT_SHAPE: &str = include_str!("../../../missions/fingertips-3d.toml");
const SIMILARITY: &str = include_str!("../../../missions/fingertips-3d-similarity.toml");

/// Commands below 3 mm/s are not executed: with gains of 1/s this leaves errors of a few mm on
/// a 3 cm hand shape — the "noticeable steady-state errors" the paper reports.
const DEAD_ZONE: f64 = 0.003;
/// Fingertip speed limit (m/s); each point's is uniform in [0.5 L, L].
const SPEED_LIMIT: f64 = 0.04;
const SPEED_SPREAD: f64 = 0.5;

/// (name, mission text, label) of the two laws.
const LAWS: [(&str, &str, &str); 2] =
    [("current-shape", CURRENT_SHAPE, "U_γ + U_0 + U_sq"), ("similarity", SIMILARITY, "U_γ + U_0 + U_Hd")];

/// The shipped mission `text`, shortened to `duration_s` if given, and with the limits.
fn mission(text: &str, limited: bool, seed: u64, duration_s: Option<f64>) -> Result<Mission, SpecError> {
    let m = Mission::parse("fingertips", text)?;
    let mut world = m.world.clone();
    if limited {
        world = WorldSpec {
            seed,
            dead_zone: DEAD_ZONE,
            speed_limit: Some(SPEED_LIMIT),
            speed_limit_spread: SPEED_SPREAD,
            ..world
        };
    }
    if let Some(d) = duration_s {
        world.duration_s = d;
    }
    m.with_world(&world)
}

/// The similarity law's fingertips (U_γ + U_0 + U_Hd) without the hand's limits, for
/// `duration_s`: the stability map's 3D mission.
pub(super) fn similarity(seed: u64, duration_s: f64) -> Result<Mission, SpecError> {
    mission(SIMILARITY, false, seed, Some(duration_s))
}

#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    pub law: &'static str,
    pub limited: bool,
    pub initial_gamma: f64,
    pub final_gamma: f64,
    pub final_e0_mm: f64,
    pub final_e_s: f64,
    pub final_e_theta_deg: f64,
    /// Within the mission's tolerances (1 % of the size, 1°; rotation not judged for U_sq,
    /// which does not control it).
    pub reached: bool,
    /// Largest fingertip speed (m/s).
    pub max_speed: f64,
    /// Ticks at which γ rose (noise-free, so any rise is the law's or the limits' doing).
    pub gamma_increases: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub seed: u64,
    pub dead_zone_m_per_s: f64,
    pub speed_limit_m_per_s: f64,
    pub runs: Vec<Outcome>,
}

impl Results {
    pub fn summary(&self) -> Vec<String> {
        self.runs
            .iter()
            .map(|o| {
                format!(
                    "{:<16} {:<9} γ {:.2e} → {:.2e}, ‖e_0‖ {:.2} mm, e_s {:+.3}, reached: {}, max speed {:.3} m/s",
                    o.law,
                    if o.limited { "limited" } else { "ideal" },
                    o.initial_gamma,
                    o.final_gamma,
                    o.final_e0_mm,
                    o.final_e_s,
                    o.reached,
                    o.max_speed
                )
            })
            .collect()
    }
}

pub fn run(opts: &Options, dir: &Path) -> Result<Results, ExperimentError> {
    let mut runs = Vec::new();
    let mut traces = Vec::new();
    for (name, text, label) in LAWS {
        for limited in [false, true] {
            let m = mission(text, limited, opts.seed, opts.quick.then_some(6.0))?;
            let tr = Trace::record(&opts.runner, &m)?;
            let last = tr.metrics.last().expect("samples");
            let gamma0 = tr.metrics[0].gamma;
            runs.push(Outcome {
                law: name,
                limited,
                initial_gamma: gamma0,
                final_gamma: last.gamma,
                final_e0_mm: 1000.0 * last.e_0.norm(),
                final_e_s: last.e_s,
                final_e_theta_deg: last.e_theta.to_degrees(),
                reached: tr.converged(),
                max_speed: tr.speeds().iter().flatten().map(|p| p.1).fold(0.0, f64::max),
                gamma_increases: tr.metrics.windows(2).filter(|w| w[1].gamma > w[0].gamma + 1e-12 * gamma0).count(),
            });
            traces.push((label, limited, m, tr));
        }
    }
    draw(dir, &traces)?;
    let results = Results { seed: opts.seed, dead_zone_m_per_s: DEAD_ZONE, speed_limit_m_per_s: SPEED_LIMIT, runs };
    plot::write_json(&dir.join("results.json"), &results)?;
    Ok(results)
}

fn draw(dir: &Path, traces: &[(&str, bool, Mission, Trace)]) -> Result<(), ExperimentError> {
    let color = |label: &str| if label.contains("U_sq") { plot::KRICK } else { plot::DIMAROGONAS };
    let mut g = Panel::new("γ (5)", "t (s)", "γ (m²)").log();
    let mut e0 = Panel::new("centroid error ‖e_0‖", "t (s)", "‖e_0‖ (m)");
    let mut es = Panel::new("scale error e_s", "t (s)", "e_s");
    for (label, limited, _, tr) in traces {
        let name = format!("{label}{}", if *limited { ", limits" } else { ", ideal" });
        let mk = |pts| {
            let s = Series::new(name.clone(), color(label), pts);
            if *limited {
                s
            } else {
                s.dashed()
            }
        };
        g = g.with(mk(tr.series(|m| m.gamma)));
        e0 = e0.with(mk(tr.series(|m| m.e_0.norm())));
        es = es.with(mk(tr.series(|m| m.e_s)));
    }
    plot::panels(
        &dir.join("fingertips-errors.svg"),
        "Sec. VI-D — five fingertips in 3D (dashed: ideal; solid: dead zone + speed limits)",
        3,
        &[g, e0, es],
    )?;
    let mut scenes = Vec::new();
    for (label, limited, m, tr) in traces.iter().filter(|t| t.1) {
        let f = m.formation();
        let target: Vec<Vec3> = (0..m.n()).map(|i| f.target_position(&m.targets[0].target, i)).collect();
        for (a, b, plane) in [(0, 1, "x–y"), (0, 2, "x–z")] {
            let mut items = Vec::new();
            for i in 0..m.n() {
                items.push(Item::line(tr.path_on(i, a, b), plot::robot_color(i)));
            }
            let p = |q: &Vec3| (q[a], q[b]);
            items.push(Item::dots(tr.q[0].iter().map(p).collect(), plot::GREY, 4, false));
            items.push(Item::dots(target.iter().map(p).collect(), plot::TARGET, 4, true));
            items.push(Item::dots(tr.q.last().expect("samples").iter().map(p).collect(), plot::OURS, 3, false));
            scenes.push(Scene {
                title: format!("{label}{} — {plane} plane", if *limited { ", limits" } else { "" }),
                items,
                view: None,
            });
        }
    }
    plot::scenes(
        &dir.join("fingertips-paths.svg"),
        "Fingertip paths projected (grey: start, green: target, black: end)",
        2,
        &scenes,
        false,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_3d_laws_converge_ideally_and_stay_stable_with_the_limits() {
        let d = super::super::TestDir::new("fingertips");
        let r = run(&d.opts(), &d.0).expect("experiment runs");
        for o in &r.runs {
            // The speed limits hold exactly (no noise in this experiment).
            if o.limited {
                assert!(o.max_speed <= SPEED_LIMIT + 1e-9, "{o:?}");
            }
            // Stable: the deformation ends well below where it started.
            assert!(o.final_gamma < 0.1 * o.initial_gamma, "{o:?}");
        }
        assert!(d.0.join("fingertips-errors.svg").exists() && d.0.join("fingertips-paths.svg").exists());
    }
}
