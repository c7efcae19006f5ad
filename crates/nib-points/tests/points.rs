//! Known answers for the [VB10] point pipeline on analytic shapes.

use glam::{DVec2, DVec3};
use nib_field::model::*;
use nib_field::{Field, Surface};
use nib_points::projection::{project, project_batch, project_traced};
use nib_points::refine::{combing_frame, stipple_basis};
use nib_points::shade::{alpha_back, alpha_front, depth_probability};
use nib_points::*;
use nib_render::camera::{Camera, Projection};
use proptest::prelude::*;

fn sphere(r: f64) -> Model {
    Model::new(Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: r }), Family::Sdf, None)
}

fn torus() -> Model {
    Model::new(Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: 0.8, minor: 0.3 }), Family::Sdf, None)
}

fn blobby() -> Model {
    let b = |c: DVec3, r: f64| {
        Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius: r, strength: 1.0, falloff: Falloff::Wyvill })
    };
    let root =
        Node::op(Op::Blend, vec![b(DVec3::new(-0.4, 0.0, 0.0), 1.0), b(DVec3::new(0.45, 0.1, 0.0), 0.9)], Family::Blob);
    Model::new(root, Family::Blob, None)
}

fn ortho(height: f64) -> Camera {
    Camera { projection: Projection::Orthographic { height }, width: 400, height: 400, ..Camera::default() }
}

#[test]
fn projection_onto_unit_sphere_converges() {
    let m = sphere(1.0);
    let s = Surface::new(&m);
    let cfg = ProjectionConfig::default();
    let mut rng = fastrand::Rng::with_seed(3);
    let pts: Vec<DVec3> = (0..500)
        .map(|_| {
            let d = DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5).normalize();
            d * (0.5 + rng.f64())
        })
        .collect();
    let batch = project_batch(&s, &pts, &cfg);
    for (p, b) in pts.iter().zip(&batch) {
        let single = project(&s, *p, &cfg);
        let (q, n) = single.point_normal().expect("converges");
        assert!((q.length() - 1.0).abs() < 1e-6, "{q}");
        assert!((n - q.normalize()).length() < 1e-6);
        // The batch path does exactly the same arithmetic.
        assert_eq!(b.point_normal(), Some((q, n)));
    }
}

#[test]
fn projection_counts_zero_gradient_failures() {
    // A BlobTree is exactly 0 outside its support: |∇f| = 0 there.
    let m = blobby();
    let s = Surface::new(&m);
    let far = [DVec3::new(5.0, 0.0, 0.0), DVec3::new(0.0, -7.0, 2.0), DVec3::new(3.0, 3.0, 3.0)];
    for p in far {
        match project(&s, p, &ProjectionConfig::default()) {
            Projected::Failed { reason, .. } => assert_eq!(reason, FailReason::ZeroGradient),
            r => panic!("expected a failure, got {r:?}"),
        }
    }
    // Grid seeds over a box larger than the support: failures are counted, the rest converge.
    let cfg = SeedConfig::default();
    let seeds = seeds::place(&s, &cfg, &ProjectionConfig::default()).unwrap();
    assert_eq!(seeds.stats.tried, seeds.points.len() + seeds.stats.failed.total());
    for p in &seeds.points {
        assert!(s.phi(*p).abs() < 1e-6);
    }
}

#[test]
fn non_finite_input_is_a_failure_not_a_panic() {
    let m = sphere(1.0);
    let s = Surface::new(&m);
    let r = project(&s, DVec3::new(f64::NAN, 0.0, 0.0), &ProjectionConfig::default());
    assert!(matches!(r, Projected::Failed { reason: FailReason::NonFinite, .. }));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn armijo_decrease_holds_at_every_accepted_step(x in -1.5f64..1.5, y in -1.5f64..1.5, z in -1.5f64..1.5) {
        let m = blobby();
        let s = Surface::new(&m);
        let cfg = ProjectionConfig::default();
        let mut steps = Vec::new();
        let _ = project_traced(&s, DVec3::new(x, y, z), &cfg, &mut |st| steps.push(st));
        for st in steps {
            prop_assert!(st.f2_next <= st.f2 * (1.0 - 2.0 * cfg.sigma * st.t));
            prop_assert!(st.t > 0.0 && st.t <= 1.0);
        }
    }
}

