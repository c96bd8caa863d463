//! `mission run`: the main job in one command. Starts one `sim-world` and N `agent` processes
//! on this machine — by default the Zenoh clients of one `deformo-router` on a loopback port
//! (`--topology router`), or each a Zenoh peer on its own port (`--topology mesh`) — shows a
//! live progress line, and stops them all at the end or on Ctrl-C.
//!
//! Faults: the world (`sim-world --supervised`) hands out each fault of the schedule when it
//! is due in simulated time (`FAULT` lines on its stdout, written so that they never block its
//! loop); this command applies it with a signal or a new process and reports it back on the
//! world's stdin (`APPLIED`); in lockstep the world holds the fault's tick until then. A world
//! crash's line carries the faults of its outage, applied here on the wall clock. The world
//! records each fault's event and writes the whole `summary.json`: this command only reads it.
//!
//! No orphans, ever: children are killed when their handle drops (`kill_on_drop`), are stopped
//! by pid with SIGTERM (then SIGKILL after a grace period) at the end, and watch their parent
//! (`--exit-with-parent`) so that even a SIGKILLed `mission run` leaves nothing behind.

use std::collections::VecDeque;
use std::io::{IsTerminal, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use mission::Mission;
use nix::sys::signal::{self, Signal};
use nix::unistd::Pid;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::{Child, ChildStdin, ChildStdout, Command};

use mission::exit::BadInput;
use mission::{FaultAction as Action, FaultSpec as Fault};
use mission_net::tls::{Credentials, Identity, Want};
use sim_world::faults::{Due, Stamp};
use sim_world::summary::{Status, Summary};

/// Options of `mission run`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// The mission file (TOML).
    pub file: PathBuf,
    /// Directory for the records (trajectory.csv, metrics.csv, events.jsonl, summary.json)
    /// and the child processes' logs (logs/).
    #[arg(long)]
    pub out: PathBuf,
    /// Deterministic mode: the world integrates tick k once it has every live robot's tick-k
    /// command, computed from exactly the tick-k positions.
    #[arg(long)]
    pub lockstep: bool,
    /// Keep running for the mission's whole duration even after every target is reached (a
    /// mission with faults always does, as `mission simulate` does).
    #[arg(long)]
    pub full_duration: bool,
    /// First loopback port to use (the world takes it, agent i takes port + 1 + i). Default:
    /// ports the OS reports free.
    #[arg(long)]
    pub base_port: Option<u16>,
    /// Directory holding the `sim-world` and `agent` binaries (default: next to `mission`).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Print no progress line.
    #[arg(long, short)]
    pub quiet: bool,
    /// Inject a fault, e.g. `kill:2@5s`, `restart:2@12s`, `stop:4@3s`, `cont:4@7s`,
    /// `kill-world@9s`, `resume-world@11s` (simulated seconds; repeatable; added to the mission
    /// file's `[[fault]]` list).
    #[arg(long = "fault", value_name = "SPEC", value_parser = Fault::parse)]
    pub faults: Vec<Fault>,
    /// How the processes are linked. `router`: one `deformo-router` on this host, the world and
    /// the agents its Zenoh clients (each pose is written once, to the router, which batches
    /// what it forwards; the default, it scales to 100 agents). `mesh`: every process a Zenoh
    /// peer linked to every other (N − 1 writes per pose).
    #[arg(long, value_enum, default_value_t = Topology::Router)]
    pub topology: Topology,
    /// Start the agents with `--id auto`: they claim their ids on the network, as replicas of
    /// a container deployment do, instead of being given 0..N-1.
    #[arg(long)]
    pub auto_ids: bool,
    /// Give up (exit 1, saying what the world waited for) when the world has made no progress
    /// for this many seconds: no tick stepped while it is up (a lockstep tick that never
    /// completes), or no first tick 30 s after it should have started (an agent that never
    /// comes).
    #[arg(long, default_value_t = 30.0, value_parser = mission_process::args::seconds_arg)]
    pub stall_timeout_s: f64,
    /// How long the world waits for every robot before it starts with those it has: each
    /// robot's agent, and with --real-robots each robot's first pose (a robot that never
    /// reports is then left out, named in summary.json's `no_pose`).
    #[arg(long, default_value_t = 30.0, value_name = "S", value_parser = mission_process::args::seconds_arg)]
    pub wait_robots_s: f64,
    /// Exit when the process that started this one exits (`mission campaign --processes`),
    /// taking the team with it.
    #[arg(long, hide = true)]
    pub exit_with_parent: bool,
    /// Secure mode: make throw-away certificates for the team in DIR/certs (`mission certs`)
    /// and run every process with `--tls` (mutual TLS on every link, each identity's access
    /// rules enforced on receipt). Without it the team's loopback ports are open to any
    /// local process.
    #[arg(long, conflicts_with = "tls")]
    pub secure: bool,
    /// Secure mode with the team's own certificates: a directory made by `mission certs`
    /// (each process is given its identity's directory inside).
    #[arg(long, value_name = "DIR")]
    pub tls: Option<PathBuf>,
    /// Serve the live web view of the run at ADDR (default 127.0.0.1:8080) while it runs; the
    /// URL is printed on stderr (README, "Watching a run").
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::view::DEFAULT_ADDR)]
    pub view: Option<String>,
    /// Serve the run live to Foxglove at ADDR (default 127.0.0.1:8765) over its WebSocket
    /// protocol: the channels of the MCAP export (README, "Recordings for Foxglove").
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::view::foxglove::DEFAULT_ADDR)]
    pub foxglove: Option<String>,
    /// Also write the run as an MCAP recording for Foxglove, from its records once it ended
    /// (as `mission export`).
    #[arg(long, value_name = "FILE")]
    pub mcap: Option<PathBuf>,
    /// Also write the run as a rosbag2 directory for ROS 2's tools, from its records once it
    /// ended (as `mission export`).
    #[arg(long, value_name = "DIR")]
    pub rosbag2: Option<PathBuf>,
    /// Drive real ROS 2 robots (`[robots] kind = "ros2"`; README, "Driving real ROS 2
    /// robots"): start only the agents and a recorder, which writes the records from the
    /// robots' own pose topics, all joining the ROS 2 network at `--ros2-router`. Without it a
    /// ROS 2 mission's robots are sim-world's simulated fleet.
    #[arg(long)]
    pub real_robots: bool,
    /// With --real-robots: the Zenoh router of the ROS 2 network (rmw_zenoh's `rmw_zenohd`,
    /// by default on tcp/127.0.0.1:7447), as `tcp/HOST:PORT`, or `tls/HOST:PORT` with --tls
    /// (secure mode: docs/ROS2.md).
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:7447", requires = "real_robots", value_parser = parse_router)]
    pub ros2_router: String,
}

