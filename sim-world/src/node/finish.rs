//! A run's end: the world's last sample and its summary (`summary.json`), whichever way the
//! run ended (reached, timed out, interrupted).

use mission::event::Event;
use mission::keys::Topic;

use super::{Output, Phase, WorldNode};
use crate::faults::Supervisor;
use crate::summary::{FinalErrors, Latency, Mode, SafetyFilter, Status, Summary};

impl WorldNode {
    /// Ends the run at `now`: its summary out, and nothing sent after it but what observers read.
    pub(super) fn finish(&mut self, now: f64, interrupted: bool) {
        let last = match self.last_sample.clone() {
            Some(s) => s,
            None => {
                let live = self.live();
                self.reach.sample(self.k(), self.world.time(), self.world.positions(), &live)
            }
        };
        if self.cfg.status_every_s.is_some() {
            self.outputs.push_back(Output::Status(Status::of(&last, self.mission.n(), self.never_observed())));
        }
        let converged = self.reach.progress().done();
        let summary = Summary {
            mission: self.mission.name.clone(),
            law: self.mission.controller.law.name().into(),
            n: self.mission.n(),
            dim: self.mission.dim.n(),
            mode: if self.cfg.lockstep { Mode::Lockstep } else { Mode::FreeRunning },
            converged,
            interrupted,
            targets: self.reach.progress().outcomes(),
            final_errors: FinalErrors::from(&last.metrics),
            final_live: last.live.clone(),
            no_pose: self.never_observed(),
            steps: last.k,
            dt: self.mission.dt(),
            sim_time_s: last.t,
            wall_time_s: now - self.created,
            startup_s: self.stepping_at.map(|t| t - self.created),
            messages: self.stats.clone(),
            outages: self.outages.clone(),
            loop_latency_ms: Some(Latency::of(&self.latency)),
            faults: self.sup.as_ref().map(|s| s.reports(&self.history, self.report_clock())).unwrap_or_default(),
            faults_not_applied: self.sup.as_ref().map(Supervisor::not_applied).unwrap_or_default(),
            security: self.cfg.security,
            min_gap_m: self.world.contacts().map(|c| c.min_gap()),
            contacts: self.world.contacts().map(|c| c.count()),
            safety: SafetyFilter::of(&self.mission),
        };
        self.transmits.retain(|t| matches!(t.topic, Topic::Frame | Topic::Log | Topic::TargetNow));
        self.delayed_sense.clear();
        self.event(now, None, Event::WorldEnd { converged, interrupted });
        self.outputs.push_back(Output::Done(Box::new(summary)));
        self.phase = Phase::Done;
    }
}
