//! `mission bench --simulate` (issue 35): how `mission simulate` scales with the team. For each
//! team size N, a ring of N robots, 10 s at 100 Hz, run as separate `mission simulate`
//! processes, alternated round by round so that a drift of the machine's load falls on all:
//!
//! - the closed form (an ideal world: the law's exact sampled-data system, one loop);
//! - the nodes (`sensing_noise = 0.001`: the world's and every agent's node on the team's bus),
//!   with each `--threads` count, and with a `--baseline` binary (an older `mission`) if given.
//!
//! Each run's wall time, ticks per second and peak resident memory (the kernel's count, from
//! wait4(2)) go in a table and `bench-simulate.json`; whether every nodes run of one size wrote
//! the same records (the threads change nothing; a baseline must agree byte for byte); the
//! scaling exponent of the wall time in N; and, at one size, where a tick's time goes — the
//! agents' nodes, the law alone, the world, the bus, the records — in ns per robot pair, the
//! law being global (every agent reads all N positions: N² per tick is inherent).

use std::collections::BTreeMap;
use std::hash::Hasher;
use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{bail, Context};
use mission::law::KrickSums;
use mission::{Formation, Mission, Target, Vec3, WorldSpec};
use serde_json::json;
use sim_world::records::write::{EVENTS, METRICS, TRAJECTORY};
use sim_world::SimOptions;

use crate::bench::{ring_mission, BenchArgs};
use crate::progress::{Plain, Progress};

/// The sensing noise that makes a mission "perturbed", so that the nodes run (m).
const SENSING_NOISE: f64 = 0.001;

/// One way of running a size.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Way {
    Closed,
    Nodes { threads: usize },
    Baseline,
}

impl Way {
    fn label(&self) -> String {
        match self {
            Way::Closed => "closed form".into(),
            Way::Nodes { threads } => format!("nodes, {threads} thread{}", if *threads == 1 { "" } else { "s" }),
            Way::Baseline => "nodes, baseline".into(),
        }
    }
}

/// One measured run.
struct Run {
    wall_s: f64,
    peak_kb: u64,
    steps: u64,
    /// A digest of the records that must agree across the nodes runs of a size.
    records: u64,
}

/// A digest of a run's trajectory, metrics and events (the summary holds the wall time).
fn digest(dir: &Path) -> anyhow::Result<u64> {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for name in [TRAJECTORY, METRICS, EVENTS] {
        let path = dir.join(name);
        let Ok(mut f) = std::fs::File::open(&path) else {
            h.write_u8(0);
            continue;
        };
        let mut buf = vec![0u8; 1 << 20];
        loop {
            let got = f.read(&mut buf).with_context(|| format!("reading {}", path.display()))?;
            if got == 0 {
                break;
            }
            h.write(&buf[..got]);
        }
        h.write_u8(1);
    }
    Ok(h.finish())
}

/// Runs `cmd` to its end: its wall time and its peak resident memory in KB, exactly — the
/// kernel's own count from wait4(2)'s rusage, which std's `wait` does not give.
fn run_measured(cmd: &mut Command) -> anyhow::Result<(f64, u64)> {
    let started = Instant::now();
    let child = cmd.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().context("starting mission simulate")?;
    let pid = child.id() as libc::pid_t;
    let mut stderr = child.stderr.context("the child's stderr")?;
    // Read while it runs: a full pipe would block it.
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let mut status = 0;
    // SAFETY: zeroed is a valid `rusage` (plain integers); `pid` is our child, never waited for
    // by std (its `Child` is not waited on), and both pointers are valid for the call.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    loop {
        let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
        if r == pid {
            break;
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e).context("waiting for mission simulate");
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    let err = reader.join().unwrap_or_default();
    // Exit 0: reached; 1: ran but did not reach (a benchmark's ring does in 10 s); else failed.
    if !libc::WIFEXITED(status) || libc::WEXITSTATUS(status) > 1 {
        bail!("mission simulate failed (status {status}): {}", err.trim());
    }
    // ru_maxrss is in KB on Linux.
    Ok((wall_s, usage.ru_maxrss.max(0) as u64))
}

/// The ring of `n` robots, 10 s (`seconds`) at `rate_hz`: ideal, or with sensing noise.
fn ring(n: usize, seconds: f64, rate_hz: f64, noise: bool) -> anyhow::Result<Mission> {
    let world = WorldSpec {
        duration_s: seconds,
        sensing_noise: if noise { SENSING_NOISE } else { 0.0 },
        ..WorldSpec::default()
    };
    let name = format!("ring{n}-{}", if noise { "noise" } else { "ideal" });
    ring_mission(&name, n, world, rate_hz).map_err(|e| crate::BadInput(e.to_string()).into())
}

