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
use mission::{Dim, Gains, Law, Mission, MissionBuilder, SpecError, TargetKeys, Vec3, WorldSpec};
use serde_json::json;
use sim_world::summary::Summary;

use crate::procstat::{per_tick, sample_team, strace_counts, PerTick, ProcSample};
use crate::progress::{Plain, Progress};

/// Options of `mission bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Directory for the runs and `bench.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Team sizes to run (default 6,20; with --simulate 100,1000,3000).
    #[arg(long, value_delimiter = ',')]
    pub sizes: Option<Vec<usize>>,
    /// Seconds each team runs (default 15; with --simulate 10).
    #[arg(long)]
    pub seconds: Option<f64>,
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
    /// Run each team size both in open mode and in secure mode (`mission run --secure`:
    /// mutual TLS and the access rules), alternated `--rounds` times, to compare the two
    /// side by side.
    #[arg(long)]
    pub secure: bool,
    /// Run each team size both with sim-world's robots on the team's keys and as a simulated
    /// ROS 2 fleet (`[robots] kind = "ros2"`, issue 22: odometry out and twists in on
    /// rmw_zenoh's keys, the agents on their own clock), alternated, `--rounds` pairs.
    #[arg(long, conflicts_with = "secure")]
    pub ros2: bool,
    /// With --secure or --ros2: how many pairs per team size; with --simulate: how many rounds
    /// of every way of running a size (the table gives the median).
    #[arg(long, default_value_t = 2)]
    pub rounds: usize,
    /// Instead: how `mission simulate` scales with the team (issue 35) — a ring of each size,
    /// as the closed form and as the nodes with each `--threads` count, as separate processes:
    /// wall time, ticks per second, peak memory, the scaling exponent, and where a tick's
    /// time goes at 1 000 robots.
    #[arg(long, conflicts_with_all = ["secure", "ros2", "faults", "strace"])]
    pub simulate: bool,
    /// With --simulate: the thread counts to run the nodes with.
    #[arg(long, value_delimiter = ',', default_values_t = [1usize, 2])]
    pub threads: Vec<usize>,
    /// With --simulate: also run the nodes with this older `mission` binary, alternated with
    /// this one (the "before" of a change; its records must be the same byte for byte).
    #[arg(long, value_name = "BINARY", requires = "simulate")]
    pub baseline: Option<PathBuf>,
    /// Profiling mode: count every system call of one agent (agent 0) with `strace -c -f`
    /// over the middle of each run (strace slows it: the latencies of that run are not a
    /// measurement).
    #[arg(long)]
    pub strace: bool,
}

fn exe_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the mission binary")?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// A ring of `n` robots at `rate_hz`, started off its shape, in `world` (its duration long
/// enough to be measured).
pub(crate) fn ring_mission(name: &str, n: usize, world: WorldSpec, rate_hz: f64) -> Result<Mission, SpecError> {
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
        .world(world)
        .build()
}

