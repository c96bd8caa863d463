//! The world node as a recorder of real robots (`WorldConfig::observed`, issue 22): what it
//! knows of a robot is what the robot's own pose topic said, and a robot that never said
//! anything has no position at all (issue 33) — not its `[start]` point.

use mission::law::Vec3;

use super::WorldNode;

impl WorldNode {
    /// A recorder's observation of robot `i` (`WorldConfig::observed`): its controlled point
    /// (a unicycle's look-ahead point) and heading, from its own pose topic. The latest one is
    /// the position of the next sample.
    pub fn observe(&mut self, now: f64, i: u32, p: Vec3, heading: f64) {
        if (i as usize) < self.mission.n() && self.cfg.observed {
            self.world.observe(i as usize, p, heading);
            self.seen[i as usize] = Some(now);
        }
    }

    /// unseen[i]: a recorder's robot i has never published a pose, so it has no position: its
    /// records and frames say NaN, not a made-up point (issue 33). All false for a world that
    /// integrates its robots.
    pub(super) fn unseen(&self) -> Vec<bool> {
        self.seen.iter().map(|s| self.cfg.observed && s.is_none()).collect()
    }

    /// The world's positions and headings as records and frames give them: NaN for a robot
    /// that has none ([`WorldNode::unseen`]).
    pub(super) fn shown(&self) -> (Vec<Vec3>, Vec<f64>) {
        let (mut q, mut headings) = (self.world.positions().to_vec(), self.world.headings().to_vec());
        if !self.cfg.observed {
            // A world that integrates its robots knows where each one is: nothing to hide,
            // and no mask to build every tick.
            return (q, headings);
        }
        for (i, u) in self.unseen().into_iter().enumerate() {
            if u {
                q[i] = Vec3::repeat(f64::NAN);
                if let Some(h) = headings.get_mut(i) {
                    *h = f64::NAN;
                }
            }
        }
        (q, headings)
    }

    /// A recorder's robots that never published a pose (told apart from one that stopped).
    pub fn never_observed(&self) -> Vec<u32> {
        if !self.cfg.observed {
            return Vec::new();
        }
        (0..self.mission.n() as u32).filter(|&i| self.seen[i as usize].is_none()).collect()
    }
}
