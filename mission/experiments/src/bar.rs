//! Experiment 3 — Fig. 6 (Sec. VI-C): eight robots bend an elastic bar. First the robots are
//! moved along a scripted path that bends the bar; C is taken from their positions in that
//! state. Then everything is reset to the rest shape and U_γ + U_0 + U_Hd runs with motion
//! disturbances.

use std::path::Path;

use mission::law::{Gains, Law, Vec3};
use mission::{Dim, Mission, MissionBuilder, ObjectKind, ObjectSpec, SpecError, TargetKeys, WorldSpec};
use serde::Serialize;
use sim_world::object::{ElasticObject, ShapeMeasure};

use super::plot::{self, Item, Panel, Scene, Series};
use super::run::{xy, Trace};
use super::sheet::grid_boundary;
use super::{ExperimentError, Options};

const ROBOTS: usize = 8;
/// Robot spacing along the bar at rest (m).
const SPACING: f64 = 0.5;
/// Radius of the arc the script bends the bar's centre line into (m): 3.5 m of bar over a
/// 2.5 m radius is an 80° bend, a strong one that still keeps every cluster far from folding.
const BEND_RADIUS: f64 = 2.5;
const H: f64 = 0.01;

/// The bar at rest: 3.5 m × 0.3 m, centred at the origin; robot i holds the particle of the
/// centre row at x = −1.75 + 0.5 i.
pub fn bar(quick: bool) -> ObjectSpec {
    // 29 × 3 particles (the `[object]` bar default), 15 × 3 in the quick form.
    let nx = if quick { 15 } else { 29 };
    // Robots sit every `stride` particles along the centre row.
    let stride = (nx - 1) / (ROBOTS - 1);
    let size = [SPACING * (ROBOTS - 1) as f64, 0.3];
    let step = (size[0] / (nx - 1) as f64).max(size[1] / 2.0);
    ObjectSpec {
        kind: ObjectKind::Bar,
        center: Vec3::zeros(),
        size,
        rotation: 0.0,
        particles: [nx, 3],
        mass: 1.0,
        stiffness: 0.3,
        beta: 0.2,
        damping: 5.0,
        cluster_radius: 2.5 * step,
        grasp: (0..ROBOTS).map(|i| nx + stride * i).collect(),
    }
}

/// Robot i's position at rest.
fn rest_robot(i: usize) -> Vec3 {
    Vec3::new(SPACING * (i as f64 - (ROBOTS - 1) as f64 / 2.0), 0.0, 0.0)
}

/// Robot i's position on the bent bar: the same arc length along a circle of radius
/// [`BEND_RADIUS`] (the centre line keeps its length; the ends rise).
fn bent_robot(i: usize) -> Vec3 {
    let s = rest_robot(i).x;
    let a = s / BEND_RADIUS;
    Vec3::new(BEND_RADIUS * a.sin(), BEND_RADIUS * (1.0 - a.cos()), 0.0)
}

/// The scripted bend: robots go from rest to the arc with a smooth-step profile in `t_move`
/// seconds, then hold `t_hold` seconds for the bar to settle. Returns the robots' and the
/// particles' final positions.
pub fn bend(spec: &ObjectSpec, t_move: f64, t_hold: f64) -> (Vec<Vec3>, Vec<Vec3>) {
    let rest: Vec<Vec3> = (0..ROBOTS).map(rest_robot).collect();
    let bent: Vec<Vec3> = (0..ROBOTS).map(bent_robot).collect();
    let mut obj = ElasticObject::from_spec(spec, &rest);
    let steps = ((t_move + t_hold) / H).round() as usize;
    let mut q = rest.clone();
    for k in 1..=steps {
        let u = (k as f64 * H / t_move).min(1.0);
        let w = u * u * (3.0 - 2.0 * u);
        for i in 0..ROBOTS {
            q[i] = rest[i] * (1.0 - w) + bent[i] * w;
        }
        obj.step(&q, H);
    }
    (q, obj.positions().to_vec())
}

/// Where the target puts the desired shape: 1 m right and 0.5 m up, unrotated, same size.
const TARGET_OFFSET: (f64, f64) = (1.0, 0.5);

