//! The run's records: `trajectory.csv`, `metrics.csv` and `summary.json`.
//!
//! One format for every producer (the centralized simulator, the networked world), so the same
//! tools read both. Rows are written whole, one `write_all` per line, and floats are printed
//! with Rust's shortest round-trip representation (full f64 precision).

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use mission::law::{Dim, Metrics, Vec3};
use serde::Serialize;

use crate::reach::TargetOutcome;

/// Header of `trajectory.csv`.
pub fn trajectory_header(dim: Dim) -> &'static str {
    match dim {
        Dim::D2 => "t,robot,x,y",
        Dim::D3 => "t,robot,x,y,z",
    }
}

/// Header of `metrics.csv`.
pub const METRICS_HEADER: &str = "t,gamma,e0,e_theta,e_s,target";

/// Appends rows to `trajectory.csv` and `metrics.csv` in a directory.
pub struct Recorder {
    dim: Dim,
    dir: PathBuf,
    trajectory: BufWriter<File>,
    metrics: BufWriter<File>,
    line: String,
}

impl Recorder {
    /// Creates `dir` (if needed) and fresh record files with their headers.
    pub fn create(dir: &Path, dim: Dim) -> io::Result<Recorder> {
        std::fs::create_dir_all(dir)?;
        let mut trajectory = BufWriter::new(File::create(dir.join("trajectory.csv"))?);
        let mut metrics = BufWriter::new(File::create(dir.join("metrics.csv"))?);
        writeln!(trajectory, "{}", trajectory_header(dim))?;
        writeln!(metrics, "{METRICS_HEADER}")?;
        Ok(Recorder { dim, dir: dir.to_path_buf(), trajectory, metrics, line: String::new() })
    }

    /// Opens existing record files for appending (a resumed run).
    pub fn append(dir: &Path, dim: Dim) -> io::Result<Recorder> {
        let open = |name: &str| OpenOptions::new().append(true).open(dir.join(name));
        Ok(Recorder {
            dim,
            dir: dir.to_path_buf(),
            trajectory: BufWriter::new(open("trajectory.csv")?),
            metrics: BufWriter::new(open("metrics.csv")?),
            line: String::new(),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// One trajectory row per robot, in robot order.
    pub fn positions(&mut self, t: f64, q: &[Vec3]) -> io::Result<()> {
        use std::fmt::Write as _;
        for (i, p) in q.iter().enumerate() {
            self.line.clear();
            let _ = match self.dim {
                Dim::D2 => writeln!(self.line, "{t},{i},{},{}", p.x, p.y),
                Dim::D3 => writeln!(self.line, "{t},{i},{},{},{}", p.x, p.y, p.z),
            };
            self.trajectory.write_all(self.line.as_bytes())?;
        }
        Ok(())
    }

    /// One metrics row.
    pub fn metrics(&mut self, t: f64, m: &Metrics, target: usize) -> io::Result<()> {
        use std::fmt::Write as _;
        self.line.clear();
        let _ = writeln!(self.line, "{t},{},{},{},{},{target}", m.gamma, m.e_0.norm(), m.e_theta, m.e_s);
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

/// The final errors of a run.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct FinalErrors {
    pub gamma: f64,
    pub e0: f64,
    pub e_theta: f64,
    pub e_s: f64,
}

impl From<&Metrics> for FinalErrors {
    fn from(m: &Metrics) -> Self {
        FinalErrors { gamma: m.gamma, e0: m.e_0.norm(), e_theta: m.e_theta, e_s: m.e_s }
    }
}

/// `summary.json` of a centralized simulation.
#[derive(Clone, Debug, Serialize)]
pub struct SimSummary {
    pub mission: String,
    pub law: String,
    pub n: usize,
    pub dim: usize,
    pub steps: u64,
    pub dt: f64,
    /// Every target reached.
    pub converged: bool,
    pub targets: Vec<TargetOutcome>,
    #[serde(rename = "final")]
    pub final_errors: FinalErrors,
    pub wall_time_s: f64,
}

/// Writes pretty JSON to `path` atomically (temp file, sync, rename): a crash never leaves a
/// half-written summary.
pub fn write_json_atomic(path: &Path, value: &impl Serialize) -> io::Result<()> {
    let tmp = path.with_extension("json.tmp");
    {
        let mut f = File::create(&tmp)?;
        serde_json::to_writer_pretty(&mut f, value).map_err(io::Error::other)?;
        f.write_all(b"\n")?;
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