#[test]
fn grid_seeds_on_a_sphere() {
    let m = sphere(1.0);
    let s = Surface::new(&m);
    let seeds = seeds::place(&s, &SeedConfig::default(), &ProjectionConfig::default()).unwrap();
    // The sphere's box is a cube: 8 × 8 × 8 cells, every jittered centre projects (one step).
    assert_eq!(seeds.stats.tried, 512);
    assert_eq!(seeds.points.len() + seeds.stats.failed.total(), 512);
    assert!(seeds.points.len() >= 510, "{}", seeds.points.len());
    assert_eq!(seeds.cell, Some(0.25));
    for (p, n) in seeds.points.iter().zip(&seeds.normals) {
        assert!((p.length() - 1.0).abs() < 1e-6);
        assert!((*n - p.normalize()).length() < 1e-6);
    }
}

#[test]
fn sample_seeds_rho0_is_mean_nearest_distance() {
    // Six samples at the poles of the unit sphere ([VB10] Table 1's sphere): NN distance √2.
    let pts = vec![DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
    assert!((seeds::mean_nearest_distance(&pts) - 2f64.sqrt()).abs() < 1e-12);
    let m = sphere(1.0);
    let cfg = PointsConfig {
        seeds: SeedConfig { source: SeedSource::Samples(pts), ..Default::default() },
        refine: RefineConfig { stipple_levels: 3, ..Default::default() },
        ..Default::default()
    };
    let set = PointSet::generate(&m, &cfg).unwrap();
    assert!((set.refine.rho0 - 2f64.sqrt()).abs() < 1e-12);
    assert_eq!(set.refine.failed.total(), 0);
    assert_eq!(set.points.len(), 6 * 64);
}

#[test]
fn seed_edits_delete_halve_add() {
    let m = sphere(1.0);
    let s = Surface::new(&m);
    let base = seeds::place(&s, &SeedConfig::default(), &ProjectionConfig::default()).unwrap();
    let c = DVec3::new(0.0, 0.0, 1.0);
    let inside = base.points.iter().filter(|p| p.distance(c) <= 0.7).count();
    assert!(inside > 20);
    let del = SeedConfig {
        edits: vec![SeedEdit::DeleteSphere { center: c, radius: 0.7, halve: false }],
        ..Default::default()
    };
    let d = seeds::place(&s, &del, &ProjectionConfig::default()).unwrap();
    assert_eq!(d.points.len(), base.points.len() - inside);
    assert!(d.points.iter().all(|p| p.distance(c) > 0.7));
    let half = SeedConfig {
        edits: vec![SeedEdit::DeleteSphere { center: c, radius: 0.7, halve: true }],
        ..Default::default()
    };
    let h = seeds::place(&s, &half, &ProjectionConfig::default()).unwrap();
    let left = h.points.iter().filter(|p| p.distance(c) <= 0.7).count();
    assert!(left as f64 > 0.25 * inside as f64 && (left as f64) < 0.75 * inside as f64, "{left} of {inside}");
    // Screen rectangle over the whole image, front-facing seeds only: the far hemisphere stays.
    let cam = Camera::default();
    let rect = SeedConfig {
        camera: Some(cam),
        edits: vec![SeedEdit::DeleteRect { min_px: DVec2::ZERO, max_px: DVec2::new(800.0, 600.0), halve: false }],
        ..Default::default()
    };
    let r = seeds::place(&s, &rect, &ProjectionConfig::default()).unwrap();
    assert!(r.points.iter().all(|p| p.z < 0.5));
    // A seed under the image centre lands on the near pole.
    let add = SeedConfig {
        camera: Some(cam),
        edits: vec![SeedEdit::AddAt { px: vec![DVec2::new(400.0, 300.0), DVec2::new(1.0, 1.0)] }],
        ..Default::default()
    };
    let a = seeds::place(&s, &add, &ProjectionConfig::default()).unwrap();
    assert_eq!(a.stats.added, 1);
    assert_eq!(a.stats.add_failed, 1); // the corner ray misses the sphere
    let last = *a.points.last().unwrap();
    assert!((last - DVec3::Z).length() < 1e-6, "{last}");
}

#[test]
fn stipple_counts_and_surface() {
    let m = sphere(1.0);
    let cfg = PointsConfig {
        seeds: SeedConfig { resolution: 4, ..Default::default() },
        refine: RefineConfig { stipple_levels: 3, ..Default::default() },
        ..Default::default()
    };
    let set = PointSet::generate(&m, &cfg).unwrap();
    let n_seeds = set.seeds.points.len();
    assert_eq!(set.refine.failed.total(), 0);
    assert_eq!(set.points.len(), n_seeds * 64);
    assert!(set.points.kind.iter().all(|k| *k == PointKind::Stipple));
    for (p, n) in set.points.pos.iter().zip(&set.points.normal) {
        assert!((p.length() - 1.0).abs() < 1e-6);
        assert!((*n - p.normalize()).length() < 1e-6);
    }
    assert!(set.points.xi.iter().all(|x| (0.0..1.0).contains(x)));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    #[test]
    fn descendants_stay_near_their_seed(seed in 0u64..1000, levels in 1usize..4, rho in 0.05f64..0.3) {
        // On a sphere, projection only shortens tangent offsets, so the bounds are exact:
        // stipple ≤ 1.5·1.125·√2·ρ0 (the paper's 1.5 ρ0 is for unit offsets), direction ≤ 1.5 ρ0.
        let m = sphere(1.0);
        let cfg = PointsConfig {
            seeds: SeedConfig { resolution: 3, seed, ..Default::default() },
            refine: RefineConfig {
                stipple_levels: levels,
                hatch: Some(DirectionField::Combing),
                hatch_levels: levels,
                rho0: Rho0::User(rho),
                seed,
                ..Default::default()
            },
            ..Default::default()
        };
        let set = PointSet::generate(&m, &cfg).unwrap();
        let ns = set.seeds.points.len();
        prop_assert_eq!(set.refine.failed.total(), 0);
        prop_assert_eq!(set.refine.stipple, ns * 4usize.pow(levels as u32));
        prop_assert_eq!(set.refine.hatch, ns * 2usize.pow(levels as u32 + 1));
        for i in 0..set.points.len() {
            let a = set.seeds.points[set.points.seed[i] as usize];
            let d = set.points.pos[i].distance(a);
            let bound = if set.points.kind[i] == PointKind::Stipple { 1.5 * 1.125 * 2f64.sqrt() } else { 1.5 };
            prop_assert!(d <= bound * rho * (1.0 + 1e-9), "d = {} ρ0", d / rho);
            prop_assert!((set.points.pos[i].length() - 1.0).abs() < 1e-6);
        }
    }
}

#[test]
fn principal_directions_on_a_torus() {
    let m = torus();
    let s = Surface::new(&m);
    let cfg = PointsConfig {
        seeds: SeedConfig { resolution: 6, ..Default::default() },
        refine: RefineConfig {
            stipple_levels: 0,
            hatch: Some(DirectionField::Principal),
            hatch_levels: 3,
            rho0: Rho0::User(0.1),
            ..Default::default()
        },
        ..Default::default()
    };
    let set = PointSet::generate(&m, &cfg).unwrap();
    assert!(set.refine.hatch > 1000);
    let mut n1 = 0;
    for i in 0..set.points.len() {
        let p = set.points.pos[i];
        assert!(s.phi(p).abs() < 1e-6);
        // Around the axis (y): the parallel direction; the tube (meridian) direction ⟂ to it.
        let around = DVec3::Y.cross(p).normalize();
        let w = set.points.dir[i];
        assert!(w.dot(set.points.normal[i]).abs() < 1e-9);
        match set.points.kind[i] {
            // d1: larger curvature 1/minor, around the tube.
            PointKind::Dir1 => {
                n1 += 1;
                assert!(w.dot(around).abs() < 1e-6, "{}", w.dot(around))
            }
            PointKind::Dir2 => assert!((w.dot(around).abs() - 1.0).abs() < 1e-6),
            PointKind::Stipple => panic!("no stipple points asked for"),
        }
    }
    assert_eq!(2 * n1, set.points.len());
}

#[test]
fn combing_frame_has_twelve_regions_and_is_tangent() {
    let mut seen = std::collections::BTreeSet::new();
    let mut rng = fastrand::Rng::with_seed(9);
    for _ in 0..5000 {
        let n = DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5).normalize();
        let (r, u, reg) = combing_frame(n);
        seen.insert(reg);
        assert!(r.dot(n).abs() < 1e-12 && u.dot(n).abs() < 1e-12 && r.dot(u).abs() < 1e-12);
        assert!((r.length() - 1.0).abs() < 1e-12 && (u.length() - 1.0).abs() < 1e-12);
        let (a, b) = stipple_basis(n);
        assert!(a.dot(n).abs() < 1e-12 && b.dot(n).abs() < 1e-12 && a.dot(b).abs() < 1e-12);
    }
    assert_eq!(seen.len(), 12);
    // The stipple basis at its fixed axis (degenerate case) is still a frame.
    let ax = DVec3::new(1.0, 2.0, 3.0).normalize();
    for n in [ax, -ax] {
        let (a, b) = stipple_basis(n);
        assert!(a.is_finite() && b.is_finite() && a.dot(n).abs() < 1e-12 && (a.length() - 1.0).abs() < 1e-12);
    }
}

