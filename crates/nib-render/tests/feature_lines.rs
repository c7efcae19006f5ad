//! Known answers for feature lines ([F05] §6): CSG junctions of analytic shapes.

use glam::DVec3;
use nib_field::model::*;
use nib_field::{Field, Surface};
use nib_render::feature_lines::{trace_features, FeatureConfig, StraddleMode};
use nib_render::particles::{ParticleConfig, Particles};
use nib_render::raycast::MarchConfig;
use nib_render::{Camera, Projection};

fn cam() -> Camera {
    Camera {
        eye: DVec3::new(0.5, 2.0, 4.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 35.0 },
        width: 500,
        height: 400,
    }
}

fn sphere(c: DVec3, r: f64) -> Node {
    Node::Sdf(SdfPrim::Sphere { center: c, radius: r })
}

/// Two spheres (centres ±0.5 on x, radii 1 and 0.8) combined by `op`.
fn two_spheres(op: Op) -> Model {
    let n = Node::op(
        op,
        vec![sphere(DVec3::new(-0.5, 0.0, 0.0), 1.0), sphere(DVec3::new(0.5, 0.0, 0.0), 0.8)],
        Family::Sdf,
    );
    Model::new(n, Family::Sdf, None)
}

/// Trace the features of `m`; return the chains.
fn features(m: &Model, mode: StraddleMode) -> Vec<nib_render::silhouette::Chain> {
    let s = Surface::new(m);
    let c = cam();
    let march = MarchConfig::for_bounds(&m.bounds());
    let p = Particles::init(&s, &c, &ParticleConfig { count: 2000, ..Default::default() }, &march, 5);
    let cfg = FeatureConfig { mode, ..Default::default() };
    trace_features(&s, &c, &cfg, &p.pos, Some(&p.prev), p.radius).0
}

/// Two spheres (centres ±0.5 on x, radii 1 and 0.8) meet in the circle x = 0.18, ρ = 0.7332.
fn check_circle(chains: &[nib_render::silhouette::Chain], what: &str) {
    let (x0, rho) = (0.18, (1.0f64 - 0.68 * 0.68).sqrt());
    let size = 2.0 * 1.8; // model extent, for the tolerance
    let mut covered = vec![false; 720];
    for c in chains {
        for p in &c.points {
            assert!((p.x - x0).abs() < 1e-4 * size, "{what}: x {} vs {x0}", p.x);
            let r = (p.y * p.y + p.z * p.z).sqrt();
            assert!((r - rho).abs() < 1e-4 * size, "{what}: radius {r} vs {rho}");
        }
        for w in c.points.windows(2) {
            let a0 = w[0].z.atan2(w[0].y);
            let a1 = w[1].z.atan2(w[1].y);
            let mut da = a1 - a0;
            if da > std::f64::consts::PI {
                da -= std::f64::consts::TAU;
            }
            if da < -std::f64::consts::PI {
                da += std::f64::consts::TAU;
            }
            let n = 8;
            for k in 0..=n {
                let a = a0 + da * k as f64 / n as f64;
                let bin = ((a.rem_euclid(std::f64::consts::TAU)) / std::f64::consts::TAU * 720.0) as usize % 720;
                covered[bin] = true;
            }
        }
    }
    let frac = covered.iter().filter(|&&c| c).count() as f64 / 720.0;
    assert!(frac >= 0.98, "{what}: {:.1} % of the junction circle traced in {} chains", 100.0 * frac, chains.len());
}

#[test]
fn union_and_intersection_of_two_spheres_meet_in_the_known_circle() {
    for (name, op) in [("union", Op::Union), ("intersection", Op::Intersection)] {
        for mode in [StraddleMode::Tree, StraddleMode::BlackBox] {
            let m = two_spheres(op);
            check_circle(&features(&m, mode), &format!("{name} {mode:?}"));
        }
    }
}

#[test]
fn cylinder_minus_box_has_all_its_edge_loops() {
    // A cylinder (radius 0.6, half height 0.8, axis y) with a box notch cut from its top: the
    // crease set is the bottom rim, the top rim, and the notch's edges — the rims are circles of
    // radius 0.6 at y = ±0.8 (the notch removes a part of the top rim).
    let cyl = Node::Sdf(SdfPrim::Cylinder { center: DVec3::ZERO, radius: 0.6, half_height: 0.8 });
    let notch =
        Node::Sdf(SdfPrim::Box { center: DVec3::new(0.6, 0.8, 0.0), half: DVec3::new(0.3, 0.3, 0.3), round: 0.0 });
    let m = Model::new(Node::op(Op::Difference, vec![cyl, notch], Family::Sdf), Family::Sdf, None);
    let chains = features(&m, StraddleMode::Tree);
    let on_bottom = |p: &DVec3| (p.y + 0.8).abs() < 1e-3 && ((p.x * p.x + p.z * p.z).sqrt() - 0.6).abs() < 1e-3;
    let bottom: Vec<_> = chains.iter().filter(|c| c.points.iter().all(on_bottom)).collect();
    assert_eq!(bottom.len(), 1, "one bottom rim loop");
    assert!(bottom[0].closed, "the bottom rim closes");
    let on_top_rim = |p: &DVec3| (p.y - 0.8).abs() < 1e-3 && ((p.x * p.x + p.z * p.z).sqrt() - 0.6).abs() < 1e-3;
    assert!(chains.iter().any(|c| c.points.iter().filter(|p| on_top_rim(p)).count() > 20), "top rim found");
    // The notch's vertical edges inside the cylinder (x = 0.3, z = ±0.3) are found.
    for z in [0.3, -0.3] {
        let on_edge = |p: &DVec3| (p.x - 0.3).abs() < 1e-3 && (p.z - z).abs() < 1e-3 && p.y > 0.5 && p.y < 0.8;
        assert!(chains.iter().any(|c| c.points.iter().filter(|p| on_edge(p)).count() > 5), "notch edge at z = {z}");
    }
}

