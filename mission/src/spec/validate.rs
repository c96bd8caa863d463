//! Validation: the one check of a mission's raw shape into a [`Mission`], whether it came
//! from a file or from `MissionBuilder`. Every error names the field as a file spells it
//! (`target[0].scale`, `control.alpha_h`), and every number is bounded above by [`limits`].

use super::error::{Ctx, SpecError};
use super::fault::{unknown_fault, FaultAction, FaultKind, FaultSpec};
use super::limits;
use super::model::{Mission, Predict, Prediction, Retarget, TargetSpec, Tolerance, WorldSpec};
use super::object::validate_object;
use super::raw::{RawMission, RawRobots, RawWorld};
use super::safety::{check_clearance, validate_safety};
use crate::law::{Controller, Dim, Formation, Gains, Law, ShapeError, Target, Vec3};
use crate::ros2::{self, CmdType, PoseType, Ros2Robots, TypeHash};
use crate::unicycle::Unicycle;

pub(super) fn validate(file: &str, raw: RawMission) -> Result<Mission, SpecError> {
    let cx = Ctx { file };
    validate_name(&cx, &raw.name)?;

    // Shape: all rows 2D or all 3D, at least two robots, not degenerate.
    let rows = &raw.shape.points;
    if rows.len() < 2 {
        return Err(cx.err("shape.points", format!("needs at least 2 robots, got {}", rows.len())));
    }
    let d = rows[0].len();
    if d != 2 && d != 3 {
        return Err(cx.err("shape.points[0]", format!("points must be 2D or 3D, got {d} coordinates")));
    }
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != d) {
        return Err(cx.err(
            format!("shape.points[{i}]"),
            format!("mixed dimensions: row 0 has {d} coordinates, row {i} has {}", r.len()),
        ));
    }
    let dim = if d == 2 { Dim::D2 } else { Dim::D3 };
    let shape = cx.points("shape.points", rows, d)?;
    let formation = Formation::new(dim, &shape).map_err(|e| match e {
        ShapeError::Degenerate => cx.err("shape.points", "all points are equal: the shape is degenerate"),
        other => cx.err("shape.points", other.to_string()),
    })?;

    let start = match &raw.start {
        Some(s) => {
            if s.points.len() != shape.len() {
                return Err(
                    cx.err("start.points", format!("has {} rows but shape.points has {}", s.points.len(), shape.len()))
                );
            }
            cx.points("start.points", &s.points, d)?
        }
        None => shape.clone(),
    };

    // Control.
    let c = &raw.control;
    let law = Law::from_name(&c.law).ok_or_else(|| {
        let names: Vec<&str> = Law::ALL.iter().map(|(_, n)| *n).collect();
        cx.err("control.law", format!("unknown law {:?}; expected one of {}", c.law, names.join(", ")))
    })?;
    if !law.supports(dim) {
        return Err(cx.err("control.law", format!("law {:?} is defined in 2D only, but the shape is 3D", c.law)));
    }
    let gain = |name: &str, v: Option<f64>, default: f64| -> Result<f64, SpecError> {
        cx.positive(&format!("control.{name}"), v.unwrap_or(default))
    };
    let alpha_g = cx.non_negative("control.alpha_g", c.alpha_g.unwrap_or(0.0))?;
    let gains = Gains {
        alpha_h: gain("alpha_h", c.alpha_h, 1.0)?,
        alpha_g,
        alpha_0: gain("alpha_0", c.alpha_0, 1.0)?,
        alpha_theta: gain("alpha_theta", c.alpha_theta, 1.0)?,
        alpha_s: gain("alpha_s", c.alpha_s, 1.0)?,
        alpha_hd: gain("alpha_hd", c.alpha_hd, 1.0)?,
    };
    if alpha_g > 0.0 && !formation.has_affine() {
        let what = if dim == Dim::D2 { "collinear" } else { "coplanar" };
        return Err(cx.err(
            "control.alpha_g",
            format!("alpha_g > 0 needs a shape of full rank, but the shape is {what} (C_b C_bᵀ is singular)"),
        ));
    }
    let rate_hz = cx.positive("control.rate_hz", c.rate_hz)?;
    let mode = match c.predict.as_deref() {
        None => Predict::None,
        Some(name) => Predict::from_name(name).ok_or_else(|| {
            let names: Vec<&str> = Predict::ALL.iter().map(|(_, n)| *n).collect();
            cx.err("control.predict", format!("unknown prediction {name:?}; expected one of {}", names.join(", ")))
        })?,
    };
    let horizon_s =
        cx.positive("control.predict_horizon_s", c.predict_horizon_s.unwrap_or(Prediction::DEFAULT_HORIZON_S))?;
    let prediction = Prediction { mode, horizon_s };

    // Targets.
    if raw.target.is_empty() {
        return Err(cx.err("target", "at least one [[target]] is required"));
    }
    let mut targets = Vec::with_capacity(raw.target.len());
    for (k, t) in raw.target.iter().enumerate() {
        let field = format!("target[{k}]");
        targets.push(validate_target(
            &cx,
            &field,
            dim,
            &t.centroid,
            t.rotation_deg,
            t.axis.as_deref(),
            t.scale,
            t.hold_s,
        )?);
    }

    // Tolerances.
    let mut tolerance = Tolerance::default();
    if let Some(t) = &raw.tolerance {
        if let Some(x) = t.shape {
            tolerance.shape = cx.positive("tolerance.shape", x)?;
        }
        if let Some(x) = t.centroid {
            tolerance.centroid = cx.positive("tolerance.centroid", x)?;
        }
        if let Some(x) = t.rotation_deg {
            tolerance.rotation = cx.positive("tolerance.rotation_deg", x)?.to_radians();
        }
        if let Some(x) = t.scale {
            tolerance.scale = cx.positive("tolerance.scale", x)?;
        }
    }

    let world = match &raw.world {
        Some(w) => validate_world(&cx, w)?,
        None => WorldSpec::default(),
    };
    if world.unicycle.is_some() && dim != Dim::D2 {
        return Err(cx.err("world.kinematics", "unicycles drive in the plane: the shape must be 2D"));
    }
    if raw.shape.headings_deg.is_some() {
        return Err(cx.err("shape.headings_deg", "headings are the robots' start, in [start]"));
    }
    let start_headings = match (raw.start.as_ref().and_then(|s| s.headings_deg.as_ref()), world.unicycle) {
        (Some(_), None) => {
            return Err(cx.err("start.headings_deg", "applies to [world] kinematics = \"unicycle\" only"))
        }
        (Some(h), Some(_)) => {
            if h.len() != shape.len() {
                return Err(cx.err(
                    "start.headings_deg",
                    format!("has {} headings but shape.points has {} robots", h.len(), shape.len()),
                ));
            }
            if let Some(k) = h.iter().position(|x| !x.is_finite() || x.abs() > 360.0) {
                return Err(cx.err(format!("start.headings_deg[{k}]"), format!("must be in [−360, 360], got {}", h[k])));
            }
            h.iter().map(|d| d.to_radians()).collect()
        }
        (None, Some(_)) => vec![0.0; shape.len()],
        (None, None) => Vec::new(),
    };

    let object = raw.object.as_ref().map(|o| validate_object(&cx, o, dim, &start)).transpose()?;
    let mut faults = Vec::with_capacity(raw.fault.len());
    for (k, f) in raw.fault.iter().enumerate() {
        let at_s = cx.non_negative(&format!("fault[{k}].at_s"), f.at_s)?;
        let kind = FaultKind::from_name(&f.action)
            .ok_or_else(|| cx.err(format!("fault[{k}].action"), unknown_fault(&f.action)))?;
        if let Some(r) = f.robot.filter(|&r| kind.needs_robot() && r as usize >= shape.len()) {
            return Err(cx.err(format!("fault[{k}].robot"), format!("robot {r} is outside 0..{}", shape.len() - 1)));
        }
        let action = FaultAction::new(kind, f.robot).map_err(|e| cx.err(format!("fault[{k}].robot"), e.0))?;
        faults.push(FaultSpec { at_s, action });
    }

    let mut retargets = Vec::with_capacity(raw.retarget.len());
    for (k, r) in raw.retarget.iter().enumerate() {
        let field = format!("retarget[{k}]");
        let at_s = cx.non_negative(&format!("{field}.at_s"), r.at_s)?;
        if retargets.last().is_some_and(|p: &Retarget| p.at_s > at_s) {
            return Err(cx.err(format!("{field}.at_s"), "retargets must be in time order"));
        }
        if at_s > world.duration_s {
            return Err(cx.err(
                format!("{field}.at_s"),
                format!("{at_s} s is after the mission's end ({} s): it would never happen", world.duration_s),
            ));
        }
        let spec =
            validate_target(&cx, &field, dim, &r.centroid, r.rotation_deg, r.axis.as_deref(), r.scale, r.hold_s)?;
        retargets.push(Retarget { at_s, spec });
    }

    let robots = raw.robots.as_ref().map(|r| validate_robots(&cx, r)).transpose()?.flatten();
    if robots.is_some() {
        // The agents of ROS 2 robots hear no world's sensing: they steer to the mission's own
        // target, and switch only when the world announces it (`mission::switch`: retargets
        // are announced ahead of their tick, a target reached is not).
        if targets.len() != 1 {
            return Err(cx.err(
                "target",
                format!("[robots] kind = \"ros2\" needs exactly one [[target]] (got {}): a target reached is not announced to its agents; move it with [[retarget]] at a time instead", targets.len()),
            ));
        }
    }

    let (safety, safety_off) = match &raw.safety {
        Some(r) => validate_safety(&cx, r, dim)?,
        None => (None, false),
    };
    if robots.is_some() && safety.is_none() && !safety_off {
        return Err(cx.err(
            "safety",
            "[robots] kind = \"ros2\" drives real robots, which have bodies: add [safety] radius_m = <body radius, m> \
             (a TurtleBot 3 Burger: 0.105), or [safety] enabled = false to drive them as points, unprotected",
        ));
    }

    let m = Mission {
        name: raw.name,
        dim,
        shape,
        start,
        start_headings,
        targets,
        controller: Controller { law, gains },
        prediction,
        rate_hz,
        tolerance,
        world,
        object,
        faults,
        retargets,
        robots,
        safety,
        safety_off,
    };
    check_upper_bounds(&cx, &m)?;
    check_clearance(&cx, &m)?;
    Ok(m)
}

