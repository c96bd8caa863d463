//! The active target in the form messages and events carry it: [`WireTarget`], and the wire
//! form of a point.
//!
//! `wire` re-exports all of it (`mission::wire::WireTarget`) and checks a decoded one
//! (`WireTarget::check`, beside the other checks of a message and their error). It is a module
//! of its own, below both, because `event` records the goal of a retarget and `wire`'s messages
//! carry events: with the type in `wire`, the two would import each other.

use serde::{Deserialize, Serialize};

use crate::law::{Target, Vec3};
use crate::spec::TargetSpec;

/// A target on the wire: the similarity of [`crate::law::Target`] (q_0d, θ_d about `axis`,
/// s_d) and the hold of [`crate::spec::TargetSpec`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WireTarget {
    pub centroid: [f64; 3],
    /// Radians.
    pub theta: f64,
    pub axis: [f64; 3],
    pub scale: f64,
    pub hold_s: f64,
}

impl From<&TargetSpec> for WireTarget {
    fn from(t: &TargetSpec) -> WireTarget {
        WireTarget {
            centroid: to_wire(t.target.centroid),
            theta: t.target.theta,
            axis: to_wire(t.target.axis),
            scale: t.target.scale,
            hold_s: t.hold_s,
        }
    }
}

impl WireTarget {
    /// The target spec it carries (call [`WireTarget::check`] first: decoding does).
    pub fn spec(&self) -> TargetSpec {
        TargetSpec {
            target: Target {
                centroid: from_wire(self.centroid),
                theta: self.theta,
                axis: from_wire(self.axis),
                scale: self.scale,
            },
            hold_s: self.hold_s,
        }
    }
}

/// Converts a point to its wire form.
pub fn to_wire(v: Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Converts a wire point back.
pub fn from_wire(p: [f64; 3]) -> Vec3 {
    Vec3::new(p[0], p[1], p[2])
}
