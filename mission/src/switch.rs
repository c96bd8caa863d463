//! Live retargeting of a team that no world senses for (issue 34): the agents of ROS 2 robots
//! keep the active target themselves, and every one of them switches to a new one at the same
//! tick of the Unix clock's grid (`agent::ros2`'s ticks), pure and sans I/O.
//!
//! A switch is a [`Switch`]: a target and the grid tick `tick` from which it is active. Two
//! sources make one, and both fix the tick before any agent hears of it, so no agent has to
//! agree with another at run time:
//! - **the world** (the recorder of `mission run --real-robots`, or `sim-world`'s simulated
//!   fleet), for an operator's `mission target` and for the mission's `[[retarget]]` schedule:
//!   it announces the switch on the team's `goal` key [`LEAD_S`] ahead, and re-announces the
//!   latest one every [`RESEND_S`] for the rest of the run;
//! - **a `geometry_msgs/msg/PoseStamped` on the goal topic** (RViz2's "2D Goal Pose"), which
//!   every agent and the world hear: the tick follows from the message's own header stamp
//!   ([`GoalTopic::take`]), the same for every receiver.
//!
//! Switches are ordered by (tick, nonce), and the latest wins everywhere ([`GoalBook::offer`]):
//! whatever order an agent hears them in, it ends on the one every other agent ends on. An
//! agent that missed an announcement takes the next re-announcement, so it steers to another
//! target than its mates for at most [`RESEND_S`] after the tick (plus the link's delay), not
//! for the rest of the run; one that hears a switch after its tick switches at once.

use crate::event::RetargetBy;
use crate::goal::WireTarget;
use crate::ros2::RobotPose;

/// Seconds between a switch's announcement (or a goal's stamp) and the tick it takes effect:
/// enough for the message to reach every agent over a lab's network before that tick.
pub const LEAD_S: f64 = 0.25;
/// Seconds between two announcements of the world's latest switch: what a lost one costs.
pub const RESEND_S: f64 = 0.1;
/// Goals on the goal topic at most this often (by their stamps, so every receiver refuses the
/// same ones): a person clicks, a flood is refused and counted (`goal-rate`).
pub const MIN_GOAL_INTERVAL_S: f64 = 0.5;
/// A goal stamped further than this from the receiver's clock is refused (`goal-stamp`): a
/// replayed old goal, or one from the far future that would outrank every later goal.
pub const STAMP_WINDOW_S: f64 = 2.0;
/// A switch announced for a tick further ahead than this is refused (`switch-ahead`), for the
/// same reason.
pub const MAX_AHEAD_S: f64 = 2.0;

/// The target `goal`, active from tick `tick` of the Unix clock's grid. `nonce` tells two
/// switches of one tick apart (an operator's request id, a goal's stamp, a schedule's index).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Switch {
    pub tick: u64,
    pub nonce: u64,
    pub by: RetargetBy,
    pub goal: WireTarget,
}

impl Switch {
    /// The order of switches: the later tick, then the larger nonce, wins.
    pub fn rank(&self) -> (u64, u64) {
        (self.tick, self.nonce)
    }
}

/// The grid tick at `unix_ns` on a grid of `rate_hz`: ⌊t · rate⌋.
pub fn tick_at(unix_ns: i64, rate_hz: f64) -> u64 {
    (unix_ns as f64 * 1e-9 * rate_hz + 1e-6).floor().max(0.0) as u64
}

/// The tick a switch decided at `unix_ns` takes effect: [`LEAD_S`] later.
pub fn switch_tick(unix_ns: i64, rate_hz: f64) -> u64 {
    tick_at(unix_ns, rate_hz) + (LEAD_S * rate_hz).ceil() as u64
}

/// One receiver's view of the active target: the one in effect, and the switch still to come.
#[derive(Clone, Debug, PartialEq)]
pub struct GoalBook {
    active: WireTarget,
    /// The switch that made `active` (none: the mission file's first target).
    taken: Option<Switch>,
    pending: Option<Switch>,
}

impl GoalBook {
    /// Starting on the mission's own target.
    pub fn new(initial: WireTarget) -> GoalBook {
        GoalBook { active: initial, taken: None, pending: None }
    }

