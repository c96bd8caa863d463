//! Experiment 8 — beyond the paper (issue 22): the hexagon of Fig. 4 driven by holonomic robots
//! and by differential-drive ones. The law is the same; a unicycle's look-ahead point, l ahead
//! of its axle, follows the law's velocity through the near-identity map (`mission::unicycle`),
//! so without limits it moves exactly as a holonomic robot would, and the heading turns to
//! follow. With TurtleBot 3 Burger limits (0.22 m/s, 2.84 rad/s) both speeds scale together and
//! the team is slower, its shape error decaying at the limited speed. Each robot starts turned
//! away from where the law first sends it.
//!
//! Measured per variant: reached or not, the time to the target, the final γ, the largest turn
//! of any heading; drawn: the paths with each robot's heading at a few instants, and γ(t).

use std::path::Path;

use mission::unicycle::Unicycle;
use mission::{Mission, SpecError};
use serde::Serialize;

use super::plot::{self, Item, Panel, Scene, Series};
use super::run::{run_with, xy};
use super::{ExperimentError, Options};

const HEXAGON_UNICYCLE: &str = include_str!("../../../missions/hexagon-unicycle.toml");

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// q̇_i = u_i.
    Holonomic,
    /// Unicycles, l = 0.1 m, no limits.
    Unicycle,
    /// Unicycles with TurtleBot 3 Burger limits.
    UnicycleLimited,
}

impl Variant {
    const ALL: [Variant; 3] = [Variant::Holonomic, Variant::Unicycle, Variant::UnicycleLimited];

    fn label(self) -> &'static str {
        match self {
            Variant::Holonomic => "holonomic",
            Variant::Unicycle => "unicycles, l = 0.1 m",
            Variant::UnicycleLimited => "unicycles, 0.22 m/s and 2.84 rad/s",
        }
    }

    fn color(self) -> plotters::style::RGBColor {
        match self {
            Variant::Holonomic => plot::OURS,
            Variant::Unicycle => plot::DIMAROGONAS,
            Variant::UnicycleLimited => plot::KRICK,
        }
    }

    fn mission(self, quick: bool) -> Result<Mission, SpecError> {
        let m = Mission::parse("hexagon-unicycle", HEXAGON_UNICYCLE)?;
        let mut world = m.world.clone();
        world.duration_s = match (self, quick) {
            (Variant::UnicycleLimited, false) => 60.0,
            (Variant::UnicycleLimited, true) => 45.0,
            (_, false) => 15.0,
            (_, true) => 10.0,
        };
        let uni = m.world.unicycle.expect("the shipped mission drives unicycles");
        world.unicycle = match self {
            Variant::Holonomic => None,
            Variant::Unicycle => Some(Unicycle { max_linear_mps: None, max_angular_rps: None, ..uni }),
            Variant::UnicycleLimited => Some(uni),
        };
        // The unicycles' (v, ω) are held over 1 ms physics steps: at the start ω reaches tens of
        // rad/s (a sideways command over l = 0.1 m), and one Euler step of a 10 ms tick would
        // turn a robot by a third of a radian at once.
        if world.unicycle.is_some() {
            world.physics_hz = Some(1000.0);
        }
        let headings = if world.unicycle.is_some() { m.start_headings.clone() } else { Vec::new() };
        Ok(Mission { world, start_headings: headings, ..m })
    }
}

/// One variant's run.
#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    pub variant: Variant,
    pub label: &'static str,
    pub reached: bool,
    pub time_s: Option<f64>,
    pub final_gamma: f64,
    /// The largest |θ_i(t) − θ_i(0)| over the run (rad); 0 for holonomic robots.
    pub largest_turn_rad: f64,
    #[serde(skip)]
    paths: Vec<Vec<(f64, f64)>>,
    #[serde(skip)]
    headings: Vec<Vec<f64>>,
    #[serde(skip)]
    gamma: Vec<(f64, f64)>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub outcomes: Vec<Outcome>,
}

impl Results {
    pub fn summary(&self) -> Vec<String> {
        self.outcomes
            .iter()
            .map(|o| {
                format!(
                    "{}: {} (final γ = {:.1e}; largest heading turn {:.0}°)",
                    o.label,
                    o.time_s.map_or("not reached".into(), |t| format!("reached at {t:.2} s")),
                    o.final_gamma,
                    o.largest_turn_rad.to_degrees()
                )
            })
            .collect()
    }
}

