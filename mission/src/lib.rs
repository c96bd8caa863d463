//! `mission`: what the team must do, and the pure pieces every process shares.
//!
//! - [`spec`]: the mission file (TOML) and its validation into [`spec::Mission`];
//! - [`law`]: the paper's control laws, pure functions of a position snapshot;
//! - [`wire`]: the messages robots and the world exchange (versioned, validated on decode);
//! - [`keys`]: the team's key expressions and their parsing;
//! - [`event`]: the typed events of a run (`events.jsonl`);
//! - [`node`]: what the sans-I/O nodes are fed and hand back;
//! - [`link`]: the emulated network (delay, jitter, loss) and [`rng`]: the seeded generator;
//! - [`exit`]: the exit statuses every binary uses;
//! - [`ros2`]: ROS 2 robots over rmw_zenoh (keys, CDR, attachment, graph tokens);
//! - [`safety`]: the robots' bodies and the distributed safety filter (issue 31);
//! - [`switch`]: live retargeting of ROS 2 robots' agents, at one tick of the Unix clock's grid (issue 34).
//!
//! This crate knows nothing of Zenoh, tokio, the command line or the wall clock; the one file
//! it reads is a mission file ([`Mission::load`]).
//!
//! Its modules import only modules before them in this order (no cycle): `law`, `rng`, `keys`, `unicycle`, `ros2`, `safety`;
//! `spec`; `exit`, `link`, `goal` (the target's wire form, private: `wire` re-exports it);
//! `event`; `wire`; `switch`; `node`.

pub mod event;
pub mod exit;
mod goal;
pub mod keys;
pub mod law;
pub mod link;
pub mod node;
pub mod rng;
pub mod ros2;
pub mod safety;
pub mod spec;
pub mod switch;
pub mod tally;
pub mod unicycle;
pub mod wire;

pub use law::{Controller, Dim, Formation, Gains, Law, Metrics, Snapshot, Target, Vec3};
pub use spec::{
    FaultAction, FaultError, FaultKind, FaultSpec, Mission, MissionBuilder, ObjectKind, ObjectSpec, Predict,
    Prediction, Retarget, SpecError, TargetKeys, TargetSpec, Tolerance, WorldSpec,
};