/// The mission: C = `shape`, the robots start at rest on the unbent `bar` (which the mission
/// carries, so that the centralized simulator and the runtime build the same object).
pub fn mission(shape: &[Vec3], bar: &ObjectSpec, duration_s: f64, seed: u64) -> Result<Mission, SpecError> {
    let start: Vec<Vec3> = (0..ROBOTS).map(rest_robot).collect();
    let c0 = shape.iter().sum::<Vec3>() / shape.len() as f64;
    let target = c0 + Vec3::new(TARGET_OFFSET.0, TARGET_OFFSET.1, 0.0);
    MissionBuilder::new("bar", Dim::D2, Law::Similarity)
        .shape(shape)
        .start(&start)
        .target(TargetKeys::new(target, 0.0, 1.0))
        .gains(Gains { alpha_h: 1.0, alpha_g: 1.0, alpha_0: 1.0, alpha_theta: 1.0, alpha_s: 1.0, alpha_hd: 1.0 })
        // "Motion disturbances similarly to Sec. VI-B": gains ±30 %, speed limits in [0.36, 0.6]
        // m/s, velocity noise 0.03 m/s — scaled down from the sheet's to this slower task.
        .world(WorldSpec {
            duration_s,
            seed,
            gain_spread: 0.3,
            speed_limit: Some(0.6),
            speed_limit_spread: 0.4,
            velocity_noise: 0.03,
            ..WorldSpec::default()
        })
        .object(bar.clone())
        .build()
}

#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub seed: u64,
    pub quick: bool,
    pub duration_s: f64,
    pub particles: [usize; 2],
    /// C, the robots' positions in the bent state.
    pub shape: Vec<[f64; 2]>,
    /// γ_obj of the bent (desired) state against the rest shape.
    pub desired_gamma_obj: f64,
    pub reached: bool,
    pub reach_time_s: Option<f64>,
    pub initial_gamma: f64,
    pub final_gamma: f64,
    pub final_e0: f64,
    pub final_gamma_obj: f64,
    /// γ of the object's particles against the desired object state, at the start and the end.
    pub initial_gamma_obj_vs_desired: f64,
    pub final_gamma_obj_vs_desired: f64,
    /// RMS distance (m) of the object's particles to the desired object state placed at the
    /// target (all non-shape variables included).
    pub final_rms_to_desired_m: f64,
}

impl Results {
    pub fn summary(&self) -> Vec<String> {
        vec![
            format!(
                "target reached: {} (t = {:?} s), γ {:.3e} → {:.3e}, ‖e_0‖ {:.3e} m",
                self.reached, self.reach_time_s, self.initial_gamma, self.final_gamma, self.final_e0
            ),
            format!(
                "object vs desired state: γ {:.3e} → {:.3e}, final RMS distance {:.3} m (γ_obj vs rest: desired {:.3e}, final {:.3e})",
                self.initial_gamma_obj_vs_desired,
                self.final_gamma_obj_vs_desired,
                self.final_rms_to_desired_m,
                self.desired_gamma_obj,
                self.final_gamma_obj
            ),
        ]
    }
}

pub fn run(opts: &Options, dir: &Path) -> Result<Results, ExperimentError> {
    let duration_s = if opts.quick { 10.0 } else { 15.0 };
    let spec = bar(opts.quick);
    let (shape, desired) = bend(&spec, 3.0, 2.0);
    let m = mission(&shape, &spec, duration_s, opts.seed)?;
    let tr = Trace::record(&opts.runner, &m)?;

    let vs_desired = ShapeMeasure::new(&desired);
    let shift = Vec3::new(TARGET_OFFSET.0, TARGET_OFFSET.1, 0.0);
    let desired_at_target: Vec<Vec3> = desired.iter().map(|p| p + shift).collect();
    let last = tr.object.last().expect("samples");
    let rms = (last.iter().zip(&desired_at_target).map(|(a, b)| (a - b).norm_squared()).sum::<f64>()
        / last.len() as f64)
        .sqrt();
    let results = Results {
        seed: opts.seed,
        quick: opts.quick,
        duration_s,
        particles: spec.particles,
        shape: shape.iter().map(|p| [p.x, p.y]).collect(),
        desired_gamma_obj: ShapeMeasure::new(&spec.rest_positions()).deformation(&desired).gamma,
        reached: tr.converged(),
        reach_time_s: tr.reached[0],
        initial_gamma: tr.metrics[0].gamma,
        final_gamma: tr.metrics.last().expect("samples").gamma,
        final_e0: tr.metrics.last().expect("samples").e_0.norm(),
        final_gamma_obj: tr.object_def.last().expect("object").gamma,
        initial_gamma_obj_vs_desired: vs_desired.deformation(&tr.object[0]).gamma,
        final_gamma_obj_vs_desired: vs_desired.deformation(last).gamma,
        final_rms_to_desired_m: rms,
    };
    draw(dir, &spec, &tr, &vs_desired, &desired_at_target)?;
    plot::write_json(&dir.join("results.json"), &results)?;
    Ok(results)
}

