//! The run's records read back: the one typed reader beside [`crate::records::write`]'s writer, for
//! `mission export`, the view's replay, the experiments' runtime runner and the end-to-end
//! tests alike.
//!
//! A records directory (of `mission run`'s world, [`crate::rundir::RunDir`], or of `mission
//! simulate`) holds `mission.toml` (the mission file the run used, copied as it was),
//! `trajectory.csv`, `metrics.csv`, `object.csv` and `object_metrics.csv` with an object,
//! `events.jsonl` wherever nodes ran, and `summary.json` once the run ended.
//!
//! The CSV files are our own simple format — a fixed header, then rows of numbers printed by
//! Rust's shortest round-trip `Display`, no quoting, no escapes, no empty fields — so they are
//! split by hand: `str::parse::<f64>` reads back exactly the f64 the writer printed, which is
//! all a CSV library would add here, and a row is checked against its header either way.
//!
//! **A torn last line** — one without its newline: a row the world is still writing while a
//! page reads the directory, or the tail a run killed mid-write left — is not a record. Every
//! reader leaves it out and says so ([`Table::torn`], [`Events::torn`]), as the view's replay
//! always did and as `sim-world --resume` cuts it (`write::cut_torn_line`). Everything else
//! that does not match what the writer writes is a [`RecordsError`] naming the file and line.

use std::fs::File;
use std::io::{self, BufRead, BufReader};
use std::path::{Path, PathBuf};

use mission::event::EventRecord;
use mission::law::{Dim, Vec3};
use mission::{Mission, SpecError};

use crate::records::write::{self, metrics_header, trajectory_header, Format, METRICS_HEADER, OBJECT_HEADER};
use crate::summary::Summary;

/// Why records cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordsError {
    /// The records directory is not there.
    #[error("{}: no such directory (give a records directory of `mission run` or `mission simulate`)", .0.display())]
    NoDirectory(PathBuf),
    /// A file every records directory holds is not there (the run has not started, or the
    /// directory is not one).
    #[error("{}: no such file (a records directory of `mission run` or `mission simulate` holds it)", .0.display())]
    Missing(PathBuf),
    /// A CSV file without its header line yet: a run that has not flushed its first rows.
    #[error("{} is empty: no header yet (a run that has not written its first rows)", .0.display())]
    Empty(PathBuf),
    /// Reading failed.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    /// A line that is not what the writer writes.
    #[error("{} line {line}: {problem}", path.display())]
    Line { path: PathBuf, line: usize, problem: Problem },
    /// The positions end inside a sample: its rows up to `missing` are there, the rest not (a
    /// run cut short mid-sample; a reader of a run still being written stops before it).
    #[error("{} ends inside the sample at t = {t}: {what} {missing} is missing", path.display())]
    Unfinished { path: PathBuf, t: f64, what: &'static str, missing: usize },
    /// `mission.toml` is not a valid mission (the error names the file and field).
    #[error(transparent)]
    Mission(#[from] SpecError),
    /// `summary.json` is not a summary.
    #[error("{}: {source}", path.display())]
    Summary {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
}

impl RecordsError {
    /// Whether the user must fix it (exit status 2: wrong, missing or unfinished records, or
    /// the wrong directory); only a failure to read is not.
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, RecordsError::Io { .. })
    }
}

