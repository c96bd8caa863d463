//! The agent's safety filter, after the law (issue 31): what the core knows of its peers put
//! to `mission::safety`'s filter, one implementation for every run.

use mission::law::Vec3;
use mission::safety::Neighbour;

use super::{AgentCore, PLACE_WAIT_STALES};

impl AgentCore {
    /// The safety filter on the law's command `nominal` for our sensing of `tick` (issue 31,
    /// `mission::safety`). The members keep clear of each other by halves; every other robot we
    /// have heard of is an obstacle at its last position, grown by how far it can go before its
    /// watchdog stops it. The filter works on what we know, not on a prediction (a filter on a
    /// guess guards the guess): our sensed position and each peer's last pose, each separation
    /// grown by how far both robots can move in the time that view is old — the peer's pose's
    /// age and our loop delay (the longest of the last measured), in the world's ticks — at the
    /// world's speed bound (`Mission::max_speed`; without one, at the speeds they last
    /// commanded, an estimate).
    pub(super) fn guard(&mut self, tick: u64, nominal: Vec3, wants: &[Vec3]) -> Vec3 {
        let Some(filter) = self.safety.as_mut() else { return nominal };
        let Some(own) = self.own.as_ref() else { return nominal };
        let m = &*self.mission;
        let dt = m.dt();
        if !self.lockstep && m.robots.is_none() && !self.predictor.has_measured() {
            // Free-running, how old our view is when our command acts is known only once the
            // world's sensing has said which of our commands it held (a loop): until then, a
            // robot that moved could not bound how far it is from where it thinks. It waits one
            // loop, still (a still robot is always safe while every gap is ≥ 0). A ROS 2 robot's
            // port measures the loop from its odometry's stamps, which a robot may not give (a
            // stamp of 0): it does not wait, and until measured its loop delay is taken as
            // nothing but the pose's age.
            self.safety_stats.waiting += 1;
            return Vec3::zeros();
        }
        // A peer whose token says it is there but whose pose has not reached us: we know it is
        // somewhere, not where. Still until it is placed — but not for ever: a peer whose robot
        // never reports (its odometry never started, issue 33) would hold the team still for
        // good. Its first pose normally follows its token within a period or two; after
        // PLACE_WAIT_STALES × stale_after without one, the team goes on without it, a robot
        // nobody can see being one nobody can keep clear of (README, "Safety").
        let (now, wait) = (own.at, PLACE_WAIT_STALES * self.cfg.stale_after);
        let unplaced =
            |j: usize| j as u32 != self.id && self.has_token[j] && !self.peers.has(j) && now - self.token_at[j] <= wait;
        if !self.lockstep && (0..self.peers.len()).any(unplaced) {
            self.safety_stats.waiting += 1;
            return Vec3::zeros();
        }
        // How long one command can act: a tick in lockstep; free-running, until the world's
        // watchdog stops the robot. A ROS 2 robot's own timeout is not ours to know (a TurtleBot
        // 3 keeps its last command): until our dead man's switch stops it, at the latest.
        let switch_s = self.cfg.stale_after + dt;
        let stop_s = match m.watchdog_s() {
            Some(w) if m.robots.is_some() => w.max(switch_s),
            Some(w) => w,
            None => switch_s,
        };
        // In lockstep every tick's command replaces the last: one period. Free-running over
        // links that may lose a command (`[world] dropout`), until the watchdog stops the robot.
        // Otherwise two periods: a command one tick late (a scheduling stall, jitter) is
        // covered, and every further one only uses up the margin — a shorter hold lets pairs
        // close in as fast as in lockstep, where a watchdog-long one held lined-up unicycles
        // back so long that they never formed (turtlebots-lineup, free-running).
        let hold_s = if self.lockstep {
            dt
        } else if m.world.dropout > 0.0 {
            stop_s.max(dt)
        } else {
            (2.0 * dt).min(stop_s.max(dt))
        };
        let limit = m.max_speed();
        let lag = (self.predictor.longest_loop_ticks() - 1) as f64 * dt;
        let own_speed = limit.unwrap_or(self.last_vel.norm().max(nominal.norm()));
        let is_member = &self.is_member;
        let peers = &self.peers;
        let neighbours = (0..peers.len()).filter(|&j| j as u32 != self.id).filter_map(|j| {
            let e = peers.get(j)?;
            let speed = limit.unwrap_or(e.vel.norm());
            // A pose predicted `ahead` ticks (`predict = "full"`) is the sensed position plus the
            // commands still on their way: within `ahead` ticks of travel of the sensed one.
            let age = (e.tick.map_or(0, |k| tick.saturating_sub(k)) + e.ahead as u64) as f64 * dt;
            Some(if is_member[j] {
                Neighbour {
                    pos: e.pos,
                    grow: speed * (age + lag) + own_speed * lag,
                    cooperative: true,
                    speed,
                    wants: wants.get(j).copied().unwrap_or_else(Vec3::zeros),
                }
            } else {
                Neighbour {
                    pos: e.pos,
                    grow: speed * (stop_s + age + lag) + own_speed * lag,
                    cooperative: false,
                    speed,
                    wants: Vec3::zeros(),
                }
            })
        });
        let r = filter.command(own.pos, nominal, hold_s, neighbours);
        let st = &mut self.safety_stats;
        st.active += r.active as u64;
        st.resolving += r.resolving as u64;
        st.inside += r.inside as u64;
        // What we send is what the robot will do: scaled to the speed it executes unsaturated
        // (a scaling keeps every half-plane, each b being ≥ 0), so that our pose's command, and
        // the positions predicted from our commands (`predict = "full"`), are the robot's own.
        match m.max_command() {
            Some(l) if r.u.norm() > l => r.u * (l / r.u.norm()),
            _ => r.u,
        }
    }
}
