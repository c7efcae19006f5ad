//! Known answers for contours of thin, distant parts (the [F05] Table 1 train's axles and
//! wheel faces): both contours of a part thinner than the fallback grid are drawn, and the
//! corrector never takes a point of a planar face for a silhouette point.

mod common;

use common::blob;
use glam::{DVec2, DVec3};
use nib_field::model::*;
use nib_render::feature_lines::{Straddle, StraddleMode};
use nib_render::raycast::MarchConfig;
use nib_render::silhouette::{self, End, SilhouetteConfig};
use nib_render::{reference, RenderConfig, Renderer, Scene};

/// The running gear of the train's twelfth car (four axles, BlobTree segments of iso radius
/// 0.04·k ≈ 0.018 with k = √(1 − 0.5^⅓), each between two wheels, a ring unioned with a disc)
/// seen by the train camera, where an axle is ~1.3 px thick and the wheels ~6 px across; a
/// large blob takes nearly all the particles.
fn gear_scene(thin_px: f64) -> Scene {
    let mut kids = vec![blob(Skeleton::Segment(DVec3::new(-0.9, 0.4, 0.0), DVec3::new(-0.2, 0.4, 0.0)), 0.42)];
    for wi in 0..4 {
        let wx = CAR_X - 0.44 + wi as f64 * 0.2915;
        for side in [-0.24, 0.24] {
            let c = DVec3::new(wx, 0.08, side);
            let ring = blob(Skeleton::Ring { center: c, normal: DVec3::Z, radius: 0.09 }, 0.06);
            let disc = blob(Skeleton::Disc { center: c, normal: DVec3::Z, radius: 0.05 }, 0.05);
            kids.push(Node::op(Op::Union, vec![ring, disc], Family::Blob));
        }
        kids.push(blob(Skeleton::Segment(DVec3::new(wx, 0.08, -0.24), DVec3::new(wx, 0.08, 0.24)), 0.04));
    }
    let mut config = RenderConfig::default();
    config.silhouette.thin_px = thin_px;
    // No particles: whether a particle lands on an axle is luck (with 3000 particles, seeds 1
    // to 5 gave 79–97 % recall without thin-part seeds), so the contours come from the
    // fallback scan and the thin-part seeds alone.
    config.particles.count = 0;
    common::scene(Node::op(Op::Union, kids, Family::Blob), common::train_view(), config, 15)
}

/// The twelfth car's centre, x.
const CAR_X: f64 = 0.8 + 11.0 * 1.25;

/// Recall of the reference contour points within 40 px of the gear's centre (1 px tolerance,
/// reference at 2×), with the frame's thin-part chain count.
fn gear_recall(thin_px: f64) -> (f64, usize) {
    let sc = gear_scene(thin_px);
    let (cam, model) = (sc.camera, sc.model.clone());
    let (d, st) = Renderer::new(sc).frame(&cam);
    let s = nib_field::Surface::new(&*model);
    let r = reference::reference(&s, &cam, &MarchConfig::for_bounds(&s.bounds()), 2);
    let e = reference::evaluate(&r, &d, 1.0);
    let c = cam.project(DVec3::new(CAR_X, 0.08, 0.0)).px;
    let near = |p: &&DVec2| (**p - c).length() < 40.0;
    let refs = r.contours.iter().filter(near).count();
    let missed = e.missed.iter().filter(near).count();
    assert!(refs > 500, "the gear has {refs} reference points");
    (1.0 - missed as f64 / refs as f64, st.silhouette.thin_chains)
}

/// The scan's 4 px grid seeds at most one contour of an axle, and before the facing-aware
/// coverage test it took the other for it: 84.7 % of the gear's reference points were drawn
/// then (with 3000 particles). Now, without particles, 93.8 % without thin-part seeds and
/// 98.7 % with them.
#[test]
fn regression_both_contours_of_thin_axles_are_drawn() {
    let (with, chains) = gear_recall(SilhouetteConfig::default().thin_px);
    let (without, _) = gear_recall(0.0);
    assert!(chains > 0, "no chain traced from a thin-part seed");
    assert!(with >= 0.97, "gear recall {:.1} % with thin-part seeds", 100.0 * with);
    // The fixture still shows the case: without them some axles' second contours are missed.
    assert!(without < with - 0.03, "gear recall {:.1} % without thin-part seeds", 100.0 * without);
}

