//! `mission bench`: the runtime's control-loop latency against the raw Zenoh round trip, in one
//! run on one machine, plus each process's resident memory.
//!
//! (a) `deformo-zping`: two processes exchange a position-sized message (a wire `Pose`) over
//!     Zenoh on loopback; the round trip is the floor any networked control loop pays.
//! (b) `mission run` with N agents at 100 Hz: the world timestamps each sensing publication and
//!     each command computed from it (the command carries the sensing tick).
//! The ratio (b)/(a) is what the runtime adds: decoding, the agent's control step, the command's
//! way back, and the scheduling of 2 + N processes on a shared machine.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use mission::{Dim, Gains, Law, Mission, MissionBuilder, SpecError, TargetKeys, Vec3};
use serde_json::json;
use sim_world::summary::Summary;

/// Options of `mission bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Directory for the runs and `bench.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Team sizes to run.
    #[arg(long, value_delimiter = ',', default_values_t = [6usize, 20])]
    pub sizes: Vec<usize>,
    /// Seconds each team runs.
    #[arg(long, default_value_t = 15.0)]
    pub seconds: f64,
    /// Control rate of the teams (Hz).
    #[arg(long, default_value_t = 100.0)]
    pub rate_hz: f64,
    /// How `mission run` links the processes (router: the default; mesh: every peer to every
    /// peer).
    #[arg(long, value_enum, default_value_t = crate::run::Topology::Router)]
    pub topology: crate::run::Topology,
    /// Start the agents with `--id auto` (the startup then includes claiming the ids).
    #[arg(long)]
    pub auto_ids: bool,
    /// Round trips of the raw Zenoh baseline.
    #[arg(long, default_value_t = 2000)]
    pub pings: usize,
    /// Instead: run this mission (with its `[[fault]]` list) `--repeat` times and report the
    /// median detection and re-formation time of each fault kind.
    #[arg(long, value_name = "FILE")]
    pub faults: Option<PathBuf>,
    /// Runs of the fault mission.
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
}

fn exe_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the mission binary")?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// A ring of `n` robots at 100 Hz, started off its shape, long enough to be measured.
fn ring_mission(name: &str, n: usize, seconds: f64, rate_hz: f64) -> Result<Mission, SpecError> {
    let ring = |r: f64, phase: f64| -> Vec<Vec3> {
        (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64 + phase;
                Vec3::new(r * a.cos(), r * a.sin(), 0.0)
            })
            .collect()
    };
    MissionBuilder::new(name, Dim::D2, Law::Decoupled)
        .shape(&ring(1.0, 0.0))
        .start(&ring(1.6, 0.3))
        .target(TargetKeys::new(Vec3::new(3.0, 1.0, 0.0), 40.0, 1.2))
        .gains(Gains { alpha_g: 2.0, ..Gains::default() })
        .rate_hz(rate_hz)
        .duration_s(seconds)
        .build()
}

/// One look at a process of the team in /proc.
#[derive(Clone, Debug)]
struct ProcSample {
    pid: u32,
    role: &'static str,
    /// User + system CPU time so far, in clock ticks.
    cpu_ticks: u64,
    threads: u64,
    rss_kb: u64,
}

/// Every process of the run whose command line mentions `needle` (the team's name), by role.
fn sample_team(needle: &str) -> Vec<ProcSample> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else { return out };
    for e in dir.flatten() {
        let p = e.path();
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse().ok()) else { continue };
        let Ok(cmd) = std::fs::read(p.join("cmdline")) else { continue };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if !cmd.contains(needle) {
            continue;
        }
        let role = if cmd.contains("--team") {
            "agent"
        } else if cmd.contains("--status") {
            "world"
        } else {
            continue;
        };
        let status = std::fs::read_to_string(p.join("status")).unwrap_or_default();
        let field = |name: &str| -> Option<u64> {
            status
                .lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|x| x.parse().ok())
        };
        // /proc/PID/stat: fields 14 and 15 (utime, stime) follow the parenthesised command.
        let stat = std::fs::read_to_string(p.join("stat")).unwrap_or_default();
        let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
        let f: Vec<u64> = rest.split_whitespace().map(|x| x.parse().unwrap_or(0)).collect();
        let cpu_ticks = f.get(11).copied().unwrap_or(0) + f.get(12).copied().unwrap_or(0);
        if let (Some(threads), Some(rss_kb)) = (field("Threads:"), field("VmRSS:")) {
            out.push(ProcSample { pid, role, cpu_ticks, threads, rss_kb });
        }
    }
    out
}

