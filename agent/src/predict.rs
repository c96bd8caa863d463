//! Delay-robust prediction (issue 23, beyond the paper): the positions the control law is
//! given, predicted to the moment the command computed from them will act.
//!
//! The paper's law (its Sec. IV, u_i of Eqs. (13)–(18)) is a gradient flow. Sampled through a
//! loop delay τ its fastest mode ẋ = −a·x(t − τ) is stable only while a·τ < π/2, so on the
//! hexagon (α_H + α_G = 11/s) a loop of more than ~143 ms — sensing, command and sampling —
//! makes it diverge. The law itself stays a pure function of a snapshot
//! ([`mission::law::Formation::snapshot`]); this module only builds the positions it is given:
//!
//! - **clock**: everything is counted in the world's ticks, t = k·dt. A sensing carries its
//!   tick, a peer's pose the tick it was sensed at, and the world's sensing of tick k also says
//!   which of our commands it held then (`held`, the tick it was computed from). So the loop
//!   delay L = k − held is measured in the world's own time and no clock sync is assumed
//!   between the hosts (on real robots the same holds for the ROS stamps of one clock: the
//!   robots' pose stamps must be of one time base, e.g. chrony-synced, to within a tick).
//! - **acting tick**: the command computed from our sensing of tick k reaches the world
//!   L − 1 ticks later (L = 1 without delay: it acts over [k, k + 1)), at tick A = k + L − 1.
//!   L is the median of the last [`LOOP_WINDOW`] measurements, which rides out jitter.
//! - **peers** ([`Predict::Peers`]): peer j's pose of tick k_j with its current command v_j
//!   is extrapolated to A: p̂_j = p_j + (A − k_j)·dt·v_j.
//! - **full** ([`Predict::Full`]): our own position as well, Smith-predictor style: the world
//!   will still apply the L − 1 commands we sent from ticks k − L + 1 … k − 1 before ours
//!   acts, so p̂_i = p_i(k) + dt·Σ u_i(m) over them (a command lost on the way is replaced by
//!   the one before it, as the world's zero-order hold does).
//! - **horizon**: a prediction further ahead than `horizon_s` is not made; that position is
//!   used as sensed ("none"). A peer silent for longer than the staleness timeout is dropped
//!   from the team, as without prediction.
//!
//! With [`Predict::None`] nothing here runs: the paper's numbers, and lockstep's equality to
//! `mission simulate`, are unchanged bit for bit. In lockstep L = 1 and every pose is of the
//! same tick, so every prediction is the identity too.

use std::collections::VecDeque;

use mission::law::{Controller, Formation, Target, Vec3};
pub use mission::{Predict, Prediction};

/// How many loop-delay measurements the median is taken over.
pub const LOOP_WINDOW: usize = 15;

/// Our side of the loop: the commands we sent and the loop delays the world's stamps showed.
#[derive(Clone, Debug)]
pub struct Predictor {
    cfg: Prediction,
    dt: f64,
    /// The horizon in ticks.
    horizon: u64,
    /// (tick, command) of the commands we sent, oldest first, at most `horizon + 1` of them.
    sent: VecDeque<(u64, Vec3)>,
    /// The last loop delays, ticks.
    loops: VecDeque<u64>,
    /// Scratch for the median.
    sorted: Vec<u64>,
    /// Scratch: our held commands over the prediction, the law's commands of a rollout tick.
    path: Vec<Vec3>,
    cmds: Vec<Vec3>,
    /// Measure the loop delay even when nothing is predicted: the safety filter grows its
    /// separation by it (issue 31).
    measure: bool,
}

impl Predictor {
    /// A predictor for a team stepping every `dt` seconds.
    pub fn new(cfg: Prediction, dt: f64) -> Predictor {
        let horizon = if dt > 0.0 { (cfg.horizon_s / dt).floor().clamp(0.0, 1e6) as u64 } else { 0 };
        Predictor {
            cfg,
            dt,
            horizon,
            sent: VecDeque::new(),
            loops: VecDeque::with_capacity(LOOP_WINDOW),
            sorted: Vec::with_capacity(LOOP_WINDOW),
            path: Vec::new(),
            cmds: Vec::new(),
            measure: cfg.mode != Predict::None,
        }
    }