fn dense_sphere() -> PointSet {
    let m = sphere(1.0);
    let cfg = PointsConfig {
        seeds: SeedConfig { resolution: 6, ..Default::default() },
        refine: RefineConfig { stipple_levels: 3, ..Default::default() },
        ..Default::default()
    };
    PointSet::generate(&m, &cfg).unwrap()
}

#[test]
fn classification_on_a_sphere_matches_the_analytic_silhouette() {
    let set = dense_sphere();
    let cam = ortho(2.5); // 400 px for 2.5 units: R = 160 px
    let delta = 0.1;
    let img = set.shade(&cam, &ShadeConfig { delta, light: None, ..Default::default() });
    let r_px = 1.0 / 2.5 * 400.0;
    let mut sil = 0;
    for sp in img.points() {
        let p = set.points.pos[sp.index as usize];
        let nu = p.normalize().dot(-DVec3::Z); // v = forward = −z for the default camera
        match sp.class {
            PointClass::Front => assert!(nu < -delta && p.z > 0.0),
            PointClass::Back => assert!(nu > delta && p.z < 0.0),
            PointClass::Silhouette => {
                sil += 1;
                let d = (DVec2::new(sp.px[0] as f64, sp.px[1] as f64) - DVec2::new(200.0, 200.0)).length();
                // |ν| ≤ δ ⇒ image radius in [R √(1 − δ²), R].
                let lo = r_px * (1.0 - delta * delta).sqrt();
                assert!(d >= lo - 1e-3 && d <= r_px + 1e-3, "{d} not in [{lo}, {r_px}]");
            }
        }
    }
    assert!(sil > 50);
    assert_eq!(img.stats.front + img.stats.back + img.stats.silhouette, set.points.len());
    // Front/back split: the two hemispheres outside the band.
    let n_front = set.points.pos.iter().filter(|p| p.normalize().z > delta).count();
    assert_eq!(img.stats.front, n_front);
}

