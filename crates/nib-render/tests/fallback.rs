//! Known answers for the fast fallback scan: beam culling never turns a hit into a miss, the
//! secant refinement finds the analytic hit, and traced chains explain their own transitions.

use glam::{DVec2, DVec3};
use nib_field::model::*;
use nib_field::Surface;
use nib_render::raycast::{beam_clear, first_hit, first_hit_tol, Beam, BeamClear, MarchConfig};
use nib_render::silhouette::{fallback_scan, fallback_seeds, Chain, End, Seeding};
use nib_render::{render, Camera, Projection, RenderConfig, Scene, StrokeClass};
use proptest::prelude::*;
use std::sync::Arc;

/// A Wyvill point blob of support `big_r`, and the radius of its iso-sphere (f = 0.5).
fn blob_sphere(c: DVec3, big_r: f64) -> (Node, f64) {
    let r = big_r * (1.0 - 0.5f64.powf(1.0 / 3.0)).sqrt();
    let n =
        Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius: big_r, strength: 1.0, falloff: Falloff::Wyvill });
    (n, r)
}

fn sphere_model() -> (Model, f64) {
    let (n, r) = blob_sphere(DVec3::ZERO, 1.5);
    (Model::new(n, Family::Blob, None), r)
}

fn cam(ortho: bool) -> Camera {
    Camera {
        eye: DVec3::new(0.0, 0.0, 4.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: if ortho {
            Projection::Orthographic { height: 3.0 }
        } else {
            Projection::Perspective { fov_y_deg: 30.0 }
        },
        width: 400,
        height: 300,
    }
}

/// Distance along the unit ray `(o, d)` to the sphere of radius `r` at the origin, if hit.
fn sphere_hit(o: DVec3, d: DVec3, r: f64) -> Option<f64> {
    let b = o.dot(d);
    let disc = b * b - (o.length_squared() - r * r);
    (disc >= 0.0).then(|| -b - disc.sqrt())
}

#[test]
fn secant_refinement_finds_the_analytic_hit() {
    let (m, r) = sphere_model();
    let s = Surface::new(&m);
    let march = MarchConfig { bisect: 40, ..MarchConfig::for_bounds(&s.bounds()) };
    let c = cam(false);
    let tol = march.step / 1024.0;
    for (x, y) in [(200.0, 150.0), (230.0, 170.0), (130.0, 110.0), (260.0, 100.0), (200.0, 246.0)] {
        let (o, d) = c.ray(DVec2::new(x, y));
        let want = sphere_hit(o, d, r).expect("these pixels see the sphere");
        let got = first_hit_tol(&s, &march, o, d, 0.0, f64::INFINITY, tol).expect("hit");
        assert!((got - want).abs() < 2.0 * tol, "pixel ({x}, {y}): {got} vs analytic {want}");
        // The same crossing as bisection finds.
        let bis = first_hit(&s, &march, o, d, 0.0, f64::INFINITY).unwrap();
        assert!((got - bis).abs() < 2.0 * tol);
    }
    // A ray past the sphere misses.
    let (o, d) = c.ray(DVec2::new(5.0, 5.0));
    assert!(sphere_hit(o, d, r).is_none());
    assert_eq!(first_hit_tol(&s, &march, o, d, 0.0, f64::INFINITY, tol), None);
}

#[test]
fn beams_off_the_sphere_are_empty_and_on_it_stop_before_it() {
    let (m, r) = sphere_model();
    let s = Surface::new(&m);
    let step = MarchConfig::for_bounds(&s.bounds()).step;
    for ortho in [false, true] {
        let c = cam(ortho);
        // A corner tile well away from the disc's image: empty.
        let b = Beam::of_rect(&c, DVec2::new(0.0, 0.0), DVec2::new(32.0, 32.0));
        assert_eq!(beam_clear(&s, &b, 0.0, step), BeamClear::Empty, "ortho {ortho}");
        // A tile at the centre: clear up to no further than the sphere's nearest point.
        let b = Beam::of_rect(&c, DVec2::new(184.0, 134.0), DVec2::new(216.0, 166.0));
        match beam_clear(&s, &b, 0.0, step) {
            BeamClear::Until(u) => {
                assert!(u <= 4.0 - r + 1e-9, "ortho {ortho}: clear to {u}, surface at {}", 4.0 - r);
                assert!(u > 4.0 - r - 0.3, "ortho {ortho}: the beam should reach near the surface, got {u}");
            }
            e => panic!("ortho {ortho}: the centre tile sees the sphere, got {e:?}"),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Whatever the tile, an empty beam holds no hit ray and a clear depth is in front of
    /// every ray's hit (checked on a 5×5 sample of rays through the tile).
    #[test]
    fn beam_clear_is_conservative(
        x in 0.0f64..380.0, y in 0.0f64..280.0, w in 1.0f64..80.0, h in 1.0f64..80.0, ortho in any::<bool>()
    ) {
        let (m, r) = sphere_model();
        let s = Surface::new(&m);
        let step = MarchConfig::for_bounds(&s.bounds()).step;
        let c = cam(ortho);
        let (lo, hi) = (DVec2::new(x, y), DVec2::new(x + w, y + h));
        let b = Beam::of_rect(&c, lo, hi);
        let clear = beam_clear(&s, &b, 0.0, step);
        for i in 0..5 {
            for j in 0..5 {
                let p = lo + (hi - lo) * DVec2::new(i as f64 / 4.0, j as f64 / 4.0);
                let (o, d) = c.ray(p);
                let hit = sphere_hit(o, d, r);
                match clear {
                    BeamClear::Empty => prop_assert!(hit.is_none(), "ray at {p} hits but the beam is empty"),
                    BeamClear::Until(u) => {
                        let t = b.ray_t(d, u);
                        if let Some(th) = hit {
                            prop_assert!(t <= th + 1e-9, "ray at {p}: clear to {t}, hit at {th}");
                        }
                        prop_assert!(s.phi(o + d * t) > 0.0);
                    }
                }
            }
        }
    }
}

fn two_spheres() -> Model {
    let (a, _) = blob_sphere(DVec3::new(-1.6, 0.0, 0.0), 1.2);
    let (b, _) = blob_sphere(DVec3::new(1.6, 0.0, 0.0), 1.2);
    Model::new(Node::op(Op::Blend, vec![a, b], Family::Blob), Family::Blob, None)
}

fn wide_cam() -> Camera {
    Camera { eye: DVec3::new(0.0, 0.0, 7.0), width: 480, height: 240, ..cam(false) }
}

#[test]
fn traced_chains_explain_their_transitions_and_only_theirs() {
    let m = two_spheres();
    let c = wide_cam();
    let s = Surface::new(&m);
    let march = MarchConfig::for_bounds(&s.bounds());
    // Without chains every transition yields a seed, on both circles.
    let all = fallback_seeds(&s, &c, &march, 4.0);
    let left = |x: &DVec3| x.x < 0.0;
    assert!(all.iter().any(left) && !all.iter().all(left), "seeds on both spheres");
    // Silhouette chains from a render without the fallback.
    let mut config = RenderConfig::default();
    config.particles.count = 1500;
    config.silhouette.fallback_px = 0.0;
    let sc = Scene { model: Arc::new(m.clone()), camera: c, lights: vec![], config, seed: 5, nodes: 3 };
    let (drawing, _) = render(&sc);
    let chains: Vec<Chain> = drawing
        .of_class(StrokeClass::Silhouette)
        .map(|st| Chain {
            points: st.points3.clone(),
            closed: st.closed,
            ends: [End::Loop; 2],
            seeding: Seeding::Particle,
        })
        .collect();
    assert_eq!(chains.len(), 2, "one circle per sphere");
    let scan = fallback_scan(&s, &c, &march, 4.0, &chains);
    assert!(scan.seeds.is_empty(), "both circles traced: nothing left to seed, got {}", scan.seeds.len());
    assert!(scan.covered >= all.len(), "every transition explained: {} < {}", scan.covered, all.len());
    assert!(scan.culled_rays > 0, "the empty corners are culled");
    // With the left circle only, the seeds are exactly those on the right sphere.
    let only_left: Vec<Chain> = chains.iter().filter(|ch| ch.points[0].x < 0.0).cloned().collect();
    assert_eq!(only_left.len(), 1);
    let scan = fallback_scan(&s, &c, &march, 4.0, &only_left);
    assert!(!scan.seeds.is_empty() && scan.seeds.iter().all(|x| x.x > 0.0), "seeds only on the right sphere");
    let right = all.iter().filter(|x| x.x > 0.0).count();
    assert_eq!(scan.seeds.len(), right, "the right sphere's transitions all seed");
}

#[test]
fn fallback_scan_is_deterministic() {
    let m = two_spheres();
    let c = wide_cam();
    let s = Surface::new(&m);
    let march = MarchConfig::for_bounds(&s.bounds());
    let a = fallback_seeds(&s, &c, &march, 4.0);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let b = pool.install(|| fallback_seeds(&s, &c, &march, 4.0));
    assert_eq!(a, b);
}