    /// Measures the loop delay whatever the prediction (for the safety filter).
    pub fn measuring(mut self) -> Predictor {
        self.measure = true;
        self
    }

    pub fn mode(&self) -> Predict {
        self.cfg.mode
    }

    /// A new epoch of the world: its ticks restart, nothing measured in the old one holds.
    pub fn reset(&mut self) {
        self.sent.clear();
        self.loops.clear();
    }

    /// The world's sensing of tick `tick` said it held our command of tick `held` (`None`:
    /// none of ours yet).
    pub fn sensed(&mut self, tick: u64, held: Option<u64>) {
        // Off the control tick's path when nothing is predicted or filtered.
        if !self.measure {
            return;
        }
        let Some(h) = held.filter(|&h| h < tick) else { return };
        if self.loops.len() == LOOP_WINDOW {
            self.loops.pop_front();
        }
        self.loops.push_back(tick - h);
    }

    /// We sent `vel`, computed from our sensing of tick `tick`.
    pub fn sent(&mut self, tick: u64, vel: Vec3) {
        if self.cfg.mode != Predict::Full {
            return;
        }
        while self.sent.back().is_some_and(|&(k, _)| k >= tick) {
            self.sent.pop_back();
        }
        self.sent.push_back((tick, vel));
        while self.sent.len() as u64 > self.horizon + 1 {
            self.sent.pop_front();
        }
    }

    /// The loop delay L in ticks: the median of the last measurements, 1 before any (no
    /// delay: the command of tick k acts over [k, k + 1)).
    pub fn loop_ticks(&mut self) -> u64 {
        if self.loops.is_empty() {
            return 1;
        }
        self.sorted.clear();
        self.sorted.extend(self.loops.iter().copied());
        self.sorted.sort_unstable();
        self.sorted[self.sorted.len() / 2].max(1)
    }

    /// Whether the loop delay has been measured since the epoch began.
    pub fn has_measured(&self) -> bool {
        !self.loops.is_empty()
    }

    /// The longest loop delay of the last measurements (ticks; 1 before any): the bound the
    /// safety filter grows its separation by, where the prediction takes the median.
    pub fn longest_loop_ticks(&self) -> u64 {
        self.loops.iter().copied().max().unwrap_or(1).max(1)
    }

    /// The tick at which the command computed from our sensing of tick `tick` will act.
    pub fn acting_tick(&mut self, tick: u64) -> u64 {
        tick + self.loop_ticks() - 1
    }

    /// Our own position at the acting tick `acting`, from the sensed `pos` of tick `tick`
    /// ([`Predict::Full`] only; else, or past the horizon, `pos` itself).
    pub fn own(&mut self, tick: u64, pos: Vec3, acting: u64) -> Vec3 {
        if !self.own_path(tick, acting) {
            return pos;
        }
        pos + self.dt * self.path.iter().sum::<Vec3>()
    }

    /// Fills `path` with the command the world will apply to us over [m, m + 1), for m = tick
    /// … acting − 1; false (and empty) when no prediction is made. The world holds each
    /// command until a newer one arrives: over [m, m + 1) it applies our command of tick
    /// m − (acting − tick), or, where that one was lost or not sent, the latest before it.
    fn own_path(&mut self, tick: u64, acting: u64) -> bool {
        self.path.clear();
        if self.cfg.mode != Predict::Full || acting <= tick || acting - tick > self.horizon {
            return false;
        }
        let lag = acting - tick;
        let mut it = self.sent.iter().peekable();
        let mut held = Vec3::zeros();
        for m in tick..acting {
            let from = m.saturating_sub(lag);
            while let Some(&&(k, v)) = it.peek() {
                if k > from {
                    break;
                }
                held = v;
                it.next();
            }
            self.path.push(held);
        }
        true
    }