#[test]
fn attenuation_formulas() {
    assert_eq!(alpha_front(-1.0, 1.0), 1.0);
    assert!((alpha_front(-0.5, 1.0) - 0.25).abs() < 1e-12);
    assert_eq!(alpha_front(-0.5, 0.0), 0.0);
    assert!((alpha_back(1.0, 1.0) - 1.0).abs() < 0.02); // 0.2 (ln 0.95 + 5)
    assert_eq!(alpha_back(0.05, 1.0), 0.0);
    assert_eq!(alpha_back(0.01, 1.0), 0.0);
    assert_eq!(alpha_back(0.9, 0.0), 0.0);
    // No masks at λ = 0: every silhouette shows.
    let set = dense_sphere();
    let img = set.shade(&Camera::default(), &ShadeConfig { hla_lambda: 0.0, ..Default::default() });
    assert!(img.points().all(|p| p.mask == 0));
}

#[test]
fn local_style_decay_values() {
    let q = LocalStyle { center: DVec3::ZERO, radius: 2.0, style: Style::Silhouettes, decay: Decay::Quadratic };
    assert!((q.weight(DVec3::new(1.0, 0.0, 0.0)) - 0.75).abs() < 1e-12);
    assert_eq!(q.weight(DVec3::ZERO), 1.0);
    assert_eq!(q.weight(DVec3::new(2.1, 0.0, 0.0)), 0.0);
    let e = LocalStyle { decay: Decay::Exponential, ..q };
    assert!((e.weight(DVec3::new(0.0, 1.0, 0.0)) - (-1.0f64).exp()).abs() < 1e-12);
    assert_eq!(e.weight(DVec3::new(0.0, 3.0, 0.0)), 0.0);
    // A "silhouettes only" sphere over the whole model removes all front ink at its centre.
    let set = dense_sphere();
    let sph = LocalStyle { center: DVec3::new(0.0, 0.0, 1.0), radius: 0.3, decay: Decay::Quadratic, ..q };
    let img = set.shade(&Camera::default(), &ShadeConfig { light: None, spheres: vec![sph], ..Default::default() });
    for sp in img.points() {
        let p = set.points.pos[sp.index as usize];
        if sp.class == PointClass::Front && sp.ink > 0 {
            let g = sph.weight(p);
            assert!((set.points.xi[sp.index as usize] as f64) < 1.0 - g + 1e-6);
        }
    }
}

