//! `mission`: the user's command. `check` a mission file, `simulate` it centrally, `run` it as a
//! team of real processes, reproduce the paper's `experiment`s, `bench` the runtime.
//!
//! Exit status: 0 success, 2 bad input (something the user must fix), 1 anything else.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use mission::Mission;

mod bench;
mod check;
mod experiment;
mod fault;
mod run;

/// Robotic motion coordination by a geometric deformation measure.
#[derive(Parser)]
#[command(name = "mission", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a mission file and print a one-screen summary.
    Check {
        /// The mission file (TOML).
        file: PathBuf,
    },
    /// Run the ideal (or perturbed, per `[world]`) sampled-data system in-process.
    Simulate {
        /// The mission file (TOML).
        file: PathBuf,
        /// Directory for trajectory.csv, metrics.csv and summary.json.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the team for real: one sim-world and N agent processes over Zenoh on this machine.
    Run(run::RunArgs),
    /// Measure the runtime's control-loop latency against the raw Zenoh round trip.
    Bench(bench::BenchArgs),
    /// Reproduce an experiment of the paper's Sec. VI: figures (SVG) and numbers (JSON).
    Experiment(experiment::Args),
}

/// An error the user must fix (exit status 2).
#[derive(Debug)]
pub struct BadInput(pub String);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// Loads a mission, mapping every spec error to [`BadInput`].
pub fn load(file: &std::path::Path) -> anyhow::Result<Mission> {
    Mission::load(file).map_err(|e| BadInput(e.to_string()).into())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { ExitCode::from(2) } else { ExitCode::SUCCESS };
        }
    };
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            if let Some(bad) = e.downcast_ref::<BadInput>() {
                eprintln!("error: {bad}");
                ExitCode::from(2)
            } else {
                eprintln!("error: {e:#}");
                ExitCode::from(1)
            }
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Check { file } => {
            let m = load(&file)?;
            print!("{}", check::summary(&m));
            Ok(ExitCode::SUCCESS)
        }
        Command::Experiment(args) => experiment::main(args),
        Command::Bench(args) => {
            bench::bench(args)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Run(args) => {
            let m = load(&args.file)?;
            run::run(args, m)
        }
        Command::Simulate { file, out } => {
            let m = load(&file)?;
            let s = sim_world::simulate(&m, Some(&out))
                .with_context(|| format!("writing records into {}", out.display()))?;
            for t in &s.targets {
                match t.time_s {
                    Some(ts) => println!("target {}: reached at t = {ts:.3} s", t.index),
                    None => println!("target {}: not reached", t.index),
                }
            }
            println!(
                "final: gamma = {:.3e}, |e0| = {:.3e}, e_theta = {:.3e}, e_s = {:.3e} ({} steps in {:.3} s wall)",
                s.final_errors.gamma,
                s.final_errors.e0,
                s.final_errors.e_theta,
                s.final_errors.e_s,
                s.steps,
                s.wall_time_s
            );
            println!("records: {}", out.display());
            Ok(if s.converged { ExitCode::SUCCESS } else { ExitCode::from(1) })
        }
    }
}