/// One target (`field` is `target[k]`, `retarget[k]`, or empty for a target on its own): the
/// centroid in the mission's dimension, an angle, a 3D mission's non-zero axis, a positive
/// scale, a non-negative hold, each within [`limits`].
#[allow(clippy::too_many_arguments)]
fn validate_target(
    cx: &Ctx<'_>,
    field: &str,
    dim: Dim,
    centroid: &[f64],
    rotation_deg: f64,
    axis: Option<&[f64]>,
    scale: f64,
    hold_s: f64,
) -> Result<TargetSpec, SpecError> {
    use limits::*;
    let f = |name: &str| if field.is_empty() { name.to_string() } else { format!("{field}.{name}") };
    let centroid = cx.point(&f("centroid"), centroid, dim.n())?;
    if centroid.amax() > MAX_COORD_M {
        return Err(cx.err(f("centroid"), format!("must be ≤ {MAX_COORD_M}, got {}", centroid.amax())));
    }
    let rotation_deg = cx.finite(&f("rotation_deg"), rotation_deg)?;
    if rotation_deg.abs() > 36_000.0 {
        return Err(cx.err(f("rotation_deg"), format!("must be within ±36000°, got {rotation_deg}")));
    }
    let axis = match (axis, dim) {
        (Some(_), Dim::D2) => return Err(cx.err(f("axis"), "is for 3D shapes only")),
        (Some(a), Dim::D3) => {
            let a = cx.point(&f("axis"), a, 3)?;
            if a.norm() <= 1e-12 {
                return Err(cx.err(f("axis"), "has zero length"));
            }
            a
        }
        (None, _) => Vec3::z(),
    };
    let scale = cx.positive(&f("scale"), scale)?;
    if scale > MAX_SCALE {
        return Err(cx.err(f("scale"), format!("must be ≤ {MAX_SCALE}, got {scale}")));
    }
    let hold_s = cx.non_negative(&f("hold_s"), hold_s)?;
    if hold_s > MAX_DURATION_S {
        return Err(cx.err(f("hold_s"), format!("must be ≤ {MAX_DURATION_S}, got {hold_s}")));
    }
    Ok(TargetSpec { target: Target::new(centroid, rotation_deg.to_radians(), axis, scale), hold_s })
}

