//! `[safety]` (issue 31): its validation into [`Safety`], and the clearance checks of a whole
//! mission — no robots in contact at the start, and targets whose places the filter can reach.

use super::error::{Ctx, SpecError};
use super::limits::MAX_COORD_M;
use super::model::Mission;
use super::raw::RawSafety;
use crate::law::{Dim, Vec3};
use crate::safety::{centres, Deadlock, Safety};

/// The largest ellipsoid stretch: a drone's downwash is a few body heights, not a column.
const MAX_Z_SCALE: f64 = 100.0;

/// `[safety]` into its model: `(Some, _)` with a radius; `(None, true)` for a bare
/// `enabled = false` (no bodies, said on purpose).
pub(super) fn validate_safety(cx: &Ctx<'_>, r: &RawSafety, dim: Dim) -> Result<(Option<Safety>, bool), SpecError> {
    let enabled = r.enabled.unwrap_or(true);
    let Some(radius) = r.radius_m else {
        if enabled {
            return Err(cx.err(
                "safety.radius_m",
                "is required to turn safety on: each robot's body radius in metres (a TurtleBot 3 Burger: 0.105); \
                 write enabled = false for point robots",
            ));
        }
        let set = [
            ("margin_m", r.margin_m.is_some()),
            ("gain", r.gain.is_some()),
            ("range_m", r.range_m.is_some()),
            ("z_scale", r.z_scale.is_some()),
            ("deadlock", r.deadlock.is_some()),
        ];
        if let Some((name, _)) = set.iter().find(|(_, s)| *s) {
            return Err(cx.err(format!("safety.{name}"), "needs radius_m: without bodies nothing is measured"));
        }
        return Ok((None, true));
    };
    let at_most = |field: &str, x: f64, max: f64| -> Result<f64, SpecError> {
        if x <= max {
            Ok(x)
        } else {
            Err(cx.err(field, format!("must be ≤ {max}, got {x}")))
        }
    };
    let radius_m = at_most("safety.radius_m", cx.positive("safety.radius_m", radius)?, MAX_COORD_M)?;
    let margin_m = cx.non_negative("safety.margin_m", r.margin_m.unwrap_or(Safety::DEFAULT_MARGIN_M))?;
    let margin_m = at_most("safety.margin_m", margin_m, MAX_COORD_M)?;
    let gain = at_most("safety.gain", cx.positive("safety.gain", r.gain.unwrap_or(Safety::DEFAULT_GAIN))?, 1.0)?;
    let range_m = r.range_m.map(|x| cx.positive("safety.range_m", x)).transpose()?;
    if let Some(x) = range_m {
        at_most("safety.range_m", x, MAX_COORD_M)?;
    }
    let z_scale = match (r.z_scale, dim) {
        (Some(_), Dim::D2) => return Err(cx.err("safety.z_scale", "is for 3D missions only (an ellipsoid's height)")),
        (Some(z), Dim::D3) => at_most("safety.z_scale", cx.positive("safety.z_scale", z)?, MAX_Z_SCALE)?,
        (None, _) => 1.0,
    };
    let deadlock = match r.deadlock.as_deref() {
        None => Deadlock::RightHand,
        Some(n) => Deadlock::from_name(n).ok_or_else(|| {
            let names: Vec<&str> = Deadlock::ALL.iter().map(|(_, n)| *n).collect();
            cx.err("safety.deadlock", format!("unknown deadlock rule {n:?}; expected one of {}", names.join(", ")))
        })?,
    };
    Ok((Some(Safety { enabled, radius_m, margin_m, gain, range_m, z_scale, deadlock }), false))
}

/// The closest pair (i < j) of `points` by `dist`, and that distance: O(N²), for validation.
fn closest(points: &[Vec3], dist: impl Fn(Vec3, Vec3) -> f64) -> Option<(usize, usize, f64)> {
    let mut best: Option<(usize, usize, f64)> = None;
    for i in 0..points.len() {
        for j in i + 1..points.len() {
            let d = dist(points[i], points[j]);
            if best.is_none_or(|b| d < b.2) {
                best = Some((i, j, d));
            }
        }
    }
    best
}

/// A mission with bodies: refused if two robots start in contact, and, with the filter on, if a
/// target or retarget puts two controlled points closer than the separation the filter keeps
/// (the team could never reach it).
pub(super) fn check_clearance(cx: &Ctx<'_>, m: &Mission) -> Result<(), SpecError> {
    let Some(s) = m.safety else { return Ok(()) };
    let uni = m.world.unicycle.as_ref();
    let mut bodies = Vec::new();
    centres(uni, &m.start, &m.start_headings, &mut bodies);
    if let Some((i, j, gap)) = closest(&bodies, |a, b| s.gap(a, b)).filter(|c| c.2 < 0.0) {
        return Err(cx.err(
            "start.points",
            format!(
                "robots {i} and {j} start in contact: their bodies (radius {} m) overlap by {:.4} m",
                s.radius_m, -gap
            ),
        ));
    }
    if !s.enabled {
        return Ok(());
    }
    let sep = m.separation().expect("bodies");
    let targets = m.targets.iter().enumerate().map(|(k, t)| (format!("target[{k}]"), &t.target));
    let retargets = m.retargets.iter().enumerate().map(|(k, r)| (format!("retarget[{k}]"), &r.spec.target));
    let f = m.formation();
    for (field, t) in targets.chain(retargets) {
        let places: Vec<Vec3> = (0..m.n()).map(|i| f.target_position(t, i)).collect();
        if let Some((i, j, d)) = closest(&places, |a, b| s.scaled(a - b).norm()).filter(|c| c.2 < sep * (1.0 - 1e-9)) {
            return Err(cx.err(
                field,
                format!(
                    "cannot hold the separation: robots {i} and {j} would be {d:.4} m apart, and the safety filter keeps \
                     {sep:.4} m (two radii, the margin{}); enlarge the scale or shrink the bodies",
                    if uni.is_some() { ", twice the look-ahead" } else { "" }
                ),
            ));
        }
    }
    Ok(())
}
