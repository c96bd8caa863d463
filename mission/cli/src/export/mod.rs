//! `mission export DIR --mcap FILE` and `--rosbag2 OUT`: a run's records as a recording that
//! Foxglove ([`foxglove`]: JSON messages with Foxglove's schemas) or ROS 2's tools
//! ([`rosbag2`]: `ros2 bag info` / `play`, CDR messages with `ros2msg` schemas) open as it is.
//!
//! A recording is made from the records alone (`mission.toml`, `trajectory.csv`, `metrics.csv`
//! and, where nodes ran, `events.jsonl`), after the run: `mission simulate` and `mission run`
//! call the same writers as `mission export`, so a recording never says more or less than the
//! records of its run, and one made later from the same records carries the same messages.
//! Both writers are [`Sink`]s of one reading of the records ([`Records::stream`]): the samples
//! in order, each with the live set, the active target's positions and the pairs in contact at
//! its time, and the events at the times they are shown at.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use mission::event::{Event, EventRecord, Source};
use mission::exit::BadInput;
use mission::{Formation, Mission, Target, Vec3};
use sim_world::records::read::{EventLine, MetricsReader, MetricsRow, Positions, Problem, RecordsDir, RecordsError};
use sim_world::records::write;

pub mod foxglove;
pub mod rosbag2;

pub use foxglove::write_mcap;
pub use rosbag2::write_rosbag2;

/// What a writer wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Written {
    pub samples: u64,
    pub events: u64,
}

/// The recordings asked for after a `mission run` or `mission simulate`, each with its one
/// line of report.
pub fn after_run(dir: &Path, mcap: Option<&Path>, rosbag2: Option<&Path>) -> anyhow::Result<()> {
    if let Some(file) = mcap {
        let w = write_mcap(dir, file)?;
        println!("recording: {} ({} samples, {} events)", file.display(), w.samples, w.events);
    }
    if let Some(out) = rosbag2 {
        let w = write_rosbag2(dir, out)?;
        println!("rosbag2: {} ({} samples, {} events)", out.display(), w.samples, w.events);
    }
    Ok(())
}

fn bad(msg: String) -> anyhow::Error {
    BadInput(msg).into()
}

/// A records error as the command reports it: the user's to fix (status 2, the message naming
/// the file and line) unless reading itself failed.
pub fn records_error(e: RecordsError) -> anyhow::Error {
    if e.is_bad_input() {
        BadInput(e.to_string()).into()
    } else {
        e.into()
    }
}

/// A writer's failure as the command reports it: a malformed record's message names its file
/// and line already (and is shown alone, as every bad input is); a failed write is told where.
fn writing(e: anyhow::Error, what: &Path) -> anyhow::Error {
    if e.is::<BadInput>() {
        e
    } else {
        e.context(format!("writing {}", what.display()))
    }
}

/// One sample as a [`Sink`] gets it.
pub struct Sample<'a> {
    /// The sample's time (ns of simulated time).
    pub at: u64,
    pub t: f64,
    /// The controlled points (NaN: a recorder's robot that never published a pose, issue 33).
    pub q: &'a [Vec3],
    /// Unicycles' headings (empty for holonomic robots).
    pub headings: &'a [f64],
    /// Who is live at `at` (the world's `live-set` events).
    pub live: &'a [bool],
    /// The active target's index and positions.
    pub target: usize,
    pub ghost: &'a [Vec3],
    /// The pairs in contact at `at`.
    pub touching: &'a BTreeSet<[u32; 2]>,
    pub metrics: &'a MetricsRow,
}

/// What a recording does with the records, in time order.
pub trait Sink {
    /// A line of `events.jsonl` (its line number), shown at `at`.
    fn event(&mut self, at: u64, line: usize, e: &EventRecord) -> anyhow::Result<()>;
    fn sample(&mut self, s: &Sample) -> anyhow::Result<()>;
}

/// The records of one run, opened and checked up to what is streamed (the two CSV files are
/// read a sample at a time: a long run of a large team does not fit in memory as a whole).
pub struct Records {
    pub mission: Mission,
    pub formation: Formation,
    trajectory: Positions,
    metrics: MetricsReader,
    /// Every line of `events.jsonl` (none when the run had no nodes), in file order, with its
    /// line number and the time it is shown at.
    events: Vec<(usize, u64, EventRecord)>,
    /// The goal of each target a retarget added (index → target).
    retargets: BTreeMap<usize, Target>,
    /// The world's live sets, in time order (ns).
    live_sets: Vec<(u64, Vec<u32>)>,
    /// Contacts beginning (true) and ending, in time order (ns).
    contacts: Vec<(u64, [u32; 2], bool)>,
    /// The Unix time (ns) of simulated time 0, where a world wrote the events (its first line
    /// with both clocks); none for the ideal simulator's records.
    pub unix_origin_ns: Option<i64>,
}

