//! Known answers for the pipeline: analytic silhouettes, visibility, determinism, metric.

use glam::{DVec2, DVec3};
use nib_field::model::*;
use nib_field::{Field, Surface};
use nib_render::raycast::MarchConfig;
use nib_render::reference::{evaluate, reference};
use nib_render::{render, Camera, Projection, RenderConfig, Renderer, Scene, StrokeClass};
use std::sync::Arc;

fn scene(model: Model, cam: Camera) -> Scene {
    let nodes = model.root().count();
    let mut config = RenderConfig::default();
    config.particles.count = 800;
    Scene { model: Arc::new(model), camera: cam, lights: vec![], config, seed: 7, nodes }
}

fn blob_sphere(big_r: f64) -> (Model, f64) {
    let r = big_r * (1.0 - 0.5f64.powf(1.0 / 3.0)).sqrt();
    let n = Node::Blob(BlobPrim {
        skeleton: Skeleton::Point(DVec3::ZERO),
        radius: big_r,
        strength: 1.0,
        falloff: Falloff::Wyvill,
    });
    (Model::new(n, Family::Blob, None), r)
}

fn cam(eye: DVec3, w: u32, h: u32) -> Camera {
    Camera {
        eye,
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 30.0 },
        width: w,
        height: h,
    }
}

#[test]
fn sphere_silhouette_is_the_analytic_circle() {
    let (m, r) = blob_sphere(1.5);
    let d = 4.0;
    let c = cam(DVec3::new(0.0, 0.0, d), 400, 300);
    let sc = scene(m, c);
    let (drawing, stats) = render(&sc);
    let sil: Vec<_> = drawing.of_class(StrokeClass::Silhouette).collect();
    assert_eq!(sil.len(), 1, "one chain, stats {stats:?}");
    let s = sil[0];
    assert!(s.closed, "the circle closes");
    assert!(s.visible.iter().all(|&v| v), "a sphere's silhouette is entirely visible");
    // Image of a sphere centred on the axis: radius f·tan(asin(r/d)), f = (H/2)/tan(fov/2).
    let f = 150.0 / (15f64.to_radians()).tan();
    let want = f * (r / d).asin().tan();
    let centre = DVec2::new(200.0, 150.0);
    let rms =
        (s.points.iter().map(|p| ((*p - centre).length() - want).powi(2)).sum::<f64>() / s.points.len() as f64).sqrt();
    assert!(rms <= 0.25, "rms {rms} px");
    // Every point satisfies both silhouette equations.
    let surf = Surface::new(&*sc.model);
    for &x in &s.points3 {
        let l = surf.local(x);
        let n = l.normal().unwrap();
        assert!(l.phi.abs() / l.grad.length() < 1e-9);
        assert!(n.dot(c.view_dir(x)).abs() < 1e-8);
    }
    // The chain goes around: its points cover all directions.
    let total: f64 = s.length_px(true);
    assert!((total - std::f64::consts::TAU * want).abs() < 0.01 * total, "length {total}");
}

/// With the eye just outside a sphere and turned to its rim, the silhouette circle's image is
/// some 25 times the image's width; only a stretch of it crosses the image. That stretch is
/// traced at the 2 px step and the rest in steps that grow with the distance from the image, so
/// the chain still closes, on the circle, in a few hundred points (at 2 px all round: ~6,000).
#[test]
fn contour_far_off_the_image_is_traced_coarsely_and_still_closes() {
    let m = Model::new(Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }), Family::Sdf, None);
    let d: f64 = 1.05;
    // The contour circle: plane z = r²/d, radius ρ = r·√(1 − r²/d²).
    let (zc, rho) = (1.0 / d, (1.0 - 1.0 / (d * d)).sqrt());
    let c = Camera { target: DVec3::new(rho, 0.0, zc), ..cam(DVec3::new(0.0, 0.0, d), 400, 300) };
    let (drawing, stats) = render(&scene(m, c));
    let sil: Vec<_> = drawing.of_class(StrokeClass::Silhouette).collect();
    assert_eq!(sil.len(), 1, "one chain, stats {stats:?}");
    let s = sil[0];
    assert!(s.closed, "the circle closes");
    for &x in &s.points3 {
        assert!((x.z - zc).abs() < 1e-6 && (x.truncate().length() - rho).abs() < 1e-6, "{x} off the circle");
    }
    let inside = |p: DVec2| (0.0..=400.0).contains(&p.x) && (0.0..=300.0).contains(&p.y);
    let seen = s.points.iter().filter(|&&p| inside(p)).count();
    assert!(seen > 100, "the stretch across the image is traced finely: {seen} points in it");
    for w in s.points.windows(2) {
        if inside(w[0]) && inside(w[1]) {
            assert!((w[1] - w[0]).length() < 2.5, "in-image spacing {}", (w[1] - w[0]).length());
        }
    }
    assert!(s.points.len() < 1000, "{} points", s.points.len());
}

