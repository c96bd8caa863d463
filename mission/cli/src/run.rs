//! `mission run`: the main job in one command. Starts one `sim-world` and N `agent` processes
//! on this machine, each a real Zenoh peer on its own loopback port, shows a live progress
//! line, and stops them all at the end or on Ctrl-C.
//!
//! No orphans, ever: children are killed when their handle drops (`kill_on_drop`), are stopped
//! by pid with SIGTERM (then SIGKILL after a grace period) at the end, and watch their parent
//! (`--exit-with-parent`) so that even a SIGKILLed `mission run` leaves nothing behind.

use std::io::{IsTerminal, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use mission::Mission;
use nix::sys::signal::{self, Signal};
use nix::unistd::Pid;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};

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
    /// Keep running for the mission's whole duration even after every target is reached.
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
}

/// A child process with its role, for messages.
struct Proc {
    name: String,
    child: Child,
    log: PathBuf,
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
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(run_async(args, mission))
}

async fn run_async(args: RunArgs, mission: Mission) -> anyhow::Result<ExitCode> {
    let n = mission.n();
    let dir = bin_dir(&args)?;
    let world_bin = binary(&dir, "sim-world")?;
    let agent_bin = binary(&dir, "agent")?;
    let logs = args.out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let ports: Vec<u16> = match args.base_port {
        Some(p) => (0..=n as u16).map(|i| p.saturating_add(i)).collect(),
        None => free_ports(n + 1)?,
    };
    let world_ep = format!("tcp/127.0.0.1:{}", ports[0]);

    // The world first, so agents find it at once (they would wait for it anyway).
    let mut world_cmd = Command::new(&world_bin);
    world_cmd.arg(&args.file).arg("--out").arg(&args.out).args([
        "--listen",
        &world_ep,
        "--no-multicast-scouting",
        "--status",
        "--exit-with-parent",
    ]);
    if args.lockstep {
        world_cmd.arg("--lockstep");
    }
    if args.full_duration {
        world_cmd.arg("--full-duration");
    }
    let world_log = logs.join("world.log");
    world_cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&world_log).context("creating world.log")?)
        .kill_on_drop(true);
    let mut world = Proc {
        name: "sim-world".into(),
        child: world_cmd.spawn().with_context(|| format!("starting {}", world_bin.display()))?,
        log: world_log,
    };
    let mut agents = Vec::with_capacity(n);
    for i in 0..n {
        let log = logs.join(format!("agent-{i}.log"));
        let file = std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let child = Command::new(&agent_bin)
            .args(["--team", &mission.name, "--id", &i.to_string()])
            .args(["--connect", &world_ep])
            .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[i + 1])])
            .args(["--no-multicast-scouting", "--exit-with-parent"])
            .stdin(Stdio::null())
            .stdout(file.try_clone()?)
            .stderr(file)
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("starting {}", agent_bin.display()))?;
        agents.push(Proc { name: format!("agent {i}"), child, log });
    }

    let stdout = world.child.stdout.take().context("world stdout")?;
    let mut lines = BufReader::new(stdout).lines();
    let tty = std::io::stderr().is_terminal();
    let mut last_print = Instant::now() - Duration::from_secs(10);
    let mut interrupted = false;
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let world_status = loop {
        tokio::select! {
            line = lines.next_line() => match line {
                Ok(Some(l)) => {
                    if let Some(json) = l.strip_prefix("STATUS ") {
                        if !args.quiet && (tty || last_print.elapsed() >= Duration::from_secs(2)) {
                            progress(json, tty);
                            last_print = Instant::now();
                        }
                    }
                }
                // The world closed its stdout: it is ending.
                _ => break world.child.wait().await?,
            },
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
    stop_all(&mut agents).await;

    let summary_path = args.out.join("summary.json");
    let summary: Option<serde_json::Value> =
        std::fs::read_to_string(&summary_path).ok().and_then(|s| serde_json::from_str(&s).ok());
    let Some(summary) = summary else {
        bail!(
            "the world ended ({world_status}) without writing {}; see {}:\n{}",
            summary_path.display(),
            world.log.display(),
            tail(&world.log, 15)
        );
    };
    for a in &mut agents {
        if let Ok(Some(st)) = a.child.try_wait() {
            if !st.success() && st.code().is_some() {
                eprintln!("warning: {} exited with {st}; see {}:\n{}", a.name, a.log.display(), tail(&a.log, 5));
            }
        }
    }
    print_summary(&summary, &args.out);
    let converged = summary["converged"].as_bool().unwrap_or(false);
    Ok(if interrupted {
        ExitCode::from(130)
    } else if converged {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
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

fn progress(json: &str, tty: bool) {
    let Ok(v) = serde_json::from_str::<serde_json::Value>(json) else { return };
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let line = format!(
        "t {:7.2} s  γ {:9.3e}  |e0| {:9.3e}  eθ {:9.3e}  es {:9.3e}  live {}/{}  target {}",
        f("t"),
        f("gamma"),
        f("e0"),
        f("e_theta"),
        f("e_s"),
        v["live"],
        v["n"],
        v["target"]
    );
    let mut err = std::io::stderr().lock();
    if tty {
        let _ = write!(err, "\r{line}\x1b[K");
    } else {
        let _ = writeln!(err, "{line}");
    }
    let _ = err.flush();
}

fn print_summary(s: &serde_json::Value, out: &Path) {
    let text = |v: &serde_json::Value| v.as_str().map(str::to_string).unwrap_or_else(|| v.to_string());
    let num = |v: &serde_json::Value| v.as_f64().map(|x| format!("{x:.3e}")).unwrap_or_else(|| "-".into());
    println!("mission {} ({}, {} robots, {})", text(&s["mission"]), text(&s["law"]), s["n"], text(&s["mode"]));
    if let Some(ts) = s["targets"].as_array() {
        for t in ts {
            match t["time_s"].as_f64() {
                Some(x) => println!("  target {}: reached at t = {x:.2} s", t["index"]),
                None => println!("  target {}: NOT reached", t["index"]),
            }
        }
    }
    let fe = &s["final"];
    println!(
        "  final: γ = {}, |e0| = {}, eθ = {}, es = {}, live robots {}",
        num(&fe["gamma"]),
        num(&fe["e0"]),
        num(&fe["e_theta"]),
        num(&fe["e_s"]),
        s["final_live"].as_array().map(Vec::len).unwrap_or(0)
    );
    let m = &s["messages"]["counters"];
    println!(
        "  world messages: sent {}, received {}, dropped {}, delayed {}",
        m["sent"], m["received"], m["dropped"], m["delayed"]
    );
    let l = &s["loop_latency_ms"];
    let ms = |v: &serde_json::Value| v.as_f64().map(|x| format!("{x:.2}")).unwrap_or_else(|| "-".into());
    println!("  loop latency: p50 {} ms, p99 {} ms ({} samples)", ms(&l["p50"]), ms(&l["p99"]), l["samples"]);
    if s["interrupted"].as_bool() == Some(true) {
        println!("  interrupted");
    }
    println!("  records: {}", out.display());
}

fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let v: Vec<&str> = text.lines().collect();
    v[v.len().saturating_sub(lines)..].join("\n")
}