#[test]
fn depth_attenuation_is_monotone() {
    let mut last = 1.0;
    for k in 0..=100 {
        let d = 2.0 + 3.0 * k as f64 / 100.0;
        let p = depth_probability(d, 2.0, 5.0);
        assert!(p <= last + 1e-15);
        last = p;
    }
    assert_eq!(depth_probability(2.0, 2.0, 5.0), 1.0);
    assert_eq!(depth_probability(5.0, 2.0, 5.0), 0.0);
    // Farther front points are inked less often.
    let set = dense_sphere();
    let cam = Camera { eye: DVec3::new(0.0, 0.0, 2.5), ..Camera::default() };
    let cfg = ShadeConfig { light: None, depth: Some(DepthRange::default()), ..Default::default() };
    let img = set.shade(&cam, &cfg);
    let frac = |lo: f32, hi: f32| {
        let v: Vec<_> =
            img.points().filter(|p| p.class == PointClass::Front && p.depth >= lo && p.depth < hi).collect();
        v.iter().filter(|p| p.ink > 0).count() as f64 / v.len().max(1) as f64
    };
    assert!(frac(1.5, 1.7) > frac(2.1, 2.5) + 0.2, "{} {}", frac(1.5, 1.7), frac(2.1, 2.5));
}

#[test]
fn lit_regions_get_fewer_points() {
    let set = dense_sphere();
    let l = DVec3::new(0.0, 1.0, 1.0).normalize();
    let img = set.shade(&Camera::default(), &ShadeConfig { light: Some(l), ..Default::default() });
    let frac = |pred: &dyn Fn(f64) -> bool| {
        let v: Vec<_> = img
            .points()
            .filter(|p| p.class == PointClass::Front && pred(set.points.normal[p.index as usize].dot(l)))
            .collect();
        v.iter().filter(|p| p.ink > 0).count() as f64 / v.len().max(1) as f64
    };
    let lit = frac(&|c| c > 0.85);
    let dark = frac(&|c| c < 0.0);
    assert!(lit < 0.25 && dark > 0.95, "lit {lit} dark {dark}");
}

#[test]
fn splatter_conserves_disc_coverage() {
    for (r, tol) in [(3.0f32, 0.03), (1.0, 0.06), (0.4, 0.25)] {
        let sp = nib_points::shade::ShadedPoint {
            px: [16.3, 32.2], // straddles the band boundary at y = 32
            depth: 1.0,
            index: 0,
            mark: [0, 0],
            ink: 255,
            mask: 0,
            class: PointClass::Silhouette,
            kind: PointKind::Stipple,
            duplicate: false,
        };
        let radii = nib_points::shade::Radii { silhouette_ink: r, z: 1.0, ..Default::default() };
        let img = PointImage::from_points(32, 64, radii, 0.1, &[sp]);
        let sum: f64 = splat::coverage(&img).iter().map(|&v| v as f64).sum();
        let want = std::f64::consts::PI * (r * r) as f64;
        assert!((sum - want).abs() <= tol * want, "r = {r}: {sum} vs {want}");
    }
}

