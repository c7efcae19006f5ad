//! Known answers for creases of small, distant parts (the [F05] Table 1 train's wheels): a
//! BlobTree ring unioned with a disc that enters its tube, a few pixels across, beside a large
//! blob that takes nearly all the particles.

use glam::DVec3;
use nib_field::model::*;
use nib_render::silhouette::Chain;
use nib_render::{Camera, Projection, RenderConfig, Renderer, Scene, StrokeClass};
use std::sync::Arc;

const RING_R: f64 = 0.09;
const RING_INFL: f64 = 0.06;
const DISC_R: f64 = 0.05;
const DISC_INFL: f64 = 0.05;

fn blob(skeleton: Skeleton, radius: f64) -> Node {
    Node::Blob(BlobPrim { skeleton, radius, strength: 1.0, falloff: Falloff::Wyvill })
}

/// The wheel of the train (ring ∪ disc, axis z, centre at the origin) and a large blob below
/// and behind it that takes nearly all the particles.
fn wheel_scene(image_seeds: bool) -> Scene {
    let (c, z) = (DVec3::ZERO, DVec3::Z);
    let ring = blob(Skeleton::Ring { center: c, normal: z, radius: RING_R }, RING_INFL);
    let disc = blob(Skeleton::Disc { center: c, normal: z, radius: DISC_R }, DISC_INFL);
    let wheel = Node::op(Op::Union, vec![ring, disc], Family::Blob);
    let big = blob(Skeleton::Point(DVec3::new(0.0, -1.6, -2.5)), 2.0);
    let model = Model::new(Node::op(Op::Union, vec![big, wheel], Family::Blob), Family::Blob, None);
    let camera = Camera {
        eye: DVec3::new(0.8, 0.6, 11.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 35.0 },
        width: 400,
        height: 300,
    };
    let mut config = RenderConfig::default();
    config.features.image_seeds = image_seeds;
    config.particles.count = 1500;
    let nodes = model.root().count();
    Scene { model: Arc::new(model), camera, lights: vec![], config, seed: 3, nodes }
}

/// The front junction circle where the disc's rim enters the ring's tube: on both iso-surfaces
/// `d_ring = R_ring·k`, `d_disc = R_disc·k` (`k = √(1 − 0.5^⅓)`, Wyvill falloff at iso 0.5), in
/// the (ρ, z) half-plane `(ρ − 0.09)² + z² = (0.06k)²`, `(ρ − 0.05)² + z² = (0.05k)²`.
fn front_circle() -> (f64, f64) {
    let k2 = 1.0 - 0.5f64.powf(1.0 / 3.0);
    let (a, b) = (RING_R, DISC_R);
    // Subtracting the two circle equations leaves a linear equation in ρ.
    let rho = (a * a - b * b - k2 * (RING_INFL * RING_INFL - DISC_INFL * DISC_INFL)) / (2.0 * (a - b));
    let z = (k2 * DISC_INFL * DISC_INFL - (rho - b) * (rho - b)).sqrt();
    (rho, z)
}

/// Fraction of the front junction circle (in 1° bins) covered by chain segments whose ends lie
/// within `tol` of it.
fn front_coverage(chains: &[Chain], tol: f64) -> f64 {
    let (rho, z0) = front_circle();
    let dist = |p: DVec3| (((p.x * p.x + p.y * p.y).sqrt() - rho).powi(2) + (p.z - z0).powi(2)).sqrt();
    let mut bins = [false; 360];
    for c in chains {
        let n = c.points.len();
        let segs = if c.closed { n } else { n.saturating_sub(1) };
        for i in 0..segs {
            let (a, b) = (c.points[i], c.points[(i + 1) % n]);
            if dist(a) > tol || dist(b) > tol {
                continue;
            }
            // Chords a few degrees long: sample each finer than the 1° bins.
            for k in 0..=64 {
                let p = a.lerp(b, k as f64 / 64.0);
                let a = p.y.atan2(p.x).rem_euclid(std::f64::consts::TAU);
                bins[(a.to_degrees() as usize).min(359)] = true;
            }
        }
    }
    bins.iter().filter(|&&b| b).count() as f64 / 360.0
}

fn feature_chains(image_seeds: bool) -> (Vec<Chain>, nib_render::feature_lines::FeatureStats) {
    let sc = wheel_scene(image_seeds);
    let cam = sc.camera;
    let (d, st) = Renderer::new(sc).frame(&cam);
    let chains = d
        .strokes
        .iter()
        .filter(|s| s.class() == StrokeClass::Feature)
        .map(|s| Chain {
            points: s.points3.clone(),
            closed: s.closed,
            ends: [nib_render::silhouette::End::Loop; 2],
            seeding: nib_render::silhouette::Seeding::Fallback,
        })
        .collect();
    (chains, st.features)
}

