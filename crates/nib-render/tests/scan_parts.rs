//! Known answers for an orbit sharing its fallback scan: the parts of a scan together find
//! exactly the seeds of the whole scan, and a contour only the scan finds is drawn in every
//! frame of an orbit once a frame has found it.

use glam::DVec3;
use nib_field::model::*;
use nib_field::Surface;
use nib_render::raycast::MarchConfig;
use nib_render::silhouette::{fallback_scan_part, Chain, End, ScanPart, Seeding};
use nib_render::{render, Camera, Projection, RenderConfig, Renderer, Scene, StrokeClass};
use std::sync::Arc;

/// A Wyvill point blob of support `big_r`, and the radius of its iso-sphere (f = 0.5).
fn blob_sphere(c: DVec3, big_r: f64) -> (Node, f64) {
    let r = big_r * (1.0 - 0.5f64.powf(1.0 / 3.0)).sqrt();
    let n =
        Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius: big_r, strength: 1.0, falloff: Falloff::Wyvill });
    (n, r)
}

/// Two large spheres and a small one above and beside them (centre, iso radius).
fn scene_model() -> (Model, DVec3, f64) {
    let (a, _) = blob_sphere(DVec3::new(-1.6, 0.0, 0.0), 1.2);
    let (b, _) = blob_sphere(DVec3::new(1.6, 0.0, 0.0), 1.2);
    let c = DVec3::new(0.1, 0.9, 0.3);
    let (small, r) = blob_sphere(c, 0.2);
    (Model::new(Node::op(Op::Blend, vec![a, b, small], Family::Blob), Family::Blob, None), c, r)
}

fn cam() -> Camera {
    Camera {
        eye: DVec3::new(0.0, 0.0, 7.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 30.0 },
        width: 480,
        height: 300,
    }
}

fn sorted_bits(v: &[DVec3]) -> Vec<[u64; 3]> {
    let mut b: Vec<[u64; 3]> = v.iter().map(|x| x.to_array().map(f64::to_bits)).collect();
    b.sort_unstable();
    b
}

#[test]
fn the_parts_of_a_scan_find_the_seeds_of_the_whole_scan() {
    let (m, _, _) = scene_model();
    let s = Surface::new(&m);
    let march = MarchConfig::for_bounds(&s.bounds());
    let c = cam();
    // Chains of the left sphere only (a render without the fallback), so some transitions are
    // covered and the others seed.
    let mut config = RenderConfig::default();
    config.particles.count = 1500;
    config.silhouette.fallback_px = 0.0;
    let sc = Scene { model: Arc::new(m.clone()), camera: c, lights: vec![], config, seed: 5, nodes: 5 };
    let (drawing, _) = render(&sc);
    let left: Vec<Chain> = drawing
        .of_class(StrokeClass::Silhouette)
        .filter(|st| st.points3[0].x < -0.5)
        .map(|st| Chain {
            points: st.points3.clone(),
            closed: st.closed,
            ends: [End::Loop; 2],
            seeding: Seeding::Particle,
        })
        .collect();
    assert!(!left.is_empty(), "the left sphere's contour is traced");
    for traced in [vec![], left] {
        let whole = fallback_scan_part(&s, &c, &march, 4.0, &traced, None, ScanPart::ALL);
        assert!(!whole.seeds.is_empty());
        for of in [2, 3, 4] {
            let parts: Vec<_> = (0..of)
                .map(|index| fallback_scan_part(&s, &c, &march, 4.0, &traced, None, ScanPart { index, of }))
                .collect();
            let seeds: Vec<DVec3> = parts.iter().flat_map(|p| p.seeds.iter().copied()).collect();
            assert_eq!(sorted_bits(&seeds), sorted_bits(&whole.seeds), "{of} parts, {} chains", traced.len());
            let covered: usize = parts.iter().map(|p| p.covered).sum();
            assert_eq!(covered, whole.covered, "{of} parts: the same pairs are explained");
            // Each part alone scans less than the whole.
            assert!(parts.iter().all(|p| p.seeds.len() < whole.seeds.len()), "{of} parts");
        }
    }
}

/// Image length of the silhouette strokes whose points lie on the small sphere.
fn small_contour_px(drawing: &nib_render::Drawing, c: DVec3, r: f64) -> f64 {
    drawing
        .of_class(StrokeClass::Silhouette)
        .map(|st| {
            let n = st.points.len();
            let segs = if st.closed { n } else { n.saturating_sub(1) };
            (0..segs)
                .filter(|&i| {
                    let on = |x: DVec3| ((x - c).length() - r).abs() < 1e-3 * r;
                    on(st.points3[i]) && on(st.points3[(i + 1) % n])
                })
                .map(|i| (st.points[(i + 1) % n] - st.points[i]).length())
                .sum::<f64>()
        })
        .sum()
}

#[test]
fn an_orbit_keeps_a_contour_only_the_scan_found() {
    let (m, c, r) = scene_model();
    let mut config = RenderConfig::default();
    config.particles.count = 200;
    config.silhouette.fallback_frames = 4;
    config.features.enabled = false;
    let cam0 = cam();
    let sc = Scene { model: Arc::new(m), camera: cam0, lights: vec![], config, seed: 3, nodes: 5 };
    // The small sphere's contour is a circle of radius ρ = r·√(d² − r²)/d facing the eye (d the
    // eye's distance to the centre); its image is 2πρ long over the world size of a pixel at the
    // circle's centre (near the image centre, where perspective hardly stretches it).
    let expected = |cam: &Camera| {
        let d = (c - cam.eye).length();
        let rho = r * (d * d - r * r).sqrt() / d;
        let centre = cam.eye + (c - cam.eye) * ((d * d - r * r) / (d * d));
        std::f64::consts::TAU * rho / cam.world_per_px(centre)
    };
    // Without the fallback the particles miss it (what makes the test mean something).
    let mut no_scan = sc.clone();
    no_scan.config.silhouette.fallback_px = 0.0;
    let mut rn = Renderer::new(no_scan);
    let mut r_all = Renderer::new(sc.clone());
    let mut every = sc.clone();
    every.config.silhouette.fallback_frames = 1;
    let mut r_every = Renderer::new(every);
    let mut missed_by_particles = 0;
    for f in 0..10 {
        let cam = cam0.orbit((3.0 * f as f64).to_radians());
        let want = expected(&cam);
        let (d_shared, st) = r_all.frame(&cam);
        let (d_every, _) = r_every.frame(&cam);
        let (d_none, _) = rn.frame(&cam);
        let (shared, full, none) =
            (small_contour_px(&d_shared, c, r), small_contour_px(&d_every, c, r), small_contour_px(&d_none, c, r));
        if none < 0.5 * want {
            missed_by_particles += 1;
        }
        assert!(full > 0.98 * want && full < 1.05 * want, "frame {f}: full scan draws {full:.1} of {want:.1} px");
        assert!(
            shared > 0.98 * want && shared < 1.05 * want,
            "frame {f}: shared scan draws {shared:.1} of {want:.1} px"
        );
        if f > 0 {
            assert!(st.silhouette.carried_seeds > 0, "frame {f} seeds from the frame before");
        }
    }
    assert!(missed_by_particles >= 5, "particles alone miss the small contour in most frames ({missed_by_particles})");
}
