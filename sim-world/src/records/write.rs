//! The run's records: `trajectory.csv`, `metrics.csv`, `object.csv` and `object_metrics.csv`,
//! `events.jsonl`, `summary.json`.
//!
//! One format for every producer (the centralized simulator, the networked world), so the same
//! tools read both. Rows are written whole, one `write_all` per line, and floats are printed
//! with Rust's shortest round-trip representation (full f64 precision). Their one reader is
//! [`crate::records::read`].

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use mission::event::EventRecord;
use mission::law::{Dim, Metrics, Vec3};
use serde::Serialize;

use crate::object::ObjectDeformation;
use crate::reach::Sample;
use crate::summary::Summary;

/// The files of a records directory ([`crate::records::read`] reads them back).
pub const MISSION: &str = "mission.toml";
pub const TRAJECTORY: &str = "trajectory.csv";
pub const METRICS: &str = "metrics.csv";
pub const OBJECT: &str = "object.csv";
pub const OBJECT_METRICS: &str = "object_metrics.csv";
pub const EVENTS: &str = "events.jsonl";
pub const SUMMARY: &str = "summary.json";
/// A world process's checkpoint ([`crate::rundir`]).
pub const CHECKPOINT: &str = "checkpoint.json";

/// What a mission's robot records hold: its dimension, the unicycles' headings (`theta` in
/// `trajectory.csv`, so that the bodies' contact can be measured from the records alone) and,
/// for robots with bodies (`[safety]`), the smallest gap of each tick (`min_gap` in
/// `metrics.csv`). Point robots keep the paper's columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Format {
    pub dim: Dim,
    pub theta: bool,
    pub min_gap: bool,
}

impl Format {
    pub fn of(m: &mission::Mission) -> Format {
        Format { dim: m.dim, theta: m.world.unicycle.is_some(), min_gap: m.safety.is_some() }
    }
}

/// Header of `trajectory.csv`.
pub fn trajectory_header(f: Format) -> &'static str {
    match (f.dim, f.theta) {
        (Dim::D2, false) => "t,robot,x,y",
        (Dim::D2, true) => "t,robot,x,y,theta",
        (Dim::D3, _) => "t,robot,x,y,z",
    }
}

/// Header of `metrics.csv` for point robots.
pub const METRICS_HEADER: &str = "t,gamma,e0,e_theta,e_s,target";

/// Header of `metrics.csv`.
pub fn metrics_header(f: Format) -> &'static str {
    if f.min_gap {
        "t,gamma,e0,e_theta,e_s,target,min_gap"
    } else {
        METRICS_HEADER
    }
}

/// Appends rows to `trajectory.csv` and `metrics.csv` in a directory.
pub struct Recorder {
    format: Format,
    dir: PathBuf,
    trajectory: BufWriter<File>,
    metrics: BufWriter<File>,
    line: String,
}

impl Recorder {
    /// Creates `dir` (if needed) and fresh record files with their headers.
    pub fn create(dir: &Path, format: Format) -> io::Result<Recorder> {
        std::fs::create_dir_all(dir)?;
        let mut trajectory = BufWriter::new(File::create(dir.join(TRAJECTORY))?);
        let mut metrics = BufWriter::new(File::create(dir.join(METRICS))?);
        writeln!(trajectory, "{}", trajectory_header(format))?;
        writeln!(metrics, "{}", metrics_header(format))?;
        Ok(Recorder { format, dir: dir.to_path_buf(), trajectory, metrics, line: String::new() })
    }

