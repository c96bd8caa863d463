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
fn ring_mission(name: &str, n: usize, seconds: f64) -> Result<Mission, SpecError> {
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
        .rate_hz(100.0)
        .duration_s(seconds)
        .build()
}

/// Resident memory (kB) of every process whose command line mentions `needle`, by role.
fn rss_by_role(needle: &str) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else { return out };
    for e in dir.flatten() {
        let p = e.path();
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
        if let Some(kb) = status
            .lines()
            .find(|l| l.starts_with("VmRSS:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|x| x.parse().ok())
        {
            out.push((role.to_string(), kb));
        }
    }
    out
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
        let mission = ring_mission(&name, n, args.seconds).map_err(|e| crate::BadInput(e.to_string()))?;
        std::fs::write(&file, mission.to_toml()).with_context(|| format!("writing {}", file.display()))?;
        let run_dir = args.out.join(format!("n{n}"));
        eprintln!("team of {n} agents for {} s…", args.seconds);
        let mut child = Command::new(dir.join("mission"))
            .arg("run")
            .arg(&file)
            .arg("--out")
            .arg(&run_dir)
            .args(["--full-duration", "-q"])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(args.out.join(format!("run-n{n}.log")))?)
            .spawn()?;
        // Memory is sampled half way through, when the team is up and moving.
        let started = Instant::now();
        let mut rss = Vec::new();
        while child.try_wait()?.is_none() {
            if rss.is_empty() && started.elapsed() > Duration::from_secs_f64(args.seconds / 2.0 + 2.0) {
                rss = rss_by_role(&name);
            }
            std::thread::park_timeout(Duration::from_millis(100));
        }
        let s = read_summary(&run_dir)?;
        let agents: Vec<u64> = rss.iter().filter(|(r, _)| r == "agent").map(|(_, k)| *k).collect();
        let world: Vec<u64> = rss.iter().filter(|(r, _)| r == "world").map(|(_, k)| *k).collect();
        teams.push(json!({
            "n": n,
            "loop_latency_ms": s.loop_latency_ms,
            "rss_kb": {
                "world": world.first(),
                "agent_median": median(&agents),
                "agent_max": agents.iter().max(),
                "agents_sampled": agents.len(),
            },
            "messages": s.messages.counters,
        }));
    }
    let report = json!({ "raw_zenoh_round_trip": raw, "teams": teams });
    std::fs::write(args.out.join("bench.json"), serde_json::to_string_pretty(&report)? + "\n")?;
    let mut o = std::io::stdout().lock();
    let rp50 = raw["p50_ms"].as_f64().unwrap_or(f64::NAN);
    let rp99 = raw["p99_ms"].as_f64().unwrap_or(f64::NAN);
    writeln!(o, "| what | p50 (ms) | p99 (ms) | p50 ratio | p99 ratio | RSS world / agent median (MB) |")?;
    writeln!(o, "|---|---|---|---|---|---|")?;
    writeln!(o, "| raw zenoh round trip, {} B | {rp50:.3} | {rp99:.3} | 1 | 1 | – |", raw["payload_bytes"])?;
    for t in &teams {
        let l = &t["loop_latency_ms"];
        let (p50, p99) = (l["p50"].as_f64().unwrap_or(f64::NAN), l["p99"].as_f64().unwrap_or(f64::NAN));
        let mb = |v: &serde_json::Value| v.as_u64().map(|k| format!("{:.1}", k as f64 / 1024.0)).unwrap_or("-".into());
        writeln!(
            o,
            "| runtime loop, N = {} at 100 Hz | {p50:.3} | {p99:.3} | {:.1} | {:.1} | {} / {} |",
            t["n"],
            p50 / rp50,
            p99 / rp99,
            mb(&t["rss_kb"]["world"]),
            mb(&t["rss_kb"]["agent_median"])
        )?;
    }
    Ok(())
}

fn median(xs: &[u64]) -> Option<u64> {
    let mut v = xs.to_vec();
    v.sort_unstable();
    v.get(v.len() / 2).copied()
}
