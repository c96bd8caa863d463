//! The mission file: TOML parsed with serde, then validated once into [`Mission`], a type that
//! cannot be wrong (the control law downstream never fails).
//!
//! Every table rejects unknown keys: a typo in a gain must not silently become the default.

use std::path::Path;

use serde::Deserialize;

use crate::law::{Controller, Dim, Formation, Gains, Law, ShapeError, Target, Vec3};

/// A mission-file error: which file, which field, what is wrong. Displayed on one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {field}: {msg}")]
pub struct SpecError {
    pub file: String,
    pub field: String,
    pub msg: String,
}

/// Tolerances that decide when a target is reached, each relative to the target's size
/// (s_d ρ, ρ = √(c_s/N) the shape's RMS radius) except the rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// √(2γ/N) / (s_d ρ): the RMS deformation relative to the target's RMS radius.
    pub shape: f64,
    /// ‖e_0‖ / (s_d ρ).
    pub centroid: f64,
    /// |e_θ| in radians (given in degrees in the file).
    pub rotation: f64,
    /// |e_s| / s_d.
    pub scale: f64,
}

impl Default for Tolerance {
    /// 1 % of the target's size in shape, centroid and scale, and 1° in rotation: tight enough
    /// that a reached formation is visibly exact, loose enough for the perturbed worlds of
    /// Sec. VI-B to settle inside it.
    fn default() -> Self {
        Tolerance {
            shape: 0.01,
            centroid: 0.01,
            rotation: 1f64.to_radians(),
            scale: 0.01,
        }
    }
}

/// One target of the sequence: Q_T = s_d R_d C_b + q_0d (2), plus how long it must be held.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetSpec {
    pub target: Target,
    /// Seconds the team must stay within tolerance before the target counts as reached.
    pub hold_s: f64,
}

/// The `[world]` section: what the simulated world does to the ideal kinematics q̇_i = u_i.
/// Every key is optional; the defaults give the ideal sampled-data system.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldSpec {
    /// Simulated duration in seconds. Default 20.
    pub duration_s: f64,
    /// Seed of every random draw (gains, limits, noise, delay, dropout). Default 0.
    pub seed: u64,
    /// Physics integration rate in Hz (the networked world's fixed step). Default: the
    /// control rate.
    pub physics_hz: Option<f64>,
    /// Per-robot actuation gain k_i uniform in [1 − s, 1 + s] (fraction, 0 ≤ s < 1). Default 0.
    pub gain_spread: f64,
    /// Maximum speed ‖q̇_i‖ in m/s. Default: none.
    pub speed_limit: Option<f64>,
    /// Per-robot speed limit uniform in [L (1 − s), L] (fraction, 0 ≤ s < 1). Default 0.
    pub speed_limit_spread: f64,
    /// Standard deviation of additive Gaussian velocity noise, per axis, in m/s. Default 0.
    pub velocity_noise: f64,
    /// Standard deviation of Gaussian position-sensing noise, per axis, in m. Default 0.
    pub sensing_noise: f64,
    /// Commands with ‖u_i‖ below this speed (m/s) are not executed (a dead zone). Default 0.
    pub dead_zone: f64,
    /// Every command is rotated by a random angle uniform in [−b, b], b in degrees (Sec. V-E).
    /// Default 0.
    pub direction_error_deg: f64,
    /// Mean one-way message delay in ms. Default 0.
    pub delay_ms: f64,
    /// Delay jitter: uniform in [−j, +j] ms around the mean (never below 0). Default 0.
    pub jitter_ms: f64,
    /// Probability that a message is lost (0 ≤ p < 1). Default 0.
    pub dropout: f64,
    /// A robot whose last command is older than this (ms) is stopped. Default: 5 control
    /// periods, at least 100 ms.
    pub watchdog_ms: Option<f64>,
}

impl Default for WorldSpec {
    fn default() -> Self {
        WorldSpec {
            duration_s: 20.0,
            seed: 0,
            physics_hz: None,
            gain_spread: 0.0,
            speed_limit: None,
            speed_limit_spread: 0.0,
            velocity_noise: 0.0,
            sensing_noise: 0.0,
            dead_zone: 0.0,
            direction_error_deg: 0.0,
            delay_ms: 0.0,
            jitter_ms: 0.0,
            dropout: 0.0,
            watchdog_ms: None,
        }
    }
}

