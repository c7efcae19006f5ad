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
        // A kink can also sit inside the stencil unseen by the filter (a mixed derivative
        // that jumps while the one along `a` barely does, or a kink right at `p`). So the jet
        // must agree with the differences at one of a few shrinking steps: a kink is left out
        // of the smaller stencils unless it lies within 2e-9 of `p`, while a wrong jet
        // disagrees at every step.
        let mut first = None;
        for s in [h, h / 16.0, h / 256.0, h / 4096.0] {
            match fd_mismatch(m, p, a, s, &j) {
                None => {
                    first = None;
                    break;
                }
                Some(msg) => {
                    first.get_or_insert(msg);
                }
            }
        }
        if let Some(msg) = first {
            return Err(TestCaseError::fail(format!("{name}: {msg}")));
        }
    }
    Ok(true)
}

/// Where central differences with step `h` along axis `a` disagree with the jet at `p`, the
/// disagreement.
fn fd_mismatch(m: &Model, p: DVec3, a: usize, h: f64, j: &nib_field::Jet) -> Option<String> {
    let mut e = DVec3::ZERO;
    e[a] = h;
    let (fp, fm) = (m.jet(p + e), m.jet(p - e));
    let d = (m.value(p + e) - m.value(p - e)) / (2.0 * h);
    if (d - j.g[a]).abs() >= 1e-6 * (1.0 + d.abs()) {
        return Some(format!("d/d{a} fd {d} vs jet {} (step {h:e})", j.g[a]));
    }
    let dh = (fp.grad() - fm.grad()) / (2.0 * h);
    let col = j.hess().col(a);
    if (dh - col).length() >= 1e-5 * (1.0 + dh.length()) {
        return Some(format!("H col {a} fd {dh} vs jet {col} (step {h:e})"));
    }
    None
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
        // BlobTree models: the same bits, the points of a chunk spread over boxes that some
        // chunks miss whole (the chunk path skips such a child as the point path does).
        for (name, m) in blob_zoo().iter() {
            let xs: Vec<f64> = (0..16).map(|i| x + 0.3 * i as f64 - 2.4).collect();
            let ys = vec![y; 16];
            let zs: Vec<f64> = (0..16).map(|i| z - 0.1 * i as f64).collect();
            let (mut v, mut j) = (vec![0.0; 16], vec![nib_field::Jet::default(); 16]);
            m.values(&xs, &ys, &zs, &mut v);
            m.jets(&xs, &ys, &zs, &mut j);
            for i in 0..16 {
                let p = DVec3::new(xs[i], ys[i], zs[i]);
                let jp = m.jet(p);
                prop_assert_eq!(v[i].to_bits(), m.value(p).to_bits(), "{} value at {}", name, p);
                prop_assert_eq!((j[i].v.to_bits(), j[i].grad(), j[i].hess()), (jp.v.to_bits(), jp.grad(), jp.hess()), "{} jet at {}", name, p);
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

/// A blend of many Wyvill points and segments, answered through the BVH's grid with each
/// term's quotients (`k/R²`, `k/R⁴`, `1/|ab|²`, `2/|ab|²`) made once per primitive: its value,
/// gradient and Hessian match the sum of every child's own jet (which makes them in each
/// term), up to the rounding of a different summation order. A segment whose span term were
/// off (`2/|ab|²` for `1/|ab|²`, say) would miss its Hessian by tens of percent.
#[test]
fn grid_blend_jets_equal_the_sum_of_child_jets() {
    let mut rng = fastish(11);
    let kids: Vec<Node> = (0..600)
        .map(|i| {
            let c = DVec3::new(rng(), rng(), rng()) * 6.0;
            let r = 0.4 + 0.6 * rng();
            let s = if i % 3 == 0 {
                Skeleton::Segment(c, c + DVec3::new(rng() - 0.5, rng() - 0.5, rng() - 0.5) * 2.0)
            } else {
                Skeleton::Point(c)
            };
            Node::Blob(BlobPrim { skeleton: s, radius: r, strength: 0.5 + rng(), falloff: Falloff::Wyvill })
        })
        .collect();
    let m = Model::new(Node::op(Op::Blend, kids.clone(), Family::Blob), Family::Blob, None);
    let mut checked = 0;
    for _ in 0..300 {
        let p = DVec3::new(rng(), rng(), rng()) * 6.0;
        let got = m.jet(p);
        let x = nib_field::Jet::point(p);
        let want = kids.iter().map(|k| k.eval(Family::Blob, m.iso(), x)).fold(nib_field::Jet::default(), |a, b| a + b);
        let scale = 1.0 + want.v.abs() + want.g.iter().chain(&want.h).map(|v| v.abs()).sum::<f64>();
        assert!((got.v - want.v).abs() <= 1e-12 * scale, "value at {p}: {} vs {}", got.v, want.v);
        for i in 0..3 {
            assert!((got.g[i] - want.g[i]).abs() <= 1e-12 * scale, "gradient at {p}");
        }
        for i in 0..6 {
            assert!((got.h[i] - want.h[i]).abs() <= 1e-12 * scale, "Hessian at {p}: {:?} vs {:?}", got.h, want.h);
        }
        checked += (want.v != 0.0) as usize;
    }
    // Most sample points lie in some support: the test is not of zeros.
    assert!(checked > 150, "only {checked} points inside a support");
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
    #![proptest_config(ProptestConfig::with_cases(100))]
    /// The bounds of a field over a segment hold every value along it, for every primitive,
    /// operator, warp and transform, and for a blend of segments and points large enough for a
    /// BVH (whose children the segment query finds through it).
    #[test]
    fn range_on_segment_bounds_every_value_along_it(
        x in -1.5f64..1.5, y in -1.5f64..1.5, z in -1.5f64..1.5,
        th in 0.0f64..3.2, ph in 0.0f64..6.3, len in 0.0f64..2.5, seed in 0u64..50,
    ) {
        let a = DVec3::new(x, y, z);
        let b = a + DVec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()) * len;
        let mut st = seed.wrapping_mul(2_654_435_761).wrapping_add(7);
        let mut rnd = move || {
            st = st.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (st >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pt = || DVec3::new(rnd() * 3.0 - 1.5, rnd() * 3.0 - 1.5, rnd() * 3.0 - 1.5);
        let kids: Vec<Node> = (0..40)
            .map(|i| {
                let c = pt();
                if i % 3 == 0 { blob(Skeleton::Segment(c, pt()), 0.4) } else { blob(Skeleton::Point(c), 0.5) }
            })
            .collect();
        let big = ("big blend", Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None));
        for (name, m) in blob_zoo().iter().chain(sdf_zoo().iter()).chain(std::iter::once(&big)) {
            let (lo, hi) = m.range_on_segment(a, b);
            for i in 0..=64 {
                let v = m.value(a.lerp(b, i as f64 / 64.0));
                let tol = 1e-12 * (1.0 + v.abs());
                prop_assert!(lo <= v + tol && v <= hi + tol, "{name}: {v} outside [{lo}, {hi}] at {i}/64");
            }
        }
    }
}

/// A segment passing a point primitive at distance d (its nearest point inside the segment)
/// has the falloff at d as its upper bound and the falloff at its farther end as its lower
/// bound; a segment crossing a segment skeleton at distance d likewise: exact, not a widening.
#[test]
fn range_of_a_primitive_is_the_falloff_at_the_nearest_and_farthest_distances() {
    let r = 1.0;
    let w = |d: f64| if d < r { (1.0 - d * d / (r * r)).powi(3) } else { 0.0 };
    let point = Model::new(blob(Skeleton::Point(DVec3::ZERO), r), Family::Blob, None);
    // From (-0.4, 0.3, 0) to (0.2, 0.3, 0): nearest 0.3 (at x = 0), farthest 0.5.
    let (lo, hi) = point.range_on_segment(DVec3::new(-0.4, 0.3, 0.0), DVec3::new(0.2, 0.3, 0.0));
    assert!((hi - w(0.3)).abs() < 1e-12 && (lo - w(0.5)).abs() < 1e-12, "point: [{lo}, {hi}]");
    // A skeleton along x from -1 to 1 and a segment along z at height y = 0.25: they pass at 0.25.
    let seg = Model::new(blob(Skeleton::Segment(DVec3::new(-1.0, 0.0, 0.0), DVec3::X), r), Family::Blob, None);
    let (lo, hi) = seg.range_on_segment(DVec3::new(0.3, 0.25, -0.6), DVec3::new(0.3, 0.25, 0.2));
    let far = (0.25f64 * 0.25 + 0.6 * 0.6).sqrt();
    assert!((hi - w(0.25)).abs() < 1e-12 && (lo - w(far)).abs() < 1e-12, "segment: [{lo}, {hi}]");
    // Past the support the field is exactly 0 along the whole segment.
    assert_eq!(point.range_on_segment(DVec3::new(-1.0, 1.5, 0.0), DVec3::new(1.0, 1.5, 0.0)), (0.0, 0.0));
}

/// Past the falloff's steepest distance the bound over a box is the slope at the box's nearest
/// point: for a point box at distance d = 0.6·R from a Wyvill point primitive it is the gradient
/// norm there, 6·d·(1 − d²/R²)²/R² = 1.47456/R (×strength); nearer than R/√5 it is the peak slope
/// 1.7176/R; past R it is 0. Soft falloff: 2u(4/3 u⁴ − 34/9 u² + 22/9)/R at u = d/R = 0.7.
#[test]
fn lipschitz_of_a_primitive_is_its_slope_at_the_nearest_distance() {
    let r = 0.8;
    for (falloff, u, want) in [
        (Falloff::Wyvill, 0.6, 6.0 * 0.6 * (1.0f64 - 0.36).powi(2)),
        (Falloff::Wyvill, 0.3, 1.7176),
        (Falloff::Soft, 0.7, 2.0 * 0.7 * (4.0 / 3.0 * 0.7f64.powi(4) - 34.0 / 9.0 * 0.49 + 22.0 / 9.0)),
        (Falloff::Wyvill, 1.01, 0.0),
    ] {
        let c = DVec3::new(0.1, -0.2, 0.3);
        let prim = Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius: r, strength: 1.5, falloff });
        let x = c + DVec3::new(0.0, u * r, 0.0);
        let l = prim.lipschitz(Family::Blob, &nib_field::Aabb::around(x, DVec3::ZERO));
        let want = 1.5 * want / r;
        assert!((l - want).abs() <= 1e-6 * want.max(1e-300), "{falloff:?} at {u}R: bound {l}, expected {want}");
        let m = Model::new(prim, Family::Blob, None);
        if u > 0.5 && u < 1.0 {
            let g = m.jet(x).grad().length();
            assert!((g - want).abs() < 1e-9 * want, "{falloff:?} at {u}R: |grad| {g}, expected {want}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// A blend large enough for a BVH bounds its gradient by the sum over exactly the children
    /// whose support meets the box (found by the BVH, not a scan): the number summing over every
    /// overlapping child by hand gives, and 0 far from all of them; capped, it stops early.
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
        // The BVH sums in its own (fixed) order: equal up to rounding.
        let (l, want) = (node.lipschitz(Family::Blob, &b), by_hand(&b));
        prop_assert!((l - want).abs() <= 1e-12 * want, "{} vs {}", l, want);
        // Capped: the exact bound up to the cap, infinity (or the exact bound) past it.
        for cap in [0.0, 0.5 * want, want * (1.0 + 1e-9), 2.0 * want + 1.0] {
            let c = node.lipschitz_capped(Family::Blob, &b, cap);
            if want <= cap * (1.0 - 1e-9) {
                prop_assert!((c - want).abs() <= 1e-12 * want, "cap {}: {} vs {}", cap, c, want);
            } else if want > cap * (1.0 + 1e-9) {
                prop_assert!(c == f64::INFINITY || (c - want).abs() <= 1e-12 * want, "cap {}: {}", cap, c);
            }
        }
        let far = nib_field::Aabb::around(DVec3::splat(10.0), DVec3::splat(h));
        prop_assert_eq!(node.lipschitz(Family::Blob, &far), 0.0);
    }
}

/// A blend built like examples/paper/stalagmite.rhai: 139 rings of 96 small point primitives on
/// a knobbly tapering column (13,344 children, BVH and grid), built once.
fn stalagmite() -> &'static Model {
    static M: std::sync::OnceLock<Model> = std::sync::OnceLock::new();
    M.get_or_init(|| {
        let (levels, per) = (139, 96);
        let mut kids = vec![];
        for k in 0..levels {
            let v = k as f64 / (levels - 1) as f64;
            let y = -1.5 + 3.0 * v;
            let r0 = 0.42 * (1.0 - 0.75 * v) + 0.04;
            for j in 0..per {
                let a = std::f64::consts::TAU * j as f64 / per as f64 + 0.37 * k as f64;
                let knob = 1.0 + 0.16 * (5.0 * a + 4.0 * y).sin() + 0.06 * (13.0 * a - 9.0 * y).sin();
                let r = r0 * knob;
                kids.push(Node::Blob(BlobPrim {
                    skeleton: Skeleton::Point(DVec3::new(r * a.cos(), y, r * a.sin())),
                    radius: 0.075,
                    strength: 0.11,
                    falloff: Falloff::Wyvill,
                }));
            }
        }
        Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None)
    })
}

/// CSG trees deep enough to exercise every operator with and without a BVH, nested warps and
/// transforms, in both families.
fn csg_zoo() -> Vec<(&'static str, Model)> {
    let f = Family::Blob;
    let ring = |i: usize, r: f64| {
        let a = i as f64 * 0.9;
        blob(Skeleton::Point(DVec3::new(0.5 * a.cos(), 0.15 * (i as f64 - 3.0), 0.5 * a.sin())), r)
    };
    // Eight children: operators with a BVH (union, blend, Ricci) and without (the rest).
    let many = |r: f64| (0..8).map(|i| ring(i, r)).collect::<Vec<_>>();
    let seg = || blob(Skeleton::Segment(DVec3::new(-0.6, 0.0, 0.0), DVec3::new(0.6, 0.2, 0.1)), 0.5);
    let n = DVec3::new(0.2, 1.0, -0.3).normalize();
    let disc = || blob(Skeleton::Disc { center: DVec3::new(0.0, 0.1, 0.0), normal: n, radius: 0.4 }, 0.5);
    let m = DMat3::from_cols(DVec3::new(1.1, 0.2, 0.0), DVec3::new(-0.1, 0.8, 0.2), DVec3::new(0.1, 0.0, 1.3));
    let mut v = vec![
        ("blob-union-bvh", Node::op(Op::Union, many(0.45), f)),
        ("blob-ricci-bvh", Node::op(Op::Ricci(2.5), many(0.45), f)),
        ("blob-intersection-8", Node::op(Op::Intersection, many(2.0), f)),
        (
            "blob-difference-warped",
            Node::op(
                Op::Difference,
                vec![
                    Node::Warp(Warp::Twist { rate: 1.1 }, Box::new(Node::op(Op::Blend, many(0.45), f))),
                    Node::Warp(Warp::Bend { rate: 0.7 }, Box::new(seg())),
                    Node::transform(m, DVec3::new(0.0, 0.2, 0.0), disc()).unwrap(),
                ],
                f,
            ),
        ),
        (
            "blob-taper-of-union",
            Node::Warp(Warp::Taper { rate: 0.5 }, Box::new(Node::op(Op::Union, vec![seg(), disc(), ring(2, 0.5)], f))),
        ),
    ];
    let mut out: Vec<(&str, Model)> = v.drain(..).map(|(s, n)| (s, Model::new(n, f, None))).collect();
    let f = Family::Sdf;
    let sph = |c: DVec3, r: f64| Node::Sdf(SdfPrim::Sphere { center: c, radius: r });
    let bx = || Node::Sdf(SdfPrim::Box { center: DVec3::ZERO, half: DVec3::new(0.6, 0.5, 0.7), round: 0.1 });
    let cyl = || Node::Sdf(SdfPrim::Cylinder { center: DVec3::ZERO, radius: 0.3, half_height: 0.9 });
    let tor = || Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: 0.6, minor: 0.2 });
    let cap =
        || Node::Sdf(SdfPrim::Capsule { a: DVec3::new(-0.7, 0.0, 0.0), b: DVec3::new(0.7, 0.1, 0.0), radius: 0.2 });
    let pl = || Node::Sdf(SdfPrim::Plane { normal: DVec3::new(0.0, 1.0, 0.0), offset: 0.3 });
    let sdf = vec![
        (
            "sdf-nested-smooth",
            Node::op(
                Op::SmoothDifference(0.15),
                vec![
                    Node::op(Op::SmoothUnion(0.2), vec![bx(), sph(DVec3::new(0.5, 0.4, 0.0), 0.4), tor()], f),
                    Node::op(Op::SmoothIntersection(0.1), vec![cyl(), pl()], f),
                    cap(),
                ],
                f,
            ),
        ),
        (
            "sdf-csg-warped",
            Node::op(
                Op::Difference,
                vec![
                    Node::op(Op::Intersection, vec![bx(), sph(DVec3::ZERO, 0.85)], f),
                    Node::Warp(Warp::Twist { rate: 2.0 }, Box::new(Node::op(Op::Union, vec![cyl(), cap()], f))),
                    Node::transform(m, DVec3::new(0.1, 0.0, -0.2), tor()).unwrap(),
                ],
                f,
            ),
        ),
        (
            "sdf-bend-taper",
            Node::Warp(Warp::Bend { rate: 0.9 }, Box::new(Node::Warp(Warp::Taper { rate: 0.3 }, Box::new(cap())))),
        ),
    ];
    out.extend(sdf.into_iter().map(|(s, n)| (s, Model::new(n, f, None))));
    out
}