#[test]
fn orthographic_sphere_silhouette_radius() {
    let m = Model::new(Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }), Family::Sdf, None);
    let c = Camera {
        eye: DVec3::new(3.0, 2.0, 4.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Orthographic { height: 3.0 },
        width: 300,
        height: 300,
    };
    let (drawing, _) = render(&scene(m, c));
    let s = drawing.of_class(StrokeClass::Silhouette).next().unwrap();
    let want = 100.0; // 1 world unit = 100 px
    let rms = (s.points.iter().map(|p| ((*p - DVec2::new(150.0, 150.0)).length() - want).powi(2)).sum::<f64>()
        / s.points.len() as f64)
        .sqrt();
    assert!(rms <= 0.25, "rms {rms}");
}

/// A torus seen obliquely: the outer contour is fully visible; the inner contour is partly
/// hidden by the near part of the tube, and what is hidden is what a ray caster hides.
#[test]
fn oblique_torus_contours_and_hidden_parts() {
    let m = Model::new(Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: 1.0, minor: 0.35 }), Family::Sdf, None);
    let c = cam(DVec3::new(0.0, 2.2, 4.2), 400, 300);
    let sc = scene(m, c);
    let (drawing, stats) = render(&sc);
    let sil: Vec<_> = drawing.of_class(StrokeClass::Silhouette).collect();
    assert!(sil.len() >= 2, "outer and inner contours: {stats:?}");
    let hidden: f64 = sil.iter().map(|s| s.length_px(false)).sum();
    let visible: f64 = sil.iter().map(|s| s.length_px(true)).sum();
    assert!(hidden > 0.02 * visible, "part of the inner contour is hidden ({hidden} vs {visible})");
    assert!(sil.iter().any(|s| s.closed && s.visible.iter().all(|&v| v)), "the outer contour is a visible loop");
    let surf = Surface::new(&*sc.model);
    let march = MarchConfig::for_bounds(&surf.bounds());
    // Visibility agrees with an independent ray cast from the eye at each vertex.
    for s in &sil {
        for (x, &v) in s.points3.iter().zip(&s.visible) {
            let (o, _) = (c.eye, ());
            let d = (*x - o).normalize();
            // A grazing ray to a contour point may miss the surface altogether: then nothing
            // is in front of the point either.
            let hit = nib_render::raycast::first_hit(&surf, &march, o, d, 0.0, f64::INFINITY);
            let reached = hit.is_none_or(|t| t >= (*x - o).length() - 1e-3);
            if reached != v {
                // Allow disagreement only right at a visibility change.
                let i = s.points3.iter().position(|p| p == x).unwrap();
                let near_change = (i.saturating_sub(3)..(i + 4).min(s.visible.len())).any(|j| s.visible[j] != v);
                assert!(near_change, "vertex {i} visible={v} but eye ray says {reached}");
            }
        }
    }
    let rf = reference(&surf, &c, &march, 2);
    let ev = evaluate(&rf, &drawing, 1.0);
    assert!(ev.recall >= 0.99 && ev.precision >= 0.99 && ev.hidden_ink <= 0.005, "{ev:?}");
}

