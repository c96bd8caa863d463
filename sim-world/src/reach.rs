//! When is a target reached? The tolerances of the mission, normalised by the target's size,
//! and the sequencing of consecutive targets.

use mission::law::{Formation, Metrics};
use mission::{TargetSpec, Tolerance};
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
#[derive(Clone, Debug, Serialize, PartialEq)]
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
