//! The fault schedule's actions on the in-process team: a fault the world handed out (issue
//! 16's schedule, applied by the world's node, one implementation for every run), and the world
//! process's own crash and resume.

use mission::node::Input;
use mission::{FaultAction, FaultSpec};

use super::{Slot, Team, UNIX_ORIGIN_MS};
use crate::faults::{Due, Stamp};
use crate::node::WorldNode;

impl Team {
    /// Applies the faults the world handed out, in order, each after what the last caused.
    pub(super) fn apply_dues(&mut self) {
        while let Some(d) = self.dues.pop_front() {
            self.apply(d);
            self.settle();
        }
    }

    pub(super) fn stamp(&self, index: usize, t: f64) -> Stamp {
        Stamp { index, t, unix_ms: UNIX_ORIGIN_MS + (self.now * 1000.0).round() as u64 }
    }

    /// A fault the world handed out: applied, then reported to it.
    pub(super) fn apply(&mut self, d: Due) {
        let stamp = self.stamp(d.index, d.t);
        self.stamps.push(stamp);
        if d.fault.action == FaultAction::KillWorld {
            self.crash(&d);
            return;
        }
        self.act(d.fault.action);
        if !self.down {
            self.world.fault_applied(self.now, stamp);
            self.after_world();
        }
    }

    /// A fault of an outage, due on the virtual clock.
    pub(super) fn apply_planned(&mut self, index: usize, f: FaultSpec, t: f64) {
        self.stamps.push(self.stamp(index, t));
        if f.action == FaultAction::ResumeWorld {
            self.resume();
        } else {
            self.act(f.action);
        }
    }

    /// The world process dies: its node is dropped (the records since its checkpoint with it),
    /// every agent sees its token vanish, and the outage's faults are put on the clock.
    pub(super) fn crash(&mut self, d: &Due) {
        self.down = true;
        self.history = self.world.history().to_vec();
        if let Some(b) = self.since_checkpoint.as_mut() {
            b.clear();
        }
        self.scheduled_world = f64::INFINITY;
        self.plan = d.outage.iter().map(|&(after, j, f)| (self.now + after, j, f, d.t)).collect();
        self.world_token(false);
    }

    /// The world process starts again from its last checkpoint (afresh without one), given back
    /// what it kept for the reports and told of every fault applied, then sees the tokens alive.
    pub(super) fn resume(&mut self) {
        let built = match &self.checkpoint {
            Some(ck) => WorldNode::resume(self.mission.clone(), self.world_cfg.clone(), ck, self.now),
            None => WorldNode::new(self.mission.clone(), self.world_cfg.clone(), self.now),
        };
        let mut w = built.expect("the world resumes from its own checkpoint of the same mission");
        w.adopt_history(&self.history);
        let up: Vec<u32> =
            (0..self.agents.len() as u32).filter(|&j| !matches!(self.agents[j as usize], Slot::Dead)).collect();
        w.expect_agents(up.len());
        self.world = w;
        self.down = false;
        for s in self.stamps.clone() {
            self.world.fault_applied(self.now, s);
        }
        for j in up {
            let key = self.keys.alive(j, &self.zid(j));
            self.world.handle(self.now, Input::Liveliness { key: &key, up: true });
        }
        self.after_world();
        self.world_token(true);
    }

    /// What a fault does to an agent's process.
    pub(super) fn act(&mut self, action: FaultAction) {
        match action {
            FaultAction::Kill(i) => {
                if !matches!(self.agents[i as usize], Slot::Dead) {
                    self.agents[i as usize] = Slot::Dead;
                    self.scheduled[i as usize] = f64::INFINITY;
                    self.token(i, false);
                }
            }
            FaultAction::Restart(i) => {
                if matches!(self.agents[i as usize], Slot::Dead) {
                    self.start_agent(i);
                }
            }
            FaultAction::Stop(i) => {
                if let Slot::Running(a) = std::mem::replace(&mut self.agents[i as usize], Slot::Dead) {
                    self.agents[i as usize] = Slot::Stopped(a, Vec::new());
                    self.scheduled[i as usize] = f64::INFINITY;
                }
            }
            FaultAction::Cont(i) => {
                if let Slot::Stopped(a, inbox) = std::mem::replace(&mut self.agents[i as usize], Slot::Dead) {
                    self.agents[i as usize] = Slot::Running(a);
                    for m in inbox {
                        self.deliver(i, m);
                    }
                    if let Slot::Running(a) = &mut self.agents[i as usize] {
                        a.handle_timeout(self.now, 0);
                    }
                    self.after_agent(i);
                }
            }
            // A crash is handled whole by `crash`, a resume only ever comes in its outage.
            FaultAction::KillWorld | FaultAction::ResumeWorld => {}
        }
    }
}
