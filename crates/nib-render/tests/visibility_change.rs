//! Known answer for where ray-cast visibility changes along a chain: points on a unit sphere
//! seen past a small sphere in front of it are hidden exactly where the line to the eye comes
//! within the small sphere's radius of its centre. The bisection places that change within
//! half of `VisibilityConfig::refine_px` in the image (the default 1/4 px, and 1/32 px), on a
//! chain of 2 px steps.

use glam::DVec3;
use nib_field::model::*;
use nib_field::Surface;
use nib_render::raycast::MarchConfig;
use nib_render::visibility::{
    chain_visibility, chain_visibility_known, point_visible, KnownVisibility, VisibilityConfig,
};
use nib_render::{Camera, Projection};

#[test]
fn visibility_changes_where_the_view_line_grazes_the_occluder() {
    let (front, r) = (DVec3::new(0.0, 0.0, 2.0), 0.3);
    let kids = vec![
        Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }),
        Node::Sdf(SdfPrim::Sphere { center: front, radius: r }),
    ];
    let model = Model::new(Node::op(Op::Union, kids, Family::Sdf), Family::Sdf, None);
    let s = Surface::new(&model);
    let cam = Camera {
        eye: DVec3::new(0.0, 0.0, 10.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 40.0 },
        width: 400,
        height: 400,
    };
    let on_sphere = |t: f64| DVec3::new(t.sin(), 0.0, t.cos());
    // Distance from the occluder's centre to the segment from a chain point to the eye.
    let clearance = |t: f64| {
        let (a, ab) = (on_sphere(t), cam.eye - on_sphere(t));
        let u = ((front - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
        (a + ab * u - front).length()
    };
    // The exact change, by bisection on the angle (hidden at 0, visible at 0.6).
    let (mut lo, mut hi) = (0.0, 0.6);
    for _ in 0..100 {
        let m = 0.5 * (lo + hi);
        if clearance(m) < r {
            lo = m;
        } else {
            hi = m;
        }
    }
    let exact = on_sphere(0.5 * (lo + hi));
    // Chain points 2 px apart, from -0.6 to 0.6 rad, offset so no point falls on the change.
    let step = 2.0 * cam.world_per_px(DVec3::Z);
    let pts: Vec<DVec3> =
        (0..).map(|i| -0.6 + 0.37 * step + i as f64 * step).take_while(|&t| t < 0.6).map(on_sphere).collect();
    let march = MarchConfig::for_bounds(&s.bounds());
    // The default bracket, and a finer one: the change is the bracket's midpoint, so within
    // half of `refine_px` of the exact place either way.
    for vcfg in [VisibilityConfig::default(), VisibilityConfig { refine_px: 1.0 / 32.0, ..Default::default() }] {
        check_changes(&s, &cam, &march, &vcfg, &pts, exact);
    }
}

fn check_changes(s: &Surface, cam: &Camera, march: &MarchConfig, vcfg: &VisibilityConfig, pts: &[DVec3], exact: DVec3) {
    let (out, vis) = chain_visibility(s, cam, march, vcfg, pts, false);
    // Answers known beforehand (as the fallback scan's coverage test leaves them, every other
    // point) give the same bits; wrong ones are taken as given, so they are used.
    let mut known = KnownVisibility::default();
    let mut wrong = KnownVisibility::default();
    for &x in pts.iter().step_by(2) {
        let v = point_visible(s, cam, march, vcfg, x);
        known.insert(x, v);
        wrong.insert(x, !v);
    }
    assert_eq!(chain_visibility_known(s, cam, march, vcfg, pts, false, &known), (out.clone(), vis.clone()));
    assert_ne!(chain_visibility_known(s, cam, march, vcfg, pts, false, &wrong).1, vis);
    let changes: Vec<DVec3> =
        (1..out.len()).filter(|&i| out[i] == out[i - 1] && vis[i] != vis[i - 1]).map(|i| out[i]).collect();
    assert_eq!(changes.len(), 2, "two visibility changes, got {changes:?}");
    for c in changes {
        // The chain is symmetric about x = 0: compare with the exact change on its side.
        let want = DVec3::new(exact.x.copysign(c.x), 0.0, exact.z);
        let err = (cam.project(c).px - cam.project(want).px).length();
        let bound = 0.5 * vcfg.refine_px + 0.005;
        assert!(err < bound, "change at {c} is {err} px from the exact {want} (bound {bound} px)");
    }
}

/// Rays across a flat model cross a few march steps of its box and are sampled at the fixed
/// step without bounds (`raycast::blocked`'s short rays): points on a wide slab under a plate
/// three steps thick, seen from straight above, are hidden exactly under the plate (beyond a
/// step of its edge, where the view line's offset from the vertical decides), visible elsewhere.
#[test]
fn short_rays_across_a_flat_model_find_what_hides_a_point() {
    let slab = SdfPrim::Box { center: DVec3::ZERO, half: DVec3::new(10.0, 10.0, 0.05), round: 0.0 };
    let plate = SdfPrim::Box { center: DVec3::new(0.0, 0.0, 0.4), half: DVec3::new(1.0, 1.0, 0.1), round: 0.0 };
    let model =
        Model::new(Node::op(Op::Union, vec![Node::Sdf(slab), Node::Sdf(plate)], Family::Sdf), Family::Sdf, None);
    let s = Surface::new(&model);
    let cam = Camera {
        eye: DVec3::new(0.0, 0.0, 30.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 40.0 },
        width: 400,
        height: 400,
    };
    let march = MarchConfig::for_bounds(&s.bounds());
    let box_depth = s.bounds().max.z - s.bounds().min.z;
    assert!(box_depth < 8.0 * march.step && 0.2 > 2.5 * march.step, "a short ray, a plate of steps");
    let vcfg = VisibilityConfig::default();
    for i in 0..=60 {
        let x = -3.0 + 0.1 * i as f64;
        let p = DVec3::new(x, 0.3 * x, 0.05);
        // The view line from p leaves the plate's column by at most |x| · 0.5 / 30 sideways.
        let under = x.abs().max(0.3 * x.abs()) < 1.0 - 0.02;
        let clear = x.abs() > 1.0 + 0.05;
        let seen = point_visible(&s, &cam, &march, &vcfg, p);
        if under {
            assert!(!seen, "{p} lies under the plate");
        }
        if clear {
            assert!(seen, "{p} lies beside the plate");
        }
    }
}
