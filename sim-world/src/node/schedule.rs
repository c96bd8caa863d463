//! The world node's side of the fault schedule ([`crate::faults::Supervisor`]): handing out
//! the faults due at a tick's start and holding a lockstep tick until a fault is applied and
//! has taken effect; a hang in lockstep (issue 32: the team a tick waits for and senses, with
//! its silent members); how the fault reports measure.

use mission::event::EventRecord;
use mission::FaultAction;

use super::{Output, ReadyScan, WorldNode};
use crate::faults::{self, Stamp};

/// A fault the lockstep world waits for, before tick k begins.
#[derive(Clone, Copy, Debug)]
pub(super) struct Hold {
    pub(super) index: usize,
}

impl WorldNode {
    /// The runner applied fault `stamp.index` of the schedule (handed out as [`Output::Fault`],
    /// or one of a world crash's outage): the world records its one event and, in lockstep,
    /// goes on once the fault has taken effect on the team (a killed robot's token gone, a
    /// restarted one's back). A repeated report is ignored.
    pub fn fault_applied(&mut self, now: f64, stamp: Stamp) {
        self.gen += 1;
        if let Some(rec) = self.sup.as_mut().and_then(|s| s.applied(stamp.index, stamp.t, stamp.unix_ms)) {
            rec.event.log(rec.source, rec.id);
            self.record(rec);
        }
        self.drive(now);
    }

    /// How many robots' tokens a waiting world waits for before it steps (an in-process team
    /// that resumes its world knows who is up; a process waits for those live at its
    /// checkpoint, or `wait_agents_s`). More than the mission's robots is its robots: a world
    /// told to wait for more would wait out `wait_agents_s` for agents that cannot exist.
    pub fn expect_agents(&mut self, n: usize) {
        self.wait_for = n.min(self.mission.n());
    }

    /// Whether fault `index` of the schedule was reported applied.
    pub fn is_fault_applied(&self, index: usize) -> bool {
        self.sup.as_ref().is_some_and(|s| s.is_applied(index))
    }

    /// The events the fault reports read, so far (what a resumed world is given back).
    pub fn history(&self) -> &[EventRecord] {
        &self.history
    }

    /// A resumed world takes in what its earlier incarnations recorded (`events.jsonl`): the
    /// events for the fault reports, and the faults already applied.
    pub fn adopt_history(&mut self, events: &[EventRecord]) {
        self.gen += 1;
        let Some(s) = self.sup.as_mut().filter(|s| !s.is_empty()) else { return };
        s.adopt(events);
        let mut old: Vec<EventRecord> = events.iter().filter(|e| faults::is_reported(e)).cloned().collect();
        old.append(&mut self.history);
        self.history = old;
    }

    /// Hands out the faults due before tick k begins; in lockstep the tick waits for the first
    /// (true: held).
    pub(super) fn fault_gate(&mut self, now: f64) -> bool {
        self.gen += 1;
        let t = self.world.time();
        let Some(sup) = self.sup.as_mut() else { return false };
        while let Some(d) = sup.poll_due(t, now) {
            let index = d.index;
            self.outputs.push_back(Output::Fault(Box::new(d)));
            if self.cfg.lockstep {
                self.held = Some(Hold { index });
                return true;
            }
        }
        false
    }

    /// Whether fault `index` was applied and has taken effect on what the world sees.
    pub(super) fn settled(&self, index: usize) -> bool {
        let Some(sup) = &self.sup else { return true };
        sup.is_applied(index)
            && match sup.schedule()[index].action {
                FaultAction::Kill(i) => !self.alive.contains(&i),
                FaultAction::Restart(i) => self.alive.contains(&i),
                _ => true,
            }
    }

    /// Lockstep: whether every member's command for tick k is in (a hung robot's never
    /// comes: the world does not wait for it, issue 32).
    pub(super) fn lockstep_ready(&self) -> bool {
        // Within a tick and a gen, commands only come: the scan goes on from where it stopped.
        let (k, key) = (self.k(), (self.k(), self.gen));
        // A mutex, not a cell, so that the node stays `Sync` (drivers hold it across awaits);
        // it is never contended.
        let mut scan = self.ready_scan.lock().unwrap_or_else(|e| e.into_inner());
        let (mut from, mut awake) = match *scan {
            ReadyScan { at: Some(at), from, awake } if at == key => (from, awake),
            _ => (0, false),
        };
        while let Some(&i) = self.members.get(from) {
            if self.hung_since(i).is_none() {
                if self.cmds[i as usize].is_none_or(|c| c.tick != k) {
                    *scan = ReadyScan { at: Some(key), from, awake };
                    return false;
                }
                awake = true;
            }
            from += 1;
        }
        *scan = ReadyScan { at: Some(key), from, awake };
        awake
    }

    /// The team the world's sensing names. Free-running: the live robots (the agents make
    /// their own membership). Lockstep, where the agents take the world's: the robots with a
    /// token and not stopped by the watchdog — but a robot the schedule hung stays in it, with
    /// its last pose (`Sensed::silent`), until `stale_after` of simulated time has passed, as
    /// free-running peers keep a silent peer that long (issue 32).
    pub(super) fn team(&self) -> Vec<u32> {
        if !self.cfg.lockstep {
            return self.live();
        }
        let (t, stale) = (self.world.time(), self.mission.stale_after_s());
        let keep = |i: u32| match self.hung_since(i) {
            Some(t0) => t - t0 < stale - 1e-9,
            None => !self.stopped[i as usize],
        };
        self.alive.iter().copied().filter(|&i| keep(i)).collect()
    }

    /// How the fault reports measure: on simulated time in lockstep, whatever the pace.
    pub(super) fn report_clock(&self) -> crate::summary::ReportClock {
        let (stale_after_s, dt) = (self.mission.stale_after_s(), self.mission.dt());
        crate::summary::ReportClock { simulated: self.cfg.lockstep, stale_after_s, dt }
    }

    /// The simulated time the schedule hung robot `i` at, while it is hung.
    pub(super) fn hung_since(&self, i: u32) -> Option<f64> {
        self.sup.as_ref()?.hung_since(i)
    }
}
