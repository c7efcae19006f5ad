//! Known answers for fields: exact derivatives, BVH = brute force, analytic curvatures.

use glam::{DMat3, DVec3};
use nib_field::model::*;
use nib_field::{Field, Surface};
use proptest::prelude::*;

fn blob(s: Skeleton, r: f64) -> Node {
    Node::Blob(BlobPrim { skeleton: s, radius: r, strength: 1.0, falloff: Falloff::Wyvill })
}

fn blob_zoo() -> Vec<(&'static str, Model)> {
    let n = DVec3::new(0.3, 1.0, 0.2).normalize();
    let prims = vec![
        ("point", blob(Skeleton::Point(DVec3::new(0.1, 0.0, 0.0)), 1.2)),
        ("ellipsoid", blob(Skeleton::Ellipsoid { center: DVec3::ZERO, scale: DVec3::new(1.5, 0.7, 1.0) }, 1.0)),
        ("segment", blob(Skeleton::Segment(DVec3::new(-0.5, 0.0, 0.0), DVec3::new(0.6, 0.3, 0.1)), 0.9)),
        ("ring", blob(Skeleton::Ring { center: DVec3::ZERO, normal: n, radius: 0.7 }, 0.6)),
        ("disc", blob(Skeleton::Disc { center: DVec3::ZERO, normal: n, radius: 0.5 }, 0.6)),
        (
            "soft",
            Node::Blob(BlobPrim {
                skeleton: Skeleton::Point(DVec3::ZERO),
                radius: 1.0,
                strength: 1.0,
                falloff: Falloff::Soft,
            }),
        ),
    ];
    let a = || blob(Skeleton::Point(DVec3::new(-0.3, 0.0, 0.0)), 1.0);
    let b = || blob(Skeleton::Point(DVec3::new(0.35, 0.1, 0.0)), 0.9);
    let f = Family::Blob;
    let mut v: Vec<(&str, Model)> = prims.into_iter().map(|(s, p)| (s, Model::new(p, f, None))).collect();
    for (name, op) in [
        ("blend", Op::Blend),
        ("ricci", Op::Ricci(3.0)),
        ("union", Op::Union),
        ("intersection", Op::Intersection),
        ("difference", Op::Difference),
    ] {
        v.push((name, Model::new(Node::op(op, vec![a(), b()], f), f, None)));
    }
    v.push(("twist", Model::new(Node::Warp(Warp::Twist { rate: 1.3 }, Box::new(b())), f, None)));
    v.push(("taper", Model::new(Node::Warp(Warp::Taper { rate: 0.4 }, Box::new(b())), f, None)));
    v.push(("bend", Model::new(Node::Warp(Warp::Bend { rate: 0.8 }, Box::new(b())), f, None)));
    let m = DMat3::from_cols(DVec3::new(1.2, 0.1, 0.0), DVec3::new(-0.2, 0.9, 0.3), DVec3::new(0.0, 0.1, 1.1));
    v.push(("transform", Model::new(Node::transform(m, DVec3::new(0.1, -0.2, 0.3), b()).unwrap(), f, None)));
    v
}

fn sdf_zoo() -> Vec<(&'static str, Model)> {
    let f = Family::Sdf;
    let sph = || Node::Sdf(SdfPrim::Sphere { center: DVec3::new(0.2, 0.0, 0.0), radius: 0.8 });
    let bx = || Node::Sdf(SdfPrim::Box { center: DVec3::ZERO, half: DVec3::new(0.6, 0.5, 0.7), round: 0.0 });
    let mut v = vec![
        ("sphere", sph()),
        ("box", bx()),
        ("roundbox", Node::Sdf(SdfPrim::Box { center: DVec3::ZERO, half: DVec3::new(0.6, 0.5, 0.7), round: 0.15 })),
        ("torus", Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: 0.8, minor: 0.3 })),
        (
            "capsule",
            Node::Sdf(SdfPrim::Capsule { a: DVec3::new(-0.4, 0.0, 0.0), b: DVec3::new(0.5, 0.2, 0.0), radius: 0.3 }),
        ),
        ("cylinder", Node::Sdf(SdfPrim::Cylinder { center: DVec3::ZERO, radius: 0.5, half_height: 0.7 })),
        ("plane", Node::Sdf(SdfPrim::Plane { normal: DVec3::new(0.0, 0.6, 0.8), offset: 0.1 })),
    ];
    for (name, op) in [
        ("sdf-union", Op::Union),
        ("sdf-intersection", Op::Intersection),
        ("sdf-difference", Op::Difference),
        ("smooth-union", Op::SmoothUnion(0.3)),
        ("smooth-intersection", Op::SmoothIntersection(0.3)),
        ("smooth-difference", Op::SmoothDifference(0.3)),
    ] {
        v.push((name, Node::op(op, vec![sph(), bx()], f)));
    }
    v.into_iter().map(|(s, n)| (s, Model::new(n, f, None))).collect()
}

