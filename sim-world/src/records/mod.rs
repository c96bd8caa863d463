//! The run's records: [`write`], their one writer (every producer of a run), and [`read`],
//! their one reader (`mission export`, the view's replay, the experiments, the tests).
//!
//! Named by direction so that a newcomer never has to guess which of two near-identical
//! module names writes and which reads (issue 33).

pub mod read;
pub mod write;
