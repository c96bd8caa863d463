//! `mission`: the user's command. `check` a mission file, `simulate` it centrally, `run` it as a
//! team of real processes, try a `campaign` of random faults, reproduce the paper's `experiment`s, `bench` the runtime, `export`
//! a run's records for Foxglove, `view` a team or its records in a web browser.
//!
//! Exit status: 0 success, 2 bad input (something the user must fix), 1 anything else.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use mission::Mission;

mod bench;
mod bench_sim;
mod campaign;
mod check;
mod experiment;
mod export;
mod preflight;
mod procstat;
mod progress;
mod run;
mod target;
mod view;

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
        /// Threads stepping the team's agents (default: the machine's cores). The records are
        /// the same with any number.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(1..=1024))]
        threads: Option<u16>,
        /// Write the positions of every K-th tick only (and of the last), for big teams; the
        /// metrics keep every tick.
        #[arg(long, value_name = "K", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        every: u64,
        /// Also write the run as an MCAP recording for Foxglove (as `mission export`).
        #[arg(long, value_name = "FILE")]
        mcap: Option<PathBuf>,
        /// Also write the run as a rosbag2 directory for ROS 2's tools (as `mission export`).
        #[arg(long, value_name = "DIR")]
        rosbag2: Option<PathBuf>,
    },
    /// Run the team for real: one sim-world and N agent processes over Zenoh on this machine.
    Run(run::RunArgs),
    /// Run a fault campaign: random schedules of kills, restarts, hangs and world crashes, each
    /// checked (exit 1 naming the seeds that failed).
    Campaign(campaign::CampaignArgs),
    /// Watch a team in a web browser: join a running one as a read-only observer (--team), or
    /// replay a records directory (DIR) with a time slider.
    View(view::ViewArgs),
    /// Write a run's records (of `run` or `simulate`) as an MCAP recording for Foxglove (the
    /// team and its target in 3D on /robots, the positions on /robots/poses, the errors on
    /// /metrics, the events on /events), as a rosbag2 for `ros2 bag` (each robot's pose, and
    /// /<team>/markers, target, status and events), or both.
    #[command(group(clap::ArgGroup::new("format").required(true).multiple(true).args(["mcap", "rosbag2"])))]
    Export {
        /// The records directory (the `--out` of `mission run` or `mission simulate`).
        dir: PathBuf,
        /// The Foxglove recording to write (replaced if it exists).
        #[arg(long, value_name = "FILE")]
        mcap: Option<PathBuf>,
        /// The rosbag2 directory to write (replaced if it is an earlier rosbag2).
        #[arg(long, value_name = "DIR")]
        rosbag2: Option<PathBuf>,
    },
    /// Send a running team a new target: the world picks the tick from which it and every
    /// agent steer to it, and says which (exit 1 if the team does not answer).
    Target(target::TargetArgs),
    /// Measure the runtime's control-loop latency against the raw Zenoh round trip.
    Bench(bench::BenchArgs),
    /// Reproduce an experiment of the paper's Sec. VI: figures (SVG) and numbers (JSON).
    Experiment(experiment::Args),
    /// Make a team's certificates: a CA and one certificate per identity (world, robot-0 …
    /// robot-(N−1), operator, observer, router, fleet), for `--tls` (README, "Security").
    Certs {
        /// The team (the mission's `name`): written into every certificate.
        #[arg(long, required_unless_present = "mission", conflicts_with = "mission")]
        team: Option<String>,
        /// How many robots the team has certificates for.
        #[arg(long, required_unless_present = "mission", conflicts_with = "mission")]
        robots: Option<u32>,
        /// The team and its robots from this mission; for a ROS 2 mission also write
        /// OUT/rmw_zenohd.json5, the robots' router's configuration in secure mode (docs/ROS2.md).
        #[arg(long, value_name = "FILE")]
        mission: Option<PathBuf>,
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
    // Zenoh reads its runtime's shape from the environment at first use: set it while this
    // process still has one thread (as the network binaries do).
    match &cli.command {
        Command::View(a) => mission_process::lean_zenoh_runtime(a.zenoh.tls.is_some()),
        Command::Target(a) => mission_process::lean_zenoh_runtime(a.zenoh.tls.is_some()),
        Command::Run(a) if a.view.is_some() => mission_process::lean_zenoh_runtime(a.secure || a.tls.is_some()),
        _ => {}
    }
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
        Command::View(args) => view::main(args),
        Command::Target(args) => target::main(args),
        Command::Certs { team, robots, mission, out, days, force } => {
            let m = mission.as_deref().map(load).transpose()?;
            let (team, robots) = match &m {
                Some(m) => (m.name.clone(), m.n() as u32),
                None => (team.expect("clap requires it"), robots.expect("clap requires it")),
            };
            let (info, _) = mission_net::tls::make_team(&team, robots, &out, days, force)?;
            let ids = info.identities();
            println!("team {team}: a CA and {} identities, valid {days} days, in {}", ids.len(), out.display());
            println!("  {}/ca/          the CA: ca.key issues certificates; keep it off the robots", out.display());
            for id in &ids {
                println!("  {}/{id}/", out.display());
            }
            println!("give each process its own directory, e.g. agent --id 0 --tls {}/robot-0 (ca.pem cert.pem key.pem team.json)", out.display());
            if let Some(ros2) = m.as_ref().and_then(mission_net::ros2_acl::Ros2Acl::of) {
                let path = out.join("rmw_zenohd.json5");
                let text = mission_net::ros2_acl::router_config(&info, &ros2, &out.join("router"), "tls/0.0.0.0:7447");
                std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
                println!(
                    "  {}: the robots' rmw_zenohd in secure mode (ZENOH_ROUTER_CONFIG_URI; docs/ROS2.md)",
                    path.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Bench(args) => {
            bench::bench(args)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Run(args) => {
            let m = load(&args.file)?;
            let (out, mcap, rosbag2) = (args.out.clone(), args.mcap.clone(), args.rosbag2.clone());
            let code = run::run(args, m)?;
            export::after_run(&out, mcap.as_deref(), rosbag2.as_deref())?;
            Ok(code)
        }
        Command::Campaign(args) => {
            let m = load(&args.file)?;
            campaign::campaign(args, m)
        }
        Command::Export { dir, mcap, rosbag2 } => {
            if let Some(f) = mcap {
                let w = export::write_mcap(&dir, &f)?;
                println!("{}: {} samples, {} events", f.display(), w.samples, w.events);
            }
            if let Some(d) = rosbag2 {
                let w = export::write_rosbag2(&dir, &d)?;
                println!("{}: {} samples, {} events (rosbag2)", d.display(), w.samples, w.events);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Simulate { file, out, free_running, threads, every, mcap, rosbag2 } => {
            let m = load(&file)?;
            // The mission beside its records, as `mission run`'s world keeps it: `mission
            // export` reads the records with it. Read before written: FILE may be that copy.
            let text = std::fs::read_to_string(&file).with_context(|| format!("reading {}", file.display()))?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let copy = out.join(sim_world::records::write::MISSION);
            std::fs::write(&copy, text).with_context(|| format!("writing {}", copy.display()))?;
            // An ideal run writes no events.jsonl: an earlier run's must not pass for this one's.
            let _ = std::fs::remove_file(out.join(sim_world::records::write::EVENTS));
            let started = std::time::Instant::now();
            let wall = move || started.elapsed().as_secs_f64();
            let cores = std::thread::available_parallelism().map_or(1, usize::from);
            let threads = threads.map_or(cores, usize::from);
            let opts = sim_world::SimOptions { free_running, threads, every };
            // A bar of the simulated ticks on a terminal (a 3 000-robot run is a minute long).
            let progress = progress::Progress::new(m.steps() as usize + 1, progress::Plain::Nothing);
            progress.start(&format!("{} robots, {} s simulated", m.n(), m.world.duration_s));
            let simulated = sim_world::simulate_watched(&m, Some(&out), &opts, &wall, &mut |k| progress.set(k + 1));
            progress.clear();
            let s = match simulated {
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
            if let Some(c) = s.bodies_line() {
                println!("bodies: {c}");
            }
            for f in &s.faults {
                println!("{}", f.line());
            }
            println!("records: {}", out.display());
            export::after_run(&out, mcap.as_deref(), rosbag2.as_deref())?;
            Ok(if s.success() { ExitCode::SUCCESS } else { ExitCode::from(1) })
        }
    }
}
