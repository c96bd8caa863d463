//! Running a mission in the centralized simulator and keeping what the figures need.

use mission::law::{Metrics, Vec3};
use mission::{Dim, Mission};
use sim_world::object::{ElasticObject, ObjectDeformation};
use sim_world::{Sample, Simulation};

/// Positions beyond this many metres from the origin mean the closed loop went unstable (e.g.
/// under long delays); the run stops there instead of filling the records with infinities.
pub const DIVERGED_M: f64 = 1e4;

/// Steps `mission` for `mission.steps()` ticks (or until `each` returns false), calling `each`
/// on every sample, before the step that follows it. Returns whether the run diverged.
pub fn run_with(
    mission: &Mission,
    object: Option<ElasticObject>,
    mut each: impl FnMut(&Simulation, &Sample) -> bool,
) -> bool {
    let mut sim = Simulation::new(mission).expect("experiment missions schedule no fault");
    if object.is_some() {
        sim.set_object(object);
    }
    let steps = mission.steps();
    for k in 0..=steps {
        let sample = sim.observe();
        let diverged = !sample.metrics.gamma.is_finite()
            || sim.positions().iter().any(|p| !p.norm().is_finite() || p.norm() >= DIVERGED_M);
        if diverged {
            return true;
        }
        if !each(&sim, &sample) {
            return false;
        }
        if k < steps {
            sim.step();
        }
    }
    false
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

/// Where [`Trace::record`] runs missions: unset, the centralized simulator; set (by
/// `--distributed`), a scratch directory for `mission run --lockstep` runs of real processes.
static RUNTIME_SCRATCH: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();

/// Makes every [`Trace::record`] of this process go through the networked runtime.
pub fn use_runtime(scratch: std::path::PathBuf) {
    let _ = RUNTIME_SCRATCH.set(scratch);
}

impl Trace {
    /// Runs `mission` (with `object`, or the mission's own) and keeps every sample.
    pub fn record(mission: &Mission, object: Option<ElasticObject>) -> Trace {
        if let Some(scratch) = RUNTIME_SCRATCH.get() {
            assert!(object.is_none(), "the runtime builds the object from the mission's [object]");
            return Trace::record_distributed(mission, scratch).unwrap_or_else(|e| {
                // Deep inside an experiment there is no error path to return through: stop the
                // command with a one-line message rather than a panic.
                eprintln!("error: running mission {:?} through the runtime: {e:#}", mission.name);
                std::process::exit(1)
            });
        }
        let mut tr = Trace { dt: mission.dt(), reached: vec![None; mission.targets.len()], ..Trace::default() };
        tr.diverged = run_with(mission, object, |sim, s| {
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
        });
        tr
    }

    /// The same run through the runtime: `mission run --lockstep --full-duration` (one world and
    /// N agent processes over Zenoh), read back from its records. Lockstep makes it the same
    /// sampled-data system as the simulator, so the figures can be compared one for one.
    fn record_distributed(mission: &Mission, scratch: &std::path::Path) -> anyhow::Result<Trace> {
        use anyhow::Context;
        static RUNS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let k = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = scratch.join(format!("{}-{k}", mission.name));
        std::fs::create_dir_all(&dir)?;
        let file = dir.join("mission.toml");
        let text = mission.to_toml();
        Mission::parse(&file.display().to_string(), &text)
            .map_err(|e| anyhow::anyhow!("the experiment's mission cannot be written as a mission file: {e}"))?;
        std::fs::write(&file, text)?;
        let out = dir.join("run");
        let exe = std::env::current_exe().context("locating the mission binary")?;
        let st = std::process::Command::new(exe)
            .arg("run")
            .arg(&file)
            .arg("--out")
            .arg(&out)
            .args(["--lockstep", "--full-duration", "-q"])
            .stdout(std::process::Stdio::null())
            .status()
            .context("starting mission run")?;
        anyhow::ensure!(matches!(st.code(), Some(0 | 1)), "mission run failed ({st}); see {}", out.display());
        let read = |name: &str| -> anyhow::Result<Vec<Vec<f64>>> {
            let text = std::fs::read_to_string(out.join(name)).with_context(|| format!("reading {name}"))?;
            text.lines()
                .skip(1)
                .map(|l| l.split(',').map(|x| x.parse::<f64>().with_context(|| format!("{name}: {l}"))).collect())
                .collect()
        };
        let n = mission.n();
        let traj = read("trajectory.csv")?;
        let met = read("metrics.csv")?;
        let f = mission.formation();
        let mut tr = Trace { dt: mission.dt(), reached: vec![None; mission.targets.len()], ..Trace::default() };
        for (step, m) in traj.chunks(n).zip(&met) {
            let q: Vec<Vec3> =
                step.iter().map(|r| Vec3::new(r[2], r[3], if r.len() > 4 { r[4] } else { 0.0 })).collect();
            let target = m[5] as usize;
            tr.t.push(m[0]);
            tr.metrics.push(f.snapshot(&q, &mission.targets[target].target).metrics(&q));
            tr.target.push(target);
            tr.q.push(q);
        }
        let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;
        for (k, t) in summary["targets"].as_array().into_iter().flatten().enumerate() {
            if k < tr.reached.len() {
                tr.reached[k] = t["time_s"].as_f64();
            }
        }
        if let Some(spec) = &mission.object {
            let rest = ElasticObject::from_spec(spec, &mission.start);
            let measure = sim_world::object::ShapeMeasure::new(rest.rest());
            let parts = read("object.csv")?;
            let per = rest.positions().len();
            for step in parts.chunks(per) {
                let x: Vec<Vec3> = step.iter().map(|r| Vec3::new(r[2], r[3], 0.0)).collect();
                tr.object_def.push(measure.deformation(&x));
                tr.object.push(x);
            }
        }
        Ok(tr)
    }

    pub fn len(&self) -> usize {
        self.t.len()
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

/// The mission text of an experiment: a shape, start, targets and law, everything else at its
/// default. Experiments then set gains, world and object on the validated [`Mission`], so a
/// field added to the mission later keeps its default here.
pub struct MissionText<'a> {
    pub name: &'a str,
    pub shape: &'a [Vec3],
    pub start: &'a [Vec3],
    /// (centroid, rotation in degrees, scale, hold in s).
    pub targets: &'a [(Vec3, f64, f64, f64)],
    /// Rotation axis for 3D targets.
    pub axis: Option<Vec3>,
    pub law: &'a str,
    pub duration_s: f64,
}

impl MissionText<'_> {
    pub fn mission(&self) -> Mission {
        let dim = if self.shape.iter().chain(self.start).any(|p| p.z != 0.0) { Dim::D3 } else { Dim::D2 };
        let pt = |p: &Vec3| match dim {
            Dim::D2 => format!("[{:?}, {:?}]", p.x, p.y),
            Dim::D3 => format!("[{:?}, {:?}, {:?}]", p.x, p.y, p.z),
        };
        let pts = |ps: &[Vec3]| ps.iter().map(pt).collect::<Vec<_>>().join(", ");
        let mut text = format!(
            "name = {:?}\n[shape]\npoints = [{}]\n[start]\npoints = [{}]\n",
            self.name,
            pts(self.shape),
            pts(self.start)
        );
        for (c, rot, scale, hold) in self.targets {
            text += &format!(
                "[[target]]\ncentroid = {}\nrotation_deg = {rot:?}\nscale = {scale:?}\nhold_s = {hold:?}\n",
                pt(c)
            );
            if let (Some(a), Dim::D3) = (self.axis, dim) {
                text += &format!("axis = [{:?}, {:?}, {:?}]\n", a.x, a.y, a.z);
            }
        }
        text += &format!("[control]\nlaw = {:?}\n[world]\nduration_s = {:?}\n", self.law, self.duration_s);
        Mission::parse(self.name, &text).unwrap_or_else(|e| panic!("experiment mission {} is invalid: {e}", self.name))
    }
}
