//! Missions built by programs (the experiments, `mission bench`, tests): [`MissionBuilder`]
//! fills the file's raw shape from typed values and runs the file's validation on it.

use super::error::{Ctx, SpecError};
use super::fault::FaultSpec;
use super::model::{Mission, Prediction, Tolerance, WorldSpec};
use super::object::{raw_object, ObjectSpec};
use super::raw::{
    default_rate, raw_control, raw_fault, raw_point, raw_robots, raw_safety, raw_tolerance, raw_world, RawControl,
    RawMission, RawPoints, RawTarget,
};
use super::validate::validate;
use crate::law::{Dim, Gains, Law, Vec3};
use crate::ros2::Ros2Robots;
use crate::safety::Safety;

/// One `[[target]]` as a program writes it: the file's keys, in the file's units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetKeys {
    /// q_0d, the target's centroid.
    pub centroid: Vec3,
    /// θ_d in degrees; in 3D the angle about `axis`.
    pub rotation_deg: f64,
    /// The rotation axis, 3D only; `None` is z.
    pub axis: Option<Vec3>,
    /// s_d > 0.
    pub scale: f64,
    /// Seconds to stay within tolerance before the next target.
    pub hold_s: f64,
}

impl TargetKeys {
    /// Q_T = s_d R_d C_b + q_0d with q_0d = `centroid`, θ_d = `rotation_deg` (about z), s_d =
    /// `scale`; not held.
    pub fn new(centroid: Vec3, rotation_deg: f64, scale: f64) -> TargetKeys {
        TargetKeys { centroid, rotation_deg, axis: None, scale, hold_s: 0.0 }
    }
}

/// A mission assembled by a program instead of read from a file. It fills the file's raw shape
/// and [`build`](MissionBuilder::build) runs the very validation [`Mission::parse`] runs, so a
/// built mission obeys every rule a file does and a bad value is reported under the file's
/// field name (`target[0].scale`, `control.alpha_h`).
///
/// What is not set takes the file's default: start = shape, the default gains, 100 Hz, the
/// default tolerances, the ideal world.
///
/// ```
/// use mission::spec::{MissionBuilder, TargetKeys};
/// use mission::{Dim, Law, Vec3};
///
/// let square = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)].map(|(x, y)| Vec3::new(x, y, 0.0));
/// let m = MissionBuilder::new("square", Dim::D2, Law::Decoupled)
///     .shape(&square)
///     .target(TargetKeys::new(Vec3::new(3.0, 1.0, 0.0), 45.0, 1.5))
///     .duration_s(10.0)
///     .build()?;
/// assert_eq!((m.n(), m.steps()), (4, 1000));
/// # Ok::<(), mission::SpecError>(())
/// ```
#[derive(Clone, Debug)]
pub struct MissionBuilder {
    name: String,
    dim: Dim,
    law: Law,
    shape: Vec<Vec3>,
    start: Option<Vec<Vec3>>,
    targets: Vec<TargetKeys>,
    gains: Option<Gains>,
    rate_hz: Option<f64>,
    prediction: Option<Prediction>,
    tolerance: Option<Tolerance>,
    world: WorldSpec,
    object: Option<ObjectSpec>,
    faults: Vec<FaultSpec>,
    robots: Option<Ros2Robots>,
    safety: Option<Safety>,
    headings_deg: Option<Vec<f64>>,
}

impl MissionBuilder {
    /// A mission of team `name` in `dim` dimensions, driven by `law`.
    pub fn new(name: impl Into<String>, dim: Dim, law: Law) -> MissionBuilder {
        MissionBuilder {
            name: name.into(),
            dim,
            law,
            shape: Vec::new(),
            start: None,
            targets: Vec::new(),
            gains: None,
            rate_hz: None,
            prediction: None,
            tolerance: None,
            world: WorldSpec::default(),
            object: None,
            faults: Vec::new(),
            robots: None,
            safety: None,
            headings_deg: None,
        }
    }

    /// The unicycles' start headings in degrees (`[start] headings_deg`).
    pub fn headings_deg(mut self, headings: &[f64]) -> MissionBuilder {
        self.headings_deg = Some(headings.to_vec());
        self
    }

