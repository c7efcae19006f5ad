//! Orbit frames with `prune_hidden_px` end their walks where the frames before found the
//! contour deep in hidden territory ([`nib_render::hidden_stretches`]): on a sphere seen partly
//! behind a larger one, the hidden arc of its contour is traced less, and the visible ink is
//! the same as tracing every hidden contour in full.

use glam::DVec3;
use nib_field::model::*;
use nib_render::{Camera, Drawing, HiddenLines, Projection, RenderConfig, Renderer, Scene, StrokeClass};
use std::sync::Arc;

fn visible_px(d: &Drawing) -> f64 {
    d.of_class(StrokeClass::Silhouette).map(|s| s.length_px(true)).sum()
}

fn traced_points(d: &Drawing) -> usize {
    d.of_class(StrokeClass::Silhouette).map(|s| s.points.len()).sum()
}

/// Per frame of an orbit (`deg` a frame): visible silhouette px without and with pruning at
/// `margin_px`, traced points without and with, and the pruned frame's stats.
fn orbit(margin_px: f64, deg: f64) -> Vec<(f64, f64, usize, usize, nib_render::silhouette::SilhouetteStats)> {
    orbit_with(margin_px, deg, HiddenLines::RayCast)
}

/// [`orbit`] with hidden lines removed by `hidden`.
fn orbit_with(
    margin_px: f64,
    deg: f64,
    hidden: HiddenLines,
) -> Vec<(f64, f64, usize, usize, nib_render::silhouette::SilhouetteStats)> {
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
    config.hidden = hidden;
    // Visibility changes placed within 1/64 px, not the default 1/8: the two renders' walks
    // take different points, so their changes land differently within the bracket, and the
    // 0.1 px test below must see the pruning's effect, not that.
    config.visibility.refine_px = 1.0 / 32.0;
    let full = Scene { model: Arc::new(model), camera: cam0, lights: vec![], config, seed: 2, nodes: 3 };
    let mut pruned = full.clone();
    pruned.config.silhouette.prune_hidden_px = margin_px;
    let (mut a, mut b) = (Renderer::new(full), Renderer::new(pruned));
    (0..8)
        .map(|f| {
            let cam = cam0.orbit((deg * f as f64).to_radians());
            let (da, _) = a.frame(&cam);
            let (db, sb) = b.frame(&cam);
            (visible_px(&da), visible_px(&db), traced_points(&da), traced_points(&db), sb.silhouette)
        })
        .collect()
}

/// Pruned orbit frames with hidden lines removed by `hidden` draw the same visible contours as
/// frames traced in full, and the later frames did prune.
fn prunes_and_draws_the_same(hidden: HiddenLines) {
    let (mut ends, mut fewer) = (0, 0);
    for (f, (va, vb, na, nb, sb)) in orbit_with(24.0, 2.0, hidden).into_iter().enumerate() {
        assert!(va > 500.0, "{hidden:?} frame {f}: {va:.1} px of visible contour");
        assert!(
            (vb - va).abs() <= 0.005 * va,
            "{hidden:?} frame {f}: {vb:.1} px visible with pruning, {va:.1} px without"
        );
        if f == 0 {
            // A single view (or an orbit's first frame) always traces in full.
            assert_eq!(sb.hidden_ends, 0);
            assert_eq!(na, nb);
        }
        ends += sb.hidden_ends;
        fewer += (nb + 20 < na) as usize;
    }
    // What makes the test mean something: the later frames did prune. (Not every frame: the
    // contour slides over the back sphere by about 3 px a frame, so a stretch remembered two
    // frames ago no longer matches within 1.5 steps and is traced again; here 4 frames of 7
    // traced 45–80 points fewer of 553.)
    assert!(
        ends > 0 && fewer >= 3,
        "{hidden:?}: {ends} walks ended on remembered stretches; {fewer} frames traced fewer points"
    );
}

#[test]
fn pruned_orbit_frames_draw_the_same_visible_contours() {
    prunes_and_draws_the_same(HiddenLines::RayCast);
}

#[test]
fn pruned_surfel_orbit_frames_draw_the_same_visible_contours() {
    // The memory is fed the surfel buffer's answers as it is the rays'.
    prunes_and_draws_the_same(HiddenLines::Surfel);
}

#[test]
fn ends_found_visible_are_walked_on() {
    // A margin of 2 px at 3° a frame: the visibility changes move past the margin (the back
    // sphere comes into view), so some walks end in view, and only the check of their ends
    // keeps the visible ink whole (2 of 16 such ends here).
    let mut resumed = 0;
    for (f, (va, vb, _, _, sb)) in orbit(2.0, 3.0).into_iter().enumerate() {
        // Within 0.1 px (the walks' points differ, not the contours): without the check, frames
        // 1 and 3 lost 1.4 and 1.6 px.
        assert!((vb - va).abs() <= 0.1, "frame {f}: {vb:.3} px visible with pruning, {va:.3} px without");
        resumed += sb.hidden_resumed;
    }
    assert!(resumed > 0, "no end was found visible: the test does not exercise the check");
}