/// The locomotive's running gear: four driving wheels (a BlobTree disc, whose field depends
/// only on the distance to the disc's plane over its faces, in a ring), hubs, axles and two
/// coupling rods, beside the boiler, seen by the train camera. Newton's step on `φ = 0,
/// ∇φ·w = 0` is rank one on a flat face (`Hφ·w ∥ ∇φ`): it fixes φ and stalls. Before the fix
/// the corrector returned such points for two fallback seeds, and two "silhouettes" were drawn
/// straight across the rear wheels' faces (n·V ≈ −0.8 at every point).
#[test]
fn regression_no_silhouette_on_a_planar_face() {
    let v = DVec3::new;
    let mut kids = vec![blob(Skeleton::Segment(v(-0.9, 0.4, 0.0), v(-0.2, 0.4, 0.0)), 0.42)];
    for wx in [-0.75, -0.4] {
        for side in [-0.3f64, 0.3] {
            let c = v(wx, 0.16, side);
            let ring = blob(Skeleton::Ring { center: c, normal: DVec3::Z, radius: 0.15 }, 0.08);
            let disc = blob(Skeleton::Disc { center: c, normal: DVec3::Z, radius: 0.12 }, 0.05);
            kids.push(Node::op(Op::Union, vec![ring, disc], Family::Blob));
            kids.push(blob(Skeleton::Point(v(wx, 0.16, side * 1.12)), 0.07));
        }
        kids.push(blob(Skeleton::Segment(v(wx, 0.16, -0.3), v(wx, 0.16, 0.3)), 0.04));
    }
    for side in [-0.36, 0.36] {
        kids.push(blob(Skeleton::Segment(v(-0.75, 0.2, side), v(-0.4, 0.2, side)), 0.05));
    }
    let model = Model::new(Node::op(Op::Union, kids, Family::Blob), Family::Blob, None);
    let s = nib_field::Surface::new(&model);
    let cam = common::train_view();
    let cfg = RenderConfig::default();
    let march = MarchConfig::for_bounds(&s.bounds());
    let parts = nib_render::particles::Particles::init(&s, &cam, &cfg.particles, &march, 15);
    let st = Straddle::new(&s, StraddleMode::Tree, 30.0);
    let (chains, stats, _) =
        silhouette::trace_silhouettes_with(&s, &st, &cam, &cfg.silhouette, &march, &parts.pos, true);
    assert!(stats.fallback_chains > 0 && chains.len() > 10, "{stats:?}");
    let size = s.bounds().diagonal();
    let mut checked = 0;
    for c in &chains {
        let n = c.points.len();
        for (i, &p) in c.points.iter().enumerate() {
            let l = s.local(p);
            let g = l.grad.length();
            assert!(l.phi.abs() / g < 1e-7 * size, "point {p:?} off the surface");
            // A chain that ends on a crease ends on the crease point, a corner of two pieces
            // (kept inside a chain by linking, where it straddles a neighbour).
            let end = (i == 0 && c.ends[0] == End::Junction) || (i + 1 == n && c.ends[1] == End::Junction);
            let crease = end
                || [i.checked_sub(1), (i + 1 < n).then_some(i + 1)]
                    .into_iter()
                    .flatten()
                    .any(|j| st.straddles(c.points[j], p));
            if !crease {
                let nv = (l.grad / g).dot(cam.view_vec(p).normalize());
                assert!(nv.abs() < 1e-6, "point {p:?} of a {:?} chain: n·V = {nv:.2e}", c.seeding);
                checked += 1;
            }
        }
    }
    assert!(checked > 200, "{checked} points checked");
}
