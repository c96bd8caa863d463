//! Robots that never collide (issue 31, beyond the paper, whose robots are points): the bodies'
//! geometry, and the distributed safety filter every agent puts after the law.
//!
//! **Bodies.** Each robot is a disc (2D) or an ellipsoid (3D, semi-axes r, r, z_scale·r: a
//! drone's downwash reaches further below it than beside it) of radius `radius_m` around its
//! centre: the controlled point of a holonomic robot, the axle of a unicycle. Two identical
//! axis-aligned ellipsoids overlap exactly when ‖E(c_i − c_j)‖ < 2r with E = diag(1, 1,
//! 1/z_scale), so [`Safety::gap`] — ‖E d‖ − 2r — is the body-to-body gap in metres of the
//! horizontal (the true gap for discs and spheres).
//!
//! **The filter** ([`Filter`]) is the decentralized safety barrier certificate of Wang, Ames and
//! Egerstedt (IEEE T-RO 2017), in sampled time and on distances rather than squared distances:
//! robot i changes the law's command û_i as little as possible, min ‖u − û_i‖², subject to one
//! half-plane per neighbour j. With d = E(p_i − p_j), n = d/‖d‖, a = E n and the separation S
//! the controlled points must keep, the barrier is g_ij = ‖d‖ − S. By Cauchy–Schwarz,
//! ‖E(p_i' − p_j')‖ ≥ nᵀE(p_i' − p_j') = ‖d‖ + t·aᵀ(u_i − u_j) for positions moved for t
//! seconds at constant u_i and u_j — a bound linear and monotone in t — so if
//!
//!   aᵀ(u_i − u_j) ≥ −κ·g_ij / T,
//!
//! the gap after any t ≤ T is at least (1 − κ)·g_ij > 0: the barrier is forward invariant at
//! every physics step of the zero-order hold, not only at the samples (the discrete-time
//! condition h(k+1) ≥ (1 − κ) h(k)). T is the longest a command can act: the control period in
//! lockstep; free-running, until the world's watchdog stops a robot whose next command was lost.
//! Each robot takes half: aᵀu_i ≥ −½κ g_ij/T (its neighbour's a is −a, so the halves add up). A
//! robot that is not live (killed, hung, stopped) is an obstacle at its last known position,
//! grown by how far it can travel before it is stopped, and the live robot takes the whole
//! constraint.
//!
//! **Saturation cannot break it.** While every gap is non-negative, u = 0 satisfies every
//! half-plane, and the feasible set is convex: every u·k with 0 ≤ k ≤ 1 is feasible too. A
//! holonomic speed limit scales the command by such a k, and so does a unicycle's (v, ω) limit
//! (`mission::unicycle` scales both by one factor: the look-ahead point moves at k·u). A gain
//! above 1 (`gain_spread`) would not be such a scaling: the half-planes are tightened by 1 + s.
//!
//! **Unicycles** are constrained on their look-ahead points, as the Robotarium does: the body's
//! centre is within l of the point whatever the heading, so points S + 2l apart keep the bodies
//! S apart. Their limits need no heading either: a scaling again.
//!
//! **Deadlock.** A filter like this one can stop robots facing each other short of their goals
//! (Grover, Liu, Sycara). When the filter has held a robot to little of its nominal progress for
//! a second, far from its goal, the robot follows the right-hand rule until its way is clear:
//! its nominal command is turned clockwise (about z), the same way for every robot, so a pair
//! facing each other slides past on the same side. Every robot also gives way to a near mate
//! whose law command pushes into it ([`Filter::give_way`]): turning alone only slides a robot
//! along a wall of robots that have arrived; the wall has to open.
//!
//! The QP ([`project`]) has 2 or 3 variables and one half-plane per neighbour that can bind. It is
//! solved exactly by enumerating active sets of at most d constraints (the optimum is the
//! projection of û on the face they span, with non-negative multipliers, feasible for the
//! rest): no allocation, no iteration count, a few microseconds. `tests` check it against
//! `clarabel` (an interior-point solver, one of CVXPY's) on random instances.

use crate::law::{Dim, Vec3};

/// What the filter does at a deadlock (`[safety] deadlock`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Deadlock {
    /// Detected and left by the right-hand rule (the default).
    RightHand,
    /// Not resolved: the plain certificate (for experiments and the deadlock test).
    None,
}

