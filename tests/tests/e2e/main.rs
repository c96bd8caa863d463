//! The end-to-end suites that run the real binaries on loopback, as one test binary: each
//! suite is a module, so the workspace links zenoh into one end-to-end executable instead of
//! eight. The container suite (`tests/tests/docker.rs`) stays a binary of its own, so that
//! cargo runs it after these, never beside them: its seven containers already fill two cores.

mod architecture;
mod deaf;
mod faults;
mod forgery;
mod foxglove;
mod mcap;
mod resilience;
mod retarget;
mod ros2;
mod ros2_retarget;
mod ros2_secure;
mod rosbag2;
mod runtime;
mod scale;
mod secure;
mod view;