/// What is wrong with one line of a record file.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Problem {
    #[error("the header is {found:?}, expected {expected:?}")]
    Header { found: String, expected: String },
    #[error("{found} columns, the header has {expected}")]
    Columns { found: usize, expected: usize },
    #[error("{0:?} is not a number")]
    NotANumber(String),
    #[error("{what} {value} is not an index")]
    NotAnIndex { what: &'static str, value: f64 },
    #[error("{what} is not finite")]
    NotFinite { what: &'static str },
    /// Rows of one sample come in id order, one per robot (or particle).
    #[error("{what} {found} where {what} {expected} was due")]
    OutOfOrder { what: &'static str, found: usize, expected: usize },
    /// Every row of a sample has the sample's time.
    #[error("t = {found} within the sample of t = {sample}")]
    MixedTimes { found: f64, sample: f64 },
    /// A line of `events.jsonl` that is not an event record (of this version).
    #[error("not an event record: {0}")]
    Event(String),
}

fn io_error(path: &Path) -> impl FnOnce(io::Error) -> RecordsError + '_ {
    move |source| match source.kind() {
        io::ErrorKind::NotFound => RecordsError::Missing(path.to_path_buf()),
        _ => RecordsError::Io { path: path.to_path_buf(), source },
    }
}

/// A record file read a whole line at a time; a last line without its newline is left out.
struct Lines {
    path: PathBuf,
    reader: BufReader<File>,
    buf: String,
    /// The line last read, from 1.
    line: usize,
    /// Bytes of the whole lines read.
    bytes: u64,
    torn: bool,
}

impl Lines {
    fn open(path: &Path) -> Result<Lines, RecordsError> {
        let f = File::open(path).map_err(io_error(path))?;
        Ok(Lines {
            path: path.to_path_buf(),
            reader: BufReader::new(f),
            buf: String::new(),
            line: 0,
            bytes: 0,
            torn: false,
        })
    }

    /// The next whole line, without its newline; none at the end (and at a torn last line).
    fn next(&mut self) -> Result<Option<&str>, RecordsError> {
        self.buf.clear();
        let read = self
            .reader
            .read_line(&mut self.buf)
            .map_err(|source| RecordsError::Io { path: self.path.clone(), source })?;
        if read == 0 {
            return Ok(None);
        }
        if !self.buf.ends_with('\n') {
            self.torn = true;
            return Ok(None);
        }
        self.line += 1;
        self.bytes += read as u64;
        Ok(Some(self.buf.trim_end_matches(['\n', '\r'])))
    }

    fn bad(&self, problem: Problem) -> RecordsError {
        RecordsError::Line { path: self.path.clone(), line: self.line, problem }
    }
}

/// A CSV record file: its header, then rows of as many numbers as the header has columns.
pub struct Table {
    lines: Lines,
    header: String,
    columns: usize,
    row: Vec<f64>,
}

impl Table {
    /// Opens `path` and reads its header, which must be `expected` if given.
    pub fn open(path: &Path, expected: Option<&str>) -> Result<Table, RecordsError> {
        let mut lines = Lines::open(path)?;
        let Some(header) = lines.next()?.map(str::to_string) else {
            return Err(RecordsError::Empty(path.to_path_buf()));
        };
        if let Some(want) = expected.filter(|w| *w != header) {
            return Err(lines.bad(Problem::Header { found: header, expected: want.to_string() }));
        }
        let columns = header.split(',').count();
        Ok(Table { lines, header, columns, row: Vec::new() })
    }

    /// The whole file: its header and every row (the end-to-end tests compare files whole).
    pub fn read_all(path: &Path) -> Result<(String, Vec<Vec<f64>>), RecordsError> {
        let mut t = Table::open(path, None)?;
        let mut rows = Vec::new();
        while let Some(r) = t.next_row()? {
            rows.push(r.to_vec());
        }
        Ok((t.header, rows))
    }

    pub fn header(&self) -> &str {
        &self.header
    }

    pub fn path(&self) -> &Path {
        &self.lines.path
    }

    /// The line last read (1: the header).
    pub fn line(&self) -> usize {
        self.lines.line
    }

    /// Bytes of the whole lines read so far, the header's included.
    pub fn bytes_read(&self) -> u64 {
        self.lines.bytes
    }

    /// Whether the file ended in a torn line (left out), once the rows are read to the end.
    pub fn torn(&self) -> bool {
        self.lines.torn
    }

    /// The next row's numbers; none at the end.
    pub fn next_row(&mut self) -> Result<Option<&[f64]>, RecordsError> {
        let Some(l) = self.lines.next()? else { return Ok(None) };
        self.row.clear();
        let mut bad = None;
        for cell in l.split(',') {
            match cell.parse::<f64>() {
                Ok(v) => self.row.push(v),
                Err(_) => {
                    bad = Some(Problem::NotANumber(cell.to_string()));
                    break;
                }
            }
        }
        if let Some(p) = bad {
            return Err(self.lines.bad(p));
        }
        if self.row.len() != self.columns {
            return Err(self.lines.bad(Problem::Columns { found: self.row.len(), expected: self.columns }));
        }
        Ok(Some(&self.row))
    }

    fn bad(&self, problem: Problem) -> RecordsError {
        self.lines.bad(problem)
    }
}

/// A number of a CSV cell that holds an index (a robot, a particle, a target).
pub fn index(x: f64) -> Option<usize> {
    (x.fract() == 0.0 && (0.0..=u32::MAX as f64).contains(&x)).then_some(x as usize)
}

/// A file of positions, one row per body per sample, bodies in id order: `trajectory.csv`
/// (`t,robot,x,y[,z]`) or `object.csv` (`t,particle,x,y`). Read a sample at a time, so a long
/// run of a large team is never held whole.
pub struct Positions {
    table: Table,
    /// Bodies per sample.
    n: usize,
    /// "robot" or "particle".
    what: &'static str,
    /// Unicycles: the fifth column is θ, not z.
    theta: bool,
    /// The headings of the sample last read (unicycles).
    headings: Vec<f64>,
}

impl Positions {
    /// `trajectory.csv` of `n` robots in `format` (`t,robot,x,y[,z|,theta]`).
    pub fn trajectory(path: &Path, format: Format, n: usize) -> Result<Positions, RecordsError> {
        let table = Table::open(path, Some(trajectory_header(format)))?;
        let theta = format.theta;
        Ok(Positions { table, n, what: "robot", theta, headings: vec![0.0; if theta { n } else { 0 }] })
    }

    /// `object.csv` of an object of `particles` particles (2D).
    pub fn object(path: &Path, particles: usize) -> Result<Positions, RecordsError> {
        let table = Table::open(path, Some(OBJECT_HEADER))?;
        Ok(Positions { table, n: particles, what: "particle", theta: false, headings: Vec::new() })
    }

    /// The unicycles' headings θ_i of the sample last read (empty for holonomic robots).
    pub fn headings(&self) -> &[f64] {
        &self.headings
    }

    /// The table underneath (its path, line, bytes read, whether it ended torn).
    pub fn table(&self) -> &Table {
        &self.table
    }

    /// Reads the next sample into `q` (`n` long; z = 0 in 2D) and gives its t; none at the
    /// end. A recorder's robot that never published a pose is NaN in `q` (and its heading):
    /// every reader must leave it out rather than draw it anywhere. A file that ends inside a sample is [`RecordsError::Unfinished`]: a strict reader
    /// refuses it, one of a run still being written stops there.
    pub fn next_sample(&mut self, q: &mut [Vec3]) -> Result<Option<f64>, RecordsError> {
        let what = self.what;
        let mut t0 = None;
        for (i, qi) in q.iter_mut().enumerate().take(self.n) {
            let Some(r) = self.table.next_row()? else {
                let path = self.table.path().to_path_buf();
                return match t0 {
                    None => Ok(None),
                    Some(t) => Err(RecordsError::Unfinished { path, t, what, missing: i }),
                };
            };
            let (t, id) = (r[0], r[1]);
            // A recorder's robot that never published a pose has NaN for every value (issue
            // 33): no position, not a made-up one. A NaN anywhere else is refused below.
            let no_pose = r[2..].iter().all(|x| x.is_nan());
            let fifth = r.get(4).copied().unwrap_or(if no_pose { f64::NAN } else { 0.0 });
            let p = Vec3::new(
                r[2],
                r[3],
                if self.theta {
                    if no_pose {
                        f64::NAN
                    } else {
                        0.0
                    }
                } else {
                    fifth
                },
            );
            if self.theta {
                if !fifth.is_finite() && !no_pose {
                    return Err(self.table.bad(Problem::NotFinite { what: "a heading" }));
                }
                self.headings[i] = fifth;
            }
            if !t.is_finite() {
                return Err(self.table.bad(Problem::NotFinite { what: "t" }));
            }
            match index(id) {
                Some(k) if k == i => {}
                Some(k) => return Err(self.table.bad(Problem::OutOfOrder { what, found: k, expected: i })),
                None => return Err(self.table.bad(Problem::NotAnIndex { what, value: id })),
            }
            let sample = *t0.get_or_insert(t);
            if t != sample {
                return Err(self.table.bad(Problem::MixedTimes { found: t, sample }));
            }
            if !no_pose && !p.iter().all(|x| x.is_finite()) {
                return Err(self.table.bad(Problem::NotFinite { what: "a position" }));
            }
            *qi = p;
        }
        Ok(t0)
    }

    /// Every sample: (t, positions).
    pub fn read_all(mut self) -> Result<Vec<(f64, Vec<Vec3>)>, RecordsError> {
        let mut out = Vec::new();
        let mut q = vec![Vec3::zeros(); self.n];
        while let Some(t) = self.next_sample(&mut q)? {
            out.push((t, q.clone()));
        }
        Ok(out)
    }
}

/// One row of `metrics.csv`: the sample's time and its errors against its active target (read
/// through as `row.gamma`, `row.target`, …).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsRow {
    pub t: f64,
    pub errors: mission::law::SampleErrors,
}