#[test]
fn splat_and_drawing_of_a_sphere() {
    let set = dense_sphere();
    let cam = Camera::default();
    let img = set.shade(&cam, &ShadeConfig::default());
    let g = splat::splat(&img);
    assert_eq!(g.data.len(), 800 * 600);
    let inked = g.data.iter().filter(|&&v| v < 128).count();
    assert!(inked > 100);
    // Nothing outside the sphere's image disc (radius ≈ 1/(5 tan 17.5°) · 300 px ≈ 190 px).
    for y in 0..600 {
        for x in 0..800 {
            let d = ((x as f64 + 0.5 - 400.0).powi(2) + (y as f64 + 0.5 - 300.0).powi(2)).sqrt();
            if d > 200.0 {
                assert_eq!(g.data[y * 800 + x], 255);
            }
        }
    }
    let d = img.to_drawing(&cam, Some(&set.input));
    assert!(d.strokes.iter().any(|s| s.class() == nib_render::drawing::StrokeClass::Silhouette));
    assert!(d.strokes.iter().any(|s| s.class() == nib_render::drawing::StrokeClass::Stipple));
    assert!(d.strokes.iter().all(|s| !s.fills.is_empty() && s.fills[0].len() >= 12));
    // Hidden front ink is dropped: every stipple stroke is on the near hemisphere.
    assert!(d.strokes.iter().all(|s| s.points3[0].z > 0.0));
    assert_eq!(g.to_rgba8().len(), 4 * 800 * 600);
}

#[test]
fn hidden_silhouettes_are_attenuated() {
    // A torus seen from above at an angle: part of the inner silhouette is hidden by the tube.
    let m = torus();
    let cfg = PointsConfig {
        seeds: SeedConfig { resolution: 10, ..Default::default() },
        refine: RefineConfig { stipple_levels: 4, ..Default::default() },
        ..Default::default()
    };
    let set = PointSet::generate(&m, &cfg).unwrap();
    let cam = Camera { eye: DVec3::new(0.0, 0.9, 4.0), ..Camera::default() };
    let s = Surface::new(&m);
    let r0 = ShadeConfig::default().silhouette_radius_px;
    // Ink of the silhouette strokes (area: opacity × dot), split by analytic visibility.
    let ink = |lambda: f64| {
        let img = set.shade(&cam, &ShadeConfig { hla_lambda: lambda, light: None, ..Default::default() });
        let d = img.to_drawing(&cam, Some(&set.input));
        let (mut vis, mut hid) = (0.0, 0.0);
        for st in d.strokes.iter().filter(|s| s.class() == nib_render::drawing::StrokeClass::Silhouette) {
            let x = st.points3[0];
            let dir = (cam.eye - x).normalize();
            // Occluded: the segment to the eye crosses the solid. Skip the first 0.12: a ray nearly
            // tangent at a silhouette point may graze its own tube (chord ≤ 2·0.3·δ = 0.06).
            let hidden = (6..200).any(|k| s.phi(x + dir * (0.02 * k as f64)) < -1e-2);
            let o = (0.5 * st.width[0] / r0).powi(2);
            if hidden {
                hid += o;
            } else {
                vis += o;
            }
        }
        (vis, hid)
    };
    let (v0, h0) = ink(0.0);
    let (v1, h1) = ink(1.0);
    eprintln!("λ=0: visible {v0:.0} hidden {h0:.0}; λ=1: visible {v1:.0} hidden {h1:.0}");
    assert!(h0 > 100.0, "{h0} hidden silhouette ink without attenuation");
    assert!(h1 < 0.5 * h0, "attenuation keeps {h1} of {h0}");
    assert!(v1 > 0.8 * v0, "visible silhouette kept: {v1} of {v0}");
}

#[test]
fn determinism_with_threads() {
    let m = blobby();
    let cfg = PointsConfig {
        refine: RefineConfig {
            stipple_levels: 2,
            hatch: Some(DirectionField::Principal),
            hatch_levels: 3,
            ..Default::default()
        },
        ..Default::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let set = PointSet::generate(&m, &cfg).unwrap();
            let img = set.shade(&Camera::default(), &ShadeConfig { chunk: 1000, ..Default::default() });
            let g = splat::splat(&img);
            (set.points, img, g)
        })
    };
    let a = run(1);
    let b = run(2);
    assert!(a.0.len() > 1000);
    assert!(a.0 == b.0, "points differ between 1 and 2 threads");
    assert!(a.1 == b.1);
    assert!(a.2 == b.2);
    // A different chunking of the refinement gives the same points (per-seed generators).
    let cfg2 = PointsConfig { refine: RefineConfig { chunk: 5, ..cfg.refine }, ..cfg.clone() };
    assert!(PointSet::generate(&m, &cfg2).unwrap().points == a.0);
}

