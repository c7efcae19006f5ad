//! Known answers for the occluding-contour test between neighbouring rays
//! ([`nib_render::silhouette::depth_jump`]) where a part is only a few rays across: the
//! [F05] Table 1 train's wheel (a BlobTree ring whose hole a disc fills) as the train camera
//! sees it on the second car, its tube a few pixels thick. Across the tube's hole-side contour both neighbouring hits
//! face the eye (|n·V| ≈ 0.4–0.6), the far one on the disc just behind the tube, and the chord
//! between them runs close to both surfaces: the contour is found only by looking for the
//! back-facing fold between them.
//!
//! The known answer is the same test at a finer ray spacing, where the hits next to the contour
//! graze it: the 2× reference must find every contour point the 8× one finds.

mod common;

use common::blob;
use glam::DVec3;
use nib_field::model::*;
use nib_field::Surface;
use nib_render::raycast::MarchConfig;
use nib_render::reference;
use nib_render::{Camera, Projection};

fn wheel() -> Model {
    let (c, z) = (DVec3::ZERO, DVec3::Z);
    let ring = blob(Skeleton::Ring { center: c, normal: z, radius: 0.09 }, 0.06);
    let disc = blob(Skeleton::Disc { center: c, normal: z, radius: 0.05 }, 0.05);
    Model::new(Node::op(Op::Union, vec![ring, disc], Family::Blob), Family::Blob, None)
}

/// The train camera's view of a wheel of its second car (direction, distance and pixel scale:
/// the 50° field of its 600 px image, narrowed to this 32 px crop).
fn camera() -> Camera {
    Camera {
        eye: DVec3::new(-4.21, 1.82, 3.96),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective {
            fov_y_deg: 2.0 * (25f64.to_radians().tan() * 32.0 / 600.0).atan().to_degrees(),
        },
        width: 48,
        height: 32,
    }
}

/// The fraction of the 8× reference's contour points with a 2× reference point within 1 px.
fn agreement() -> (f64, usize) {
    let model = wheel();
    let s = Surface::new(&model);
    let cam = camera();
    let march = MarchConfig::for_bounds(&s.bounds());
    let fine = reference::reference(&s, &cam, &march, 8);
    let r = reference::reference(&s, &cam, &march, 2);
    let found = fine.contours.iter().filter(|q| r.contours.iter().any(|p| (*p - **q).length() < 1.0)).count();
    (found as f64 / fine.contours.len() as f64, fine.contours.len())
}

/// Before the fold test ran between front-facing hits whose normals turn, the 2× reference
/// missed stretches of the hole-side contour that the 8× one finds (98.8 % of its 984 points);
/// now it finds them all.
#[test]
fn regression_small_tube_contour_is_found_between_front_facing_hits() {
    let (agree, n) = agreement();
    assert!(n > 200, "{n} 8x reference points");
    assert!(agree > 0.995, "the 2x reference finds {:.1} % of the 8x one's contour", 100.0 * agree);
}