fn outcome(v: Variant, m: &Mission) -> Result<Outcome, ExperimentError> {
    let n = m.n();
    let mut o = Outcome {
        variant: v,
        label: v.label(),
        reached: false,
        time_s: None,
        final_gamma: f64::NAN,
        largest_turn_rad: 0.0,
        paths: vec![Vec::new(); n],
        headings: Vec::new(),
        gamma: Vec::new(),
    };
    let every = (0.05 / m.dt()).round().max(1.0) as u64;
    let diverged = run_with(m, |sim, s| {
        if s.k % every == 0 {
            for (p, q) in o.paths.iter_mut().zip(sim.positions()) {
                p.push((q.x, q.y));
            }
            o.headings.push(sim.world().headings().to_vec());
            o.gamma.push((s.t, s.metrics.gamma));
        }
        for (th, th0) in sim.world().headings().iter().zip(&m.start_headings) {
            o.largest_turn_rad = o.largest_turn_rad.max((th - th0).abs());
        }
        o.final_gamma = s.metrics.gamma;
        if s.reached.is_some() && o.time_s.is_none() {
            o.time_s = Some(s.t);
        }
        true
    })?;
    o.reached = !diverged && o.time_s.is_some();
    Ok(o)
}

pub fn run(opts: &Options, dir: &Path) -> Result<Results, ExperimentError> {
    let mut outcomes = Vec::new();
    for v in Variant::ALL {
        outcomes.push(outcome(v, &v.mission(opts.quick)?)?);
    }
    draw(dir, &outcomes, &Variant::Holonomic.mission(opts.quick)?)?;
    let results = Results { outcomes };
    plot::write_json(&dir.join("results.json"), &results)?;
    Ok(results)
}

/// An arrow of `len` m from `p` along `theta`.
fn arrow(p: (f64, f64), theta: f64, len: f64, color: plotters::style::RGBColor) -> Item {
    let (s, c) = theta.sin_cos();
    let tip = (p.0 + len * c, p.1 + len * s);
    let back = |a: f64| (tip.0 - 0.35 * len * (theta + a).cos(), tip.1 - 0.35 * len * (theta + a).sin());
    Item::Line { points: vec![p, tip, back(0.5), tip, back(-0.5)], color, width: 2, dashed: false }
}

fn draw(dir: &Path, outcomes: &[Outcome], m: &Mission) -> Result<(), ExperimentError> {
    let f = m.formation();
    let target: Vec<(f64, f64)> = (0..m.n()).map(|i| xy(&f.target_position(&m.targets[0].target, i))).collect();
    let mut scenes = Vec::new();
    for o in outcomes {
        let mut items = vec![Item::polygon(target.clone(), plot::GREY, true)];
        for (i, path) in o.paths.iter().enumerate() {
            items.push(Item::line(path.clone(), plot::robot_color(i)));
            if o.headings.is_empty() || o.headings[0].is_empty() {
                items.push(Item::dots(vec![path[0]], plot::robot_color(i), 3, true));
                continue;
            }
            // The heading at five instants along the path.
            let k = path.len();
            for s in [0, k / 8, k / 4, k / 2, k - 1] {
                items.push(arrow(path[s], o.headings[s][i], 0.35, plot::robot_color(i)));
            }
        }
        let when = o.time_s.map_or("not reached".into(), |t| format!("reached at {t:.1} s"));
        scenes.push(Scene { title: format!("{} — {when}", o.label), items, view: None });
    }
    plot::scenes(
        &dir.join("hexagon-paths.svg"),
        "The hexagon of Fig. 4 by holonomic and differential-drive robots (arrows: headings)",
        outcomes.len(),
        &scenes,
        true,
    )?;
    let mut gamma = Panel::new("γ (5)", "t (s)", "γ (m²)").log();
    for (v, o) in Variant::ALL.iter().zip(outcomes) {
        gamma = gamma.with(Series::new(o.label, v.color(), o.gamma.clone()));
    }
    plot::panels(&dir.join("hexagon-gamma.svg"), "The hexagon: γ(t) by kinematics", 1, &[gamma])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unlimited unicycles steer their look-ahead points as holonomic robots move: the same
    /// team, the same time to the target to within a few ticks, while their headings turn;
    /// with TurtleBot limits the target is still reached, later.
    #[test]
    fn unicycles_reach_the_hexagon_as_holonomic_robots_do_and_limited_ones_later() {
        let d = super::super::TestDir::new("unicycle");
        let r = run(&d.opts(), &d.0).unwrap();
        let [h, u, l] = [0, 1, 2].map(|i| &r.outcomes[i]);
        let (th, tu, tl) = (h.time_s.unwrap(), u.time_s.unwrap(), l.time_s.expect("limited unicycles reach"));
        assert!((th - tu).abs() < 0.2, "holonomic {th} s, unicycles {tu} s");
        assert!(tl > th, "the limits slow the team: {tl} s against {th} s");
        assert!(h.largest_turn_rad == 0.0 && u.largest_turn_rad > 0.5, "{} {}", h.largest_turn_rad, u.largest_turn_rad);
        assert!(d.0.join("hexagon-paths.svg").exists() && d.0.join("hexagon-gamma.svg").exists());
    }
}
