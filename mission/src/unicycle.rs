//! Differential-drive robots (issue 22): a unicycle (x, y, θ) steered by the point velocity the
//! law gives. The controlled point is the one a distance l ahead of the axle,
//! p = (x + l cos θ, y + l sin θ); with
//!
//! v = cos θ·u_x + sin θ·u_y,  ω = (−sin θ·u_x + cos θ·u_y)/l
//!
//! its velocity is exactly u (the near-identity diffeomorphism, as the Robotarium's
//! `si_to_uni`): ṗ = v·(cos θ, sin θ) + l·ω·(−sin θ, cos θ) = u. So the paper's law, written for
//! single integrators, drives the look-ahead points, and a limit on v or ω scales both by one
//! factor, which keeps the direction of ṗ. Pure: the world integrates with it, and so will an
//! agent that commands a real robot.

use crate::law::Vec3;

/// The unicycle's kinematics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Unicycle {
    /// l > 0: how far ahead of the axle the controlled point is (m).
    pub lookahead_m: f64,
    /// |v| limit (m/s), if any.
    pub max_linear_mps: Option<f64>,
    /// |ω| limit (rad/s), if any.
    pub max_angular_rps: Option<f64>,
}

impl Unicycle {
    /// (v, ω) that move the look-ahead point at `u` for heading `theta` (u's z is ignored: a
    /// unicycle lives in the plane), both scaled by one factor s ≤ 1 to respect the limits.
    pub fn command(&self, u: Vec3, theta: f64) -> (f64, f64) {
        let (s, c) = theta.sin_cos();
        let v = c * u.x + s * u.y;
        let w = (-s * u.x + c * u.y) / self.lookahead_m;
        let mut k: f64 = 1.0;
        if let Some(m) = self.max_linear_mps.filter(|_| v.abs() > 0.0) {
            k = k.min(m / v.abs());
        }
        if let Some(m) = self.max_angular_rps.filter(|_| w.abs() > 0.0) {
            k = k.min(m / w.abs());
        }
        (k * v, k * w)
    }

    /// The velocity of the look-ahead point under (v, ω) at heading `theta`: ṗ = v·(cos θ,
    /// sin θ) + l·ω·(−sin θ, cos θ), the inverse of [`Unicycle::command`] within the limits
    /// (what a world integrates from a robot's velocity sample).
    pub fn point_velocity(&self, (v, w): (f64, f64), theta: f64) -> Vec3 {
        let (s, c) = theta.sin_cos();
        let l = self.lookahead_m;
        Vec3::new(v * c - l * w * s, v * s + l * w * c, 0.0)
    }

    /// The point the law steers for a robot whose frame's origin (a unicycle's axle) is at
    /// `origin` with heading `theta`: the look-ahead point, or (holonomic, `None`) the origin
    /// itself. The one rule for agents' sensing and the recorder's observation.
    pub fn controlled(unicycle: Option<&Unicycle>, origin: Vec3, theta: f64) -> Vec3 {
        unicycle.map_or(origin, |u| u.point(origin, theta))
    }

    /// The axle of a robot whose look-ahead point is `p` at heading `theta`.
    pub fn axle(&self, p: Vec3, theta: f64) -> Vec3 {
        let (s, c) = theta.sin_cos();
        Vec3::new(p.x - self.lookahead_m * c, p.y - self.lookahead_m * s, 0.0)
    }

    /// The look-ahead point of a robot whose axle is at `axle` with heading `theta` (the
    /// inverse of [`Unicycle::axle`]; what an agent senses from its robot's pose).
    pub fn point(&self, axle: Vec3, theta: f64) -> Vec3 {
        let (s, c) = theta.sin_cos();
        Vec3::new(axle.x + self.lookahead_m * c, axle.y + self.lookahead_m * s, 0.0)
    }

    /// One Euler step of `h` seconds with (v, ω) held: the look-ahead point and heading after
    /// it, from those before (the axle moves along its heading, then the heading turns).
    pub fn step(&self, p: Vec3, theta: f64, (v, w): (f64, f64), h: f64) -> (Vec3, f64) {
        let a = self.axle(p, theta);
        let (s, c) = theta.sin_cos();
        let a = Vec3::new(a.x + v * c * h, a.y + v * s * h, 0.0);
        let theta = theta + w * h;
        (self.point(a, theta), theta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FREE: Unicycle = Unicycle { lookahead_m: 0.1, max_linear_mps: None, max_angular_rps: None };

    #[test]
    fn the_look_ahead_point_moves_at_the_commanded_velocity() {
        for (u, theta) in
            [(Vec3::new(0.3, -0.2, 0.0), 0.0), (Vec3::new(-1.0, 0.5, 0.0), 2.0), (Vec3::new(0.0, 0.7, 0.0), -1.3)]
        {
            let (v, w) = FREE.command(u, theta);
            // ṗ, exactly u.
            let pdot = FREE.point_velocity((v, w), theta);
            assert!((pdot - u).norm() < 1e-12, "{pdot} vs {u}");
            // And the Euler step agrees to first order: a small step moves p by ≈ u·h.
            let h = 1e-6;
            let p = Vec3::new(1.0, 2.0, 0.0);
            let (q, _) = FREE.step(p, theta, (v, w), h);
            assert!(((q - p) / h - u).norm() < 1e-5, "{}", (q - p) / h);
        }
    }

    #[test]
    fn a_limit_scales_both_and_keeps_the_direction() {
        let lim = Unicycle { lookahead_m: 0.1, max_linear_mps: Some(0.22), max_angular_rps: Some(2.84) };
        let u = Vec3::new(1.0, 1.0, 0.0);
        let (v0, w0) = FREE.command(u, 0.3);
        let (v, w) = lim.command(u, 0.3);
        assert!(v.abs() <= 0.22 + 1e-12 && w.abs() <= 2.84 + 1e-12, "({v}, {w})");
        // One factor for both: the ratio, so the direction of ṗ, is kept.
        assert!((v / w - v0 / w0).abs() < 1e-12);
        // Within the limits nothing changes.
        let small = Vec3::new(0.01, 0.0, 0.0);
        assert_eq!(lim.command(small, 0.0), FREE.command(small, 0.0));
        assert_eq!(lim.command(Vec3::zeros(), 1.0), (0.0, 0.0));
    }

    #[test]
    fn the_axle_is_behind_the_point() {
        let p = Vec3::new(1.0, 1.0, 0.0);
        let a = FREE.axle(p, std::f64::consts::FRAC_PI_2);
        assert!((a - Vec3::new(1.0, 0.9, 0.0)).norm() < 1e-15);
        assert!((FREE.point(a, std::f64::consts::FRAC_PI_2) - p).norm() < 1e-15);
    }
}
