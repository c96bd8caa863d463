//! Running totals handed on as increments: a count kept by someone else (Zenoh's access
//! control, a ROS 2 port's or a fleet's refusals by reason) reaches a node's counters as what
//! was added since it was last handed on, so that nothing is counted twice or lost. The one
//! rule for the agent's robot machine, the world node and the world's fleet.

use std::collections::BTreeMap;

/// What of each reason's total has been handed on already.
#[derive(Clone, Debug, Default)]
pub struct Tally {
    given: BTreeMap<&'static str, u64>,
}

impl Tally {
    /// Takes `total` of `reason` as already counted (refusals from before the count began).
    pub fn baseline(&mut self, reason: &'static str, total: u64) {
        self.given.insert(reason, total);
    }

    /// Whether any total of `reason` has been seen (a baseline or an increment).
    pub fn knows(&self, reason: &str) -> bool {
        self.given.contains_key(reason)
    }

    /// The increase of `reason`'s total since the last call, if it grew (a total that went
    /// down, which a running count cannot, is never a negative count).
    pub fn since(&mut self, reason: &'static str, total: u64) -> Option<u64> {
        let given = self.given.entry(reason).or_default();
        let n = total.checked_sub(*given).filter(|&n| n > 0)?;
        *given = total;
        Some(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_increase_is_handed_on_once_and_a_baseline_is_not() {
        let mut t = Tally::default();
        assert!(!t.knows("acl"));
        t.baseline("acl", 5);
        assert!(t.knows("acl"));
        assert_eq!(t.since("acl", 5), None);
        assert_eq!(t.since("acl", 8), Some(3));
        assert_eq!(t.since("acl", 8), None);
        assert_eq!(t.since("ros2-cdr", 2), Some(2), "no baseline: counted from 0");
        assert_eq!(t.since("acl", 7), None, "never negative");
        assert_eq!(t.since("acl", 9), Some(1));
    }
}
