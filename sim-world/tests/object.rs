//! The Meshless Shape Matching object: the properties [6] gives it, checked on small sheets and
//! bars, and its place in the centralized simulator.

use mission::law::Vec3;
use mission::rng::Rng;
use mission::Mission;
use sim_world::object::{ElasticObject, Grasp, MsmParams};
use sim_world::Simulation;

const H: f64 = 0.01;

fn grid(nx: usize, ny: usize, step: f64) -> Vec<Vec3> {
    let mut out = Vec::new();
    for iy in 0..ny {
        for ix in 0..nx {
            out.push(Vec3::new(ix as f64 * step, iy as f64 * step, 0.0));
        }
    }
    out
}

fn free(rest: &[Vec3], stiffness: f64, beta: f64, damping: f64, radius: f64) -> ElasticObject {
    ElasticObject::new(
        rest.to_vec(),
        vec![1.0; rest.len()],
        MsmParams { stiffness, beta, damping },
        radius,
        Vec::new(),
        &[],
    )
}

fn max_dist(a: &[Vec3], b: &[Vec3]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q).norm()).fold(0.0, f64::max)
}

/// A deterministic non-affine perturbation of every particle (so no shape-matching mode can
/// absorb it).
fn perturbed(rest: &[Vec3], amp: f64, seed: u64) -> Vec<Vec3> {
    let mut rng = Rng::new(seed);
    rest.iter().map(|p| p + Vec3::new(rng.range(-amp, amp), rng.range(-amp, amp), 0.0)).collect()
}

#[test]
fn a_free_object_at_rest_keeps_its_rest_shape() {
    let rest = grid(5, 4, 0.1);
    for radius in [0.0, 0.25] {
        let mut obj = free(&rest, 0.5, 0.5, 1.0, radius);
        for _ in 0..300 {
            obj.step(&[], H);
        }
        assert!(max_dist(obj.positions(), &rest) < 1e-12, "radius {radius}");
        assert!(obj.kinetic_energy() < 1e-20);
    }
}

#[test]
fn a_rigidly_moved_free_object_is_not_deformed_by_shape_matching() {
    // Shape matching only removes deformation: a rotated, translated copy of the rest shape is
    // its own goal and stays put.
    let rest = grid(4, 4, 0.2);
    let (s, c) = 1.1f64.sin_cos();
    let moved: Vec<Vec3> =
        rest.iter().map(|p| Vec3::new(c * p.x - s * p.y + 2.0, s * p.x + c * p.y - 1.0, 0.0)).collect();
    let mut obj = free(&rest, 0.3, 0.4, 2.0, 0.45);
    obj.set_state(&moved, &vec![Vec3::zeros(); rest.len()]);
    for _ in 0..200 {
        obj.step(&[], H);
    }
    assert!(max_dist(obj.positions(), &moved) < 1e-10);
}

#[test]
fn a_stretched_object_returns_to_its_rest_shape() {
    let rest = grid(6, 3, 0.1);
    for (beta, radius) in [(0.0, 0.0), (0.5, 0.0), (0.3, 0.25)] {
        let mut obj = free(&rest, 0.2, beta, 5.0, radius);
        // Stretch by 1.6 along x and add a non-affine part.
        let stretched: Vec<Vec3> = perturbed(&rest, 0.03, 3).iter().map(|p| Vec3::new(p.x * 1.6, p.y, 0.0)).collect();
        obj.set_state(&stretched, &vec![Vec3::zeros(); rest.len()]);
        let before = obj.deformation();
        assert!(before.gamma_rot > 1e-2, "the stretch must register: {before:?}");
        for _ in 0..3000 {
            obj.step(&[], H);
        }
        let after = obj.deformation();
        // Rotation-only γ_obj sees any change of size: back to the rest shape, not just to a
        // similar one.
        assert!(after.gamma_rot < 1e-6 * before.gamma_rot, "beta {beta}, radius {radius}: {before:?} -> {after:?}");
        assert!(obj.kinetic_energy() < 1e-10);
    }
}