impl TargetSpec {
    /// A target on its own from the keys of a `[[target]]`, checked as a file's `[[target]]`
    /// is. Errors name `what` in place of a file and the bare key as the field (`centroid`,
    /// `hold_s`), for the caller to name as its own input does.
    pub fn from_keys(
        what: &str,
        dim: Dim,
        centroid: &[f64],
        rotation_deg: f64,
        axis: Option<&[f64]>,
        scale: f64,
        hold_s: f64,
    ) -> Result<TargetSpec, SpecError> {
        validate_target(&Ctx { file: what }, "", dim, centroid, rotation_deg, axis, scale, hold_s)
    }
}

fn check_upper_bounds(cx: &Ctx<'_>, m: &Mission) -> Result<(), SpecError> {
    use limits::*;
    let at_most = |field: &str, x: f64, max: f64| -> Result<(), SpecError> {
        if x <= max {
            Ok(())
        } else {
            Err(cx.err(field, format!("must be ≤ {max}, got {x}")))
        }
    };
    if m.n() > MAX_ROBOTS {
        return Err(cx.err("shape.points", format!("must have at most {MAX_ROBOTS} robots, got {}", m.n())));
    }
    for (what, pts) in [("shape.points", &m.shape), ("start.points", &m.start)] {
        for (i, p) in pts.iter().enumerate() {
            at_most(&format!("{what}[{i}]"), p.amax(), MAX_COORD_M)?;
        }
    }
    let g = &m.controller.gains;
    for (name, x) in [
        ("alpha_h", g.alpha_h),
        ("alpha_g", g.alpha_g),
        ("alpha_0", g.alpha_0),
        ("alpha_theta", g.alpha_theta),
        ("alpha_s", g.alpha_s),
        ("alpha_hd", g.alpha_hd),
    ] {
        at_most(&format!("control.{name}"), x, MAX_GAIN)?;
    }
    at_most("control.rate_hz", m.rate_hz, MAX_RATE_HZ)?;
    at_most("control.predict_horizon_s", m.prediction.horizon_s, MAX_DURATION_S)?;
    for (k, t) in m.targets.iter().enumerate() {
        at_most(&format!("target[{k}].centroid"), t.target.centroid.amax(), MAX_COORD_M)?;
        at_most(&format!("target[{k}].scale"), t.target.scale, MAX_SCALE)?;
        at_most(&format!("target[{k}].hold_s"), t.hold_s, MAX_DURATION_S)?;
    }
    let tol = &m.tolerance;
    at_most("tolerance.shape", tol.shape, MAX_SCALE)?;
    at_most("tolerance.centroid", tol.centroid, MAX_COORD_M)?;
    at_most("tolerance.rotation_deg", tol.rotation.to_degrees(), 180.0)?;
    at_most("tolerance.scale", tol.scale, MAX_SCALE)?;
    let w = &m.world;
    at_most("world.duration_s", w.duration_s, MAX_DURATION_S)?;
    if w.duration_s * m.rate_hz > MAX_STEPS {
        return Err(cx.err(
            "world.duration_s",
            format!("duration_s · rate_hz must be ≤ {MAX_STEPS} control steps, got {}", w.duration_s * m.rate_hz),
        ));
    }
    if let Some(hz) = w.physics_hz {
        at_most("world.physics_hz", hz, MAX_PHYSICS_HZ)?;
    }
    if let Some(v) = w.speed_limit {
        at_most("world.speed_limit", v, MAX_SPEED)?;
    }
    at_most("world.velocity_noise", w.velocity_noise, MAX_SPEED)?;
    at_most("world.sensing_noise", w.sensing_noise, MAX_COORD_M)?;
    at_most("world.dead_zone", w.dead_zone, MAX_SPEED)?;
    at_most("world.delay_ms", w.delay_ms, MAX_DELAY_MS)?;
    at_most("world.jitter_ms", w.jitter_ms, MAX_DELAY_MS)?;
    if let Some(ms) = w.watchdog_ms {
        at_most("world.watchdog_ms", ms, MAX_DELAY_MS)?;
    }
    if let Some(o) = &m.object {
        if o.particles[0].saturating_mul(o.particles[1]) > MAX_PARTICLES {
            return Err(
                cx.err("object.particles", format!("must be at most {MAX_PARTICLES} particles, got {:?}", o.particles))
            );
        }
        at_most("object.center", o.center.amax(), MAX_COORD_M)?;
        at_most("object.size", o.size[0].max(o.size[1]), MAX_COORD_M)?;
    }
    for (k, f) in m.faults.iter().enumerate() {
        at_most(&format!("fault[{k}].at_s"), f.at_s, MAX_DURATION_S)?;
    }
    Ok(())
}

