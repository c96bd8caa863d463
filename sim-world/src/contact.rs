//! Contact between the robots' bodies (issue 31), measured from the world's true positions at
//! every physics step — not from what the agents believe. Bodies are `mission::safety`'s: discs
//! or ellipsoids of `[safety] radius_m` around each robot's centre (a unicycle's axle).
//!
//! One measurement for every runner: [`crate::world::World`] owns it and steps it with its
//! integrator, so the closed form, the in-process team, lockstep and live runs measure alike.

use std::collections::BTreeMap;

use mission::event::Event;
use mission::law::Vec3;
use mission::safety::Safety;
use mission::unicycle::Unicycle;
use mission::Mission;
use serde::{Deserialize, Serialize};

/// A change of contact between two bodies, in the tick it was measured in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Change {
    /// Robots `a` < `b` began to overlap, `depth` m deep.
    Began { a: u32, b: u32, depth: f64 },
    /// They parted; `depth` is the deepest the overlap got.
    Parted { a: u32, b: u32, depth: f64 },
}

impl Change {
    /// The change as the event `events.jsonl` records.
    pub fn event(self) -> Event {
        match self {
            Change::Began { a, b, depth } => Event::Contact { a, b, depth },
            Change::Parted { a, b, depth } => Event::Parted { a, b, depth },
        }
    }
}

/// The contact state a checkpoint keeps (so a resumed world neither forgets a contact nor
/// reports one twice).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ContactState {
    /// Pairs overlapping now, with the deepest overlap so far.
    pub touching: Vec<(u32, u32, f64)>,
    /// Smallest body-to-body gap of the run (m).
    pub min_gap: f64,
    /// Contacts begun in the run.
    pub contacts: u64,
}

/// The measurement: which pairs overlap, the smallest gap, and the changes not yet taken.
#[derive(Clone, Debug)]
pub struct Contacts {
    safety: Safety,
    unicycle: Option<Unicycle>,
    touching: BTreeMap<(u32, u32), f64>,
    /// Smallest gap since the last [`Contacts::take`] (the tick's `min_gap`).
    tick_min: f64,
    run_min: f64,
    contacts: u64,
    changes: Vec<Change>,
    centres: Vec<Vec3>,
}

impl Contacts {
    /// The measurement of a mission whose robots have bodies (`[safety] radius_m`), filtered
    /// or not; `None` for point robots.
    pub fn new(mission: &Mission) -> Option<Contacts> {
        Some(Contacts::of(mission.safety?, mission.world.unicycle))
    }

    /// The measurement of bodies `safety` around robots of kinematics `unicycle`, nothing
    /// measured yet.
    fn of(safety: Safety, unicycle: Option<Unicycle>) -> Contacts {
        Contacts {
            safety,
            unicycle,
            touching: BTreeMap::new(),
            tick_min: f64::INFINITY,
            run_min: f64::INFINITY,
            contacts: 0,
            changes: Vec::new(),
            centres: Vec::new(),
        }
    }

    /// Measures one physics step: robots' controlled points `q` (unicycles' headings `headings`).
    pub fn measure(&mut self, q: &[Vec3], headings: &[f64]) {
        mission::safety::centres(self.unicycle.as_ref(), q, headings, &mut self.centres);
        let s = self.safety;
        let c = &self.centres;
        for i in 0..c.len() {
            for j in i + 1..c.len() {
                let gap = s.gap(c[i], c[j]);
                self.tick_min = self.tick_min.min(gap);
                let key = (i as u32, j as u32);
                if gap < 0.0 {
                    match self.touching.get_mut(&key) {
                        Some(deepest) => *deepest = deepest.max(-gap),
                        None => {
                            self.touching.insert(key, -gap);
                            self.contacts += 1;
                            self.changes.push(Change::Began { a: key.0, b: key.1, depth: -gap });
                        }
                    }
                } else if let Some(depth) = self.touching.remove(&key) {
                    self.changes.push(Change::Parted { a: key.0, b: key.1, depth });
                }
            }
        }
        self.run_min = self.run_min.min(self.tick_min);
    }

    /// The smallest gap measured since the last call, and the changes: a tick's share.
    pub fn take(&mut self) -> (f64, Vec<Change>) {
        let min = std::mem::replace(&mut self.tick_min, f64::INFINITY);
        (min, std::mem::take(&mut self.changes))
    }

    /// The smallest body-to-body gap of the run (m; ∞ before any measurement).
    pub fn min_gap(&self) -> f64 {
        self.run_min
    }

    /// The pairs `a < b` whose bodies overlap now.
    pub fn touching(&self) -> impl Iterator<Item = [u32; 2]> + '_ {
        self.touching.keys().map(|&(a, b)| [a, b])
    }

    /// How many contacts began in the run.
    pub fn count(&self) -> u64 {
        self.contacts
    }

    pub fn state(&self) -> ContactState {
        ContactState {
            touching: self.touching.iter().map(|(&(a, b), &d)| (a, b, d)).collect(),
            min_gap: self.run_min,
            contacts: self.contacts,
        }
    }

    pub fn restore(&mut self, s: &ContactState) {
        self.touching = s.touching.iter().map(|&(a, b, d)| ((a, b), d)).collect();
        self.run_min = s.min_gap;
        self.contacts = s.contacts;
        self.changes.clear();
        self.tick_min = f64::INFINITY;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_contact_begins_deepens_and_parts_once_each() {
        let mut c = Contacts::of(Safety { enabled: false, ..Safety::with_radius(0.1) }, None);
        let far = Vec3::new(5.0, 0.0, 0.0);
        for x in [0.5, 0.19, 0.15, 0.18, 0.3] {
            c.measure(&[Vec3::zeros(), Vec3::new(x, 0.0, 0.0), far], &[]);
        }
        let (min, changes) = c.take();
        assert!((min - (0.15 - 0.2)).abs() < 1e-12, "{min}");
        assert_eq!(changes.len(), 2);
        assert!(matches!(changes[0], Change::Began { a: 0, b: 1, depth } if (depth - 0.01).abs() < 1e-12));
        assert!(matches!(changes[1], Change::Parted { a: 0, b: 1, depth } if (depth - 0.05).abs() < 1e-12));
        assert_eq!(c.count(), 1);
        // A unicycle's body is around its axle, a look-ahead behind the point.
        let mut u = Contacts {
            unicycle: Some(Unicycle { lookahead_m: 0.1, max_linear_mps: None, max_angular_rps: None }),
            ..c
        };
        u.take();
        // Points 0.25 apart, both facing +x: axles 0.25 apart, a 5 cm gap; facing each other:
        // axles 0.45 apart; facing away from each other: 0.05 apart, 15 cm deep in contact.
        u.measure(&[Vec3::zeros(), Vec3::new(0.25, 0.0, 0.0)], &[0.0, 0.0]);
        assert!((u.take().0 - 0.05).abs() < 1e-12);
        u.measure(&[Vec3::zeros(), Vec3::new(0.25, 0.0, 0.0)], &[0.0, std::f64::consts::PI]);
        let (min, ch) = u.take();
        assert!((min - 0.25).abs() < 1e-12 && ch.is_empty(), "{min}");
        u.measure(&[Vec3::zeros(), Vec3::new(0.25, 0.0, 0.0)], &[std::f64::consts::PI, 0.0]);
        let (min, ch) = u.take();
        assert!((min + 0.15).abs() < 1e-12, "{min}");
        assert!(matches!(ch[..], [Change::Began { a: 0, b: 1, .. }]));
    }
}
