//! The world's command line: its options, and which run directory they open (fresh, resumed,
//! or refused).

use std::path::PathBuf;

use clap::Parser;
use mission::exit::BadInput;
use mission_net::ZenohArgs;
use mission_process::args;
use sim_world::rundir::RunDir;

/// The world of a deformo team: true positions, kinematics, perturbations, records.
#[derive(Parser, Debug)]
#[command(
    name = "sim-world",
    version,
    about = "The world of a deformo team: integrates the robots' kinematics with the mission's perturbations, \
             senses them for the agents and writes the run's records (or, --real-robots, records real robots)"
)]
pub struct Args {
    /// The mission file (TOML). Not needed with --resume (the run directory keeps a copy).
    #[arg(required_unless_present = "resume")]
    pub mission: Option<PathBuf>,
    /// Directory for trajectory.csv, metrics.csv, events.jsonl, summary.json and checkpoints.
    #[arg(long, required_unless_present = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the run recorded in DIR from its last checkpoint, appending to its records.
    /// Given with a mission and `--out DIR` (the same DIR), a DIR without a checkpoint starts
    /// the mission afresh there: one command line for a container's first start and restarts.
    #[arg(long, value_name = "DIR")]
    pub resume: Option<PathBuf>,
    /// With a mission, `--out DIR` and `--resume DIR`: start afresh even if DIR holds a
    /// checkpoint (its records are replaced). Without it, a DIR whose run is of another mission
    /// file is refused (exit 2), not silently resumed.
    #[arg(long, requires = "mission")]
    pub fresh: bool,
    /// Simulated seconds between checkpoints (each one syncs the records to disk first).
    #[arg(long, default_value_t = 0.25, value_parser = args::seconds_arg)]
    pub checkpoint_every_s: f64,
    /// Deterministic mode: integrate tick k only once every live robot's tick-k command is in.
    #[arg(long)]
    pub lockstep: bool,
    /// Seconds to wait for every robot's agent before starting with those present.
    #[arg(long, default_value_t = 30.0, value_parser = args::seconds_arg)]
    pub wait_agents_s: f64,
    /// How many robots' agents to wait for before stepping (at most `--wait-agents-s`).
    /// Default: every robot of the mission, or a resumed run's robots live at its checkpoint;
    /// `mission run` says how many it has running when it resumes a world it crashed.
    #[arg(long, value_name = "N")]
    pub expect_agents: Option<usize>,
    /// Keep running until the mission's duration even after every target is reached.
    #[arg(long)]
    pub full_duration: bool,
    /// Print a JSON status line (prefixed `STATUS `) on stdout twice a second.
    #[arg(long)]
    pub status: bool,
    /// The parent applies the mission's fault schedule (`mission run`): each fault is handed
    /// out on stdout when due in simulated time (`FAULT {json}`) and reported back on stdin
    /// (`APPLIED {json}`); a lockstep tick waits for its faults; summary.json reports them.
    #[arg(long)]
    pub supervised: bool,
    /// Record real ROS 2 robots instead of simulating them (`[robots] kind = "ros2"`; `mission
    /// run --real-robots`): the positions come from the robots' own pose topics, the records
    /// are written as for a simulated run, and nothing is sent to the robots or the agents
    /// (they read their robots themselves).
    #[arg(long)]
    pub real_robots: bool,
    /// Exit when the process that started this one exits (used by `mission run`).
    #[arg(long)]
    pub exit_with_parent: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

pub fn open(args: &Args) -> anyhow::Result<RunDir> {
    if !(args.checkpoint_every_s.is_finite() && args.checkpoint_every_s > 0.0) {
        return Err(
            BadInput(format!("--checkpoint-every-s {}: must be a positive number", args.checkpoint_every_s)).into()
        );
    }
    Ok(RunDir::open(args.mission.as_deref(), args.out.as_deref(), args.resume.as_deref(), args.fresh)?)
}
