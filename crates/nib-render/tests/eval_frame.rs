//! `nib eval` scores only what lies inside the image: a sphere half out of frame has its
//! drawn contour outside the image (strokes are not clipped), where the reference has none.

use glam::DVec3;
use nib_field::model::*;
use nib_render::raycast::MarchConfig;
use nib_render::{reference, Camera, Projection, RenderConfig, Renderer, Scene};
use std::sync::Arc;

#[test]
fn ink_outside_the_image_is_not_scored() {
    let model = Model::new(Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }), Family::Sdf, None);
    // The target is off to the side: the sphere's centre projects near the image's left edge.
    let cam = Camera {
        eye: DVec3::new(0.0, 0.0, 5.0),
        target: DVec3::new(0.9, 0.0, 0.0),
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 40.0 },
        width: 400,
        height: 400,
    };
    let scene = Scene {
        model: Arc::new(model),
        camera: cam,
        lights: vec![],
        config: RenderConfig::default(),
        seed: 1,
        nodes: 1,
    };
    let (d, _) = Renderer::new(scene.clone()).frame(&cam);
    let outside = d
        .strokes
        .iter()
        .flat_map(|s| s.points.iter().zip(&s.visible))
        .filter(|(p, &v)| v && (p.x < 0.0 || p.x > 400.0))
        .count();
    assert!(outside > 50, "the fixture draws {outside} contour points outside the image");
    let s = nib_field::Surface::new(&*scene.model);
    let r = reference::reference(&s, &cam, &MarchConfig::for_bounds(&s.bounds()), 2);
    let e = reference::evaluate(&r, &d, 1.0);
    assert!(e.recall > 0.99 && e.precision > 0.99, "recall {} precision {}", e.recall, e.precision);
}