/// `grad` and `grads` against `jet` and `jets`, bit for bit (value and every gradient component,
/// signs of zeros included), and the oriented `Surface::grad_local` against `Surface::local`.
fn check_grad_bits(name: &str, m: &Model, pts: &[DVec3]) -> Result<(), TestCaseError> {
    let s = Surface::new(m);
    let bits = |v: DVec3| v.to_array().map(f64::to_bits);
    for &p in pts {
        let (j, (v, g)) = (m.jet(p), m.grad(p));
        prop_assert_eq!(v.to_bits(), j.v.to_bits(), "{}: value at {}", name, p);
        prop_assert_eq!(bits(g), bits(j.grad()), "{}: gradient at {}", name, p);
        let (l, (phi, gl)) = (s.local(p), s.grad_local(p));
        prop_assert_eq!(phi.to_bits(), l.phi.to_bits(), "{}: phi at {}", name, p);
        prop_assert_eq!(bits(gl), bits(l.grad), "{}: oriented gradient at {}", name, p);
    }
    let (xs, ys, zs): (Vec<f64>, Vec<f64>, Vec<f64>) =
        (pts.iter().map(|p| p.x).collect(), pts.iter().map(|p| p.y).collect(), pts.iter().map(|p| p.z).collect());
    let mut jets = vec![nib_field::Jet::default(); pts.len()];
    let (mut vals, mut grads) = (vec![0.0; pts.len()], vec![DVec3::ZERO; pts.len()]);
    m.jets(&xs, &ys, &zs, &mut jets);
    m.grads(&xs, &ys, &zs, &mut vals, &mut grads);
    for i in 0..pts.len() {
        prop_assert_eq!(vals[i].to_bits(), jets[i].v.to_bits(), "{}: batch value at {}", name, pts[i]);
        prop_assert_eq!(bits(grads[i]), bits(jets[i].grad()), "{}: batch gradient at {}", name, pts[i]);
    }
    let (mut phis, mut ogr) = (vec![0.0; pts.len()], vec![DVec3::ZERO; pts.len()]);
    s.grad_locals(&xs, &ys, &zs, &mut phis, &mut ogr);
    for i in 0..pts.len() {
        let (phi, g) = s.grad_local(DVec3::new(xs[i], ys[i], zs[i]));
        // Batch and single paths may differ in the sign of a zero (culled children add +0);
        // the oriented batch must be the oriented form of the raw batch exactly.
        let sign = if m.inside() == nib_field::Inside::Above { -1.0 } else { 1.0 };
        prop_assert_eq!(phis[i].to_bits(), (sign * (vals[i] - m.iso())).to_bits(), "{}", name);
        prop_assert_eq!(bits(ogr[i]), bits(sign * grads[i]), "{}", name);
        prop_assert!((phis[i] - phi).abs() <= 1e-12 && (ogr[i] - g).length() <= 1e-12, "{}", name);
    }
    Ok(())
}