/// The law alone, as a tick of the team computes it: every one of the N agents takes the
/// snapshot of all N positions and its own command ([`Formation::snapshot`],
/// `Controller::command`, eqs. (18)–(22)). Seconds per tick, over `ticks`.
fn law_per_tick(m: &Mission, ticks: usize) -> anyhow::Result<f64> {
    let f = Formation::new(m.dim, &m.shape).map_err(|e| anyhow::anyhow!("the ring's shape: {e}"))?;
    let q: Vec<Vec3> = m.start.clone();
    let target: Target = m.targets.first().context("the ring has a target")?.target;
    let ctl = &m.controller;
    let mut sum = Vec3::zeros();
    let started = Instant::now();
    for _ in 0..ticks {
        for i in 0..q.len() {
            let s = f.snapshot(&q, &target);
            let ks = ctl.needs_krick_sums().then(|| KrickSums::new(&f, &s, &q));
            sum += ctl.command(&s, ks.as_ref(), i, q[i]);
        }
    }
    let per_tick = started.elapsed().as_secs_f64() / ticks as f64;
    // Used, so that the work is not optimised away.
    std::hint::black_box(sum);
    Ok(per_tick)
}

/// Seconds since the first call (the profiler's clock).
fn clock() -> f64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    START.get_or_init(Instant::now).elapsed().as_secs_f64()
}

/// Runs the benchmark and prints its table.
pub fn bench_simulate(args: &BenchArgs, sizes: &[usize], seconds: f64) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("locating the mission binary")?;
    if let Some(b) = &args.baseline {
        if !b.is_file() {
            return Err(crate::BadInput(format!("--baseline {}: no such file", b.display())).into());
        }
    }
    let mut threads = args.threads.clone();
    threads.sort_unstable();
    threads.dedup();
    if threads.is_empty() || threads.contains(&0) {
        return Err(crate::BadInput("--threads: give counts of 1 or more".into()).into());
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let mut ways = vec![Way::Closed];
    ways.extend(threads.iter().map(|&t| Way::Nodes { threads: t }));
    if args.baseline.is_some() {
        ways.push(Way::Baseline);
    }
    // The missions, as files: a baseline binary reads the same.
    let mut files = BTreeMap::new();
    for &n in sizes {
        for noise in [false, true] {
            let m = ring(n, seconds, args.rate_hz, noise)?;
            let file = args.out.join(format!("{}.toml", m.name));
            std::fs::write(&file, m.to_toml()).with_context(|| format!("writing {}", file.display()))?;
            files.insert((n, noise), file);
        }
    }
    let rounds = args.rounds.max(1);
    let total = sizes.len() * rounds * ways.len() + 1;
    let progress = Progress::new(total, Plain::Lines);
    let mut runs: BTreeMap<(usize, Way), Vec<Run>> = BTreeMap::new();
    // Round by round, every way of a size one after the other.
    for &n in sizes {
        for round in 0..rounds {
            for way in &ways {
                progress.start(&format!("{n} robots, {}, round {}…", way.label(), round + 1));
                let noise = *way != Way::Closed;
                let dir = args.out.join(format!("n{n}-{}-{round}", tag(way)));
                let mut cmd = match way {
                    Way::Baseline => Command::new(args.baseline.as_ref().expect("a baseline way has one")),
                    _ => Command::new(&exe),
                };
                cmd.arg("simulate").arg(&files[&(n, noise)]).arg("--out").arg(&dir);
                if let Way::Nodes { threads } = way {
                    cmd.arg("--threads").arg(threads.to_string());
                }
                let (wall_s, peak_kb) = run_measured(&mut cmd)?;
                let s = sim_world::records::read::read_summary(&dir.join(sim_world::records::write::SUMMARY))?;
                let records = if noise { digest(&dir)? } else { 0 };
                runs.entry((n, way.clone())).or_default().push(Run { wall_s, peak_kb, steps: s.steps, records });
                progress.done();
            }
        }
    }
    // Where the time goes, at 1 000 robots (or the largest size below), one thread.
    let at = sizes.iter().copied().filter(|&n| n <= 1000).max().unwrap_or(sizes[0]);
    progress.start(&format!("breakdown at {at} robots (one thread, profiled)…"));
    let m = ring(at, seconds, args.rate_hz, true)?;
    let dir = args.out.join(format!("n{at}-profiled"));
    let opts = SimOptions { threads: 1, ..SimOptions::default() };
    let (s, b) = sim_world::simulate_profiled(&m, Some(&dir), &opts, clock)?;
    let law_tick = law_per_tick(&m, if at >= 1000 { 3 } else { 20 })?;
    progress.done();
    drop(progress);
    report(args, sizes, &ways, &runs, at, s.steps, &b, law_tick)
}