impl Records {
    pub fn open(dir: &Path) -> Result<Records, RecordsError> {
        let rd = RecordsDir::open(dir)?;
        let mission = rd.mission()?;
        let trajectory = rd.trajectory(&mission)?;
        let metrics = rd.metrics()?;
        let events_path = rd.file(write::EVENTS);
        let events = timed_events(&events_path, rd.events()?.strict()?)?;
        let mut retargets = BTreeMap::new();
        let mut live_sets = Vec::new();
        let mut contacts = Vec::new();
        let mut unix_origin_ns = None;
        for (line, at, e) in &events {
            if unix_origin_ns.is_none() && e.source == Source::World && e.t.is_some() {
                unix_origin_ns = Some(e.unix_ms as i64 * 1_000_000 - *at as i64).filter(|o| *o >= 0);
            }
            match &e.event {
                Event::Retarget { target, goal, .. } => {
                    goal.check().map_err(|err| RecordsError::Line {
                        path: events_path.clone(),
                        line: *line,
                        problem: Problem::Event(format!("a retarget to an invalid target: {err}")),
                    })?;
                    retargets.insert(*target, goal.spec().target);
                }
                Event::LiveSet { live } => live_sets.push((*at, live.clone())),
                Event::Contact { a, b, .. } => contacts.push((*at, [*a, *b], true)),
                Event::Parted { a, b, .. } => contacts.push((*at, [*a, *b], false)),
                _ => {}
            }
        }
        live_sets.sort_by_key(|(at, _)| *at);
        contacts.sort_by_key(|(at, ..)| *at);
        let formation = mission.formation();
        Ok(Records { mission, formation, trajectory, metrics, events, retargets, live_sets, contacts, unix_origin_ns })
    }

    /// The goal of target `j`: the mission file's `j`-th, else the one a retarget added as `j`
    /// (its `retarget` event), else the schedule's: the ideal simulator keeps no events, and
    /// there the `[[retarget]]`s, the only retargets it has, append their targets in order.
    fn target(&self, j: usize) -> Option<Target> {
        let scheduled = |k: usize| self.mission.retargets.get(k).map(|r| r.spec.target);
        self.mission
            .targets
            .get(j)
            .map(|t| t.target)
            .or_else(|| self.retargets.get(&j).copied())
            .or_else(|| scheduled(j.checked_sub(self.mission.targets.len())?))
    }

    /// Streams every sample and event into `sink`, in time order (an event before the sample
    /// of its time).
    pub fn stream(mut self, sink: &mut impl Sink) -> anyhow::Result<Written> {
        let n = self.mission.n();
        let mut events = std::mem::take(&mut self.events);
        // Stable: lines at one time keep their file order.
        events.sort_by_key(|(_, at, _)| *at);
        let mut events = events.into_iter().peekable();
        let mut q = vec![Vec3::zeros(); n];
        let mut live = vec![true; n];
        let mut next_live = 0;
        let mut ghost: Option<(usize, Vec<Vec3>)> = None;
        let (mut touching, mut next_contact) = (BTreeSet::new(), 0);
        let mut samples = 0u64;
        let mut logged = 0u64;
        let (traj_path, met_path) =
            (self.trajectory.table().path().display().to_string(), self.metrics.table().path().display().to_string());
        while let Some(t) = self.trajectory.next_sample(&mut q).map_err(records_error)? {
            let m =
                self.metrics.next_row().map_err(records_error)?.ok_or_else(|| {
                    bad(format!("{met_path} ends at sample {samples}, {traj_path} goes on (t = {t})"))
                })?;
            let line = self.metrics.table().line();
            if m.t != t {
                return Err(bad(format!(
                    "{met_path} line {line}: t = {}, but the sample of {traj_path} there has t = {t}",
                    m.t
                )));
            }
            let at = nanos(t).ok_or_else(|| {
                bad(format!("{traj_path} line {}: t = {t} is not a time", self.trajectory.table().line()))
            })?;
            let j = m.target;
            while let Some((_, set)) = self.live_sets.get(next_live).filter(|(from, _)| *from <= at) {
                live.iter_mut().for_each(|l| *l = false);
                for &i in set {
                    if let Some(l) = live.get_mut(i as usize) {
                        *l = true;
                    }
                }
                next_live += 1;
            }
            if ghost.as_ref().is_none_or(|(k, _)| *k != j) {
                let target = self.target(j).ok_or_else(|| {
                    bad(format!(
                        "{met_path} line {line}: target {j} is neither one of the {} targets of mission.toml nor a \
                         retarget of events.jsonl or of its schedule",
                        self.mission.targets.len()
                    ))
                })?;
                ghost = Some((j, (0..n).map(|i| self.formation.target_position(&target, i)).collect()));
            }
            while let Some((line, at_e, e)) = events.next_if(|(_, at_e, _)| *at_e <= at) {
                sink.event(at_e, line, &e)?;
                logged += 1;
            }
            while let Some(&(_, pair, began)) = self.contacts.get(next_contact).filter(|(from, ..)| *from <= at) {
                if began {
                    touching.insert(pair);
                } else {
                    touching.remove(&pair);
                }
                next_contact += 1;
            }
            let ghost_q = ghost.as_ref().map(|(_, g)| g.as_slice()).unwrap_or_default();
            let sample = Sample {
                at,
                t,
                q: &q,
                headings: self.trajectory.headings(),
                live: &live,
                target: j,
                ghost: ghost_q,
                touching: &touching,
                metrics: &m,
            };
            sink.sample(&sample)?;
            samples += 1;
        }
        if self.metrics.next_row().map_err(records_error)?.is_some() {
            let line = self.metrics.table().line();
            return Err(bad(format!("{met_path} line {line}: more samples than {traj_path} has ({samples})")));
        }
        for (line, at_e, e) in events {
            sink.event(at_e, line, &e)?;
            logged += 1;
        }
        Ok(Written { samples, events: logged })
    }
}

