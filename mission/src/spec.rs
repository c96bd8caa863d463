//! The mission file: TOML parsed with serde, then validated once into [`Mission`], a type that
//! cannot be wrong (the control law downstream never fails).
//!
//! Every table rejects unknown keys: a typo in a gain must not silently become the default.

use std::path::Path;

use serde::{Deserialize, Serialize};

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
        Tolerance { shape: 0.01, centroid: 0.01, rotation: 1f64.to_radians(), scale: 0.01 }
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
        self.is_physically_ideal() && self.is_link_ideal()
    }

    /// True when motion and sensing are exact (no gain, limit, noise, dead zone or direction
    /// error; the physics rate may still differ from the control rate).
    pub fn is_physically_ideal(&self) -> bool {
        self.gain_spread == 0.0
            && self.speed_limit.is_none()
            && self.velocity_noise == 0.0
            && self.sensing_noise == 0.0
            && self.dead_zone == 0.0
            && self.direction_error_deg == 0.0
    }

    /// True when no message is delayed or lost.
    pub fn is_link_ideal(&self) -> bool {
        self.delay_ms == 0.0 && self.jitter_ms == 0.0 && self.dropout == 0.0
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
    /// The elastic object the robots carry (`[object]`), if any. 2D missions only.
    pub object: Option<ObjectSpec>,
    /// Faults `mission run` injects (`[[fault]]`), in file order.
    pub faults: Vec<FaultSpec>,
    /// Scheduled retargets (`[[retarget]]`), in time order: at `at_s` the world makes the
    /// target the active one, whatever the sequence of `[[target]]`s had reached — the scripted
    /// form of an operator's `mission target`.
    pub retargets: Vec<Retarget>,
}

/// A `[[retarget]]`: `spec` becomes the active target at `at_s` simulated seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Retarget {
    pub at_s: f64,
    pub spec: TargetSpec,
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

    /// The mission as mission-file text that parses back to the same mission: the validated
    /// mission turned back into the file's raw shape and written by `toml` (floats in their
    /// shortest round-trip form; angles go through degrees, so they come back within an ulp).
    /// Used to hand a programmatically built mission to the runtime.
    pub fn to_toml(&self) -> String {
        // Every value of a validated mission is one a file can hold (finite floats, a seed
        // within TOML's integers), so writing it cannot fail.
        toml::to_string(&self.to_raw()).expect("a validated mission serialises as TOML")
    }

    /// The same mission with another team name, checked as a file's `name` is.
    pub fn with_name(&self, name: &str) -> Result<Mission, SpecError> {
        validate_name(&Ctx { file: &self.label() }, name)?;
        Ok(Mission { name: name.to_string(), ..self.clone() })
    }

    /// The same mission with its `[world]` replaced by `world`, checked as a file's `[world]` is.
    pub fn with_world(&self, world: &WorldSpec) -> Result<Mission, SpecError> {
        let world = validate_world(&Ctx { file: &self.label() }, &raw_world(world))?;
        Ok(Mission { world, ..self.clone() })
    }

    /// The same mission with its `[world]` replaced by the keys of `snippet`, the body of a
    /// `[world]` table (`"duration_s = 3.0\ndelay_ms = 5"`). Keys it does not set take their
    /// defaults; unknown keys are refused. Errors name the field as in a file (`world.delay_ms`)
    /// and the line within the snippet.
    pub fn with_world_toml(&self, snippet: &str) -> Result<Mission, SpecError> {
        let file = self.label();
        let raw: RawWorld = toml::from_str(snippet).map_err(|e| {
            let mut err = toml_error(&file, snippet, &e);
            if err.field != "-" {
                err.field = format!("world.{}", err.field);
            }
            err
        })?;
        let world = validate_world(&Ctx { file: &file }, &raw)?;
        Ok(Mission { world, ..self.clone() })
    }

    /// What errors about this mission call it in place of a file name.
    fn label(&self) -> String {
        format!("mission {:?}", self.name)
    }

    /// The validated mission back in the file's raw shape, every key written out.
    fn to_raw(&self) -> RawMission {
        let row = |p: &Vec3| raw_point(self.dim, p);
        let rows = |ps: &[Vec3]| RawPoints { points: ps.iter().map(row).collect() };
        RawMission {
            name: self.name.clone(),
            shape: rows(&self.shape),
            start: Some(rows(&self.start)),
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
            control: raw_control(self.controller.law, Some(&self.controller.gains), self.rate_hz),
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
        }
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

/// A fault of the `[[fault]]` list (or of `--fault`): `action` at `at_s` seconds after the
/// world starts stepping (simulated seconds in `mission simulate`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultSpec {
    pub at_s: f64,
    pub action: FaultAction,
}

