//! Known answers for an orbit sharing its fallback scan: the parts of a scan together find
//! exactly the seeds of the whole scan, and a contour only the scan finds is drawn in every
//! frame of an orbit once a frame has found it.

use glam::DVec3;
use nib_field::model::*;
use nib_field::Surface;
use nib_render::raycast::MarchConfig;
use nib_render::silhouette::{
    entry_border, fallback_scan_part, Border, Chain, End, ScanCadence, ScanPart, Seeding, STRIPE,
};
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
                .map(|index| {
                    fallback_scan_part(&s, &c, &march, 4.0, &traced, None, ScanPart { index, of, border: Border::NONE })
                })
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

#[test]
fn every_part_of_a_shared_scan_scans_the_border_bands() {
    // The left sphere crosses the image's left edge, so the scan seeds inside the band there.
    let (m, _, _) = scene_model();
    let s = Surface::new(&m);
    let march = MarchConfig::for_bounds(&s.bounds());
    let c = Camera { target: DVec3::new(1.0, 0.0, 0.0), eye: DVec3::new(1.0, 0.0, 7.0), ..cam() };
    let (px, border) = (4.0, 40.0);
    let whole = fallback_scan_part(&s, &c, &march, px, &[], None, ScanPart::ALL);
    // Seeds well inside a band: from pairs whose first ray lies in it (two rays of room).
    let x_of = |x: DVec3| c.project(x).px.x;
    let in_band = |x: DVec3| x_of(x) < border - 2.0 * px || x_of(x) > c.width as f64 - border + 2.0 * px;
    let band_seeds: Vec<DVec3> = whole.seeds.iter().copied().filter(|&x| in_band(x)).collect();
    assert!(band_seeds.len() >= 4, "the scene seeds in the left band ({})", band_seeds.len());
    for of in [2, 3, 4] {
        let parts: Vec<_> = (0..of)
            .map(|index| {
                fallback_scan_part(
                    &s,
                    &c,
                    &march,
                    px,
                    &[],
                    None,
                    ScanPart { index, of, border: Border { left: border, right: border, ..Border::NONE } },
                )
            })
            .collect();
        // Every part finds every seed of the bands, each once.
        for (index, p) in parts.iter().enumerate() {
            let mine: Vec<DVec3> = p.seeds.iter().copied().filter(|&x| in_band(x)).collect();
            assert_eq!(sorted_bits(&mine), sorted_bits(&band_seeds), "part {index} of {of}");
        }
        // Together they find the whole scan's seeds and no other; clear of the bands (two rays
        // of room again) each in one part.
        let mut union = sorted_bits(&parts.iter().flat_map(|p| p.seeds.iter().copied()).collect::<Vec<_>>());
        union.dedup();
        assert_eq!(union, sorted_bits(&whole.seeds), "{of} parts");
        let clear = |x: DVec3| x_of(x) > border + 2.0 * px && x_of(x) < c.width as f64 - border - 2.0 * px;
        let outside = |v: &[DVec3]| sorted_bits(&v.iter().copied().filter(|&x| clear(x)).collect::<Vec<_>>());
        let mut each: Vec<[u64; 3]> = parts.iter().flat_map(|p| outside(&p.seeds)).collect();
        each.sort_unstable();
        assert_eq!(each, outside(&whole.seeds), "{of} parts: outside the bands each seed in one part");
    }
}

