//! The world node's inputs: a message by its key (commands, agents' events and counters, an
//! operator's retarget), a liveliness token, and a command through the emulated link.

use mission::event::{Event, EventRecord, Source};
use mission::keys::Topic;
use mission::law::Vec3;
use mission::wire::{self, Body};

use super::{Cmd, Phase, Transmit, WorldNode, EVENT_BURST, EVENT_RATE_PER_S, LATENCY_CAP};

impl WorldNode {
    /// Zenoh's access control's refusals so far, a process-wide total the driver reads each
    /// turn: those since the last call are counted with the node's own refusals ("acl"). The
    /// first total is the baseline — refusals before the world's loop (its session's set-up)
    /// are not traffic to the team.
    pub fn handle_acl_total(&mut self, now: f64, total: u64) {
        if !self.acl.knows("acl") {
            self.acl.baseline("acl", total);
        } else if let Some(n) = self.acl.since("acl", total) {
            self.handle(now, super::Input::Dropped { reason: "acl", n });
        }
    }

    pub(super) fn body(&mut self, now: f64, topic: Topic, body: Body) {
        match (topic, body) {
            (Topic::Cmd(_), Body::Command { id, epoch, tick, vel }) => {
                if epoch != self.epoch {
                    self.drop_msg("epoch");
                } else if self.sensed_tick[id as usize].is_none_or(|k| tick > k) {
                    self.drop_msg("unsensed-tick");
                } else {
                    self.command_in(now, id, tick, wire::from_wire(vel))
                }
            }
            (Topic::Event(_), Body::Event { id, unix_ms, event }) => {
                let (tokens, at) = &mut self.event_bucket[id as usize];
                *tokens = (*tokens + (now - *at) * EVENT_RATE_PER_S).min(EVENT_BURST);
                *at = now;
                if *tokens < 1.0 {
                    self.drop_msg("event-rate");
                    return;
                }
                *tokens -= 1.0;
                let t = Some(self.world.time());
                self.record(EventRecord { t, unix_ms, source: Source::Agent, id: Some(id), event });
            }
            (Topic::Stats(_), Body::Stats { id, counters, dropped_by_reason }) => {
                self.stats.agents.insert(id, counters);
                if dropped_by_reason.is_empty() {
                    self.stats.agents_dropped_by_reason.remove(&id);
                } else {
                    self.stats.agents_dropped_by_reason.insert(id, dropped_by_reason);
                }
            }
            (Topic::Target, Body::Retarget { nonce, goal }) => {
                self.stats.counters.received += 1;
                // The wire checked the numbers; the dimension is the mission's.
                let flat = goal.centroid[2] == 0.0 && goal.axis == [0.0, 0.0, 1.0];
                if self.mission.dim == mission::Dim::D2 && !flat {
                    self.drop_msg("target-not-planar");
                } else if self.phase == Phase::Done {
                    self.drop_msg("target-after-end");
                } else if let Some(a) =
                    self.announced.iter().find(|a| matches!(a, Body::Retargeted { nonce: n, .. } if *n == nonce))
                {
                    // The operator asks again (it had not heard us yet): the same answer, not a
                    // second retarget.
                    let body = a.clone();
                    self.transmits.push_back(Transmit { topic: Topic::TargetNow, body });
                } else if self.retarget_ros(now, nonce, goal) {
                    // ROS 2 robots' agents hear of it on `goal`, ahead of its tick.
                } else if self.reach.requested() != Some(nonce) {
                    tracing::info!(nonce, ?goal, "retarget requested");
                    self.reach.request(nonce, goal.spec(), mission::event::RetargetBy::Operator);
                }
            }
            _ => self.drop_msg("wrong-body-for-key"),
        }
    }

    pub(super) fn token(&mut self, now: f64, id: u32, up: bool) {
        let changed = if up { self.alive.insert(id) } else { self.alive.remove(&id) };
        if changed {
            self.gen += 1;
            self.event(now, Some(id), if up { Event::AgentUp {} } else { Event::AgentDown {} });
        }
    }

    pub(super) fn drop_msg(&mut self, reason: &str) {
        self.stats.counters.dropped += 1;
        *self.stats.dropped_by_reason.entry(reason.to_string()).or_default() += 1;
    }

    /// A command arrived from robot `id`: through the emulated link (loss, delay).
    pub(super) fn command_in(&mut self, now: f64, id: u32, tick: u64, vel: Vec3) {
        self.stats.counters.received += 1;
        match self.link.draw_s(&mut self.net_rng) {
            None => self.drop_msg("emulated-loss"),
            Some(d) if d > 0.0 => {
                self.stats.counters.delayed += 1;
                self.delayed_cmds.push(now + d, (id, tick, vel));
            }
            Some(_) => self.apply_command(now, id, tick, vel),
        }
    }

    pub(super) fn apply_command(&mut self, now: f64, id: u32, tick: u64, vel: Vec3) {
        let i = id as usize;
        if self.cmds[i].is_some_and(|c| c.tick > tick) {
            return; // overtaken by a newer command
        }
        if self.cfg.lockstep && tick != self.k() {
            // A lockstep tick takes only its own commands. An older one is a thawed agent
            // working through what it received while hung (issue 32): whether it arrives before
            // or after the tick ends is the wall clock's choice, and it must not steer.
            return;
        }
        self.cmds[i] = Some(Cmd { tick, vel, at: now });
        if let Some(&(_, at)) = self.sent_at[i].iter().find(|(t, _)| *t == tick) {
            if self.latency.len() < LATENCY_CAP {
                self.latency.push(now - at);
            }
        }
    }
}
