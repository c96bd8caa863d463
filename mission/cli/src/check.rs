//! `mission check`: the one-screen summary of a validated mission, with the convergence time
//! the gains predict.

use std::fmt::Write;

use mission::law::{Dim, Law, Target};
use mission::Mission;
use sim_world::reach;

/// The summary `mission check` prints.
pub fn summary(m: &Mission) -> String {
    let mut s = String::new();
    let f = m.formation();
    let g = &m.controller.gains;
    let _ = writeln!(s, "mission {:?}: {} robots in {}D, law {}", m.name, m.n(), m.dim.n(), m.controller.law.name());
    let _ = writeln!(
        s,
        "gains: alpha_h={} alpha_g={} alpha_0={} alpha_theta={} alpha_s={} alpha_hd={}; rate {} Hz (dt = {} s)",
        g.alpha_h,
        g.alpha_g,
        g.alpha_0,
        g.alpha_theta,
        g.alpha_s,
        g.alpha_hd,
        m.rate_hz,
        m.dt()
    );
    let _ = writeln!(
        s,
        "shape: RMS radius {:.4} m, affine term {}",
        f.rms_radius(),
        if f.has_affine() { "available" } else { "unavailable (shape not of full rank)" }
    );
    let tol = &m.tolerance;
    let _ = writeln!(
        s,
        "tolerance: shape {} , centroid {} (relative to s_d·radius), rotation {:.3} deg, scale {} (relative)",
        tol.shape,
        tol.centroid,
        m.reach_tolerance().rotation.to_degrees(),
        tol.scale
    );
    let rates = Rates::of(m);
    let mut from = m.start.clone();
    let mut total = 0.0;
    for (k, t) in m.targets.iter().enumerate() {
        let c = t.target.centroid;
        let c = if m.dim == Dim::D2 { format!("[{}, {}]", c.x, c.y) } else { format!("[{}, {}, {}]", c.x, c.y, c.z) };
        let _ = write!(s, "target {k}: centroid {c}, rotation {} deg", round9(t.target.theta.to_degrees()));
        if m.dim == Dim::D3 {
            let a = t.target.axis;
            let _ = write!(s, " about [{:.3}, {:.3}, {:.3}]", a.x, a.y, a.z);
        }
        let _ = write!(s, ", scale {}", t.target.scale);
        if t.hold_s > 0.0 {
            let _ = write!(s, ", hold {} s", t.hold_s);
        }
        let eta = rates.settle(m, &from, &t.target) + t.hold_s;
        total += eta;
        let _ = writeln!(s, "; expected {eta:.2} s");
        from = (0..m.n()).map(|i| f.target_position(&t.target, i)).collect();
    }
    let _ = writeln!(
        s,
        "expected convergence: {total:.2} s ({}) of duration {} s",
        if m.controller.law == Law::Decoupled {
            "from the exponential rates of Theorem 1; the shape term is an upper bound when alpha_g > 0"
        } else {
            "an estimate: only the decoupled law has exact rates"
        },
        m.world.duration_s
    );
    for (k, r) in m.retargets.iter().enumerate() {
        let (c, t) = (r.spec.target.centroid, &r.spec.target);
        let c = if m.dim == Dim::D2 { format!("[{}, {}]", c.x, c.y) } else { format!("[{}, {}, {}]", c.x, c.y, c.z) };
        let _ = writeln!(
            s,
            "retarget {k} at {} s: centroid {c}, rotation {} deg, scale {}",
            r.at_s,
            round9(t.theta.to_degrees()),
            t.scale
        );
    }
    if !m.world.is_ideal() {
        let _ = writeln!(s, "world: perturbed ({})", perturbations(&m.world).join(", "));
    }
    match (m.safety, m.separation()) {
        (Some(b), Some(sep)) if b.enabled => {
            let _ = writeln!(
                s,
                "safety: bodies of radius {} m; the filter keeps controlled points {sep:.4} m apart (margin {} m{}), gain {}, deadlock rule {}",
                b.radius_m,
                b.margin_m,
                if m.world.unicycle.is_some() { ", twice the look-ahead" } else { "" },
                b.gain,
                b.deadlock.name()
            );
        }
        (Some(b), _) => {
            let _ =
                writeln!(s, "safety: OFF (enabled = false); bodies of radius {} m measured for contact", b.radius_m);
        }
        _ if m.safety_off => {
            let _ = writeln!(s, "safety: OFF (enabled = false): point robots, nothing measured");
        }
        _ => {
            let _ = writeln!(s, "safety: none (point robots, as in the paper)");
        }
    }
    if let Some(r) = &m.robots {
        let _ = writeln!(
            s,
            "robots: ROS 2, domain {}: {ns}/{} ({}) in, {ns}/{} ({}) out; goals on {} (geometry_msgs/msg/PoseStamped, frame {:?})",
            r.domain_id,
            r.pose_topic,
            r.pose_type.name(),
            r.cmd_topic,
            r.cmd_type.name(),
            r.goal_topic_of(&m.name),
            r.goal_frame,
            ns = r.namespace,
        );
    }
    s
}

/// Exponential rates (1/s) of the error variables under the mission's gains.
struct Rates {
    shape: f64,
    centroid: f64,
    rotation: f64,
    scale: f64,
}

