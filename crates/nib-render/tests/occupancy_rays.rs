//! Known answers for rays walked by proven grid cells ([`nib_field::occupancy`]): first hits on
//! a sphere at its analytic distance, occlusion by a ring, and, on a CSG model, the same
//! answers as the walk by Lipschitz strides for rays from every side (both sample the same
//! tolerance, the march step, near the surface).

use glam::DVec3;
use nib_field::model::*;
use nib_field::{Occupancy, Surface};
use nib_render::raycast::{blocked, first_hit_tol, MarchConfig};

fn sdf(n: Node) -> Model {
    Model::new(n, Family::Sdf, None)
}

#[test]
fn a_sphere_is_hit_where_it_is_and_a_ring_hides_what_lies_behind_it() {
    let m = sdf(Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }));
    let plain = Surface::new(&m);
    let march = MarchConfig::for_bounds(&plain.bounds());
    let occ = Occupancy::build(&plain, 3.0 * march.step).expect("a grid");
    let s = plain.with_occupancy(Some(&occ));
    let tol = 1e-9 * march.step;
    for (y, z) in [(0.0, 0.0), (0.3, 0.1), (-0.6, 0.4), (0.7, -0.65)] {
        let (o, d) = (DVec3::new(-5.0, y, z), DVec3::X);
        let want = 5.0 - (1.0 - y * y - z * z).sqrt();
        let hit = first_hit_tol(&s, &march, o, d, 0.0, 12.0, tol).expect("the ray hits the sphere");
        assert!((hit - want).abs() <= tol, "({y}, {z}): {hit} vs {want}");
    }
    assert_eq!(first_hit_tol(&s, &march, DVec3::new(-5.0, 1.01, 0.0), DVec3::X, 0.0, 12.0, tol), None);

    // A torus in the plane x = 0: a point behind its tube is hidden from the eye at x = −5,
    // one behind its hole is not.
    let torus = Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: 1.0, minor: 0.25 });
    let m =
        sdf(Node::transform(glam::DMat3::from_rotation_z(-std::f64::consts::FRAC_PI_2), DVec3::ZERO, torus).unwrap());
    let plain = Surface::new(&m);
    let march = MarchConfig::for_bounds(&plain.bounds());
    let occ = Occupancy::build(&plain, 3.0 * march.step).expect("a grid");
    assert!(occ.counts()[1] > 0, "the tube has proven inside cells: {:?}", occ.counts());
    let s = plain.with_occupancy(Some(&occ));
    let eye = DVec3::new(-5.0, 0.0, 0.0);
    let to_eye = |p: DVec3| ((eye - p).normalize(), (eye - p).length());
    for (p, hidden) in
        [(DVec3::new(0.6, 1.0, 0.0), true), (DVec3::new(0.6, 0.0, -1.0), true), (DVec3::new(0.6, 0.1, 0.2), false)]
    {
        let (d, len) = to_eye(p);
        assert_eq!(blocked(&s, &march, p, d, 0.0, len), hidden, "{p}");
        assert_eq!(blocked(&plain, &march, p, d, 0.0, len), hidden, "{p} without the grid");
    }
}

