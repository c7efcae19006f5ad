//! Cell indices of the spatial grids and hashes, with `floor` done without the math library.
//!
//! On the x86-64 baseline (no SSE4.1, so no `roundsd`) `f64::floor` is a call into the
//! compiler-builtins software floor, about 25 instructions. The grids' cell keys take one per
//! axis per lookup: in the goblet's `nib bench` run 3 % of all instructions were spent there.

use glam::DVec3;

/// `x.floor()`, bit for bit (signed zeros included; NaN for NaN), in a few instructions.
#[inline]
pub fn floor(x: f64) -> f64 {
    // Below 2^52 a value truncates exactly through i64 (one conversion each way), and a
    // truncation above `x` is one too many; from 2^52 on every value is an integer, and
    // infinities and NaN are their own floor. `copysign` gives −0 its sign back.
    if x.abs() < 4_503_599_627_370_496.0 {
        let t = x as i64 as f64;
        (if t > x { t - 1.0 } else { t }).copysign(x)
    } else {
        x
    }
}

/// [`floor`] of each component.
#[inline]
pub fn floor3(v: DVec3) -> DVec3 {
    DVec3::new(floor(v.x), floor(v.y), floor(v.z))
}

/// The integer cell of `x` in a grid of cubes `cell` wide with a corner at the origin:
/// `(x / cell).floor()` as integers.
#[inline]
pub fn key3(x: DVec3, cell: f64) -> (i64, i64, i64) {
    let q = floor3(x / cell);
    (q.x as i64, q.y as i64, q.z as i64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn same(x: f64) -> bool {
        let (a, b) = (floor(x), x.floor());
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    #[test]
    fn floor_is_the_library_floor_at_the_edges() {
        let two52 = 4_503_599_627_370_496.0f64;
        for x in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            -1.5,
            1e-310,
            -1e-310,
            two52 - 0.5,
            -(two52 - 0.5),
            two52,
            -two52,
            two52 + 1.0,
            -(two52 + 1.0),
            9.3e18,
            -9.3e18,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ] {
            assert!(same(x), "{x:e}: {} against {}", floor(x), x.floor());
        }
        assert!(floor(-0.0).is_sign_negative() && floor(-0.25) == -1.0);
    }

    proptest! {
        /// Any bit pattern.
        #[test]
        fn floor_is_the_library_floor(bits in any::<u64>()) {
            let x = f64::from_bits(bits);
            prop_assert!(same(x), "{:e}", x);
        }

        /// Values of the sizes the grids see.
        #[test]
        fn floor_is_the_library_floor_for_coordinates(x in -1e7f64..1e7, cell in 1e-4f64..10.0) {
            prop_assert!(same(x / cell));
            prop_assert!(same(x));
        }
    }
}
