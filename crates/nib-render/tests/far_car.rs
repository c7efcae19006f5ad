//! Known answers for fallback seeds on a detailed distant part: the last car of the [F05]
//! Table 1 train (a blended body with window dents cut by difference, wheels as unions of rings
//! and discs, a few pixels across) under the train's camera, beside a large blob that takes
//! nearly all the particles, as the train's other cars do. The scan seeds the wheels' contours
//! a pixel or two from the car body's contour, which faces the same way; a seed counted as
//! covered by any traced point within two steps (4 px) was skipped, and those contours were
//! never drawn.

mod common;

use common::{blob, car};
use glam::DVec3;
use nib_field::model::*;
use nib_render::raycast::MarchConfig;
use nib_render::{reference, RenderConfig, Renderer, Scene};

fn scene() -> Scene {
    // The train's last car, and a blob in place of the cars before it.
    let last = car(0.8 + 13.0 * 1.25, 0.55);
    let big = blob(Skeleton::Point(DVec3::new(3.0, 0.3, 0.0)), 2.0);
    let mut config = RenderConfig::default();
    config.particles.count = 1500;
    config.silhouette.fallback_px = 2.0;
    common::scene(Node::op(Op::Union, vec![big, last], Family::Blob), common::train_view(), config, 3)
}

/// Recall of the reference contour points on the last car (1 px tolerance, reference at 2×):
/// 95.3 % (26 of 555 missed) when fallback seeds counted as covered by any traced point within
/// two steps, 99.5 % with a traced segment within a quarter step
/// ([`nib_render::silhouette::FALLBACK_COVER`]).
#[test]
fn regression_far_car_wheel_contours_are_seeded() {
    let sc = scene();
    let (cam, model) = (sc.camera, sc.model.clone());
    let (d, _) = Renderer::new(sc).frame(&cam);
    let s = nib_field::Surface::new(&*model);
    let r = reference::reference(&s, &cam, &MarchConfig::for_bounds(&s.bounds()), 2);
    let e = reference::evaluate(&r, &d, 1.0);
    // The car's image: right of the blob's, which ends well before x = 760 px.
    let on_car = |p: &&glam::DVec2| p.x > 790.0;
    let refs = r.contours.iter().filter(on_car).count();
    let missed = e.missed.iter().filter(on_car).count();
    let recall = 1.0 - missed as f64 / refs as f64;
    assert!(refs > 200, "{refs} reference points on the car");
    assert!(recall > 0.98, "far car recall {:.1} %", 100.0 * recall);
}