impl Rates {
    fn of(m: &Mission) -> Rates {
        let g = &m.controller.gains;
        // √γ decays at α_H when α_G = 0 (γ at 2α_H, eq. (32)); the affine term only speeds it up.
        let (rotation, scale) = match m.controller.law {
            Law::Similarity => (g.alpha_hd, g.alpha_hd),
            Law::Dimarogonas | Law::Krick => (g.alpha_h, g.alpha_h),
            _ => (g.alpha_theta, g.alpha_s),
        };
        Rates { shape: g.alpha_h, centroid: g.alpha_0, rotation, scale }
    }

    /// Time for the slowest error variable to fall within tolerance, from `q` to `target`.
    fn settle(&self, m: &Mission, q: &[mission::Vec3], target: &Target) -> f64 {
        let f = m.formation();
        let snap = f.snapshot(q, target);
        let e = snap.metrics(q);
        let len = target.scale * f.rms_radius();
        let tol = &m.reach_tolerance();
        let shape = (2.0 * e.gamma / m.n() as f64).sqrt() / len;
        [
            reach::settle_time(shape, tol.shape, self.shape),
            reach::settle_time(e.e_0.norm() / len, tol.centroid, self.centroid),
            reach::settle_time(e.e_theta.abs(), tol.rotation, self.rotation),
            reach::settle_time(e.e_s.abs() / target.scale, tol.scale, self.scale),
        ]
        .into_iter()
        .fold(0.0, f64::max)
    }
}

/// Rounds to 9 decimals for display (30° read from the file prints as 30, not 29.999999999999996).
fn round9(x: f64) -> f64 {
    (x * 1e9).round() / 1e9
}

/// The `[world]` fields that make a world not ideal, as the mission file names them (the
/// defaults left out), for people: `mission check` printed the whole struct's Debug form.
fn perturbations(w: &mission::WorldSpec) -> Vec<String> {
    let mut out = vec![format!("seed {}", w.seed)];
    let mut num = |name: &str, v: f64, unit: &str| {
        if v != 0.0 {
            out.push(format!("{name} = {v}{unit}"));
        }
    };
    num("gain_spread", w.gain_spread, "");
    num("speed_limit_spread", w.speed_limit_spread, "");
    num("velocity_noise", w.velocity_noise, "");
    num("sensing_noise", w.sensing_noise, " m");
    num("dead_zone", w.dead_zone, "");
    num("direction_error_deg", w.direction_error_deg, "°");
    num("delay_ms", w.delay_ms, " ms");
    num("jitter_ms", w.jitter_ms, " ms");
    num("dropout", w.dropout, "");
    if let Some(v) = w.speed_limit {
        out.push(format!("speed_limit = {v} m/s"));
    }
    if let Some(hz) = w.physics_hz {
        out.push(format!("physics_hz = {hz}"));
    }
    if let Some(ms) = w.watchdog_ms {
        out.push(format!("watchdog_ms = {ms}"));
    }
    if let Some(u) = &w.unicycle {
        let limit = |x: Option<f64>, unit: &str| x.map_or("unbounded".to_string(), |x| format!("{x} {unit}"));
        out.push(format!(
            "unicycles: look-ahead {} m, at most {} and {}",
            u.lookahead_m,
            limit(u.max_linear_mps, "m/s"),
            limit(u.max_angular_rps, "rad/s")
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `mission check` names a perturbed world's settings as the file does, never as a Rust
    /// struct's Debug dump.
    #[test]
    fn a_perturbed_world_is_said_in_the_mission_files_words() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../missions/turtlebots.toml");
        let mut m = Mission::load(&path).unwrap();
        m.world.sensing_noise = 0.001;
        m.world.delay_ms = 20.0;
        let line = summary(&m).lines().find(|l| l.starts_with("world: perturbed")).map(str::to_string);
        let line = line.expect("a world line");
        assert!(!line.contains("WorldSpec") && !line.contains('{'), "{line}");
        assert!(line.contains("sensing_noise = 0.001 m") && line.contains("delay_ms = 20 ms"), "{line}");
        assert!(line.contains("unicycles: look-ahead 0.1 m, at most 0.22 m/s and 2.84 rad/s"), "{line}");
    }

    /// A ROS 2 mission says its robots' topics and where goals come from (issue 34), a
    /// `goal_topic` set in the file included.
    #[test]
    fn a_ros2_mission_names_its_topics_and_its_goal_topic() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../missions/turtlebots.toml");
        let mut m = Mission::load(&path).unwrap();
        let line = |m: &Mission| summary(m).lines().find(|l| l.starts_with("robots:")).map(str::to_string);
        let said = line(&m).expect("a robots line");
        assert!(said.contains("/robot{i}/odom (nav_msgs/msg/Odometry) in"), "{said}");
        assert!(said.contains("goals on /turtlebots/goal_pose"), "{said}");
        if let Some(r) = m.robots.as_mut() {
            r.goal_topic = Some("/goal_pose".into());
        }
        assert!(line(&m).is_some_and(|l| l.contains("goals on /goal_pose (")), "{:?}", line(&m));
        m.robots = None;
        assert_eq!(line(&m), None, "the world's own robots have no topics");
    }
}
