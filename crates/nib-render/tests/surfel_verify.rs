//! Known answer for surfel hidden lines checked by rays ([`SurfelConfig::verify_rays`]): two
//! cars of the [F05] Table 1 train seen along the track, the far one's wheels and outline
//! behind the near one. The 3000 particles give the wheels few discs, and an occluder's discs
//! overhang its outline, so the buffer alone draws contours the ray-cast reference finds
//! hidden and hides some it sees; with the rays asked where the buffer cannot vouch for its
//! answer, the drawing scores as the ray-cast one does.
//!
//! [`SurfelConfig::verify_rays`]: nib_render::surfels::SurfelConfig::verify_rays

mod common;

use glam::DVec3;
use nib_field::model::*;
use nib_render::raycast::MarchConfig;
use nib_render::{reference, HiddenLines, RenderConfig, Renderer};

#[test]
fn rays_where_the_buffer_cannot_vouch_score_as_ray_casting() {
    let root = Node::op(Op::Union, vec![common::car(0.0, 0.55), common::car(1.25, 0.55)], Family::Blob);
    let cam = common::train_camera(DVec3::new(-1.6, 0.9, 1.6), DVec3::new(0.8, 0.2, 0.0));
    let scene = common::scene(root, cam, RenderConfig::default(), 5);
    let s = nib_field::Surface::new(&*scene.model);
    let r = reference::reference(&s, &cam, &MarchConfig::for_bounds(&s.bounds()), 2);
    let score = |hidden, verify| {
        let mut scene = scene.clone();
        scene.config.hidden = hidden;
        scene.config.surfels.verify_rays = verify;
        let (d, _) = Renderer::new(scene).frame(&cam);
        reference::evaluate(&r, &d, 1.0)
    };
    let (ray, alone, checked) =
        (score(HiddenLines::RayCast, false), score(HiddenLines::Surfel, false), score(HiddenLines::Surfel, true));
    let pct = |x: f64| 100.0 * x;
    // The fixture shows the case: the buffer alone draws hidden contours and creases.
    assert!(alone.hidden_ink > 0.02, "buffer alone: {:.2} % hidden ink", pct(alone.hidden_ink));
    assert!(alone.hidden_feature_ink > 0.05, "buffer alone: {:.2} % hidden feature ink", pct(alone.hidden_feature_ink));
    assert!(ray.hidden_ink < 0.002 && ray.recall > 0.99, "ray-cast: {ray:?}");
    assert!(checked.hidden_ink < 0.002, "{:.2} % hidden ink", pct(checked.hidden_ink));
    assert!(checked.hidden_feature_ink < 0.005, "{:.2} % hidden feature ink", pct(checked.hidden_feature_ink));
    assert!(checked.precision > 0.995, "precision {:.2} %", pct(checked.precision));
    assert!(
        checked.recall >= ray.recall - 0.002,
        "recall {:.2} % against ray-cast {:.2} %",
        pct(checked.recall),
        pct(ray.recall)
    );
}