/// The raw round trip between two `deformo-zping` processes: peer to peer, or (`via_router`)
/// both Zenoh clients of one `deformo-router`, as the world and the agents of `mission run`'s
/// default topology are — the floor of a loop that crosses the router on the way out and back.
fn raw_round_trip(dir: &Path, out: &Path, pings: usize, via_router: bool) -> anyhow::Result<serde_json::Value> {
    let zping = dir.join("deformo-zping");
    let ports = crate::run::free_ports(3)?;
    let key = format!("deformo/zping-{}-{via_router}", std::process::id());
    let tag = if via_router { "-router" } else { "" };
    let mut router = None;
    let link = |listen: u16, connect: Option<u16>| -> Vec<String> {
        let mut a = vec!["--no-multicast-scouting".to_string()];
        if via_router {
            a.extend(["--mode".into(), "client".into(), "--connect".into(), format!("tcp/127.0.0.1:{}", ports[2])]);
        } else {
            a.extend(["--listen".into(), format!("tcp/127.0.0.1:{listen}")]);
            if let Some(c) = connect {
                a.extend(["--connect".into(), format!("tcp/127.0.0.1:{c}")]);
            }
        }
        a
    };
    if via_router {
        let mut r = Command::new(dir.join("deformo-router"))
            .args(["--listen", &format!("tcp/127.0.0.1:{}", ports[2]), "--no-multicast-scouting"])
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(out.join("router-zping.log"))?)
            .spawn()
            .context("starting deformo-router")?;
        let mut line = String::new();
        BufReader::new(r.stdout.take().context("router stdout")?).read_line(&mut line)?;
        router = Some(r);
    }
    let mut pong = Command::new(&zping)
        .args(["--key", &key])
        .args(link(ports[0], None))
        .arg("pong")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(out.join(format!("pong{tag}.log")))?)
        .spawn()
        .with_context(|| format!("starting {}", zping.display()))?;
    let mut line = String::new();
    BufReader::new(pong.stdout.take().context("pong stdout")?).read_line(&mut line)?;
    let ping = Command::new(&zping)
        .args(["--key", &key])
        .args(link(ports[1], Some(ports[0])))
        .args(["ping", "--count", &pings.to_string()])
        .output()
        .context("running the ping")?;
    for c in std::iter::once(&mut pong).chain(router.as_mut()) {
        let _ = c.kill();
        let _ = c.wait();
    }
    if !ping.status.success() {
        bail!("ping failed: {}", String::from_utf8_lossy(&ping.stderr));
    }
    serde_json::from_slice(&ping.stdout).context("ping output")
}

/// Runs a fault mission `repeat` times; prints per fault the median and worst detection,
/// watchdog-stop and re-formation times.
fn fault_bench(dir: &Path, file: &Path, args: &BenchArgs) -> anyhow::Result<()> {
    let mut rows: std::collections::BTreeMap<(usize, String), Vec<[Option<f64>; 3]>> = Default::default();
    let progress = Progress::new(args.repeat, Plain::Lines);
    for r in 0..args.repeat {
        let out = args.out.join(format!("faults-{r}"));
        progress.start(&format!("fault run {}/{}…", r + 1, args.repeat));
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
            progress.note(&format!("warning: run {r} did not reach its target ({st})"));
        }
        for (k, f) in s.faults.iter().enumerate() {
            let name = format!("{}{}", f.action.name(), f.robot.map(|r| format!(":{r}")).unwrap_or_default());
            rows.entry((k, name)).or_default().push([f.detection_s, f.watchdog_stop_s, f.reformation_s]);
        }
        progress.done();
    }
    drop(progress);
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

/// The ring of `n` robots a team size runs: on the team's keys, or (`ros2`) as a simulated ROS
/// 2 fleet of point robots, as on the team's keys: the loop is compared, not the safety filter.
fn bench_mission(name: &str, n: usize, seconds: f64, rate_hz: f64, ros2: bool) -> Result<Mission, SpecError> {
    let mut mission = ring_mission(name, n, WorldSpec { duration_s: seconds, ..WorldSpec::default() }, rate_hz)?;
    if ros2 {
        mission.robots = Some(mission::ros2::Ros2Robots::default());
        // A ROS 2 mission must say whether its robots have bodies (issue 31): these do not.
        mission.safety_off = true;
    }
    Ok(mission)
}

/// Team sizes and a duration that can run: a bad one is the user's to fix (exit 2).
fn check_sizes(sizes: &[usize], seconds: f64) -> anyhow::Result<()> {
    if sizes.is_empty() || sizes.iter().any(|&n| n < 3) {
        return Err(crate::BadInput("--sizes: give team sizes of 3 robots or more".into()).into());
    }
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(crate::BadInput(format!("--seconds {seconds}: give a positive duration")).into());
    }
    Ok(())
}

/// The typed `summary.json` of a run directory (its one reader, `sim_world::records::read`).
fn read_summary(dir: &Path) -> anyhow::Result<Summary> {
    Ok(sim_world::records::read::read_summary(&dir.join(sim_world::records::write::SUMMARY))?)
}

