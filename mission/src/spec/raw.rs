//! The file's raw shape: the serde structs a mission file parses into, `MissionBuilder`
//! assembles and [`Mission::to_toml`] writes back (toml leaves a `None` field out of the table
//! it writes, so an absent key stays absent). Apart from the object's (`RawObject`, in
//! `object`), these are the only types of the spec that derive serde's traits.

use serde::{Deserialize, Serialize};

use super::fault::FaultSpec;
use super::model::{Mission, Predict, Prediction, Tolerance, WorldSpec};
use super::object::{raw_object, RawObject};
use crate::law::{Dim, Gains, Law, Vec3};
use crate::ros2::Ros2Robots;
use crate::safety::Safety;

impl Mission {
    /// The mission as mission-file text that parses back to the same mission: the validated
    /// mission turned back into the file's raw shape and written by `toml` (floats in their
    /// shortest round-trip form; angles go through degrees, so they come back within an ulp).
    /// Used to hand a programmatically built mission to the runtime.
    pub fn to_toml(&self) -> String {
        // Every value of a validated mission is one a file can hold (finite floats, a seed
        // within TOML's integers), so writing it cannot fail.
        toml::to_string(&self.to_raw()).expect("a validated mission serialises as TOML")
    }

    /// The validated mission back in the file's raw shape, every key written out.
    fn to_raw(&self) -> RawMission {
        let row = |p: &Vec3| raw_point(self.dim, p);
        let rows = |ps: &[Vec3]| RawPoints { points: ps.iter().map(row).collect(), headings_deg: None };
        RawMission {
            name: self.name.clone(),
            shape: rows(&self.shape),
            start: Some(RawPoints {
                headings_deg: (!self.start_headings.is_empty())
                    .then(|| self.start_headings.iter().map(|t| t.to_degrees()).collect()),
                ..rows(&self.start)
            }),
            target: self
                .targets
                .iter()
                .map(|t| RawTarget {
                    centroid: row(&t.target.centroid),
                    rotation_deg: t.target.theta.to_degrees(),
                    axis: (self.dim == Dim::D3).then(|| row(&t.target.axis)),
                    scale: t.target.scale,
                    hold_s: t.hold_s,
                })
                .collect(),
            control: RawControl {
                predict: (self.prediction.mode != Predict::None).then(|| self.prediction.mode.name().to_string()),
                predict_horizon_s: (self.prediction != Prediction::default()).then_some(self.prediction.horizon_s),
                ..raw_control(self.controller.law, Some(&self.controller.gains), self.rate_hz)
            },
            tolerance: Some(raw_tolerance(&self.tolerance)),
            world: Some(raw_world(&self.world)),
            object: self.object.as_ref().map(raw_object),
            fault: self.faults.iter().map(raw_fault).collect(),
            retarget: self
                .retargets
                .iter()
                .map(|r| {
                    let t = &r.spec;
                    RawRetarget {
                        at_s: r.at_s,
                        centroid: row(&t.target.centroid),
                        rotation_deg: t.target.theta.to_degrees(),
                        axis: (self.dim == Dim::D3).then(|| row(&t.target.axis)),
                        scale: t.target.scale,
                        hold_s: t.hold_s,
                    }
                })
                .collect(),
            robots: self.robots.as_ref().map(raw_robots),
            safety: raw_safety(&self.safety, self.safety_off),
        }
    }
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawMission {
    pub(super) name: String,
    pub(super) shape: RawPoints,
    pub(super) start: Option<RawPoints>,
    #[serde(default)]
    pub(super) target: Vec<RawTarget>,
    pub(super) control: RawControl,
    pub(super) tolerance: Option<RawTolerance>,
    pub(super) world: Option<RawWorld>,
    pub(super) object: Option<RawObject>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub(super) fault: Vec<RawFault>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub(super) retarget: Vec<RawRetarget>,
    pub(super) robots: Option<RawRobots>,
    pub(super) safety: Option<RawSafety>,
}

/// `[safety]`: the robots' bodies and the safety filter (issue 31, `mission::safety`).
#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSafety {
    pub(super) enabled: Option<bool>,
    pub(super) radius_m: Option<f64>,
    pub(super) margin_m: Option<f64>,
    pub(super) gain: Option<f64>,
    pub(super) range_m: Option<f64>,
    pub(super) z_scale: Option<f64>,
    pub(super) deadlock: Option<String>,
}

