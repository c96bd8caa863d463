//! `mission campaign`: a fault campaign (Jepsen-style). Draws K random schedules of kills,
//! restarts, hangs and world crashes (`sim_world::faults::draw_schedule`: at most N − 2 robots
//! down at once, everything undone by a deadline), runs each — in the simulator, or on
//! processes with `mission run` — lockstep, free-running or both (`--mode`), and checks it: no
//! panic, every fault applied, the records whole (every tick once, N rows each), every detector
//! fired (each kill detected, each hang of at least `stale_after` and a tick detected by a peer
//! or the watchdog, each restart and cont taken back by a peer that had dropped the robot,
//! issue 32), and the full team back in formation at the end. Seed S + r draws run r: a failing
//! seed replays exactly with `--runs 1 --seed S+r --mode M`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use mission::Mission;
use sim_world::faults::{draw_schedule, Draw};
use sim_world::node::Output;
use sim_world::reach::Reach;
use sim_world::records::read::RecordsDir;
use sim_world::summary::Summary;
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
    /// Run each schedule on processes (`mission run`) instead of in the simulator.
    #[arg(long)]
    pub processes: bool,
    /// Lockstep runs, free-running runs, or each seed both ways.
    #[arg(long, value_enum, default_value_t = Mode::Both)]
    pub mode: Mode,
    /// Faults per schedule, drawn between these (in kill/restart, stop/cont and world pairs).
    #[arg(long, default_value_t = 4)]
    pub min_faults: usize,
    #[arg(long, default_value_t = 8)]
    pub max_faults: usize,
    /// Where `--processes` keeps each run's records (default: a directory under /tmp).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Which runners a campaign draws.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Lockstep: perfect links, every tick waits for the team (a hang is still a hang).
    Lockstep,
    /// Free-running: every node on its own clock, as robots are.
    Free,
    /// Each seed both ways.
    Both,
}

impl Mode {
    fn lockstep(self) -> &'static [bool] {
        match self {
            Mode::Lockstep => &[true],
            Mode::Free => &[false],
            Mode::Both => &[true, false],
        }
    }
}

fn mode_name(lockstep: bool) -> &'static str {
    if lockstep {
        "lockstep"
    } else {
        "free"
    }
}

/// One run's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub seed: u64,
    pub lockstep: bool,
    pub faults: usize,
    pub applied: usize,
    pub ticks: u64,
    /// The detectors the run tested: kills, hangs long enough to be seen, world crashes.
    pub tested: Tested,
    /// What went wrong, if anything.
    pub failure: Option<String>,
}

impl Outcome {
    /// Run `seed` of `m`, nothing measured yet.
    fn new(seed: u64, lockstep: bool, m: &Mission) -> Outcome {
        Outcome {
            seed,
            lockstep,
            faults: m.faults.len(),
            applied: 0,
            ticks: 0,
            tested: Tested::default(),
            failure: None,
        }
    }
}

/// How many faults of each kind a run's detectors were held to.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tested {
    pub kills: usize,
    pub hangs: usize,
    /// Hangs too short for any peer to tell from a slow link (not held to detection).
    pub short_hangs: usize,
    pub world_crashes: usize,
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

/// Runs seed `seed` in the simulator (the in-process team, lockstep with perfect links or
/// free-running).
pub fn run_simulated(mission: &Mission, seed: u64, faults: (usize, usize), lockstep: bool) -> Outcome {
    let m = mission_for_seed(mission, seed, faults);
    let mut outcome = Outcome::new(seed, lockstep, &m);
    let lockstep = lockstep && m.world.is_link_ideal();
    let run =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> Result<(u64, Summary, Option<String>), String> {
            let mut team = Team::new(&m, lockstep).map_err(|e| e.to_string())?;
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
                            return Ok((ticks.next, *s, why));
                        }
                        _ => {}
                    }
                }
                team.step();
            }
        }));
    match run {
        Ok(Ok((t, s, why))) => {
            (outcome.ticks, outcome.applied, outcome.failure) = (t, s.faults.len(), why);
            outcome.tested = tested(&m, &s);
        }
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
    if let Some(missed) = missed_detection(m, s) {
        return Some(missed);
    }
    if live != m.n() || !inside {
        return Some(format!("not re-formed at the end: {live}/{} live, inside the tolerance: {inside}", m.n()));
    }
    None
}