fn tag(way: &Way) -> String {
    match way {
        Way::Closed => "closed".into(),
        Way::Nodes { threads } => format!("t{threads}"),
        Way::Baseline => "baseline".into(),
    }
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// The least-squares slope of log(wall) against log(N): the scaling exponent.
fn exponent(points: &[(usize, f64)]) -> Option<f64> {
    if points.len() < 2 {
        return None;
    }
    let xy: Vec<(f64, f64)> = points.iter().map(|&(n, w)| ((n as f64).ln(), w.ln())).collect();
    let k = xy.len() as f64;
    let (mx, my) = (xy.iter().map(|p| p.0).sum::<f64>() / k, xy.iter().map(|p| p.1).sum::<f64>() / k);
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

#[allow(clippy::too_many_arguments)]
fn report(
    args: &BenchArgs,
    sizes: &[usize],
    ways: &[Way],
    runs: &BTreeMap<(usize, Way), Vec<Run>>,
    at: usize,
    steps: u64,
    b: &sim_world::Breakdown,
    law_tick: f64,
) -> anyhow::Result<()> {
    let mut o = std::io::stdout().lock();
    let mut rows = Vec::new();
    writeln!(o, "| N | way | wall (s, median of {}) | ticks/s | × real time | peak memory (MB) |", args.rounds.max(1))?;
    writeln!(o, "|---|---|---|---|---|---|")?;
    for &n in sizes {
        for way in ways {
            let rs = &runs[&(n, way.clone())];
            let wall = median(rs.iter().map(|r| r.wall_s).collect());
            let peak_mb = rs.iter().map(|r| r.peak_kb).max().unwrap_or(0) as f64 / 1024.0;
            let steps = rs[0].steps as f64;
            let real = steps / args.rate_hz;
            writeln!(
                o,
                "| {n} | {} | {wall:.2} | {:.0} | {:.1} | {peak_mb:.0} |",
                way.label(),
                steps / wall,
                real / wall
            )?;
            rows.push(json!({
                "n": n, "way": tag(way), "wall_s": rs.iter().map(|r| r.wall_s).collect::<Vec<_>>(),
                "wall_median_s": wall, "ticks_per_s": steps / wall, "real_time_factor": real / wall,
                "peak_mb": peak_mb,
            }));
        }
    }
    // Every nodes run of a size, whatever its threads or binary, wrote the same records.
    let mut agree = BTreeMap::new();
    for &n in sizes {
        let digests: Vec<u64> = ways
            .iter()
            .filter(|w| **w != Way::Closed)
            .flat_map(|w| runs[&(n, w.clone())].iter().map(|r| r.records))
            .collect();
        let same = digests.windows(2).all(|w| w[0] == w[1]);
        writeln!(
            o,
            "N = {n}: the {} nodes runs' records (trajectory, metrics, events) are {}",
            digests.len(),
            if same { "identical" } else { "NOT identical" }
        )?;
        agree.insert(n.to_string(), same);
    }
    let mut exponents = BTreeMap::new();
    for way in ways {
        let points: Vec<(usize, f64)> =
            sizes.iter().map(|&n| (n, median(runs[&(n, way.clone())].iter().map(|r| r.wall_s).collect()))).collect();
        if let Some(e) = exponent(&points) {
            writeln!(o, "scaling exponent, {}: wall ∝ N^{e:.2}", way.label())?;
            exponents.insert(tag(way), e);
        }
    }
    // Per robot pair and tick, in ns.
    let pairs = steps as f64 * (at * at) as f64;
    let ns = |s: f64| s / pairs * 1e9;
    let law_s = law_tick * steps as f64;
    writeln!(o, "\nwhere the time goes at N = {at} (one thread, {steps} ticks, {:.2} s profiled):", b.total_s)?;
    writeln!(o, "| part | s | share | ns per robot pair |")?;
    writeln!(o, "|---|---|---|---|")?;
    let parts = [
        ("agents' nodes", b.agents_s),
        ("  of which the law (measured alone)", law_s.min(b.agents_s)),
        ("world node", b.world_s),
        ("bus (routing, batching, timers)", b.bus_s()),
        ("records", b.records_s),
        ("total", b.total_s),
    ];
    for (name, s) in parts {
        writeln!(o, "| {name} | {s:.2} | {:.0} % | {:.2} |", 100.0 * s / b.total_s, ns(s))?;
    }
    let json = json!({
        "rate_hz": args.rate_hz, "rounds": args.rounds.max(1), "runs": rows, "records_identical": agree,
        "scaling_exponent": exponents,
        "breakdown": {
            "n": at, "ticks": steps, "total_s": b.total_s, "agents_s": b.agents_s, "law_s": law_s,
            "world_s": b.world_s, "bus_s": b.bus_s(), "records_s": b.records_s,
            "ns_per_pair": {"agents": ns(b.agents_s), "law": ns(law_s), "world": ns(b.world_s),
                            "bus": ns(b.bus_s()), "records": ns(b.records_s), "total": ns(b.total_s)},
        },
    });
    let path = args.out.join("bench-simulate.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&json)?).with_context(|| format!("writing {}", path.display()))?;
    writeln!(o, "\n{}", path.display())?;
    if agree.values().any(|s| !s) {
        bail!("the records of some nodes runs differ (see above)");
    }
    Ok(())
}
