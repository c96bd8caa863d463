//! When is a target reached? The tolerances of the mission, normalised by the target's size,
//! and the sequencing of consecutive targets.

use mission::law::{Formation, Metrics, Vec3};
use mission::{Mission, TargetSpec, Tolerance};
use serde::Serialize;

/// Whether metrics `m` of a (sub-)team with formation `f` are within tolerance of `t`.
///
/// Shape: √(2γ/N)/(s_d ρ) ≤ tol.shape (the RMS deformation against the target's RMS radius);
/// centroid: ‖e_0‖/(s_d ρ) ≤ tol.centroid; rotation: |e_θ| ≤ tol.rotation; scale:
/// |e_s|/s_d ≤ tol.scale. ρ is the full shape's RMS radius (`size`), so a sub-team is judged
/// on the same scale as the team.
pub fn within(m: &Metrics, n: usize, size: f64, t: &TargetSpec, tol: &Tolerance) -> bool {
    let len = t.target.scale * size;
    let shape = (2.0 * m.gamma / n as f64).max(0.0).sqrt() / len;
    shape <= tol.shape
        && m.e_0.norm() / len <= tol.centroid
        && m.e_theta.abs() <= tol.rotation
        && m.e_s.abs() / t.target.scale <= tol.scale
}

/// One target's outcome.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct TargetOutcome {
    pub index: usize,
    pub reached: bool,
    /// Time (s) at which the target counted as reached (after its hold), if it was.
    pub time_s: Option<f64>,
}

/// Tracks the active target through the sequence.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct Progress {
    /// Index of the active target (stays on the last one once all are reached).
    pub active: usize,
    /// When the team entered tolerance of the active target, if it is inside now.
    pub inside_since: Option<f64>,
    /// Reach time of each target, in order.
    pub reached_at: Vec<Option<f64>>,
}

impl Progress {
    pub fn new(n_targets: usize) -> Progress {
        Progress { active: 0, inside_since: None, reached_at: vec![None; n_targets] }
    }

    /// Whether every target was reached.
    pub fn done(&self) -> bool {
        self.reached_at.iter().all(Option::is_some)
    }

    /// Feeds the sample at time `t`; returns `Some(k)` when target k was just reached.
    pub fn observe(&mut self, t: f64, inside: bool, targets: &[TargetSpec]) -> Option<usize> {
        if self.done() {
            return None;
        }
        if !inside {
            self.inside_since = None;
            return None;
        }
        let since = *self.inside_since.get_or_insert(t);
        // A hold of 0 s counts at the first sample inside; the 1e-9 absorbs t = k·dt rounding.
        if t - since + 1e-9 >= targets[self.active].hold_s {
            let k = self.active;
            self.reached_at[k] = Some(t);
            self.inside_since = None;
            if k + 1 < targets.len() {
                self.active = k + 1;
            }
            return Some(k);
        }
        None
    }

    pub fn outcomes(&self) -> Vec<TargetOutcome> {
        self.reached_at
            .iter()
            .enumerate()
            .map(|(index, t)| TargetOutcome { index, reached: t.is_some(), time_s: *t })
            .collect()
    }
}

/// The shape's RMS radius ρ = √(c_s/N), which normalises the tolerances.
pub fn shape_size(f: &Formation) -> f64 {
    f.rms_radius()
}

/// The expected time (s) for an exponential error e(0) to fall to `tol` at `rate` (1/s).
pub fn settle_time(e0: f64, tol: f64, rate: f64) -> f64 {
    if e0 <= tol {
        0.0
    } else {
        (e0 / tol).ln() / rate
    }
}

/// The record of one control sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub k: u64,
    pub t: f64,
    pub metrics: Metrics,
    /// Active target when the sample was taken.
    pub target: usize,
    /// `Some(j)` if target j was reached at this sample.
    pub reached: Option<usize>,
    /// The robots counted as live.
    pub live: Vec<u32>,
    /// Whether the live sub-team is within tolerance of the active target.
    pub inside: bool,
}

/// Judges samples against the targets: the one measurement of "reached" for the simulator and
/// the world node. A sub-team (robots lost) is measured with its own formation — C restricted
/// to the live robots — against its part of the target.
#[derive(Clone, Debug)]
pub struct Reach {
    mission: Mission,
    full: Formation,
    /// The live set the sub-team formation was built for, and that formation.
    sub: (Vec<u32>, Option<Formation>),
    progress: Progress,
    tolerance: Tolerance,
    size: f64,
}

impl Reach {
    pub fn new(mission: &Mission) -> Reach {
        let full = mission.formation();
        Reach {
            size: shape_size(&full),
            full,
            sub: (Vec::new(), None),
            progress: Progress::new(mission.targets.len()),
            tolerance: mission.reach_tolerance(),
            mission: mission.clone(),
        }
    }

    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    /// Continues a checkpointed target sequence.
    pub fn restore(&mut self, p: Progress) {
        self.progress = p;
    }

    /// Measures the sample Q_k (time t) of the `live` robots against the active target and
    /// advances the target sequence. With every robot live this is the full team's γ and
    /// errors; a sub-team counts as inside only by its own measure, and the whole team only
    /// when every robot is live.
    pub fn sample(&mut self, k: u64, t: f64, q: &[Vec3], live: &[u32]) -> Sample {
        let n = q.len();
        if live.len() < n && live != self.sub.0.as_slice() {
            let ids: Vec<usize> = live.iter().map(|&i| i as usize).collect();
            let f = Formation::sub_team(self.mission.dim, &self.mission.shape, &ids).ok();
            self.sub = (live.to_vec(), f);
        }
        let target = self.progress.active;
        let spec = self.mission.targets[target];
        let (metrics, inside) = match &self.sub.1 {
            Some(f) if live.len() < n => {
                let qs: Vec<Vec3> = live.iter().map(|&i| q[i as usize]).collect();
                let m = f.snapshot(&qs, &spec.target).metrics(&qs);
                (m, within(&m, qs.len(), self.size, &spec, &self.tolerance))
            }
            _ => {
                let m = self.full.snapshot(q, &spec.target).metrics(q);
                (m, live.len() == n && within(&m, n, self.size, &spec, &self.tolerance))
            }
        };
        let reached = self.progress.observe(t, inside, &self.mission.targets);
        Sample { k, t, metrics, target, reached, live: live.to_vec(), inside }
    }
}