#[test]
fn same_seed_same_drawing_and_particles_persist() {
    let (m, _) = blob_sphere(1.0);
    let c = cam(DVec3::new(1.0, 0.5, 3.0), 200, 150);
    let sc = scene(m, c);
    let (a, _) = render(&sc);
    let (b, _) = render(&sc);
    assert_eq!(a, b);
    let mut r = Renderer::new(sc.clone());
    r.frame(&c);
    let before = r.particles().unwrap().pos.clone();
    r.frame(&c.orbit(0.1));
    let after = &r.particles().unwrap().pos;
    assert_eq!(before.len(), after.len());
    // Relaxed, not re-created: each particle moved by far less than the repulsion radius.
    let rad = r.particles().unwrap().radius;
    assert!(before.iter().zip(after).all(|(p, q)| (*p - *q).length() < rad));
}

#[test]
fn particles_lie_on_the_surface_and_estimate_the_area() {
    let (m, r) = blob_sphere(1.0);
    let surf = Surface::new(&m);
    let c = cam(DVec3::new(0.0, 0.0, 3.0), 100, 100);
    let cfg = nib_render::particles::ParticleConfig { count: 2000, ..Default::default() };
    let march = MarchConfig::for_bounds(&m.bounds());
    let p = nib_render::particles::Particles::init(&surf, &c, &cfg, &march, 3);
    assert_eq!(p.pos.len(), 2000);
    let area = 4.0 * std::f64::consts::PI * r * r;
    assert!((p.area - area).abs() < 0.08 * area, "area {} vs {area}", p.area);
    for x in &p.pos {
        assert!((x.length() - r).abs() < 1e-6 * r);
    }
}

/// A frame's relaxation step starts from the gradient the last step's projection took, not a
/// fresh one: over many frames the particles still lie on the sphere, and still spread over it
/// (no two closer than a fifth of the repulsion radius, and every octant holds some).
#[test]
fn relaxed_particles_stay_on_the_sphere() {
    let (m, r) = blob_sphere(1.0);
    let surf = Surface::new(&m);
    let c = cam(DVec3::new(0.0, 0.0, 3.0), 100, 100);
    let cfg = nib_render::particles::ParticleConfig { count: 1000, ..Default::default() };
    let march = MarchConfig::for_bounds(&m.bounds());
    let mut p = nib_render::particles::Particles::init(&surf, &c, &cfg, &march, 5);
    for _ in 0..40 {
        p.relax(&surf, &c, &cfg);
    }
    assert_eq!(p.pos.len(), 1000);
    for x in &p.pos {
        assert!((x.length() - r).abs() < 1e-9 * r, "{x} is {} off the sphere", x.length() - r);
    }
    let closest = p
        .pos
        .iter()
        .enumerate()
        .map(|(i, a)| {
            p.pos.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, b)| a.distance(*b)).fold(f64::MAX, f64::min)
        })
        .fold(f64::MAX, f64::min);
    assert!(closest > 0.2 * p.radius, "two particles {closest} apart, radius {}", p.radius);
    let mut octants = [0usize; 8];
    for x in &p.pos {
        octants[(x.x > 0.0) as usize + 2 * (x.y > 0.0) as usize + 4 * (x.z > 0.0) as usize] += 1;
    }
    assert!(octants.iter().all(|&n| n > 60), "{octants:?}");
    // The same step from fresh gradients (positions a few ulps off, so nothing is reused, and
    // every particle computed) lands within 1e-6 r of it.
    let mut fresh = p.clone();
    for x in &mut fresh.pos {
        *x *= 1.0 + 1e-15;
    }
    p.relax(&surf, &c, &cfg);
    fresh.relax_every(&surf, &c, &cfg);
    let worst = p.pos.iter().zip(&fresh.pos).map(|(a, b)| a.distance(*b)).fold(0.0, f64::max);
    assert!(worst < 1e-6 * r, "reused gradients moved a particle {worst} from the fresh step");
}