/// A fault that cannot be: an unknown action, a missing or extra robot, a time that is not
/// one, a schedule out of order. The message names the fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct FaultError(pub String);

/// The name of a fault action, as written in mission files, on `--fault` and in events.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    Kill,
    Restart,
    Stop,
    Cont,
    KillWorld,
    ResumeWorld,
}

impl FaultKind {
    pub const ALL: [FaultKind; 6] = [
        FaultKind::Kill,
        FaultKind::Restart,
        FaultKind::Stop,
        FaultKind::Cont,
        FaultKind::KillWorld,
        FaultKind::ResumeWorld,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Kill => "kill",
            FaultKind::Restart => "restart",
            FaultKind::Stop => "stop",
            FaultKind::Cont => "cont",
            FaultKind::KillWorld => "kill-world",
            FaultKind::ResumeWorld => "resume-world",
        }
    }

    pub fn from_name(name: &str) -> Option<FaultKind> {
        FaultKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether the action is about one robot (the world faults are not).
    pub fn needs_robot(self) -> bool {
        !matches!(self, FaultKind::KillWorld | FaultKind::ResumeWorld)
    }
}

/// What a fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultAction {
    /// SIGKILL agent i.
    Kill(u32),
    /// Start agent i again (same id).
    Restart(u32),
    /// SIGSTOP agent i (it hangs).
    Stop(u32),
    /// SIGCONT agent i.
    Cont(u32),
    /// SIGKILL the world (a process fault: `mission run` only).
    KillWorld,
    /// Start the world again with `--resume`.
    ResumeWorld,
}

impl FaultAction {
    /// The action `kind` on `robot`; errors say what is missing or extra.
    pub fn new(kind: FaultKind, robot: Option<u32>) -> Result<FaultAction, FaultError> {
        match (kind.needs_robot(), robot) {
            (true, None) => return Err(FaultError(format!("action {:?} needs a robot", kind.name()))),
            (false, Some(r)) => return Err(FaultError(format!("action {:?} takes no robot, got {r}", kind.name()))),
            _ => {}
        }
        let r = robot.unwrap_or(0);
        Ok(match kind {
            FaultKind::Kill => FaultAction::Kill(r),
            FaultKind::Restart => FaultAction::Restart(r),
            FaultKind::Stop => FaultAction::Stop(r),
            FaultKind::Cont => FaultAction::Cont(r),
            FaultKind::KillWorld => FaultAction::KillWorld,
            FaultKind::ResumeWorld => FaultAction::ResumeWorld,
        })
    }

    pub fn kind(&self) -> FaultKind {
        match self {
            FaultAction::Kill(_) => FaultKind::Kill,
            FaultAction::Restart(_) => FaultKind::Restart,
            FaultAction::Stop(_) => FaultKind::Stop,
            FaultAction::Cont(_) => FaultKind::Cont,
            FaultAction::KillWorld => FaultKind::KillWorld,
            FaultAction::ResumeWorld => FaultKind::ResumeWorld,
        }
    }

    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    pub fn robot(&self) -> Option<u32> {
        match *self {
            FaultAction::Kill(i) | FaultAction::Restart(i) | FaultAction::Stop(i) | FaultAction::Cont(i) => Some(i),
            _ => None,
        }
    }
}

impl FaultSpec {
    /// Parses the `--fault` form: `kill:2@5s`, `restart:2@12s`, `stop:4@3s`, `cont:4@7s`,
    /// `kill-world@9s`, `resume-world@11s` (the `s` is optional).
    pub fn parse(spec: &str) -> Result<FaultSpec, FaultError> {
        let (what, at) = spec
            .split_once('@')
            .ok_or_else(|| FaultError(format!("fault {spec:?}: expected ACTION[:ROBOT]@SECONDS")))?;
        let at_s: f64 = at
            .trim_end_matches('s')
            .parse()
            .ok()
            .filter(|x: &f64| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| FaultError(format!("fault {spec:?}: {at:?} is not a time in seconds ≥ 0")))?;
        let (name, robot) = match what.split_once(':') {
            Some((n, r)) => {
                (n, Some(r.parse::<u32>().map_err(|_| FaultError(format!("fault {spec:?}: {r:?} is not a robot id")))?))
            }
            None => (what, None),
        };
        let kind =
            FaultKind::from_name(name).ok_or_else(|| FaultError(format!("fault {spec:?}: {}", unknown_fault(name))))?;
        let action = FaultAction::new(kind, robot).map_err(|e| FaultError(format!("fault {spec:?}: {e}")))?;
        Ok(FaultSpec { at_s, action })
    }