impl WorldSpec {
    /// True when nothing perturbs the ideal sampled-data system.
    pub fn is_ideal(&self) -> bool {
        self.gain_spread == 0.0
            && self.speed_limit.is_none()
            && self.velocity_noise == 0.0
            && self.sensing_noise == 0.0
            && self.dead_zone == 0.0
            && self.direction_error_deg == 0.0
            && self.delay_ms == 0.0
            && self.jitter_ms == 0.0
            && self.dropout == 0.0
    }
}

/// A validated mission: the shape, where the robots start, the targets in order, the
/// controller and the world.
#[derive(Clone, Debug)]
pub struct Mission {
    /// Team name: letters, digits, '-' and '_'; the namespace of every message.
    pub name: String,
    pub dim: Dim,
    /// C: robot i's desired shape point (z = 0 in 2D).
    pub shape: Vec<Vec3>,
    /// Q(0) for simulated worlds.
    pub start: Vec<Vec3>,
    pub targets: Vec<TargetSpec>,
    pub controller: Controller,
    /// Control rate in Hz; the sampled-data tick is dt = 1/rate_hz.
    pub rate_hz: f64,
    pub tolerance: Tolerance,
    pub world: WorldSpec,
}

impl Mission {
    /// Number of robots N.
    pub fn n(&self) -> usize {
        self.shape.len()
    }

    /// The control period dt = 1/rate_hz in seconds.
    pub fn dt(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Number of control steps of the run: round(duration_s · rate_hz).
    pub fn steps(&self) -> u64 {
        (self.world.duration_s * self.rate_hz).round() as u64
    }

    /// The tolerances that decide "reached" for this mission's law: a law that does not control
    /// the rotation (`current-shape` in 3D, Sec. V-D) is not judged on it.
    pub fn reach_tolerance(&self) -> Tolerance {
        let mut t = self.tolerance;
        if self.controller.law == Law::CurrentShape && self.dim == Dim::D3 {
            t.rotation = f64::INFINITY;
        }
        t
    }

    /// The formation of the full team (validation guaranteed it exists).
    pub fn formation(&self) -> Formation {
        Formation::new(self.dim, &self.shape).expect("validated shape")
    }

    /// Reads and validates a mission file.
    pub fn load(path: &Path) -> Result<Mission, SpecError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SpecError {
            file: file.clone(),
            field: "-".into(),
            msg: format!("cannot read: {e}"),
        })?;
        Mission::parse(&file, &text)
    }

    /// Parses and validates mission text; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Mission, SpecError> {
        let raw: RawMission = toml::from_str(text).map_err(|e| toml_error(file, text, &e))?;
        validate(file, raw)
    }
}