#[test]
fn grasped_particles_follow_their_robots_and_drag_the_rest() {
    let rest = grid(5, 5, 0.25);
    // Robots 0 and 1 hold two opposite corners.
    let grasps = vec![Grasp { robot: 0, particle: 0 }, Grasp { robot: 1, particle: 24 }];
    let mut robots = vec![rest[0], rest[24]];
    let mut obj = ElasticObject::new(
        rest.clone(),
        vec![1.0; rest.len()],
        MsmParams { stiffness: 0.3, beta: 0.5, damping: 5.0 },
        0.0,
        grasps,
        &robots,
    );
    // Carry the object 3 m along x in 3 s, then hold for 3 s.
    let shift = Vec3::new(3.0, 0.0, 0.0);
    for k in 0..600 {
        if k < 300 {
            for r in &mut robots {
                *r += shift / 300.0;
            }
        }
        obj.step(&robots, H);
        assert_eq!(obj.positions()[0], robots[0]);
        assert_eq!(obj.positions()[24], robots[1]);
    }
    let expected: Vec<Vec3> = rest.iter().map(|p| p + shift).collect();
    assert!(max_dist(obj.positions(), &expected) < 1e-4);
}

/// The energy of the shape-matching scheme: kinetic plus the spring energy it integrates, a
/// spring of stiffness α/h² per unit mass towards each goal.
fn energy(obj: &mut ElasticObject, stiffness: f64, mass: f64) -> f64 {
    let goals = obj.goals();
    let spring: f64 = goals.iter().zip(obj.positions()).map(|(g, x)| (g - x).norm_squared()).sum();
    obj.kinetic_energy() + 0.5 * mass * stiffness / (H * H) * spring
}

#[test]
fn energy_stays_bounded_over_the_documented_parameter_range() {
    // The range `mission::ObjectSpec` accepts: α ∈ (0, 1], β ∈ [0, 0.5], damping ≥ 0, and
    // damping ≥ 0.5/s once β > 0; one cluster or many. From a violent start (perturbed
    // positions and random velocities) the energy may never exceed a small multiple of where
    // it started.
    let rest = grid(5, 3, 0.1);
    for stiffness in [0.05, 0.5, 1.0] {
        for beta in [0.0, 0.25, 0.5] {
            let dampings: &[f64] = if beta == 0.0 { &[0.0, 5.0] } else { &[0.5, 5.0] };
            for &damping in dampings {
                for radius in [0.0, 0.15] {
                    let mut obj = free(&rest, stiffness, beta, damping, radius);
                    let mut rng = Rng::new(11);
                    let v: Vec<Vec3> =
                        rest.iter().map(|_| Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0)).collect();
                    obj.set_state(&perturbed(&rest, 0.05, 5), &v);
                    let e0 = energy(&mut obj, stiffness, 1.0);
                    let mut e_max: f64 = 0.0;
                    for _ in 0..1000 {
                        obj.step(&[], H);
                        e_max = e_max.max(energy(&mut obj, stiffness, 1.0));
                    }
                    let what = format!("α {stiffness}, β {beta}, d {damping}, r {radius}");
                    assert!(e_max.is_finite() && e_max <= 3.0 * e0, "{what}: {e_max} vs {e0}");
                }
            }
        }
    }
}

#[test]
fn a_fully_linear_undamped_match_is_outside_the_range_because_it_blows_up() {
    // Why the range stops at β = 0.5 with damping: at β = 1 every volume-preserving affine
    // deformation is its own goal and nothing bounds those modes. This documents the limit
    // (validation rejects it) rather than any wish for it to hold.
    let rest = grid(5, 3, 0.1);
    let mut obj = free(&rest, 0.5, 1.0, 0.0, 0.0);
    let mut rng = Rng::new(11);
    let v: Vec<Vec3> = rest.iter().map(|_| Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0)).collect();
    obj.set_state(&perturbed(&rest, 0.05, 5), &v);
    let e0 = energy(&mut obj, 0.5, 1.0);
    for _ in 0..2000 {
        obj.step(&[], H);
    }
    let e = energy(&mut obj, 0.5, 1.0);
    assert!(e.is_nan() || e > 100.0 * e0, "{e} vs {e0}");
}