#[test]
fn rays_by_cells_find_what_rays_by_strides_find() {
    // A torus minus a box, a ball in its hole, a capsule through it.
    let torus = Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: 1.0, minor: 0.35 });
    let cut = Node::Sdf(SdfPrim::Box { center: DVec3::new(0.8, 0.0, 0.0), half: DVec3::splat(0.4), round: 0.0 });
    let ball = Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 0.3 });
    let rod = Node::Sdf(SdfPrim::Capsule { a: DVec3::new(0.0, -1.2, 0.0), b: DVec3::new(0.0, 1.2, 0.0), radius: 0.08 });
    let ring = Node::op(Op::Difference, vec![torus, cut], Family::Sdf);
    let m = sdf(Node::op(Op::Union, vec![ring, ball, rod], Family::Sdf));
    let plain = Surface::new(&m);
    let march = MarchConfig::for_bounds(&plain.bounds());
    let occ = Occupancy::build(&plain, 3.0 * march.step).expect("a grid");
    let s = plain.with_occupancy(Some(&occ));
    let tol = 1e-9 * march.step;
    let (mut hits, mut hidden, mut n) = (0, 0, 0);
    for i in 0..40 {
        for j in 0..40 {
            // Eyes round the model, rays through a grid of points about it.
            let a = i as f64 * 0.157;
            let eye = DVec3::new(4.0 * a.cos(), 1.5 * (0.3 * i as f64).sin(), 4.0 * a.sin());
            let target = DVec3::new(-1.3 + 2.6 * (j % 8) as f64 / 7.0, -1.3 + 2.6 * (j / 8) as f64 / 4.0, 0.2);
            let d = (target - eye).normalize();
            let by_cells = first_hit_tol(&s, &march, eye, d, 0.0, 20.0, tol);
            let by_strides = first_hit_tol(&plain, &march, eye, d, 0.0, 20.0, tol);
            match (by_cells, by_strides) {
                (Some(a), Some(b)) => {
                    assert!((a - b).abs() <= 2.0 * tol, "eye {eye} dir {d}: {a} vs {b}");
                    hits += 1;
                }
                (None, None) => {}
                other => panic!("eye {eye} dir {d}: {other:?}"),
            }
            // Occlusion from the target towards the eye.
            let (back, len) = ((eye - target).normalize(), (eye - target).length());
            let (x, y) = (blocked(&s, &march, target, back, 0.0, len), blocked(&plain, &march, target, back, 0.0, len));
            assert_eq!(x, y, "from {target} to {eye}");
            hidden += x as usize;
            n += 1;
        }
    }
    // Both answers occur often: the comparison is not vacuous.
    assert!(hits > n / 4 && hits < n, "{hits} of {n}");
    assert!(hidden > n / 10 && hidden < n, "{hidden} of {n}");
}

/// A renderer classifies its grid on the second frame of a sequence, not for a single view,
/// and not for a blend that marches by ranges; the orbit's frames are drawn either way.
#[test]
fn a_sequence_gets_its_grid_on_the_second_frame_and_a_large_blend_none() {
    use nib_render::{RenderConfig, Renderer, Scene};
    use std::sync::Arc;
    let scene = |root: Node| {
        let model = Model::new(root, Family::Blob, None);
        let nodes = model.root().count();
        let mut config = RenderConfig::default();
        config.particles.count = 400;
        let camera = nib_render::Camera {
            eye: DVec3::new(0.0, 0.5, 5.0),
            target: DVec3::ZERO,
            up: DVec3::Y,
            projection: nib_render::Projection::Perspective { fov_y_deg: 40.0 },
            width: 200,
            height: 160,
        };
        Scene { model: Arc::new(model), camera, lights: vec![], config, seed: 1, nodes }
    };
    let blob = |c: DVec3, r: f64| {
        Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius: r, strength: 1.0, falloff: Falloff::Wyvill })
    };
    // Two blobs cut by a third: CSG, no ranges.
    let csg = Node::op(
        Op::Difference,
        vec![
            Node::op(
                Op::Blend,
                vec![blob(DVec3::new(-0.4, 0.0, 0.0), 1.0), blob(DVec3::new(0.5, 0.0, 0.0), 1.0)],
                Family::Blob,
            ),
            blob(DVec3::new(0.0, 0.9, 0.0), 0.6),
        ],
        Family::Blob,
    );
    // 300 small blobs in one blend: marched by ranges.
    let many = Node::op(
        Op::Blend,
        (0..300)
            .map(|i| blob(DVec3::new((i % 20) as f64 * 0.1 - 1.0, (i / 20) as f64 * 0.1 - 0.7, 0.0), 0.15))
            .collect(),
        Family::Blob,
    );
    for (root, grid) in [(csg, true), (many, false)] {
        let sc = scene(root);
        let cam = sc.camera;
        let mut r = Renderer::new(sc);
        let (d, _) = r.frame(&cam);
        assert!(r.occupancy().is_none(), "a single view walks without the grid");
        assert!(!d.strokes.is_empty());
        let (d, _) = r.frame(&cam.orbit(3f64.to_radians()));
        assert_eq!(r.occupancy().is_some(), grid);
        assert!(!d.strokes.is_empty());
    }
}