impl Deadlock {
    pub const ALL: [(Deadlock, &'static str); 2] = [(Deadlock::RightHand, "right-hand"), (Deadlock::None, "none")];

    pub fn name(self) -> &'static str {
        Deadlock::ALL.iter().find(|(d, _)| *d == self).map(|(_, n)| *n).unwrap_or("right-hand")
    }

    pub fn from_name(name: &str) -> Option<Deadlock> {
        Deadlock::ALL.iter().find(|(_, n)| *n == name).map(|(d, _)| *d)
    }
}

/// The validated `[safety]` table: the robots' bodies and the filter's tuning.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Safety {
    /// Whether the agents filter their commands (`enabled = false`: bodies measured, not
    /// protected — the experiment's "off" column, or a person who wants none).
    pub enabled: bool,
    /// Each body's radius (m).
    pub radius_m: f64,
    /// Clearance the filter keeps beyond contact (m): sensing noise, the unicycle's Euler step.
    pub margin_m: f64,
    /// κ in (0, 1]: the share of the remaining gap a pair may close while one command acts.
    pub gain: f64,
    /// Peers farther than this (m, body to body) are ignored; `None`: every peer counts.
    pub range_m: Option<f64>,
    /// 3D: the body's semi-axis in z is `z_scale · radius_m` (1: a sphere).
    pub z_scale: f64,
    pub deadlock: Deadlock,
}

impl Safety {
    /// 2 cm: a few sigmas of a lab's motion-capture or odometry noise, and the unicycle's Euler
    /// step at 200 Hz (a few mm), without making packed teams much harder.
    pub const DEFAULT_MARGIN_M: f64 = 0.02;
    /// κ = 1: a pair may close all of its remaining gap while one command acts. The barrier is
    /// still kept at every physics step of the hold (the bound of the module's doc is linear
    /// and monotone in t), and the margin covers what is not exact (noise, a unicycle's Euler
    /// step). κ = ½, which slows a pair geometrically into the boundary, was measured on the
    /// packed starts (EXPERIMENTS.md §9) to cost TurtleBot teams 1.6× their unfiltered time,
    /// against 1.3× at κ = 1.
    pub const DEFAULT_GAIN: f64 = 1.0;

    /// Bodies of `radius_m` with every other setting at its default (what a `[safety]` table
    /// with only `radius_m` gives): the filter on, the default margin and gain, every peer in
    /// range, round bodies, the right-hand rule.
    pub fn with_radius(radius_m: f64) -> Safety {
        Safety {
            enabled: true,
            radius_m,
            margin_m: Safety::DEFAULT_MARGIN_M,
            gain: Safety::DEFAULT_GAIN,
            range_m: None,
            z_scale: 1.0,
            deadlock: Deadlock::RightHand,
        }
    }

    /// E(d): the difference of two centres in the metric in which bodies are round.
    pub fn scaled(&self, d: Vec3) -> Vec3 {
        Vec3::new(d.x, d.y, d.z / self.z_scale)
    }

    /// The body-to-body gap (m; negative: overlap by that depth) of bodies centred at `a`, `b`.
    pub fn gap(&self, a: Vec3, b: Vec3) -> f64 {
        self.scaled(a - b).norm() - 2.0 * self.radius_m
    }

    /// The distance the filter keeps between two robots' controlled points (in the scaled
    /// metric): two radii and the margin, plus twice the look-ahead of unicycles.
    pub fn separation(&self, lookahead_m: Option<f64>) -> f64 {
        2.0 * self.radius_m + self.margin_m + 2.0 * lookahead_m.unwrap_or(0.0)
    }
}

/// The bodies' centres of robots whose controlled points are `q` into `out` (a unicycle's body is
/// around its axle, `l` behind the look-ahead point along its heading): the one rule, for the
/// world's contact measurement and the validation of a start alike.
pub fn centres(unicycle: Option<&crate::unicycle::Unicycle>, q: &[Vec3], headings: &[f64], out: &mut Vec<Vec3>) {
    out.clear();
    match unicycle {
        Some(u) => out.extend(q.iter().zip(headings).map(|(p, &th)| u.axle(*p, th))),
        None => out.extend_from_slice(q),
    }
}

/// One half-plane aᵀu ≤ b.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalfPlane {
    pub a: Vec3,
    pub b: f64,
}

/// Feasibility slack of the exact solver: 1e-12 m/s, far below any physical effect.
const TOL: f64 = 1e-12;