const SHEET_MISSION: &str = r#"
name = "sheet-test"
[shape]
points = [[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]]
[[target]]
centroid = [1.0, 0.5]
rotation_deg = 30.0
[control]
law = "decoupled"
[world]
duration_s = 3.0
[object]
kind = "sheet"
particles = [5, 5]
"#;

#[test]
fn the_simulator_carries_the_object_and_records_it_beside_the_robots() {
    let m = Mission::parse("sheet.toml", SHEET_MISSION).expect("valid mission");
    let spec = m.object.as_ref().expect("object");
    // Default grasp: the particle nearest each robot's start, here the four corners.
    assert_eq!(spec.grasp, vec![24, 20, 0, 4]);
    let mut sim = Simulation::new(&m).unwrap();
    for _ in 0..m.steps() {
        sim.observe();
        sim.step();
        let obj = sim.object().expect("object");
        for g in obj.grasps() {
            assert_eq!(obj.positions()[g.particle], sim.positions()[g.robot]);
        }
    }
    // The team only translated and rotated a square of the sheet's own shape: the sheet is
    // carried rigidly, so γ_obj stays tiny.
    let d = sim.object_deformation().expect("object");
    assert!(d.gamma_rot < 1e-4, "{d:?}");

    let dir = std::env::temp_dir().join(format!("sim-world-object-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    sim_world::simulate(&m, Some(&dir)).expect("simulate");
    let object_csv = std::fs::read_to_string(dir.join("object.csv")).expect("object.csv");
    let metrics_csv = std::fs::read_to_string(dir.join("object_metrics.csv")).expect("metrics");
    let samples = m.steps() as usize + 1;
    assert_eq!(object_csv.lines().count(), 1 + samples * 25);
    assert_eq!(metrics_csv.lines().count(), 1 + samples);
    assert!(object_csv.starts_with("t,particle,x,y\n"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_mission_without_object_writes_no_object_records() {
    let text = SHEET_MISSION.split("[object]").next().expect("prefix");
    let m = Mission::parse("plain.toml", text).expect("valid mission");
    assert!(m.object.is_none());
    let dir = std::env::temp_dir().join(format!("sim-world-plain-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    sim_world::simulate(&m, Some(&dir)).expect("simulate");
    assert!(dir.join("trajectory.csv").exists());
    assert!(!dir.join("object.csv").exists());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn object_spec_is_validated() {
    let with = |extra: &str| {
        let text = format!("{}{extra}", SHEET_MISSION.split("[object]").next().unwrap());
        Mission::parse("o.toml", &text)
    };
    for (body, field) in [
        ("[object]\nkind = \"cloth\"\n", "object.kind"),
        ("[object]\nkind = \"sheet\"\nstiffness = 1.5\n", "object.stiffness"),
        ("[object]\nkind = \"sheet\"\nbeta = -0.1\n", "object.beta"),
        ("[object]\nkind = \"sheet\"\nparticles = [1, 4]\n", "object.particles"),
        ("[object]\nkind = \"sheet\"\ngrasp = [0, 0, 1, 2]\n", "object.grasp"),
        ("[object]\nkind = \"sheet\"\ngrasp = [0, 1]\n", "object.grasp"),
        ("[object]\nkind = \"bar\"\ncluster_radius = 0.01\n", "object.cluster_radius"),
        ("[object]\nkind = \"sheet\"\nbeta = 0.8\n", "object.beta"),
        ("[object]\nkind = \"sheet\"\nbeta = 0.3\ndamping = 0.0\n", "object.damping"),
    ] {
        let e = with(body).expect_err(body);
        assert_eq!(e.field, field, "{body}: {e}");
    }
    assert!(with("[object]\nkind = \"sheet\"\nstifness = 0.2\n").is_err());
    assert!(with("[object]\nkind = \"bar\"\n").is_ok());
}