/// Nearest-neighbour distances of particles: their mean and coefficient of variation.
fn spacing(pos: &[DVec3]) -> (f64, f64) {
    let nn: Vec<f64> = pos
        .iter()
        .enumerate()
        .map(|(i, a)| {
            pos.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, b)| a.distance(*b)).fold(f64::MAX, f64::min)
        })
        .collect();
    let mean = nn.iter().sum::<f64>() / nn.len() as f64;
    let var = nn.iter().map(|d| (d - mean) * (d - mean)).sum::<f64>() / nn.len() as f64;
    (mean, var.sqrt() / mean)
}

/// Particles come to rest ([`nib_render::particles::ParticleConfig::still`]): on the sphere and
/// on a union of two spheres (whose crease particles bounced across it for good before each
/// particle's gain halved on turning back) all 1500 stop within 100 frames, more evenly spaced
/// than after the initialisation, and a step that skips the particles none of whose neighbours
/// moved gives the same bits as one that computes every particle.
#[test]
fn particles_come_to_rest_and_skipping_the_resting_ones_changes_no_bit() {
    let (sphere, _) = blob_sphere(1.0);
    let two = Node::op(
        Op::Union,
        vec![
            Node::Sdf(SdfPrim::Sphere { center: DVec3::new(-0.5, 0.0, 0.0), radius: 1.0 }),
            Node::Sdf(SdfPrim::Sphere { center: DVec3::new(0.5, 0.0, 0.0), radius: 0.8 }),
        ],
        Family::Sdf,
    );
    let union = Model::new(two, Family::Sdf, None);
    let c = cam(DVec3::new(0.0, 0.0, 3.0), 100, 100);
    let cfg = nib_render::particles::ParticleConfig { count: 1500, ..Default::default() };
    for (name, m) in [("sphere", &sphere), ("union", &union)] {
        let surf = Surface::new(m);
        let march = MarchConfig::for_bounds(&m.bounds());
        let mut p = nib_render::particles::Particles::init(&surf, &c, &cfg, &march, 5);
        let (_, cv0) = spacing(&p.pos);
        let mut all = p.clone();
        let bits = |v: &[DVec3]| v.iter().map(|x| x.to_array().map(f64::to_bits)).collect::<Vec<_>>();
        let mut moving = vec![];
        for f in 0..100 {
            p.relax(&surf, &c, &cfg);
            all.relax_every(&surf, &c, &cfg);
            assert_eq!(bits(&p.pos), bits(&all.pos), "{name} frame {f}: skipping changed a position");
            moving.push(p.moved.iter().filter(|&&m| m).count());
            if f == 10 {
                // Measures taken while particles move: the ones that move after are taken again.
                p.measure(&surf, true);
            }
        }
        assert!(moving.contains(&0) && moving[99] == 0, "{name}: still moving: {moving:?}");
        let (mean, cv) = spacing(&p.pos);
        assert!(cv < cv0 && cv < 0.08, "{name}: spacing varies by {cv:.3} (after the initialisation {cv0:.3})");
        assert!(mean > 0.8 * p.radius, "{name}: neighbours {mean} apart, radius {}", p.radius);
        for x in &p.pos {
            assert!(surf.phi(*x).abs() < 1e-9, "{name}: {x} off the surface");
        }
        // The measures of particles at rest are the surface's own bits.
        p.measure(&surf, true);
        let vbits = |n: Option<DVec3>| n.map(|n| n.to_array().map(f64::to_bits));
        for ((x, n), k) in p.pos.iter().zip(p.normals()).zip(p.curvatures()) {
            assert_eq!(vbits(*n), vbits(surf.normal(*x)));
            assert_eq!(k.map(|k| k.k1.to_bits()), surf.curvature(*x).map(|k| k.k1.to_bits()));
        }
    }
}