/// A crease does not move with the camera: on an orbit, frames after the first keep the lines
/// already traced (the fine grid rejects start pairs on them) and trace only new ones — the
/// junction circle stays the known circle, traced once, not once a frame, also where start
/// pairs rejected on the frame before are rejected again untested.
#[test]
fn orbit_frames_reuse_the_feature_lines_already_traced() {
    use nib_render::{RenderConfig, Renderer, Scene};
    let m = two_spheres(Op::Union);
    let sc = Scene {
        model: std::sync::Arc::new(m),
        camera: cam(),
        lights: vec![],
        config: RenderConfig::default(),
        seed: 3,
        nodes: 3,
    };
    let mut r = Renderer::new(sc);
    let (_, first) = r.frame(&cam());
    assert_eq!(first.features.known, 0);
    assert!(first.feature_chains >= 1);
    let as_chains = |d: &nib_render::Drawing| -> Vec<nib_render::silhouette::Chain> {
        d.of_class(nib_render::StrokeClass::Feature)
            .map(|s| nib_render::silhouette::Chain {
                points: s.points3.clone(),
                closed: s.closed,
                ends: [nib_render::silhouette::End::Loop; 2],
                seeding: nib_render::silhouette::Seeding::Particle,
            })
            .collect()
    };
    let mut memo_before = 0;
    for k in 1..4 {
        let (d, st) = r.frame(&cam().orbit(0.1 * k as f64));
        assert!(st.features.known >= first.feature_chains, "frame {k}: {:?}", st.features);
        // Nothing traced twice: the circle is still one set of non-overlapping chains.
        check_circle(&as_chains(&d), &format!("frame {k}"));
        assert_eq!(st.feature_chains, st.features.known + st.features.step_chains + st.features.neighbour_chains);
        // Pairs rejected on the frame before, whose particles barely moved, are rejected again
        // without tightening (`PairMemo`), and the circle above is still whole.
        assert!(st.features.memo_rejected > 0, "frame {k}: {:?}", st.features);
        memo_before = st.features.memo_rejected;
    }
    // Zooming in until the lines' segments are more than two steps long in the image traces
    // them afresh at the finer step — first from pairs beside their own points — and forgets
    // the rejections of the pairs near the lines it dropped (some of which stood against
    // them): the circle is whole again.
    let close = Camera { eye: DVec3::new(0.25, 1.0, 2.0), ..cam() };
    let (d, st) = r.frame(&close);
    assert_eq!(st.features.known, 0);
    assert!(st.features.retrace_pairs > 0 && st.features.retrace_chains >= 1, "{:?}", st.features);
    let f = &st.features;
    assert_eq!(st.feature_chains, f.retrace_chains + f.step_chains + f.neighbour_chains + f.image_chains);
    assert!(st.features.memo_rejected < memo_before, "{:?}", st.features);
    check_circle(&as_chains(&d), "zoomed in");
}

/// Each sphere's silhouette in a union of two ends where it enters the other sphere: on the
/// junction circle. The walks end there as junctions, on the circle within a tenth of a pixel,
/// and no end is left "stuck" to be retried (a walk whose next step crosses the crease within
/// 1/32 of a step ends at once instead of failing its corrector at ever smaller steps). On the
/// way there, a step whose predicted point lies inside the other sphere's piece halves without
/// a corrector run (`crease_skips`), and the ends are still on the circle.
#[test]
fn silhouettes_of_a_union_end_on_the_junction_circle() {
    use nib_render::feature_lines::Straddle;
    use nib_render::silhouette::{trace_silhouettes, End, SilhouetteConfig};
    let m = two_spheres(Op::Union);
    let s = Surface::new(&m);
    let c = cam();
    let march = MarchConfig::for_bounds(&m.bounds());
    let st = Straddle::new(&s, StraddleMode::Tree, 30.0);
    let cfg = SilhouetteConfig { junctions: false, ..SilhouetteConfig::default() };
    let (chains, stats) = trace_silhouettes(&s, &st, &c, &cfg, &march, &[]);
    assert_eq!(stats.retries, 0, "{stats:?}");
    let (x0, rho) = (0.18, (1.0f64 - 0.68 * 0.68).sqrt());
    let mut junction_ends = 0;
    for ch in chains.iter().filter(|ch| !ch.closed) {
        for (e, p) in [(ch.ends[0], ch.points[0]), (ch.ends[1], *ch.points.last().unwrap())] {
            assert_eq!(e, End::Junction, "an open silhouette ends on the crease: {:?} at {p}", ch.ends);
            // Distance to the circle, in pixels at the point's depth.
            let r = (p.y * p.y + p.z * p.z).sqrt();
            let d = ((p.x - x0).powi(2) + (r - rho).powi(2)).sqrt();
            assert!(d < 0.1 * c.world_per_px(p), "end {p} is {:.3} px from the circle", d / c.world_per_px(p));
            junction_ends += 1;
        }
    }
    assert!(junction_ends >= 2, "{} chains, {junction_ends} junction ends", chains.len());
    assert!(stats.crease_skips > 0, "no step's predicted point fell across the crease: {stats:?}");
}