// ---------------------------------------------------------------------------------------------
// Raw serde shapes of the file. Only these derive `Deserialize`.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMission {
    name: String,
    shape: RawPoints,
    start: Option<RawPoints>,
    #[serde(default)]
    target: Vec<RawTarget>,
    control: RawControl,
    tolerance: Option<RawTolerance>,
    world: Option<RawWorld>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPoints {
    points: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    centroid: Vec<f64>,
    #[serde(default)]
    rotation_deg: f64,
    axis: Option<Vec<f64>>,
    #[serde(default = "one")]
    scale: f64,
    #[serde(default)]
    hold_s: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawControl {
    law: String,
    alpha_h: Option<f64>,
    alpha_g: Option<f64>,
    alpha_0: Option<f64>,
    alpha_theta: Option<f64>,
    alpha_s: Option<f64>,
    alpha_hd: Option<f64>,
    #[serde(default = "default_rate")]
    rate_hz: f64,
}

fn default_rate() -> f64 {
    100.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTolerance {
    shape: Option<f64>,
    centroid: Option<f64>,
    rotation_deg: Option<f64>,
    scale: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWorld {
    duration_s: Option<f64>,
    seed: Option<u64>,
    physics_hz: Option<f64>,
    gain_spread: Option<f64>,
    speed_limit: Option<f64>,
    speed_limit_spread: Option<f64>,
    velocity_noise: Option<f64>,
    sensing_noise: Option<f64>,
    dead_zone: Option<f64>,
    direction_error_deg: Option<f64>,
    delay_ms: Option<f64>,
    jitter_ms: Option<f64>,
    dropout: Option<f64>,
    watchdog_ms: Option<f64>,
}

// ---------------------------------------------------------------------------------------------
// Validation.

struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, field: impl Into<String>, msg: impl Into<String>) -> SpecError {
        SpecError {
            file: self.file.to_string(),
            field: field.into(),
            msg: msg.into(),
        }
    }

    fn finite(&self, field: &str, x: f64) -> Result<f64, SpecError> {
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(field, format!("must be a finite number, got {x}")))
        }
    }

    fn positive(&self, field: &str, x: f64) -> Result<f64, SpecError> {
        self.finite(field, x)?;
        if x > 0.0 {
            Ok(x)
        } else {
            Err(self.err(field, format!("must be > 0, got {x}")))
        }
    }

    fn non_negative(&self, field: &str, x: f64) -> Result<f64, SpecError> {
        self.finite(field, x)?;
        if x >= 0.0 {
            Ok(x)
        } else {
            Err(self.err(field, format!("must be ≥ 0, got {x}")))
        }
    }

    fn fraction(&self, field: &str, x: f64) -> Result<f64, SpecError> {
        self.non_negative(field, x)?;
        if x < 1.0 {
            Ok(x)
        } else {
            Err(self.err(field, format!("must be in [0, 1), got {x}")))
        }
    }

    fn point(&self, field: &str, p: &[f64], dim: usize) -> Result<Vec3, SpecError> {
        if p.len() != dim {
            return Err(self.err(
                field,
                format!("must have {dim} coordinates, got {}", p.len()),
            ));
        }
        for x in p {
            self.finite(field, *x)?;
        }
        Ok(Vec3::new(p[0], p[1], if dim == 3 { p[2] } else { 0.0 }))
    }

    fn points(&self, field: &str, rows: &[Vec<f64>], dim: usize) -> Result<Vec<Vec3>, SpecError> {
        rows.iter()
            .enumerate()
            .map(|(i, r)| self.point(&format!("{field}[{i}]"), r, dim))
            .collect()
    }
}