    /// Opens existing record files for appending (a resumed run).
    pub fn append(dir: &Path, format: Format) -> io::Result<Recorder> {
        let open = |name: &str| OpenOptions::new().append(true).open(dir.join(name));
        Ok(Recorder {
            format,
            dir: dir.to_path_buf(),
            trajectory: BufWriter::new(open(TRAJECTORY)?),
            metrics: BufWriter::new(open(METRICS)?),
            line: String::new(),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// One trajectory row per robot, in robot order (with the unicycles' `headings`). A robot
    /// with no position (a recorder's robot that never published, issue 33) is NaN in `q` and
    /// is written as `NaN` in every column but `t` and `robot`: the row is there, so a sample
    /// is whole, but no position is made up.
    pub fn positions(&mut self, t: f64, q: &[Vec3], headings: &[f64]) -> io::Result<()> {
        use std::fmt::Write as _;
        for (i, p) in q.iter().enumerate() {
            self.line.clear();
            let _ = match (self.format.dim, headings.get(i).filter(|_| self.format.theta)) {
                (Dim::D2, None) => writeln!(self.line, "{t},{i},{},{}", p.x, p.y),
                (Dim::D2, Some(th)) => writeln!(self.line, "{t},{i},{},{},{th}", p.x, p.y),
                (Dim::D3, _) => writeln!(self.line, "{t},{i},{},{},{}", p.x, p.y, p.z),
            };
            self.trajectory.write_all(self.line.as_bytes())?;
        }
        Ok(())
    }

    /// One metrics row (with the tick's smallest gap between bodies, if they have any).
    pub fn metrics(&mut self, t: f64, m: &Metrics, target: usize, min_gap: Option<f64>) -> io::Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        let _ = write!(self.line, "{t},{},{},{},{},{target}", m.gamma, m.e_0.norm(), m.e_theta, m.e_s);
        if self.format.min_gap {
            let _ = write!(self.line, ",{}", min_gap.unwrap_or(f64::INFINITY));
        }
        self.line.push('\n');
        self.metrics.write_all(self.line.as_bytes())
    }

    /// Pushes buffered rows to the OS.
    pub fn flush(&mut self) -> io::Result<()> {
        self.trajectory.flush()?;
        self.metrics.flush()
    }

    /// Byte lengths of trajectory.csv and metrics.csv as flushed so far.
    pub fn lengths(&mut self) -> io::Result<(u64, u64)> {
        self.flush()?;
        Ok((self.trajectory.get_ref().metadata()?.len(), self.metrics.get_ref().metadata()?.len()))
    }

    /// Flushes and asks the OS to put the rows on disk (for checkpoints).
    pub fn sync(&mut self) -> io::Result<()> {
        self.flush()?;
        self.trajectory.get_ref().sync_data()?;
        self.metrics.get_ref().sync_data()
    }
}

/// Writes pretty JSON to `path` atomically (temp file, sync, rename): a crash never leaves a
/// half-written summary.
pub fn write_json_atomic(path: &Path, value: &impl Serialize) -> io::Result<()> {
    let tmp = path.with_extension("json.tmp");
    {
        // Serialised in memory and written at once: serde_json on a bare `File` makes a
        // system call per token (≈ 900 for a checkpoint at N = 6, several per control tick
        // at the world's checkpoint rate; issue 24).
        let mut bytes = serde_json::to_vec_pretty(value).map_err(io::Error::other)?;
        bytes.push(b'\n');
        let mut f = File::create(&tmp)?;
        f.write_all(&bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    // The rename itself is durable only once the directory is synced.
    if let Some(dir) = path.parent() {
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Whether `path` can be cut back to `len` bytes at a row's end: the file holds at least that
/// many bytes, and byte `len − 1` ends a line (or `len` is 0).
pub fn check_cut(path: &Path, len: u64) -> Result<(), String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|e| format!("cannot open it: {e}"))?;
    let size = f.metadata().map_err(|e| e.to_string())?.len();
    if len > size {
        return Err(format!("it points at byte {len}, the file has {size}"));
    }
    if len == 0 {
        return Ok(());
    }
    f.seek(SeekFrom::Start(len - 1)).map_err(|e| e.to_string())?;
    let mut b = [0u8; 1];
    f.read_exact(&mut b).map_err(|e| e.to_string())?;
    if b[0] != b'\n' {
        return Err(format!("byte {len} is inside a row, not at a row's end"));
    }
    Ok(())
}

/// Cuts `path` to `len` bytes (a resumed run drops what followed its checkpoint).
pub fn truncate(path: &Path, len: u64) -> io::Result<()> {
    let f = OpenOptions::new().write(true).open(path)?;
    if f.metadata()?.len() < len {
        return Err(io::Error::other(format!("{} is shorter than its checkpoint says", path.display())));
    }
    f.set_len(len)?;
    f.sync_all()
}

/// Cuts a torn last line (one without its newline) off `path`; returns the bytes removed.
pub fn cut_torn_line(path: &Path) -> io::Result<u64> {
    let data = std::fs::read(path)?;
    let keep = match data.iter().rposition(|&b| b == b'\n') {
        Some(i) => i + 1,
        None => 0,
    };
    let removed = (data.len() - keep) as u64;
    if removed > 0 {
        let f = OpenOptions::new().write(true).open(path)?;
        f.set_len(keep as u64)?;
        f.sync_all()?;
    }
    Ok(removed)
}

/// One control sample as recorded: the sample, the true positions, the object.
#[derive(Clone, Debug, PartialEq)]
pub struct Record {
    pub sample: Sample,
    pub q: Vec<Vec3>,
    /// The unicycles' headings θ_i (empty for holonomic robots).
    pub headings: Vec<f64>,
    /// The smallest body-to-body gap measured over the tick that led here (robots with
    /// bodies only).
    pub min_gap: Option<f64>,
    pub object: Option<ObjectSample>,
}

/// The object's particles and deformation at a sample.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectSample {
    pub x: Vec<Vec3>,
    pub deformation: ObjectDeformation,
}

/// Header of `object.csv`: one row per particle per sample.
pub const OBJECT_HEADER: &str = "t,particle,x,y";
/// Header of `object_metrics.csv`: γ_obj with the similarity and with the rotation only.
pub const OBJECT_METRICS_HEADER: &str = "t,gamma_obj,gamma_obj_rot";

/// Writes the object's records beside `trajectory.csv`: `object.csv` and `object_metrics.csv`
/// (separate files, so the robot records keep their format whether or not there is an object).
pub struct ObjectRecorder {
    particles: BufWriter<File>,
    metrics: BufWriter<File>,
    line: String,
}

impl ObjectRecorder {
    pub fn create(dir: &Path) -> io::Result<ObjectRecorder> {
        std::fs::create_dir_all(dir)?;
        let mut particles = BufWriter::new(File::create(dir.join(OBJECT))?);
        let mut metrics = BufWriter::new(File::create(dir.join(OBJECT_METRICS))?);
        writeln!(particles, "{OBJECT_HEADER}")?;
        writeln!(metrics, "{OBJECT_METRICS_HEADER}")?;
        Ok(ObjectRecorder { particles, metrics, line: String::new() })
    }

    /// Opens existing object records for appending (a resumed run).
    pub fn append(dir: &Path) -> io::Result<ObjectRecorder> {
        let open = |name: &str| OpenOptions::new().append(true).open(dir.join(name));
        Ok(ObjectRecorder {
            particles: BufWriter::new(open(OBJECT)?),
            metrics: BufWriter::new(open(OBJECT_METRICS)?),
            line: String::new(),
        })
    }

    /// Byte lengths of object.csv and object_metrics.csv as flushed so far (synced to disk).
    pub fn sync_lengths(&mut self) -> io::Result<(u64, u64)> {
        self.flush()?;
        self.particles.get_ref().sync_data()?;
        self.metrics.get_ref().sync_data()?;
        Ok((self.particles.get_ref().metadata()?.len(), self.metrics.get_ref().metadata()?.len()))
    }

    pub fn sample(&mut self, t: f64, o: &ObjectSample) -> io::Result<()> {
        use std::fmt::Write as _;
        for (i, p) in o.x.iter().enumerate() {
            self.line.clear();
            let _ = writeln!(self.line, "{t},{i},{},{}", p.x, p.y);
            self.particles.write_all(self.line.as_bytes())?;
        }
        self.line.clear();
        let _ = writeln!(self.line, "{t},{},{}", o.deformation.gamma, o.deformation.gamma_rot);
        self.metrics.write_all(self.line.as_bytes())
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.particles.flush()?;
        self.metrics.flush()
    }
}

/// Byte lengths of the records at a checkpoint: the files hold exactly the samples before it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct RecordLengths {
    pub trajectory_bytes: u64,
    pub metrics_bytes: u64,
    /// object.csv and object_metrics.csv, when the mission carries an object.
    #[serde(default)]
    pub object_bytes: Option<(u64, u64)>,
}

/// Every record file of one run directory.
pub struct Records {
    dir: PathBuf,
    rec: Recorder,
    obj: Option<ObjectRecorder>,
    events: Option<File>,
}

impl Records {
    /// Fresh records in `dir` (created if needed): trajectory and metrics, the object's when
    /// `object`, and `events.jsonl` (emptied) when `events`.
    pub fn create(dir: &Path, format: Format, object: bool, events: bool) -> io::Result<Records> {
        let rec = Recorder::create(dir, format)?;
        let obj = if object { Some(ObjectRecorder::create(dir)?) } else { None };
        let events = if events {
            let f = OpenOptions::new().create(true).append(true).open(dir.join(EVENTS))?;
            f.set_len(0)?;
            Some(f)
        } else {
            None
        };
        Ok(Records { dir: dir.to_path_buf(), rec, obj, events })
    }

    /// The records of `dir` opened for appending (a resumed run, already cut to its checkpoint).
    pub fn append(dir: &Path, format: Format, object: bool) -> io::Result<Records> {
        let rec = Recorder::append(dir, format)?;
        let obj = if object { Some(ObjectRecorder::append(dir)?) } else { None };
        let events = Some(OpenOptions::new().create(true).append(true).open(dir.join(EVENTS))?);
        Ok(Records { dir: dir.to_path_buf(), rec, obj, events })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Appends one sample's rows.
    pub fn write(&mut self, r: &Record) -> io::Result<()> {
        let t = r.sample.t;
        self.rec.positions(t, &r.q, &r.headings)?;
        if let (Some(w), Some(o)) = (self.obj.as_mut(), &r.object) {
            w.sample(t, o)?;
        }
        self.rec.metrics(t, &r.sample.metrics, r.sample.target, r.min_gap)
    }

    /// Appends a tick's metrics only (its positions thinned out, `mission simulate --every`).
    pub fn write_metrics(&mut self, r: &Record) -> io::Result<()> {
        self.rec.metrics(r.sample.t, &r.sample.metrics, r.sample.target, r.min_gap)
    }

    /// Appends one event line. One write of the whole line (O_APPEND): a crash never leaves
    /// half an event, and other writers (`mission run`'s fault lines) never interleave within
    /// a line.
    pub fn event(&mut self, e: &EventRecord) -> io::Result<()> {
        match self.events.as_mut() {
            Some(f) => f.write_all(e.to_line().as_bytes()),
            None => Ok(()),
        }
    }

    /// Syncs every record to disk and returns their lengths (for a checkpoint, which must
    /// never point past what is on disk).
    pub fn sync_lengths(&mut self) -> io::Result<RecordLengths> {
        self.rec.sync()?;
        let (trajectory_bytes, metrics_bytes) = self.rec.lengths()?;
        let object_bytes = self.obj.as_mut().map(ObjectRecorder::sync_lengths).transpose()?;
        Ok(RecordLengths { trajectory_bytes, metrics_bytes, object_bytes })
    }

    /// Flushes the rows and writes `summary.json` atomically.
    pub fn finish(&mut self, s: &Summary) -> io::Result<()> {
        self.rec.flush()?;
        if let Some(o) = self.obj.as_mut() {
            o.flush()?;
        }
        write_json_atomic(&self.dir.join(SUMMARY), s)
    }
}

/// [`Records`] written as a run goes, on the caller's thread or (`background`) on one of their
/// own (issue 35: formatting a 1 000-robot team's rows at full precision is a tenth of its
/// tick, which the stepping thread need not wait for). The rows go through a bounded channel
/// in order, so the files are the same bytes either way; the thread's first error stops it
/// and is returned by the next call or by [`Writer::close`].
pub struct Writer {
    inline: Option<Records>,
    /// Jobs not yet sent: they go [`CHUNK`] at a time, as one wake-up of the thread each.
    pending: Vec<Job>,
    tx: Option<std::sync::mpsc::SyncSender<Vec<Job>>>,
    thread: Option<std::thread::JoinHandle<io::Result<Records>>>,
}

/// What the stepping thread hands the records' thread.
enum Job {
    /// A sample's rows, or (`true`) its metrics only.
    Row(Box<Record>, bool),
    Event(EventRecord),
}

impl Job {
    /// The job done on `records`, wherever they are written.
    fn apply(self, records: &mut Records) -> io::Result<()> {
        match self {
            Job::Row(r, true) => records.write_metrics(&r),
            Job::Row(r, false) => records.write(&r),
            Job::Event(e) => records.event(&e),
        }
    }
}

/// Jobs a chunk for the records' thread: a wake-up a sample cost as much as its formatting
/// at 100 robots.
const CHUNK: usize = 16;

/// Chunks in flight to the records' thread, at most: a bound on the memory they hold.
const IN_FLIGHT: usize = 8;

impl Writer {
    pub fn new(records: Records, background: bool) -> io::Result<Writer> {
        if !background {
            return Ok(Writer { inline: Some(records), pending: Vec::new(), tx: None, thread: None });
        }
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<Job>>(IN_FLIGHT);
        let thread = std::thread::Builder::new().name("records".into()).spawn(move || {
            let mut records = records;
            for job in rx.into_iter().flatten() {
                job.apply(&mut records)?;
            }
            Ok(records)
        })?;
        Ok(Writer { inline: None, pending: Vec::with_capacity(CHUNK), tx: Some(tx), thread: Some(thread) })
    }

    /// Appends a sample's rows, or (`metrics_only`) its metrics row alone.
    pub fn write(&mut self, r: Box<Record>, metrics_only: bool) -> io::Result<()> {
        self.send(Job::Row(r, metrics_only))
    }

    /// Appends one event line.
    pub fn event(&mut self, e: EventRecord) -> io::Result<()> {
        self.send(Job::Event(e))
    }

    fn send(&mut self, job: Job) -> io::Result<()> {
        if let Some(r) = self.inline.as_mut() {
            return job.apply(r);
        }
        self.pending.push(job);
        if self.pending.len() < CHUNK {
            return Ok(());
        }
        let chunk = std::mem::replace(&mut self.pending, Vec::with_capacity(CHUNK));
        if self.tx.as_ref().is_some_and(|tx| tx.send(chunk).is_ok()) {
            return Ok(());
        }
        // The thread stopped: at an error, which is the answer.
        self.join().map(drop)
    }

    /// Waits for the records' thread to write everything sent: the records, or its error.
    fn join(&mut self) -> io::Result<Records> {
        if let Some(r) = self.inline.take() {
            return Ok(r);
        }
        // The last chunk (if the thread stopped at an error, its answer comes below).
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(std::mem::take(&mut self.pending));
        }
        match self.thread.take().map(std::thread::JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(io::Error::other("the records' thread panicked")),
            None => Err(io::Error::other("the records were already finished")),
        }
    }

    /// Waits for every row sent to be written: the records, to [`Records::finish`].
    pub fn close(mut self) -> io::Result<Records> {
        self.join()
    }
}

impl Drop for Writer {
    /// A run that failed still waits for its rows to be written: no thread outlives it.
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.join();
        }
    }
}