fn draw(
    dir: &Path,
    spec: &ObjectSpec,
    tr: &Trace,
    vs_desired: &ShapeMeasure,
    desired_at_target: &[Vec3],
) -> Result<(), ExperimentError> {
    let boundary = grid_boundary(spec.particles[0], spec.particles[1]);
    let end = tr.len() - 1;
    let ks = [0, tr.at(1.0), tr.at(3.0), end];
    let scenes: Vec<Scene> = ks
        .iter()
        .enumerate()
        .map(|(j, &k)| {
            let x = &tr.object[k];
            let mut items = Vec::new();
            if j == ks.len() - 1 {
                items.push(Item::dots(
                    boundary.iter().map(|&p| xy(&desired_at_target[p])).collect(),
                    plot::OURS,
                    3,
                    true,
                ));
            }
            items.push(Item::polygon(boundary.iter().map(|&p| xy(&x[p])).collect(), plot::KRICK, false));
            items.push(Item::dots(tr.q[k].iter().map(xy).collect(), plot::DIMAROGONAS, 6, false));
            Scene {
                title: if j == ks.len() - 1 {
                    format!("t = {:.1} s (dark dots: desired boundary)", tr.t[k])
                } else {
                    format!("t = {:.1} s", tr.t[k])
                },
                items,
                view: None,
            }
        })
        .collect();
    plot::scenes(
        &dir.join("fig6-snapshots.svg"),
        "Fig. 6 — eight robots (circles) bend the bar (boundary) into the taught shape",
        4,
        &scenes,
        true,
    )?;
    let g = Panel::new("γ (5) of the robots", "t (s)", "γ (m²)").log().with(Series::new(
        "γ",
        plot::OURS,
        tr.series(|m| m.gamma),
    ));
    let series = |f: &dyn Fn(usize) -> f64| (0..tr.len()).map(|k| (tr.t[k], f(k))).collect::<Vec<_>>();
    let go = Panel::new("γ_obj of the bar", "t (s)", "γ_obj (m²)")
        .with(Series::new("vs rest shape, similarity", plot::KRICK, series(&|k| tr.object_def[k].gamma)))
        .with(Series::new(
            "vs rest shape, rotation only",
            plot::OURS_NO_AFFINE,
            series(&|k| tr.object_def[k].gamma_rot),
        ))
        .with(
            Series::new("vs desired state", plot::OURS, series(&|k| vs_desired.deformation(&tr.object[k]).gamma))
                .dashed(),
        );
    plot::panels(&dir.join("fig6-gamma.svg"), "Fig. 6 — team and object deformation", 2, &[g, go])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bar_spec_is_one_the_mission_file_accepts() {
        for quick in [true, false] {
            let spec = bar(quick);
            assert_eq!(spec.grasp.len(), ROBOTS);
            let rest = spec.rest_positions();
            for (i, &p) in spec.grasp.iter().enumerate() {
                assert!((rest[p] - rest_robot(i)).norm() < 1e-12, "robot {i} must hold the particle under it");
            }
        }
    }

    #[test]
    fn the_team_bends_the_bar_into_the_taught_shape() {
        let d = super::super::TestDir::new("bar");
        let r = run(&d.opts(), &d.0).expect("experiment runs");
        assert!(r.reached, "{r:?}");
        // The object ends much closer to the taught state than it started.
        assert!(r.final_gamma_obj_vs_desired < 0.1 * r.initial_gamma_obj_vs_desired, "{r:?}");
        assert!(d.0.join("fig6-snapshots.svg").exists() && d.0.join("fig6-gamma.svg").exists());
    }
}