/// Points near the surface: `p0` projected onto it, plus a fan of 11 offsets (more than one
/// batch chunk), each pulled towards `φ = 0` by two capped Newton steps so most lie within a
/// fraction of the features' size from it, where the pipeline evaluates.
fn near_surface(m: &Model, p0: DVec3, spread: f64) -> Vec<DVec3> {
    let s = Surface::new(m);
    // Onto the surface first where Newton gets there (not from where the field is flat 0).
    let p0 = s.project(p0, 1e-9, 40, 0.3).0;
    (0..11)
        .map(|i| {
            let t = i as f64;
            let q = p0 + spread * DVec3::new((1.7 * t).sin(), (2.3 * t).cos(), (0.9 * t).sin() * 0.5);
            s.project(q, 1e-9, 2, spread).0
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]
    /// The first-order path is the jets' first-order part, bit for bit, on every model kind.
    #[test]
    fn grad_is_bitwise_the_jet_gradient(x in -1.2f64..1.2, y in -1.2f64..1.2, z in -1.2f64..1.2) {
        let p = DVec3::new(x, y, z);
        for (name, m) in blob_zoo().iter().chain(sdf_zoo().iter()).chain(csg_zoo().iter()) {
            let mut pts = near_surface(m, p, 0.1);
            pts.push(p);
            check_grad_bits(name, m, &pts)?;
        }
    }

    /// The same on the 13,344-primitive blend (grid point queries, merged chunk queries).
    #[test]
    fn grad_is_bitwise_the_jet_gradient_on_a_big_blend(k in 0usize..13_344, dx in -0.1f64..0.1, dz in -0.1f64..0.1) {
        let m = stalagmite();
        let Node::Op { kids, .. } = m.root() else { unreachable!() };
        let Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), .. }) = &kids[k] else { unreachable!() };
        let p = *c + DVec3::new(dx, 0.02, dz);
        let mut pts = near_surface(m, p, 0.03);
        pts.push(p);
        check_grad_bits("stalagmite", m, &pts)?;
    }
}