pub(super) fn raw_safety(s: &Option<Safety>, off: bool) -> Option<RawSafety> {
    match s {
        Some(s) => Some(RawSafety {
            enabled: Some(s.enabled),
            radius_m: Some(s.radius_m),
            margin_m: Some(s.margin_m),
            gain: Some(s.gain),
            range_m: s.range_m,
            // Only a stretched ellipsoid names it: a 2D mission has none to name.
            z_scale: (s.z_scale != 1.0).then_some(s.z_scale),
            deadlock: Some(s.deadlock.name().into()),
        }),
        None if off => Some(RawSafety {
            enabled: Some(false),
            radius_m: None,
            margin_m: None,
            gain: None,
            range_m: None,
            z_scale: None,
            deadlock: None,
        }),
        None => None,
    }
}

/// `[robots]`: whose robots the agents drive (issue 22).
#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRobots {
    pub(super) kind: String,
    pub(super) domain_id: Option<u32>,
    pub(super) namespace: Option<String>,
    pub(super) pose_topic: Option<String>,
    pub(super) pose_type: Option<String>,
    pub(super) cmd_topic: Option<String>,
    pub(super) cmd_type: Option<String>,
    pub(super) type_hash: Option<String>,
    pub(super) keep_last_command: Option<bool>,
    pub(super) goal_topic: Option<String>,
    pub(super) goal_frame: Option<String>,
}