/// The point of {u : aᵀu ≤ b for every half-plane} nearest `nominal` (the QP of the filter),
/// for d = 2 (the half-planes' and nominal's z is 0) or 3 variables. `None` if the half-planes
/// have no common point (only possible when some b < 0, a pair already inside its separation).
pub fn project(dim: Dim, nominal: Vec3, cs: &[HalfPlane]) -> Option<Vec3> {
    let ok = |u: &Vec3, skip: &[usize]| {
        cs.iter().enumerate().all(|(j, c)| skip.contains(&j) || c.a.dot(u) <= c.b + TOL * (1.0 + c.b.abs()))
    };
    if ok(&nominal, &[]) {
        return Some(nominal);
    }
    let m = cs.len();
    // One active: u = û − λa, λ = (aᵀû − b)/‖a‖² > 0.
    for (i, c) in cs.iter().enumerate() {
        let aa = c.a.norm_squared();
        if aa <= 0.0 {
            continue;
        }
        let lam = (c.a.dot(&nominal) - c.b) / aa;
        if lam < 0.0 {
            continue;
        }
        let u = nominal - c.a * lam;
        if ok(&u, &[i]) {
            return Some(u);
        }
    }
    // Two active: u = û − λ₁a₁ − λ₂a₂ with the 2×2 Gram system.
    for i in 0..m {
        for j in i + 1..m {
            let (ci, cj) = (&cs[i], &cs[j]);
            let (g11, g12, g22) = (ci.a.norm_squared(), ci.a.dot(&cj.a), cj.a.norm_squared());
            let det = g11 * g22 - g12 * g12;
            if det <= 1e-14 * g11 * g22 {
                continue;
            }
            let (r1, r2) = (ci.a.dot(&nominal) - ci.b, cj.a.dot(&nominal) - cj.b);
            let l1 = (g22 * r1 - g12 * r2) / det;
            let l2 = (g11 * r2 - g12 * r1) / det;
            if l1 < 0.0 || l2 < 0.0 {
                continue;
            }
            let u = nominal - ci.a * l1 - cj.a * l2;
            if ok(&u, &[i, j]) {
                return Some(u);
            }
        }
    }
    if dim == Dim::D2 {
        return None;
    }
    // Three active (3D): a vertex, with the 3×3 Gram system.
    for i in 0..m {
        for j in i + 1..m {
            for k in j + 1..m {
                let a = [cs[i].a, cs[j].a, cs[k].a];
                let g = nalgebra::Matrix3::from_fn(|r, c| a[r].dot(&a[c]));
                let scale = g[(0, 0)] * g[(1, 1)] * g[(2, 2)];
                if g.determinant().abs() <= 1e-12 * scale {
                    continue;
                }
                let r =
                    Vec3::new(a[0].dot(&nominal) - cs[i].b, a[1].dot(&nominal) - cs[j].b, a[2].dot(&nominal) - cs[k].b);
                let Some(l) = g.lu().solve(&r) else { continue };
                if l.iter().any(|&x| x < 0.0) {
                    continue;
                }
                let u = nominal - a[0] * l[0] - a[1] * l[1] - a[2] * l[2];
                if ok(&u, &[i, j, k]) {
                    return Some(u);
                }
            }
        }
    }
    None
}

/// A robot the filter keeps clear of, as this agent knows it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbour {
    /// Its controlled point (as broadcast, or predicted to when our command acts).
    pub pos: Vec3,
    /// Extra separation for what we do not know (m): how far it, and we, may have moved
    /// since the positions we have.
    pub grow: f64,
    /// Whether it runs this filter too (a live team member): it takes half of the pair's
    /// constraint. An obstacle (dead, hung, stopped, unknown) leaves the whole of it to us.
    pub cooperative: bool,
    /// How fast it can move (m/s; 0 if we do not know): with `grow` > 0 its view of the pair's
    /// direction differs from ours by up to asin(grow/‖d‖), and so its half of the constraint
    /// by up to that share of its speed, for as long as a command acts.
    pub speed: f64,
    /// Its law command as we compute it from our snapshot (zero if unknown, or if it is not a
    /// team member): where it wants to go, for giving way.
    pub wants: Vec3,
}

/// What one filtering did, for the agent's counters.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Filtered {
    /// The command to send.
    pub u: Vec3,
    /// The filter changed the command.
    pub active: bool,
    /// The right-hand rule is steering.
    pub resolving: bool,
    /// A neighbour is inside its (grown) separation: that pair only stops approaching.
    pub inside: bool,
    /// The smallest barrier value g_ij (m) over the neighbours (∞ with none).
    pub min_barrier: f64,
}

/// The filter's fixed parameters for one mission and runner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterConfig {
    pub dim: Dim,
    pub safety: Safety,
    /// S: the separation of controlled points ([`Safety::separation`]).
    pub separation: f64,
    /// 1 + the actuation gain spread: half-planes are tightened by it.
    pub gain_bound: f64,
    /// The control period (s).
    pub dt: f64,
}