fn validate(file: &str, raw: RawMission) -> Result<Mission, SpecError> {
    let cx = Ctx { file };
    validate_name(&cx, &raw.name)?;

    // Shape: all rows 2D or all 3D, at least two robots, not degenerate.
    let rows = &raw.shape.points;
    if rows.len() < 2 {
        return Err(cx.err(
            "shape.points",
            format!("needs at least 2 robots, got {}", rows.len()),
        ));
    }
    let d = rows[0].len();
    if d != 2 && d != 3 {
        return Err(cx.err(
            "shape.points[0]",
            format!("points must be 2D or 3D, got {d} coordinates"),
        ));
    }
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != d) {
        return Err(cx.err(
            format!("shape.points[{i}]"),
            format!(
                "mixed dimensions: row 0 has {d} coordinates, row {i} has {}",
                r.len()
            ),
        ));
    }
    let dim = if d == 2 { Dim::D2 } else { Dim::D3 };
    let shape = cx.points("shape.points", rows, d)?;
    let formation = Formation::new(dim, &shape).map_err(|e| match e {
        ShapeError::Degenerate => cx.err(
            "shape.points",
            "all points are equal: the shape is degenerate",
        ),
        other => cx.err("shape.points", other.to_string()),
    })?;

    let start = match &raw.start {
        Some(s) => {
            if s.points.len() != shape.len() {
                return Err(cx.err(
                    "start.points",
                    format!(
                        "has {} rows but shape.points has {}",
                        s.points.len(),
                        shape.len()
                    ),
                ));
            }
            cx.points("start.points", &s.points, d)?
        }
        None => shape.clone(),
    };

    // Control.
    let c = &raw.control;
    let law = Law::from_name(&c.law).ok_or_else(|| {
        let names: Vec<&str> = Law::ALL.iter().map(|(_, n)| *n).collect();
        cx.err(
            "control.law",
            format!(
                "unknown law {:?}; expected one of {}",
                c.law,
                names.join(", ")
            ),
        )
    })?;
    if !law.supports(dim) {
        return Err(cx.err(
            "control.law",
            format!("law {:?} is defined in 2D only, but the shape is 3D", c.law),
        ));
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
        let what = if dim == Dim::D2 {
            "collinear"
        } else {
            "coplanar"
        };
        return Err(cx.err(
            "control.alpha_g",
            format!("alpha_g > 0 needs a shape of full rank, but the shape is {what} (C_b C_bᵀ is singular)"),
        ));
    }
    let rate_hz = cx.positive("control.rate_hz", c.rate_hz)?;

    // Targets.
    if raw.target.is_empty() {
        return Err(cx.err("target", "at least one [[target]] is required"));
    }
    let mut targets = Vec::with_capacity(raw.target.len());
    for (k, t) in raw.target.iter().enumerate() {
        let f = |name: &str| format!("target[{k}].{name}");
        let centroid = cx.point(&f("centroid"), &t.centroid, d)?;
        let theta = cx.finite(&f("rotation_deg"), t.rotation_deg)?.to_radians();
        let axis = match (&t.axis, dim) {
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
        let scale = cx.positive(&f("scale"), t.scale)?;
        let hold_s = cx.non_negative(&f("hold_s"), t.hold_s)?;
        targets.push(TargetSpec {
            target: Target::new(centroid, theta, axis, scale),
            hold_s,
        });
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

    Ok(Mission {
        name: raw.name,
        dim,
        shape,
        start,
        targets,
        controller: Controller { law, gains },
        rate_hz,
        tolerance,
        world,
    })
}

fn validate_world(cx: &Ctx<'_>, w: &RawWorld) -> Result<WorldSpec, SpecError> {
    let d = WorldSpec::default();
    let opt_pos = |name: &str, v: Option<f64>| -> Result<Option<f64>, SpecError> {
        v.map(|x| cx.positive(&format!("world.{name}"), x))
            .transpose()
    };
    let nonneg = |name: &str, v: Option<f64>, def: f64| -> Result<f64, SpecError> {
        cx.non_negative(&format!("world.{name}"), v.unwrap_or(def))
    };
    let frac = |name: &str, v: Option<f64>| -> Result<f64, SpecError> {
        cx.fraction(&format!("world.{name}"), v.unwrap_or(0.0))
    };
    let direction_error_deg = nonneg("direction_error_deg", w.direction_error_deg, 0.0)?;
    if direction_error_deg > 180.0 {
        return Err(cx.err(
            "world.direction_error_deg",
            format!("must be ≤ 180, got {direction_error_deg}"),
        ));
    }
    Ok(WorldSpec {
        duration_s: cx.positive("world.duration_s", w.duration_s.unwrap_or(d.duration_s))?,
        seed: w.seed.unwrap_or(0),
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
    })
}

/// Team names become Zenoh key segments: keep them to a safe alphabet.
pub fn validate_team_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 64 {
        return Err(format!("must be 1 to 64 characters, got {}", name.len()));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
    {
        return Err(format!(
            "{name:?} contains {c:?}; use letters, digits, '-' and '_'"
        ));
    }
    Ok(())
}

fn validate_name(cx: &Ctx<'_>, name: &str) -> Result<(), SpecError> {
    validate_team_name(name).map_err(|m| cx.err("name", m))
}

/// Turns a TOML/serde error into one line: the line number, the field, the message.
fn toml_error(file: &str, text: &str, e: &toml::de::Error) -> SpecError {
    let msg = e.message().replace('\n', " ");
    let (field, line) = match e.span() {
        Some(span) => {
            let line_no = text[..span.start.min(text.len())].matches('\n').count() + 1;
            let line_text = text.lines().nth(line_no - 1).unwrap_or("").trim();
            let key = line_text.split('=').next().unwrap_or("").trim().to_string();
            (
                if key.is_empty() { "-".to_string() } else { key },
                format!("line {line_no}: "),
            )
        }
        None => ("-".to_string(), String::new()),
    };
    SpecError {
        file: file.to_string(),
        field,
        msg: format!("{line}{msg}"),
    }
}