/// The neighbour pairs a memo keeps from the frame before, updated where particles moved, are
/// the pairs found afresh, frame after frame, while the particles of the two spheres' union
/// come to rest (every particle moving at first, a few at the end), in both straddle modes.
#[test]
fn neighbour_pairs_kept_across_frames_are_the_pairs_found_afresh() {
    let m = two_spheres(Op::Union);
    let s = Surface::new(&m);
    let c = cam();
    let march = MarchConfig::for_bounds(&m.bounds());
    let pcfg = ParticleConfig { count: 1500, ..Default::default() };
    for mode in [StraddleMode::Tree, StraddleMode::BlackBox] {
        let st = nib_render::feature_lines::Straddle::new(&s, mode, FeatureConfig::default().angle_deg);
        let mut p = Particles::init(&s, &c, &pcfg, &march, 5);
        let mut memo = nib_render::feature_lines::PairMemo::default();
        let (mut partly, mut pairs) = (0, 0);
        for f in 0..40 {
            let kept = memo.neighbour_pairs(&st, &p.pos, p.radius);
            assert_eq!(kept, nib_render::feature_lines::neighbour_pairs(&st, &p.pos, p.radius), "{mode:?} frame {f}");
            pairs += kept.len();
            p.relax(&s, &c, &pcfg);
            let moving = p.moved.iter().filter(|&&m| m).count();
            partly += usize::from(moving > 0 && moving < p.pos.len() / 4);
        }
        assert!(pairs > 40 * 20, "{mode:?}: {pairs} pairs in 40 frames");
        assert!(partly > 10, "{mode:?}: only {partly} frames with some particles at rest");
    }
}

/// A line kept from an earlier frame that is too coarse for this view (eight points of the
/// two spheres' junction circle, segments of 60 px) is traced again from pairs beside its own
/// points, although no particle lies near the crease: the circle comes back whole, at the
/// tracing step, on its known centre and radius. Given to nobody, the particles alone find
/// nothing (the fixture shows the case).
#[test]
fn a_line_too_coarse_for_the_view_is_traced_again_from_its_own_points() {
    use nib_render::feature_lines::trace_features_seeded;
    use nib_render::silhouette::{Chain, End, Seeding};
    let (x0, rho) = (0.18, (1.0f64 - 0.68 * 0.68).sqrt());
    let coarse = Chain {
        points: (0..8)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 8.0;
                DVec3::new(x0, rho * a.cos(), rho * a.sin())
            })
            .collect(),
        closed: true,
        ends: [End::Loop; 2],
        seeding: Seeding::Carried,
    };
    let m = two_spheres(Op::Union);
    let s = Surface::new(&m);
    let c = cam();
    // One particle, on the big sphere's far pole: no pair straddles the crease.
    let particles = [DVec3::new(-1.5, 0.0, 0.0)];
    for mode in [StraddleMode::Tree, StraddleMode::BlackBox] {
        let cfg = FeatureConfig { mode, ..Default::default() };
        let run =
            |retrace: &[Chain]| trace_features_seeded(&s, &c, &cfg, &particles, None, 0.1, &[], retrace, &[], None);
        let (none, _) = run(&[]);
        assert!(none.is_empty(), "{mode:?}: the particle found {} lines by itself", none.len());
        let (lines, stats) = run(std::slice::from_ref(&coarse));
        assert_eq!(stats.retrace_chains, 1, "{mode:?}: {stats:?}");
        assert_eq!(lines.len(), 1, "{mode:?}: {} lines", lines.len());
        assert!(lines[0].closed, "{mode:?}: the circle did not close");
        check_circle(&lines, &format!("retraced {mode:?}"));
        // At this view's step: no image segment longer than the reuse bound of two steps.
        let px: Vec<_> = lines[0].points.iter().map(|&x| c.project(x).px).collect();
        let longest = px.windows(2).map(|w| w[0].distance(w[1])).fold(0.0, f64::max);
        assert!(longest <= 2.0 * cfg.step_px, "{mode:?}: a segment of {longest:.1} px");
    }
}
