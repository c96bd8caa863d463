//! `mission campaign`: a fault campaign (Jepsen-style). Draws K random schedules of kills,
//! restarts, hangs and world crashes (`sim_world::faults::draw_schedule`: at most N − 2 robots
//! down at once, everything undone by a deadline), runs each — in the simulator, or on
//! processes with `mission run --lockstep` — and checks it: no panic, every fault applied, the
//! records whole (every tick once, N rows each), and the full team back in formation at the
//! end. Seed S + r draws run r: a failing seed replays exactly with `--runs 1 --seed S+r`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use mission::Mission;
use sim_world::faults::{draw_schedule, Draw};
use sim_world::node::Output;
use sim_world::reach::Reach;
use sim_world::records::RecordsDir;
use sim_world::team::Team;

/// Options of `mission campaign`.
#[derive(clap::Args, Debug, Clone)]
pub struct CampaignArgs {
    /// The mission file (TOML); its own `[[fault]]`s are replaced by each run's.
    pub file: PathBuf,
    /// How many schedules to draw and run.
    #[arg(long, default_value_t = 100)]
    pub runs: u64,
    /// The first run's seed (run r uses seed + r).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run each schedule on processes (`mission run --lockstep`) instead of in the simulator.
    #[arg(long)]
    pub processes: bool,
    /// Faults per schedule, drawn between these (in kill/restart, stop/cont and world pairs).
    #[arg(long, default_value_t = 4)]
    pub min_faults: usize,
    #[arg(long, default_value_t = 8)]
    pub max_faults: usize,
    /// Where `--processes` keeps each run's records (default: a directory under /tmp).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// One run's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub seed: u64,
    pub faults: usize,
    pub applied: usize,
    pub ticks: u64,
    /// What went wrong, if anything.
    pub failure: Option<String>,
}

/// The schedule of run `seed` for `mission`: undone by a third of its duration, so that the
/// team has the rest to re-form.
pub fn mission_for_seed(mission: &Mission, seed: u64, faults: (usize, usize)) -> Mission {
    let draw = Draw { faults, deadline_s: mission.world.duration_s / 3.0, world: true };
    Mission { faults: draw_schedule(mission.n(), mission.dt(), draw, seed), ..mission.clone() }
}

/// Checks the stream of tick numbers: 0, 1, …, steps, each once.
struct Ticks {
    next: u64,
    error: Option<String>,
}

impl Ticks {
    fn row(&mut self, k: u64, rows: usize, n: usize) {
        if self.error.is_none() && (k != self.next || rows != n) {
            self.error =
                Some(format!("records torn: tick {k} ({rows} rows) where tick {} ({n} rows) was due", self.next));
        }
        self.next = k.saturating_add(1);
    }
}

/// Runs seed `seed` in the simulator (the in-process team, lockstep with perfect links).
pub fn run_simulated(mission: &Mission, seed: u64, faults: (usize, usize)) -> Outcome {
    let m = mission_for_seed(mission, seed, faults);
    let mut outcome = Outcome { seed, faults: m.faults.len(), applied: 0, ticks: 0, failure: None };
    let run =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> Result<(u64, usize, Option<String>), String> {
            let mut team = Team::new(&m, m.world.is_link_ideal()).map_err(|e| e.to_string())?;
            let mut ticks = Ticks { next: 0, error: None };
            let mut last = None;
            loop {
                while let Some(o) = team.poll_output() {
                    match o {
                        Output::Record(r) => {
                            ticks.row(r.sample.k, r.q.len(), m.n());
                            last = Some(r.sample);
                        }
                        Output::Done(s) => {
                            let end = last.take().ok_or("no record")?;
                            let why =
                                ticks.error.take().or_else(|| check(&m, &s, end.inside, end.live.len(), ticks.next));
                            return Ok((ticks.next, s.faults.len(), why));
                        }
                        _ => {}
                    }
                }
                team.step();
            }
        }));
    match run {
        Ok(Ok((t, applied, why))) => (outcome.ticks, outcome.applied, outcome.failure) = (t, applied, why),
        Ok(Err(e)) => outcome.failure = Some(e),
        Err(p) => {
            let msg = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
            outcome.failure = Some(format!("panicked: {}", msg.unwrap_or_default()));
        }
    }
    outcome
}

/// What a finished run must be: every fault applied, every tick recorded, no two bodies in
/// contact (robots with `[safety]` bodies), the whole team back inside the target's tolerance.
fn check(m: &Mission, s: &sim_world::summary::Summary, inside: bool, live: usize, ticks: u64) -> Option<String> {
    if let Some(n) = s.contacts.filter(|&n| n > 0) {
        return Some(format!("{n} contacts between bodies (smallest gap {:.4} m)", s.min_gap_m.unwrap_or(f64::NAN)));
    }
    if !s.faults_not_applied.is_empty() || s.faults.len() != m.faults.len() {
        return Some(format!("{} of {} faults applied", s.faults.len(), m.faults.len()));
    }
    if ticks != m.steps() + 1 {
        return Some(format!("{ticks} ticks recorded of {}", m.steps() + 1));
    }
    if live != m.n() || !inside {
        return Some(format!("not re-formed at the end: {live}/{} live, inside the tolerance: {inside}", m.n()));
    }
    None
}

