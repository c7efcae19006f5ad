//! Wendland (compact kernel, sparse Cholesky) fit.
#![allow(clippy::needless_range_loop)]
mod common;
use common::*;
use nib_field::{glam::DVec3, Field, Surface};
use nib_hrbf::wendland::{fit_wendland, WendlandConfig};

#[test]
fn wendland_interpolates_has_the_right_sign_and_exact_jets() {
    let pts = fibonacci_sphere(1500, 1.0, DVec3::new(0.1, 0.2, -0.1));
    let size = pts.bounds().diagonal();
    let (f, st) = fit_wendland(&pts, &WendlandConfig::default()).unwrap();
    assert!(st.nonzeros > 1500 * 16, "sparse but coupled: {st:?}");
    for (p, n) in pts.points.iter().zip(&pts.normals) {
        let j = f.jet(*p);
        assert!(j.v.abs() <= 1e-9 * size && (j.grad() - *n).length() <= 1e-9, "{} {}", j.v, (j.grad() - *n).length());
    }
    let s = Surface::new(&f);
    let c = DVec3::new(0.1, 0.2, -0.1);
    assert!(s.phi(c) < 0.0 && s.phi(c + DVec3::splat(1.0)) > 0.0);
    for u in fibonacci_sphere(30, 1.0, DVec3::ZERO).points {
        let (p, ok) = s.project(c + u * 1.02, 1e-12, 50, 0.1);
        assert!(ok && ((p - c).length() - 1.0).abs() < 2e-3, "radius {}", (p - c).length());
    }
    // Jets against finite differences, also where supports overlap the surface.
    let mut rng = fastrand::Rng::with_seed(2);
    let h = 1e-6;
    for _ in 0..30 {
        let p =
            c + DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5).normalize() * (0.95 + 0.1 * rng.f64());
        let j = f.jet(p);
        assert!((j.v - f.value(p)).abs() < 1e-12);
        for a in 0..3 {
            let e = DVec3::AXES[a] * h;
            let fd = (f.value(p + e) - f.value(p - e)) / (2.0 * h);
            assert!((fd - j.g[a]).abs() < 1e-5 * (1.0 + j.g[a].abs()), "grad {fd} vs {}", j.g[a]);
            let fdh = (f.jet(p + e).grad() - f.jet(p - e).grad()) / (2.0 * h);
            let col = j.hess().col(a);
            for b in 0..3 {
                assert!((fdh[b] - col[b]).abs() < 1e-3 * (1.0 + col[b].abs()), "hess {} vs {}", fdh[b], col[b]);
            }
        }
    }
}
