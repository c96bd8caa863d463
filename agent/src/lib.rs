//! One robot's brain, sans I/O.
//!
//! - [`core`]: [`AgentCore`], the controller: membership of the live sub-team, the sub-team's
//!   formation, free-running and lockstep command computation — robot i's column u_i of the
//!   paper's global controller, from its own sensed position and its peers' broadcasts;
//! - [`node`]: [`AgentNode`], the whole protocol around it (decoding, emulated link, timers,
//!   counters, events kept while the world is down), run by the `agent` binary's driver and by
//!   the simulator's in-process network alike;
//! - [`peers`]: what an agent holds of its peers' poses, and the batches of one instant the
//!   in-process team shares among its agents (issue 35);
//! - [`predict`]: the positions the law is given, predicted over the loop's delay (issue 23);
//! - [`ros2`]: [`ros2::RobotPort`], a ROS 2 robot's topics as the node's sensing and commands,
//!   and the dead man's switch (issue 22);
//! - [`robot`]: [`robot::Robot`], the node and a ROS 2 robot's port as one machine, what the
//!   `agent` binary's driver and the in-process team run (issue 33).
//!
//! The agent never sees another robot's position from the world.

pub mod core;
pub mod node;
pub mod peers;
pub mod predict;
pub mod robot;
pub mod ros2;

pub use crate::core::{AgentConfig, AgentCore, CoreInput, CoreOutput};
pub use crate::node::{AgentNode, Transmit};