    /// A switch heard at grid tick `now_tick` (rate `rate_hz`): kept if it outranks every
    /// switch known (`Ok(true)`), ignored if it does not (`Ok(false)`: old, or heard before),
    /// refused if its tick is too far ahead (`Err`, the reason to count).
    ///
    /// `announced`: the world's announcement, which also replaces a switch of the same rank
    /// with another target. A goal keeps the scale of the latest target its receiver knew
    /// ([`GoalTopic::take`]); an agent that heard a goal before an earlier retarget's
    /// announcement made it with an older scale, and the world's re-announcement mends that.
    pub fn offer(&mut self, s: Switch, now_tick: u64, rate_hz: f64, announced: bool) -> Result<bool, &'static str> {
        if s.tick > now_tick + (MAX_AHEAD_S * rate_hz).ceil() as u64 {
            return Err("switch-ahead");
        }
        let mends = |l: &Switch| announced && l.rank() == s.rank() && l.goal != s.goal;
        if self.latest().is_some_and(|l| l.rank() >= s.rank() && !mends(&l)) {
            return Ok(false);
        }
        self.pending = Some(s);
        Ok(true)
    }

    /// The target of tick `k`: the pending switch is taken once its tick has come, and is
    /// returned that once.
    pub fn at(&mut self, k: u64) -> (WireTarget, Option<Switch>) {
        match self.pending {
            Some(s) if s.tick <= k => {
                self.pending = None;
                self.taken = Some(s);
                self.active = s.goal;
                (s.goal, Some(s))
            }
            _ => (self.active, None),
        }
    }

    /// The target in effect now.
    pub fn active(&self) -> WireTarget {
        self.active
    }

    /// The latest switch known, taken or still to come (what the world re-announces).
    pub fn latest(&self) -> Option<Switch> {
        self.pending.or(self.taken)
    }

    /// The target a new goal keeps the scale and hold of: the latest known.
    pub fn latest_goal(&self) -> WireTarget {
        self.latest().map_or(self.active, |s| s.goal)
    }
}

/// The goal topic's receiver: which frame a goal must be given in, and the stamp of the last
/// goal taken (for the rate limit).
#[derive(Clone, Debug, PartialEq)]
pub struct GoalTopic {
    frame: String,
    last_stamp: Option<i64>,
}

impl GoalTopic {
    /// Goals in frame `frame` (`[robots] goal_frame`).
    pub fn new(frame: &str) -> GoalTopic {
        GoalTopic { frame: frame.to_string(), last_stamp: None }
    }

    /// A goal `pose` in frame `frame_id`, received at `now_ns` (Unix ns), as a switch on a grid
    /// of `rate_hz`: its position is the centroid (z kept only in 3D: `planar`) and its yaw the
    /// rotation about z; the scale and hold are `keep`'s (the latest target's). Refused, with
    /// the reason to count: another frame, a stamp outside [`STAMP_WINDOW_S`] of the clock, a
    /// goal within [`MIN_GOAL_INTERVAL_S`] of the last, or a target off the mission's bounds.
    pub fn take(
        &mut self,
        pose: &RobotPose,
        frame_id: &str,
        keep: &WireTarget,
        planar: bool,
        now_ns: i64,
        rate_hz: f64,
    ) -> Result<Switch, &'static str> {
        if frame_id != self.frame {
            return Err("goal-frame");
        }
        let stamp = pose.stamp_ns;
        if stamp <= 0 || ((stamp - now_ns) as f64 * 1e-9).abs() > STAMP_WINDOW_S {
            return Err("goal-stamp");
        }
        if self.last_stamp.is_some_and(|l| ((stamp - l) as f64 * 1e-9) < MIN_GOAL_INTERVAL_S) {
            return Err("goal-rate");
        }
        let p = pose.position;
        let goal = WireTarget {
            centroid: [p.x, p.y, if planar { 0.0 } else { p.z }],
            theta: pose.yaw,
            axis: [0.0, 0.0, 1.0],
            scale: keep.scale,
            hold_s: keep.hold_s,
        };
        goal.check().map_err(|_| "goal-out-of-bounds")?;
        self.last_stamp = Some(stamp);
        Ok(Switch { tick: switch_tick(stamp, rate_hz), nonce: stamp as u64, by: RetargetBy::GoalTopic, goal })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::Vec3;

    fn target(x: f64) -> WireTarget {
        WireTarget { centroid: [x, 0.0, 0.0], theta: 0.0, axis: [0.0, 0.0, 1.0], scale: 1.5, hold_s: 0.5 }
    }

    fn switch(tick: u64, nonce: u64, x: f64) -> Switch {
        Switch { tick, nonce, by: RetargetBy::Operator, goal: target(x) }
    }

    /// Whatever order two receivers hear the same switches in, they end on the same target,
    /// and each switch is taken at its own tick.
    #[test]
    fn the_latest_switch_wins_in_any_order() {
        let all = [switch(120, 1, 1.0), switch(100, 9, 2.0), switch(120, 3, 3.0), switch(90, 4, 4.0)];
        let mut ends = Vec::new();
        for order in [[0, 1, 2, 3], [3, 2, 1, 0], [1, 3, 0, 2], [2, 0, 3, 1]] {
            let mut b = GoalBook::new(target(0.0));
            for i in order {
                b.offer(all[i], 80, 100.0, true).unwrap();
            }
            assert_eq!(b.at(119), (target(0.0), None), "nothing before its tick");
            let (g, taken) = b.at(120);
            assert_eq!(taken.map(|s| s.rank()), Some((120, 3)));
            assert_eq!(b.at(121), (g, None), "taken once");
            ends.push(g);
        }
        assert!(ends.iter().all(|g| *g == target(3.0)), "{ends:?}");
    }