#[test]
fn the_entry_border_holds_what_the_frame_before_did_not_see() {
    let (m, _, _) = scene_model();
    let bounds = nib_field::Field::bounds(&m);
    let prev = cam();
    let (px, cap) = (2.0, 400.0);
    for deg in [3.0f64, -3.0, 6.0] {
        let now = prev.orbit(deg.to_radians());
        let b = entry_border(&prev, &now, &bounds, px, cap);
        // An orbit turns the image sideways: one side band is wider than the other (points in
        // front of the target move the other way, so both may get one) and than the top's.
        let (enter, leave) = if b.left > b.right { (b.left, b.right) } else { (b.right, b.left) };
        assert!(enter > 2.0 * px + 1.0 && enter > leave && enter > b.top && enter > b.bottom, "{deg}°: {b:?}");
        // Every point of the box in this image outside the bands was in the frame before's
        // image; and the entering edge was not.
        let depths: Vec<f64> = bounds.corners().iter().map(|&c| now.project(c).depth).collect();
        let (d0, d1) = depths.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &d| (lo.min(d), hi.max(d)));
        let point = |q: glam::DVec2, d: f64| {
            let (o, dir) = now.ray(q);
            let along = now.project(o + dir).depth - now.project(o).depth;
            o + dir * ((d - now.project(o).depth) / along)
        };
        let at = |q: glam::DVec2, d: f64| prev.project(point(q, d)).px;
        let mut checked = 0;
        let (w, h) = (now.width as f64, now.height as f64);
        let (x0, x1, y0, y1) = (b.left + 0.5, w - b.right - 0.5, b.top + 0.5, h - b.bottom - 0.5);
        for k in 0..=20 {
            let f = k as f64 / 20.0;
            let ring = [
                (x0, y0 + f * (y1 - y0)),
                (x1, y0 + f * (y1 - y0)),
                (x0 + f * (x1 - x0), y0),
                (x0 + f * (x1 - x0), y1),
            ];
            for (x, y) in ring {
                for d in (0..=8).map(|k| d0 + (d1 - d0) * k as f64 / 8.0) {
                    if !bounds.contains(point(glam::DVec2::new(x, y), d)) {
                        continue;
                    }
                    checked += 1;
                    let p = at(glam::DVec2::new(x, y), d);
                    let seen = p.x >= -1e-6 && p.x <= w + 1e-6 && p.y >= -1e-6 && p.y <= h + 1e-6;
                    assert!(seen, "{deg}°: ({x}, {y}) at depth {d} was at {p}");
                }
            }
            let x = if b.left > b.right { 0.5 } else { w - 0.5 };
            let p = at(glam::DVec2::new(x, 0.25 * h + 0.5 * f * h), d1);
            assert!(p.x < 0.0 || p.x > w, "{deg}°: the entering edge at {x} was in view at {p}");
        }
        assert!(checked > 20, "{deg}°: {checked} points of the box checked");
        // The cap holds.
        let small = entry_border(&prev, &now, &bounds, px, 10.0);
        assert!(small.left <= 10.0 && small.right <= 10.0, "{small:?}");
    }
    // A camera that does not move brings nothing in; nor does one whose view holds the whole
    // box, however it turns.
    assert_eq!(entry_border(&prev, &prev, &bounds, px, cap), Border::NONE);
    let far = Camera { eye: DVec3::new(0.0, 0.0, 30.0), ..prev };
    for deg in [3.0f64, -6.0] {
        assert_eq!(entry_border(&far, &far.orbit(deg.to_radians()), &bounds, px, cap), Border::NONE, "{deg}°");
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

/// The cadence's rounds for a sequence of frames that each seed `found[f]` chains, 100 px long
/// in all (a large find).
fn rounds(cfg: &nib_render::silhouette::SilhouetteConfig, found: &[usize]) -> Vec<usize> {
    let px: Vec<usize> = found.iter().map(|&n| 100 * n).collect();
    rounds_px(cfg, found, &px)
}

/// [`rounds`] with the finds' lengths in pixels.
fn rounds_px(cfg: &nib_render::silhouette::SilhouetteConfig, found: &[usize], px: &[usize]) -> Vec<usize> {
    let mut c = ScanCadence::new(cfg);
    found
        .iter()
        .zip(px)
        .map(|(&n, &l)| {
            let r = c.round;
            c.after(cfg, n, l);
            r
        })
        .collect()
}

#[test]
fn quiet_rounds_double_up_to_the_cap_and_a_find_resets_them() {
    let cfg = nib_render::silhouette::SilhouetteConfig::default();
    assert_eq!((cfg.fallback_frames, cfg.fallback_frames_max), (4, 16));
    // 4 frames of 4, 8 of 8, then 16 for good.
    let quiet = rounds(&cfg, &[0; 40]);
    let want: Vec<usize> = (0..40)
        .map(|f| {
            if f < 4 {
                4
            } else if f < 12 {
                8
            } else {
                16
            }
        })
        .collect();
    assert_eq!(quiet, want);
    // A frame that seeds a chain: the round is the base again, and stays there for 4 × 16
    // frames after the find before it grows anew.
    let mut found = vec![0; 120];
    found[15] = 2;
    let r = rounds(&cfg, &found);
    assert_eq!(r[15], 16);
    assert!(r[16..=15 + 64].iter().all(|&r| r == 4), "{r:?}");
    assert_eq!(r[16 + 64], 8, "{r:?}");
    assert_eq!(r[16 + 64 + 8], 16, "{r:?}");
    // A small find (under SMALL_FIND cells of contour in all) shortens the round to twice the
    // base, which grows again after a quiet round of its own length.
    let px: Vec<usize> = found.iter().map(|&n| 10 * n).collect();
    assert!(10.0 * 2.0 < ScanCadence::SMALL_FIND * cfg.fallback_px);
    let r = rounds_px(&cfg, &found, &px);
    assert_eq!(r[15], 16);
    assert!(r[16..24].iter().all(|&r| r == 8), "{r:?}");
    assert!(r[24..].iter().all(|&r| r == 16), "{r:?}");
    // A find under a pixel in all (chains of one point: seeds whose walks joined a traced
    // contour at once) is no find: the quiet rounds grow as if the scan had seeded nothing.
    assert_eq!(rounds_px(&cfg, &found, &vec![0; found.len()]), rounds(&cfg, &vec![0; found.len()]));
    // Under a large find's base round, small finds leave the round at the base.
    let mut found = vec![0; 100];
    let mut px = vec![0; 100];
    (found[10], px[10]) = (1, 100);
    for f in (14..70).step_by(5) {
        (found[f], px[f]) = (1, 3);
    }
    let r = rounds_px(&cfg, &found, &px);
    assert!(r[11..=10 + 64].iter().all(|&r| r == 4), "{r:?}");
    // A cap at the base keeps the round fixed.
    let fixed = nib_render::silhouette::SilhouetteConfig { fallback_frames_max: 4, ..cfg };
    assert!(rounds(&fixed, &[0; 40]).iter().all(|&r| r == 4));
}

proptest::proptest! {
    /// Whatever the scans find, every stripe is scanned again within two of the longest rounds
    /// (a stripe last scanned in a round of `a` frames comes up within `b` frames of the next),
    /// and the rounds stay within the base and the cap.
    #[test]
    fn no_stripe_goes_unscanned_for_two_rounds(
        found in proptest::collection::vec(proptest::prop_oneof![6 => proptest::strategy::Just(0usize), 1 => 1usize..4], 1..300),
        lengths in proptest::collection::vec(0usize..80, 300),
        base in 1usize..6,
        extra in 0usize..4,
    ) {
        let cfg = nib_render::silhouette::SilhouetteConfig {
            fallback_frames: base,
            fallback_frames_max: base << extra,
            ..Default::default()
        };
        let mut c = ScanCadence::new(&cfg);
        let stripes = 23;
        let mut last = vec![None::<usize>; stripes];
        for (f, &n) in found.iter().enumerate() {
            proptest::prop_assert!(c.round >= base && c.round <= cfg.fallback_frames_max);
            let part = c.part(f);
            for (k, l) in last.iter_mut().enumerate() {
                if part.has_row(k * STRIPE) {
                    let since = l.map_or(f + 1, |l| f - l);
                    proptest::prop_assert!(since <= 2 * cfg.fallback_frames_max, "stripe {k} waited {since} frames");
                    *l = Some(f);
                }
            }
            c.after(&cfg, n, lengths[f]);
        }
        // Stripes not scanned yet have waited no longer than the bound either.
        for l in &last {
            let since = l.map_or(found.len(), |l| found.len() - 1 - l);
            proptest::prop_assert!(since <= 2 * cfg.fallback_frames_max);
        }
    }
}

/// A big sphere with a small one behind it (the eye on +z): the small one comes out from behind
/// as the camera orbits. (Model, small centre, small radius.)
fn emerging_model() -> (Model, DVec3, f64) {
    let (big, _) = blob_sphere(DVec3::ZERO, 2.4);
    let c = DVec3::new(0.0, 0.3, -3.0);
    let (small, r) = blob_sphere(c, 0.45);
    (Model::new(Node::op(Op::Blend, vec![big, small], Family::Blob), Family::Blob, None), c, r)
}

#[test]
fn a_contour_coming_into_view_is_found_within_two_rounds() {
    let (m, c, r) = emerging_model();
    let mut config = RenderConfig::default();
    config.particles.count = 60;
    config.features.enabled = false;
    let cam0 = cam();
    let sc = Scene { model: Arc::new(m), camera: cam0, lights: vec![], config, seed: 3, nodes: 3 };
    let mut every = sc.clone();
    every.config.silhouette.fallback_frames = 1;
    let mut no_scan = sc.clone();
    no_scan.config.silhouette.fallback_px = 0.0;
    let (mut shared, mut full, mut none) = (Renderer::new(sc.clone()), Renderer::new(every), Renderer::new(no_scan));
    let max = sc.config.silhouette.fallback_frames_max;
    let (mut seen_from, mut drawn_from, mut missed) = (None, None, 0);
    let mut rounds = vec![];
    for f in 0..40 {
        let cam = cam0.orbit((2.0 * f as f64 - 20.0).to_radians());
        let (d_shared, st) = shared.frame(&cam);
        let (d_full, _) = full.frame(&cam);
        let (d_none, _) = none.frame(&cam);
        rounds.push(st.silhouette.scan_round);
        let (a, b, n) =
            (small_contour_px(&d_shared, c, r), small_contour_px(&d_full, c, r), small_contour_px(&d_none, c, r));
        // The full scan every frame is the reference: the contour counts as in view once it
        // draws 20 px of it.
        if b > 20.0 && seen_from.is_none() {
            seen_from = Some(f);
        }
        if seen_from.is_some() {
            if n < 0.5 * b {
                missed += 1;
            }
            if drawn_from.is_none() && a > 0.9 * b {
                drawn_from = Some(f);
                assert!(st.silhouette.fallback_chains > 0, "frame {f}: the scan found it");
            }
            if drawn_from.is_some() {
                assert!(a > 0.9 * b && a < 1.1 * b, "frame {f}: kept once found ({a:.1} of {b:.1} px)");
            }
        }
    }
    let (seen, drawn) = (seen_from.expect("the small sphere comes into view"), drawn_from.expect("and is drawn"));
    assert!(seen >= 4, "hidden at first (in view from frame {seen})");
    assert!(missed >= 5, "the particles alone miss it ({missed} frames)");
    assert!(drawn - seen <= 2 * max, "found {} frames after it came into view", drawn - seen);
    // The round had grown while the scan found nothing, and the find brought it back.
    assert!(rounds[..seen].contains(&max), "rounds before: {:?}", &rounds[..seen]);
    // The find brought the round back to its base, where it stays.
    assert!(rounds[drawn + 1..].iter().all(|&r| r == sc.config.silhouette.fallback_frames), "rounds: {rounds:?}");
}

/// Carried seeds alone retrace every contour of the frame before after an orbit step, each
/// once and whole, on the analytic contour circle of the new view; many seeds are answered by
/// the corrector's first step ([`SilhouetteStats::early_covered`]) — the test then shows that
/// this shortcut drops no contour and doubles none.
#[test]
fn carried_seeds_retrace_every_contour_once_with_most_seeds_answered_early() {
    use nib_render::feature_lines::{Straddle, StraddleMode};
    use nib_render::silhouette::{trace_silhouettes_frame, SilhouetteConfig};
    let (m, c_small, r_small) = scene_model();
    let r_big = blob_sphere(DVec3::ZERO, 1.2).1;
    let spheres = [(DVec3::new(-1.6, 0.0, 0.0), r_big), (DVec3::new(1.6, 0.0, 0.0), r_big), (c_small, r_small)];
    let s = Surface::new(&m);
    let march = MarchConfig::for_bounds(&s.bounds());
    let straddle = Straddle::new(&s, StraddleMode::Tree, 30.0);
    let cfg = SilhouetteConfig::default();
    // The frame before: the whole scan finds the three contours. A large image, so that each
    // big contour carries a few batches of seeds (see `silhouette::EARLY_CHUNK`).
    let cam0 = Camera { width: 1920, height: 1200, ..cam() };
    let (before, _, _) = trace_silhouettes_frame(&s, &straddle, &cam0, &cfg, &march, &[], &[], ScanPart::ALL, false);
    assert_eq!(before.len(), 3, "three contours in the first view");
    // The next view, 1° round the orbit (the big spheres' contours move 1.5 px over the
    // surface): no particles, no scan, only the carried seeds.
    let cam1 = cam0.orbit(1f64.to_radians());
    let carry_only = SilhouetteConfig { fallback_px: 0.0, thin_px: 0.0, ..cfg };
    let (after, st, _) =
        trace_silhouettes_frame(&s, &straddle, &cam1, &carry_only, &march, &[], &before, ScanPart::ALL, false);
    assert_eq!(
        after.len(),
        3,
        "each contour traced once: {:?}",
        after.iter().map(|c| c.points.len()).collect::<Vec<_>>()
    );
    for (c, r) in spheres {
        // On the sphere |x − c| = r, the contour seen from eye e is where (x − c)·(e − c) = r².
        let e = cam1.eye - c;
        let on = |x: DVec3| ((x - c).length() - r).abs() < 1e-6 * r && ((x - c).dot(e) - r * r).abs() < 1e-6 * r * r;
        let chain = after.iter().find(|ch| on(ch.points[0])).expect("a chain on each sphere's contour");
        assert!(chain.closed, "the contour is closed");
        assert!(chain.points.iter().all(|&x| on(x)), "every point on the new contour");
        // Whole: its length is the circle's, 2π·r·√(d² − r²)/d.
        let n = chain.points.len();
        let len: f64 = (0..n).map(|i| (chain.points[(i + 1) % n] - chain.points[i]).length()).sum();
        let d = e.length();
        let want = std::f64::consts::TAU * r * (d * d - r * r).sqrt() / d;
        assert!((len / want - 1.0).abs() < 0.01, "length {len} of {want}");
    }
    assert!(st.carried_seeds > 200, "{} seeds", st.carried_seeds);
    assert!(
        4 * st.early_covered > st.carried_seeds,
        "{} of {} seeds answered early",
        st.early_covered,
        st.carried_seeds
    );
    assert_eq!(st.carried_chains, 3);
}