    /// [`Predict::Full`]: the sub-team's positions at the acting tick, rolled forward with
    /// the law itself as the model of what every peer will do. `q` holds, per member, its
    /// latest position, and `known` the tick that position is for and the command acting from
    /// it (a peer's own prediction for when its command acts, from its pose); `me` is our
    /// index, whose position is that of our sensing of `tick`. From the oldest of those ticks
    /// to `acting`, every tick: we move by the command the world holds for us (the commands on
    /// their way, as [`Predictor::own`]), a peer by its known command at its tick and by the
    /// law on the rolled-out positions after it (its own Smith prediction makes its later
    /// commands those of the law); a member whose tick has not come yet waits there. A member
    /// past the horizon is used as it is; one ahead of `acting` is brought back along its
    /// command.
    #[allow(clippy::too_many_arguments)]
    pub fn rollout(
        &mut self,
        f: &Formation,
        ctl: &Controller,
        goal: &Target,
        tick: u64,
        acting: u64,
        me: usize,
        known: &mut [(u64, Vec3)],
        q: &mut [Vec3],
    ) {
        if !self.own_path(tick, acting) {
            return;
        }
        known[me].0 = tick;
        for (j, (at, vel)) in known.iter_mut().enumerate() {
            if j == me {
                continue;
            }
            if at.abs_diff(acting) > self.horizon {
                *at = acting;
            } else if *at > acting {
                q[j] -= (*at - acting) as f64 * self.dt * *vel;
                *at = acting;
            }
        }
        let start = known.iter().map(|k| k.0).min().unwrap_or(acting);
        for m in start..acting {
            ctl.commands(f, goal, q, &mut self.cmds);
            for (j, &(at, vel)) in known.iter().enumerate() {
                let u = if j == me {
                    if m < tick {
                        continue;
                    }
                    self.path[(m - tick) as usize]
                } else if m == at {
                    vel
                } else if m > at {
                    self.cmds[j]
                } else {
                    continue;
                };
                q[j] += self.dt * u;
            }
        }
    }