/// The near-surface points above really straddle the surfaces (so the bit test sees inside,
/// outside and near-zero values, not just far-field zeros).
#[test]
fn near_surface_points_straddle_the_surface() {
    let mut rng = fastish(5);
    let models: Vec<(&str, &Model)> = vec![("stalagmite", stalagmite())];
    let zoo = csg_zoo();
    for (name, m) in models.into_iter().chain(zoo.iter().map(|(s, m)| (*s, m))) {
        let s = Surface::new(m);
        let (mut inside, mut outside, mut near) = (0, 0, 0);
        for _ in 0..40 {
            let p = if name == "stalagmite" {
                DVec3::new(0.25 * (rng() - 0.5), 3.0 * rng() - 1.5, 0.5 * (rng() - 0.5))
            } else {
                let b = m.bounds().intersect(&nib_field::Aabb::around(DVec3::ZERO, DVec3::splat(1.2)));
                b.min + b.size() * DVec3::new(rng(), rng(), rng())
            };
            for q in near_surface(m, p, 0.1) {
                let (phi, g) = s.grad_local(q);
                inside += (phi < 0.0) as usize;
                outside += (phi > 0.0) as usize;
                near += (phi.abs() < 0.05 * g.length()) as usize;
            }
        }
        eprintln!("{name}: {inside} in, {outside} out, {near} near");
        assert!(inside > 20 && outside > 20 && near > 80, "{name}: {inside} in, {outside} out, {near} near");
    }
}