    /// Checks robot ids against a team of `n` and that a schedule (sorted by time) makes sense
    /// in order: the world is killed only while up, resumed only while down.
    /// Checks a schedule (sorted by time) against a mission of `n` robots that lasts
    /// `duration_s`: robots in range, the world killed before it is resumed, and no fault after
    /// the end (it could never fire, and a fault must be applied or refused, never dropped).
    pub fn validate_schedule(faults: &[FaultSpec], n: usize, duration_s: f64) -> Result<(), FaultError> {
        let mut world_dead = false;
        for f in faults {
            if f.at_s > duration_s {
                return Err(FaultError(format!(
                    "fault {}@{}s is after the end of the mission (duration_s = {duration_s}): it could never fire",
                    f.action.name(),
                    f.at_s
                )));
            }
            if let Some(i) = f.action.robot() {
                if i as usize >= n {
                    return Err(FaultError(format!(
                        "fault {}:{i}@{}s: robot {i} is outside the mission's 0..{}",
                        f.action.name(),
                        f.at_s,
                        n - 1
                    )));
                }
            }
            match f.action {
                FaultAction::KillWorld if world_dead => {
                    return Err(FaultError(format!("kill-world@{}s: the world is already down", f.at_s)))
                }
                FaultAction::ResumeWorld if !world_dead => {
                    return Err(FaultError(format!("resume-world@{}s: the world is not down", f.at_s)))
                }
                FaultAction::KillWorld => world_dead = true,
                FaultAction::ResumeWorld => world_dead = false,
                _ => {}
            }
        }
        Ok(())
    }
}

fn unknown_fault(name: &str) -> String {
    let names: Vec<&str> = FaultKind::ALL.iter().map(|k| k.name()).collect();
    format!("unknown action {name:?}; expected one of {}", names.join(", "))
}

// ---------------------------------------------------------------------------------------------
// Raw serde shapes of the file. Only these derive serde's traits: files parse into them,
// `MissionBuilder` assembles them, and `Mission::to_toml` writes them back (toml leaves a `None`
// field out of the table it writes, so an absent key stays absent).

#[derive(Deserialize, Serialize)]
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
    object: Option<RawObject>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    fault: Vec<RawFault>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    retarget: Vec<RawRetarget>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawRetarget {
    at_s: f64,
    centroid: Vec<f64>,
    #[serde(default)]
    rotation_deg: f64,
    axis: Option<Vec<f64>>,
    #[serde(default = "one")]
    scale: f64,
    #[serde(default)]
    hold_s: f64,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawFault {
    at_s: f64,
    action: String,
    robot: Option<u32>,
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawPoints {
    points: Vec<Vec<f64>>,
}

#[derive(Deserialize, Serialize)]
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

#[derive(Deserialize, Serialize)]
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

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawTolerance {
    shape: Option<f64>,
    centroid: Option<f64>,
    rotation_deg: Option<f64>,
    scale: Option<f64>,
}

#[derive(Deserialize, Serialize)]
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

/// A point as a file row: two coordinates in 2D, three in 3D.
fn raw_point(dim: Dim, p: &Vec3) -> Vec<f64> {
    match dim {
        Dim::D2 => vec![p.x, p.y],
        Dim::D3 => vec![p.x, p.y, p.z],
    }
}

/// `[control]`; `None` gains leave every gain key out (their defaults).
fn raw_control(law: Law, gains: Option<&Gains>, rate_hz: f64) -> RawControl {
    RawControl {
        law: law.name().to_string(),
        alpha_h: gains.map(|g| g.alpha_h),
        alpha_g: gains.map(|g| g.alpha_g),
        alpha_0: gains.map(|g| g.alpha_0),
        alpha_theta: gains.map(|g| g.alpha_theta),
        alpha_s: gains.map(|g| g.alpha_s),
        alpha_hd: gains.map(|g| g.alpha_hd),
        rate_hz,
    }
}

fn raw_tolerance(t: &Tolerance) -> RawTolerance {
    RawTolerance {
        shape: Some(t.shape),
        centroid: Some(t.centroid),
        rotation_deg: Some(t.rotation.to_degrees()),
        scale: Some(t.scale),
    }
}

fn raw_world(w: &WorldSpec) -> RawWorld {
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
    }
}

fn raw_fault(f: &FaultSpec) -> RawFault {
    RawFault { at_s: f.at_s, action: f.action.name().to_string(), robot: f.action.robot() }
}

// ---------------------------------------------------------------------------------------------
// Missions built by programs (the experiments, `mission bench`, tests).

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
    tolerance: Option<Tolerance>,
    world: WorldSpec,
    object: Option<ObjectSpec>,
    faults: Vec<FaultSpec>,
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
            tolerance: None,
            world: WorldSpec::default(),
            object: None,
            faults: Vec::new(),
        }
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
            shape: RawPoints { points: self.shape.iter().map(row).collect() },
            start: self.start.as_ref().map(|ps| RawPoints { points: ps.iter().map(row).collect() }),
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
            control: raw_control(self.law, self.gains.as_ref(), self.rate_hz.unwrap_or_else(default_rate)),
            tolerance: self.tolerance.as_ref().map(raw_tolerance),
            world: Some(raw_world(&self.world)),
            object: self.object.as_ref().map(raw_object),
            fault: self.faults.iter().map(raw_fault).collect(),
            retarget: Vec::new(),
            name: self.name,
        };
        validate(&file, raw)
    }
}

