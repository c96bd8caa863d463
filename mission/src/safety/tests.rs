use super::*;
use crate::rng::Rng;

fn v(x: f64, y: f64, z: f64) -> Vec3 {
    Vec3::new(x, y, z)
}

/// The same QP by `clarabel`, an interior-point solver we did not write: min ‖u − û‖² s.t.
/// aᵀu ≤ b. `None` when it finds the half-planes infeasible.
fn clarabel(dim: Dim, nominal: Vec3, cs: &[HalfPlane]) -> Option<Vec3> {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
    let n = dim.n();
    let p = CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), vec![2.0; n]);
    let q: Vec<f64> = (0..n).map(|k| -2.0 * nominal[k]).collect();
    let m = cs.len();
    // Column-major A (m × n).
    let mut colptr = vec![0];
    let (mut rows, mut vals) = (Vec::new(), Vec::new());
    for k in 0..n {
        for (r, c) in cs.iter().enumerate() {
            rows.push(r);
            vals.push(c.a[k]);
        }
        colptr.push(rows.len());
    }
    let a = CscMatrix::new(m, n, colptr, rows, vals);
    let b: Vec<f64> = cs.iter().map(|c| c.b).collect();
    let settings = DefaultSettingsBuilder::default().verbose(false).build().unwrap();
    let mut s = DefaultSolver::new(&p, &q, &a, &b, &[NonnegativeConeT(m)], settings).unwrap();
    s.solve();
    match s.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {
            let x = &s.solution.x;
            Some(if n == 2 { v(x[0], x[1], 0.0) } else { v(x[0], x[1], x[2]) })
        }
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => None,
        other => panic!("clarabel: {other:?}"),
    }
}

fn random_instance(rng: &mut Rng, dim: Dim, feasible: bool) -> (Vec3, Vec<HalfPlane>) {
    let z = |rng: &mut Rng| if dim == Dim::D3 { rng.normal() } else { 0.0 };
    let nominal = v(rng.normal(), rng.normal(), z(rng));
    let m = 1 + (rng.next_u64() % 12) as usize;
    let cs = (0..m)
        .map(|_| {
            let a = v(rng.normal(), rng.normal(), z(rng));
            // Feasible instances contain u = 0, as the filter's do while every gap is ≥ 0.
            let b = if feasible { rng.range(0.0, 1.5) } else { rng.range(-1.0, 1.0) };
            HalfPlane { a, b }
        })
        .collect();
    (nominal, cs)
}

#[test]
fn the_exact_solver_agrees_with_clarabel_on_random_instances() {
    let mut rng = Rng::new(31);
    let (mut compared, mut infeasible, mut bound) = (0, 0, 0);
    for dim in [Dim::D2, Dim::D3] {
        for k in 0..1500 {
            let (nominal, cs) = random_instance(&mut rng, dim, k % 3 != 0);
            let ours = project(dim, nominal, &cs);
            let theirs = clarabel(dim, nominal, &cs);
            match (ours, theirs) {
                (Some(u), Some(w)) => {
                    // Clarabel stops at its tolerance (1e-8 on the gap and feasibility), ours is
                    // exact up to rounding: the same point to within clarabel's accuracy, and
                    // never a worse one (a strictly convex QP has one optimum).
                    let (ou, ow) = ((u - nominal).norm_squared(), (w - nominal).norm_squared());
                    assert!(ou <= ow * (1.0 + 1e-7) + 1e-8, "{dim:?} #{k}: ours costs {ou}, clarabel's {ow}");
                    assert!(
                        (u - w).norm() <= 1e-4 * (1.0 + w.norm()),
                        "{dim:?} #{k}: ours {:?}, clarabel {:?}",
                        u.as_slice(),
                        w.as_slice()
                    );
                    for c in &cs {
                        assert!(c.a.dot(&u) <= c.b + 1e-9, "{dim:?} #{k}: ours violates {c:?}");
                    }
                    bound += cs.iter().filter(|c| (c.a.dot(&u) - c.b).abs() < 1e-9).count().min(1);
                    compared += 1;
                }
                (None, None) => infeasible += 1,
                (a, b) => panic!("{dim:?} #{k}: ours {a:?}, clarabel {b:?}, nominal {nominal}, {cs:?}"),
            }
        }
    }
    // The comparison means something only if most instances had a constraint binding, and some
    // were infeasible.
    assert!(
        compared > 2000 && bound > 1000 && infeasible > 50,
        "{compared} compared, {bound} bound, {infeasible} infeasible"
    );
}

fn safety() -> Safety {
    Safety { deadlock: Deadlock::None, ..Safety::with_radius(0.2) }
}

fn config(safety: Safety, dim: Dim) -> FilterConfig {
    FilterConfig { dim, safety, separation: safety.separation(None), gain_bound: 1.0, dt: 0.01 }
}

