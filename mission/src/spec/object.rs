//! The elastic object (`[object]`): validated here, simulated by `sim-world`'s Meshless Shape
//! Matching model. It lives in the mission so that the centralized simulator and the networked
//! world build the same object from the same file. Its raw shape (`RawObject`) lives here too,
//! beside the one function that validates it.

use serde::{Deserialize, Serialize};

use super::error::{Ctx, SpecError};
use crate::law::{Dim, Vec3};

/// Which elastic object the team carries; the kind only chooses defaults (Sec. VI-B, VI-C).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectKind {
    /// A soft sheet: 9 × 9 particles, small overlapping clusters (Sec. VI-B).
    Sheet,
    /// A long strip: 29 × 3 particles, overlapping clusters so that it can bend (Sec. VI-C).
    Bar,
}

impl ObjectKind {
    /// The file's spelling (`object.kind`).
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Sheet => "sheet",
            ObjectKind::Bar => "bar",
        }
    }
}

/// A validated `[object]`: a rest grid of particles, the shape-matching parameters of Müller et
/// al. [6], and which particle each robot holds.
///
/// File keys (all but `kind` optional):
/// - `kind`: `"sheet"` or `"bar"`;
/// - `center = [x, y]` (m): centre of the rest grid; default the centre of the start positions'
///   bounding box;
/// - `size = [w, h]` (m): side lengths of the rest grid; default that bounding box, each side
///   at least a tenth of the longer one (so robots in a row still hold a strip);
/// - `rotation_deg` (°): rotation of the rest grid about its centre; default 0;
/// - `particles = [nx, ny]`: grid resolution, each ≥ 2; default 9 × 9 (sheet), 29 × 3 (bar);
/// - `mass` (kg): total mass, shared equally; default 1 (shape matching depends only on the
///   ratios of the masses, so this is bookkeeping);
/// - `stiffness`: α ∈ (0, 1], the fraction of the way to its goal a particle is pulled per
///   step; default 0.2 (sheet), 0.3 (bar);
/// - `beta`: β ∈ [0, 0.5], blend of the linear (affine) match into the rigid one; default 0.5
///   (sheet), 0.2 (bar);
/// - `damping` (1/s): ≥ 0, and ≥ 0.5 when β > 0, velocity decay rate; default 5;
/// - `cluster_radius` (m): particles within this distance of a particle (at rest) form its
///   cluster; 0 means one cluster of all particles; default 1.5 grid steps (sheet: soft, it
///   stretches where it is pulled), 2.5 (bar: stiffer, it bends as a whole);
///   must be 0 or at least the larger grid step (so every cluster is two-dimensional);
/// - `grasp = [p_0, …]`: the particle robot i holds; default the particle nearest its start.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectSpec {
    pub kind: ObjectKind,
    /// Centre of the rest grid (z = 0).
    pub center: Vec3,
    /// Side lengths (w, h) of the rest grid in m.
    pub size: [f64; 2],
    /// Rotation of the rest grid in rad.
    pub rotation: f64,
    /// Grid resolution (nx, ny).
    pub particles: [usize; 2],
    /// Total mass in kg.
    pub mass: f64,
    /// α ∈ (0, 1].
    pub stiffness: f64,
    /// β ∈ [0, 0.5].
    pub beta: f64,
    /// Velocity decay rate in 1/s.
    pub damping: f64,
    /// Cluster radius in m; 0 for a single cluster.
    pub cluster_radius: f64,
    /// `grasp[i]`: the particle robot i holds (distinct).
    pub grasp: Vec<usize>,
}

impl ObjectSpec {
    /// The rest position of every particle, row by row: particle `iy · nx + ix` sits at
    /// `center + R (−w/2 + ix w/(nx−1), −h/2 + iy h/(ny−1))`.
    pub fn rest_positions(&self) -> Vec<Vec3> {
        rest_grid(self.center, self.size, self.rotation, self.particles)
    }

    /// The larger of the two grid steps, in m.
    pub fn grid_step(&self) -> f64 {
        grid_step(self.size, self.particles)
    }
}

fn rest_grid(center: Vec3, size: [f64; 2], rotation: f64, n: [usize; 2]) -> Vec<Vec3> {
    let (s, c) = rotation.sin_cos();
    let mut out = Vec::with_capacity(n[0] * n[1]);
    for iy in 0..n[1] {
        for ix in 0..n[0] {
            let x = -size[0] / 2.0 + size[0] * ix as f64 / (n[0] - 1) as f64;
            let y = -size[1] / 2.0 + size[1] * iy as f64 / (n[1] - 1) as f64;
            out.push(center + Vec3::new(c * x - s * y, s * x + c * y, 0.0));
        }
    }
    out
}

fn grid_step(size: [f64; 2], n: [usize; 2]) -> f64 {
    (size[0] / (n[0] - 1) as f64).max(size[1] / (n[1] - 1) as f64)
}

#[derive(Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawObject {
    kind: String,
    center: Option<Vec<f64>>,
    size: Option<Vec<f64>>,
    rotation_deg: Option<f64>,
    particles: Option<Vec<usize>>,
    mass: Option<f64>,
    stiffness: Option<f64>,
    beta: Option<f64>,
    damping: Option<f64>,
    cluster_radius: Option<f64>,
    grasp: Option<Vec<usize>>,
}

pub(super) fn raw_object(o: &ObjectSpec) -> RawObject {
    RawObject {
        kind: o.kind.name().to_string(),
        center: Some(vec![o.center.x, o.center.y]),
        size: Some(o.size.to_vec()),
        rotation_deg: Some(o.rotation.to_degrees()),
        particles: Some(o.particles.to_vec()),
        mass: Some(o.mass),
        stiffness: Some(o.stiffness),
        beta: Some(o.beta),
        damping: Some(o.damping),
        cluster_radius: Some(o.cluster_radius),
        grasp: Some(o.grasp.clone()),
    }
}

