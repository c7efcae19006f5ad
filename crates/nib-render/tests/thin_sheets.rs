//! Known answers for the ground truth's ray cast (`first_hit_thin`) through a sheet thinner
//! than the march step: a sphere minus the same sphere moved by `δ` along x leaves a crescent
//! whose thickness along every ray parallel to x is exactly `δ`, entered where the ray meets the
//! first sphere. The plain fixed-step walk (`first_hit`) steps over most of these rays' sheets;
//! the reference must not (the goblet's knife-edge rim put its reference rim up to 1.7 px off).

use glam::DVec3;
use nib_field::model::*;
use nib_field::Surface;
use nib_render::raycast::{first_hit, first_hit_thin, MarchConfig};

fn ball(c: DVec3) -> Node {
    Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius: 1.0, strength: 1.0, falloff: Falloff::Wyvill })
}

/// The crescent's thickness along x.
const DELTA: f64 = 0.002;

/// A unit Wyvill ball minus the same ball moved [`DELTA`] along x.
fn crescent() -> Model {
    let kids = vec![ball(DVec3::ZERO), ball(DVec3::new(DELTA, 0.0, 0.0))];
    Model::new(Node::op(Op::Difference, kids, Family::Blob), Family::Blob, None)
}

#[test]
fn a_sheet_thinner_than_the_step_is_hit_where_it_starts() {
    let m = crescent();
    let s = Surface::new(&m);
    let march = MarchConfig::for_bounds(&s.bounds());
    assert!(s.tight_ranges(), "a tree of primitives and CSG bounds itself tightly");
    assert!(DELTA < march.step / 4.0, "the sheet must be thinner than a step: step {}", march.step);
    // Wyvill falloff (1 − d²)³ = ½ on the sphere of radius √(1 − ½^⅓).
    let r = (1.0 - 0.5f64.cbrt()).sqrt();
    let mut stepped_over = 0;
    let mut rays = 0;
    for i in 0..9 {
        for j in 0..9 {
            let (y, z) = (-0.4 + 0.1 * i as f64, -0.4 + 0.1 * j as f64);
            if y * y + z * z > 0.9 * r * r {
                continue;
            }
            rays += 1;
            let (o, d) = (DVec3::new(-2.0, y, z), DVec3::X);
            let want = 2.0 - (r * r - y * y - z * z).sqrt();
            let (got, capped) = first_hit_thin(&s, &march, o, d, 0.0, f64::INFINITY);
            let got = got.expect("the sheet is hit");
            assert!(!capped, "a hit ray has not run out of bounds");
            assert!((got - want).abs() < 1e-9, "ray at ({y}, {z}): hit at t = {got}, the sheet starts at {want}");
            if first_hit(&s, &march, o, d, 0.0, f64::INFINITY).is_none_or(|t| (t - want).abs() > 1e-6) {
                stepped_over += 1;
            }
        }
    }
    // The case is one the plain walk gets wrong (else this test would show nothing).
    assert!(stepped_over * 2 > rays, "the fixed-step walk stepped over only {stepped_over} of {rays} sheets");
}

#[test]
fn rays_that_miss_a_thin_sheet_still_miss() {
    let m = crescent();
    let s = Surface::new(&m);
    let march = MarchConfig::for_bounds(&s.bounds());
    let r = (1.0 - 0.5f64.cbrt()).sqrt();
    // Rays along x just outside the spheres, and along y through the hollow's middle, which
    // passes through both spheres' insides only where the second one removes the first.
    for (o, d) in [
        (DVec3::new(-2.0, 1.01 * r, 0.0), DVec3::X),
        (DVec3::new(-2.0, 0.0, -1.02 * r), DVec3::X),
        (DVec3::new(0.5 * DELTA + 0.01, -2.0, 0.0), DVec3::Y),
    ] {
        assert_eq!(first_hit_thin(&s, &march, o, d, 0.0, f64::INFINITY), (None, false), "ray from {o} along {d}");
    }
}