#[test]
fn bad_config_is_an_error() {
    let m = sphere(1.0);
    let cfg =
        PointsConfig { refine: RefineConfig { rho0: Rho0::User(-1.0), ..Default::default() }, ..Default::default() };
    assert!(matches!(PointSet::generate(&m, &cfg), Err(PointsError::Refine(_))));
    let plane = Model::new(Node::Sdf(SdfPrim::Plane { normal: DVec3::Y, offset: 0.0 }), Family::Sdf, None);
    if !plane.bounds().is_finite() {
        assert!(matches!(PointSet::generate(&plane, &PointsConfig::default()), Err(PointsError::Seeds(_))));
    }
    let cfg = PointsConfig { seeds: SeedConfig { jitter: 2.0, ..Default::default() }, ..Default::default() };
    assert!(PointSet::generate(&m, &cfg).is_err());
}

#[test]
fn zooming_out_removes_front_points_coherently() {
    let set = dense_sphere();
    let near = Camera::default();
    let far = Camera { eye: DVec3::new(0.0, 0.0, 10.0), ..near };
    let zoom = ZoomScaling { reference_world_per_px: near.world_per_px(DVec3::ZERO), rate: 1.0 };
    let cfg = ShadeConfig { light: None, zoom: Some(zoom), ..Default::default() };
    let inked = |cam: &Camera| -> std::collections::BTreeSet<u32> {
        set.shade(cam, &cfg).points().filter(|p| p.class == PointClass::Front && p.ink > 0).map(|p| p.index).collect()
    };
    let (a, b) = (inked(&near), inked(&far));
    // z = 1 at the reference: all front points; at twice the distance z ≈ ½, P = e^{-1}.
    let fronts = set.shade(&near, &cfg).stats.front;
    assert_eq!(a.len(), fronts);
    let frac = b.len() as f64 / set.shade(&far, &cfg).stats.front as f64;
    assert!((frac - (-1.0f64).exp()).abs() < 0.05, "{frac}");
    // Coherent: zooming out further keeps a subset of the points kept before (same ξ, smaller
    // threshold), among the points that face the eye in both views.
    let farther = Camera { eye: DVec3::new(0.0, 0.0, 15.0), ..near };
    let front = |cam: &Camera| -> std::collections::BTreeSet<u32> {
        set.shade(cam, &cfg).points().filter(|p| p.class == PointClass::Front).map(|p| p.index).collect()
    };
    let both: std::collections::BTreeSet<u32> = front(&far).intersection(&front(&farther)).copied().collect();
    let c = inked(&farther);
    assert!(c.len() < b.len());
    assert!(c.iter().filter(|i| both.contains(i)).all(|i| b.contains(i)));
}

/// A field that counts the point evaluations made through it (batch calls count per point).
struct Counting<'a> {
    f: &'a dyn Field,
    values: std::sync::atomic::AtomicUsize,
    jets: std::sync::atomic::AtomicUsize,
}

impl Field for Counting<'_> {
    fn value(&self, p: DVec3) -> f64 {
        self.values.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.f.value(p)
    }
    fn jet(&self, p: DVec3) -> nib_field::Jet {
        self.jets.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.f.jet(p)
    }
    fn bounds(&self) -> nib_field::Aabb {
        self.f.bounds()
    }
    fn iso(&self) -> f64 {
        self.f.iso()
    }
    fn inside(&self) -> nib_field::Inside {
        self.f.inside()
    }
}