// ---------------------------------------------------------------------------------------------
// Validation.

struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn err(&self, field: impl Into<String>, msg: impl Into<String>) -> SpecError {
        SpecError { file: self.file.to_string(), field: field.into(), msg: msg.into() }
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
            return Err(self.err(field, format!("must have {dim} coordinates, got {}", p.len())));
        }
        for x in p {
            self.finite(field, *x)?;
        }
        Ok(Vec3::new(p[0], p[1], if dim == 3 { p[2] } else { 0.0 }))
    }

    fn points(&self, field: &str, rows: &[Vec<f64>], dim: usize) -> Result<Vec<Vec3>, SpecError> {
        rows.iter().enumerate().map(|(i, r)| self.point(&format!("{field}[{i}]"), r, dim)).collect()
    }
}

fn validate(file: &str, raw: RawMission) -> Result<Mission, SpecError> {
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

    let m = Mission {
        name: raw.name,
        dim,
        shape,
        start,
        targets,
        controller: Controller { law, gains },
        rate_hz,
        tolerance,
        world,
        object,
        faults,
        retargets,
    };
    check_upper_bounds(&cx, &m)?;
    Ok(m)
}

/// Upper bounds on a mission's numbers. Beyond them a file describes no robot team but an
/// overflow: a period of zero, a substep count that saturates, a delay past what a clock can
/// hold, a mission too large for one message (`wire::MAX_MESSAGE_BYTES`).
pub mod limits {
    /// Robots in one mission (its text must fit in one 1 MiB message to the agents).
    pub const MAX_ROBOTS: usize = 10_000;
    /// Control rate (Hz).
    pub const MAX_RATE_HZ: f64 = 10_000.0;
    /// The world's physics rate (Hz).
    pub const MAX_PHYSICS_HZ: f64 = 100_000.0;
    /// A run's duration, a target's hold and a fault's time (s).
    pub const MAX_DURATION_S: f64 = 1.0e6;
    /// Control steps of one run (duration · rate).
    pub const MAX_STEPS: f64 = 1.0e9;
    /// Emulated delay, jitter and the watchdog's timeout (ms).
    pub const MAX_DELAY_MS: f64 = 60_000.0;
    /// Any gain α.
    pub const MAX_GAIN: f64 = 1.0e6;
    /// A target's scale and the tolerances.
    pub const MAX_SCALE: f64 = 1.0e6;
    /// Coordinates (m): the wire's plausibility bound, so that every position a mission can
    /// start from is one the agents accept.
    pub const MAX_COORD_M: f64 = crate::wire::MAX_PLAUSIBLE_COORD;
    /// Speeds (m/s): the speed limit, the velocity noise, the dead zone.
    pub const MAX_SPEED: f64 = crate::wire::MAX_PLAUSIBLE_SPEED;
    /// Particles of an elastic object.
    pub const MAX_PARTICLES: usize = 100_000;

    /// A command-line duration in seconds: a finite number in [0, 10⁶] (an hour-glass beyond that
    /// is a typo, and a negative or infinite one would panic a clock).
    pub fn seconds_arg(s: &str) -> Result<f64, String> {
        let x: f64 = s.parse().map_err(|_| format!("{s:?} is not a number of seconds"))?;
        if x.is_finite() && (0.0..=1.0e6).contains(&x) {
            Ok(x)
        } else {
            Err(format!("{s}: must be a number of seconds in [0, 1000000]"))
        }
    }