/// Two robots driven straight at each other's places (a swap), each filtering with the other
/// as a neighbour, stepped at the control period with an optional speed limit applied after the
/// filter as the world applies it. Returns the smallest gap between the bodies and the final
/// positions.
fn swap(deadlock: Deadlock, offset: f64, limit: f64, steps: usize) -> (f64, [Vec3; 2]) {
    let s = Safety { deadlock, ..safety() };
    let mut f = [Filter::new(config(s, Dim::D2)), Filter::new(config(s, Dim::D2))];
    let goal = [v(2.0, 0.0, 0.0), v(-2.0, 0.0, 0.0)];
    let mut p = [v(-2.0, offset, 0.0), v(2.0, -offset, 0.0)];
    let mut min_gap = f64::INFINITY;
    for _ in 0..steps {
        let mut u = [Vec3::zeros(); 2];
        for i in 0..2 {
            let nominal = (goal[i] - p[i]) * 2.0;
            let n = Neighbour { pos: p[1 - i], grow: 0.0, cooperative: true, speed: 0.0, wants: Vec3::zeros() };
            u[i] = f[i].command(p[i], nominal, 0.01, [n]).u;
            if u[i].norm() > limit {
                u[i] *= limit / u[i].norm();
            }
        }
        for i in 0..2 {
            p[i] += u[i] * 0.01;
        }
        min_gap = min_gap.min(s.gap(p[0], p[1]));
    }
    (min_gap, p)
}

#[test]
fn a_swapping_pair_never_touches_even_saturated() {
    for limit in [f64::INFINITY, 0.5] {
        let (gap, p) = swap(Deadlock::RightHand, 0.05, limit, 3000);
        assert!(gap >= safety().margin_m * 0.999, "limit {limit}: gap {gap}");
        assert!((p[0] - v(2.0, 0.0, 0.0)).norm() < 1e-3 && (p[1] - v(-2.0, 0.0, 0.0)).norm() < 1e-3, "{p:?}");
    }
}

#[test]
fn a_head_on_deadlock_is_left_by_the_right_hand_rule() {
    // Exactly head on, the certificate alone stops both robots for good short of their goals.
    let (gap, p) = swap(Deadlock::None, 0.0, 1.0, 3000);
    assert!(gap >= 0.0);
    assert!((p[0] - v(2.0, 0.0, 0.0)).norm() > 1.0, "no deadlock without the rule: {p:?}");
    // With the right-hand rule both get through, still without contact.
    let (gap, p) = swap(Deadlock::RightHand, 0.0, 1.0, 3000);
    assert!(gap >= safety().margin_m * 0.999, "gap {gap}");
    assert!((p[0] - v(2.0, 0.0, 0.0)).norm() < 1e-3 && (p[1] - v(-2.0, 0.0, 0.0)).norm() < 1e-3, "{p:?}");
}

/// A robot driven at a stopped one dead ahead, held in place (its position is not stepped).
/// The filter's right-hand rule starts after a second held, steers while the way stays shut,
/// for at most 4 s, and ends at the first tick the plain command is free to go.
#[test]
fn the_right_hand_rule_steers_until_the_way_is_clear_and_no_longer() {
    let s = Safety { deadlock: Deadlock::RightHand, ..safety() };
    let (me, nominal) = (Vec3::zeros(), v(1.0, 0.0, 0.0));
    let wall = Neighbour {
        pos: v(s.separation(None) + 1e-3, 0.0, 0.0),
        grow: 0.0,
        cooperative: false,
        speed: 0.0,
        wants: Vec3::zeros(),
    };
    let mut f = Filter::new(config(s, Dim::D2));
    let runs: Vec<Filtered> = (0..600).map(|_| f.command(me, nominal, 0.01, [wall])).collect();
    let first = runs.iter().position(|r| r.resolving).expect("the rule never started");
    assert_eq!(first, 100, "held for 1 s at 100 Hz before the rule starts");
    let steering = runs[first..].iter().take_while(|r| r.resolving).count();
    assert_eq!(steering, 399, "the way stays shut: the rule steers for its 4 s and stops");
    for r in &runs[first..first + steering] {
        // Turned clockwise: sideways to the right, never into the stopped robot.
        assert!(r.u.y < -0.5 && r.u.x < 2e-3 / 0.01, "{r:?}");
    }
    // Started again, then the stopped robot is gone: the very next tick goes straight on.
    let mut f = Filter::new(config(s, Dim::D2));
    let started = (0..200).map(|_| f.command(me, nominal, 0.01, [wall])).filter(|r| r.resolving).count();
    assert!(started > 0);
    let r = f.command(me, nominal, 0.01, []);
    assert!(!r.resolving && !r.active && r.u == nominal, "{r:?}");
}