/// Whether a hang was long enough for the peers to see: longer than `stale_after` and a tick.
fn seen_hang(m: &Mission, s: &Summary, stop: usize) -> bool {
    let f = &s.faults[stop];
    let cont = s.faults[stop + 1..].iter().find(|c| c.action == mission::FaultKind::Cont && c.robot == f.robot);
    cont.is_none_or(|c| c.at_s - f.at_s >= m.stale_after_s() + m.dt() - 1e-9)
}

/// The first detector that did not fire, named: a kill no peer detected, a hang of at least
/// `stale_after` and a tick that neither a peer nor the watchdog saw, a restart or cont no peer
/// took back.
fn missed_detection(m: &Mission, s: &Summary) -> Option<String> {
    use mission::FaultKind as K;
    for (j, f) in s.faults.iter().enumerate() {
        let robot = f.robot.map(|r| format!(":{r}")).unwrap_or_default();
        let name = format!("{}{robot} @ {} s", f.action.name(), f.at_s);
        let missed = match f.action {
            K::Kill => f.detection_s.is_none().then_some("no peer detected it"),
            K::Stop if seen_hang(m, s, j) => (f.detection_s.is_none() && f.watchdog_stop_s.is_none())
                .then_some("neither a peer nor the watchdog saw it"),
            // A cont after a hang no peer saw has nothing to take back (its report says so).
            K::Restart | K::Cont if f.note.is_none() => {
                f.detection_s.is_none().then_some("no peer took the robot back")
            }
            _ => None,
        };
        if let Some(why) = missed {
            return Some(format!("fault {name}: {why} ({})", f.line()));
        }
    }
    None
}

/// What the run's detectors were held to.
fn tested(m: &Mission, s: &Summary) -> Tested {
    use mission::FaultKind as K;
    let mut t = Tested::default();
    for (j, f) in s.faults.iter().enumerate() {
        match f.action {
            K::Kill => t.kills += 1,
            K::Stop if seen_hang(m, s, j) => t.hangs += 1,
            K::Stop => t.short_hangs += 1,
            K::KillWorld => t.world_crashes += 1,
            _ => {}
        }
    }
    t
}