/// Interior marks sit on front-facing, visible surface points and hug the surface; the same
/// particles give the same marks every time (the ε blend depends only on the index).
#[test]
fn interior_marks_hug_the_surface_and_are_deterministic() {
    let (m, r) = blob_sphere(1.5);
    let c = cam(DVec3::new(0.0, 1.0, 4.0), 300, 300);
    let mut sc = scene(m, c);
    sc.config.interior = nib_render::interior::InteriorConfig {
        enabled: true,
        measure: nib_render::interior::Measure::Light,
        lower: 0.0,
        upper: 1.0,
        length_px: 12.0,
        ..Default::default()
    };
    sc.lights = vec![nib_render::Light { position: DVec3::new(3.0, 3.0, 3.0), intensity: 1.0 }];
    let (a, st) = render(&sc);
    let (b, _) = render(&sc);
    assert_eq!(a, b);
    let marks: Vec<_> = a.of_class(StrokeClass::Interior).collect();
    assert!(marks.len() > 20, "{st:?}");
    assert_eq!(marks.len(), st.interior_marks);
    for mk in &marks {
        let mid = mk.points3[mk.points3.len() / 2];
        assert!((mid.length() - r).abs() < 1e-6, "mark centred on the surface");
        assert!(mid.dot(c.view_dir(mid)) < 0.0, "front-facing");
        let len = (mk.points3[0] - *mk.points3.last().unwrap()).length();
        for p in &mk.points3 {
            // A parabola on a sphere: off by at most ~κ³h⁴/8.
            assert!((p.length() - r).abs() < 1e-3 * len, "hugs the sphere");
        }
    }
}

/// [F05] §9.1: surfels never hide a visible contour (the discs sit a sagitta under the
/// surface), still hide what is behind the solid, and agree with ray casting on the torus.
#[test]
fn surfel_hidden_lines_match_ray_casting() {
    use nib_render::HiddenLines;
    let (m, _) = blob_sphere(1.5);
    let mut sc = scene(m, cam(DVec3::new(0.0, 0.0, 4.0), 400, 300));
    sc.config.hidden = HiddenLines::Surfel;
    let (drawing, stats) = render(&sc);
    assert!(stats.surfels > 700, "{stats:?}");
    let sil: Vec<_> = drawing.of_class(StrokeClass::Silhouette).collect();
    assert!(sil.iter().all(|s| s.visible.iter().all(|&v| v)), "the sphere's own surfels hide nothing of its contour");

    let m = Model::new(Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: 1.0, minor: 0.35 }), Family::Sdf, None);
    let c = cam(DVec3::new(0.0, 2.2, 4.2), 400, 300);
    let mut sc = scene(m, c);
    sc.config.hidden = HiddenLines::Surfel;
    sc.config.compare_hidden = true;
    let (drawing, stats) = render(&sc);
    let a = stats.agreement.expect("compare_hidden reports agreement");
    assert!(a.counts[0] > 100 && a.silhouette >= 0.94, "{a:?}");
    let hidden: f64 = drawing.of_class(StrokeClass::Silhouette).map(|s| s.length_px(false)).sum();
    assert!(hidden > 10.0, "the far part of the inner contour is hidden by surfels");
    let surf = Surface::new(&*sc.model);
    let march = MarchConfig::for_bounds(&surf.bounds());
    let ev = evaluate(&reference(&surf, &c, &march, 2), &drawing, 1.0);
    // Approximate by design: a pixel of leak next to the occluding outline is allowed.
    assert!(ev.recall >= 0.98 && ev.precision >= 0.98 && ev.hidden_ink <= 0.015, "{ev:?}");
}

