//! Dense triharmonic fit: interpolation, the 6-sample sphere, curvature, jets.
#![allow(clippy::needless_range_loop)]
mod common;
use common::*;
use nib_field::{curvature::curvature_of, glam::DVec3, Field, Surface};
use nib_hrbf::{fit_dense, DenseConfig, HrbfError, OrientedPoints};
use proptest::prelude::*;

fn max_interp_error(f: &dyn Field, pts: &OrientedPoints) -> (f64, f64) {
    let mut ev: f64 = 0.0;
    let mut en: f64 = 0.0;
    for (p, n) in pts.points.iter().zip(&pts.normals) {
        let j = f.jet(*p);
        ev = ev.max(j.v.abs());
        en = en.max((j.grad() - *n).length());
    }
    (ev, en)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(6))]
    #[test]
    fn interpolates_random_ellipsoid_samples(seed in 0u64..1000, n in 20usize..120) {
        let s = DVec3::new(1.5, 1.0, 0.7);
        let pts = ellipsoid(n, s, seed);
        let size = pts.bounds().diagonal();
        let (f, stats) = fit_dense(&pts, &DenseConfig::default()).unwrap();
        let (ev, en) = max_interp_error(&f, &pts);
        prop_assert!(ev <= 1e-9 * size, "value error {ev}");
        prop_assert!(en <= 1e-9 * size, "normal error {en}");
        prop_assert!(stats.max_value_residual <= 1e-9);
        prop_assert!(f.value(DVec3::ZERO) < 0.0, "centre must be inside");
        prop_assert!(f.value(DVec3::new(3.0, 0.0, 0.0)) > 0.0, "far point must be outside");
    }
}

