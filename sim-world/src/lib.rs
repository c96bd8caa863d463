//! `sim-world`: the physics. The world model is this library — true positions, kinematics with
//! perturbations, message delay and loss, target sequencing and records — used by the
//! centralized simulator (`mission simulate`) and by the networked `sim-world` process alike.
//!
//! Only the world holds true positions; a robot's controller sees them only through sensing.

pub mod link;
pub mod object;
pub mod physics;
pub mod reach;
pub mod record;
pub mod rng;
pub mod server;
pub mod sim;

pub use sim::{simulate, Sample, Simulation};