/// The most particles an object may have: shape matching is O(particles · cluster size) per
/// step, and 10 000 keeps a 100 Hz world comfortably real-time even with clusters.
const MAX_PARTICLES: usize = 10_000;

pub(super) fn validate_object(cx: &Ctx<'_>, o: &RawObject, dim: Dim, start: &[Vec3]) -> Result<ObjectSpec, SpecError> {
    if dim != Dim::D2 {
        return Err(cx.err("object", "an elastic object needs a 2D mission"));
    }
    let kind = match o.kind.as_str() {
        "sheet" => ObjectKind::Sheet,
        "bar" => ObjectKind::Bar,
        other => return Err(cx.err("object.kind", format!("unknown object {other:?}; expected \"sheet\" or \"bar\""))),
    };
    let (lo, hi) = start
        .iter()
        .fold((Vec3::repeat(f64::INFINITY), Vec3::repeat(f64::NEG_INFINITY)), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
    let center = match &o.center {
        Some(c) => cx.point("object.center", c, 2)?,
        None => (lo + hi) / 2.0,
    };
    let size = match &o.size {
        Some(s) => {
            let p = cx.point("object.size", s, 2)?;
            [cx.positive("object.size", p.x)?, cx.positive("object.size", p.y)?]
        }
        None => {
            let (w, h) = (hi.x - lo.x, hi.y - lo.y);
            let long = w.max(h);
            [w.max(long / 10.0), h.max(long / 10.0)]
        }
    };
    let rotation = cx.finite("object.rotation_deg", o.rotation_deg.unwrap_or(0.0))?.to_radians();
    let particles = match &o.particles {
        Some(p) if p.len() == 2 && p[0] >= 2 && p[1] >= 2 => [p[0], p[1]],
        Some(p) => return Err(cx.err("object.particles", format!("must be [nx, ny] with nx, ny ≥ 2, got {p:?}"))),
        None => match kind {
            ObjectKind::Sheet => [9, 9],
            ObjectKind::Bar => [29, 3],
        },
    };
    let count = particles[0].saturating_mul(particles[1]);
    if count > MAX_PARTICLES {
        return Err(cx.err("object.particles", format!("{count} particles is more than the maximum {MAX_PARTICLES}")));
    }
    let mass = cx.positive("object.mass", o.mass.unwrap_or(1.0))?;
    let stiffness = cx.positive(
        "object.stiffness",
        o.stiffness.unwrap_or(match kind {
            ObjectKind::Sheet => 0.2,
            ObjectKind::Bar => 0.3,
        }),
    )?;
    if stiffness > 1.0 {
        return Err(cx.err("object.stiffness", format!("must be in (0, 1], got {stiffness}")));
    }
    let beta = cx.non_negative(
        "object.beta",
        o.beta.unwrap_or(match kind {
            ObjectKind::Sheet => 0.5,
            ObjectKind::Bar => 0.2,
        }),
    )?;
    // The range where shape matching is stable (sim-world's tests/object.rs sweeps it): past
    // β = 0.5, or with β > 0 and no damping, the volume-preserving affine modes have almost no
    // restoring force and their energy grows without bound.
    if beta > 0.5 {
        return Err(cx.err("object.beta", format!("must be in [0, 0.5], got {beta}")));
    }
    let damping = cx.non_negative("object.damping", o.damping.unwrap_or(5.0))?;
    if beta > 0.0 && damping < 0.5 {
        return Err(cx.err("object.damping", format!("must be ≥ 0.5 (1/s) when beta > 0, got {damping}")));
    }
    let step = grid_step(size, particles);
    let cluster_radius = cx.non_negative(
        "object.cluster_radius",
        o.cluster_radius.unwrap_or(match kind {
            ObjectKind::Sheet => 1.5 * step,
            ObjectKind::Bar => 2.5 * step,
        }),
    )?;
    // A cluster must hold particles in two directions or its linear match is singular; a
    // radius of one (larger) grid step gives every particle at least its two grid neighbours.
    if cluster_radius > 0.0 && cluster_radius < step * (1.0 - 1e-9) {
        return Err(cx.err(
            "object.cluster_radius",
            format!("must be 0 or at least the grid step {step} m, got {cluster_radius}"),
        ));
    }
    let rest = rest_grid(center, size, rotation, particles);
    let grasp = match &o.grasp {
        Some(g) => {
            if g.len() != start.len() {
                return Err(
                    cx.err("object.grasp", format!("has {} entries but there are {} robots", g.len(), start.len()))
                );
            }
            if let Some(p) = g.iter().find(|&&p| p >= rest.len()) {
                return Err(
                    cx.err("object.grasp", format!("particle {p} does not exist (the object has {})", rest.len()))
                );
            }
            g.clone()
        }
        None => start
            .iter()
            .map(|q| {
                (0..rest.len()).min_by(|&a, &b| (rest[a] - q).norm().total_cmp(&(rest[b] - q).norm())).unwrap_or(0)
            })
            .collect(),
    };
    for (i, p) in grasp.iter().enumerate() {
        if let Some(j) = grasp[..i].iter().position(|x| x == p) {
            return Err(cx.err("object.grasp", format!("robots {j} and {i} both hold particle {p}; give each its own")));
        }
    }
    Ok(ObjectSpec { kind, center, size, rotation, particles, mass, stiffness, beta, damping, cluster_radius, grasp })
}
