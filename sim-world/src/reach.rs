//! When is a target reached? The tolerances of the mission, normalised by the target's size,
//! and the sequencing of consecutive targets.

use mission::event::RetargetBy;
use mission::law::{Formation, Metrics, Vec3};
use mission::wire::WireTarget;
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
///
/// The run's target list is the mission's `[[target]]`s followed by every retarget in the order
/// it happened (`added`): a retarget appends its target and makes it the active one, skipping
/// what was left of the sequence. The run is done when the last target of the list is reached
/// and no scheduled retarget is still to come.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct Progress {
    /// Index of the active target (stays on the last one once all are reached).
    pub active: usize,
    /// When the team entered tolerance of the active target, if it is inside now.
    pub inside_since: Option<f64>,
    /// Reach time of each target, in order.
    pub reached_at: Vec<Option<f64>>,
    /// The targets retargets appended, in order (index = mission targets + position).
    #[serde(default)]
    pub added: Vec<WireTarget>,
    /// How many of the mission's `[[retarget]]`s have happened.
    #[serde(default)]
    pub scheduled_done: usize,
    /// How many the mission has.
    #[serde(default)]
    pub scheduled: usize,
}

impl Progress {
    pub fn new(n_targets: usize) -> Progress {
        Progress {
            active: 0,
            inside_since: None,
            reached_at: vec![None; n_targets],
            added: Vec::new(),
            scheduled_done: 0,
            scheduled: 0,
        }
    }

    /// Whether the last target given was reached and no scheduled retarget is to come.
    pub fn done(&self) -> bool {
        self.reached_at.last().is_some_and(Option::is_some) && self.scheduled_done == self.scheduled
    }

    /// Appends `goal` and makes it the active target; returns its index.
    fn retarget(&mut self, goal: WireTarget) -> usize {
        self.added.push(goal);
        self.reached_at.push(None);
        self.active = self.reached_at.len() - 1;
        self.inside_since = None;
        self.active
    }

    /// Feeds the sample at time `t`, inside (or not) the active target whose hold is `hold_s`;
    /// returns `Some(k)` when target k was just reached.
    pub fn observe(&mut self, t: f64, inside: bool, hold_s: f64) -> Option<usize> {
        if self.reached_at[self.active].is_some() {
            return None;
        }
        if !inside {
            self.inside_since = None;
            return None;
        }
        let since = *self.inside_since.get_or_insert(t);
        // A hold of 0 s counts at the first sample inside; the 1e-9 absorbs t = k·dt rounding.
        if t - since + 1e-9 >= hold_s {
            let k = self.active;
            self.reached_at[k] = Some(t);
            self.inside_since = None;
            if k + 1 < self.reached_at.len() {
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
    /// The retarget that made `target` active at this sample, if one did.
    pub retarget: Option<Retargeted>,
}

/// A retarget that happened at a sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Retargeted {
    pub index: usize,
    pub by: RetargetBy,
    /// The operator's request it answers (0 for the schedule).
    pub nonce: u64,
    pub goal: TargetSpec,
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
    /// An operator's retarget (or a ROS 2 team's goal), applied at the next sample.
    requested: Option<(u64, TargetSpec, RetargetBy)>,
}

impl Reach {
    pub fn new(mission: &Mission) -> Reach {
        let full = mission.formation();
        Reach {
            size: shape_size(&full),
            full,
            sub: (Vec::new(), None),
            progress: Progress { scheduled: mission.retargets.len(), ..Progress::new(mission.targets.len()) },
            tolerance: mission.reach_tolerance(),
            mission: mission.clone(),
            requested: None,
        }
    }

    /// Target `j` of the run's list (the mission's, then the retargets').
    pub fn target(&self, j: usize) -> Option<TargetSpec> {
        let n = self.mission.targets.len();
        if j < n {
            Some(self.mission.targets[j])
        } else {
            self.progress.added.get(j - n).map(WireTarget::spec)
        }
    }

    /// The active target.
    pub fn active_target(&self) -> TargetSpec {
        self.target(self.progress.active).expect("the active target is in the list")
    }

    /// An operator (`by`) asks for `goal` (request `nonce`): it becomes active at the next
    /// sample, so that every robot's sensing of that tick carries it. A later request before
    /// then wins.
    pub fn request(&mut self, nonce: u64, goal: TargetSpec, by: RetargetBy) {
        self.requested = Some((nonce, goal, by));
    }

    /// The nonce of the request waiting for the next sample, if one is.
    pub fn requested(&self) -> Option<u64> {
        self.requested.map(|(n, ..)| n)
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
        let retarget = self.retarget_due(t);
        let target = self.progress.active;
        let spec = self.active_target();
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
        let reached = self.progress.observe(t, inside, spec.hold_s);
        Sample { k, t, metrics, target, reached, live: live.to_vec(), inside, retarget }
    }

    /// The retarget due at time `t`, applied: the schedule's next one once its time has come
    /// (the 1e-9 absorbs t = k·dt rounding, as the hold does), else an operator's request.
    /// At most one per sample: two due at once take consecutive ticks, each announced.
    fn retarget_due(&mut self, t: f64) -> Option<Retargeted> {
        let p = &mut self.progress;
        let (by, nonce, goal) = match self.mission.retargets.get(p.scheduled_done) {
            Some(r) if r.at_s <= t + 1e-9 => {
                p.scheduled_done += 1;
                (RetargetBy::Schedule, 0, r.spec)
            }
            _ => {
                let (nonce, goal, by) = self.requested.take()?;
                (by, nonce, goal)
            }
        };
        let index = p.retarget(WireTarget::from(&goal));
        Some(Retargeted { index, by, nonce, goal })
    }
}
