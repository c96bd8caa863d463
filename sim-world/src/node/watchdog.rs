//! The world's side of a tick's end: which command each robot executes over the tick, and
//! the watchdog that stops a robot nobody steers.

use mission::event::Event;
use mission::law::Vec3;

use super::WorldNode;

impl WorldNode {
    /// The commands held over the tick that ends at `now` (zero-order hold), the watchdog's
    /// stops and resumptions recorded as events.
    pub(super) fn held_commands(&mut self, now: f64) -> Vec<Vec3> {
        let n = self.mission.n();
        let mut u = vec![Vec3::zeros(); n];
        for (i, ui) in u.iter_mut().enumerate() {
            if self.cfg.lockstep {
                // In lockstep the world waits for its members' commands, so wall-clock staleness
                // means nothing. But a robot whose agent is gone (its token vanished: killed) has
                // nobody steering it: it is stopped, as the watchdog stops it free-running,
                // instead of driving on with its last command for ever, and that command is
                // forgotten, so that a restarted agent starts its robot from rest.
                let id = i as u32;
                if self.alive.contains(&id) && self.hung_since(id).is_some() {
                    // Hung by the schedule (issue 32): nobody sends it commands any more, and
                    // its last one acts until the watchdog's time has passed on the simulated
                    // clock — (k + 1 − tick)·dt at this tick's end, the age a free-running
                    // world measures — then it is stopped and that command forgotten.
                    let age = |c: &super::Cmd| (self.world.k() + 1 - c.tick) as f64 * self.mission.dt();
                    match self.cmds[i] {
                        Some(c) if age(&c) <= self.watchdog + 1e-9 => *ui = c.vel,
                        Some(c) => {
                            self.cmds[i] = None;
                            if !self.stopped[i] {
                                self.stopped[i] = true;
                                self.event(now, Some(id), Event::WatchdogStop { command_age_s: age(&c) });
                            }
                        }
                        None => {}
                    }
                } else if self.alive.contains(&id) {
                    if self.stopped[i] {
                        self.stopped[i] = false;
                        self.event(now, Some(i as u32), Event::WatchdogResume {});
                    }
                    if let Some(c) = self.cmds[i] {
                        *ui = c.vel;
                    }
                } else if let Some(c) = self.cmds[i].take() {
                    if !self.stopped[i] {
                        self.stopped[i] = true;
                        self.event(now, Some(i as u32), Event::WatchdogStop { command_age_s: now - c.at });
                    }
                }
                continue;
            }
            let fresh = self.cmds[i].filter(|c| now - c.at <= self.watchdog);
            match fresh {
                Some(c) => {
                    *ui = c.vel;
                    if self.stopped[i] {
                        self.stopped[i] = false;
                        self.event(now, Some(i as u32), Event::WatchdogResume {});
                    }
                }
                None => {
                    if let Some(c) = self.cmds[i].filter(|_| !self.stopped[i]) {
                        self.stopped[i] = true;
                        self.event(now, Some(i as u32), Event::WatchdogStop { command_age_s: now - c.at });
                    }
                }
            }
        }
        u
    }
}
