//! `sim-world`: the physics and the world. Pure of I/O but its own record files: no Zenoh, no
//! tokio, no command line (the `sim-world` process is the package in `sim-world/process/`).
//!
//! - [`world`]: true positions, kinematics with perturbations ([`physics`]), sensing, the
//!   elastic object ([`object`]) — the one world model;
//! - [`reach`]: tolerances, target sequencing and the measurement of every sample;
//! - [`node`]: the world node, the whole protocol of the world process, sans I/O;
//! - [`team`]: the world node and the agent nodes on a deterministic in-process network;
//! - [`sim`]: the simulator (`mission simulate`): the closed form, or the team of nodes;
//! - [`faults`]: the fault engine, stepped by the world node in simulated time;
//! - [`records`] (its [`records::write`] writer and [`records::read`] reader), [`summary`],
//!   [`rundir`]: the run's files and their typed contents;
//!
//! - [`fleet`]: the world's robots as a ROS 2 fleet on rmw_zenoh's keys (issue 22).
//!
//! Only the world holds true positions; a robot's controller sees them only through sensing.

pub mod batch;
pub mod contact;
pub mod faults;
pub mod fleet;
pub mod node;
pub mod object;
mod par;
pub mod physics;
pub mod reach;
pub mod records;
pub mod rundir;
pub mod sim;
pub mod summary;
pub mod team;
pub mod world;

pub use reach::Sample;
pub use sim::{
    simulate, simulate_as, simulate_profiled, simulate_watched, Breakdown, SimOptions, SimulateError, Simulation,
};