/// The router of a run (its command line names no team): the one child of `mission run`
/// named deformo-router.
fn sample_router(run_pid: u32) -> Option<ProcSample> {
    let dir = std::fs::read_dir("/proc").ok()?;
    for e in dir.flatten() {
        let p = e.path();
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        let stat = std::fs::read_to_string(p.join("stat")).unwrap_or_default();
        if !stat.contains("(deformo-router)") {
            continue;
        }
        let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
        let f: Vec<u64> = rest.split_whitespace().map(|x| x.parse().unwrap_or(0)).collect();
        if f.get(1).copied() != Some(run_pid as u64) {
            continue;
        }
        let status = std::fs::read_to_string(p.join("status")).unwrap_or_default();
        let field = |name: &str| -> u64 {
            status
                .lines()
                .find(|l| l.starts_with(name))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|x| x.parse().ok())
                .unwrap_or(0)
        };
        return Some(ProcSample {
            pid,
            role: "router",
            cpu_ticks: f.get(11).copied().unwrap_or(0) + f.get(12).copied().unwrap_or(0),
            threads: field("Threads:"),
            rss_kb: field("VmRSS:"),
        });
    }
    None
}

/// CPU use (% of one core) of each process between two samples `secs` apart.
fn cpu_percent(a: &[ProcSample], b: &[ProcSample], secs: f64) -> Vec<(&'static str, f64)> {
    let tck = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK).ok().flatten().unwrap_or(100) as f64;
    b.iter()
        .filter_map(|y| {
            let x = a.iter().find(|x| x.pid == y.pid)?;
            Some((y.role, (y.cpu_ticks.saturating_sub(x.cpu_ticks)) as f64 / tck / secs * 100.0))
        })
        .collect()
}

fn raw_round_trip(dir: &Path, out: &Path, pings: usize) -> anyhow::Result<serde_json::Value> {
    let zping = dir.join("deformo-zping");
    let ports = crate::run::free_ports(2)?;
    let key = format!("deformo/zping-{}", std::process::id());
    let mut pong = Command::new(&zping)
        .args(["--key", &key, "--listen", &format!("tcp/127.0.0.1:{}", ports[0]), "--no-multicast-scouting", "pong"])
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(out.join("pong.log"))?)
        .spawn()
        .with_context(|| format!("starting {}", zping.display()))?;
    let mut line = String::new();
    BufReader::new(pong.stdout.take().context("pong stdout")?).read_line(&mut line)?;
    let ping = Command::new(&zping)
        .args(["--key", &key, "--listen", &format!("tcp/127.0.0.1:{}", ports[1])])
        .args(["--connect", &format!("tcp/127.0.0.1:{}", ports[0]), "--no-multicast-scouting"])
        .args(["ping", "--count", &pings.to_string()])
        .output()
        .context("running the ping")?;
    let _ = pong.kill();
    let _ = pong.wait();
    if !ping.status.success() {
        bail!("ping failed: {}", String::from_utf8_lossy(&ping.stderr));
    }
    serde_json::from_slice(&ping.stdout).context("ping output")
}

/// Runs a fault mission `repeat` times; prints per fault the median and worst detection,
/// watchdog-stop and re-formation times.
fn fault_bench(dir: &Path, file: &Path, args: &BenchArgs) -> anyhow::Result<()> {
    let mut rows: std::collections::BTreeMap<(usize, String), Vec<[Option<f64>; 3]>> = Default::default();
    for r in 0..args.repeat {
        let out = args.out.join(format!("faults-{r}"));
        eprintln!("fault run {}/{}…", r + 1, args.repeat);
        let st = Command::new(dir.join("mission"))
            .arg("run")
            .arg(file)
            .arg("--out")
            .arg(&out)
            .args(["--full-duration", "-q"])
            .stdout(Stdio::null())
            .status()?;
        let s = read_summary(&out)?;
        if !st.success() {
            eprintln!("warning: run {r} did not reach its target ({st})");
        }
        for (k, f) in s.faults.iter().enumerate() {
            let name = format!("{}{}", f.action.name(), f.robot.map(|r| format!(":{r}")).unwrap_or_default());
            rows.entry((k, name)).or_default().push([f.detection_s, f.watchdog_stop_s, f.reformation_s]);
        }
    }
    let stat = |xs: Vec<f64>| -> String {
        if xs.is_empty() {
            return "–".into();
        }
        let mut v = xs;
        v.sort_by(f64::total_cmp);
        format!("{:.3} / {:.3}", v[v.len() / 2], v[v.len() - 1])
    };
    let mut o = std::io::stdout().lock();
    writeln!(o, "| fault | runs | detection median / max (s) | watchdog stop median / max (s) | re-formation median / max (s) |")?;
    writeln!(o, "|---|---|---|---|---|")?;
    for ((_, name), v) in rows {
        let col = |c: usize| stat(v.iter().filter_map(|r| r[c]).collect());
        writeln!(o, "| {name} | {} | {} | {} | {} |", v.len(), col(0), col(1), col(2))?;
    }
    Ok(())
}

