//! Running a mission — in the centralized simulator or through the runtime, as the [`Runner`]
//! says — and keeping what the figures need.

use std::path::{Path, PathBuf};

use mission::law::{Metrics, Vec3};
use mission::Mission;
use sim_world::object::{ElasticObject, ObjectDeformation};
use sim_world::records::read::{MetricsReader, Positions, RecordsDir, RecordsError};
use sim_world::{Sample, Simulation};

use crate::{ExperimentError, Runner};

/// Positions beyond this many metres from the origin mean the closed loop went unstable (e.g.
/// under long delays); the run stops there instead of filling the records with infinities.
pub const DIVERGED_M: f64 = 1e4;

/// Steps `mission` for `mission.steps()` ticks (or until `each` returns false), calling `each`
/// on every sample, before the step that follows it. Returns whether the run diverged.
pub fn run_with(
    mission: &Mission,
    mut each: impl FnMut(&Simulation, &Sample) -> bool,
) -> Result<bool, ExperimentError> {
    let mut sim = Simulation::new(mission)?;
    let steps = mission.steps();
    for k in 0..=steps {
        let sample = sim.observe();
        let diverged = !sample.metrics.gamma.is_finite()
            || sim.positions().iter().any(|p| !p.norm().is_finite() || p.norm() >= DIVERGED_M);
        if diverged {
            return Ok(true);
        }
        if !each(&sim, &sample) {
            return Ok(false);
        }
        if k < steps {
            sim.step();
        }
    }
    Ok(false)
}

/// Everything recorded at every tick of one run.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    pub dt: f64,
    pub t: Vec<f64>,
    pub q: Vec<Vec<Vec3>>,
    pub metrics: Vec<Metrics>,
    /// Active target at each sample.
    pub target: Vec<usize>,
    /// Object particles at each sample (empty without object).
    pub object: Vec<Vec<Vec3>>,
    pub object_def: Vec<ObjectDeformation>,
    /// Reach time of each target.
    pub reached: Vec<Option<f64>>,
    pub diverged: bool,
}

impl Trace {
    /// Runs `mission` (with its `[object]`, if any) where `runner` says and keeps every sample.
    pub fn record(runner: &Runner, mission: &Mission) -> Result<Trace, ExperimentError> {
        match runner {
            Runner::Centralized => Trace::record_centralized(mission),
            Runner::Runtime { mission_bin, scratch } => Trace::record_distributed(mission, mission_bin, scratch),
        }
    }

    fn record_centralized(mission: &Mission) -> Result<Trace, ExperimentError> {
        let mut tr = Trace { dt: mission.dt(), reached: vec![None; mission.targets.len()], ..Trace::default() };
        tr.diverged = run_with(mission, |sim, s| {
            tr.t.push(s.t);
            tr.q.push(sim.positions().to_vec());
            tr.metrics.push(s.metrics);
            tr.target.push(s.target);
            if let Some(k) = s.reached {
                tr.reached[k] = Some(s.t);
            }
            if let Some(obj) = sim.object() {
                tr.object.push(obj.positions().to_vec());
                tr.object_def.push(obj.deformation());
            }
            true
        })?;
        Ok(tr)
    }

