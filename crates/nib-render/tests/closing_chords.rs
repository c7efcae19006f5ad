//! Known answers for how chains close: a closed silhouette's last point lies within the loop
//! test's reach of its first *at the chain's own depth*.
//!
//! The fixture is the [F05] Table 1 train's front driving wheel seen from the train camera: a
//! hub sphere unioned with a ring and a disc, near the eye, and a large blob far down the track
//! that puts the model's centre (and its pixel scale) some five times farther away. The hub's
//! silhouette ends on the crease where it enters the disc at both ends, an arc with an ~8 px
//! gap; the loop test once measured "near the start" in steps at the model's centre, so the arc
//! was closed across the gap (a phantom chord of the wheel's hub).

mod common;

use common::blob;
use glam::DVec3;
use nib_field::model::*;
use nib_render::drawing::StrokeClass;
use nib_render::{RenderConfig, Renderer, Scene};

fn scene() -> Scene {
    let c = DVec3::new(-0.4, 0.16, 0.3);
    let z = DVec3::Z;
    let ring = blob(Skeleton::Ring { center: c, normal: z, radius: 0.15 }, 0.08);
    let disc = blob(Skeleton::Disc { center: c, normal: z, radius: 0.12 }, 0.05);
    let hub = blob(Skeleton::Point(DVec3::new(-0.4, 0.16, 0.336)), 0.07);
    let wheel = Node::op(Op::Union, vec![Node::op(Op::Union, vec![ring, disc], Family::Blob), hub], Family::Blob);
    let far = blob(Skeleton::Point(DVec3::new(14.0, 0.3, 0.0)), 0.5);
    let mut config = RenderConfig::default();
    config.particles.count = 1500;
    config.silhouette.fallback_px = 2.0;
    common::scene(Node::op(Op::Union, vec![wheel, far], Family::Blob), common::train_view(), config, 3)
}

/// Every closed silhouette stroke's closing chord (last point to first) is at most the loop
/// test's reach, 1.5 steps, or the link distance, whichever is larger (`link_px` = 3 px at the
/// default 2 px step), plus half a pixel (steps are measured in 3D at the point's depth);
/// before the fix the hub's arc closed across ~8 px, and a loop's closing chord was up to a
/// step longer (4.3 px on the wheel's ring). The wheel is still drawn: there are silhouette
/// strokes near it.
#[test]
fn regression_closed_chains_close_within_their_own_step() {
    let sc = scene();
    let cam = sc.camera;
    let cfg = sc.config.silhouette;
    let (d, _) = Renderer::new(sc).frame(&cam);
    let hub = cam.project(DVec3::new(-0.4, 0.16, 0.336)).px;
    let reach = (1.5 * cfg.step_px).max(cfg.link_px) + 0.5;
    let mut near = 0;
    for s in d.of_class(StrokeClass::Silhouette) {
        near += s.points.iter().any(|p| (*p - hub).length() < 30.0) as usize;
        if s.closed && s.points.len() > 2 {
            let chord = (s.points[0] - *s.points.last().unwrap()).length();
            assert!(chord <= reach, "a closed stroke of {} points closes across {chord:.1} px", s.points.len());
        }
    }
    assert!(near >= 2, "{near} silhouette strokes at the wheel");
}
