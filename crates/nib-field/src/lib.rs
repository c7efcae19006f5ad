//! Surfaces for nib.
//!
//! The drawing pipeline knows a surface only through the [`Field`] trait: value, exact
//! gradient and Hessian (forward-mode [`jet`]s, no finite differences), a first-order path
//! ([`Field::grad`], [`Jet1`]: value and gradient only, the same bits as the jet's, for the many
//! callers that need no Hessian), batch evaluation in chunks of [`LANES`] points, bounds,
//! iso-value and inside convention. [`Surface`] is the one
//! owner of orientation; [`curvature`] derives principal curvatures from the Hessian.
//! [`model`] implements BlobTree ([F05] §2) and SDF trees.
//!
//! ```
//! use nib_field::{model::*, Field, Surface};
//! use glam::DVec3;
//! let ball = Node::Blob(BlobPrim { skeleton: Skeleton::Point(DVec3::ZERO), radius: 1.0,
//!                                  strength: 1.0, falloff: Falloff::Wyvill });
//! let m = Model::new(ball, Family::Blob, None);
//! // Wyvill falloff (1 − d²)³ = 0.5 at d² = 1 − 0.5^(1/3).
//! let r = (1.0 - 0.5f64.powf(1.0 / 3.0)).sqrt();
//! let s = Surface::new(&m);
//! assert!(s.phi(DVec3::new(r, 0.0, 0.0)).abs() < 1e-12);
//! assert!(s.local(DVec3::new(r, 0.0, 0.0)).normal().unwrap().x > 0.99); // outward
//! ```
#![warn(missing_docs)]
// `!(x > eps)` is deliberate throughout: unlike `x <= eps` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bvh;
pub mod curvature;
pub mod field;
pub mod jet;
pub mod model;
pub mod occupancy;

pub use curvature::Curvature;
pub use field::{unit_normal, Aabb, Field, Inside, Local, RayList, Surface, LANES};
pub use glam;
pub use jet::{Jet, Jet1, Num};
pub use occupancy::{Cell, Occupancy};

/// A seeded xorshift stream of uniform numbers in `[0, 1)` for the unit tests (`rng` odd).
#[cfg(test)]
pub(crate) fn test_uniform(mut rng: u64) -> impl FnMut() -> f64 {
    move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64
    }
}