/// The deadlock detector's timing. Held back for `DETECT_S`, far from the goal (nominal speed
/// above `FAR_MPS`), the robot follows the right-hand rule, its nominal turned clockwise by
/// `TURN_RAD`, until its way is clear (its plain command, sidestep included, meets every
/// half-plane), for at most `RESOLVE_MAX_S`. Measured on the packed starts (EXPERIMENTS.md §9),
/// a fixed quarter turn for 1.5 s after half a second carried robots far off their course and
/// set packed teams swirling (TurtleBots at N = 20 arrived in 7 % of the starts); a turn of
/// 0.8 rad that ends as soon as the way is clear, after a second of being held, lets them pass.
/// Larger turns, or turns grown until a way opens, swirled more.
const DETECT_S: f64 = 1.0;
const RESOLVE_MAX_S: f64 = 4.0;
const FAR_MPS: f64 = 0.2;
const TURN_RAD: f64 = 0.8;
/// "Little progress": the filtered command moves the robot along its nominal less than this
/// share of the nominal's own progress.
const STUCK_SHARE: f64 = 0.2;

/// One agent's safety filter, with its deadlock state (deterministic: a function of the
/// commands it was given, so lockstep runs stay bit for bit reproducible).
#[derive(Clone, Debug)]
pub struct Filter {
    cfg: FilterConfig,
    cs: Vec<HalfPlane>,
    stuck: u32,
    resolving: u32,
    detect: u32,
    resolve_max: u32,
}

impl Filter {
    pub fn new(cfg: FilterConfig) -> Filter {
        let ticks = |s: f64| ((s / cfg.dt).ceil() as u32).max(1);
        Filter {
            cfg,
            cs: Vec::new(),
            stuck: 0,
            resolving: 0,
            detect: ticks(DETECT_S),
            resolve_max: ticks(RESOLVE_MAX_S),
        }
    }

    pub fn config(&self) -> &FilterConfig {
        &self.cfg
    }

    /// Whether this filter gives way to team mates (with the right-hand rule: `deadlock`'s
    /// default), so that it wants their law commands (`Neighbour::wants`).
    pub fn gives_way(&self) -> bool {
        self.cfg.safety.deadlock == Deadlock::RightHand
    }

    /// How far (between controlled points, in the scaled metric) a mate may be for us to give
    /// way to it, grown views aside: the agent computes the law's commands of those only.
    pub fn give_way_reach(&self) -> f64 {
        (2.0 + GIVE_WAY_BAND) * self.cfg.separation
    }

    /// The half-plane that keeps `me` clear of `n` (a of the module's doc, pointing from n to
    /// us), and the barrier g = ‖d‖ − S − grow, for commands acting up to `hold_s`.
    fn half_plane(&self, me: Vec3, n: &Neighbour, hold_s: f64) -> Option<(HalfPlane, f64)> {
        let s = &self.cfg.safety;
        let d = s.scaled(me - n.pos);
        let dist = d.norm();
        // The halves add up only where both robots see the pair along one line: with views aged
        // by `grow` they may not, and the peer's half may fall short by the angle between.
        let skew =
            if n.cooperative && n.grow > 0.0 && dist > 0.0 { n.speed * hold_s * (n.grow / dist).min(1.0) } else { 0.0 };
        let g = dist - self.cfg.separation - n.grow - skew;
        if let Some(r) = s.range_m {
            if dist - 2.0 * s.radius_m > r {
                return None;
            }
        }
        if dist <= 0.0 {
            // Coincident points: no direction to keep. Nothing can be done about this pair
            // this tick; the other neighbours still count.
            return None;
        }
        let a = s.scaled(d / dist);
        let share = if n.cooperative { 0.5 } else { 1.0 };
        // −aᵀu ≤ share·κ·g / T, tightened by the gain bound.
        Some((HalfPlane { a: -a, b: share * s.gain * g / (hold_s * self.cfg.gain_bound) }, g))
    }