    /// A switch heard after its tick is taken at once; an old one, or one heard again, changes
    /// nothing; one announced too far ahead is refused.
    #[test]
    fn late_old_repeated_and_far_switches() {
        let mut b = GoalBook::new(target(0.0));
        assert_eq!(b.offer(switch(100, 1, 1.0), 150, 100.0, true), Ok(true));
        assert_eq!(b.at(150).1.map(|s| s.tick), Some(100), "late: at once");
        assert_eq!(b.offer(switch(100, 1, 1.0), 151, 100.0, true), Ok(false), "the re-announcement");
        assert_eq!(b.offer(switch(99, 7, 5.0), 151, 100.0, true), Ok(false), "an older one");
        assert_eq!(b.at(152), (target(1.0), None));
        assert_eq!(b.offer(switch(152 + 201, 1, 6.0), 152, 100.0, true), Err("switch-ahead"));
        assert_eq!(b.offer(switch(152 + 200, 1, 6.0), 152, 100.0, true), Ok(true));
        assert_eq!(b.latest_goal(), target(6.0));
        assert_eq!(b.active(), target(1.0));
    }

    /// A receiver's own switch of a goal (made with an older scale) is replaced by the world's
    /// announcement of the same rank, and only by that: its own second copy changes nothing.
    #[test]
    fn the_worlds_announcement_mends_a_goal_made_with_an_older_target() {
        let mut b = GoalBook::new(target(0.0));
        let mine = switch(100, 5, 1.0);
        let worlds = Switch { goal: WireTarget { scale: 2.0, ..mine.goal }, ..mine };
        assert_eq!(b.offer(mine, 90, 100.0, false), Ok(true));
        assert_eq!(b.at(100).1, Some(mine));
        assert_eq!(b.offer(worlds, 101, 100.0, false), Ok(false), "not announced: not a mend");
        assert_eq!(b.offer(mine, 101, 100.0, true), Ok(false), "the same switch again");
        assert_eq!(b.offer(worlds, 101, 100.0, true), Ok(true));
        assert_eq!(b.at(101), (worlds.goal, Some(worlds)), "taken at the next sensing");
        assert_eq!(b.offer(worlds, 102, 100.0, true), Ok(false));
    }

    fn goal(x: f64, yaw: f64, stamp_ns: i64) -> RobotPose {
        RobotPose { position: Vec3::new(x, 2.0, 0.7), yaw, stamp_ns, linear: 0.0, angular: 0.0 }
    }

    /// A goal is the centroid and the rotation, the scale and hold kept; every receiver makes
    /// the same switch from it, whenever it heard it; the rate limit and the checks refuse by
    /// reason.
    #[test]
    fn a_goal_pose_is_the_same_switch_for_every_receiver() {
        let (rate, stamp) = (50.0, 1_700_000_000_123_000_000_i64);
        let keep = target(0.0);
        let mut a = GoalTopic::new("world");
        let mut b = GoalTopic::new("world");
        let sa = a.take(&goal(1.0, 0.5, stamp), "world", &keep, true, stamp + 3_000_000, rate).unwrap();
        let sb = b.take(&goal(1.0, 0.5, stamp), "world", &keep, true, stamp + 90_000_000, rate).unwrap();
        assert_eq!(sa, sb);
        assert_eq!(sa.tick, tick_at(stamp, rate) + 13, "0.25 s at 50 Hz, rounded up");
        assert_eq!(sa.goal, WireTarget { centroid: [1.0, 2.0, 0.0], theta: 0.5, ..keep });
        assert_eq!(sa.by, RetargetBy::GoalTopic);
        let s3 = GoalTopic::new("world").take(&goal(1.0, 0.5, stamp), "world", &keep, false, stamp, rate).unwrap();
        assert_eq!(s3.goal.centroid, [1.0, 2.0, 0.7], "3D keeps z");

        assert_eq!(a.take(&goal(2.0, 0.0, stamp + 400_000_000), "world", &keep, true, stamp, rate), Err("goal-rate"));
        assert!(a.take(&goal(2.0, 0.0, stamp + 500_000_000), "world", &keep, true, stamp, rate).is_ok());
        let mut c = GoalTopic::new("world");
        assert_eq!(c.take(&goal(1.0, 0.0, stamp), "map", &keep, true, stamp, rate), Err("goal-frame"));
        assert_eq!(
            c.take(&goal(1.0, 0.0, stamp - 2_100_000_000), "world", &keep, true, stamp, rate),
            Err("goal-stamp")
        );
        assert_eq!(c.take(&goal(1.0, 0.0, 0), "world", &keep, true, stamp, rate), Err("goal-stamp"));
        assert_eq!(c.take(&goal(1e12, 0.0, stamp), "world", &keep, true, stamp, rate), Err("goal-out-of-bounds"));
        assert!(c.take(&goal(1.0, 0.0, stamp), "world", &keep, true, stamp, rate).is_ok(), "refusals leave no mark");
    }
}