/// `--ros2-router`: `tcp/HOST:PORT` (or `tls/`).
fn parse_router(s: &str) -> Result<String, String> {
    let rest = s.strip_prefix("tcp/").or_else(|| s.strip_prefix("tls/"));
    let ok = rest
        .and_then(|r| r.rsplit_once(':'))
        .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok_and(|p| p > 0));
    if ok {
        Ok(s.to_string())
    } else {
        Err(format!("{s:?} is not a Zenoh endpoint like tcp/127.0.0.1:7447"))
    }
}

/// How `mission run` links its processes (see [`RunArgs::topology`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Topology {
    Router,
    Mesh,
}

/// A child process with its role, for messages.
struct Proc {
    name: String,
    child: Child,
    log: PathBuf,
    /// Where this process's lines begin in `log` (a log is appended to across restarts and
    /// runs into the same directory): what an error shows of it starts there.
    log_from: u64,
}

impl Proc {
    fn pid(&self) -> Option<Pid> {
        self.child.id().map(|p| Pid::from_raw(p as i32))
    }

    fn signal(&self, sig: Signal) {
        if let Some(pid) = self.pid() {
            let _ = signal::kill(pid, sig);
        }
    }
}

/// Picks `count` loopback ports the OS reports free (each bound, then released).
pub fn free_ports(count: usize) -> anyhow::Result<Vec<u16>> {
    let listeners: Vec<TcpListener> = (0..count)
        .map(|_| TcpListener::bind("127.0.0.1:0").context("finding a free loopback port"))
        .collect::<anyhow::Result<_>>()?;
    listeners.iter().map(|l| Ok(l.local_addr()?.port())).collect()
}