impl std::ops::Deref for MetricsRow {
    type Target = mission::law::SampleErrors;
    fn deref(&self) -> &Self::Target {
        &self.errors
    }
}

/// `metrics.csv`, a row per sample.
pub struct MetricsReader {
    table: Table,
}

impl MetricsReader {
    /// `metrics.csv` of point robots, or (a `min_gap` column) of robots with bodies.
    pub fn open(path: &Path) -> Result<MetricsReader, RecordsError> {
        let table = Table::open(path, None)?;
        let bodies = metrics_header(Format { dim: Dim::D2, theta: false, min_gap: true });
        if table.header() != METRICS_HEADER && table.header() != bodies {
            let found = table.header().to_string();
            return Err(table.bad(Problem::Header { found, expected: format!("{METRICS_HEADER}[,min_gap]") }));
        }
        Ok(MetricsReader { table })
    }

    pub fn table(&self) -> &Table {
        &self.table
    }

    /// The next row; none at the end.
    pub fn next_row(&mut self) -> Result<Option<MetricsRow>, RecordsError> {
        let Some(row) = self.table.next_row()? else { return Ok(None) };
        let (&[t, gamma, e0, e_theta, e_s, target], min_gap) = (&row[..6], row.get(6).copied()) else {
            unreachable!("the header has six or seven columns, and every row as many")
        };
        let target =
            index(target).ok_or_else(|| self.table.bad(Problem::NotAnIndex { what: "target", value: target }))?;
        let errors = mission::law::SampleErrors { gamma, e0, e_theta, e_s, target, min_gap };
        Ok(Some(MetricsRow { t, errors }))
    }

