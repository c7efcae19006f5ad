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
    // Nothing hidden, no feature lines: the shares read +0 (`nib eval --json` had printed -0.0).
    assert!(e.hidden_ink == 0.0 && e.hidden_ink.is_sign_positive(), "hidden ink {:?}", e.hidden_ink);
    assert!(e.hidden_feature_ink.is_sign_positive() && e.hidden_feature_px.is_sign_positive());
}

/// A feature line drawn visible behind a sphere is hidden feature ink, one in front of it is
/// not; the silhouette figures do not see either.
#[test]
fn feature_lines_behind_the_solid_are_hidden_feature_ink() {
    use nib_render::drawing::{Drawing, Stroke, StrokeClass};
    let (model, cam) = unit_sphere_from_5();
    // Closed circles about the view axis at depth `z`, drawn visible.
    let circle = |r: f64, z: f64| {
        let points3: Vec<DVec3> = (0..200)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 200.0;
                DVec3::new(r * a.cos(), r * a.sin(), z)
            })
            .collect();
        Stroke {
            class: Some(StrokeClass::Feature),
            points: points3.iter().map(|&x| cam.project(x).px).collect(),
            visible: vec![true; points3.len()],
            points3,
            closed: true,
            ..Stroke::default()
        }
    };
    let length =
        |s: &Stroke| (0..s.points.len()).map(|i| s.points[i].distance(s.points[(i + 1) % s.points.len()])).sum::<f64>();
    let s = nib_field::Surface::new(&model);
    let r = reference::reference(&s, &cam, &MarchConfig::for_bounds(&s.bounds()), 2);
    // Behind the sphere's front (its surface is at z ≈ 0.87 over this circle), in front of it.
    let (behind, front) = (circle(0.5, -0.2), circle(0.3, 1.2));
    let (lb, lf) = (length(&behind), length(&front));
    let d = Drawing { camera: Some(cam), strokes: vec![behind, front] };
    let e = reference::evaluate(&r, &d, 1.0);
    assert!((e.feature_px - (lb + lf)).abs() < 0.01 * (lb + lf), "{e:?}");
    assert!((e.hidden_feature_px - lb).abs() < 0.02 * lb, "the circle behind: {lb} px; {e:?}");
    assert!((e.hidden_feature_ink - lb / (lb + lf)).abs() < 0.02, "{e:?}");
    assert_eq!((e.hidden_ink, e.drawn_px), (0.0, 0.0), "no silhouettes drawn");
    assert!(e.drawn_px.is_sign_positive(), "+0 px drawn, not -0");
    assert!(e.hidden.len() as f64 > 3.0 * lb, "diff-image samples every 1/4 px: {}", e.hidden.len());
    // No strokes at all: every length reads +0.
    let e = reference::evaluate(&r, &Drawing { camera: Some(cam), strokes: vec![] }, 1.0);
    assert!(e.drawn_px.is_sign_positive() && e.feature_px.is_sign_positive(), "{e:?}");
    assert_eq!(e.recall, 0.0, "a sphere's contour with nothing drawn");
}

/// Silhouette dots (one-point silhouette strokes, the point pipeline's stippled silhouettes):
/// dots on a sphere's contour circle cover it and all lie on it; dots added off it lower the
/// precision by their share; the outline figures do not see dots at all.
#[test]
fn silhouette_dots_are_scored_against_the_contour() {
    use nib_render::drawing::{Drawing, Stroke, StrokeClass};
    let (model, cam) = unit_sphere_from_5();
    let dot = |x: DVec3| Stroke {
        class: Some(StrokeClass::Silhouette),
        points: vec![cam.project(x).px],
        visible: vec![true],
        points3: vec![x],
        ..Stroke::default()
    };
    // Seen from distance 5, the unit sphere's contour is the circle at z = 1/5 of radius √24/5.
    let (z, rho) = (0.2, (24.0f64).sqrt() / 5.0);
    let on: Vec<Stroke> = (0..2000)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 2000.0;
            dot(DVec3::new(rho * a.cos(), rho * a.sin(), z))
        })
        .collect();
    // Off the contour: dots on the disc inside it, half its radius out.
    let off: Vec<Stroke> = (0..500)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 500.0;
            dot(DVec3::new(0.5 * a.cos(), 0.5 * a.sin(), 0.75))
        })
        .collect();
    let s = nib_field::Surface::new(&model);
    let r = reference::reference(&s, &cam, &MarchConfig::for_bounds(&s.bounds()), 2);
    let d = Drawing { camera: Some(cam), strokes: on.clone() };
    let e = reference::evaluate(&r, &d, 1.0);
    assert_eq!(e.silhouette_dots, 2000);
    assert!(e.dot_recall > 0.99 && e.dot_precision == 1.0, "{e:?}");
    assert_eq!((e.recall, e.drawn_px), (0.0, 0.0), "dots are not outline ink");
    let d = Drawing { camera: Some(cam), strokes: on.into_iter().chain(off).collect() };
    let e = reference::evaluate(&r, &d, 1.0);
    assert_eq!(e.silhouette_dots, 2500);
    assert!((e.dot_precision - 0.8).abs() < 1e-12 && e.dot_recall > 0.99, "{e:?}");
}

/// The unit sphere at the origin and a 400 px camera looking at it from `z = 5`.
fn unit_sphere_from_5() -> (Model, Camera) {
    let model = Model::new(Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }), Family::Sdf, None);
    let cam = Camera {
        eye: DVec3::new(0.0, 0.0, 5.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 40.0 },
        width: 400,
        height: 400,
    };
    (model, cam)
}