#[test]
fn an_obstacle_takes_the_whole_constraint_and_the_ellipsoid_keeps_its_height() {
    // A robot diving straight down onto a stopped one: with z_scale = 2 it stays twice as far
    // above it as beside it.
    let s = Safety { z_scale: 2.0, ..safety() };
    let mut f = Filter::new(config(s, Dim::D3));
    let obstacle = Neighbour { pos: Vec3::zeros(), grow: 0.0, cooperative: false, speed: 0.0, wants: Vec3::zeros() };
    let mut p = v(0.0, 0.0, 3.0);
    for _ in 0..2000 {
        let u = f.command(p, v(0.0, 0.0, -5.0), 0.01, [obstacle]).u;
        p += u * 0.01;
        assert!(s.gap(p, Vec3::zeros()) >= s.margin_m * 0.999, "{p}");
    }
    // It ends at the boundary: 2·(2r + margin) above the obstacle, within the gain's approach.
    assert!((p.z - 2.0 * s.separation(None)).abs() < 1e-3, "{p}");
}

#[test]
fn a_far_neighbour_and_an_unreached_one_change_nothing() {
    let s = Safety { range_m: Some(1.0), ..safety() };
    let mut f = Filter::new(config(s, Dim::D2));
    let nominal = v(0.3, 0.1, 0.0);
    let far = Neighbour { pos: v(5.0, 0.0, 0.0), grow: 0.0, cooperative: true, speed: 0.0, wants: Vec3::zeros() };
    let r = f.command(Vec3::zeros(), nominal, 0.01, [far]);
    assert_eq!(r.u, nominal);
    assert!(!r.active);
    // Within range but behind us: the half-plane does not bind, the command is the law's.
    let behind = Neighbour { pos: v(-0.6, 0.0, 0.0), grow: 0.0, cooperative: true, speed: 0.0, wants: Vec3::zeros() };
    let r = f.command(Vec3::zeros(), nominal, 0.01, [behind]);
    assert_eq!(r.u, nominal);
    assert!(r.min_barrier > 0.0 && r.min_barrier < 1.0);
}

/// A ring of robots that have arrived, neighbours 1.25 separations apart (the safety
/// experiment's target), and one robot caught inside whose goal is outside, all stepped at the control period at 1 m/s at
/// most. Each robot's law is k(goal − p); with `share`, every robot knows its neighbours' law
/// commands (`Neighbour::wants`, as the agents compute them from their snapshot). Returns the
/// smallest gap over the run, the traveller's distance to its goal at the end and the ring's
/// largest distance to its places.
fn wall(share: bool, steps: usize) -> (f64, f64, f64) {
    let s = Safety::with_radius(0.2);
    let sep = s.separation(None);
    let pi = std::f64::consts::PI;
    let radius = 1.25 * sep / (2.0 * (pi / 9.0).sin());
    let mut goal: Vec<Vec3> = (0..9)
        .map(|k| v(radius * (2.0 * pi * k as f64 / 9.0).cos(), radius * (2.0 * pi * k as f64 / 9.0).sin(), 0.0))
        .collect();
    goal.push(v(radius + 1.0, 0.3, 0.0));
    let mut p = goal.clone();
    p[9] = v(0.0, 0.05, 0.0);
    let mut f: Vec<Filter> = (0..10).map(|_| Filter::new(config(s, Dim::D2))).collect();
    let mut min_gap = f64::INFINITY;
    for _ in 0..steps {
        let nominal: Vec<Vec3> = (0..10).map(|i| (goal[i] - p[i]) * 2.0).collect();
        let mut u = vec![Vec3::zeros(); 10];
        for i in 0..10 {
            let near = (0..10).filter(|&j| j != i).map(|j| Neighbour {
                pos: p[j],
                grow: 0.0,
                cooperative: true,
                speed: 0.0,
                wants: if share { nominal[j] } else { Vec3::zeros() },
            });
            let c = f[i].command(p[i], nominal[i], 0.01, near).u;
            u[i] = if c.norm() > 1.0 { c / c.norm() } else { c };
        }
        for i in 0..10 {
            p[i] += u[i] * 0.01;
        }
        for i in 0..10 {
            for j in i + 1..10 {
                min_gap = min_gap.min(s.gap(p[i], p[j]));
            }
        }
    }
    let wall_off = (0..9).map(|i| (p[i] - goal[i]).norm()).fold(0.0, f64::max);
    (min_gap, (p[9] - goal[9]).norm(), wall_off)
}

#[test]
fn a_ring_of_arrived_robots_gives_way_to_one_caught_inside() {
    // Turning alone (the right-hand rule, nobody giving way) only slides the traveller along
    // the ring: it never gets out.
    let (gap, left, _) = wall(false, 3000);
    assert!(gap >= 0.0, "gap {gap}");
    assert!(left > 1.0, "through without giving way? {left} m left");
    // The ring opens for it, closes behind it, and nobody touches.
    let (gap, left, wall_off) = wall(true, 3000);
    assert!(gap >= Safety::DEFAULT_MARGIN_M * 0.999, "gap {gap}");
    assert!(left < 1e-3 && wall_off < 1e-3, "{left} m left to the traveller, the ring {wall_off} m off");
}