fn bin_dir(args: &RunArgs) -> anyhow::Result<PathBuf> {
    match &args.bin_dir {
        Some(d) => Ok(d.clone()),
        None => {
            let exe = std::env::current_exe().context("locating the mission binary")?;
            Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
        }
    }
}

fn binary(dir: &Path, name: &str) -> anyhow::Result<PathBuf> {
    let p = dir.join(name);
    if p.is_file() {
        Ok(p)
    } else {
        bail!(
            "cannot find the {name} binary in {} (build the workspace: cargo build --workspace --bins)",
            dir.display()
        )
    }
}

/// Runs the team; returns the exit code (0 every target reached, 1 otherwise, 130 on Ctrl-C).
pub fn run(args: RunArgs, mission: Mission) -> anyhow::Result<ExitCode> {
    if args.exit_with_parent {
        mission_process::exit_with_parent();
    }
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(run_async(args, mission))
}

/// How to start each process of the team.
struct Launcher {
    /// The mission the world runs (the file given, or a copy with the `--fault`s added).
    mission_file: PathBuf,
    world_bin: PathBuf,
    agent_bin: PathBuf,
    logs: PathBuf,
    topology: Topology,
    auto_ids: bool,
    /// The world's endpoint in a mesh, the router's with a router.
    hub_ep: String,
    ports: Vec<u16>,
    team: String,
    starts: Vec<u32>,
    /// The team's certificates (`--secure`): each process is given its identity's directory.
    certs: Option<PathBuf>,
}

impl Launcher {
    /// The world: a fresh one, or (`resume`: how many agents are running) the crashed one
    /// resumed, waiting for that many agents before it steps, as the simulator's does.
    fn world(&self, args: &RunArgs, resume: Option<usize>) -> anyhow::Result<(Proc, Lines, ChildStdin)> {
        let mut cmd = Command::new(&self.world_bin);
        if let Some(running) = resume {
            cmd.arg("--resume").arg(&args.out).arg("--expect-agents").arg(running.to_string());
        } else {
            cmd.arg(&self.mission_file).arg("--out").arg(&args.out);
            if args.lockstep {
                cmd.arg("--lockstep");
            }
            if args.full_duration {
                cmd.arg("--full-duration");
            }
        }
        if args.real_robots {
            cmd.arg("--real-robots");
        }
        cmd.arg("--wait-agents-s").arg(args.wait_robots_s.to_string());
        self.link(cmd.as_std_mut(), None, "world");
        cmd.args(["--status", "--supervised", "--exit-with-parent"]);
        let log = self.logs.join(if resume.is_some() { "world-resumed.log" } else { "world.log" });
        let file = std::fs::OpenOptions::new().create(true).append(true).open(&log).context("opening the world log")?;
        let log_from = file.metadata().map_or(0, |m| m.len());
        cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(file).kill_on_drop(true);
        let mut child = cmd.spawn().with_context(|| format!("starting {}", self.world_bin.display()))?;
        let stdout = child.stdout.take().context("world stdout")?;
        let stdin = child.stdin.take().context("world stdin")?;
        Ok((Proc { name: "sim-world".into(), child, log, log_from }, BufReader::new(stdout).lines(), stdin))
    }

    fn agent(&mut self, i: usize) -> anyhow::Result<Proc> {
        self.starts[i] += 1;
        let log = self.logs.join(format!("agent-{i}.log"));
        // A restarted agent appends to the same log.
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .with_context(|| format!("opening {}", log.display()))?;
        let log_from = file.metadata().map_or(0, |m| m.len());
        let mut cmd = Command::new(&self.agent_bin);
        let id = if self.auto_ids { "auto".to_string() } else { i.to_string() };
        cmd.args(["--team", &self.team, "--id", &id]);
        self.link(cmd.as_std_mut(), Some(self.ports[i + 1]), &format!("robot-{i}"));
        let child = cmd
            .arg("--exit-with-parent")
            .stdin(Stdio::null())
            .stdout(file.try_clone()?)
            .stderr(file)
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("starting {}", self.agent_bin.display()))?;
        Ok(Proc { name: format!("agent {i}"), child, log, log_from })
    }
}