    /// Peer `pos` of tick `tick` (its sensing's tick, plus how far ahead it predicted itself)
    /// moving at `vel`, at the acting tick `acting` ([`Predict::Peers`] and [`Predict::Full`];
    /// else, or past the horizon either way, `pos` itself).
    pub fn peer(&self, tick: u64, pos: Vec3, vel: Vec3, acting: u64) -> Vec3 {
        if self.cfg.mode == Predict::None || tick.abs_diff(acting) > self.horizon {
            return pos;
        }
        pos + (acting as f64 - tick as f64) * self.dt * vel
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn predictor(mode: Predict) -> Predictor {
        Predictor::new(Prediction { mode, horizon_s: 0.5 }, 0.01)
    }

    #[test]
    fn a_peer_at_constant_velocity_is_predicted_exactly_and_not_past_the_horizon() {
        let mut p = predictor(Predict::Peers);
        // The world held our tick-90 command at tick 100: a loop of 10 ticks.
        for k in 100..110 {
            p.sensed(k, Some(k - 10));
        }
        let acting = p.acting_tick(200);
        assert_eq!(acting, 209);
        // A peer moving at v from x0 since tick 0: x(k) = x0 + k·dt·v, exactly.
        let (x0, v) = (Vec3::new(1.0, -2.0, 0.0), Vec3::new(0.3, 0.1, 0.0));
        let at = |k: u64| x0 + k as f64 * 0.01 * v;
        let predicted = p.peer(190, at(190), v, acting);
        assert!((predicted - at(209)).norm() < 1e-12, "{predicted} vs {}", at(209));
        // 60 ticks (0.6 s) behind the acting tick: past the 0.5 s horizon, used as sensed.
        assert_eq!(p.peer(149, at(149), v, acting), at(149));
        // Without prediction, a pose is a pose.
        assert_eq!(predictor(Predict::None).peer(190, at(190), v, acting), at(190));
    }

    #[test]
    fn the_loop_delay_is_the_median_and_one_without_measurements() {
        let mut p = predictor(Predict::Full);
        assert_eq!(p.loop_ticks(), 1);
        for (k, l) in [(50, 3), (51, 40), (52, 4), (53, 5), (54, 4)] {
            p.sensed(k, Some(k - l));
        }
        assert_eq!(p.loop_ticks(), 4, "one late stamp does not move it");
        p.sensed(20, None);
        p.sensed(21, Some(25));
        assert_eq!(p.loop_ticks(), 4, "no stamp, or one from the future, is no measurement");
        p.reset();
        assert_eq!(p.loop_ticks(), 1);
    }

    /// The Smith predictor against the world's zero-order hold on a loop of L ticks: the
    /// position at the acting tick is what integrating the held commands gives.
    #[test]
    fn our_own_position_is_the_sensed_one_moved_by_the_commands_still_on_their_way() {
        let l = 5u64;
        let dt = 0.01;
        let u = |k: u64| Vec3::new((k as f64 * 0.1).sin(), (k as f64 * 0.07).cos(), 0.0);
        // The world: x(k + 1) = x(k) + dt·u(k − (L − 1)), our commands arriving L − 1 late;
        // command 23 is lost, so u(22) is held for two ticks.
        let sent = |k: u64| k != 23;
        let mut x = vec![Vec3::zeros()];
        let mut held = Vec3::zeros();
        for k in 0..60u64 {
            if k >= l - 1 && sent(k - (l - 1)) {
                held = u(k - (l - 1));
            }
            let next = x[k as usize] + dt * held;
            x.push(next);
        }
        // Sensed at tick 26 (its command and those after it not yet sent), acting at 30.
        let tick = 26;
        let mut q = predictor(Predict::Full);
        for k in 0..tick {
            if sent(k) {
                q.sent(k, u(k));
            }
            q.sensed(k, k.checked_sub(l));
        }
        let acting = q.acting_tick(tick);
        assert_eq!(acting, tick + l - 1);
        let predicted = q.own(tick, x[tick as usize], acting);
        assert!((predicted - x[acting as usize]).norm() < 1e-12, "{predicted} vs {}", x[acting as usize]);
        assert!((q.own(tick, x[tick as usize], acting) - predicted).norm() < 1e-15, "own is a function");
        // Peers-only prediction leaves our own position as sensed.
        let mut r = predictor(Predict::Peers);
        r.sent(25, u(25));
        assert_eq!(r.own(tick, x[tick as usize], acting), x[tick as usize]);
    }

    /// The rollout against the team it models: peers that follow the law on the true
    /// positions every tick, and us moving by the commands we already sent. Given every peer
    /// as of tick `tick` (with its command of that tick) and our sensing of `tick`, the rollout
    /// lands on the team's true positions at the acting tick.
    #[test]
    fn the_rollout_lands_on_a_team_that_follows_the_law() {
        use mission::law::{Dim, Gains, Law};
        let shape: Vec<Vec3> = (0..6)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 6.0;
                Vec3::new(a.cos(), a.sin(), 0.0)
            })
            .collect();
        let f = Formation::new(Dim::D2, &shape).unwrap();
        let gains = Gains { alpha_h: 1.0, alpha_g: 10.0, alpha_0: 1.0, alpha_theta: 1.0, alpha_s: 1.0, alpha_hd: 1.0 };
        let ctl = Controller { law: Law::Decoupled, gains };
        let goal = Target::new(Vec3::new(4.0, 2.0, 0.0), 0.5, Vec3::z(), 1.5);
        let (dt, l, me) = (0.01, 6u64, 2usize);
        let ours = |k: u64| Vec3::new(0.2 * (k as f64 * 0.3).cos(), -0.1, 0.0);
        // The true team: x(m + 1) = x(m) + dt·u(m), peers by the law, we by our command of
        // tick m − (L − 1) (none before).
        let mut x: Vec<Vec<Vec3>> =
            vec![[[-2.0, -1.0], [3.0, 2.5], [-0.5, 3.0], [2.5, -1.5], [-3.0, 1.5], [1.0, -3.0]]
                .iter()
                .map(|p| Vec3::new(p[0], p[1], 0.0))
                .collect()];
        let mut law = Vec::new();
        let mut laws = Vec::new();
        for m in 0..40u64 {
            ctl.commands(&f, &goal, &x[m as usize], &mut law);
            laws.push(law.clone());
            let mut next = x[m as usize].clone();
            for (j, p) in next.iter_mut().enumerate() {
                *p += dt * if j == me { m.checked_sub(l - 1).map_or(Vec3::zeros(), ours) } else { law[j] };
            }
            x.push(next);
        }
        let tick = 20u64;
        let mut p = Predictor::new(Prediction { mode: Predict::Full, horizon_s: 1.0 }, dt);
        for k in 0..tick {
            p.sent(k, ours(k));
            p.sensed(k, k.checked_sub(l));
        }
        let acting = p.acting_tick(tick);
        assert_eq!(acting, tick + l - 1);
        let mut q = x[tick as usize].clone();
        let mut known: Vec<(u64, Vec3)> = (0..6).map(|j| (tick, laws[tick as usize][j])).collect();
        p.rollout(&f, &ctl, &goal, tick, acting, me, &mut known, &mut q);
        for (j, (got, want)) in q.iter().zip(&x[acting as usize]).enumerate() {
            assert!((got - want).norm() < 1e-12, "robot {j}: {got} vs {want}");
        }
        // Without prediction, or past the horizon, nothing moves.
        let mut none = Predictor::new(Prediction { mode: Predict::None, horizon_s: 1.0 }, dt);
        let mut q0 = x[tick as usize].clone();
        none.rollout(&f, &ctl, &goal, tick, acting, me, &mut known, &mut q0);
        assert_eq!(q0, x[tick as usize]);
        let mut short = Predictor::new(Prediction { mode: Predict::Full, horizon_s: 0.02 }, dt);
        short.rollout(&f, &ctl, &goal, tick, acting, me, &mut known, &mut q0);
        assert_eq!(q0, x[tick as usize]);
    }

    /// A peer silent for longer than the staleness timeout leaves the team with prediction on,
    /// as without it: nothing is extrapolated from a pose that old.
    #[test]
    fn a_stale_peer_is_dropped_not_extrapolated() {
        use crate::core::{AgentConfig, AgentCore, CoreInput, CoreOutput};
        use mission::law::{Dim, Law};
        use mission::{MissionBuilder, TargetKeys};
        let ring: Vec<Vec3> = (0..4).map(|i| Vec3::new((i as f64).cos(), (i as f64).sin(), 0.0)).collect();
        let m = MissionBuilder::new("stale", Dim::D2, Law::Decoupled)
            .shape(&ring)
            .target(TargetKeys::new(Vec3::new(1.0, 1.0, 0.0), 0.0, 1.0))
            .prediction(Prediction { mode: Predict::Full, ..Default::default() })
            .build()
            .unwrap();
        let cfg = AgentConfig::for_mission(&m);
        let mut core = AgentCore::new(m.clone(), 0, cfg);
        let mut out = Vec::new();
        let goal = Target::new(Vec3::new(1.0, 1.0, 0.0), 0.0, Vec3::z(), 1.0);
        let sensed = |tick: u64| CoreInput::Sensed {
            epoch: 1,
            tick,
            pos: Vec3::new(1.0, 0.0, 0.0),
            goal,
            lockstep: false,
            members: Default::default(),
            held: tick.checked_sub(5),
            silent: Vec::new(),
        };
        let pose = |id: u32, tick: u64| CoreInput::Pose {
            id,
            epoch: 1,
            tick,
            pos: ring[id as usize] * 1.2,
            vel: Vec3::new(0.5, 0.0, 0.0),
            ahead: 4,
        };
        for j in 1..4 {
            core.handle(1.0, CoreInput::PeerUp(j), &mut out);
            core.handle(1.0, pose(j, 10), &mut out);
        }
        core.handle(1.0, sensed(12), &mut out);
        assert_eq!(core.members(), [0, 1, 2, 3]);
        // Peer 3 falls silent; the others go on.
        let later = 1.0 + cfg.stale_after + 0.01;
        // Our sensing first (a pose of a tick far ahead of ours would be refused as forged).
        core.handle(later, sensed(38), &mut out);
        for j in 1..3 {
            core.handle(later, pose(j, 40), &mut out);
        }
        out.clear();
        core.handle(later, sensed(42), &mut out);
        assert_eq!(core.members(), [0, 1, 2], "the silent peer is still a member");
        let cmd = out.iter().find_map(|o| match o {
            CoreOutput::Command { tick: 42, vel, .. } => Some(*vel),
            _ => None,
        });
        assert!(cmd.is_some_and(|v| v.iter().all(|x| x.is_finite()) && v.norm() > 0.0), "{out:?}");
    }
}
