//! The paper's experiments: every experiment of Sec. VI (and two that go beyond it), each
//! deterministic from its seed. Each writes its figures (SVG) and its numbers (`results.json`)
//! into `OUT/NAME/` and reports one summary line per measured claim.
//!
//! The experiments run in the centralized simulator (`sim_world::Simulation`), which models the
//! networked runtime message for message; with [`Runner::Runtime`], those built on
//! [`run::Trace::record`] run each mission through `mission run --lockstep` instead.
//!
//! `mission experiment` (crate `mission-cli`) is the command line over [`run()`]. Nothing here
//! ends the process: every failure comes back as an [`ExperimentError`].

use std::fmt;
use std::path::{Path, PathBuf};

mod bar;
mod direction;
mod fingertips;
mod large_deformation;
mod network;
pub mod plot;
pub mod polygon;
pub mod run;
mod safety;
mod sheet;
mod stability;
mod unicycle;

/// Which experiment to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Name {
    /// Fig. 4 (Sec. VI-A): six robots to a hexagon from a large deformation, four controllers.
    LargeDeformation,
    /// Fig. 5 (Sec. VI-B): four robots carry an elastic sheet under perturbations, vs [23].
    Sheet,
    /// Fig. 6 (Sec. VI-C): eight robots bend an elastic bar into a taught shape.
    Bar,
    /// Sec. VI-D: five fingertips in 3D with dead zones and speed limits.
    Fingertips,
    /// Sec. V-E: commands rotated by random angles up to 0°–120°.
    DirectionErrors,
    /// Beyond the paper: message delay and dropout swept for the hexagon and the sheet.
    Network,
    /// Beyond the paper: the stability map, delay × dropout × the agents' prediction.
    Stability,
    /// Beyond the paper: the hexagon by holonomic and by differential-drive robots.
    Unicycle,
    /// Beyond the paper: robots with bodies from random packed starts, the safety filter off
    /// and on, with delay, loss and faults.
    Safety,
    /// All of the above, in order.
    All,
}

impl Name {
    /// Every name, `all` last: the values a command line offers.
    pub const ALL: [Name; 10] = [
        Name::LargeDeformation,
        Name::Sheet,
        Name::Bar,
        Name::Fingertips,
        Name::DirectionErrors,
        Name::Network,
        Name::Stability,
        Name::Unicycle,
        Name::Safety,
        Name::All,
    ];

    /// Every single experiment, in the order `all` runs them.
    pub const EACH: [Name; 9] = [
        Name::LargeDeformation,
        Name::Sheet,
        Name::Bar,
        Name::Fingertips,
        Name::DirectionErrors,
        Name::Network,
        Name::Stability,
        Name::Unicycle,
        Name::Safety,
    ];

    /// The directory name (the CLI spelling).
    pub fn dir(self) -> &'static str {
        match self {
            Name::LargeDeformation => "large-deformation",
            Name::Sheet => "sheet",
            Name::Bar => "bar",
            Name::Fingertips => "fingertips",
            Name::DirectionErrors => "direction-errors",
            Name::Network => "network",
            Name::Stability => "stability",
            Name::Unicycle => "unicycle",
            Name::Safety => "safety",
            Name::All => "all",
        }
    }

    /// One line on what the experiment reproduces (the CLI's help for the name).
    pub fn about(self) -> &'static str {
        match self {
            Name::LargeDeformation => {
                "Fig. 4 (Sec. VI-A): six robots to a hexagon from a large deformation, four controllers"
            }
            Name::Sheet => "Fig. 5 (Sec. VI-B): four robots carry an elastic sheet under perturbations, vs [23]",
            Name::Bar => "Fig. 6 (Sec. VI-C): eight robots bend an elastic bar into a taught shape",
            Name::Fingertips => "Sec. VI-D: five fingertips in 3D with dead zones and speed limits",
            Name::DirectionErrors => "Sec. V-E: commands rotated by random angles up to 0°–120°",
            Name::Network => "Beyond the paper: message delay and dropout swept for the hexagon and the sheet",
            Name::Stability => "Beyond the paper: the stability map, delay × dropout × prediction, against a·τ = π/2",
            Name::Unicycle => "Beyond the paper: the hexagon by holonomic and by differential-drive robots",
            Name::Safety => "Beyond the paper: robots with bodies, random packed starts, the safety filter off and on",
            Name::All => "All of the above, in order",
        }
    }

    /// Whether the experiment can run through the runtime. Direction errors run controllers
    /// with zero gains, which a mission file refuses; the network sweep is about emulated delay
    /// and loss, which the runtime's deterministic (lockstep) mode has not, and a free-running
    /// sweep would not be reproducible.
    pub fn runs_on_runtime(self) -> bool {
        !matches!(self, Name::DirectionErrors | Name::Network | Name::Stability | Name::Safety | Name::All)
    }
}

/// Where an experiment's missions run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Runner {
    /// The centralized simulator, in this process.
    Centralized,
    /// The networked runtime: `mission_bin run FILE --lockstep --full-duration` (one world and
    /// N agent processes over Zenoh) per mission, each in its own directory under `scratch`.
    Runtime {
        /// The `mission` binary.
        mission_bin: PathBuf,
        /// Parent of the runs' directories (`NAME-k/`: the mission file and the records).
        scratch: PathBuf,
    },
}

/// How to run an experiment.
#[derive(Clone, Debug)]
pub struct Options {
    /// Parent directory of the experiments' directories.
    pub out: PathBuf,
    /// Seed of every random draw (start perturbations, noise, trials).
    pub seed: u64,
    /// The reduced form of the test suite: fewer steps, trials and sweep points.
    pub quick: bool,
    /// Where the missions run.
    pub runner: Runner,
}