#[test]
fn an_accepted_full_step_costs_one_jet_and_no_value() {
    // On a sphere's SDF the first step φ/|∇φ|² ∇φ lands on the sphere: one step, accepted at
    // t = 1. The jet of that trial is the converged point's, so the projection makes exactly
    // two jet calls (start, trial) and no value call, single and batch alike.
    let m = sphere(1.0);
    let c = Counting { f: &m, values: 0.into(), jets: 0.into() };
    let s = Surface::new(&c);
    let cfg = ProjectionConfig::default();
    let pts = [DVec3::new(1.7, 0.2, -0.3), DVec3::new(0.1, 0.4, 0.2), DVec3::new(-0.3, -2.0, 0.9)];
    for &p in &pts {
        c.jets.store(0, std::sync::atomic::Ordering::Relaxed);
        match project(&s, p, &cfg) {
            Projected::Converged { p: q, local, iterations } => {
                assert_eq!(iterations, 1);
                assert!((q.length() - 1.0).abs() < 1e-12 && (local.grad - q).length() < 1e-12);
            }
            r => panic!("expected convergence, got {r:?}"),
        }
        assert_eq!(c.jets.load(std::sync::atomic::Ordering::Relaxed), 2);
    }
    c.jets.store(0, std::sync::atomic::Ordering::Relaxed);
    let batch = project_batch(&s, &pts, &cfg);
    assert!(batch.iter().all(|r| matches!(r, Projected::Converged { iterations: 1, .. })));
    assert_eq!(c.jets.load(std::sync::atomic::Ordering::Relaxed), 2 * pts.len());
    assert_eq!(c.values.load(std::sync::atomic::Ordering::Relaxed), 0);
}

#[test]
fn backtracking_trials_take_values_and_the_accepted_point_one_jet() {
    // Batch and single projections make the same calls per point, also where the full step is
    // rejected: a field f = |p|² − 1 (not a distance) overshoots from far away.
    struct Quad;
    impl Field for Quad {
        fn value(&self, p: DVec3) -> f64 {
            p.length_squared() - 1.0
        }
        fn jet(&self, p: DVec3) -> nib_field::Jet {
            let h = [2.0, 0.0, 0.0, 2.0, 0.0, 2.0];
            nib_field::Jet { v: self.value(p), g: (2.0 * p).to_array(), h }
        }
        fn bounds(&self) -> nib_field::Aabb {
            nib_field::Aabb::around(DVec3::ZERO, DVec3::splat(2.0))
        }
        fn iso(&self) -> f64 {
            0.0
        }
        fn inside(&self) -> nib_field::Inside {
            nib_field::Inside::Below
        }
    }
    let c = Counting { f: &Quad, values: 0.into(), jets: 0.into() };
    let s = Surface::new(&c);
    let cfg = ProjectionConfig::default();
    let pts: Vec<DVec3> = (0..40).map(|i| DVec3::new(0.05 + 0.3 * i as f64, 0.3, -0.2)).collect();
    let single: Vec<_> = pts.iter().map(|&p| project(&s, p, &cfg)).collect();
    let (v1, j1) =
        (c.values.swap(0, std::sync::atomic::Ordering::Relaxed), c.jets.swap(0, std::sync::atomic::Ordering::Relaxed));
    let batch = project_batch(&s, &pts, &cfg);
    let (v2, j2) =
        (c.values.load(std::sync::atomic::Ordering::Relaxed), c.jets.load(std::sync::atomic::Ordering::Relaxed));
    assert_eq!((v1, j1), (v2, j2));
    assert!(v1 > 0, "some full steps were rejected");
    let mut steps = 0;
    for (a, b) in single.iter().zip(&batch) {
        match (a, b) {
            (Projected::Converged { p, iterations, .. }, Projected::Converged { p: q, iterations: k, .. }) => {
                assert_eq!((p, iterations), (q, k));
                assert!((p.length() - 1.0).abs() < 1e-6);
                steps += iterations;
            }
            r => panic!("expected convergence, got {r:?}"),
        }
    }
    // One jet per start and per full-step trial, one more per step accepted after
    // backtracking; one value per backtracking trial.
    let (mut backtracked, mut trials) = (0, 0);
    for &p in &pts {
        project_traced(&s, p, &cfg, &mut |st| {
            if st.t < 1.0 {
                backtracked += 1;
                trials += (st.t.log10() / cfg.delta.log10()).round() as usize;
            }
        });
    }
    assert!(backtracked > 0);
    assert_eq!(j1, pts.len() + steps + backtracked);
    assert_eq!(v1, trials);
}
