//! Known answers for silhouettes that end on creases: the [F05] Table 1 train's distant wheel
//! (a BlobTree ring unioned with a disc that enters its tube, ~11 px across) seen from the
//! train camera's direction, beside a large blob that takes nearly all the particles. At this
//! grazing view the disc's rounded rim hides the junction where the disc enters the ring on one
//! side, so the visible outline inside the wheel is a rim silhouette a few pixels long that ends
//! on that crease at both ends; no particle or fallback ray lands on it.

mod common;

use common::blob;
use glam::{DVec2, DVec3};
use nib_field::model::*;
use nib_render::feature_lines::{self, Straddle};
use nib_render::raycast::MarchConfig;
use nib_render::silhouette::{self, Chain};
use nib_render::{reference, RenderConfig, Renderer, Scene};

fn scene(junctions: bool) -> Scene {
    let (c, z) = (DVec3::ZERO, DVec3::Z);
    let ring = blob(Skeleton::Ring { center: c, normal: z, radius: 0.09 }, 0.06);
    let disc = blob(Skeleton::Disc { center: c, normal: z, radius: 0.05 }, 0.05);
    let wheel = Node::op(Op::Union, vec![ring, disc], Family::Blob);
    let big = blob(Skeleton::Point(DVec3::new(3.0, 0.0, -3.0)), 2.0);
    // The train camera's direction to a wheel of its eighth car.
    let camera = common::train_camera(DVec3::new(-12.6, 1.82, 3.96), DVec3::ZERO);
    let mut config = RenderConfig::default();
    config.particles.count = 1500;
    config.silhouette.junctions = junctions;
    // Thin-part seeds (the far side of the ring's tube) find the rim too: off with junctions,
    // to keep the case the fixture shows.
    if !junctions {
        config.silhouette.thin_px = 0.0;
    }
    common::scene(Node::op(Op::Union, vec![big, wheel], Family::Blob), camera, config, 3)
}

/// Recall of the reference contour points within 12 px of the wheel's centre (1 px tolerance,
/// reference at 2×), and the frame's junction chain count.
fn wheel_recall(junctions: bool) -> (f64, usize) {
    let sc = scene(junctions);
    let (cam, model) = (sc.camera, sc.model.clone());
    let (d, st) = Renderer::new(sc).frame(&cam);
    let s = nib_field::Surface::new(&*model);
    let r = reference::reference(&s, &cam, &MarchConfig::for_bounds(&s.bounds()), 2);
    let e = reference::evaluate(&r, &d, 1.0);
    let c = cam.project(DVec3::ZERO).px;
    let near = |p: &&DVec2| (**p - c).length() < 12.0;
    let refs = r.contours.iter().filter(near).count();
    let missed = e.missed.iter().filter(near).count();
    assert!(refs > 50, "the wheel has {refs} reference points");
    (1.0 - missed as f64 / refs as f64, st.silhouette.junction_chains)
}

/// Before junction seeding the rim silhouette was never traced: 15 of the wheel's 92 reference
/// points were missed (84 %), all on it; with it 2 remain (98 %), a pixel from the rim's ends.
/// (Thin-part seeds, across the ring's tube from its traced contour, now find most of the rim
/// as well — 96.7 % with them alone — so "without" turns both off.)
#[test]
fn regression_distant_wheel_rim_silhouette_is_drawn() {
    let (with, chains) = wheel_recall(true);
    let (without, _) = wheel_recall(false);
    assert!(chains > 0, "no silhouette traced from a junction");
    assert!(with >= 0.97, "wheel recall {:.1} % with junction seeds", 100.0 * with);
    // The fixture still shows the case: without them the rim is missed.
    assert!(without < 0.9, "wheel recall {:.1} % without junction seeds", 100.0 * without);
}

/// The chains traced from junctions satisfy the silhouette equations (φ = 0, ∇φ·V = 0) at every
/// interior point, and end on the crease or on another chain; the result is deterministic.
#[test]
fn junction_chains_lie_on_the_silhouette() {
    let sc = scene(true);
    let cam = sc.camera;
    let s = nib_field::Surface::new(&*sc.model);
    let size = s.bounds().diagonal();
    let cfg = &sc.config;
    let march = MarchConfig::for_bounds(&s.bounds());
    let parts = nib_render::particles::Particles::init(&s, &cam, &cfg.particles, &march, sc.seed);
    let st = Straddle::new(&s, cfg.features.mode, cfg.features.angle_deg);
    let run = |cache: Option<&mut silhouette::JunctionSides>| {
        let (chains, mut stats, pairs) =
            silhouette::trace_silhouettes_with(&s, &st, &cam, &cfg.silhouette, &march, &parts.pos, true);
        let old = chains.len();
        let (features, _) = feature_lines::trace_features_seeded(
            &s,
            &cam,
            &cfg.features,
            &parts.pos,
            None,
            parts.radius,
            &[],
            &[],
            &pairs,
            None,
        );
        let all = silhouette::trace_junction_silhouettes(
            &s,
            &st,
            &cam,
            &cfg.silhouette,
            chains,
            &features,
            &mut stats,
            cache,
        );
        (all, old, stats)
    };
    let (all, old, stats) = run(None);
    assert!(stats.junction_seeds > 0 && stats.junction_chains > 0, "{stats:?}");
    assert!(all.len() > old || stats.links > 0, "no chain added: {stats:?}");
    for c in &all {
        for w in c.points.windows(3) {
            let p = w[1];
            let l = s.local(p);
            let g = l.grad.length();
            assert!(l.phi.abs() / g < 1e-7 * size, "point {p:?} off the surface");
            // Chain points are corrected to 1e-9; crease points (where a junction chain ends,
            // kept inside a chain by linking) straddle a neighbour and are skipped.
            if !st.straddles(w[0], p) && !st.straddles(p, w[2]) {
                let nv = (l.grad / g).dot(cam.view_vec(p).normalize());
                assert!(nv.abs() < 1e-6, "point {p:?}: n·V = {nv:.2e}");
            }
        }
    }
    let pts = |cs: &[Chain]| cs.iter().map(|c| c.points.clone()).collect::<Vec<_>>();
    assert_eq!(pts(&all), pts(&run(None).0));
    // Side points kept from an earlier frame in the same view give the same bits as placing
    // them afresh (`JunctionSides`): once filled, again from the filled cache.
    let mut cache = silhouette::JunctionSides::default();
    assert_eq!(pts(&all), pts(&run(Some(&mut cache)).0));
    assert_eq!(pts(&all), pts(&run(Some(&mut cache)).0));
}