/// Why an experiment did not complete.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The experiment cannot run as asked (what the user must change); nothing was written.
    #[error("{0}")]
    Refused(String),
    /// A file or directory could not be created, written or read.
    #[error("{action} {}", path.display())]
    Io {
        /// What was being done ("creating", "writing", "reading", "starting").
        action: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error("drawing {}: {msg}", path.display())]
    Plot { path: PathBuf, msg: String },
    /// The numbers could not be serialised.
    #[error("serialising {}", path.display())]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// An experiment built a mission that validation refuses (a bug of the experiment, or a
    /// seed beyond what a mission file can hold).
    #[error("the experiment's mission is invalid: {0}")]
    Mission(#[from] mission::SpecError),
    /// The simulator cannot run the mission (a fault schedule it does not model).
    #[error("the simulator cannot run the experiment's mission: {0}")]
    Simulate(#[from] sim_world::team::TeamError),
    /// A run through the runtime failed or left records that cannot be read.
    #[error("running mission {mission:?} through the runtime: {problem}; see {}", dir.display())]
    Runtime { mission: String, dir: PathBuf, problem: String },
}

impl ExperimentError {
    /// An I/O error of `action` on `path`, for `map_err`.
    pub(crate) fn io(action: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> ExperimentError {
        let path = path.to_path_buf();
        move |source| ExperimentError::Io { action, path, source }
    }
}

/// What one experiment measured.
#[derive(Clone, Debug)]
pub struct Report {
    pub name: Name,
    /// Where its figures and numbers are.
    pub dir: PathBuf,
    /// One line per measured claim.
    pub lines: Vec<String>,
}

impl fmt::Display for Report {
    /// `== NAME (DIR)` and the lines, indented: what `mission experiment` prints.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "== {} ({})", self.name.dir(), self.dir.display())?;
        for l in &self.lines {
            writeln!(f, "  {l}")?;
        }
        Ok(())
    }
}

/// Runs `name` (each experiment in turn for [`Name::All`]) into `opts.out/NAME/`, handing each
/// experiment's report to `done` as soon as it is complete.
///
/// Refused, before anything is written, when `opts.runner` is the runtime and the experiment
/// cannot run on it ([`Name::runs_on_runtime`]).
pub fn run(name: Name, opts: &Options, mut done: impl FnMut(&Report)) -> Result<(), ExperimentError> {
    if matches!(opts.runner, Runner::Runtime { .. }) && !name.runs_on_runtime() {
        // Worded for `mission experiment`, the one way a user asks for the runtime.
        return Err(ExperimentError::Refused(
            "--distributed runs large-deformation, sheet, bar and fingertips through the runtime in \
             lockstep; direction-errors runs the bare gradient (α_0 = 0), which no mission file can \
             express, and the network sweep measures emulated delay and loss, which lockstep does \
             not have; the safety experiment runs thousands of missions (run them without --distributed)"
                .into(),
        ));
    }
    let names: Vec<Name> = if name == Name::All { Name::EACH.to_vec() } else { vec![name] };
    for n in names {
        let dir = opts.out.join(n.dir());
        std::fs::create_dir_all(&dir).map_err(ExperimentError::io("creating", &dir))?;
        let lines = run_one(n, opts, &dir)?;
        done(&Report { name: n, dir, lines });
    }
    Ok(())
}

fn run_one(name: Name, opts: &Options, dir: &Path) -> Result<Vec<String>, ExperimentError> {
    Ok(match name {
        Name::LargeDeformation => large_deformation::run(opts, dir)?.summary(),
        Name::Sheet => sheet::run(opts, dir)?.summary(),
        Name::Bar => bar::run(opts, dir)?.summary(),
        Name::Fingertips => fingertips::run(opts, dir)?.summary(),
        Name::DirectionErrors => direction::run(opts, dir)?.summary(),
        Name::Network => network::run(opts, dir)?.summary(),
        Name::Stability => stability::run(opts, dir)?.summary(),
        Name::Unicycle => unicycle::run(opts, dir)?.summary(),
        Name::Safety => safety::run(opts, dir)?.summary(),
        Name::All => unreachable!("expanded by run"),
    })
}

/// A temporary directory for a test's figures, removed on drop.
#[cfg(test)]
pub struct TestDir(pub PathBuf);

#[cfg(test)]
impl TestDir {
    pub fn new(name: &str) -> TestDir {
        let d = std::env::temp_dir().join(format!("mission-exp-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        TestDir(d)
    }

    pub fn opts(&self) -> Options {
        Options { out: self.0.clone(), seed: 1, quick: true, runner: Runner::Centralized }
    }
}

#[cfg(test)]
impl Drop for TestDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_runtime_is_refused_before_anything_is_written_where_lockstep_cannot_run() {
        let d = TestDir::new("refused");
        let out = d.0.join("out");
        let runner = Runner::Runtime { mission_bin: "/nonexistent/mission".into(), scratch: out.join("scratch") };
        let opts = Options { out: out.clone(), seed: 1, quick: true, runner };
        for name in [Name::DirectionErrors, Name::Network, Name::Stability, Name::Safety, Name::All] {
            let r = run(name, &opts, |_| panic!("{name:?} ran"));
            assert!(matches!(r, Err(ExperimentError::Refused(_))), "{name:?}: {r:?}");
            assert!(!out.exists(), "{name:?}: nothing may be written");
        }
    }
}