#[test]
fn sphere_from_six_samples_is_close_to_a_sphere() {
    // [VB10] Table 1: the six axis points with outward normals.
    let axes = [DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
    let pts = OrientedPoints { points: axes.to_vec(), normals: axes.to_vec() };
    let (f, _) = fit_dense(&pts, &DenseConfig::default()).unwrap();
    let s = Surface::new(&f);
    let mut worst: f64 = 0.0;
    let dirs = fibonacci_sphere(200, 1.0, DVec3::ZERO);
    for u in &dirs.points {
        // Bisection for the zero crossing along the ray from the centre.
        let (mut lo, mut hi) = (0.0, 3.0);
        assert!(s.phi(*u * lo) < 0.0 && s.phi(*u * hi) > 0.0);
        for _ in 0..60 {
            let m = 0.5 * (lo + hi);
            if s.phi(*u * m) < 0.0 {
                lo = m
            } else {
                hi = m
            }
        }
        worst = worst.max((lo - 1.0f64).abs());
    }
    eprintln!("6-sample sphere: max radius deviation {worst:.4}");
    assert!(worst < 0.03, "radius deviates by {worst}");
}

#[test]
fn dense_sphere_curvature_is_one_over_radius() {
    let r = 0.8;
    let c = DVec3::new(0.3, -0.2, 0.1);
    let pts = fibonacci_sphere(400, r, c);
    let (f, _) = fit_dense(&pts, &DenseConfig::default()).unwrap();
    let s = Surface::new(&f);
    // Test between samples, on the surface found by projection.
    for u in fibonacci_sphere(37, 1.0, DVec3::ZERO).points {
        let (p, ok) = s.project(c + r * u * 1.01, 1e-12, 50, 0.1);
        assert!(ok);
        assert!(((p - c).length() - r).abs() < 1e-3 * r);
        let k = curvature_of(&s.local(p)).unwrap();
        assert!((k.k1 * r - 1.0).abs() < 0.02 && (k.k2 * r - 1.0).abs() < 0.02, "k1 {} k2 {}", k.k1, k.k2);
        assert!(k.normal.dot(u) > 0.999);
    }
}

#[test]
fn dense_torus_curvature_at_outer_equator() {
    let (big, small) = (1.0, 0.4);
    let pts = torus(48, 20, big, small);
    let (f, _) = fit_dense(&pts, &DenseConfig::default()).unwrap();
    let s = Surface::new(&f);
    for k in 0..8 {
        let a = 0.37 + k as f64 * std::f64::consts::TAU / 8.0;
        let ring = DVec3::new(a.cos(), a.sin(), 0.0);
        let (p, ok) = s.project(ring * (big + small * 1.01), 1e-12, 50, 0.1);
        assert!(ok);
        let c = curvature_of(&s.local(p)).unwrap();
        // Outer equator: κ1 = 1/r (tube), κ2 = 1/(R + r) (ring).
        assert!((c.k1 * small - 1.0).abs() < 0.03, "k1 {}", c.k1);
        assert!((c.k2 * (big + small) - 1.0).abs() < 0.03, "k2 {}", c.k2);
    }
}

#[test]
fn jet_matches_finite_differences_and_batch_matches_single() {
    let pts = ellipsoid(60, DVec3::new(1.0, 0.8, 0.6), 7);
    let (f, _) = fit_dense(&pts, &DenseConfig::default()).unwrap();
    let mut rng = fastrand::Rng::with_seed(3);
    let h = 1e-5;
    let mut xs = vec![];
    let mut ys = vec![];
    let mut zs = vec![];
    for _ in 0..40 {
        let p = DVec3::new(rng.f64() * 3.0 - 1.5, rng.f64() * 3.0 - 1.5, rng.f64() * 3.0 - 1.5);
        xs.push(p.x);
        ys.push(p.y);
        zs.push(p.z);
        let j = f.jet(p);
        assert_eq!(j.v, f.value(p));
        for a in 0..3 {
            let e = DVec3::AXES[a] * h;
            let fd = (f.value(p + e) - f.value(p - e)) / (2.0 * h);
            assert!((fd - j.g[a]).abs() < 1e-6 * (1.0 + j.g[a].abs()), "grad {a}: {fd} vs {}", j.g[a]);
            let gp = f.jet(p + e).grad();
            let gm = f.jet(p - e).grad();
            let fdh = (gp - gm) / (2.0 * h);
            let hm = j.hess();
            for b in 0..3 {
                assert!((fdh[b] - hm.col(a)[b]).abs() < 1e-5 * (1.0 + hm.col(a)[b].abs()));
            }
        }
    }
    let mut v = vec![0.0; xs.len()];
    let mut jets = vec![Default::default(); xs.len()];
    f.values(&xs, &ys, &zs, &mut v);
    f.jets(&xs, &ys, &zs, &mut jets);
    for i in 0..xs.len() {
        let p = DVec3::new(xs[i], ys[i], zs[i]);
        assert_eq!(v[i], f.value(p));
        assert_eq!(jets[i], f.jet(p));
    }
}

#[test]
fn duplicate_points_are_reported_as_singular_not_nan() {
    let mut pts = ellipsoid(30, DVec3::ONE, 1);
    pts.points.push(pts.points[0]);
    pts.normals.push(pts.normals[0]);
    match fit_dense(&pts, &DenseConfig::default()) {
        Err(HrbfError::Singular { .. }) => {}
        Ok((f, st)) => {
            // A pivoting solver may still find a consistent solution for an exact duplicate
            // with the same normal; then it must interpolate and be finite.
            assert!(st.max_value_residual <= 1e-6 && f.value(DVec3::ZERO).is_finite());
        }
        Err(e) => panic!("unexpected {e}"),
    }
    // Same point, contradictory normals: no solution interpolates both.
    let mut bad = ellipsoid(30, DVec3::ONE, 1);
    bad.points.push(bad.points[0]);
    bad.normals.push(-bad.normals[0]);
    assert!(matches!(fit_dense(&bad, &DenseConfig::default()), Err(HrbfError::Singular { .. })));
}

#[test]
fn too_few_points_is_an_error() {
    let pts = ellipsoid(3, DVec3::ONE, 1);
    assert!(matches!(fit_dense(&pts, &DenseConfig::default()), Err(HrbfError::TooFewPoints { got: 3, need: 4 })));
}

#[test]
fn lblt_and_null_space_cholesky_give_the_same_surface() {
    use nib_hrbf::DenseSolver;
    let pts = ellipsoid(150, DVec3::new(1.0, 0.6, 0.8), 21);
    let (a, sa) = fit_dense(&pts, &DenseConfig { solver: DenseSolver::Lblt, ..Default::default() }).unwrap();
    let (b, sb) =
        fit_dense(&pts, &DenseConfig { solver: DenseSolver::NullSpaceCholesky, ..Default::default() }).unwrap();
    assert_eq!((sa.solver, sb.solver), (Some(DenseSolver::Lblt), Some(DenseSolver::NullSpaceCholesky)));
    assert_eq!((sa.unknowns, sb.unknowns), (604, 604));
    let mut rng = fastrand::Rng::with_seed(5);
    for _ in 0..100 {
        let p = DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5) * 3.0;
        let (ja, jb) = (a.jet(p), b.jet(p));
        assert!((ja.v - jb.v).abs() < 1e-8 * (1.0 + ja.v.abs()), "{} vs {}", ja.v, jb.v);
        assert!((ja.grad() - jb.grad()).length() < 1e-8 * (1.0 + ja.grad().length()));
    }
}