pub(super) fn validate_world(cx: &Ctx<'_>, w: &RawWorld) -> Result<WorldSpec, SpecError> {
    let d = WorldSpec::default();
    let opt_pos = |name: &str, v: Option<f64>| -> Result<Option<f64>, SpecError> {
        v.map(|x| cx.positive(&format!("world.{name}"), x)).transpose()
    };
    let nonneg = |name: &str, v: Option<f64>, def: f64| -> Result<f64, SpecError> {
        cx.non_negative(&format!("world.{name}"), v.unwrap_or(def))
    };
    let frac = |name: &str, v: Option<f64>| -> Result<f64, SpecError> {
        cx.fraction(&format!("world.{name}"), v.unwrap_or(0.0))
    };
    let direction_error_deg = nonneg("direction_error_deg", w.direction_error_deg, 0.0)?;
    if direction_error_deg > 180.0 {
        return Err(cx.err("world.direction_error_deg", format!("must be ≤ 180, got {direction_error_deg}")));
    }
    // A TOML integer is an i64: a larger seed (possible only in a built mission) could not be
    // written back into a mission file for the runtime.
    let seed = w.seed.unwrap_or(0);
    if i64::try_from(seed).is_err() {
        return Err(cx.err("world.seed", format!("must be at most {}, got {seed}", i64::MAX)));
    }
    Ok(WorldSpec {
        duration_s: cx.positive("world.duration_s", w.duration_s.unwrap_or(d.duration_s))?,
        seed,
        physics_hz: opt_pos("physics_hz", w.physics_hz)?,
        gain_spread: frac("gain_spread", w.gain_spread)?,
        speed_limit: opt_pos("speed_limit", w.speed_limit)?,
        speed_limit_spread: frac("speed_limit_spread", w.speed_limit_spread)?,
        velocity_noise: nonneg("velocity_noise", w.velocity_noise, 0.0)?,
        sensing_noise: nonneg("sensing_noise", w.sensing_noise, 0.0)?,
        dead_zone: nonneg("dead_zone", w.dead_zone, 0.0)?,
        direction_error_deg,
        delay_ms: nonneg("delay_ms", w.delay_ms, 0.0)?,
        jitter_ms: nonneg("jitter_ms", w.jitter_ms, 0.0)?,
        dropout: frac("dropout", w.dropout)?,
        watchdog_ms: opt_pos("watchdog_ms", w.watchdog_ms)?,
        unicycle: validate_kinematics(cx, w)?,
    })
}

