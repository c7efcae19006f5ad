//! Invariant of silhouette tracing on the [F05] Table 1 seashell: no chain runs over itself.
//! A walk ends where it comes back onto its own points — the backward half of a chain onto the
//! forward half past where that stopped, or a walk that a near-touch of two contours took onto
//! another loop, which it would circle. Before that test the seashell's first frame had a
//! 6,424-point chain whose backward half retraced its forward half (points 0.13 steps apart,
//! 2,400 points along), and orbit frames chains of 22,000 points.

use glam::DVec3;
use nib_field::Surface;
use nib_render::feature_lines::Straddle;
use nib_render::particles::Particles;
use nib_render::raycast::MarchConfig;
use nib_render::silhouette::trace_silhouettes;

fn segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let t = if ab.length_squared() > 0.0 { ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
    (a + ab * t - p).length()
}

#[test]
fn seashell_chains_do_not_run_over_themselves() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/paper/seashell.rhai");
    let src = std::fs::read_to_string(path).unwrap();
    let sc = nib_scene::load_str(&src, path, &nib_scene::Limits::default()).unwrap();
    let s = Surface::new(&*sc.model);
    let march = MarchConfig::for_bounds(&s.bounds());
    let cfg = &sc.config;
    let cam = sc.camera;
    let parts = Particles::init(&s, &cam, &cfg.particles, &march, sc.seed);
    let straddle = Straddle::new(&s, cfg.features.mode, cfg.features.angle_deg);
    let (chains, _) = trace_silhouettes(&s, &straddle, &cam, &cfg.silhouette, &march, &parts.pos);
    let total: usize = chains.iter().map(|c| c.points.len()).sum();
    assert!(total > 3000, "{total} silhouette points");
    // A retrace is a run of points each within a quarter step of the chain further along:
    // an isolated close pass (near a cusp of the contour's image, where it turns back behind
    // itself) is not one.
    for (k, c) in chains.iter().enumerate() {
        let p = &c.points;
        let n = p.len();
        let mut run = 0;
        for i in 0..n {
            let step = cam.trace_step(p[i], cfg.silhouette.step_px);
            let over = (1..n).any(|j| {
                let apart = i.abs_diff(j).min(if c.closed { n - i.abs_diff(j) } else { n });
                apart > 16 && segment_distance(p[i], p[j - 1], p[j]) < 0.25 * step
            });
            run = if over { run + 1 } else { 0 };
            assert!(run < RUN, "chain {k} of {n} points runs over itself for {RUN} points up to point {i}");
        }
    }
}

/// Points in a row that make a retrace.
const RUN: usize = 16;
