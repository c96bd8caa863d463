//! The world's side of live retargeting for ROS 2 robots (issue 34, `mission::switch`): their
//! agents hear no sensing from a world, so a change of target reaches them as a [`Switch`]
//! on the team's `goal` key, announced ahead of the grid tick it takes effect at and
//! re-announced every [`switch::RESEND_S`]. The world itself judges the team against the new
//! target from its first sample at or after that tick.
//!
//! Three sources: an operator's `mission target` (`Retarget`), a goal on the goal topic (the
//! fleet hands it over, [`WorldNode::goal_pose`]), and the mission's `[[retarget]]` schedule,
//! which `Reach` applies at its time as for any world, announced [`switch::LEAD_S`] before.

use mission::event::RetargetBy;
use mission::keys::Topic;
use mission::ros2::RobotPose;
use mission::switch::{self, GoalBook, GoalTopic, Switch};
use mission::wire::{Body, WireTarget};

use super::{Phase, Transmit, WorldNode};

/// The switches of a ROS 2 team, as the world keeps them.
#[derive(Clone, Debug)]
pub struct Goals {
    book: GoalBook,
    topic: GoalTopic,
    next_resend: f64,
    /// How many of the mission's `[[retarget]]`s were announced.
    scheduled: usize,
}

impl Goals {
    /// A ROS 2 mission's goals; `None` for the world's own robots, which the sensing steers.
    pub fn of(mission: &mission::Mission) -> Option<Goals> {
        let r = mission.robots.as_ref()?;
        Some(Goals {
            book: GoalBook::new(WireTarget::from(&mission.targets[0])),
            topic: GoalTopic::new(&r.goal_frame),
            next_resend: f64::INFINITY,
            scheduled: 0,
        })
    }

    /// A resumed world (a checkpoint's progress): the schedule's retargets already applied
    /// are not announced again. Announced anew, an old one would name a tick from now on, and
    /// so outrank every switch the agents took since.
    pub(super) fn resume(&mut self, scheduled_done: usize) {
        self.scheduled = scheduled_done;
    }
}

impl WorldNode {
    fn unix_ns(&self, now: f64) -> i64 {
        self.cfg.unix_origin_ms as i64 * 1_000_000 + (now * 1e9) as i64
    }

    /// Announces `s` if it outranks every switch known.
    fn announce(&mut self, now: f64, s: Switch) {
        let (k, rate) = (switch::tick_at(self.unix_ns(now), self.mission.rate_hz), self.mission.rate_hz);
        let Some(g) = self.goals.as_mut() else { return };
        // The world's own book is the one every announcement comes from: nothing to mend.
        match g.book.offer(s, k, rate, false) {
            Ok(true) => {
                tracing::info!(tick = s.tick, nonce = s.nonce, by = ?s.by, goal = ?s.goal, "switch announced");
                g.next_resend = now;
                self.resend(now);
            }
            Ok(false) => {}
            Err(reason) => self.drop_msg(reason),
        }
    }

    /// The latest switch again, if its time has come ([`switch::RESEND_S`]).
    fn resend(&mut self, now: f64) {
        let Some(g) = self.goals.as_mut().filter(|g| now >= g.next_resend) else { return };
        let Some(s) = g.book.latest() else { return };
        g.next_resend = now + switch::RESEND_S;
        let body = Body::Switch { tick: s.tick, nonce: s.nonce, by: s.by, goal: s.goal };
        self.transmits.push_back(Transmit { topic: Topic::Goal, body });
    }

    /// An operator's `mission target` for a ROS 2 team: a switch [`switch::LEAD_S`] ahead (a
    /// repeated request, already announced, changes nothing; the answer on `target/now` comes
    /// when the world takes it). Returns false for a world of its own robots.
    pub(super) fn retarget_ros(&mut self, now: f64, nonce: u64, goal: WireTarget) -> bool {
        let Some(g) = self.goals.as_ref() else { return false };
        if g.book.latest().is_some_and(|s| s.nonce == nonce && s.by == RetargetBy::Operator) {
            return true;
        }
        let tick = switch::switch_tick(self.unix_ns(now), self.mission.rate_hz);
        self.announce(now, Switch { tick, nonce, by: RetargetBy::Operator, goal });
        true
    }

    /// A goal on the goal topic (a `PoseStamped` in frame `frame_id`), received at `now`: the
    /// switch every agent makes of it too, announced again for any that missed it; refused
    /// and counted by reason.
    pub fn goal_pose(&mut self, now: f64, pose: &RobotPose, frame_id: &str) {
        let (now_ns, rate, planar) = (self.unix_ns(now), self.mission.rate_hz, self.mission.dim == mission::Dim::D2);
        let Some(g) = self.goals.as_mut() else { return };
        self.stats.counters.received += 1;
        let keep = g.book.latest_goal();
        match g.topic.take(pose, frame_id, &keep, planar, now_ns, rate) {
            Ok(s) => self.announce(now, s),
            Err(reason) => self.drop_msg(reason),
        }
    }

    /// At each tick of a ROS 2 team: the schedule's next retarget announced [`switch::LEAD_S`]
    /// before its time, the switch due taken (an operator's or a goal's: `Reach` applies it at
    /// this sample; the schedule's `Reach` applies itself), the latest re-announced.
    pub(super) fn goals_tick(&mut self, now: f64) {
        let Phase::Stepping { .. } = self.phase else { return };
        let t = self.world.time();
        let unix_ns = self.unix_ns(now);
        let Some(g) = self.goals.as_mut() else { return };
        if let Some(r) = self.mission.retargets.get(g.scheduled).filter(|r| r.at_s - t <= switch::LEAD_S + 1e-9) {
            g.scheduled += 1;
            let at_ns = unix_ns + ((r.at_s - t).max(0.0) * 1e9) as i64;
            let tick = switch::tick_at(at_ns, self.mission.rate_hz);
            let s =
                Switch { tick, nonce: g.scheduled as u64, by: RetargetBy::Schedule, goal: WireTarget::from(&r.spec) };
            self.announce(now, s);
        }
        let k = switch::tick_at(unix_ns, self.mission.rate_hz);
        let Some(g) = self.goals.as_mut() else { return };
        if let (_, Some(s)) = g.book.at(k) {
            if s.by != RetargetBy::Schedule {
                self.reach.request(s.nonce, s.goal.spec(), s.by);
            }
        }
        self.resend(now);
    }
}