/// Runs seed `seed` on processes: `mission run` (`--lockstep` or free-running) of this binary,
/// its records read back.
fn run_processes(
    mission: &Mission,
    seed: u64,
    faults: (usize, usize),
    lockstep: bool,
    dir: &Path,
) -> anyhow::Result<Outcome> {
    let m = mission_for_seed(mission, seed, faults);
    let run_dir = dir.join(format!("seed-{seed}-{}", mode_name(lockstep)));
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
        .args(lockstep.then_some("--lockstep"))
        .args(["--full-duration", "--quiet", "--exit-with-parent"])
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(run_dir.join("run.log"))?)
        .status()
        .context("running mission run")?;
    let mut outcome = Outcome::new(seed, lockstep, &m);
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
    outcome.tested = tested(&m, &s);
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
    println!("{:>8}  {:>8}  {:>6}  {:>7}  {:>6}  result", "seed", "mode", "faults", "applied", "ticks");
    let mut failed: Vec<(u64, bool)> = Vec::new();
    let (mut runs, mut total) = (0u64, Tested::default());
    for seed in args.seed..args.seed.saturating_add(args.runs) {
        for &lockstep in args.mode.lockstep() {
            let o = if args.processes {
                run_processes(&mission, seed, faults, lockstep, &dir)?
            } else {
                run_simulated(&mission, seed, faults, lockstep)
            };
            let result = o.failure.clone().unwrap_or_else(|| "ok".into());
            let mode = mode_name(lockstep);
            println!("{:>8}  {mode:>8}  {:>6}  {:>7}  {:>6}  {result}", o.seed, o.faults, o.applied, o.ticks);
            runs += 1;
            total.kills += o.tested.kills;
            total.hangs += o.tested.hangs;
            total.short_hangs += o.tested.short_hangs;
            total.world_crashes += o.tested.world_crashes;
            if o.failure.is_some() {
                failed.push((seed, lockstep));
            }
        }
    }
    println!(
        "tested: {} kills, {} hangs long enough to be seen ({} shorter than stale_after and a tick, not held to \
         detection), {} world crashes",
        total.kills, total.hangs, total.short_hangs, total.world_crashes
    );
    if failed.is_empty() {
        println!("{runs} runs, all passed");
        return Ok(ExitCode::SUCCESS);
    }
    let list: Vec<String> = failed.iter().map(|(s, l)| format!("{s} ({})", mode_name(*l))).collect();
    println!(
        "{} of {runs} runs failed, seeds: {} (replay one: mission campaign {} --runs 1 --seed {} --mode {}{})",
        failed.len(),
        list.join(", "),
        args.file.display(),
        failed[0].0,
        mode_name(failed[0].1),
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

    /// The campaign's CI run (issues 21, 32): a few hundred seeds in the simulator in each
    /// mode, each a schedule of kills, restarts, hangs and world crashes, every detector
    /// firing, all passing; and the hangs and kills are really tested.
    #[test]
    fn a_few_hundred_seeds_pass_in_the_simulator_in_both_modes() {
        let m = hexagon(12.0);
        // One mode a thread: the machines here have two cores.
        let runs: Vec<(bool, Vec<Outcome>, f64)> = std::thread::scope(|scope| {
            let threads = [true, false].map(|lockstep| {
                let m = &m;
                scope.spawn(move || {
                    let started = std::time::Instant::now();
                    let o = (0..200).map(|seed| run_simulated(m, seed, (4, 8), lockstep)).collect();
                    (lockstep, o, started.elapsed().as_secs_f64())
                })
            });
            threads.into_iter().map(|t| t.join().unwrap()).collect()
        });
        for (lockstep, outcomes, secs) in runs {
            let failed: Vec<&Outcome> = outcomes.iter().filter(|o| o.failure.is_some()).collect();
            assert!(failed.is_empty(), "{} {failed:#?}", mode_name(lockstep));
            let hangs: usize = outcomes.iter().map(|o| o.tested.hangs).sum();
            let kills: usize = outcomes.iter().map(|o| o.tested.kills).sum();
            assert!(hangs > 100 && kills > 100, "{hangs} hangs and {kills} kills tested");
            eprintln!("200 {} seeds in {secs:.1} s: {hangs} hangs, {kills} kills", mode_name(lockstep));
        }
    }

    #[test]
    fn a_run_is_a_function_of_its_seed_and_a_broken_run_fails() {
        let m = hexagon(12.0);
        for lockstep in [true, false] {
            assert_eq!(run_simulated(&m, 7, (4, 8), lockstep), run_simulated(&m, 7, (4, 8), lockstep));
        }
        // Too short to re-form: the check must say so.
        let short = hexagon(1.5);
        let o = run_simulated(&short, 7, (4, 8), true);
        assert!(o.failure.as_deref().is_some_and(|f| f.contains("not re-formed")), "{o:?}");
    }

    /// A hang the detectors missed fails its run and names it: the summary of a run whose
    /// hang nobody reported.
    #[test]
    fn a_missed_hang_or_kill_is_named() {
        let m = hexagon(12.0);
        let mut m2 = m.clone();
        m2.faults = ["stop:3@1s", "cont:3@2s", "stop:1@3s", "cont:1@3.1s", "kill:2@4s", "restart:2@5s"]
            .iter()
            .map(|f| mission::FaultSpec::parse(f).unwrap())
            .collect();
        let mut s = sim_world::simulate(&m2, None).unwrap();
        assert_eq!(missed_detection(&m2, &s), None, "{:#?}", s.faults);
        assert_eq!(tested(&m2, &s), Tested { kills: 1, hangs: 1, short_hangs: 1, world_crashes: 0 });
        // The short hang (0.1 s) is not held to detection, and its report says why.
        assert!(s.faults[2].note.as_deref().is_some_and(|n| n.contains("stale_after")), "{:?}", s.faults[2]);
        s.faults[0].detection_s = None;
        s.faults[0].watchdog_stop_s = None;
        let why = missed_detection(&m2, &s).unwrap();
        assert!(why.starts_with("fault stop:3 @ 1 s: neither a peer nor the watchdog saw it"), "{why}");
        s.faults[0] = s.faults[2].clone();
        s.faults[4].detection_s = None;
        assert!(missed_detection(&m2, &s).unwrap().starts_with("fault kill:2 @ 4 s: no peer detected it"));
    }
}