    /// `[safety]`: the robots' bodies and the filter (validated as a file's table is).
    pub fn safety(mut self, safety: Safety) -> MissionBuilder {
        self.safety = Some(safety);
        self
    }

    /// `[robots] kind = "ros2"` with these names and types.
    pub fn ros2_robots(mut self, robots: Ros2Robots) -> MissionBuilder {
        self.robots = Some(robots);
        self
    }

    /// C, robot i's desired shape point (`[shape] points`; z = 0 in 2D).
    pub fn shape(mut self, points: &[Vec3]) -> MissionBuilder {
        self.shape = points.to_vec();
        self
    }

    /// Q(0) (`[start] points`); without it the robots start on the shape.
    pub fn start(mut self, points: &[Vec3]) -> MissionBuilder {
        self.start = Some(points.to_vec());
        self
    }

    /// Appends a `[[target]]`; targets are reached in the order they are added.
    pub fn target(mut self, target: TargetKeys) -> MissionBuilder {
        self.targets.push(target);
        self
    }

    /// Every gain of `[control]`.
    pub fn gains(mut self, gains: Gains) -> MissionBuilder {
        self.gains = Some(gains);
        self
    }

    /// `control.rate_hz`.
    pub fn rate_hz(mut self, rate_hz: f64) -> MissionBuilder {
        self.rate_hz = Some(rate_hz);
        self
    }

    /// `control.predict` and `control.predict_horizon_s`.
    pub fn prediction(mut self, p: Prediction) -> MissionBuilder {
        self.prediction = Some(p);
        self
    }

    /// `[tolerance]` (the rotation goes through degrees, as in a file).
    pub fn tolerance(mut self, tolerance: Tolerance) -> MissionBuilder {
        self.tolerance = Some(tolerance);
        self
    }

    /// `world.duration_s`.
    pub fn duration_s(mut self, duration_s: f64) -> MissionBuilder {
        self.world.duration_s = duration_s;
        self
    }

    /// The whole `[world]`, its `duration_s` included (it replaces an earlier
    /// [`duration_s`](MissionBuilder::duration_s)).
    pub fn world(mut self, world: WorldSpec) -> MissionBuilder {
        self.world = world;
        self
    }

    /// `[object]`, every key given (the rotation goes through degrees, as in a file).
    pub fn object(mut self, object: ObjectSpec) -> MissionBuilder {
        self.object = Some(object);
        self
    }

    /// Appends a `[[fault]]`.
    pub fn fault(mut self, fault: FaultSpec) -> MissionBuilder {
        self.faults.push(fault);
        self
    }

