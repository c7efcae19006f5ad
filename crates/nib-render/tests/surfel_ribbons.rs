//! Known answer for surfel hidden-line removal next to an outline ([F05] §9.1): a sphere whose
//! whole contour lies a few pixels inside the outline of a nearer sphere is hidden everywhere,
//! and the nearer sphere's contour is visible everywhere.
//!
//! The discs are sunk behind the surface by their sagitta, which shifts their image inwards at a
//! contour and leaves a band inside every outline without discs; the far contour runs inside
//! that band. The contour ribbons close it: with them 3 of 502 far contour points were drawn,
//! without them 396 of 786. (Within one pixel of an outline the 3×3 test keeps hidden lines
//! visible by design, so the far contour is placed 2 px inside.)

use glam::DVec3;
use nib_field::model::*;
use nib_render::drawing::StrokeClass;
use nib_render::{Camera, HiddenLines, Projection, RenderConfig, Renderer, Scene};
use std::sync::Arc;

const EYE: f64 = 6.0;
const FAR_Z: f64 = -3.0;

fn camera() -> Camera {
    Camera {
        eye: DVec3::new(0.0, 0.0, EYE),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 35.0 },
        width: 600,
        height: 600,
    }
}

/// The far sphere's radius: its tangent cone is `inset_px` pixels narrower (at the image
/// centre's focal length) than the unit sphere's at the origin.
fn far_radius(inset_px: f64) -> f64 {
    let f = 300.0 / (17.5f64).to_radians().tan();
    let alpha_near = (1.0 / EYE).asin();
    let alpha_far = (alpha_near.tan() - inset_px / f).atan();
    (EYE - FAR_Z) * alpha_far.sin()
}

/// Visible contour vertices of the far sphere and of the near one, out of how many each.
fn contour_visibility(ribbons: bool) -> ((usize, usize), (usize, usize)) {
    let far = far_radius(2.0);
    let kids = vec![
        Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }),
        Node::Sdf(SdfPrim::Sphere { center: DVec3::new(0.0, 0.0, FAR_Z), radius: far }),
    ];
    let model = Model::new(Node::op(Op::Union, kids, Family::Sdf), Family::Sdf, None);
    let mut config = RenderConfig { hidden: HiddenLines::Surfel, ..Default::default() };
    config.surfels.contour_ribbons = ribbons;
    // Few particles: large discs, so a wide band (about 3 px) without ribbons.
    config.particles.count = 400;
    let nodes = model.root().count();
    let cam = camera();
    let scene = Scene { model: Arc::new(model), camera: cam, lights: vec![], config, seed: 3, nodes };
    let (d, _) = Renderer::new(scene).frame(&cam);
    let (mut far_seen, mut far_all, mut near_seen, mut near_all) = (0, 0, 0, 0);
    for st in d.strokes.iter().filter(|s| s.class() == StrokeClass::Silhouette) {
        for (p, &v) in st.points3.iter().zip(&st.visible) {
            // (Crossing points inserted at visibility changes are chord midpoints, off the
            // sphere by the chord's sagitta.)
            if (p.length() - 1.0).abs() < 1e-3 {
                near_all += 1;
                near_seen += usize::from(v);
            } else {
                assert!(((*p - DVec3::new(0.0, 0.0, FAR_Z)).length() - far).abs() < 1e-3, "stray point {p}");
                far_all += 1;
                far_seen += usize::from(v);
            }
        }
    }
    ((far_seen, far_all), (near_seen, near_all))
}

#[test]
fn a_contour_just_inside_an_outline_is_hidden() {
    let ((far_seen, far_all), (near_seen, near_all)) = contour_visibility(true);
    assert!(far_all > 200 && near_all > 200, "contours traced: far {far_all}, near {near_all}");
    assert!(far_seen * 100 <= far_all, "{far_seen} of {far_all} far contour points drawn through the near sphere");
    assert_eq!(near_seen, near_all, "the near sphere's own contour is hidden at some points");
}

/// The fixture shows the case: without the ribbons the far contour shows through the band.
#[test]
fn without_ribbons_the_band_leaks() {
    let ((far_seen, far_all), (near_seen, near_all)) = contour_visibility(false);
    assert!(far_seen * 4 >= far_all, "only {far_seen} of {far_all} far contour points leak without ribbons");
    assert_eq!(near_seen, near_all);
}