impl Launcher {
    /// The Zenoh arguments of a process: a client of the router, or a peer of the mesh that
    /// listens on its own port (`None`: the world, which listens on the hub's); in secure
    /// mode with the certificates of `identity`.
    fn link(&self, cmd: &mut std::process::Command, port: Option<u16>, identity: &str) {
        cmd.arg("--no-multicast-scouting");
        if let Some(certs) = &self.certs {
            cmd.arg("--tls").arg(certs.join(identity));
        }
        let proto = if self.certs.is_some() { "tls" } else { "tcp" };
        match (self.topology, port) {
            (Topology::Router, _) => cmd.args(["--mode", "client", "--connect", &self.hub_ep]),
            (Topology::Mesh, None) => cmd.args(["--listen", &self.hub_ep]),
            (Topology::Mesh, Some(p)) => {
                cmd.args(["--connect", &self.hub_ep]).args(["--listen", &format!("{proto}/127.0.0.1:{p}")])
            }
        };
    }

    /// Starts the host's router and waits until it listens.
    async fn router(&self, dir: &Path) -> anyhow::Result<Proc> {
        let bin = binary(dir, "deformo-router")?;
        let log = self.logs.join("router.log");
        let file = std::fs::File::create(&log).context("opening the router log")?;
        let mut cmd = Command::new(&bin);
        if let Some(certs) = &self.certs {
            cmd.arg("--tls").arg(certs.join("router"));
        }
        let mut child = cmd
            .args(["--listen", &self.hub_ep, "--no-multicast-scouting", "--exit-with-parent"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(file)
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("starting {}", bin.display()))?;
        let mut lines = BufReader::new(child.stdout.take().context("router stdout")?).lines();
        match tokio::time::timeout(Duration::from_secs(10), lines.next_line()).await {
            Ok(Ok(Some(l))) if l == "ready" => Ok(Proc { name: "deformo-router".into(), child, log, log_from: 0 }),
            _ => bail!("the router did not start; see {}:\n{}", log.display(), tail(&log, 0, 10)),
        }
    }
}

type Lines = tokio::io::Lines<BufReader<ChildStdout>>;

async fn next_line(lines: &mut Option<Lines>) -> std::io::Result<Option<String>> {
    match lines {
        Some(l) => l.next_line().await,
        None => std::future::pending().await,
    }
}

/// Tells the world that a fault was applied (a world that is gone is not told).
async fn report(world_in: &mut Option<ChildStdin>, stamp: Stamp) {
    if let Some(w) = world_in.as_mut() {
        let _ = w.write_all(format!("{}\n", stamp.to_line()).as_bytes()).await;
        let _ = w.flush().await;
    }
}

/// Applies an agent's fault with signals (or a new process).
async fn act(action: Action, agents: &mut [Option<Proc>], launch: &mut Launcher) -> anyhow::Result<()> {
    match action {
        Action::Kill(i) => {
            if let Some(p) = agents[i as usize].as_mut() {
                p.signal(Signal::SIGKILL);
                let _ = p.child.wait().await;
            }
        }
        Action::Restart(i) => {
            if let Some(mut old) = agents[i as usize].take() {
                if old.child.try_wait().ok().flatten().is_none() {
                    old.signal(Signal::SIGKILL);
                    let _ = old.child.wait().await;
                }
            }
            agents[i as usize] = Some(launch.agent(i as usize)?);
        }
        Action::Stop(i) => {
            if let Some(p) = &agents[i as usize] {
                p.signal(Signal::SIGSTOP)
            }
        }
        Action::Cont(i) => {
            if let Some(p) = &agents[i as usize] {
                p.signal(Signal::SIGCONT)
            }
        }
        Action::KillWorld | Action::ResumeWorld => {}
    }
    Ok(())
}

async fn run_async(mut args: RunArgs, mission: Mission) -> anyhow::Result<ExitCode> {
    let n = mission.n();
    let mut all: Vec<Fault> = mission.faults.clone();
    all.extend(args.faults.iter().copied());
    sim_world::faults::schedule(all.clone(), n, mission.world.duration_s)?;
    // A fault schedule is run whole, as `mission simulate` runs it: a team that converged
    // before its faults would otherwise end the run with none of them tried (issue 32).
    args.full_duration |= !all.is_empty();
    let file = args.file.display();
    if let Some(why) = mission.runner_refusal(args.lockstep, args.real_robots) {
        return Err(BadInput(format!("{file}: {why}")).into());
    }
    if args.real_robots && args.topology == Topology::Mesh {
        let why = "--real-robots joins the robots' own router: --topology mesh does not apply (README, \"Driving real ROS 2 robots\")";
        return Err(BadInput(why.into()).into());
    }
    if args.real_robots && args.secure {
        let why = "--real-robots --secure: throw-away certificates cannot be the robots' router's; make the team's with \
                   `mission certs --mission FILE --out DIR`, start rmw_zenohd with DIR/rmw_zenohd.json5 and give --tls DIR \
                   (docs/ROS2.md, \"Secure mode\")";
        return Err(BadInput(why.into()).into());
    }
    if args.real_robots && args.tls.is_some() != args.ros2_router.starts_with("tls/") {
        let why = match args.tls.is_some() {
            true => format!(
                "--tls with --ros2-router {}: a secure team reaches its router over tls/HOST:PORT",
                args.ros2_router
            ),
            false => {
                format!("--ros2-router {}: a tls/ router needs the team's certificates (--tls DIR)", args.ros2_router)
            }
        };
        return Err(BadInput(why).into());
    }
    if args.lockstep && !mission.world.is_link_ideal() {
        return Err(BadInput(format!("{}: {}", args.file.display(), sim_world::node::WorldError::LockstepLink)).into());
    }
    if args.real_robots {
        crate::preflight::reach_router(&args.ros2_router)?;
        crate::preflight::check_graph(&args.ros2_router, &mission, args.tls.as_deref()).await?;
    }
    let dir = bin_dir(&args)?;
    let logs = args.out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let ports: Vec<u16> = match args.base_port {
        Some(p) => (0..=n as u16).map(|i| p.saturating_add(i)).collect(),
        None => free_ports(n + 1)?,
    };
    let certs = if let Some(dir) = &args.tls {
        // Checked here, for one clear error instead of one per process.
        for id in [Identity::World, Identity::Router].into_iter().chain((0..n as u32).map(Identity::Robot)) {
            Credentials::load(dir, Want::Exactly(id), Some(&mission.name))?;
        }
        Some(dir.clone())
    } else if args.secure {
        let certs = args.out.join("certs");
        // Throw-away: valid for a day, replaced by the next secure run in this directory.
        mission_net::tls::make_team(&mission.name, n as u32, &certs, 1, true)
            .with_context(|| format!("making the team's certificates in {}", certs.display()))?;
        Some(certs)
    } else {
        // Each process also logs it (in logs/); --quiet keeps this terminal line out.
        if !args.quiet {
            eprintln!(
                "warning: open mode (no --secure): any process that reaches the team's loopback ports can read and drive it"
            );
        }
        None
    };
    let proto = if certs.is_some() { "tls" } else { "tcp" };
    // The world knows the schedule from its mission: the `--fault`s go into a copy of it.
    let mission_file = if args.faults.is_empty() {
        args.file.clone()
    } else {
        let path = launch_logs(&args).join("mission-with-faults.toml");
        let with = Mission { faults: all, ..mission.clone() };
        std::fs::write(&path, with.to_toml()).with_context(|| format!("writing {}", path.display()))?;
        path
    };
    let mut launch = Launcher {
        mission_file,
        world_bin: binary(&dir, "sim-world")?,
        agent_bin: binary(&dir, "agent")?,
        logs,
        topology: args.topology,
        auto_ids: args.auto_ids,
        hub_ep: match args.real_robots {
            true => args.ros2_router.clone(),
            false => format!("{proto}/127.0.0.1:{}", ports[0]),
        },
        ports,
        team: mission.name.clone(),
        starts: vec![0; n],
        certs,
    };
    // The web view observes through the hub (the `observer` identity in secure mode); its
    // port is bound now, so that a taken one is refused before any process starts.
    let (view, foxglove) = (args.view.as_deref(), args.foxglove.as_deref());
    let _view = crate::view::Live::for_run(view, foxglove, &mission, &launch.hub_ep, launch.certs.as_deref()).await?;

    // The router first (everyone connects to it), then the world, so agents find it at once
    // (they would wait for it anyway).
    let mut router = match args.topology {
        Topology::Router if !args.real_robots => Some(launch.router(&dir).await?),
        Topology::Router => None,
        Topology::Mesh => None,
    };
    let (mut world, l, win) = launch.world(&args, None)?;
    let mut lines = Some(l);
    let mut world_in = Some(win);
    let mut agents: Vec<Option<Proc>> = Vec::with_capacity(n);
    for i in 0..n {
        agents.push(Some(launch.agent(i)?));
    }

    let tty = std::io::stderr().is_terminal();
    let mut last_print = Instant::now() - Duration::from_secs(10);
    let mut interrupted = false;
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    // The first status line: the world is stepping.
    let mut stepping = false;
    let mut stamps: Vec<Stamp> = Vec::new();
    // While the world is down: its outage's faults, at their instants on the wall clock.
    let mut world_down = false;
    let mut plan: VecDeque<(tokio::time::Instant, usize, Fault, f64)> = VecDeque::new();
    let stall = Duration::from_secs_f64(args.stall_timeout_s);
    // The world waits up to `--wait-robots-s` for its robots before it steps
    // (`sim-world --wait-agents-s`).
    let mut progress_by = tokio::time::Instant::now() + Duration::from_secs_f64(args.wait_robots_s) + stall;
    let mut stalled: Option<String> = None;
    let far = || tokio::time::Instant::now() + Duration::from_secs(3600);
    let world_status = loop {
        let next_planned = plan.front().map_or_else(far, |p| p.0);
        let stall_at = if world_down || stalled.is_some() { far() } else { progress_by };
        tokio::select! {
            _ = tokio::time::sleep_until(stall_at) => {
                // Nothing stepped for too long: stop the world (it writes its summary, marked
                // interrupted) and say what it was waiting for.
                let what = if stepping { "the commands of a tick" } else { "its team (no tick stepped yet)" };
                stalled = Some(format!(
                    "the world made no progress for {:.0} s while waiting for {what}; its log {}:\n{}",
                    stall.as_secs_f64(),
                    world.log.display(),
                    tail(&world.log, world.log_from, 8)
                ));
                world.signal(Signal::SIGTERM);
            }
            line = next_line(&mut lines) => match line {
                Ok(Some(l)) if world_down => drop(l),
                Ok(Some(l)) => {
                    if let Some(status) = Status::parse_line(&l) {
                        stepping = true;
                        progress_by = tokio::time::Instant::now() + stall;
                        match status {
                            Ok(v) if !args.quiet && (tty || last_print.elapsed() >= Duration::from_secs(2)) => {
                                progress(&v, tty);
                                last_print = Instant::now();
                            }
                            Ok(_) => {}
                            Err(e) => eprintln!("warning: a STATUS line of the world's that does not parse ({e}): {l}"),
                        }
                    } else if let Some(d) = Due::parse_line(&l) {
                        if let Some(s) = stamps.iter().find(|s| s.index == d.index) {
                            // Handed out again before our report reached the world.
                            report(&mut world_in, *s).await;
                            continue;
                        }
                        if tty && !args.quiet {
                            eprintln!();
                        }
                        eprintln!("fault at t = {:.2} s: {}", d.t, describe(&d.fault));
                        let stamp = Stamp { index: d.index, t: d.t, unix_ms: unix_ms_now() };
                        stamps.push(stamp);
                        if d.fault.action == Action::KillWorld {
                            world_down = true;
                            world.signal(Signal::SIGKILL);
                            world_in = None;
                            let at = tokio::time::Instant::now();
                            plan = d.outage.iter().map(|&(after, j, f)| (at + Duration::from_secs_f64(after), j, f, d.t)).collect();
                        } else {
                            act(d.fault.action, &mut agents, &mut launch).await?;
                            report(&mut world_in, stamp).await;
                        }
                    }
                }
                // The world closed its stdout: it is ending (or was killed by a fault).
                _ => {
                    let st = world.child.wait().await?;
                    lines = None;
                    if !(world_down && plan.iter().any(|p| p.2.action == Action::ResumeWorld)) {
                        break st;
                    }
                }
            },
            _ = tokio::time::sleep_until(next_planned) => {
                let Some((_, index, f, t)) = plan.pop_front() else { continue };
                eprintln!("fault during the world's outage: {}", describe(&f));
                stamps.push(Stamp { index, t, unix_ms: unix_ms_now() });
                if f.action == Action::ResumeWorld {
                    let _ = world.child.wait().await;
                    let running = agents.iter_mut().flatten().filter_map(|p| p.child.try_wait().ok()).filter(Option::is_none).count();
                    let (w, l, win) = launch.world(&args, Some(running))?;
                    world = w;
                    lines = Some(l);
                    world_in = Some(win);
                    world_down = false;
                    // Everything applied so far: the resumed world takes what it did not know.
                    for s in stamps.clone() {
                        report(&mut world_in, s).await;
                    }
                    progress_by = tokio::time::Instant::now() + Duration::from_secs_f64(args.wait_robots_s) + stall;
                } else {
                    act(f.action, &mut agents, &mut launch).await?;
                }
            }
            _ = tokio::signal::ctrl_c() => {
                interrupted = true;
                world.signal(Signal::SIGTERM);
            }
            _ = sigterm.recv() => {
                interrupted = true;
                world.signal(Signal::SIGTERM);
            }
        }
    };
    if tty && !args.quiet {
        eprintln!();
    }
    // A stopped agent cannot act on SIGTERM: continue it first.
    for p in agents.iter().flatten() {
        p.signal(Signal::SIGCONT);
    }
    let mut live_agents: Vec<Proc> = agents.into_iter().flatten().collect();
    stop_all(&mut live_agents).await;
    if let Some(r) = router.as_mut() {
        stop_all(std::slice::from_mut(r)).await;
    }

    // The world's summary is whole (its fault reports included): read, never rewritten.
    let summary_path = args.out.join(sim_world::records::write::SUMMARY);
    let summary: Option<Summary> = sim_world::records::read::read_summary(&summary_path).ok();
    let Some(summary) = summary else {
        bail!(
            "the world ended ({world_status}) without writing {}; see {}:\n{}",
            summary_path.display(),
            world.log.display(),
            tail(&world.log, world.log_from, 15)
        );
    };
    for a in &mut live_agents {
        if let Ok(Some(st)) = a.child.try_wait() {
            if !st.success() && st.code().is_some() {
                eprintln!(
                    "warning: {} exited with {st}; see {}:\n{}",
                    a.name,
                    a.log.display(),
                    tail(&a.log, a.log_from, 5)
                );
            }
        }
    }
    // A fault the run ended before (it converged early, or stalled) is reported, never dropped.
    for f in &summary.faults_not_applied {
        eprintln!(
            "warning: fault {}@{}s was not applied{}: the run ended first (at t = {:.2} s)",
            f.action.name(),
            f.at_s,
            f.robot.map(|r| format!(" (robot {r})")).unwrap_or_default(),
            summary.sim_time_s
        );
    }
    if let Some(why) = stalled {
        print_summary(&summary, &args.out);
        bail!("{why}");
    }
    print_summary(&summary, &args.out);
    Ok(if interrupted {
        ExitCode::from(130)
    } else if summary.success() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// `kill robot 2`, `kill-world`.
fn describe(f: &Fault) -> String {
    format!("{}{}", f.action.name(), f.action.robot().map(|i| format!(" robot {i}")).unwrap_or_default())
}

/// Where `mission run` keeps its processes' logs.
fn launch_logs(args: &RunArgs) -> PathBuf {
    args.out.join("logs")
}

fn unix_ms_now() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

/// SIGTERM every process, give them 3 s to close their sessions, then SIGKILL the rest.
async fn stop_all(procs: &mut [Proc]) {
    for p in procs.iter() {
        p.signal(Signal::SIGTERM);
    }
    let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
    for p in procs.iter_mut() {
        if tokio::time::timeout_at(deadline, p.child.wait()).await.is_err() {
            let _ = p.child.kill().await;
        }
    }
}

fn progress(v: &Status, tty: bool) {
    let mut line = format!(
        "t {:7.2} s  γ {:9.3e}  |e0| {:9.3e}  eθ {:9.3e}  es {:9.3e}  live {}/{}  target {}",
        v.t, v.gamma, v.e0, v.e_theta, v.e_s, v.live, v.n, v.target
    );
    if !v.no_pose.is_empty() {
        // Never reported (a robot that failed to boot), as against one that stopped.
        let ids: Vec<String> = v.no_pose.iter().map(u32::to_string).collect();
        line.push_str(&format!("  no pose: {}", ids.join(",")));
    }
    let mut err = std::io::stderr().lock();
    if tty {
        let _ = write!(err, "\r{line}\x1b[K");
    } else {
        let _ = writeln!(err, "{line}");
    }
    let _ = err.flush();
}

fn print_summary(s: &Summary, out: &Path) {
    let mode = serde_json::to_value(s.mode).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
    println!("mission {} ({}, {} robots, {mode})", s.mission, s.law, s.n);
    for t in &s.targets {
        match t.time_s {
            Some(x) => println!("  target {}: reached at t = {x:.2} s", t.index),
            None => println!("  target {}: NOT reached", t.index),
        }
    }
    let fe = &s.final_errors;
    println!(
        "  final: γ = {:.3e}, |e0| = {:.3e}, eθ = {:.3e}, es = {:.3e}, live robots {}",
        fe.gamma,
        fe.e0,
        fe.e_theta,
        fe.e_s,
        s.final_live.len()
    );
    if let Some(c) = s.bodies_line() {
        println!("  bodies: {c}");
    }
    let m = &s.messages.counters;
    println!(
        "  world messages: sent {}, received {}, dropped {}, delayed {}",
        m.sent, m.received, m.dropped, m.delayed
    );
    if let Some(l) = &s.loop_latency_ms {
        let ms = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
        println!("  loop latency: p50 {} ms, p99 {} ms ({} samples)", ms(l.p50), ms(l.p99), l.samples);
    }
    for f in &s.faults {
        println!("  {}", f.line());
    }
    for o in &s.outages {
        println!("  world outage: ≤ {} s, resumed at tick {}", o.duration_s, o.resumed_at_k);
    }
    if s.interrupted {
        println!("  interrupted");
    }
    println!("  records: {}", out.display());
}

/// The last `lines` lines of `path` from byte `from` on (a process's own part of its log).
fn tail(path: &Path, from: u64, lines: usize) -> String {
    let bytes = std::fs::read(path).unwrap_or_default();
    let text = String::from_utf8_lossy(bytes.get(from as usize..).unwrap_or_default());
    let v: Vec<&str> = text.lines().collect();
    v[v.len().saturating_sub(lines)..].join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An error shows a process's own lines, not an earlier run's into the same directory.
    #[test]
    fn a_tail_starts_where_the_process_began_its_log() {
        let dir = std::env::temp_dir().join(format!("deformo-tail-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("world.log");
        std::fs::write(&log, "an earlier run\nits error\n").unwrap();
        let from = std::fs::metadata(&log).unwrap().len();
        let mut f = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
        f.write_all(b"this run\nits error\n").unwrap();
        assert_eq!(tail(&log, from, 15), "this run\nits error");
        assert_eq!(tail(&log, 0, 3), "its error\nthis run\nits error");
        assert_eq!(tail(&dir.join("none.log"), 5, 3), "");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