/// Writes into a new sibling of `path` (`<path>.tmp`) with `write`, then renames it into place,
/// so a failed export leaves no half recording and the old one stays until the new is whole.
/// `replace_dir`: `path` may be a directory the caller has checked is an earlier recording of
/// the same kind (a rosbag2), removed once the new one is whole; otherwise a directory at
/// `path` is never touched, and the rename fails on it.
fn atomically<T>(path: &Path, replace_dir: bool, write: impl FnOnce(&Path) -> anyhow::Result<T>) -> anyhow::Result<T> {
    let mut tmp_name = path.as_os_str().to_owned();
    tmp_name.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp_name);
    let remove = |p: &Path| {
        let _ = if p.is_dir() { std::fs::remove_dir_all(p) } else { std::fs::remove_file(p) };
    };
    remove(&tmp);
    match write(&tmp) {
        Ok(v) => {
            if replace_dir && path.is_dir() {
                remove(path);
            }
            if let Err(e) = std::fs::rename(&tmp, path) {
                remove(&tmp);
                return Err(anyhow::Error::from(e).context(format!(
                    "renaming {} to {}",
                    tmp.display(),
                    path.display()
                )));
            }
            Ok(v)
        }
        Err(e) => {
            remove(&tmp);
            Err(writing(e, path))
        }
    }
}

/// Gives each line of `events.jsonl` (a run without nodes, the ideal simulator's, has none) the
/// time it is shown at. A line the world wrote has its simulated time; one `mission run` wrote
/// itself (a fault it applied) has only the wall clock, and is shown at the simulated time of
/// the latest world line at or before it on that clock (the same host's): never later than
/// what the world had recorded when it happened.
fn timed_events(path: &Path, lines: Vec<EventLine>) -> Result<Vec<(usize, u64, EventRecord)>, RecordsError> {
    let mut out = Vec::new();
    for EventLine { line, record: e } in lines {
        let at = match e.t {
            Some(t) => Some(nanos(t).ok_or_else(|| RecordsError::Line {
                path: path.to_path_buf(),
                line,
                problem: Problem::Event(format!("t = {t} is not a time")),
            })?),
            None => None,
        };
        out.push((line, at, e));
    }
    let mut clock: Vec<(u64, u64)> = out.iter().filter_map(|(_, at, e)| Some((e.unix_ms, (*at)?))).collect();
    clock.sort_unstable();
    Ok(out
        .into_iter()
        .map(|(line, at, e)| {
            let at = at.unwrap_or_else(|| {
                let before = clock.partition_point(|(u, _)| *u <= e.unix_ms);
                before.checked_sub(1).map_or(0, |i| clock[i].1)
            });
            (line, at, e)
        })
        .collect())
}

/// Simulated seconds as MCAP nanoseconds; none for a time no recording can hold.
fn nanos(t: f64) -> Option<u64> {
    let ns = (t * 1e9).round();
    (t.is_finite() && (0.0..=u64::MAX as f64 / 2.0).contains(&ns)).then_some(ns as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A recording named like an existing directory never removes it (unless it is a bag the
    /// caller checked), and leaves no temporary behind.
    #[test]
    fn a_directory_in_the_way_is_never_removed_unless_it_is_a_checked_bag() {
        let dir = std::env::temp_dir().join(format!("deformo-atomically-{}", std::process::id()));
        let target = dir.join("mine");
        std::fs::create_dir_all(&target).unwrap();
        std::fs::write(target.join("notes.txt"), "keep").unwrap();
        let r = atomically(&target, false, |tmp| Ok(std::fs::write(tmp, "recording")?));
        assert!(r.is_err(), "a file cannot replace a directory");
        assert_eq!(std::fs::read_to_string(target.join("notes.txt")).unwrap(), "keep");
        assert!(!dir.join("mine.tmp").exists());
        let r = atomically(&target, true, |tmp| Ok(std::fs::create_dir(tmp)?));
        assert!(r.is_ok() && target.is_dir() && !target.join("notes.txt").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn times_become_nanoseconds_and_nonsense_is_refused() {
        assert_eq!(nanos(0.0), Some(0));
        assert_eq!(nanos(0.01), Some(10_000_000));
        assert_eq!(nanos(12.0), Some(12_000_000_000));
        assert_eq!(nanos(-1.0), None);
        assert_eq!(nanos(f64::NAN), None);
        assert_eq!(nanos(f64::INFINITY), None);
    }
}