/// A field with only `jet`: the default `grad`/`grads` are its first-order part; the smart
/// pointer wrappers forward to an override instead of falling back to the default.
#[test]
fn default_and_forwarded_grad() {
    struct Quad(std::sync::atomic::AtomicUsize);
    impl Field for Quad {
        fn value(&self, p: DVec3) -> f64 {
            p.x * p.x + 2.0 * p.y * p.z
        }
        fn jet(&self, p: DVec3) -> nib_field::Jet {
            self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let [x, y, z] = nib_field::Jet::point(p);
            x * x + y * z * 2.0
        }
        fn bounds(&self) -> nib_field::Aabb {
            nib_field::Aabb::ALL
        }
        fn iso(&self) -> f64 {
            0.0
        }
        fn inside(&self) -> nib_field::Inside {
            nib_field::Inside::Below
        }
    }
    let q = Quad(Default::default());
    let p = DVec3::new(0.5, -1.0, 2.0);
    assert_eq!(q.grad(p), (0.25 - 4.0, DVec3::new(1.0, 4.0, -2.0)));
    let xs = [0.5, 1.0];
    let (ys, zs) = ([-1.0, 0.0], [2.0, 3.0]);
    let (mut v, mut g) = ([0.0; 2], [DVec3::ZERO; 2]);
    q.grads(&xs, &ys, &zs, &mut v, &mut g);
    assert_eq!(v, [-3.75, 1.0]);
    assert_eq!(g, [DVec3::new(1.0, 4.0, -2.0), DVec3::new(2.0, 6.0, 0.0)]);
    // Boxed and shared models reach `Model::grad` (the first-order path), not `jet`.
    let m = stalagmite().clone();
    let bx: Box<dyn Field> = Box::new(m.clone());
    let arc = std::sync::Arc::new(m.clone());
    let c = DVec3::new(0.4, -1.2, 0.05);
    assert_eq!(bx.grad(c), m.grad(c));
    assert_eq!(arc.grad(c), m.grad(c));
    let counted: Box<Quad> = Box::new(Quad(Default::default()));
    let _ = counted.grad(p);
    assert_eq!(counted.0.load(std::sync::atomic::Ordering::Relaxed), 1, "default grad calls jet once");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(100))]
    /// A ray's candidate list ([`nib_field::RayList`]) answers as the BVH does: samples along
    /// the ray have the same bits as [`Field::values`], and bounds over its stretches are those
    /// of [`Field::range_on_segment`] (up to the order of the sum), capped ones included. Axis-
    /// parallel rays, some in the plane of a support box's face, are among those tried.
    #[test]
    fn ray_lists_answer_as_the_bvh_does(
        x in -2.0f64..2.0, y in -2.0f64..2.0, z in -2.0f64..2.0,
        th in 0.0f64..3.2, ph in 0.0f64..6.3, seed in 0u64..50, axis in 0usize..6,
    ) {
        let mut st = seed.wrapping_mul(2_654_435_761).wrapping_add(7);
        let mut rnd = move || {
            st = st.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (st >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut pt = || DVec3::new(rnd() * 3.0 - 1.5, rnd() * 3.0 - 1.5, rnd() * 3.0 - 1.5);
        let centres: Vec<DVec3> = (0..60).map(|_| pt()).collect();
        let kids: Vec<Node> = centres
            .iter()
            .enumerate()
            .map(|(i, &c)| if i % 3 == 0 { blob(Skeleton::Segment(c, pt()), 0.4) } else { blob(Skeleton::Point(c), 0.5) })
            .collect();
        let m = Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None);
        let (mut o, d) = if axis < 3 {
            // Along an axis, in the plane of the face of the second child's support box.
            let mut o = DVec3::new(x, y, z);
            o[(axis + 1) % 3] = centres[1][(axis + 1) % 3] + 0.5;
            (o, DVec3::AXES[axis])
        } else {
            (DVec3::new(x, y, z), DVec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()))
        };
        o -= 3.0 * d;
        let (t0, t1) = (0.5, 6.0);
        let s = Surface::new(&m);
        let mut list = nib_field::RayList::default();
        prop_assert!(s.ray_list(o, d, t0, t1, &mut list));
        for k in 0..12 {
            let (u, v) = (rnd(), rnd());
            let (ta, tb) = (t0 + (t1 - t0) * u.min(v), t0 + (t1 - t0) * u.max(v));
            let (a, b) = (o + d * ta, o + d * tb);
            let (lo, hi) = m.range_on_segment(a, b);
            let (la, ha) = m.range_along(&list, ta, tb, f64::INFINITY);
            let tol = 1e-12 * (1.0 + hi.abs());
            prop_assert!((lo - la).abs() <= tol && (hi - ha).abs() <= tol, "{k}: [{la}, {ha}] vs [{lo}, {hi}]");
            let cap = 0.5 * hi;
            let capped = m.range_along(&list, ta, tb, cap).1;
            let agrees = if hi > cap * (1.0 + 1e-9) { capped > cap } else { (capped - hi).abs() <= tol };
            prop_assert!(agrees, "{k}: capped at {cap}: {capped} vs {hi}");
            prop_assert_eq!(s.clear_outside(a, b), s.clear_outside_along(&list, ta, tb));
            let ts: Vec<f64> = (0..8).map(|i| ta + (tb - ta) * i as f64 / 7.0).collect();
            let p: Vec<DVec3> = ts.iter().map(|&t| o + d * t).collect();
            let (xs, ys, zs): (Vec<f64>, Vec<f64>, Vec<f64>) = (p.iter().map(|p| p.x).collect(), p.iter().map(|p| p.y).collect(), p.iter().map(|p| p.z).collect());
            let (mut want, mut got) = ([0.0; 8], [0.0; 8]);
            m.values(&xs, &ys, &zs, &mut want);
            m.values_along(&list, (ta, tb), &xs, &ys, &zs, &mut got);
            prop_assert_eq!(want.map(f64::to_bits), got.map(f64::to_bits), "{}: samples differ", k);
        }
    }
}

