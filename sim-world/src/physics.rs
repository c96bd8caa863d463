//! The robots' kinematics q̇_i = k_i · sat_i(u_i) + noise, and what sensing does to positions.
//!
//! Only this module (and the world that owns it) holds true positions. Every perturbation of
//! the `[world]` section that acts on motion or sensing lives here; message delay and dropout
//! live in [`mission::link`].

use mission::law::{Dim, Vec3};
use mission::WorldSpec;
use serde::{Deserialize, Serialize};

use mission::rng::Rng;

/// Per-robot actuation parameters, drawn once from the seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotParams {
    /// Actuation gain k_i (1 for an ideal robot).
    pub gain: f64,
    /// Speed limit in m/s (∞ for none).
    pub speed_limit: f64,
}

/// The perturbations that act on one robot's motion and sensing.
#[derive(Clone, Debug)]
pub struct Physics {
    pub dim: Dim,
    pub robots: Vec<RobotParams>,
    velocity_noise: f64,
    sensing_noise: f64,
    dead_zone: f64,
    direction_error: f64,
}

impl Physics {
    /// Draws the per-robot gains and limits from `rng` (so they follow from the mission seed).
    pub fn new(spec: &WorldSpec, dim: Dim, n: usize, rng: &mut Rng) -> Physics {
        let robots = (0..n)
            .map(|_| {
                let gain = if spec.gain_spread > 0.0 {
                    rng.range(1.0 - spec.gain_spread, 1.0 + spec.gain_spread)
                } else {
                    1.0
                };
                let speed_limit = match spec.speed_limit {
                    Some(l) if spec.speed_limit_spread > 0.0 => rng.range(l * (1.0 - spec.speed_limit_spread), l),
                    Some(l) => l,
                    None => f64::INFINITY,
                };
                RobotParams { gain, speed_limit }
            })
            .collect();
        Physics {
            dim,
            robots,
            velocity_noise: spec.velocity_noise,
            sensing_noise: spec.sensing_noise,
            dead_zone: spec.dead_zone,
            direction_error: spec.direction_error_deg.to_radians(),
        }
    }

    /// The velocity robot i executes for command `u`: dead zone, direction error (Sec. V-E),
    /// gain k_i, saturation at the robot's speed limit, then additive noise — in that order,
    /// as a real drive would: the controller's output is distorted, scaled, clipped, and the
    /// ground adds its own error.
    pub fn velocity(&self, i: usize, u: Vec3, rng: &mut Rng) -> Vec3 {
        let r = &self.robots[i];
        let mut v = if u.norm() < self.dead_zone { Vec3::zeros() } else { u };
        if self.direction_error > 0.0 {
            v = rotate_random(self.dim, v, self.direction_error, rng);
        }
        v *= r.gain;
        let speed = v.norm();
        if speed > r.speed_limit {
            v *= r.speed_limit / speed;
        }
        if self.velocity_noise > 0.0 {
            v += self.noise(self.velocity_noise, rng);
        }
        v
    }

    /// A sensed position: the true one plus Gaussian noise.
    pub fn sense(&self, q: Vec3, rng: &mut Rng) -> Vec3 {
        if self.sensing_noise > 0.0 {
            q + self.noise(self.sensing_noise, rng)
        } else {
            q
        }
    }

    fn noise(&self, sigma: f64, rng: &mut Rng) -> Vec3 {
        let z = if self.dim == Dim::D3 { rng.normal() * sigma } else { 0.0 };
        Vec3::new(rng.normal() * sigma, rng.normal() * sigma, z)
    }
}

/// Rotates `v` by an angle uniform in [−max, max]: about z in 2D, about a random axis
/// orthogonal to v in 3D (so the angle between v and the result is exactly the drawn angle).
fn rotate_random(dim: Dim, v: Vec3, max: f64, rng: &mut Rng) -> Vec3 {
    let a = rng.range(-max, max);
    match dim {
        Dim::D2 => {
            let (s, c) = a.sin_cos();
            Vec3::new(c * v.x - s * v.y, s * v.x + c * v.y, 0.0)
        }
        Dim::D3 => {
            let n = v.norm();
            if n == 0.0 {
                return v;
            }
            let e = v / n;
            let helper = if e.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
            let p1 = e.cross(&helper).normalize();
            let p2 = e.cross(&p1);
            let phi = rng.range(0.0, std::f64::consts::TAU);
            let perp = p1 * phi.cos() + p2 * phi.sin();
            (e * a.cos() + perp * a.sin()) * n
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_world_executes_commands_exactly() {
        let mut rng = Rng::new(0);
        let p = Physics::new(&WorldSpec::default(), Dim::D2, 3, &mut rng);
        let u = Vec3::new(0.3, -0.7, 0.0);
        assert_eq!(p.velocity(1, u, &mut rng), u);
        assert_eq!(p.sense(u, &mut rng), u);
    }

    #[test]
    fn saturation_gain_and_dead_zone() {
        let spec = WorldSpec { speed_limit: Some(0.5), gain_spread: 0.3, dead_zone: 0.01, ..WorldSpec::default() };
        let mut rng = Rng::new(1);
        let p = Physics::new(&spec, Dim::D2, 10, &mut rng);
        for (i, r) in p.robots.iter().enumerate() {
            assert!((0.7..=1.3).contains(&r.gain));
            let v = p.velocity(i, Vec3::new(10.0, 0.0, 0.0), &mut rng);
            assert!((v.norm() - 0.5).abs() < 1e-12);
            let small = p.velocity(i, Vec3::new(0.1, 0.0, 0.0), &mut rng);
            assert!((small.norm() - 0.1 * r.gain).abs() < 1e-12);
            assert_eq!(p.velocity(i, Vec3::new(0.005, 0.0, 0.0), &mut rng), Vec3::zeros());
        }
    }

    #[test]
    fn direction_error_is_bounded_by_its_maximum() {
        for dim in [Dim::D2, Dim::D3] {
            let spec = WorldSpec { direction_error_deg: 60.0, ..WorldSpec::default() };
            let mut rng = Rng::new(2);
            let p = Physics::new(&spec, dim, 1, &mut rng);
            let u = if dim == Dim::D2 { Vec3::new(1.0, 2.0, 0.0) } else { Vec3::new(1.0, 2.0, -0.5) };
            let mut max_seen: f64 = 0.0;
            for _ in 0..2000 {
                let v = p.velocity(0, u, &mut rng);
                assert!((v.norm() - u.norm()).abs() < 1e-9);
                let ang = (v.dot(&u) / (u.norm() * v.norm())).clamp(-1.0, 1.0).acos();
                assert!(ang <= 60f64.to_radians() + 1e-9);
                max_seen = max_seen.max(ang);
            }
            assert!(max_seen > 55f64.to_radians(), "{dim:?}: draws should reach near the bound");
        }
    }
}