/// Runs the benchmark and prints its table.
pub fn bench(args: BenchArgs) -> anyhow::Result<()> {
    if args.simulate {
        let sizes = args.sizes.clone().unwrap_or_else(|| vec![100, 1000, 3000]);
        let seconds = args.seconds.unwrap_or(10.0);
        check_sizes(&sizes, seconds)?;
        return crate::bench_sim::bench_simulate(&args, &sizes, seconds);
    }
    let sizes = args.sizes.clone().unwrap_or_else(|| vec![6, 20]);
    let seconds = args.seconds.unwrap_or(15.0);
    check_sizes(&sizes, seconds)?;
    let dir = exe_dir()?;
    if let Some(file) = &args.faults {
        std::fs::create_dir_all(&args.out)?;
        return fault_bench(&dir, file, &args);
    }
    std::fs::create_dir_all(&args.out)?;
    let mut teams = Vec::new();
    // Each run: (secure, ROS 2 fleet); pairs alternated, so that a drift of the machine's load
    // falls on both alike.
    let modes: Vec<(bool, bool)> = match (args.secure, args.ros2) {
        (true, _) => (0..args.rounds.max(1)).flat_map(|_| [(false, false), (true, false)]).collect(),
        (_, true) => (0..args.rounds.max(1)).flat_map(|_| [(false, false), (false, true)]).collect(),
        _ => vec![(false, false)],
    };
    let runs: Vec<(usize, usize, (bool, bool))> =
        sizes.iter().flat_map(|&n| modes.iter().enumerate().map(move |(k, &m)| (n, k, m))).collect();
    // Two raw round trips, then the teams.
    let progress = Progress::new(2 + runs.len(), Plain::Lines);
    progress.start(&format!("raw zenoh round trip ({} pings)…", args.pings));
    let raw = raw_round_trip(&dir, &args.out, args.pings, false)?;
    progress.done();
    progress.start(&format!("raw zenoh round trip through a router ({} pings)…", args.pings));
    let raw_router = raw_round_trip(&dir, &args.out, args.pings, true)?;
    progress.done();
    for (n, k, (secure, ros2)) in runs {
        let name = format!("bench{n}-{}", std::process::id());
        let file = args.out.join(format!("{name}{}.toml", if ros2 { "-ros2" } else { "" }));
        // A bad team size or duration is the user's to fix.
        let mission =
            bench_mission(&name, n, seconds, args.rate_hz, ros2).map_err(|e| crate::BadInput(e.to_string()))?;
        std::fs::write(&file, mission.to_toml()).with_context(|| format!("writing {}", file.display()))?;
        let tag = match (args.secure, args.ros2) {
            (true, _) => format!("n{n}-{}-{k}", if secure { "secure" } else { "open" }),
            (_, true) => format!("n{n}-{}-{k}", if ros2 { "ros2" } else { "sim" }),
            _ => format!("n{n}"),
        };
        let run_dir = args.out.join(&tag);
        progress.start(&format!(
            "team of {n} agents at {} Hz for {} s ({}{})…",
            args.rate_hz,
            seconds,
            topology_name(args.topology),
            if secure {
                ", secure"
            } else if ros2 {
                ", ROS 2 fleet"
            } else {
                ""
            }
        ));
        let mut child = Command::new(dir.join("mission"))
            .arg("run")
            .arg(&file)
            .arg("--out")
            .arg(&run_dir)
            .args(["--full-duration", "-q", "--topology"])
            .arg(topology_name(args.topology))
            .args(args.auto_ids.then_some("--auto-ids"))
            .args(secure.then_some("--secure"))
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(args.out.join(format!("run-{tag}.log")))?)
            .spawn()?;
        // The processes are sampled every second; the team steps during the last `seconds` of
        // the run, and its middle (from 80 % to 20 % before the end) is what is reported.
        let run_pid = child.id();
        let mut samples: Vec<(Instant, Vec<ProcSample>)> = Vec::new();
        let mut straced = None;
        let started = Instant::now();
        let status = loop {
            if let Some(st) = child.try_wait()? {
                break st;
            }
            let now = sample_team(&name, run_pid);
            // Profiling: once the team steps (past its startup, a third of the way in), one
            // agent's system calls for a third of the run.
            if args.strace && straced.is_none() && started.elapsed().as_secs_f64() > seconds / 3.0 {
                if let Some(a) = now.iter().find(|p| p.role == "agent") {
                    let secs = seconds / 3.0;
                    let file = args.out.join(format!("strace-{tag}.txt"));
                    straced = Some(strace_counts(a.pid, secs, &file).map(|c| (c, secs)));
                }
            }
            samples.push((Instant::now(), now));
            std::thread::park_timeout(Duration::from_secs(1));
        };
        let end = Instant::now();
        let s = read_summary(&run_dir)?;
        if !status.success() {
            progress.note(&format!(
                "warning: the team of {n} did not reach its target ({status}); see {}",
                run_dir.display()
            ));
        }
        let window = |from: f64| end.checked_sub(Duration::from_secs_f64(from * seconds));
        let a = window(0.8).and_then(|t| samples.iter().find(|(at, _)| *at >= t));
        let b = window(0.2).and_then(|t| samples.iter().rev().find(|(at, _)| *at <= t));
        let procs = b.map(|(_, v)| v.clone()).unwrap_or_default();
        let costs = match (a, b) {
            (Some((ta, va)), Some((tb, vb))) if tb > ta => per_tick(va, vb, (*tb - *ta).as_secs_f64(), args.rate_hz),
            _ => Vec::new(),
        };
        let of = |role: &str| -> Vec<ProcSample> { procs.iter().filter(|p| p.role == role).cloned().collect() };
        let cost_of =
            |role: &str| -> Vec<PerTick> { costs.iter().filter(|(r, _)| *r == role).map(|(_, c)| *c).collect() };
        let agent_cpu: Vec<f64> = cost_of("agent").iter().map(|c| c.cpu_percent).collect();
        let role_cpu = |role: &str| cost_of(role).first().map(|c| c.cpu_percent);
        // Per process kind and control tick: the median process's CPU time, context switches
        // and read/write system calls.
        let kind = |role: &str| {
            let c = cost_of(role);
            json!({
                "processes": c.len(),
                "cpu_us_per_tick": median(&c.iter().map(|x| x.cpu_us).collect::<Vec<_>>()),
                "switches_per_tick": median(&c.iter().map(|x| x.switches).collect::<Vec<_>>()),
                "rw_syscalls_per_tick": median(&c.iter().map(|x| x.rw_syscalls).collect::<Vec<_>>()),
                "threads": of(role).iter().map(|p| p.threads).max(),
            })
        };
        let per_tick_json = json!({ "agent": kind("agent"), "world": kind("world"), "router": kind("router") });
        let strace_json = match &straced {
            Some(Some(((total, top), secs))) => json!({
                "agent_syscalls_per_tick": *total as f64 / (secs * args.rate_hz),
                "top": top.iter().map(|(n, c)| json!({ "syscall": n, "per_tick": *c as f64 / (secs * args.rate_hz) })).collect::<Vec<_>>(),
            }),
            Some(None) => json!("strace failed (is it installed, with ptrace rights?)"),
            None => serde_json::Value::Null,
        };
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
        let us_per_msg = match (median(&agent_cpu), median(&recv_per_s)) {
            (Some(c), Some(r)) if r > 0.0 => Some(c / 100.0 / r * 1e6),
            _ => None,
        };
        teams.push(json!({
            "n": n,
            "rate_hz": args.rate_hz,
            "topology": topology_name(args.topology),
            "secure": secure,
            "ros2": ros2,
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
                "cpu_percent_median": median(&agent_cpu),
                "cpu_percent_max": agent_cpu.iter().copied().reduce(f64::max),
                "threads_max": agents.iter().map(|p| p.threads).max(),
                "rss_kb_median": median(&agents.iter().map(|p| p.rss_kb).collect::<Vec<_>>()),
                "rss_kb_max": agents.iter().map(|p| p.rss_kb).max(),
                "received_per_s_median": median(&recv_per_s),
                "cpu_us_per_received_message": us_per_msg,
            },
            "world": { "cpu_percent": role_cpu("world"), "threads": world.first().map(|p| p.threads), "rss_kb": world.first().map(|p| p.rss_kb) },
            "router": { "cpu_percent": role_cpu("router"), "threads": router.first().map(|p| p.threads), "rss_kb": router.first().map(|p| p.rss_kb) },
            "messages": counters,
            "per_tick": per_tick_json,
            "strace": strace_json,
        }));
        progress.done();
    }
    drop(progress);
    let report = json!({ "raw_zenoh_round_trip": raw, "raw_zenoh_round_trip_via_router": raw_router, "teams": teams });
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
    let q50 = raw_router["p50_ms"].as_f64().unwrap_or(f64::NAN);
    let q99 = raw_router["p99_ms"].as_f64().unwrap_or(f64::NAN);
    writeln!(
        o,
        "| raw zenoh round trip through a router | {q50:.3} | {q99:.3} | {:.1} | {:.1} | – | – | – | – | – | – |",
        q50 / rp50,
        q99 / rp99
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
            "| N = {} at {} Hz ({}{}) | {p50:.3} | {p99:.3} | {:.1} | {:.1} | {} / {} | {} | {} | {} | {} | {} |",
            t["n"],
            t["rate_hz"],
            t["topology"].as_str().unwrap_or(""),
            if t["secure"] == true {
                ", secure"
            } else if t["ros2"] == true {
                ", ROS 2 fleet"
            } else {
                ""
            },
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
    // Issue 24's breakdown: what each kind of process spends per control tick.
    writeln!(o)?;
    writeln!(o, "| N | process | CPU µs / tick | context switches / tick | read+write syscalls / tick | threads | all syscalls / tick (strace, one agent) |")?;
    writeln!(o, "|---|---|---|---|---|---|---|")?;
    for t in &teams {
        for role in ["agent", "world", "router"] {
            let k = &t["per_tick"][role];
            if k["processes"].as_u64().unwrap_or(0) == 0 {
                continue;
            }
            let f = |v: &serde_json::Value, d: usize| v.as_f64().map(|x| format!("{x:.d$}")).unwrap_or("–".into());
            let st = &t["strace"];
            let all = if role == "agent" {
                match st["agent_syscalls_per_tick"].as_f64() {
                    Some(x) => {
                        let top: Vec<String> = st["top"]
                            .as_array()
                            .into_iter()
                            .flatten()
                            .map(|e| {
                                format!(
                                    "{} {:.1}",
                                    e["syscall"].as_str().unwrap_or("?"),
                                    e["per_tick"].as_f64().unwrap_or(0.0)
                                )
                            })
                            .collect();
                        format!("{x:.1} ({})", top.join(", "))
                    }
                    None => st.as_str().unwrap_or("–").to_string(),
                }
            } else {
                "–".into()
            };
            writeln!(
                o,
                "| {} | {role} | {} | {} | {} | {} | {all} |",
                t["n"],
                f(&k["cpu_us_per_tick"], 0),
                f(&k["switches_per_tick"], 1),
                f(&k["rw_syscalls_per_tick"], 1),
                k["threads"],
            )?;
        }
    }
    Ok(())
}

/// The median (the upper one of an even count) of `xs`.
fn median<T: Copy + PartialOrd>(xs: &[T]) -> Option<T> {
    let mut v = xs.to_vec();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    v.get(v.len() / 2).copied()
}

fn topology_name(t: crate::run::Topology) -> &'static str {
    match t {
        crate::run::Topology::Router => "router",
        crate::run::Topology::Mesh => "mesh",
    }
}

#[cfg(test)]
mod tests {
    /// Every team `mission bench` runs is a mission `mission run` takes, `--ros2`'s too: it was
    /// refused, and the benchmark failed, once ROS 2 missions had to say whether their robots
    /// have bodies (issue 31).
    #[test]
    fn every_team_the_bench_runs_is_a_mission_the_runner_takes() {
        for ros2 in [false, true] {
            let m = super::bench_mission("bench6", 6, 15.0, 100.0, ros2).unwrap();
            let back =
                mission::Mission::parse("bench6.toml", &m.to_toml()).unwrap_or_else(|e| panic!("ros2 {ros2}: {e}"));
            assert_eq!(back.robots.is_some(), ros2);
            assert_eq!(back.runner_refusal(false, false), None);
        }
    }
}