/// `[robots]`: `kind = "sim"` (the default, `None`) or `"ros2"` with its names and types.
fn validate_robots(cx: &Ctx<'_>, r: &RawRobots) -> Result<Option<Ros2Robots>, SpecError> {
    let d = Ros2Robots::default();
    match r.kind.as_str() {
        "sim" => {
            let set = [
                ("domain_id", r.domain_id.is_some()),
                ("namespace", r.namespace.is_some()),
                ("pose_topic", r.pose_topic.is_some()),
                ("pose_type", r.pose_type.is_some()),
                ("cmd_topic", r.cmd_topic.is_some()),
                ("cmd_type", r.cmd_type.is_some()),
                ("type_hash", r.type_hash.is_some()),
                ("keep_last_command", r.keep_last_command.is_some()),
                ("goal_topic", r.goal_topic.is_some()),
                ("goal_frame", r.goal_frame.is_some()),
            ];
            match set.iter().find(|(_, s)| *s) {
                Some((name, _)) => Err(cx.err(format!("robots.{name}"), "applies to kind = \"ros2\" only")),
                None => Ok(None),
            }
        }
        "ros2" => {
            let domain_id = r.domain_id.unwrap_or(d.domain_id);
            if domain_id > 232 {
                return Err(cx.err("robots.domain_id", format!("must be in 0..=232 (ROS_DOMAIN_ID), got {domain_id}")));
            }
            let namespace = r.namespace.clone().unwrap_or(d.namespace);
            ros2::check_namespace_pattern(&namespace).map_err(|m| cx.err("robots.namespace", m))?;
            let topic = |field: &str, v: &Option<String>, default: String| -> Result<String, SpecError> {
                let t = v.clone().unwrap_or(default);
                ros2::check_name(&t, false).map_err(|m| cx.err(format!("robots.{field}"), m))?;
                Ok(t)
            };
            let pose_topic = topic("pose_topic", &r.pose_topic, d.pose_topic)?;
            let cmd_topic = topic("cmd_topic", &r.cmd_topic, d.cmd_topic)?;
            if pose_topic == cmd_topic {
                return Err(cx.err("robots.cmd_topic", format!("is the pose topic too ({pose_topic:?})")));
            }
            let known = |names: &[&str]| names.join(", ");
            let pose_type = match r.pose_type.as_deref() {
                None => d.pose_type,
                Some(n) => PoseType::from_name(n).ok_or_else(|| {
                    let names: Vec<&str> = PoseType::ALL.iter().map(|(_, n)| *n).collect();
                    cx.err("robots.pose_type", format!("unknown pose type {n:?}; expected one of {}", known(&names)))
                })?,
            };
            let cmd_type = match r.cmd_type.as_deref() {
                None => d.cmd_type,
                Some(n) => CmdType::from_name(n).ok_or_else(|| {
                    let names: Vec<&str> = CmdType::ALL.iter().map(|(_, n)| *n).collect();
                    cx.err("robots.cmd_type", format!("unknown command type {n:?}; expected one of {}", known(&names)))
                })?,
            };
            let type_hash = match r.type_hash.as_deref() {
                None => d.type_hash,
                Some(n) => TypeHash::from_name(n).ok_or_else(|| {
                    cx.err(
                        "robots.type_hash",
                        format!("unknown type hash {n:?}; expected rihs01 (Iron and later) or humble"),
                    )
                })?,
            };
            let keep_last_command = r.keep_last_command.unwrap_or(d.keep_last_command);
            // A goal topic is fully qualified (RViz2's `/goal_pose`); one of the robots' own
            // topics would be read as goals.
            if let Some(t) = &r.goal_topic {
                ros2::check_name(t, true).map_err(|m| cx.err("robots.goal_topic", m))?;
            }
            let goal_frame = r.goal_frame.clone().unwrap_or(d.goal_frame);
            if goal_frame.is_empty() || goal_frame.chars().any(|c| c.is_whitespace() || c.is_control()) {
                return Err(cx.err(
                    "robots.goal_frame",
                    format!("must be a frame id such as \"world\" or \"map\", got {goal_frame:?}"),
                ));
            }
            Ok(Some(Ros2Robots {
                domain_id,
                namespace,
                pose_topic,
                pose_type,
                cmd_topic,
                cmd_type,
                type_hash,
                keep_last_command,
                goal_topic: r.goal_topic.clone(),
                goal_frame,
            }))
        }
        other => Err(cx.err("robots.kind", format!("unknown kind {other:?}; expected sim or ros2"))),
    }
}