/// Central differences of the value (for the gradient) and of the exact gradient (for the
/// Hessian) agree with the jets, away from kinks where the field is not smooth.
fn check_derivatives(name: &str, m: &Model, p: DVec3) -> Result<bool, TestCaseError> {
    let h = 1e-5;
    let j = m.jet(p);
    prop_assert!((j.v - m.value(p)).abs() <= 1e-12 * (1.0 + j.v.abs()), "{name}: value");
    for a in 0..3 {
        let mut e = DVec3::ZERO;
        e[a] = h;
        let (fp, fm) = (m.jet(p + e), m.jet(p - e));
        // Skip points where a kink (max/min switch, clamp, support edge) lies within the
        // stencil: there the second differences at two step sizes disagree. This test uses the
        // values only, so a wrong jet can never cause a skip.
        let (f2p, f2m) = (m.value(p + 2.0 * e), m.value(p - 2.0 * e));
        let s1 = (fp.v - 2.0 * j.v + fm.v) / (h * h);
        let s2 = (f2p - 2.0 * j.v + f2m) / (4.0 * h * h);
        if (s1 - s2).abs() > 1e-3 * (1.0 + s1.abs()) {
            return Ok(false);
        }
        let d = (fp.v - fm.v) / (2.0 * h);
        prop_assert!((d - j.g[a]).abs() < 1e-6 * (1.0 + d.abs()), "{name}: d/d{a} fd {d} vs jet {}", j.g[a]);
        let dh = (fp.grad() - fm.grad()) / (2.0 * h);
        let col = j.hess().col(a);
        prop_assert!((dh - col).length() < 1e-5 * (1.0 + dh.length()), "{name}: H col {a} fd {dh} vs jet {col}");
    }
    Ok(true)
}

/// The kink filter above must not make the derivative test vacuous: most points get checked.
#[test]
fn derivative_check_covers_most_points() {
    let mut rng = fastish(11);
    for (name, m) in blob_zoo().iter().chain(sdf_zoo().iter()) {
        let mut checked = 0;
        let mut nonzero = 0;
        for _ in 0..300 {
            let p = DVec3::new(rng(), rng(), rng()) * 2.4 - DVec3::splat(1.2);
            if m.value(p) == 0.0 {
                continue;
            }
            nonzero += 1;
            if check_derivatives(name, m, p).unwrap() {
                checked += 1;
            }
        }
        assert!(checked * 10 >= nonzero * 8, "{name}: only {checked} of {nonzero} points checked");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn derivatives_match_finite_differences(x in -1.2f64..1.2, y in -1.2f64..1.2, z in -1.2f64..1.2) {
        let p = DVec3::new(x, y, z);
        for (name, m) in blob_zoo().iter().chain(sdf_zoo().iter()) {
            check_derivatives(name, m, p)?;
        }
    }

    #[test]
    fn batch_equals_single(x in -1.5f64..1.5, y in -1.5f64..1.5, z in -1.5f64..1.5) {
        for (name, m) in blob_zoo().iter().chain(sdf_zoo().iter()) {
            let xs: Vec<f64> = (0..11).map(|i| x + 0.1 * i as f64).collect();
            let ys = vec![y; 11];
            let zs: Vec<f64> = (0..11).map(|i| z - 0.05 * i as f64).collect();
            let mut v = vec![0.0; 11];
            let mut j = vec![nib_field::Jet::default(); 11];
            m.values(&xs, &ys, &zs, &mut v);
            m.jets(&xs, &ys, &zs, &mut j);
            for i in 0..11 {
                let p = DVec3::new(xs[i], ys[i], zs[i]);
                prop_assert!((v[i] - m.value(p)).abs() < 1e-12, "{name}");
                prop_assert!((j[i].grad() - m.jet(p).grad()).length() < 1e-12, "{name}");
            }
        }
    }
}

/// A blend of many primitives: the BVH-culled value equals the brute-force sum.
#[test]
fn bvh_blend_equals_brute_force() {
    let mut rng = fastish(7);
    let kids: Vec<Node> = (0..2000)
        .map(|_| {
            let c = DVec3::new(rng(), rng(), rng()) * 10.0;
            blob(Skeleton::Point(c), 0.3 + 0.5 * rng())
        })
        .collect();
    let m = Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None);
    let mut xs = vec![];
    let (mut ys, mut zs) = (vec![], vec![]);
    for _ in 0..400 {
        let p = DVec3::new(rng(), rng(), rng()) * 10.0;
        let (a, b) = (m.value(p), m.value_brute_force(p));
        assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{a} vs {b} at {p}");
        xs.push(p.x);
        ys.push(p.y);
        zs.push(p.z);
    }
    let mut out = vec![0.0; xs.len()];
    m.values(&xs, &ys, &zs, &mut out);
    for i in 0..xs.len() {
        let b = m.value_brute_force(DVec3::new(xs[i], ys[i], zs[i]));
        assert!((out[i] - b).abs() <= 1e-12 * (1.0 + b.abs()));
    }
}

