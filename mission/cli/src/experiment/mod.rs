//! `mission experiment NAME --out DIR`: every experiment of the paper's Sec. VI (and two that go
//! beyond it), one command each, deterministic from `--seed`. Each writes its figures (SVG) and
//! its numbers (`results.json`) into `DIR/NAME/`.
//!
//! The experiments run in the centralized simulator (`sim_world::Simulation`), which models the
//! networked runtime message for message; with `--distributed`, those built on
//! [`run::Trace::record`] run each mission through `mission run --lockstep` instead.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

mod bar;
mod direction;
mod fingertips;
mod large_deformation;
mod network;
pub mod plot;
pub mod polygon;
pub mod run;
mod sheet;

/// Which experiment to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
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
    /// All of the above, in order.
    All,
}

impl Name {
    /// Every single experiment, in the order `all` runs them.
    pub const EACH: [Name; 6] =
        [Name::LargeDeformation, Name::Sheet, Name::Bar, Name::Fingertips, Name::DirectionErrors, Name::Network];

    /// The directory name (the CLI spelling).
    pub fn dir(self) -> &'static str {
        match self {
            Name::LargeDeformation => "large-deformation",
            Name::Sheet => "sheet",
            Name::Bar => "bar",
            Name::Fingertips => "fingertips",
            Name::DirectionErrors => "direction-errors",
            Name::Network => "network",
            Name::All => "all",
        }
    }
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
}

/// Runs `name` (or all of them) and prints one summary line per measured claim.
pub fn run(name: Name, opts: &Options) -> Result<()> {
    let names: Vec<Name> = if name == Name::All { Name::EACH.to_vec() } else { vec![name] };
    for n in names {
        let dir = opts.out.join(n.dir());
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let lines = run_one(n, opts, &dir)?;
        println!("== {} ({})", n.dir(), dir.display());
        for l in lines {
            println!("  {l}");
        }
    }
    Ok(())
}

fn run_one(name: Name, opts: &Options, dir: &Path) -> Result<Vec<String>> {
    match name {
        Name::LargeDeformation => large_deformation::run(opts, dir).map(|r| r.summary()),
        Name::Sheet => sheet::run(opts, dir).map(|r| r.summary()),
        Name::Bar => bar::run(opts, dir).map(|r| r.summary()),
        Name::Fingertips => fingertips::run(opts, dir).map(|r| r.summary()),
        Name::DirectionErrors => direction::run(opts, dir).map(|r| r.summary()),
        Name::Network => network::run(opts, dir).map(|r| r.summary()),
        Name::All => unreachable!("expanded by run"),
    }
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
        Options { out: self.0.clone(), seed: 1, quick: true }
    }
}

#[cfg(test)]
impl Drop for TestDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `mission experiment NAME --out DIR [--seed S] [--quick] [--distributed]`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which experiment (`all` runs every one).
    #[arg(value_enum)]
    name: Name,
    /// Parent directory: each experiment writes into OUT/NAME/.
    #[arg(long)]
    out: PathBuf,
    /// Seed of every random draw.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The reduced form used by the test suite (fewer steps, trials and sweep points).
    #[arg(long)]
    quick: bool,
    /// Run the teams through the networked runtime instead of the centralized simulator.
    #[arg(long)]
    distributed: bool,
}

/// The subcommand's entry point.
pub fn main(args: Args) -> Result<std::process::ExitCode> {
    if args.distributed {
        // Direction errors run controllers with zero gains, which a mission file refuses; the
        // network sweep is about emulated delay and loss, which the runtime's deterministic
        // (lockstep) mode has not, and a free-running sweep would not be reproducible.
        if matches!(args.name, Name::DirectionErrors | Name::Network | Name::All) {
            return Err(crate::BadInput(
                "--distributed runs large-deformation, sheet, bar and fingertips through the runtime in \
                 lockstep; direction-errors runs the bare gradient (α_0 = 0), which no mission file can \
                 express, and the network sweep measures emulated delay and loss, which lockstep does \
                 not have (run them without --distributed)"
                    .into(),
            )
            .into());
        }
        run::use_runtime(args.out.join(format!("{}-runtime-runs", args.name.dir())));
    }
    run(args.name, &Options { out: args.out, seed: args.seed, quick: args.quick })?;
    Ok(std::process::ExitCode::SUCCESS)
}
