//! Known answers for ray marching by ranges (`Field::has_ranges`, a large blend): a sphere's
//! crossings, first hit and occlusion where the ray also passes through a field of 299 weak
//! primitives (each below the iso-value, none overlapping) that the bounds skip without finding
//! a crossing; the same answers as the sphere alone, which marches by Lipschitz strides.

use glam::DVec3;
use nib_field::model::*;
use nib_field::{Field, Surface};
use nib_render::raycast::{blocked, crossings, first_hit_tol, MarchConfig};

fn prim(c: DVec3, radius: f64, strength: f64) -> Node {
    Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius, strength, falloff: Falloff::Wyvill })
}

#[test]
fn a_sphere_behind_a_field_of_weak_primitives_is_found_where_it_is() {
    let sphere = || prim(DVec3::ZERO, 2.0, 1.0);
    // 299 supports 0.4 wide, 0.5 apart, strength 0.4 < iso 0.5, in front of the sphere (x < 0).
    let mut kids = vec![sphere()];
    for i in 0..299 {
        let (a, b, c) = (i % 10, (i / 10) % 6, i / 60);
        kids.push(prim(DVec3::new(-8.0 + 0.5 * a as f64, -1.25 + 0.5 * b as f64, -1.0 + 0.5 * c as f64), 0.2, 0.4));
    }
    let big = Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None);
    let alone = Model::new(sphere(), Family::Blob, None);
    assert!(big.has_ranges() && !alone.has_ranges());
    let radius = 2.0 * (1.0 - 0.5f64.cbrt()).sqrt();
    for m in [&big, &alone] {
        let s = Surface::new(m);
        // The same step for both: the big model's box is larger.
        let march = MarchConfig::for_bounds(&Surface::new(&alone).bounds());
        let tol = 1e-9 * march.step;
        for (y, z) in [(0.0, 0.0), (0.3, 0.1), (-0.25, 0.4), (0.5, -0.05)] {
            let (o, d) = (DVec3::new(-9.0, y, z), DVec3::X);
            let half = (radius * radius - y * y - z * z).sqrt();
            let t = crossings(&s, &march, o, d, 0.0, 12.0, tol);
            assert_eq!(t.len(), 2, "crossings {t:?} at ({y}, {z})");
            for (got, want) in t.iter().zip([9.0 - half, 9.0 + half]) {
                assert!((got - want).abs() <= tol, "({y}, {z}): crossing {got} vs {want}");
            }
            let hit = first_hit_tol(&s, &march, o, d, 0.0, 12.0, tol).expect("the ray hits the sphere");
            assert!((hit - (9.0 - half)).abs() <= tol, "({y}, {z}): first hit {hit} vs {}", 9.0 - half);
            // From beside the sphere's far side back through the weak field: blocked by the sphere.
            assert!(blocked(&s, &march, DVec3::new(3.0, y, z), -DVec3::X, 0.0, 12.0));
            // A ray above the sphere through the weak field: clear.
            assert!(!blocked(&s, &march, DVec3::new(3.0, radius + 0.1, z), -DVec3::X, 0.0, 12.0));
        }
    }
}