    /// The command to send instead of the law's `nominal`, for a robot at `me` among
    /// `neighbours`, when one command may act for up to `hold_s` seconds (T of the module's doc:
    /// the control period in lockstep; free-running, until the watchdog stops the robot).
    ///
    /// A pair already inside its separation (g < 0: sensing noise, or a view that aged, its
    /// separation grown) is not pushed apart, only kept from approaching (b = 0). Demanding a
    /// retreat faster than a speed limit allows would make the half-planes infeasible or the
    /// world's saturation break them, and a retreat from one neighbour is a push into another;
    /// with every b ≥ 0, u = 0 is always feasible and every scaling of the command keeps it so.
    pub fn command(
        &mut self,
        me: Vec3,
        nominal: Vec3,
        hold_s: f64,
        neighbours: impl IntoIterator<Item = Neighbour>,
    ) -> Filtered {
        let mut cs = std::mem::take(&mut self.cs);
        cs.clear();
        let mut min_barrier = f64::INFINITY;
        let mut side = Vec3::zeros();
        let give_way = self.gives_way();
        for n in neighbours {
            if give_way {
                side += self.give_way(me, &n);
            }
            let Some((mut c, g)) = self.half_plane(me, &n, hold_s) else { continue };
            min_barrier = min_barrier.min(g);
            c.b = c.b.max(0.0);
            cs.push(c);
        }
        // With every b ≥ 0 the optimum is within ‖û‖ of û (u = 0 is feasible), so a
        // half-plane with b ≥ 2‖û‖‖a‖ cannot bind: left out, the QP stays a few constraints.
        // (Turned right or not, the wanted command is no longer than ‖nominal‖ + ‖side‖.)
        let reach = 2.0 * (nominal.norm() + side.norm());
        cs.retain(|c| c.b < reach * c.a.norm());
        let plain = nominal + side;
        if self.resolving > 0 {
            // The right-hand rule ends as soon as the plain command is free to go.
            let clear = cs.iter().all(|c| c.a.dot(&plain) <= c.b);
            self.resolving = if clear { 0 } else { self.resolving - 1 };
        }
        let wanted = if self.resolving > 0 { turn_right(nominal) + side } else { plain };
        // Always feasible (u = 0); `None` only from rounding at a degenerate vertex.
        let u = project(self.cfg.dim, wanted, &cs).unwrap_or_else(Vec3::zeros);
        self.cs = cs;
        let active = u != nominal;
        let resolving = self.resolving > 0;
        if self.cfg.safety.deadlock == Deadlock::RightHand && !resolving {
            let far = nominal.norm() > FAR_MPS;
            let stuck = active && far && u.dot(&nominal) < STUCK_SHARE * nominal.norm_squared();
            self.stuck = if stuck { self.stuck + 1 } else { 0 };
            if self.stuck >= self.detect {
                self.stuck = 0;
                self.resolving = self.resolve_max;
            }
        }
        Filtered { u, active, resolving, inside: min_barrier < 0.0, min_barrier }
    }
}

impl Filter {
    /// Giving way: a sidestep out of the path of a near team mate whose law command pushes into
    /// us. In a packed team the robots that have arrived form a wall (a ring whose neighbours
    /// are barely a separation apart) that a robot still on its way cannot pass, and turning
    /// that robot (the right-hand rule) only slides it along the wall; the wall has to open.
    /// We step sideways off its line of travel, on the side we are already on (to its right
    /// when dead ahead, as the right-hand rule turns), as fast as it pushes into us, in full
    /// at the separation and fading out a separation further. (A sidestep is sudden: a robot
    /// killed or hung in one drives on blind at a command its mates have not seen, and only a
    /// speed bound, `Mission::max_speed`, bounds where it may be.) The law pulls us back once it
    /// has passed. Every robot computes its mates' commands from the same snapshot, so in
    /// lockstep a pair agrees on who pushes whom; the sidestep goes through the filter like
    /// any command, so it can never bring us into contact.
    fn give_way(&self, me: Vec3, n: &Neighbour) -> Vec3 {
        let w = n.wants;
        let speed = w.norm();
        if !n.cooperative || speed <= FAR_MPS {
            return Vec3::zeros();
        }
        let d = me - n.pos;
        let dist = self.cfg.safety.scaled(d).norm();
        if dist <= 0.0 {
            return Vec3::zeros();
        }
        let push = w.dot(&d) / d.norm();
        let sep = self.cfg.separation;
        let near = (1.0 - (dist - sep - n.grow) / (GIVE_WAY_BAND * sep)).clamp(0.0, 1.0);
        if push <= 0.0 || near <= 0.0 {
            return Vec3::zeros();
        }
        let along = w / speed;
        let side = d - along * d.dot(&along);
        let side = if side.norm() > 1e-6 * dist { side.normalize() } else { turn_right(along) };
        side * (push * near)
    }
}

/// Giving way starts this many separations beyond the separation.
const GIVE_WAY_BAND: f64 = 1.0;

/// The right-hand rule: `u` turned clockwise about z.
fn turn_right(u: Vec3) -> Vec3 {
    let (s, c) = (-TURN_RAD).sin_cos();
    Vec3::new(c * u.x - s * u.y, s * u.x + c * u.y, u.z)
}

#[cfg(test)]
mod tests;
