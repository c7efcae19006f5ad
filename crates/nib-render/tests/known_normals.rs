//! Known answer for the normals the tracer hands on with its chains
//! (`visibility::KnownNormals`): on a torus seen obliquely, the normal recorded at a traced
//! contour point is the torus's own normal there (taken at the corrector's last iterate, at
//! most `NEWTON_ACCEPT` of a step away: off by no more than that distance over the tube's
//! radius), and nearly every point has one.

use glam::DVec3;
use nib_field::model::*;
use nib_field::Surface;
use nib_render::feature_lines::{Straddle, StraddleMode};
use nib_render::raycast::MarchConfig;
use nib_render::silhouette::{trace_silhouettes_beside, ScanPart, SilhouetteConfig, NEWTON_ACCEPT};
use nib_render::{Camera, Projection};

#[test]
fn normals_recorded_at_traced_points_are_the_surface_normals() {
    let (major, minor) = (1.0, 0.35);
    let m = Model::new(Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major, minor }), Family::Sdf, None);
    let s = Surface::new(&m);
    let cam = Camera {
        eye: DVec3::new(0.0, 2.2, 4.2),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 40.0 },
        width: 400,
        height: 300,
    };
    let march = MarchConfig::for_bounds(&s.bounds());
    let straddle = Straddle::new(&s, StraddleMode::Tree, 30.0);
    let cfg = SilhouetteConfig::default();
    let (chains, _, _, known, _) = trace_silhouettes_beside(
        &s,
        &straddle,
        &cam,
        &cfg,
        &march,
        (&[], None),
        &[],
        ScanPart::ALL,
        false,
        None,
        |_| (),
    );
    // The torus around the y axis: the normal points away from the nearest point of the
    // tube's centre circle.
    let exact = |x: DVec3| {
        let ring = DVec3::new(x.x, 0.0, x.z).normalize() * major;
        (x - ring).normalize()
    };
    let (mut points, mut recorded) = (0, 0);
    for c in &chains {
        for &x in &c.points {
            points += 1;
            if let Some(n) = known.normals.get(x) {
                recorded += 1;
                let step = cfg.step_px * cam.world_per_px(x);
                let bound = NEWTON_ACCEPT * step / minor;
                assert!(n.angle_between(exact(x)) < bound, "at {x}: {n} against {}, {bound} rad", exact(x));
            }
        }
    }
    assert!(points > 500, "{points} contour points traced");
    assert!(recorded as f64 > 0.95 * points as f64, "{recorded} of {points} points have their normal");
}