/// [F05] §9.1: a disc's z-buffer footprint is the ellipse it projects to, at the depth of the
/// plane under each pixel — checked against a per-pixel ray–plane intersection, for a tilted
/// disc in perspective and in orthographic projection.
#[test]
fn surfel_zbuffer_depth_is_the_disc_plane_under_each_pixel() {
    use nib_render::surfels::{Surfel, ZBuffer};
    for projection in [Projection::Perspective { fov_y_deg: 30.0 }, Projection::Orthographic { height: 3.0 }] {
        let c = Camera { projection, ..cam(DVec3::new(0.3, 0.4, 4.0), 160, 120) };
        let disc = Surfel::disc(DVec3::new(0.2, -0.1, 0.3), DVec3::new(0.3, 0.2, 1.0).normalize(), 0.5);
        let zb = ZBuffer::draw(&c, &[disc]);
        let (depth, fragments) = zb.raster();
        let (mut inside, mut checked) = (0, 0);
        for y in 0..c.height {
            for x in 0..c.width {
                let (o, d) = c.ray(DVec2::new(x as f64 + 0.5, y as f64 + 0.5));
                let s = (disc.center - o).dot(disc.normal) / d.dot(disc.normal);
                let hit = o + d * s;
                let want = (hit.distance(disc.center) <= disc.radius).then(|| c.project(hit).depth);
                let got = depth[(y * c.width + x) as usize];
                assert_eq!(got.to_bits(), zb.depth_at(x, y).to_bits(), "on demand = whole buffer");
                // Pixels whose ray grazes the rim by a hair may go either way.
                if (hit.distance(disc.center) - disc.radius).abs() < 1e-9 {
                    continue;
                }
                checked += 1;
                match want {
                    Some(t) => {
                        inside += 1;
                        assert!((got - t).abs() < 1e-9 * t, "{projection:?} ({x}, {y}): {got} vs {t}");
                    }
                    None => assert!(got.is_infinite(), "{projection:?} ({x}, {y}) is outside the disc: {got}"),
                }
            }
        }
        assert!(inside > 500 && checked > 19000, "{inside} of {checked}");
        assert_eq!(fragments, inside);
    }
}

/// [F05] §9.1 on a torus, saddles included: the curved surfels cover the visible surface away
/// from its outlines without holes and never stand in front of it (so they cannot hide a point
/// of it), and they leave fewer holes than flat discs, which must stay small where the surface
/// bends.
#[test]
fn curved_surfels_cover_the_torus_and_never_stand_in_front_of_it() {
    use nib_render::particles::{ParticleConfig, Particles};
    use nib_render::surfels::{surfels, SurfelConfig, ZBuffer};
    let m = Model::new(Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: 1.0, minor: 0.35 }), Family::Sdf, None);
    let c = cam(DVec3::new(0.0, 2.2, 4.2), 400, 300);
    let s = Surface::new(&m);
    let march = MarchConfig::for_bounds(&s.bounds());
    let parts = Particles::init(&s, &c, &ParticleConfig { count: 300, ..Default::default() }, &march, 5);
    let truth: Vec<Option<f64>> = (0..c.width * c.height)
        .map(|k| {
            let (o, d) = c.ray(DVec2::new((k % c.width) as f64 + 0.5, (k / c.width) as f64 + 0.5));
            nib_render::raycast::first_hit(&s, &march, o, d, 0.0, f64::INFINITY).map(|t| c.project(o + d * t).depth)
        })
        .collect();
    // Pixels of the surface at least 3 px from any miss (outlines and the hole).
    let (w, h) = (c.width as i64, c.height as i64);
    const B: i64 = 8;
    let inner = |k: usize| {
        let (x, y) = (k as i64 % w, k as i64 / w);
        (-B..=B).all(|dy| {
            (-B..=B).all(|dx| {
                let (a, b) = (x + dx, y + dy);
                a >= 0 && b >= 0 && a < w && b < h && truth[(a + b * w) as usize].is_some()
            })
        })
    };
    let holes = |curved: bool| {
        let cfg = SurfelConfig { curved, ..Default::default() };
        let zb = ZBuffer::draw(&c, &surfels(&s, &c, &cfg, &parts.pos, parts.radius, &[]));
        let (depth, _) = zb.raster();
        let (mut n, mut holes) = (0, 0);
        for (k, t) in truth.iter().enumerate() {
            let Some(t) = *t else { continue };
            assert!(depth[k] >= t - 1e-9 * t, "curved {curved}: pixel {k}: surfel depth {} in front of {t}", depth[k]);
            if inner(k) {
                n += 1;
                holes += usize::from(depth[k].is_infinite());
            }
        }
        assert!(n > 20_000, "{n} inner pixels");
        holes as f64 / n as f64
    };
    let (curved, flat) = (holes(true), holes(false));
    assert!(curved < 0.002, "curved surfels leave {:.2} % of the surface uncovered", 100.0 * curved);
    assert!(curved < 0.5 * flat, "curved {:.3} % against flat {:.3} %", 100.0 * curved, 100.0 * flat);
}