/// `kinematics` and the unicycle's keys, which mean nothing for holonomic robots.
fn validate_kinematics(cx: &Ctx<'_>, w: &RawWorld) -> Result<Option<Unicycle>, SpecError> {
    let unicycle_keys =
        [("lookahead_m", w.lookahead_m), ("max_linear_mps", w.max_linear_mps), ("max_angular_rps", w.max_angular_rps)];
    match w.kinematics.as_deref() {
        None | Some("holonomic") => {
            if let Some((name, _)) = unicycle_keys.iter().find(|(_, v)| v.is_some()) {
                return Err(cx.err(format!("world.{name}"), "applies to kinematics = \"unicycle\" only"));
            }
            Ok(None)
        }
        Some("unicycle") => {
            let opt = |name: &str, v: Option<f64>| v.map(|x| cx.positive(&format!("world.{name}"), x)).transpose();
            Ok(Some(Unicycle {
                lookahead_m: cx.positive("world.lookahead_m", w.lookahead_m.unwrap_or(DEFAULT_LOOKAHEAD_M))?,
                max_linear_mps: opt("max_linear_mps", w.max_linear_mps)?,
                max_angular_rps: opt("max_angular_rps", w.max_angular_rps)?,
            }))
        }
        Some(other) => {
            Err(cx.err("world.kinematics", format!("unknown kinematics {other:?}; expected holonomic or unicycle")))
        }
    }
}

/// The look-ahead distance when none is given (m): the Robotarium's default order of
/// magnitude for a robot a few decimetres across.
const DEFAULT_LOOKAHEAD_M: f64 = 0.1;

/// Team names become Zenoh key segments: keep them to a safe alphabet.
pub fn validate_team_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 64 {
        return Err(format!("must be 1 to 64 characters, got {}", name.len()));
    }
    if let Some(c) = name.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_')) {
        return Err(format!("{name:?} contains {c:?}; use letters, digits, '-' and '_'"));
    }
    Ok(())
}

pub(super) fn validate_name(cx: &Ctx<'_>, name: &str) -> Result<(), SpecError> {
    validate_team_name(name).map_err(|m| cx.err("name", m))
}