/// Only a blend of primitives lists rays: a CSG model, whose bounds are not sums, answers
/// through its segment bounds and point queries.
#[test]
fn csg_models_do_not_list_rays() {
    let a = || blob(Skeleton::Point(DVec3::new(-0.3, 0.0, 0.0)), 1.0);
    let kids: Vec<Node> = (0..20).map(|_| a()).collect();
    let m = Model::new(Node::op(Op::Union, kids, Family::Blob), Family::Blob, None);
    let mut list = nib_field::RayList::default();
    assert!(!Surface::new(&m).ray_list(DVec3::new(-3.0, 0.0, 0.0), DVec3::X, 0.0, 6.0, &mut list));
    let blend = Model::new(Node::op(Op::Blend, (0..20).map(|_| a()).collect(), Family::Blob), Family::Blob, None);
    assert!(Surface::new(&blend).ray_list(DVec3::new(-3.0, 0.0, 0.0), DVec3::X, 0.0, 6.0, &mut list));
    assert_eq!(list.len(), 20, "every support on the ray is listed");
}

/// A blend large enough for a grid, of every kind of child: Wyvill points and segments (the
/// grid's sifted sum), soft points, rings, a negative strength and a nested blend.
fn mixed_blend(seed: u64) -> Model {
    random_blend(seed, 48, |i, c, pt| match i % 6 {
        0 | 1 => prim(Skeleton::Point(c), 0.45, 1.0, Falloff::Wyvill),
        2 => prim(Skeleton::Segment(c, c + 0.3 * pt()), 0.35, 0.8, Falloff::Wyvill),
        3 => prim(Skeleton::Point(c), 0.4, 1.0, Falloff::Soft),
        4 if i % 12 == 4 => {
            prim(Skeleton::Ring { center: c, normal: DVec3::Y, radius: 0.2 }, 0.3, 1.0, Falloff::Wyvill)
        }
        4 => prim(Skeleton::Point(c), 0.3, -0.4, Falloff::Wyvill),
        _ => Node::op(
            Op::Blend,
            vec![blob(Skeleton::Point(c), 0.3), blob(Skeleton::Point(c + 0.1 * pt()), 0.3)],
            Family::Blob,
        ),
    })
}

/// A flat blend of `n` children centred at random points of `[-1, 1]³`: `child(i, centre, pt)`,
/// where `pt` draws further random points.
fn random_blend(seed: u64, n: usize, child: impl Fn(usize, DVec3, &mut dyn FnMut() -> DVec3) -> Node) -> Model {
    let mut rng = fastish(seed);
    let mut pt = move || DVec3::new(rng() * 2.0 - 1.0, rng() * 2.0 - 1.0, rng() * 2.0 - 1.0);
    let kids: Vec<Node> = (0..n)
        .map(|i| {
            let c = pt();
            child(i, c, &mut pt)
        })
        .collect();
    Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None)
}

fn prim(skeleton: Skeleton, radius: f64, strength: f64, falloff: Falloff) -> Node {
    Node::Blob(BlobPrim { skeleton, radius, strength, falloff })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// A blend's single-point value, gradient and jet (its grid's sifted sum over Wyvill
    /// points and segments) are bit for bit those of a one-point batch, which sums the children
    /// whose boxes hold the point, in the same order, testing each (signs of zeros included).
    #[test]
    fn single_point_blend_sums_are_bitwise_the_batch_sums(seed in 0u64..8, x in -1.2f64..1.2, y in -1.2f64..1.2, z in -1.2f64..1.2) {
        let mixed = mixed_blend(seed);
        let models: [(&str, &Model); 2] = [("mixed", &mixed), ("stalagmite", stalagmite())];
        for (name, m) in models {
            let c = m.bounds().center();
            let p0 = c + DVec3::new(x, y, z) * (0.5 * m.bounds().size().max_element());
            let mut pts = near_surface(m, p0, 0.05);
            pts.push(p0);
            for p in pts {
                let (xs, ys, zs) = ([p.x], [p.y], [p.z]);
                let (mut v, mut j, mut g, mut gv) = ([0.0], [nib_field::Jet::default()], [DVec3::ZERO], [0.0]);
                m.values(&xs, &ys, &zs, &mut v);
                m.jets(&xs, &ys, &zs, &mut j);
                m.grads(&xs, &ys, &zs, &mut gv, &mut g);
                let bits = |a: &[f64]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                prop_assert_eq!(m.value(p).to_bits(), v[0].to_bits(), "{}: value at {}", name, p);
                let (jp, jb) = (m.jet(p), j[0]);
                prop_assert_eq!(bits(&[jp.v]), bits(&[jb.v]), "{}: jet value at {}", name, p);
                prop_assert_eq!(bits(&jp.g), bits(&jb.g), "{}: jet gradient at {}", name, p);
                prop_assert_eq!(bits(&jp.h), bits(&jb.h), "{}: jet Hessian at {}", name, p);
                let (gv1, g1) = m.grad(p);
                prop_assert_eq!(gv1.to_bits(), gv[0].to_bits(), "{}: grad value at {}", name, p);
                prop_assert_eq!(bits(&g1.to_array()), bits(&g[0].to_array()), "{}: gradient at {}", name, p);
            }
        }
    }
}