/// Runs seed `seed` on processes: `mission run --lockstep` of this binary, its records read back.
fn run_processes(mission: &Mission, seed: u64, faults: (usize, usize), dir: &Path) -> anyhow::Result<Outcome> {
    let m = mission_for_seed(mission, seed, faults);
    let run_dir = dir.join(format!("seed-{seed}"));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let file = run_dir.join("mission.toml");
    std::fs::write(&file, m.to_toml()).with_context(|| format!("writing {}", file.display()))?;
    let out = run_dir.join("run");
    let exe = std::env::current_exe().context("locating the mission binary")?;
    let st = std::process::Command::new(exe)
        .arg("run")
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .args(["--lockstep", "--full-duration", "--quiet", "--exit-with-parent"])
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(run_dir.join("run.log"))?)
        .status()
        .context("running mission run")?;
    let mut outcome = Outcome { seed, faults: m.faults.len(), applied: 0, ticks: 0, failure: None };
    let log = run_dir.join("run.log");
    let records = RecordsDir::open(&out).and_then(|r| Ok((r.summary()?, r.trajectory(&m)?)));
    let (s, mut trajectory) = match records {
        Ok(r) => r,
        Err(e) => {
            outcome.failure = Some(format!("no records ({st}): {e}; see {}", log.display()));
            return Ok(outcome);
        }
    };
    outcome.applied = s.faults.len();
    // Every tick once, N rows each, in order: the reader refuses a sample of fewer rows, and
    // each sample's t must be the next tick's.
    let mut ticks = Ticks { next: 0, error: None };
    // The last sample measured as the world measures (sim_world::reach), the whole team live.
    let mut reach = Reach::new(&m);
    let all: Vec<u32> = (0..m.n() as u32).collect();
    let mut end_inside = false;
    let mut q = vec![mission::law::Vec3::zeros(); m.n()];
    loop {
        match trajectory.next_sample(&mut q) {
            Ok(Some(t)) => {
                let k = (t / m.dt()).round() as u64;
                ticks.row(if (k as f64 * m.dt() - t).abs() < 1e-9 { k } else { u64::MAX }, m.n(), m.n());
                end_inside = reach.sample(k, t, &q, &all).inside;
            }
            Ok(None) => break,
            Err(e) => {
                ticks.error.get_or_insert(format!("records torn: {e}"));
                break;
            }
        }
    }
    outcome.ticks = ticks.next.min(m.steps() + 1);
    outcome.failure = ticks
        .error
        .or_else(|| check(&m, &s, end_inside, s.final_live.len(), ticks.next))
        .or_else(|| (!st.success()).then(|| format!("mission run exited with {st}; see {}", log.display())));
    Ok(outcome)
}

/// Runs the campaign: prints one line per run, then the seeds that failed (exit 1) if any.
pub fn campaign(args: CampaignArgs, mission: Mission) -> anyhow::Result<ExitCode> {
    let faults = (args.min_faults.min(args.max_faults), args.max_faults.max(args.min_faults));
    let dir = args.out.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("campaign-{}", std::process::id())));
    println!("{:>8}  {:>6}  {:>7}  {:>6}  result", "seed", "faults", "applied", "ticks");
    let mut failed = Vec::new();
    for seed in args.seed..args.seed.saturating_add(args.runs) {
        let o = if args.processes {
            run_processes(&mission, seed, faults, &dir)?
        } else {
            run_simulated(&mission, seed, faults)
        };
        let result = o.failure.clone().unwrap_or_else(|| "ok".into());
        println!("{:>8}  {:>6}  {:>7}  {:>6}  {result}", o.seed, o.faults, o.applied, o.ticks);
        if o.failure.is_some() {
            failed.push(seed);
        }
    }
    if failed.is_empty() {
        println!("{} runs, all passed", args.runs);
        return Ok(ExitCode::SUCCESS);
    }
    let list: Vec<String> = failed.iter().map(u64::to_string).collect();
    println!(
        "{} of {} runs failed, seeds: {} (replay one: mission campaign {} --runs 1 --seed {}{})",
        failed.len(),
        args.runs,
        list.join(", "),
        args.file.display(),
        failed[0],
        if args.processes { " --processes" } else { "" }
    );
    Ok(ExitCode::from(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hexagon(duration_s: f64) -> Mission {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../missions/hexagon.toml");
        let mut m = Mission::load(&path).unwrap();
        m.world.duration_s = duration_s;
        m
    }

    /// The campaign's CI run (issue 21): a few hundred seeds in the simulator, each a schedule
    /// of kills, restarts, hangs and world crashes, all passing.
    #[test]
    fn a_few_hundred_seeds_pass_in_the_simulator() {
        let m = hexagon(12.0);
        let started = std::time::Instant::now();
        let failed: Vec<Outcome> =
            (0..200).map(|seed| run_simulated(&m, seed, (4, 8))).filter(|o| o.failure.is_some()).collect();
        assert!(failed.is_empty(), "{failed:#?}");
        eprintln!("200 seeds in {:.1} s", started.elapsed().as_secs_f64());
    }

    #[test]
    fn a_run_is_a_function_of_its_seed_and_a_broken_run_fails() {
        let m = hexagon(12.0);
        assert_eq!(run_simulated(&m, 7, (4, 8)), run_simulated(&m, 7, (4, 8)));
        // Too short to re-form: the check must say so.
        let short = hexagon(1.5);
        let o = run_simulated(&short, 7, (4, 8));
        assert!(o.failure.as_deref().is_some_and(|f| f.contains("not re-formed")), "{o:?}");
    }
}
