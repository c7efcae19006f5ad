//! Orbit frames with `prune_hidden_px` end their walks where the frames before found the
//! contour deep in hidden territory ([`nib_render::hidden_stretches`]): on a sphere seen partly
//! behind a larger one, the hidden arc of its contour is traced less, and the visible ink is
//! the same as tracing every hidden contour in full.

use glam::DVec3;
use nib_field::model::*;
use nib_render::{Camera, Drawing, Projection, RenderConfig, Renderer, Scene, StrokeClass};
use std::sync::Arc;

fn visible_px(d: &Drawing) -> f64 {
    d.of_class(StrokeClass::Silhouette).map(|s| s.length_px(true)).sum()
}

fn traced_points(d: &Drawing) -> usize {
    d.of_class(StrokeClass::Silhouette).map(|s| s.points.len()).sum()
}

#[test]
fn pruned_orbit_frames_draw_the_same_visible_contours() {
    let kids = vec![
        Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }),
        Node::Sdf(SdfPrim::Sphere { center: DVec3::new(1.1, 0.0, -3.0), radius: 1.2 }),
    ];
    let model = Model::new(Node::op(Op::Union, kids, Family::Sdf), Family::Sdf, None);
    let cam0 = Camera {
        eye: DVec3::new(0.0, 0.3, 9.0),
        target: DVec3::new(0.5, 0.0, -1.5),
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 40.0 },
        width: 600,
        height: 600,
    };
    let mut config = RenderConfig::default();
    config.features.enabled = false;
    let full = Scene { model: Arc::new(model), camera: cam0, lights: vec![], config, seed: 2, nodes: 3 };
    let mut pruned = full.clone();
    pruned.config.silhouette.prune_hidden_px = 24.0;
    let (mut a, mut b) = (Renderer::new(full), Renderer::new(pruned));
    let (mut ends, mut fewer) = (0, 0);
    for f in 0..8 {
        let cam = cam0.orbit((2.0 * f as f64).to_radians());
        let (da, _) = a.frame(&cam);
        let (db, sb) = b.frame(&cam);
        let (va, vb) = (visible_px(&da), visible_px(&db));
        assert!(va > 500.0, "frame {f}: {va:.1} px of visible contour");
        assert!((vb - va).abs() <= 0.005 * va, "frame {f}: {vb:.1} px visible with pruning, {va:.1} px without");
        if f == 0 {
            // A single view (or an orbit's first frame) always traces in full.
            assert_eq!(sb.silhouette.hidden_ends, 0);
            assert_eq!(traced_points(&da), traced_points(&db));
        }
        ends += sb.silhouette.hidden_ends;
        fewer += (traced_points(&db) + 20 < traced_points(&da)) as usize;
    }
    // What makes the test mean something: the later frames did prune. (Not every frame: the
    // contour slides over the back sphere by about 3 px a frame, so a stretch remembered two
    // frames ago no longer matches within 1.5 steps and is traced again; here 4 frames of 7
    // traced 45–80 points fewer of 553.)
    assert!(ends > 0 && fewer >= 3, "{ends} walks ended on remembered stretches; {fewer} frames traced fewer points");
}