    /// Validates the mission, exactly as [`Mission::parse`] validates a file. Errors name the
    /// mission (`mission "NAME"`) where a file's would name the file.
    pub fn build(self) -> Result<Mission, SpecError> {
        let file = format!("mission {:?}", self.name);
        let cx = Ctx { file: &file };
        // A 2D row is [x, y]: a z it cannot carry is refused rather than dropped.
        if self.dim == Dim::D2 {
            let mut points: Vec<(String, &Vec3)> = Vec::new();
            points.extend(self.shape.iter().enumerate().map(|(i, p)| (format!("shape.points[{i}]"), p)));
            for (i, p) in self.start.iter().flatten().enumerate() {
                points.push((format!("start.points[{i}]"), p));
            }
            for (k, t) in self.targets.iter().enumerate() {
                points.push((format!("target[{k}].centroid"), &t.centroid));
            }
            if let Some(o) = &self.object {
                points.push(("object.center".to_string(), &o.center));
            }
            if let Some((field, p)) = points.into_iter().find(|(_, p)| p.z != 0.0) {
                return Err(cx.err(field, format!("must have 2 coordinates in a 2D mission, got z = {}", p.z)));
            }
        }
        let row = |p: &Vec3| raw_point(self.dim, p);
        let raw = RawMission {
            shape: RawPoints { points: self.shape.iter().map(row).collect(), headings_deg: None },
            start: self
                .start
                .as_ref()
                .map(|ps| RawPoints { points: ps.iter().map(row).collect(), headings_deg: self.headings_deg.clone() }),
            target: self
                .targets
                .iter()
                .map(|t| RawTarget {
                    centroid: row(&t.centroid),
                    rotation_deg: t.rotation_deg,
                    // Written with three coordinates even in 2D, so validation refuses it there.
                    axis: t.axis.map(|a| raw_point(Dim::D3, &a)),
                    scale: t.scale,
                    hold_s: t.hold_s,
                })
                .collect(),
            control: RawControl {
                predict: self.prediction.map(|p| p.mode.name().to_string()),
                predict_horizon_s: self.prediction.map(|p| p.horizon_s),
                ..raw_control(self.law, self.gains.as_ref(), self.rate_hz.unwrap_or_else(default_rate))
            },
            tolerance: self.tolerance.as_ref().map(raw_tolerance),
            world: Some(raw_world(&self.world)),
            object: self.object.as_ref().map(raw_object),
            fault: self.faults.iter().map(raw_fault).collect(),
            retarget: Vec::new(),
            robots: self.robots.as_ref().map(raw_robots),
            safety: raw_safety(&self.safety, false),
            name: self.name,
        };
        validate(&file, raw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::FaultAction;

    fn shipped(name: &str) -> (std::path::PathBuf, String) {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions").join(name);
        let text = std::fs::read_to_string(&path).unwrap();
        (path, text)
    }

    fn v2(p: &[(f64, f64)]) -> Vec<Vec3> {
        p.iter().map(|&(x, y)| Vec3::new(x, y, 0.0)).collect()
    }

    /// hexagon.toml's only target.
    fn hexagon_target() -> TargetKeys {
        TargetKeys::new(Vec3::new(4.0, 2.0, 0.0), 30.0, 1.5)
    }

    /// `missions/hexagon.toml` key for key, named `name`, with `target` as its only target.
    fn hexagon_named(name: &str, target: TargetKeys) -> MissionBuilder {
        let h = 0.8660254037844386;
        MissionBuilder::new(name, Dim::D2, Law::Decoupled)
            .shape(&v2(&[(1.0, 0.0), (0.5, h), (-0.5, h), (-1.0, 0.0), (-0.5, -h), (0.5, -h)]))
            .start(&v2(&[(-2.0, -1.0), (3.0, 2.5), (-0.5, 3.0), (2.5, -1.5), (-3.0, 1.5), (1.0, -3.0)]))
            .target(target)
            .gains(Gains { alpha_g: 10.0, ..Gains::default() })
            .rate_hz(100.0)
            .duration_s(12.0)
    }

    fn hexagon() -> MissionBuilder {
        hexagon_named("hexagon", hexagon_target())
    }

    #[test]
    fn a_built_mission_equals_the_file_it_spells_out() {
        let (path, _) = shipped("hexagon.toml");
        let file = Mission::load(&path).unwrap();
        let built = hexagon().build().unwrap();
        assert_eq!(built.name, file.name);
        assert_eq!(built.dim, file.dim);
        assert_eq!(built.shape, file.shape);
        assert_eq!(built.start, file.start);
        assert_eq!(built.targets, file.targets);
        assert_eq!(built.controller.law, file.controller.law);
        assert_eq!(built.controller.gains, file.controller.gains);
        assert_eq!(built.rate_hz, file.rate_hz);
        assert_eq!(built.tolerance, file.tolerance);
        assert_eq!(built.world, file.world);
        assert_eq!(built.object, file.object);
        assert_eq!(built.faults, file.faults);
    }

    #[test]
    fn a_built_mission_round_trips_through_to_toml() {
        let m = hexagon()
            .target(TargetKeys { hold_s: 0.5, ..TargetKeys::new(Vec3::new(-1.0, 0.5, 0.0), -20.0, 0.7) })
            .world(WorldSpec { seed: 7, delay_ms: 5.0, watchdog_ms: Some(800.0), ..WorldSpec::default() })
            .fault(FaultSpec { at_s: 1.0, action: FaultAction::Kill(2) })
            .build()
            .unwrap();
        let back = Mission::parse("round trip", &m.to_toml()).unwrap();
        assert_eq!(back.targets.len(), 2);
        assert_eq!(back.targets[1].hold_s, 0.5);
        assert_eq!(back.world, m.world);
        assert_eq!(back.faults, m.faults);
        assert_eq!(back.start, m.start);
    }

    /// The builder and the parser report a bad value under the same field: each case changes
    /// one key of hexagon.toml's text and the same key of the builder.
    #[test]
    fn an_invalid_field_is_named_as_the_parser_names_it() {
        let (_, text) = shipped("hexagon.toml");
        let t0 = hexagon_target();
        let hexagon_to = |t: TargetKeys| hexagon_named("hexagon", t);
        let cases: Vec<(&str, &str, &str, MissionBuilder)> = vec![
            ("target[0].scale", "scale = 1.5", "scale = 0.0", hexagon_to(TargetKeys { scale: 0.0, ..t0 })),
            (
                "target[0].axis",
                "scale = 1.5",
                "scale = 1.5\naxis = [0.0, 0.0, 1.0]",
                hexagon_to(TargetKeys { axis: Some(Vec3::z()), ..t0 }),
            ),
            (
                "control.alpha_h",
                "alpha_h = 1.0",
                "alpha_h = -1.0",
                hexagon().gains(Gains { alpha_h: -1.0, alpha_g: 10.0, ..Gains::default() }),
            ),
            ("control.rate_hz", "rate_hz = 100.0", "rate_hz = 0.0", hexagon().rate_hz(0.0)),
            ("world.duration_s", "duration_s = 12.0", "duration_s = -1.0", hexagon().duration_s(-1.0)),
            (
                "world.dropout",
                "duration_s = 12.0",
                "duration_s = 12.0\ndropout = 1.0",
                hexagon().world(WorldSpec { duration_s: 12.0, dropout: 1.0, ..WorldSpec::default() }),
            ),
            ("name", "name = \"hexagon\"", "name = \"hex/agon\"", hexagon_named("hex/agon", t0)),
        ];
        for (field, from, to, builder) in cases {
            assert!(text.contains(from), "{field}: hexagon.toml has no {from:?}");
            let parsed = Mission::parse("hexagon.toml", &text.replacen(from, to, 1)).unwrap_err();
            let built = builder.build().map(|_| ()).unwrap_err();
            assert_eq!(parsed.field, field, "parser: {parsed}");
            assert_eq!(built.field, field, "builder: {built}");
            assert_eq!(built.msg, parsed.msg, "{field}");
        }
    }

    #[test]
    fn a_2d_point_off_the_plane_is_refused_not_dropped() {
        let mut start = hexagon().build().unwrap().start;
        start[3].z = 0.5;
        let e = hexagon().start(&start).build().map(|_| ()).unwrap_err();
        assert_eq!(e.field, "start.points[3]", "{e}");
    }

    #[test]
    fn the_world_and_the_name_are_replaced_through_validation() {
        let (path, text) = shipped("hexagon.toml");
        let m = Mission::load(&path).unwrap();
        let w = m.with_name("hexagon-7").unwrap().with_world_toml("duration_s = 3.0\ndelay_ms = 5").unwrap();
        assert_eq!(w.name, "hexagon-7");
        assert_eq!(w.world, WorldSpec { duration_s: 3.0, delay_ms: 5.0, ..WorldSpec::default() });
        assert_eq!((w.shape, w.targets), (m.shape.clone(), m.targets.clone()));

        assert_eq!(m.with_name("hex agon").unwrap_err().field, "name");
        // An unknown key and an out-of-range value carry the names a file's error would.
        let file_err = |world: &str| {
            Mission::parse("f", &text.replacen("duration_s = 12.0", world, 1)).map(|_| ()).unwrap_err().field
        };
        for snippet in ["duration_s = 3.0\ndelay = 5", "dropout = 1.5", "seed = \"x\""] {
            let e = m.with_world_toml(snippet).map(|_| ()).unwrap_err();
            assert_eq!(e.field, file_err(snippet), "{snippet}: {e}");
        }
        assert_eq!(m.with_world_toml("delay = 5").unwrap_err().field, "world.delay");
        let huge = WorldSpec { seed: u64::MAX, ..WorldSpec::default() };
        assert_eq!(m.with_world(&huge).unwrap_err().field, "world.seed");
    }
}