/// The train's distant wheels lost their front junction circle: the back one, 1.5 px away and
/// traced first, made every start pair on the front one look "already traced" (0 % of it
/// traced before the facing test of the feature grid). The scan's crease pairs must also see it.
#[test]
fn regression_distant_wheel_front_crease_is_traced() {
    // The wheel is ~11 px across; its tube 2 px thick. Tolerance: a tenth of the tube radius.
    let tol = 0.1 * RING_INFL * (1.0 - 0.5f64.powf(1.0 / 3.0)).sqrt();
    let (chains, st) = feature_chains(true);
    let cov = front_coverage(&chains, tol);
    assert!(st.image_pairs > 0, "the scan saw no straddling neighbours: {st:?}");
    assert!(cov >= 0.98, "{:.1} % of the front junction circle traced ({st:?})", 100.0 * cov);
}

#[test]
fn distant_wheel_crease_is_deterministic() {
    let (a, _) = feature_chains(true);
    let (b, _) = feature_chains(true);
    let pa: Vec<Vec<DVec3>> = a.iter().map(|c| c.points.clone()).collect();
    let pb: Vec<Vec<DVec3>> = b.iter().map(|c| c.points.clone()).collect();
    assert_eq!(pa, pb);
}

#[test]
fn without_image_seeds_the_scan_reports_no_pairs() {
    let (_, st) = feature_chains(false);
    assert_eq!((st.image_pairs, st.image_chains), (0, 0));
}

fn seg(a: [f64; 3], b: [f64; 3], r: f64) -> Node {
    blob(Skeleton::Segment(DVec3::from(a), DVec3::from(b)), r)
}

/// The train's boiler crease: a blob cylinder (the boiler) unioned with a blended slab (the
/// locomotive's car body) whose top it cuts in two straight lines along x. The walk lost it
/// six times on this view (the crease point lay almost on one side point, and the other side
/// point was then placed under the wrong piece) and left it in five pieces.
#[test]
fn regression_boiler_crease_is_traced_without_losing_it() {
    let mut parts = vec![];
    for k in 0..4 {
        let y = 0.15 + k as f64 * 0.09;
        for z in [-0.18, 0.18] {
            parts.push(seg([-0.95, y, z], [0.05, y, z], 0.16));
        }
    }
    let body = Node::op(Op::Blend, parts, Family::Blob);
    let boiler = seg([-0.9, 0.4, 0.0], [-0.2, 0.4, 0.0], 0.42);
    let pieces = [Model::new(boiler.clone(), Family::Blob, None), Model::new(body.clone(), Family::Blob, None)];
    let model = Model::new(Node::op(Op::Union, vec![boiler, body], Family::Blob), Family::Blob, None);
    let camera = Camera {
        eye: DVec3::new(-2.6, 1.9, 4.2),
        target: DVec3::new(-0.45, 0.4, 0.0),
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 20.0 },
        width: 800,
        height: 600,
    };
    let size = nib_field::Field::bounds(&model).diagonal();
    let nodes = model.root().count();
    let sc = Scene { model: Arc::new(model), camera, lights: vec![], config: RenderConfig::default(), seed: 15, nodes };
    let (d, st) = Renderer::new(sc).frame(&camera);
    assert_eq!(st.features.lost, 0, "{:?}", st.features);
    // Every feature point lies on both pieces' surfaces; the upper crease on the camera side
    // (z > 0, y > 0.45) covers x ∈ [-0.8, -0.3] (where both are straight along x) in 1 % bins.
    let surf: Vec<nib_field::Surface> = pieces.iter().map(|m| nib_field::Surface::new(m)).collect();
    let mut bins = [false; 100];
    for s in d.strokes.iter().filter(|s| s.class() == StrokeClass::Feature) {
        for w in s.points3.windows(2) {
            for p in w {
                for (k, sf) in surf.iter().enumerate() {
                    let l = sf.local(*p);
                    let dist = l.phi.abs() / l.grad.length();
                    assert!(dist < 1e-4 * size, "point {p:?} is {dist:.2e} off piece {k}");
                }
            }
            if w[0].z > 0.0 && w[0].y > 0.45 {
                let (a, b) = (w[0].x.min(w[1].x), w[0].x.max(w[1].x));
                for (i, bin) in bins.iter_mut().enumerate() {
                    let x = -0.8 + 0.5 * (i as f64 + 0.5) / 100.0;
                    *bin |= x >= a && x <= b;
                }
            }
        }
    }
    let cov = bins.iter().filter(|&&b| b).count();
    assert!(cov >= 98, "{cov} % of the upper boiler crease traced");
}