fn fastish(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed.wrapping_mul(0x9E3779B97F4A7C15) | 1;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn sphere_curvature_is_inverse_radius() {
    // BlobTree point: Wyvill (1 − d²/R²)³ = 1/2 at d = R·sqrt(1 − 2^(−1/3)).
    let big_r = 2.0;
    let r = big_r * (1.0 - 0.5f64.powf(1.0 / 3.0)).sqrt();
    let m = Model::new(blob(Skeleton::Point(DVec3::ZERO), big_r), Family::Blob, None);
    let s = Surface::new(&m);
    let mut rng = fastish(3);
    for _ in 0..50 {
        let d = DVec3::new(rng() - 0.5, rng() - 0.5, rng() - 0.5).normalize();
        let p = d * r;
        assert!(s.phi(p).abs() < 1e-12);
        let c = s.curvature(p).unwrap();
        assert!((c.normal - d).length() < 1e-12, "outward normal");
        assert!(((c.k1 - 1.0 / r) * r).abs() < 1e-8 && ((c.k2 - 1.0 / r) * r).abs() < 1e-8);
        assert!(c.umbilic && c.k1.is_finite() && c.d1.is_finite());
        assert!(((c.mean() - 1.0 / r) * r).abs() < 1e-8 && ((c.gaussian() * r * r) - 1.0).abs() < 1e-8);
    }
}

#[test]
fn torus_principal_curvatures_and_directions() {
    let (big, small) = (1.0, 0.3);
    let m = Model::new(Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: big, minor: small }), Family::Sdf, None);
    let s = Surface::new(&m);
    for i in 0..24 {
        for j in 0..7 {
            let u = i as f64 * 0.26 + 0.1; // around the y axis
            let v = j as f64 * 0.9 + 0.05; // around the tube
            let radial = DVec3::new(u.cos(), 0.0, u.sin());
            let n = radial * v.cos() + DVec3::Y * v.sin();
            let p = radial * big + n * small;
            let c = s.curvature(p).unwrap();
            let k_tube = 1.0 / small;
            let k_ring = v.cos() / (big + small * v.cos());
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
            assert!(rel(c.k1, k_tube) < 1e-8, "k1 {} vs {}", c.k1, k_tube);
            assert!(rel(c.k2, k_ring) < 1e-8, "k2 {} vs {} at v={v}", c.k2, k_ring);
            // The tube direction is the meridian, orthogonal to the ring direction.
            let ring_dir = DVec3::new(-u.sin(), 0.0, u.cos());
            assert!(c.d1.dot(ring_dir).abs() < 1e-6, "d1 is the meridian");
            assert!(c.d2.dot(ring_dir).abs() > 1.0 - 1e-6);
        }
    }
}

#[test]
fn singular_transform_is_refused() {
    let b = blob(Skeleton::Point(DVec3::ZERO), 1.0);
    assert!(Node::transform(DMat3::ZERO, DVec3::ZERO, b).is_none());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(100))]
    /// The Lipschitz bound over a box is never below the gradient norm inside it.
    #[test]
    fn lipschitz_bounds_the_gradient(x in -1.2f64..1.2, y in -1.2f64..1.2, z in -1.2f64..1.2, h in 0.01f64..0.5) {
        let c = DVec3::new(x, y, z);
        let b = nib_field::Aabb::around(c, DVec3::splat(h));
        for (name, m) in blob_zoo().iter().chain(sdf_zoo().iter()) {
            let l = m.lipschitz(&b);
            for p in b.corners().iter().chain(std::iter::once(&c)) {
                let g = m.jet(*p).grad().length();
                prop_assert!(g <= l * (1.0 + 1e-9) + 1e-12, "{name}: |grad| {g} > bound {l} at {p}");
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// A blend large enough for a BVH bounds its gradient by the sum over exactly the children
    /// whose support meets the box (found by the BVH, not a scan): the same number as summing
    /// over every overlapping child by hand, and 0 far from all of them.
    #[test]
    fn blend_lipschitz_through_the_bvh_is_the_sum_over_overlapping_children(
        x in -2.0f64..2.0, y in -2.0f64..2.0, z in -2.0f64..2.0, h in 0.01f64..1.0, seed in 0u64..100,
    ) {
        // A 64-bit LCG: deterministic centres and radii from the seed.
        let mut st = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        let mut rnd = move || {
            st = st.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (st >> 11) as f64 / (1u64 << 53) as f64
        };
        let kids: Vec<Node> = (0..200)
            .map(|_| {
                let c = DVec3::new(rnd() * 4.0 - 2.0, rnd() * 4.0 - 2.0, rnd() * 4.0 - 2.0);
                blob(Skeleton::Point(c), 0.2 + 0.3 * rnd())
            })
            .collect();
        let by_hand = |b: &nib_field::Aabb| -> f64 {
            kids.iter().filter(|k| k.bounds().overlaps(b)).map(|k| k.lipschitz(Family::Blob, b)).sum()
        };
        let node = Node::op(Op::Blend, kids.clone(), Family::Blob);
        let b = nib_field::Aabb::around(DVec3::new(x, y, z), DVec3::splat(h));
        prop_assert_eq!(node.lipschitz(Family::Blob, &b), by_hand(&b));
        let far = nib_field::Aabb::around(DVec3::splat(10.0), DVec3::splat(h));
        prop_assert_eq!(node.lipschitz(Family::Blob, &far), 0.0);
    }
}
