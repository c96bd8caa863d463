//! Upper bounds on a mission's numbers. Beyond them a file describes no robot team but an
//! overflow: a period of zero, a substep count that saturates, a delay past what a clock can
//! hold, a mission too large for one message (`wire::MAX_MESSAGE_BYTES`).
//!
//! The wire's plausibility bounds are two of these numbers ([`MAX_COORD_M`], [`MAX_SPEED`]):
//! they are defined here, the lowest module that needs them, and `wire` names them.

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
/// Coordinates (m). Positions farther than this from the origin are implausible, and the wire
/// drops them (`wire::MAX_PLAUSIBLE_COORD` is this bound), so every position a mission can
/// start from is one the agents accept.
pub const MAX_COORD_M: f64 = 1.0e6;
/// Speeds (m/s): the speed limit, the velocity noise, the dead zone. Commands faster than this
/// are implausible, and the wire drops them (`wire::MAX_PLAUSIBLE_SPEED` is this bound): no
/// robot of this project's scale moves at a kilometre per second, while the fastest legitimate
/// command (α_G = 10 on a 10 m deformation) is ~100 m/s.
pub const MAX_SPEED: f64 = 1.0e3;
/// Particles of an elastic object.
pub const MAX_PARTICLES: usize = 100_000;