    /// A command-line duration in milliseconds: a finite number in (0, 3.6 · 10⁶] (an hour).
    pub fn millis_arg(s: &str) -> Result<f64, String> {
        let x: f64 = s.parse().map_err(|_| format!("{s:?} is not a number of milliseconds"))?;
        if x.is_finite() && x > 0.0 && x <= 3.6e6 {
            Ok(x)
        } else {
            Err(format!("{s}: must be a number of milliseconds in (0, 3600000]"))
        }
    }
}

/// One target (`field` is `target[k]`, `retarget[k]` or the command line's name): the centroid
/// in the mission's dimension, an angle, a 3D mission's non-zero axis, a positive scale, a
/// non-negative hold, each within [`limits`].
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
    let f = |name: &str| format!("{field}.{name}");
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
    /// A target from the command line (`mission target`), checked as a file's `[[target]]` is;
    /// errors name the option (`--centroid`, `--scale`, …) and `what` (the team) in place of a
    /// file.
    pub fn from_args(
        what: &str,
        dim: Dim,
        centroid: &[f64],
        rotation_deg: f64,
        axis: Option<&[f64]>,
        scale: f64,
        hold_s: f64,
    ) -> Result<TargetSpec, SpecError> {
        let cx = Ctx { file: what };
        validate_target(&cx, "-", dim, centroid, rotation_deg, axis, scale, hold_s).map_err(|mut e| {
            e.field = format!("--{}", e.field.trim_start_matches("-.").replace('_', "-"));
            e
        })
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

fn validate_world(cx: &Ctx<'_>, w: &RawWorld) -> Result<WorldSpec, SpecError> {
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
    })
}

// ---------------------------------------------------------------------------------------------
// The elastic object (`[object]`): validated here, simulated by `sim-world`'s Meshless Shape
// Matching model. It lives in the mission so that the centralized simulator and the networked
// world build the same object from the same file.

/// Which elastic object the team carries; the kind only chooses defaults (Sec. VI-B, VI-C).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectKind {
    /// A soft sheet: 9 × 9 particles, small overlapping clusters (Sec. VI-B).
    Sheet,
    /// A long strip: 29 × 3 particles, overlapping clusters so that it can bend (Sec. VI-C).
    Bar,
}

impl ObjectKind {
    /// The file's spelling (`object.kind`).
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Sheet => "sheet",
            ObjectKind::Bar => "bar",
        }
    }
}

/// A validated `[object]`: a rest grid of particles, the shape-matching parameters of Müller et
/// al. [6], and which particle each robot holds.
///
/// File keys (all but `kind` optional):
/// - `kind`: `"sheet"` or `"bar"`;
/// - `center = [x, y]` (m): centre of the rest grid; default the centre of the start positions'
///   bounding box;
/// - `size = [w, h]` (m): side lengths of the rest grid; default that bounding box, each side
///   at least a tenth of the longer one (so robots in a row still hold a strip);
/// - `rotation_deg` (°): rotation of the rest grid about its centre; default 0;
/// - `particles = [nx, ny]`: grid resolution, each ≥ 2; default 9 × 9 (sheet), 29 × 3 (bar);
/// - `mass` (kg): total mass, shared equally; default 1 (shape matching depends only on the
///   ratios of the masses, so this is bookkeeping);
/// - `stiffness`: α ∈ (0, 1], the fraction of the way to its goal a particle is pulled per
///   step; default 0.2 (sheet), 0.3 (bar);
/// - `beta`: β ∈ [0, 0.5], blend of the linear (affine) match into the rigid one; default 0.5
///   (sheet), 0.2 (bar);
/// - `damping` (1/s): ≥ 0, and ≥ 0.5 when β > 0, velocity decay rate; default 5;
/// - `cluster_radius` (m): particles within this distance of a particle (at rest) form its
///   cluster; 0 means one cluster of all particles; default 1.5 grid steps (sheet: soft, it
///   stretches where it is pulled), 2.5 (bar: stiffer, it bends as a whole);
///   must be 0 or at least the larger grid step (so every cluster is two-dimensional);
/// - `grasp = [p_0, …]`: the particle robot i holds; default the particle nearest its start.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectSpec {
    pub kind: ObjectKind,
    /// Centre of the rest grid (z = 0).
    pub center: Vec3,
    /// Side lengths (w, h) of the rest grid in m.
    pub size: [f64; 2],
    /// Rotation of the rest grid in rad.
    pub rotation: f64,
    /// Grid resolution (nx, ny).
    pub particles: [usize; 2],
    /// Total mass in kg.
    pub mass: f64,
    /// α ∈ (0, 1].
    pub stiffness: f64,
    /// β ∈ [0, 0.5].
    pub beta: f64,
    /// Velocity decay rate in 1/s.
    pub damping: f64,
    /// Cluster radius in m; 0 for a single cluster.
    pub cluster_radius: f64,
    /// `grasp[i]`: the particle robot i holds (distinct).
    pub grasp: Vec<usize>,
}

