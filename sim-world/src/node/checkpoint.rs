//! The world's checkpoint: everything it needs to continue a run after a crash.

use mission::rng::Rng;
use mission::wire::Counters;
use mission::Mission;
use serde::{Deserialize, Serialize};

use crate::faults::Stamp;
use crate::reach::Progress;
use crate::records::write::RecordLengths;
use crate::summary::Outage;
use crate::world::{Mismatch, World, WorldState};

/// Everything the world needs to continue a run after a crash.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The tick whose sample has NOT been recorded yet, the positions, the object.
    #[serde(flatten)]
    pub world: WorldState,
    pub progress: Progress,
    pub net_rng: Rng,
    pub counters: Counters,
    pub dropped_by_reason: std::collections::BTreeMap<String, u64>,
    /// Robots live when the checkpoint was taken.
    pub live: Vec<u32>,
    /// Filled by the driver after syncing the records.
    #[serde(flatten)]
    pub lengths: RecordLengths,
    pub unix_ms: u64,
    pub lockstep: bool,
    pub full_duration: bool,
    /// The world outages so far.
    #[serde(default)]
    pub outages: Vec<Outage>,
    /// The faults of the schedule applied so far.
    #[serde(default)]
    pub faults: Vec<Stamp>,
}

impl Checkpoint {
    /// Whether this checkpoint fits `mission` (robots, targets, object, finite numbers).
    pub fn check(&self, mission: &Mission) -> Result<(), Mismatch> {
        World::new(mission).check(&self.world)?;
        let p = &self.progress;
        let n_targets = mission.targets.len() + p.added.len();
        if p.reached_at.len() != n_targets
            || p.active >= n_targets
            || p.scheduled != mission.retargets.len()
            || p.scheduled_done > p.scheduled
        {
            return Err(Mismatch("its targets do not match the mission's".into()));
        }
        if p.added.iter().any(|g| g.check().is_err()) {
            return Err(Mismatch("a retarget in it is not a valid target".into()));
        }
        if let Some(&i) = self.live.iter().find(|&&i| i as usize >= mission.n()) {
            return Err(Mismatch(format!("robot {i} is live in it but outside the mission")));
        }
        if self.world.k > mission.steps() {
            return Err(Mismatch(format!("its tick {} is past the mission's last, {}", self.world.k, mission.steps())));
        }
        Ok(())
    }
}
