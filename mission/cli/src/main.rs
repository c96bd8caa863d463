//! `mission`: the user's command. `check` a mission file, `simulate` it centrally, `run` it as a
//! team of real processes, reproduce the paper's `experiment`s, `bench` the runtime.
//!
//! Exit status: 0 success, 2 bad input (something the user must fix), 1 anything else.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mission::Mission;

mod bench;
mod check;
mod experiment;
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
        /// Run the world and agent nodes free-running on the virtual clock, as `mission run`
        /// runs processes by default (otherwise a mission with perfect links runs in lockstep,
        /// as `mission run --lockstep`, where a stopped agent stalls the whole team).
        #[arg(long)]
        free_running: bool,
    },
    /// Run the team for real: one sim-world and N agent processes over Zenoh on this machine.
    Run(run::RunArgs),
    /// Measure the runtime's control-loop latency against the raw Zenoh round trip.
    Bench(bench::BenchArgs),
    /// Reproduce an experiment of the paper's Sec. VI: figures (SVG) and numbers (JSON).
    Experiment(experiment::Args),
    /// Make a team's certificates: a CA and one certificate per identity (world, robot-0 …
    /// robot-(N−1), operator, observer, router), for `--tls` (README, "Security").
    Certs {
        /// The team (the mission's `name`): written into every certificate.
        #[arg(long)]
        team: String,
        /// How many robots the team has certificates for.
        #[arg(long)]
        robots: u32,
        /// Directory to write: ca/ (keep ca.key off the robots), one directory per identity.
        #[arg(long)]
        out: PathBuf,
        /// Days the certificates are valid.
        #[arg(long, default_value_t = 365)]
        days: u32,
        /// Replace the certificates already in DIR.
        #[arg(long)]
        force: bool,
    },
}

pub use mission::exit::BadInput;

/// Loads a mission (a spec error is the user's: exit status 2).
pub fn load(file: &std::path::Path) -> anyhow::Result<Mission> {
    Ok(Mission::load(file)?)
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
            let (status, msg) = mission::exit::describe(e.as_ref());
            eprintln!("error: {msg}");
            ExitCode::from(status)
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
        Command::Certs { team, robots, out, days, force } => {
            let (info, _) = mission_net::tls::make_team(&team, robots, &out, days, force)?;
            let ids = info.identities();
            println!("team {team}: a CA and {} identities, valid {days} days, in {}", ids.len(), out.display());
            println!("  {}/ca/          the CA: ca.key issues certificates; keep it off the robots", out.display());
            for id in &ids {
                println!("  {}/{id}/", out.display());
            }
            println!("give each process its own directory, e.g. agent --id 0 --tls {}/robot-0 (ca.pem cert.pem key.pem team.json)", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench(args) => {
            bench::bench(args)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Run(args) => {
            let m = load(&args.file)?;
            run::run(args, m)
        }
        Command::Simulate { file, out, free_running } => {
            let m = load(&file)?;
            let s = match sim_world::simulate_as(&m, Some(&out), free_running) {
                Err(sim_world::SimulateError::Mission(e)) => {
                    return Err(BadInput(format!("{}: {e}", file.display())).into())
                }
                r => r?,
            };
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
            for f in &s.faults {
                let opt = |v: Option<f64>| v.map(|x| format!("{x:.3} s")).unwrap_or_else(|| "-".into());
                println!(
                    "fault {}{} @ {} s: detected after {}, watchdog stop after {}, re-formed after {}",
                    f.action.name(),
                    f.robot.map(|r| format!(":{r}")).unwrap_or_default(),
                    f.at_s,
                    opt(f.detection_s),
                    opt(f.watchdog_stop_s),
                    opt(f.reformation_s)
                );
            }
            println!("records: {}", out.display());
            Ok(if s.converged { ExitCode::SUCCESS } else { ExitCode::from(1) })
        }
    }
}