/// A blend of non-negative primitives like the seashell's: Wyvill and soft points and
/// segments (64 children, BVH and grid).
fn nonneg_blend(seed: u64) -> Model {
    random_blend(seed, 64, |i, c, pt| match i % 4 {
        0 => prim(Skeleton::Point(c), 0.45, 1.0, Falloff::Wyvill),
        1 => prim(Skeleton::Segment(c, c + 0.3 * pt()), 0.35, 0.8, Falloff::Wyvill),
        2 => prim(Skeleton::Point(c), 0.4, 0.7, Falloff::Soft),
        _ => prim(Skeleton::Segment(c, c + 0.2 * pt()), 0.3, 1.2, Falloff::Soft),
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// A blend's lower bound over a segment (`lower_on_segment_capped`: for a flat blend of
    /// non-negative primitives, only the primitives of one end's grid cell, each at the farther
    /// end's distance) is the lower bound of `range_on_segment`, bounds the field at points along
    /// the segment, and decides `lower > cap` alike with and without the cap; a segment proven
    /// inside (`Surface::inside_segment`) has φ < 0 at all its samples. On the stalagmite, the
    /// seashell-like blend and a mixed blend (negative strengths, rings, a nested blend: the
    /// default path). Segments start at a child's skeleton, so many lie inside.
    #[test]
    fn segment_lower_bounds_are_the_range_bounds(seed in 0u64..1_000, len in 0.0f64..0.15) {
        let (nonneg, mixed) = (nonneg_blend(seed % 8), mixed_blend(seed % 8));
        let models: [(&str, &Model, f64); 3] = [("stalagmite", stalagmite(), 0.03), ("nonneg", &nonneg, 0.3), ("mixed", &mixed, 0.3)];
        let mut inside = 0;
        for (name, m, spread) in models {
            let s = Surface::new(m);
            let mut rng = fastish(seed);
            for _ in 0..16 {
                // A point a little inside the surface, and a segment from it.
                let c = m.bounds().center() + DVec3::new(rng() - 0.5, rng() - 0.5, rng() - 0.5) * m.bounds().size();
                let p = s.project(c, 1e-9, 40, 0.3).0;
                let dir = DVec3::new(rng() - 0.5, rng() - 0.5, rng() - 0.5).normalize_or(DVec3::X);
                let a = p - s.normal(p).unwrap_or(DVec3::Y) * (spread * rng());
                let b = a + dir * (len * rng());
                let lo = m.lower_on_segment_capped(a, b, f64::INFINITY);
                let (want, _) = m.range_on_segment(a, b);
                prop_assert!((lo - want).abs() <= 1e-12 * (1.0 + want.abs()), "{name}: {lo} vs range {want}");
                for k in 0..9 {
                    let x = a.lerp(b, k as f64 / 8.0);
                    prop_assert!(lo <= m.value(x) + 1e-12, "{name}: bound {lo} above the field {} at {x:?}", m.value(x));
                }
                let cap = 0.5;
                prop_assert_eq!(m.lower_on_segment_capped(a, b, cap) > cap, lo > cap, "{}: capped decision", name);
                if s.inside_segment(a, b) {
                    inside += 1;
                    for k in 0..9 {
                        prop_assert!(s.phi(a.lerp(b, k as f64 / 8.0)) < 0.0, "{}: proven inside but not", name);
                    }
                }
            }
        }
        // Not vacuous: some segments of each draw are proven inside (2 to 20 of the 48).
        prop_assert!(inside > 0);
    }
}

/// Known answer: twenty coincident Wyvill points of strength 0.05 and radius 1 (a flat blend
/// with a grid, the fast path) sum to one of strength 1, `(1 − d²)³`, which is 0.5 (the iso-
/// value) at d = 0.4542. A segment from d = 0.1 to 0.3 is bounded below by the falloff at its
/// farther end, 0.91³ = 0.753571, and proven inside; one reaching d = 0.5 (0.75³ = 0.421875)
/// is not, nor is one that passes the centre from d = 0.3 to 0.5 on the other side.
#[test]
fn segment_lower_bound_is_the_falloff_at_the_farther_end() {
    let kids: Vec<Node> = (0..20)
        .map(|_| {
            Node::Blob(BlobPrim {
                skeleton: Skeleton::Point(DVec3::ZERO),
                radius: 1.0,
                strength: 0.05,
                falloff: Falloff::Wyvill,
            })
        })
        .collect();
    let m = Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None);
    let s = Surface::new(&m);
    let x = |d: f64| DVec3::new(d, 0.0, 0.0);
    let lo = m.lower_on_segment_capped(x(0.1), x(0.3), f64::INFINITY);
    assert!((lo - 0.91f64.powi(3)).abs() < 1e-12, "{lo}");
    assert!(s.inside_segment(x(0.1), x(0.3)));
    let lo = m.lower_on_segment_capped(x(0.1), x(0.5), f64::INFINITY);
    assert!((lo - 0.421875).abs() < 1e-12, "{lo}");
    assert!(!s.inside_segment(x(0.1), x(0.5)));
    assert!(!s.inside_segment(x(0.3), x(-0.5)));
    // Past the support the bound is exactly 0.
    assert_eq!(m.lower_on_segment_capped(x(0.5), x(1.5), f64::INFINITY), 0.0);
}

/// The one-pass region signature (winners folded in bottom-up, through BVH-culled unions)
/// equals the signature read from the root down over every child, on CSG trees of both
/// families with nested sharp operators, a blend that ends the signature, and box and cylinder
/// facets. Points are taken near the surface, where every winner on the path has a nonzero
/// value (away from it, all of a union's children can be 0 outside their boxes and the two
/// readings name different, equally meaningless, winners).
#[test]
fn region_signature_equals_top_down_reading() {
    let mut rng = fastish(11);
    let blobs = |n: usize, rng: &mut dyn FnMut() -> f64| -> Vec<Node> {
        (0..n).map(|_| blob(Skeleton::Point(DVec3::new(rng(), rng(), rng()) * 3.0), 0.6 + 0.4 * rng())).collect()
    };
    let fb = Family::Blob;
    let inner = Node::op(
        Op::Intersection,
        vec![Node::op(Op::Union, blobs(8, &mut rng), fb), blob(Skeleton::Point(DVec3::splat(1.5)), 1.8)],
        fb,
    );
    let mut kids = blobs(30, &mut rng);
    kids.push(inner);
    kids.push(Node::op(Op::Blend, blobs(3, &mut rng), fb));
    let blob_model = Model::new(
        Node::op(Op::Difference, vec![Node::op(Op::Union, kids, fb), Node::op(Op::Union, blobs(6, &mut rng), fb)], fb),
        fb,
        None,
    );
    let fs = Family::Sdf;
    let sdf_kids: Vec<Node> = (0..12)
        .map(|i| {
            let c = DVec3::new(rng(), rng(), rng()) * 3.0;
            if i % 2 == 0 {
                Node::Sdf(SdfPrim::Box { center: c, half: DVec3::new(0.5, 0.4, 0.6), round: 0.0 })
            } else {
                Node::Sdf(SdfPrim::Cylinder { center: c, radius: 0.4, half_height: 0.6 })
            }
        })
        .collect();
    let hole = Node::Sdf(SdfPrim::Sphere { center: DVec3::splat(1.5), radius: 0.9 });
    let sdf_model = Model::new(Node::op(Op::Difference, vec![Node::op(Op::Union, sdf_kids, fs), hole], fs), fs, None);
    let bits = |j: nib_field::Jet| [j.v].into_iter().chain(j.g).chain(j.h).map(f64::to_bits).collect::<Vec<_>>();
    for (name, m) in [("blob", &blob_model), ("sdf", &sdf_model)] {
        let s = Surface::new(m);
        let (mut tested, mut distinct) = (0, std::collections::BTreeSet::new());
        for _ in 0..20_000 {
            let p = DVec3::new(rng(), rng(), rng()) * 3.6 - DVec3::splat(0.3);
            // The one-pass jet and region (the silhouette walk's), and gradient and region (the
            // fallback scan's), have the bits of each asked alone, near the surface or not.
            let (j, r) = m.jet_region(p);
            assert_eq!((bits(j), r), (bits(m.jet(p)), m.region_at(p)), "{name}: jet_region differs at {p}");
            let ((v, g), r) = m.grad_region(p);
            let (v0, g0) = m.grad(p);
            let gb = |v: f64, g: DVec3| [v, g.x, g.y, g.z].map(f64::to_bits);
            assert_eq!((gb(v, g), r), (gb(v0, g0), m.region_at(p)), "{name}: grad_region differs at {p}");
            if s.phi(p).abs() > 0.15 * m.iso().abs().max(0.2) {
                continue;
            }
            let (fast, slow) = (m.region_at(p), m.region_brute_force(p));
            assert_eq!(fast, slow, "{name}: signatures differ at {p}");
            tested += 1;
            distinct.insert(fast);
        }
        assert!(tested > 500, "{name}: only {tested} points near the surface");
        assert!(distinct.len() > 20, "{name}: only {} distinct regions", distinct.len());
    }
    // A blend ends the signature: under a blend root the unions inside make no regions.
    let blended = Model::new(
        Node::op(
            Op::Blend,
            vec![Node::op(Op::Union, blobs(8, &mut rng), fb), blob(Skeleton::Point(DVec3::splat(1.5)), 1.0)],
            fb,
        ),
        fb,
        None,
    );
    for _ in 0..2_000 {
        let p = DVec3::new(rng(), rng(), rng()) * 3.6 - DVec3::splat(0.3);
        assert_eq!((blended.region_at(p), blended.region_brute_force(p)), (0, 0), "blend root at {p}");
    }
}

/// A model flattens unions of unions and intersections of intersections into one operator
/// each (`Model::new`): the same field as the nested tree evaluated as built — a max (min) over
/// the groups is the max (min) over their members, culled groups included — with one level
/// where there were several.
#[test]
fn nested_unions_and_intersections_flatten_to_the_same_field() {
    let mut rng = fastish(23);
    let mut pt = |s: f64| {
        let c = DVec3::new(rng(), rng(), rng()) * 3.0;
        blob(Skeleton::Point(c), s)
    };
    let fb = Family::Blob;
    // Unions nested four deep (the train's cars, wheel sets and wheels), an intersection of
    // intersections, and a blend and a difference that stay as they are.
    let wheels: Vec<Node> = (0..6).map(|_| Node::op(Op::Union, vec![pt(0.5), pt(0.4)], fb)).collect();
    let cars: Vec<Node> = (0..5)
        .map(|_| {
            Node::op(
                Op::Union,
                vec![
                    Node::op(Op::Difference, vec![pt(0.9), pt(0.5)], fb),
                    Node::op(Op::Union, wheels.clone(), fb),
                    Node::op(Op::Blend, vec![pt(0.6), pt(0.6)], fb),
                ],
                fb,
            )
        })
        .collect();
    let cut = Node::op(Op::Intersection, vec![Node::op(Op::Intersection, vec![pt(1.6), pt(1.6)], fb), pt(1.8)], fb);
    let mut kids = cars;
    kids.push(cut);
    let nested = Node::op(Op::Union, kids, fb);
    let m = Model::new(nested.clone(), fb, None);
    let Node::Op { op: Op::Union, kids: top, .. } = m.root() else { panic!("the root is a union") };
    // 5 cars × (difference, 6 wheels × 2, blend) + the intersection (now of three).
    assert_eq!(top.len(), 5 * 14 + 1);
    assert!(top.iter().all(|k| !matches!(k, Node::Op { op: Op::Union, .. })));
    let Some(Node::Op { op: Op::Intersection, kids: cut, .. }) = top.last() else { panic!("the intersection") };
    assert_eq!(cut.len(), 3);
    let (mut nonzero, iso) = (0, m.iso());
    for _ in 0..20_000 {
        let p = DVec3::new(rng(), rng(), rng()) * 3.6 - DVec3::splat(0.3);
        let want = nested.eval(fb, iso, p.to_array());
        assert_eq!(m.value(p), want, "value at {p}");
        let (j, jn) = (m.jet(p), nested.eval(fb, iso, nib_field::Jet::point(p)));
        assert!((j.grad() - jn.grad()).length() <= 1e-12 * (1.0 + jn.grad().length()), "gradient at {p}");
        nonzero += (want != 0.0) as usize;
    }
    assert!(nonzero > 2_000, "only {nonzero} points inside some support");
}