    /// Every row.
    pub fn read_all(mut self) -> Result<Vec<MetricsRow>, RecordsError> {
        let mut out = Vec::new();
        while let Some(r) = self.next_row()? {
            out.push(r);
        }
        Ok(out)
    }
}

/// A line of `events.jsonl` that parsed.
#[derive(Clone, Debug, PartialEq)]
pub struct EventLine {
    /// Its line in the file, from 1.
    pub line: usize,
    pub record: EventRecord,
}

/// `events.jsonl`, read: the lines that parsed, those that did not (a complete line of
/// another version, say), and whether a torn last line was left out.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Events {
    pub lines: Vec<EventLine>,
    /// (line, why) of each complete line that is not an event record.
    pub unparsed: Vec<(usize, String)>,
    pub torn: bool,
    path: PathBuf,
}

impl Events {
    /// Reads `path`; none when there is no such file (a run without nodes writes none). Empty
    /// lines are skipped.
    pub fn read(path: &Path) -> Result<Events, RecordsError> {
        let mut events = Events { path: path.to_path_buf(), ..Events::default() };
        let mut lines = match Lines::open(path) {
            Ok(l) => l,
            Err(RecordsError::Missing(_)) => return Ok(events),
            Err(e) => return Err(e),
        };
        while let Some(l) = lines.next()? {
            if l.trim().is_empty() {
                continue;
            }
            match serde_json::from_str::<EventRecord>(l) {
                Ok(record) => events.lines.push(EventLine { line: lines.line, record }),
                Err(e) => events.unparsed.push((lines.line, e.to_string())),
            }
        }
        events.torn = lines.torn;
        Ok(events)
    }