impl ObjectSpec {
    /// The rest position of every particle, row by row: particle `iy · nx + ix` sits at
    /// `center + R (−w/2 + ix w/(nx−1), −h/2 + iy h/(ny−1))`.
    pub fn rest_positions(&self) -> Vec<Vec3> {
        rest_grid(self.center, self.size, self.rotation, self.particles)
    }

    /// The larger of the two grid steps, in m.
    pub fn grid_step(&self) -> f64 {
        grid_step(self.size, self.particles)
    }
}

fn rest_grid(center: Vec3, size: [f64; 2], rotation: f64, n: [usize; 2]) -> Vec<Vec3> {
    let (s, c) = rotation.sin_cos();
    let mut out = Vec::with_capacity(n[0] * n[1]);
    for iy in 0..n[1] {
        for ix in 0..n[0] {
            let x = -size[0] / 2.0 + size[0] * ix as f64 / (n[0] - 1) as f64;
            let y = -size[1] / 2.0 + size[1] * iy as f64 / (n[1] - 1) as f64;
            out.push(center + Vec3::new(c * x - s * y, s * x + c * y, 0.0));
        }
    }
    out
}

fn grid_step(size: [f64; 2], n: [usize; 2]) -> f64 {
    (size[0] / (n[0] - 1) as f64).max(size[1] / (n[1] - 1) as f64)
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct RawObject {
    kind: String,
    center: Option<Vec<f64>>,
    size: Option<Vec<f64>>,
    rotation_deg: Option<f64>,
    particles: Option<Vec<usize>>,
    mass: Option<f64>,
    stiffness: Option<f64>,
    beta: Option<f64>,
    damping: Option<f64>,
    cluster_radius: Option<f64>,
    grasp: Option<Vec<usize>>,
}

fn raw_object(o: &ObjectSpec) -> RawObject {
    RawObject {
        kind: o.kind.name().to_string(),
        center: Some(vec![o.center.x, o.center.y]),
        size: Some(o.size.to_vec()),
        rotation_deg: Some(o.rotation.to_degrees()),
        particles: Some(o.particles.to_vec()),
        mass: Some(o.mass),
        stiffness: Some(o.stiffness),
        beta: Some(o.beta),
        damping: Some(o.damping),
        cluster_radius: Some(o.cluster_radius),
        grasp: Some(o.grasp.clone()),
    }
}

/// The most particles an object may have: shape matching is O(particles · cluster size) per
/// step, and 10 000 keeps a 100 Hz world comfortably real-time even with clusters.
const MAX_PARTICLES: usize = 10_000;

fn validate_object(cx: &Ctx<'_>, o: &RawObject, dim: Dim, start: &[Vec3]) -> Result<ObjectSpec, SpecError> {
    if dim != Dim::D2 {
        return Err(cx.err("object", "an elastic object needs a 2D mission"));
    }
    let kind = match o.kind.as_str() {
        "sheet" => ObjectKind::Sheet,
        "bar" => ObjectKind::Bar,
        other => return Err(cx.err("object.kind", format!("unknown object {other:?}; expected \"sheet\" or \"bar\""))),
    };
    let (lo, hi) = start
        .iter()
        .fold((Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY)), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    let center = match &o.center {
        Some(c) => cx.point("object.center", c, 2)?,
        None => (lo + hi) / 2.0,
    };
    let size = match &o.size {
        Some(s) => {
            let p = cx.point("object.size", s, 2)?;
            [cx.positive("object.size", p.x)?, cx.positive("object.size", p.y)?]
        }
        None => {
            let (w, h) = (hi.x - lo.x, hi.y - lo.y);
            let long = w.max(h);
            [w.max(long / 10.0), h.max(long / 10.0)]
        }
    };
    let rotation = cx.finite("object.rotation_deg", o.rotation_deg.unwrap_or(0.0))?.to_radians();
    let particles = match &o.particles {
        Some(p) if p.len() == 2 && p[0] >= 2 && p[1] >= 2 => [p[0], p[1]],
        Some(p) => return Err(cx.err("object.particles", format!("must be [nx, ny] with nx, ny ≥ 2, got {p:?}"))),
        None => match kind {
            ObjectKind::Sheet => [9, 9],
            ObjectKind::Bar => [29, 3],
        },
    };
    let count = particles[0].saturating_mul(particles[1]);
    if count > MAX_PARTICLES {
        return Err(cx.err("object.particles", format!("{count} particles is more than the maximum {MAX_PARTICLES}")));
    }
    let mass = cx.positive("object.mass", o.mass.unwrap_or(1.0))?;
    let stiffness = cx.positive(
        "object.stiffness",
        o.stiffness.unwrap_or(match kind {
            ObjectKind::Sheet => 0.2,
            ObjectKind::Bar => 0.3,
        }),
    )?;
    if stiffness > 1.0 {
        return Err(cx.err("object.stiffness", format!("must be in (0, 1], got {stiffness}")));
    }
    let beta = cx.non_negative(
        "object.beta",
        o.beta.unwrap_or(match kind {
            ObjectKind::Sheet => 0.5,
            ObjectKind::Bar => 0.2,
        }),
    )?;
    // The range where shape matching is stable (sim-world's tests/object.rs sweeps it): past
    // β = 0.5, or with β > 0 and no damping, the volume-preserving affine modes have almost no
    // restoring force and their energy grows without bound.
    if beta > 0.5 {
        return Err(cx.err("object.beta", format!("must be in [0, 0.5], got {beta}")));
    }
    let damping = cx.non_negative("object.damping", o.damping.unwrap_or(5.0))?;
    if beta > 0.0 && damping < 0.5 {
        return Err(cx.err("object.damping", format!("must be ≥ 0.5 (1/s) when beta > 0, got {damping}")));
    }
    let step = grid_step(size, particles);
    let cluster_radius = cx.non_negative(
        "object.cluster_radius",
        o.cluster_radius.unwrap_or(match kind {
            ObjectKind::Sheet => 1.5 * step,
            ObjectKind::Bar => 2.5 * step,
        }),
    )?;
    // A cluster must hold particles in two directions or its linear match is singular; a
    // radius of one (larger) grid step gives every particle at least its two grid neighbours.
    if cluster_radius > 0.0 && cluster_radius < step * (1.0 - 1e-9) {
        return Err(cx.err(
            "object.cluster_radius",
            format!("must be 0 or at least the grid step {step} m, got {cluster_radius}"),
        ));
    }
    let rest = rest_grid(center, size, rotation, particles);
    let grasp = match &o.grasp {
        Some(g) => {
            if g.len() != start.len() {
                return Err(
                    cx.err("object.grasp", format!("has {} entries but there are {} robots", g.len(), start.len()))
                );
            }
            if let Some(p) = g.iter().find(|&&p| p >= rest.len()) {
                return Err(
                    cx.err("object.grasp", format!("particle {p} does not exist (the object has {})", rest.len()))
                );
            }
            g.clone()
        }
        None => start
            .iter()
            .map(|q| {
                (0..rest.len()).min_by(|&a, &b| (rest[a] - q).norm().total_cmp(&(rest[b] - q).norm())).unwrap_or(0)
            })
            .collect(),
    };
    for (i, p) in grasp.iter().enumerate() {
        if let Some(j) = grasp[..i].iter().position(|x| x == p) {
            return Err(cx.err("object.grasp", format!("robots {j} and {i} both hold particle {p}; give each its own")));
        }
    }
    Ok(ObjectSpec { kind, center, size, rotation, particles, mass, stiffness, beta, damping, cluster_radius, grasp })
}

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

fn validate_name(cx: &Ctx<'_>, name: &str) -> Result<(), SpecError> {
    validate_team_name(name).map_err(|m| cx.err("name", m))
}

/// Turns a TOML/serde error into one line: the line number, the field, the message.
///
/// The field is the dotted path validation uses (`control.alpha_h`, `target[1].scale`), so a
/// typo and an out-of-range value in the same key are reported under the same name.
fn toml_error(file: &str, text: &str, e: &toml::de::Error) -> SpecError {
    let msg = e.message().replace('\n', " ");
    let (field, line) = match e.span() {
        Some(span) => {
            let start = span.start.min(text.len());
            let line_no = text[..start].matches('\n').count() + 1;
            let spanned = text.get(start..span.end.min(text.len())).unwrap_or("");
            (toml_error_field(text, start, spanned, &msg), format!("line {line_no}: "))
        }
        None => ("-".to_string(), String::new()),
    };
    SpecError { file: file.to_string(), field, msg: format!("{line}{msg}") }
}

/// The dotted path of what a TOML error at byte `start` is about: the table in force there
/// (`target[k]` for the k-th `[[target]]`) joined with the key of the `key = value` line the
/// error sits in (or whose multi-line value it sits in), or with the key a "missing field"
/// message names. `spanned` is the text serde points at: for a missing field, the header or
/// inline table that lacks it, or nothing (the top level).
fn toml_error_field(text: &str, start: usize, spanned: &str, msg: &str) -> String {
    let mut table = String::new();
    let mut array_counts: Vec<(String, usize)> = Vec::new();
    let mut key: Option<String> = None;
    let mut on_header = false;
    // Bracket depth outside strings and comments: a line that starts inside a multi-line array
    // is a continuation of the last key's value, not a header.
    let mut depth = 0usize;
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let t = line.trim();
        if depth == 0 {
            on_header = false;
            if let Some(rest) = t.strip_prefix("[[") {
                let name = rest.split("]]").next().unwrap_or("").trim().to_string();
                let k = match array_counts.iter_mut().find(|(n, _)| *n == name) {
                    Some((_, c)) => {
                        *c += 1;
                        *c - 1
                    }
                    None => {
                        array_counts.push((name.clone(), 1));
                        0
                    }
                };
                table = format!("{name}[{k}]");
                (key, on_header) = (None, true);
            } else if let Some(rest) = t.strip_prefix('[') {
                table = rest.split(']').next().unwrap_or("").trim().to_string();
                (key, on_header) = (None, true);
            } else if let Some((k, _)) = t.split_once('=').filter(|_| !t.starts_with('#')) {
                key = Some(k.trim().to_string());
            }
        }
        if offset + line.len() > start {
            break;
        }
        offset += line.len();
        depth = bracket_depth_after(line, depth);
    }
    let join = |a: &str, b: &str| {
        if a.is_empty() {
            b.to_string()
        } else {
            format!("{a}.{b}")
        }
    };
    let missing = msg.strip_prefix("missing field `").and_then(|m| m.split('`').next());
    match (missing, key) {
        (Some(name), _) if spanned.starts_with('[') => join(&table, name),
        (Some(name), Some(k)) if spanned.starts_with('{') => join(&join(&table, &k), name),
        (Some(name), _) => name.to_string(),
        (None, _) if on_header => table,
        (None, Some(k)) => join(&table, &k),
        (None, None) => "-".to_string(),
    }
}

