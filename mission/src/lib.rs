//! `mission`: what the team must do.
//!
//! - [`spec`]: the mission file (TOML) and its validation into [`spec::Mission`];
//! - [`law`]: the paper's control laws, pure functions of a position snapshot;
//! - [`wire`]: the messages robots and the world exchange (the only serialised types).
//!
//! This crate knows nothing of Zenoh, tokio or the wall clock.

pub mod law;
pub mod spec;
pub mod wire;

pub use law::{Controller, Dim, Formation, Gains, Law, Metrics, Snapshot, Target, Vec3};
pub use spec::{
    FaultSpec, Mission, MissionBuilder, ObjectKind, ObjectSpec, SpecError, TargetKeys, TargetSpec, Tolerance, WorldSpec,
};