pub(super) fn raw_robots(r: &Ros2Robots) -> RawRobots {
    RawRobots {
        kind: "ros2".into(),
        domain_id: Some(r.domain_id),
        namespace: Some(r.namespace.clone()),
        pose_topic: Some(r.pose_topic.clone()),
        pose_type: Some(r.pose_type.name().into()),
        cmd_topic: Some(r.cmd_topic.clone()),
        cmd_type: Some(r.cmd_type.name().into()),
        type_hash: Some(r.type_hash.name().into()),
        keep_last_command: Some(r.keep_last_command),
        goal_topic: r.goal_topic.clone(),
        goal_frame: Some(r.goal_frame.clone()),
    }
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRetarget {
    pub(super) at_s: f64,
    pub(super) centroid: Vec<f64>,
    #[serde(default)]
    pub(super) rotation_deg: f64,
    pub(super) axis: Option<Vec<f64>>,
    #[serde(default = "one")]
    pub(super) scale: f64,
    #[serde(default)]
    pub(super) hold_s: f64,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFault {
    pub(super) at_s: f64,
    pub(super) action: String,
    pub(super) robot: Option<u32>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPoints {
    pub(super) points: Vec<Vec<f64>>,
    /// `[start]` only, unicycles only: θ_i(0) in degrees.
    pub(super) headings_deg: Option<Vec<f64>>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTarget {
    pub(super) centroid: Vec<f64>,
    #[serde(default)]
    pub(super) rotation_deg: f64,
    pub(super) axis: Option<Vec<f64>>,
    #[serde(default = "one")]
    pub(super) scale: f64,
    #[serde(default)]
    pub(super) hold_s: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawControl {
    pub(super) law: String,
    pub(super) alpha_h: Option<f64>,
    pub(super) alpha_g: Option<f64>,
    pub(super) alpha_0: Option<f64>,
    pub(super) alpha_theta: Option<f64>,
    pub(super) alpha_s: Option<f64>,
    pub(super) alpha_hd: Option<f64>,
    #[serde(default = "default_rate")]
    pub(super) rate_hz: f64,
    pub(super) predict: Option<String>,
    pub(super) predict_horizon_s: Option<f64>,
}

pub(super) fn default_rate() -> f64 {
    100.0
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTolerance {
    pub(super) shape: Option<f64>,
    pub(super) centroid: Option<f64>,
    pub(super) rotation_deg: Option<f64>,
    pub(super) scale: Option<f64>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawWorld {
    pub(super) duration_s: Option<f64>,
    pub(super) seed: Option<u64>,
    pub(super) physics_hz: Option<f64>,
    pub(super) gain_spread: Option<f64>,
    pub(super) speed_limit: Option<f64>,
    pub(super) speed_limit_spread: Option<f64>,
    pub(super) velocity_noise: Option<f64>,
    pub(super) sensing_noise: Option<f64>,
    pub(super) dead_zone: Option<f64>,
    pub(super) direction_error_deg: Option<f64>,
    pub(super) delay_ms: Option<f64>,
    pub(super) jitter_ms: Option<f64>,
    pub(super) dropout: Option<f64>,
    pub(super) watchdog_ms: Option<f64>,
    pub(super) kinematics: Option<String>,
    pub(super) lookahead_m: Option<f64>,
    pub(super) max_linear_mps: Option<f64>,
    pub(super) max_angular_rps: Option<f64>,
}

/// A point as a file row: two coordinates in 2D, three in 3D.
pub(super) fn raw_point(dim: Dim, p: &Vec3) -> Vec<f64> {
    match dim {
        Dim::D2 => vec![p.x, p.y],
        Dim::D3 => vec![p.x, p.y, p.z],
    }
}

/// `[control]`; `None` gains leave every gain key out (their defaults).
pub(super) fn raw_control(law: Law, gains: Option<&Gains>, rate_hz: f64) -> RawControl {
    RawControl {
        law: law.name().to_string(),
        alpha_h: gains.map(|g| g.alpha_h),
        alpha_g: gains.map(|g| g.alpha_g),
        alpha_0: gains.map(|g| g.alpha_0),
        alpha_theta: gains.map(|g| g.alpha_theta),
        alpha_s: gains.map(|g| g.alpha_s),
        alpha_hd: gains.map(|g| g.alpha_hd),
        rate_hz,
        predict: None,
        predict_horizon_s: None,
    }
}

pub(super) fn raw_tolerance(t: &Tolerance) -> RawTolerance {
    RawTolerance {
        shape: Some(t.shape),
        centroid: Some(t.centroid),
        rotation_deg: Some(t.rotation.to_degrees()),
        scale: Some(t.scale),
    }
}

pub(super) fn raw_world(w: &WorldSpec) -> RawWorld {
    RawWorld {
        duration_s: Some(w.duration_s),
        seed: Some(w.seed),
        physics_hz: w.physics_hz,
        gain_spread: Some(w.gain_spread),
        speed_limit: w.speed_limit,
        speed_limit_spread: Some(w.speed_limit_spread),
        velocity_noise: Some(w.velocity_noise),
        sensing_noise: Some(w.sensing_noise),
        dead_zone: Some(w.dead_zone),
        direction_error_deg: Some(w.direction_error_deg),
        delay_ms: Some(w.delay_ms),
        jitter_ms: Some(w.jitter_ms),
        dropout: Some(w.dropout),
        watchdog_ms: w.watchdog_ms,
        kinematics: w.unicycle.map(|_| "unicycle".to_string()),
        lookahead_m: w.unicycle.map(|u| u.lookahead_m),
        max_linear_mps: w.unicycle.and_then(|u| u.max_linear_mps),
        max_angular_rps: w.unicycle.and_then(|u| u.max_angular_rps),
    }
}

pub(super) fn raw_fault(f: &FaultSpec) -> RawFault {
    RawFault { at_s: f.at_s, action: f.action.name().to_string(), robot: f.action.robot() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_mission_round_trips_through_to_toml() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions");
        let mut seen = 0;
        for e in std::fs::read_dir(dir).unwrap() {
            let path = e.unwrap().path();
            let m = Mission::load(&path).unwrap();
            let back = Mission::parse("round trip", &m.to_toml()).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(back.shape, m.shape);
            assert_eq!(back.start, m.start);
            assert_eq!(back.world, m.world);
            assert_eq!(back.object, m.object);
            assert_eq!(back.faults, m.faults);
            assert_eq!(back.robots, m.robots);
            assert_eq!(back.safety, m.safety);
            assert_eq!(back.safety_off, m.safety_off);
            assert_eq!(back.controller.gains, m.controller.gains);
            assert_eq!(back.controller.law, m.controller.law);
            assert_eq!(back.rate_hz, m.rate_hz);
            assert_eq!(back.targets.len(), m.targets.len());
            for (a, b) in back.targets.iter().zip(&m.targets) {
                assert!((a.target.theta - b.target.theta).abs() <= 1e-15 * b.target.theta.abs().max(1.0));
                assert_eq!(a.target.centroid, b.target.centroid);
                assert_eq!(a.target.scale, b.target.scale);
                assert_eq!(a.hold_s, b.hold_s);
            }
            seen += 1;
        }
        assert!(seen >= 5, "only {seen} missions shipped");
    }
}