/// The typed `summary.json` of a run directory.
fn read_summary(dir: &Path) -> anyhow::Result<Summary> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// Runs the benchmark and prints its table.
pub fn bench(args: BenchArgs) -> anyhow::Result<()> {
    let dir = exe_dir()?;
    if let Some(file) = &args.faults {
        std::fs::create_dir_all(&args.out)?;
        return fault_bench(&dir, file, &args);
    }
    std::fs::create_dir_all(&args.out)?;
    eprintln!("raw zenoh round trip ({} pings)…", args.pings);
    let raw = raw_round_trip(&dir, &args.out, args.pings)?;
    let mut teams = Vec::new();
    for &n in &args.sizes {
        let name = format!("bench{n}-{}", std::process::id());
        let file = args.out.join(format!("{name}.toml"));
        // A bad team size or duration is the user's to fix.
        let mission = ring_mission(&name, n, args.seconds, args.rate_hz).map_err(|e| crate::BadInput(e.to_string()))?;
        std::fs::write(&file, mission.to_toml()).with_context(|| format!("writing {}", file.display()))?;
        let run_dir = args.out.join(format!("n{n}"));
        eprintln!(
            "team of {n} agents at {} Hz for {} s ({})…",
            args.rate_hz,
            args.seconds,
            topology_name(args.topology)
        );
        let mut child = Command::new(dir.join("mission"))
            .arg("run")
            .arg(&file)
            .arg("--out")
            .arg(&run_dir)
            .args(["--full-duration", "-q", "--topology"])
            .arg(topology_name(args.topology))
            .args(args.auto_ids.then_some("--auto-ids"))
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(args.out.join(format!("run-n{n}.log")))?)
            .spawn()?;
        // The processes are sampled every second; the team steps during the last `seconds` of
        // the run, and its middle (from 80 % to 20 % before the end) is what is reported.
        let run_pid = child.id();
        let mut samples: Vec<(Instant, Vec<ProcSample>)> = Vec::new();
        let status = loop {
            if let Some(st) = child.try_wait()? {
                break st;
            }
            let mut v = sample_team(&name);
            v.extend(sample_router(run_pid));
            samples.push((Instant::now(), v));
            std::thread::park_timeout(Duration::from_secs(1));
        };
        let end = Instant::now();
        let s = read_summary(&run_dir)?;
        if !status.success() {
            eprintln!("warning: the team of {n} did not reach its target ({status}); see {}", run_dir.display());
        }
        let window = |from: f64| end.checked_sub(Duration::from_secs_f64(from * args.seconds));
        let a = window(0.8).and_then(|t| samples.iter().find(|(at, _)| *at >= t));
        let b = window(0.2).and_then(|t| samples.iter().rev().find(|(at, _)| *at <= t));
        let procs = b.map(|(_, v)| v.clone()).unwrap_or_default();
        let cpu = match (a, b) {
            (Some((ta, va)), Some((tb, vb))) if tb > ta => cpu_percent(va, vb, (*tb - *ta).as_secs_f64()),
            _ => Vec::new(),
        };
        let of = |role: &str| -> Vec<ProcSample> { procs.iter().filter(|p| p.role == role).cloned().collect() };
        let agent_cpu: Vec<f64> = cpu.iter().filter(|(r, _)| *r == "agent").map(|(_, c)| *c).collect();
        let role_cpu = |role: &str| cpu.iter().find(|(r, _)| *r == role).map(|(_, c)| *c);
        let agents = of("agent");
        let world = of("world");
        let router = of("router");
        let counters = s.messages.counters;
        // Messages an agent received per second of stepping (peers' poses, its sensing,
        // liveliness), from the counters each agent reports to the world.
        let recv_per_s: Vec<f64> = s
            .messages
            .agents
            .values()
            .map(|c| c.received as f64 / (s.wall_time_s - s.startup_s.unwrap_or(0.0)).max(1e-9))
            .collect();
        let us_per_msg = match (median_f(&agent_cpu), median_f(&recv_per_s)) {
            (Some(c), Some(r)) if r > 0.0 => Some(c / 100.0 / r * 1e6),
            _ => None,
        };
        teams.push(json!({
            "n": n,
            "rate_hz": args.rate_hz,
            "topology": topology_name(args.topology),
            "auto_ids": args.auto_ids,
            "converged": s.converged,
            "startup_s": s.startup_s,
            "loop_latency_ms": s.loop_latency_ms,
            "commands": {
                "sent_sensing": counters.sent,
                "received": counters.received,
                "fraction": (counters.sent > 0).then(|| counters.received as f64 / counters.sent as f64),
            },
            "agent": {
                "sampled": agents.len(),
                "cpu_percent_median": median_f(&agent_cpu),
                "cpu_percent_max": agent_cpu.iter().copied().reduce(f64::max),
                "threads_max": agents.iter().map(|p| p.threads).max(),
                "rss_kb_median": median(&agents.iter().map(|p| p.rss_kb).collect::<Vec<_>>()),
                "rss_kb_max": agents.iter().map(|p| p.rss_kb).max(),
                "received_per_s_median": median_f(&recv_per_s),
                "cpu_us_per_received_message": us_per_msg,
            },
            "world": { "cpu_percent": role_cpu("world"), "threads": world.first().map(|p| p.threads), "rss_kb": world.first().map(|p| p.rss_kb) },
            "router": { "cpu_percent": role_cpu("router"), "threads": router.first().map(|p| p.threads), "rss_kb": router.first().map(|p| p.rss_kb) },
            "messages": counters,
        }));
    }
    let report = json!({ "raw_zenoh_round_trip": raw, "teams": teams });
    std::fs::write(args.out.join("bench.json"), serde_json::to_string_pretty(&report)? + "\n")?;
    let mut o = std::io::stdout().lock();
    let rp50 = raw["p50_ms"].as_f64().unwrap_or(f64::NAN);
    let rp99 = raw["p99_ms"].as_f64().unwrap_or(f64::NAN);
    writeln!(o, "| what | p50 (ms) | p99 (ms) | p50 / raw | p99 / raw | commands received / sent | agent CPU % (median) | agent threads | agent RSS (MB) | agent CPU per received msg (µs) | startup (s) |")?;
    writeln!(o, "|---|---|---|---|---|---|---|---|---|---|---|")?;
    writeln!(
        o,
        "| raw zenoh round trip, {} B | {rp50:.3} | {rp99:.3} | 1 | 1 | – | – | – | – | – | – |",
        raw["payload_bytes"]
    )?;
    for t in &teams {
        let l = &t["loop_latency_ms"];
        let (p50, p99) = (l["p50"].as_f64().unwrap_or(f64::NAN), l["p99"].as_f64().unwrap_or(f64::NAN));
        let f =
            |v: &serde_json::Value, digits: usize| v.as_f64().map(|x| format!("{x:.digits$}")).unwrap_or("–".into());
        let mb = |v: &serde_json::Value| v.as_u64().map(|k| format!("{:.1}", k as f64 / 1024.0)).unwrap_or("–".into());
        let a = &t["agent"];
        writeln!(
            o,
            "| N = {} at {} Hz ({}) | {p50:.3} | {p99:.3} | {:.1} | {:.1} | {} / {} | {} | {} | {} | {} | {} |",
            t["n"],
            t["rate_hz"],
            t["topology"].as_str().unwrap_or(""),
            p50 / rp50,
            p99 / rp99,
            t["commands"]["received"],
            t["commands"]["sent_sensing"],
            f(&a["cpu_percent_median"], 1),
            a["threads_max"],
            mb(&a["rss_kb_median"]),
            f(&a["cpu_us_per_received_message"], 1),
            f(&t["startup_s"], 2),
        )?;
    }
    Ok(())
}

fn median_f(xs: &[f64]) -> Option<f64> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

fn median(xs: &[u64]) -> Option<u64> {
    let mut v = xs.to_vec();
    v.sort_unstable();
    v.get(v.len() / 2).copied()
}

fn topology_name(t: crate::run::Topology) -> &'static str {
    match t {
        crate::run::Topology::Router => "router",
        crate::run::Topology::Mesh => "mesh",
    }
}