    /// The lines, or the first that is not an event record as an error.
    pub fn strict(self) -> Result<Vec<EventLine>, RecordsError> {
        match self.unparsed.into_iter().next() {
            Some((line, why)) => Err(RecordsError::Line { path: self.path, line, problem: Problem::Event(why) }),
            None => Ok(self.lines),
        }
    }

    /// The records alone, in file order.
    pub fn records(&self) -> impl Iterator<Item = &EventRecord> {
        self.lines.iter().map(|l| &l.record)
    }
}

/// Reads the mission file at `path` (a records directory's `mission.toml`, or the one given
/// in its place).
pub fn read_mission(path: &Path) -> Result<Mission, RecordsError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    Ok(Mission::parse(&path.display().to_string(), &text)?)
}

/// Reads `summary.json` at `path` (there once the run ended).
pub fn read_summary(path: &Path) -> Result<Summary, RecordsError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    serde_json::from_str(&text).map_err(|source| RecordsError::Summary { path: path.to_path_buf(), source })
}

/// A records directory, its files by name.
#[derive(Clone, Debug)]
pub struct RecordsDir {
    dir: PathBuf,
}

impl RecordsDir {
    /// `dir`, which must be a directory (what is in it is read when asked for).
    pub fn open(dir: &Path) -> Result<RecordsDir, RecordsError> {
        if !dir.is_dir() {
            return Err(RecordsError::NoDirectory(dir.to_path_buf()));
        }
        Ok(RecordsDir { dir: dir.to_path_buf() })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The path of the file `name` in it.
    pub fn file(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The mission the run used (`mission.toml`).
    pub fn mission(&self) -> Result<Mission, RecordsError> {
        read_mission(&self.file(write::MISSION))
    }

    /// `trajectory.csv`, for `mission`'s team.
    pub fn trajectory(&self, mission: &Mission) -> Result<Positions, RecordsError> {
        Positions::trajectory(&self.file(write::TRAJECTORY), Format::of(mission), mission.n())
    }

    pub fn metrics(&self) -> Result<MetricsReader, RecordsError> {
        MetricsReader::open(&self.file(write::METRICS))
    }

    /// `object.csv`, of an object of `particles` particles.
    pub fn object(&self, particles: usize) -> Result<Positions, RecordsError> {
        Positions::object(&self.file(write::OBJECT), particles)
    }

    /// `events.jsonl` (none without nodes).
    pub fn events(&self) -> Result<Events, RecordsError> {
        Events::read(&self.file(write::EVENTS))
    }

    pub fn summary(&self) -> Result<Summary, RecordsError> {
        read_summary(&self.file(write::SUMMARY))
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;

    use mission::event::{Event, Source};
    use mission::law::Target;

    use super::*;
    use crate::reach::Sample;
    use crate::records::write::{Record, Records};

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("deformo-records-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn mission(file: &str) -> Mission {
        Mission::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions").join(file)).unwrap()
    }

    /// Positions no short decimal keeps: thirds, sevenths, tiny and large magnitudes, −0.
    fn awkward(k: u64, n: usize) -> Vec<Vec3> {
        (0..n)
            .map(|i| {
                let a = (k as f64 + 1.0) / 3.0 + i as f64 / 7.0;
                Vec3::new(a, -a * 1e-200 + i as f64, if i == 0 { -0.0 } else { a * 1e12 })
            })
            .collect()
    }

    /// Writes `samples` samples of `m` through the writer ([`Records`]) into `dir`; returns
    /// what was written.
    fn write(dir: &Path, m: &Mission, samples: u64, events: &[EventRecord]) -> Vec<Record> {
        let mut w = Records::create(dir, Format::of(m), false, true).unwrap();
        let f = m.formation();
        let target: Target = m.targets[0].target;
        let mut written = Vec::new();
        for k in 0..samples {
            let mut q = awkward(k, m.n());
            if m.dim == Dim::D2 {
                q.iter_mut().for_each(|p| p.z = 0.0);
            }
            let metrics = f.snapshot(&q, &target).metrics(&q);
            let t = k as f64 * 0.1;
            let sample = Sample {
                k,
                t,
                metrics,
                target: k as usize % 2,
                reached: None,
                live: vec![],
                inside: false,
                retarget: None,
            };
            let headings =
                if m.world.unicycle.is_some() { (0..m.n()).map(|i| i as f64 / 3.0 - 1.0).collect() } else { vec![] };
            let min_gap = m.safety.map(|_| k as f64 / 7.0 - 0.1);
            let r = Record { sample, q, headings, min_gap, object: None };
            w.write(&r).unwrap();
            written.push(r);
        }
        for e in events {
            w.event(e).unwrap();
        }
        w.sync_lengths().unwrap();
        written
    }

    fn event(t: Option<f64>, event: Event) -> EventRecord {
        EventRecord { t, unix_ms: 1_700_000_000_123, source: Source::World, id: Some(2), event }
    }

    fn check_round_trip(m: &Mission, name: &str) {
        let dir = temp(name);
        let events =
            [event(Some(0.0), Event::WorldStart { lockstep: true }), event(None, Event::LiveSet { live: vec![0, 2] })];
        let written = write(&dir, m, 7, &events);
        let rd = RecordsDir::open(&dir).unwrap();
        let mut traj = rd.trajectory(m).unwrap();
        let mut metrics = rd.metrics().unwrap();
        let mut q = vec![Vec3::zeros(); m.n()];
        for r in &written {
            // Bit for bit: the writer prints the shortest representation that reads back.
            assert_eq!(traj.next_sample(&mut q).unwrap(), Some(r.sample.t));
            for (a, b) in q.iter().zip(&r.q) {
                for k in 0..3 {
                    assert_eq!(a[k].to_bits(), b[k].to_bits(), "{a:?} vs {b:?}");
                }
            }
            assert_eq!(traj.headings(), &r.headings[..]);
            let row = metrics.next_row().unwrap().unwrap();
            let want = &r.sample.metrics;
            assert_eq!(
                (row.t, row.gamma, row.e0, row.e_theta, row.e_s, row.target, row.min_gap),
                (r.sample.t, want.gamma, want.e_0.norm(), want.e_theta, want.e_s, r.sample.target, r.min_gap)
            );
        }
        assert_eq!(traj.next_sample(&mut q).unwrap(), None);
        assert_eq!(metrics.next_row().unwrap(), None);
        assert!(!traj.table().torn());
        let ev = rd.events().unwrap();
        assert_eq!(ev.records().cloned().collect::<Vec<_>>(), events.to_vec());
        assert_eq!(ev.lines.iter().map(|l| l.line).collect::<Vec<_>>(), [1, 2]);
        assert!(ev.unparsed.is_empty() && !ev.torn);
    }

    #[test]
    fn a_2d_run_reads_back_exactly_as_written() {
        check_round_trip(&mission("hexagon.toml"), "2d");
    }

    #[test]
    fn a_unicycle_run_with_bodies_reads_back_its_headings_and_gaps() {
        let m = mission("turtlebots.toml");
        assert!(m.world.unicycle.is_some() && m.safety.is_some());
        check_round_trip(&m, "bodies");
    }

    /// Issue 33: a recorder's robot that never published a pose is written NaN in every
    /// column but t and robot, and read back as no position (NaN), its peers bit for bit; a
    /// NaN in only some columns is still refused (`wrong_records_are_named_by_file_and_line`).
    #[test]
    fn a_robot_with_no_pose_is_written_and_read_back_as_none() {
        let m = mission("turtlebots.toml");
        let dir = temp("no-pose");
        let mut w = Records::create(&dir, Format::of(&m), false, true).unwrap();
        let mut q: Vec<Vec3> = (0..m.n()).map(|i| Vec3::new(i as f64 + 0.5, -1.25, 0.0)).collect();
        let mut headings: Vec<f64> = (0..m.n()).map(|i| i as f64 / 4.0).collect();
        q[2] = Vec3::repeat(f64::NAN);
        headings[2] = f64::NAN;
        let sample = Sample {
            k: 0,
            t: 0.0,
            metrics: m.formation().snapshot(&q, &m.targets[0].target).metrics(&q),
            target: 0,
            reached: None,
            live: vec![0, 1, 3, 4, 5],
            inside: false,
            retarget: None,
        };
        w.write(&Record { sample, q: q.clone(), headings: headings.clone(), min_gap: Some(0.3), object: None })
            .unwrap();
        w.sync_lengths().unwrap();
        let text = std::fs::read_to_string(dir.join(write::TRAJECTORY)).unwrap();
        assert!(text.lines().any(|l| l == "0,2,NaN,NaN,NaN"), "{text}");
        let mut traj = RecordsDir::open(&dir).unwrap().trajectory(&m).unwrap();
        let mut back = vec![Vec3::zeros(); m.n()];
        assert_eq!(traj.next_sample(&mut back).unwrap(), Some(0.0));
        assert!(back[2].iter().all(|x| x.is_nan()) && traj.headings()[2].is_nan());
        for i in [0, 1, 3, 4, 5] {
            assert_eq!((back[i], traj.headings()[i]), (q[i], headings[i]), "robot {i}");
        }
    }

    #[test]
    fn a_3d_run_reads_back_exactly_as_written() {
        let m = mission("fingertips-3d.toml");
        assert_eq!(m.dim, Dim::D3);
        check_round_trip(&m, "3d");
    }

    #[test]
    fn the_mission_and_summary_of_a_simulated_run_read_back() {
        let dir = temp("sim");
        let m = mission("hexagon.toml").with_world_toml("duration_s = 0.5").unwrap();
        std::fs::write(dir.join(write::MISSION), m.to_toml()).unwrap();
        let summary = crate::simulate_as(
            &m,
            Some(&dir),
            &crate::SimOptions { free_running: true, ..Default::default() },
            &|| 0.0,
        )
        .unwrap();
        let rd = RecordsDir::open(&dir).unwrap();
        assert_eq!(rd.mission().unwrap().to_toml(), m.to_toml());
        assert_eq!(rd.summary().unwrap(), summary);
        let samples = rd.trajectory(&m).unwrap().read_all().unwrap();
        assert_eq!(samples.len() as u64, summary.steps + 1);
        assert_eq!(rd.metrics().unwrap().read_all().unwrap().len(), samples.len());
        let events = rd.events().unwrap().strict().unwrap();
        assert!(events.iter().any(|l| l.record.event == Event::WorldStart { lockstep: false }), "{events:?}");
    }

    /// What a crash in mid-write leaves: the torn line is no record, in any file.
    #[test]
    fn a_torn_last_line_is_left_out_and_said() {
        let dir = temp("torn");
        let m = mission("hexagon.toml");
        write(&dir, &m, 3, &[event(Some(0.0), Event::WorldStart { lockstep: false })]);
        for f in [write::TRAJECTORY, write::METRICS, write::EVENTS] {
            let mut file = std::fs::OpenOptions::new().append(true).open(dir.join(f)).unwrap();
            file.write_all(b"0.3,0,0.12").unwrap();
        }
        let rd = RecordsDir::open(&dir).unwrap();
        let mut traj = rd.trajectory(&m).unwrap();
        let mut q = vec![Vec3::zeros(); m.n()];
        let mut n = 0;
        while traj.next_sample(&mut q).unwrap().is_some() {
            n += 1;
        }
        assert!(n == 3 && traj.table().torn());
        let mut metrics = rd.metrics().unwrap();
        let mut rows = 0;
        while metrics.next_row().unwrap().is_some() {
            rows += 1;
        }
        assert!(rows == 3 && metrics.table().torn());
        let ev = rd.events().unwrap();
        assert!(ev.torn && ev.unparsed.is_empty() && ev.lines.len() == 1, "{ev:?}");
        // A torn header is no header yet.
        std::fs::write(dir.join("object.csv"), "t,parti").unwrap();
        assert!(matches!(rd.object(4), Err(RecordsError::Empty(_))));
    }

    #[test]
    fn wrong_records_are_named_by_file_and_line() {
        let dir = temp("wrong");
        let m = mission("hexagon.toml");
        let traj = dir.join(write::TRAJECTORY);
        let read = |text: &str| {
            std::fs::write(&traj, text).unwrap();
            let e = Positions::trajectory(&traj, Format::of(&m), 2).and_then(|p| p.read_all()).unwrap_err();
            assert!(e.is_bad_input(), "{e}");
            e.to_string()
        };
        let at = |line: usize, what: &str| format!("{} line {line}: {what}", traj.display());
        assert_eq!(read("t,robot,x,y,z\n"), at(1, "the header is \"t,robot,x,y,z\", expected \"t,robot,x,y\""));
        assert_eq!(read("t,robot,x,y\n0,0,1,2\n0,1,1\n"), at(3, "3 columns, the header has 4"));
        assert_eq!(read("t,robot,x,y\n0,0,1,x2\n"), at(2, "\"x2\" is not a number"));
        assert_eq!(read("t,robot,x,y\n0,1,1,2\n"), at(2, "robot 1 where robot 0 was due"));
        assert_eq!(read("t,robot,x,y\n0,0.5,1,2\n"), at(2, "robot 0.5 is not an index"));
        assert_eq!(read("t,robot,x,y\n0,0,1,2\n0.1,1,1,2\n"), at(3, "t = 0.1 within the sample of t = 0"));
        assert_eq!(read("t,robot,x,y\n0,0,NaN,2\n"), at(2, "a position is not finite"));
        assert_eq!(
            read("t,robot,x,y\n0,0,1,2\n0,1,1,2\n0.5,0,1,2\n"),
            format!("{} ends inside the sample at t = 0.5: robot 1 is missing", traj.display())
        );
        let e = RecordsDir::open(&dir).unwrap().mission().unwrap_err();
        assert_eq!(e.to_string(), RecordsError::Missing(dir.join("mission.toml")).to_string());
        assert!(e.to_string().contains("mission.toml: no such file"), "{e}");
        let e = RecordsDir::open(&dir.join("nowhere")).unwrap_err();
        assert!(e.to_string().contains("nowhere: no such directory") && e.is_bad_input(), "{e}");
        std::fs::write(dir.join(write::EVENTS), "{\"t\":1}\n\n{\"torn").unwrap();
        let ev = RecordsDir::open(&dir).unwrap().events().unwrap();
        assert_eq!((ev.unparsed.len(), ev.torn), (1, true));
        let e = ev.strict().unwrap_err().to_string();
        assert!(e.starts_with(&format!("{} line 1: not an event record: ", dir.join("events.jsonl").display())), "{e}");
        std::fs::write(dir.join(write::METRICS), format!("{METRICS_HEADER}\n0,1,2,3,4,-1\n")).unwrap();
        let e = RecordsDir::open(&dir).unwrap().metrics().unwrap().read_all().unwrap_err();
        assert!(e.to_string().ends_with("line 2: target -1 is not an index"), "{e}");
        std::fs::write(dir.join(write::SUMMARY), "{}").unwrap();
        assert!(matches!(RecordsDir::open(&dir).unwrap().summary(), Err(RecordsError::Summary { .. })));
    }

    #[test]
    fn indices_are_whole_and_in_range() {
        assert_eq!(index(3.0), Some(3));
        assert_eq!(index(2.5), None);
        assert_eq!(index(-1.0), None);
    }
}