    /// The same run through the runtime: `mission run --lockstep --full-duration` (one world and
    /// N agent processes over Zenoh) in the first free `scratch/NAME-k/`, read back from its
    /// records. Lockstep makes it the same sampled-data system as the simulator, so the figures
    /// can be compared one for one.
    fn record_distributed(mission: &Mission, mission_bin: &Path, scratch: &Path) -> Result<Trace, ExperimentError> {
        std::fs::create_dir_all(scratch).map_err(ExperimentError::io("creating", scratch))?;
        let dir = free_dir(scratch, &mission.name)?;
        let file = dir.join("mission.toml");
        let text = mission.to_toml();
        // What the runtime will read must be a mission file it accepts (an experiment may have
        // set a field after validation): say so here rather than through a failed run.
        Mission::parse(&file.display().to_string(), &text)?;
        std::fs::write(&file, text).map_err(ExperimentError::io("writing", &file))?;
        let out = dir.join("run");
        let failed =
            |problem: String| ExperimentError::Runtime { mission: mission.name.clone(), dir: out.clone(), problem };
        let st = std::process::Command::new(mission_bin)
            .arg("run")
            .arg(&file)
            .arg("--out")
            .arg(&out)
            .args(["--lockstep", "--full-duration", "-q"])
            .stdout(std::process::Stdio::null())
            .status()
            .map_err(ExperimentError::io("starting", mission_bin))?;
        // 1 is "a target was not reached": the run itself is complete and its records count.
        if !matches!(st.code(), Some(0 | 1)) {
            return Err(failed(format!("mission run failed ({st})")));
        }
        let records = |e: RecordsError| failed(e.to_string());
        let rd = RecordsDir::open(&out).map_err(records)?;
        let samples = rd.trajectory(mission).and_then(Positions::read_all).map_err(records)?;
        let rows = rd.metrics().and_then(MetricsReader::read_all).map_err(records)?;
        let f = mission.formation();
        let mut tr = Trace { dt: mission.dt(), reached: vec![None; mission.targets.len()], ..Trace::default() };
        for ((_, q), m) in samples.into_iter().zip(&rows) {
            tr.t.push(m.t);
            tr.metrics.push(f.snapshot(&q, &mission.targets[m.target].target).metrics(&q));
            tr.target.push(m.target);
            tr.q.push(q);
        }
        let summary = rd.summary().map_err(records)?;
        for (k, t) in summary.targets.iter().enumerate() {
            if k < tr.reached.len() {
                tr.reached[k] = t.time_s;
            }
        }
        if let Some(spec) = &mission.object {
            let rest = ElasticObject::from_spec(spec, &mission.start);
            let measure = sim_world::object::ShapeMeasure::new(rest.rest());
            let parts = rd.object(rest.positions().len()).and_then(Positions::read_all).map_err(records)?;
            for (_, x) in parts {
                tr.object_def.push(measure.deformation(&x));
                tr.object.push(x);
            }
        }
        Ok(tr)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether there is no sample at all (the run diverged before its first).
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Index of the sample nearest time `t` (clamped to the run).
    pub fn at(&self, t: f64) -> usize {
        ((t / self.dt).round().max(0.0) as usize).min(self.len().saturating_sub(1))
    }

    /// Whether every target was reached.
    pub fn converged(&self) -> bool {
        self.reached.iter().all(Option::is_some)
    }

    /// (t, f(metrics)) over the run.
    pub fn series(&self, f: impl Fn(&Metrics) -> f64) -> Vec<(f64, f64)> {
        self.t.iter().zip(&self.metrics).map(|(t, m)| (*t, f(m))).collect()
    }

    /// Robot i's path (x, y) from sample `from` to sample `to` inclusive.
    pub fn path(&self, i: usize, from: usize, to: usize) -> Vec<(f64, f64)> {
        self.q[from..=to.min(self.len() - 1)].iter().map(|q| (q[i].x, q[i].y)).collect()
    }

    /// Robot i's path projected on the plane of axes (a, b) (0 = x, 1 = y, 2 = z).
    pub fn path_on(&self, i: usize, a: usize, b: usize) -> Vec<(f64, f64)> {
        self.q.iter().map(|q| (q[i][a], q[i][b])).collect()
    }

    /// ‖q̇_i‖ estimated by finite differences of the true positions, one series per robot.
    pub fn speeds(&self) -> Vec<Vec<(f64, f64)>> {
        let n = self.q.first().map_or(0, Vec::len);
        (0..n)
            .map(|i| self.q.windows(2).zip(&self.t).map(|(w, t)| (*t, (w[1][i] - w[0][i]).norm() / self.dt)).collect())
            .collect()
    }
}

/// (x, y) of a point.
pub fn xy(p: &Vec3) -> (f64, f64) {
    (p.x, p.y)
}

/// Creates and returns the first `scratch/NAME-k` (k = 0, 1, …) that does not exist yet, so that
/// every run of one command keeps its own records.
fn free_dir(scratch: &Path, name: &str) -> Result<PathBuf, ExperimentError> {
    let mut k = 0usize;
    loop {
        let dir = scratch.join(format!("{name}-{k}"));
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => k += 1,
            Err(e) => return Err(ExperimentError::io("creating", &dir)(e)),
        }
    }
}