/// The bracket depth after `line`, given the depth before it; brackets inside strings and
/// comments do not count.
fn bracket_depth_after(line: &str, mut depth: usize) -> usize {
    let mut quote: Option<char> = None;
    let mut escaped = false;
    for c in line.chars() {
        match quote {
            Some('"') if escaped => escaped = false,
            Some('"') if c == '\\' => escaped = true,
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                '"' | '\'' => quote = Some(c),
                '#' => break,
                '[' => depth += 1,
                ']' => depth = depth.saturating_sub(1),
                _ => {}
            },
        }
    }
    depth
}

#[cfg(test)]
mod to_toml_tests {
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

#[cfg(test)]
mod fault_tests {
    use super::*;

    #[test]
    fn parses_the_documented_forms_and_rejects_the_rest() {
        assert_eq!(FaultSpec::parse("kill:2@5s").unwrap(), FaultSpec { at_s: 5.0, action: FaultAction::Kill(2) });
        assert_eq!(
            FaultSpec::parse("resume-world@11").unwrap(),
            FaultSpec { at_s: 11.0, action: FaultAction::ResumeWorld }
        );
        assert_eq!(FaultSpec::parse("cont:4@7.5s").unwrap().action, FaultAction::Cont(4));
        for bad in ["kill@5s", "kill:x@5s", "boom:1@2s", "kill:1", "kill:1@-3s", "kill-world:2@1s"] {
            assert!(FaultSpec::parse(bad).is_err(), "{bad} should be rejected");
        }
        let p = |s| FaultSpec::parse(s).unwrap();
        assert!(FaultSpec::validate_schedule(&[p("kill-world@1"), p("kill-world@2")], 3, 10.0).is_err());
        assert!(FaultSpec::validate_schedule(&[p("kill:5@1")], 3, 10.0).is_err());
        assert!(FaultSpec::validate_schedule(&[p("resume-world@1")], 3, 10.0).is_err());
        assert!(FaultSpec::validate_schedule(&[p("kill-world@1"), p("resume-world@2"), p("kill:2@3")], 3, 10.0).is_ok());
        let late = FaultSpec::validate_schedule(&[p("kill:2@12")], 3, 10.0).unwrap_err();
        assert!(late.to_string().contains("after the end of the mission"), "{late}");
        for k in FaultKind::ALL {
            assert_eq!(FaultKind::from_name(k.name()), Some(k));
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
        }
    }
}

#[cfg(test)]
mod builder_tests {
    use super::*;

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
