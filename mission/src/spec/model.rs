//! The validated mission: [`Mission`] and the types it is made of (its targets, tolerances,
//! world and retargets), with what follows from them alone. The checks that make them right
//! are `validate`'s.

use super::fault::FaultSpec;
use super::object::ObjectSpec;
use crate::law::{Controller, Dim, Formation, Law, Target, Vec3};
use crate::ros2::Ros2Robots;
use crate::safety::Safety;
use crate::unicycle::Unicycle;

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
    /// `kinematics = "unicycle"` (2D): differential-drive robots whose look-ahead points the
    /// law drives ([`crate::unicycle`]); `None`: holonomic, q̇_i = u_i (the default).
    pub unicycle: Option<Unicycle>,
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
            unicycle: None,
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

/// `[control] predict`: what the agents predict to ride out the loop's delay (issue 23,
/// beyond the paper; `agent::predict` says how).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Predict {
    /// The paper's law on the positions as they arrive (the default).
    #[default]
    None,
    /// Every peer extrapolated, from its pose's tick and command, to when our command acts.
    Peers,
    /// The peers, and our own position too from the commands still on their way (a Smith
    /// predictor).
    Full,
}

impl Predict {
    pub const ALL: [(Predict, &'static str); 3] =
        [(Predict::None, "none"), (Predict::Peers, "peers"), (Predict::Full, "full")];

    pub fn name(self) -> &'static str {
        Predict::ALL.iter().find(|(p, _)| *p == self).map(|(_, n)| *n).unwrap_or("none")
    }

    pub fn from_name(name: &str) -> Option<Predict> {
        Predict::ALL.iter().find(|(_, n)| *n == name).map(|(p, _)| *p)
    }
}

/// The agents' prediction: its kind and how far ahead it may reach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    pub mode: Predict,
    /// No position is predicted further ahead than this (s; `control.predict_horizon_s`,
    /// default [`Prediction::DEFAULT_HORIZON_S`]); past it, it is used as it arrived.
    pub horizon_s: f64,
}

impl Prediction {
    /// 1 s: the loop of a 200 ms one-way radio with jitter is ~½ s, and a peer's pose is older
    /// by its own broadcast's delay.
    pub const DEFAULT_HORIZON_S: f64 = 1.0;
}

impl Default for Prediction {
    fn default() -> Self {
        Prediction { mode: Predict::None, horizon_s: Prediction::DEFAULT_HORIZON_S }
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
    /// Q(0) for simulated worlds (with unicycles, the look-ahead points).
    pub start: Vec<Vec3>,
    /// The unicycles' initial headings θ_i(0), radians (`[start] headings_deg`); empty for
    /// holonomic robots, zeros when not given.
    pub start_headings: Vec<f64>,
    pub targets: Vec<TargetSpec>,
    pub controller: Controller,
    /// What the agents predict (`[control] predict`); none by default.
    pub prediction: Prediction,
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
    /// `[robots] kind = "ros2"`: the agents drive ROS 2 robots over rmw_zenoh (the simulated
    /// fleet of `sim-world`, or real ones); `None`: `sim-world`'s robots over the team's keys.
    pub robots: Option<Ros2Robots>,
    /// `[safety]` with a `radius_m`: the robots' bodies, measured by the world, and (unless
    /// `enabled = false`) the agents' safety filter. `None`: point robots, as in the paper.
    pub safety: Option<Safety>,
    /// `[safety] enabled = false` with no radius: a person who wants no safety said so (ROS 2
    /// robots need one or the other); recorded, nothing measured.
    pub safety_off: bool,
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

    /// Why this mission cannot run so (`lockstep`, `real_robots`: the runner's options), in
    /// words naming the field: the one refusal `mission run` and `sim-world` both give.
    pub fn runner_refusal(&self, lockstep: bool, real_robots: bool) -> Option<String> {
        if real_robots && self.robots.is_none() {
            return Some(
                "robots.kind: --real-robots needs [robots] kind = \"ros2\": there are no real robots to record".into(),
            );
        }
        if self.robots.is_some() && lockstep {
            return Some(
                "robots.kind: a ROS 2 fleet runs on its robots' clock and cannot be run in lockstep (drop --lockstep; \
                 `mission simulate` runs its ROS 2 path in memory, reproducibly)"
                    .into(),
            );
        }
        None
    }

    /// The safety filter's settings when the agents filter their commands.
    pub fn filter(&self) -> Option<&Safety> {
        self.safety.as_ref().filter(|s| s.enabled)
    }

    /// The distance the filter keeps between controlled points (`Safety::separation`: with
    /// unicycles, twice the look-ahead more), if the robots have bodies.
    pub fn separation(&self) -> Option<f64> {
        self.safety.map(|s| s.separation(self.world.unicycle.map(|u| u.lookahead_m)))
    }

    /// How long a peer stays a member without a new position (s): 10 control periods, at
    /// least 250 ms. Every agent drops a peer so (`--stale-ms` overrides it for one process),
    /// and a lockstep world drops a hung robot from the team it sends after as much simulated
    /// time (issue 32).
    pub fn stale_after_s(&self) -> f64 {
        (10.0 * self.dt()).max(0.25)
    }

    /// How long one command can act on a robot (s): the world's watchdog stops a robot whose
    /// commands stopped (`watchdog_ms`; default 5 control periods, at least 100 ms). A ROS 2
    /// fleet that keeps its last command has no watchdog: `None`.
    pub fn watchdog_s(&self) -> Option<f64> {
        if self.robots.as_ref().is_some_and(|r| r.keep_last_command) {
            return None;
        }
        Some(match self.world.watchdog_ms {
            Some(ms) => ms / 1000.0,
            None => (5.0 * self.dt()).max(0.1),
        })
    }

    /// The fastest a robot's controlled point can move (m/s), if the world bounds it: the speed
    /// limit of holonomic robots, √(v² + (l·ω)²) at a unicycle's limits.
    pub fn max_speed(&self) -> Option<f64> {
        match self.world.unicycle {
            Some(u) => match (u.max_linear_mps, u.max_angular_rps) {
                (Some(v), Some(w)) => Some(v.hypot(u.lookahead_m * w)),
                _ => None,
            },
            None => self.world.speed_limit,
        }
    }

    /// The fastest point velocity a robot executes as commanded, unsaturated (m/s), if the world
    /// bounds it: the holonomic speed limit; a unicycle's min(v_max, l·ω_max), below which
    /// neither of its limits scales the command whatever its heading.
    pub fn max_command(&self) -> Option<f64> {
        match self.world.unicycle {
            Some(u) => match (u.max_linear_mps, u.max_angular_rps) {
                (Some(v), Some(w)) => Some(v.min(u.lookahead_m * w)),
                (Some(v), None) => Some(v),
                (None, Some(w)) => Some(u.lookahead_m * w),
                (None, None) => None,
            },
            None => self.world.speed_limit,
        }
    }

    /// The formation of the full team (validation guaranteed it exists).
    pub fn formation(&self) -> Formation {
        Formation::new(self.dim, &self.shape).expect("validated shape")
    }
}
