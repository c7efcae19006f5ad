//! Partition-of-unity fit: interpolation, agreement with the dense fit, sign, jets.
#![allow(clippy::needless_range_loop)]
mod common;
use common::*;
use nib_field::{curvature::curvature_of, glam::DVec3, Field, Jet, Surface};
use nib_hrbf::{fit_dense, fit_pou, DenseConfig, PouConfig};

fn interp_error(f: &dyn Field, pts: &nib_hrbf::OrientedPoints) -> (f64, f64) {
    pts.points.iter().zip(&pts.normals).fold((0.0f64, 0.0f64), |(a, b), (p, n)| {
        let j = f.jet(*p);
        (a.max(j.v.abs()), b.max((j.grad() - *n).length()))
    })
}

#[test]
fn pou_interpolates_and_matches_the_dense_fit_near_the_surface() {
    let pts = ellipsoid(800, DVec3::new(1.2, 0.9, 0.6), 11);
    let size = pts.bounds().diagonal();
    let cfg = PouConfig { leaf_max: 60, coarse_samples: 100, ..Default::default() };
    let (pou, st) = fit_pou(&pts, &cfg).unwrap();
    assert!(st.fit_leaves > 8 && st.depth >= 2, "a real octree: {st:?}");
    let (ev, en) = interp_error(&pou, &pts);
    assert!(ev <= 1e-9 * size && en <= 1e-9 * size, "interpolation {ev} {en}");
    let (dense, _) = fit_dense(&pts, &DenseConfig::default()).unwrap();
    let mut rng = fastrand::Rng::with_seed(4);
    let (mut dv, mut dn): (f64, f64) = (0.0, 0.0);
    for _ in 0..2000 {
        let i = rng.usize(..pts.len());
        let q = pts.points[i] + 0.02 * size * DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5);
        let (a, b) = (pou.jet(q), dense.jet(q));
        dv = dv.max((a.v - b.v).abs());
        dn = dn.max((a.grad().normalize() - b.grad().normalize()).length());
    }
    eprintln!("ellipsoid 800: pou vs dense {:.2e} x size, normal {:.2e}", dv / size, dn);
    assert!(dv < 1e-3 * size, "field difference {}", dv / size);
    assert!(dn < 0.05, "normal difference {dn}");
}

#[test]
fn pou_sphere_has_the_right_sign_radius_and_curvature() {
    let r = 1.3;
    let pts = fibonacci_sphere(2500, r, DVec3::ZERO);
    let (pou, _) = fit_pou(&pts, &PouConfig::default()).unwrap();
    let s = Surface::new(&pou);
    // Sign on a grid over the bounds, away from the surface.
    let b = pou.bounds();
    let k = 14;
    for i in 0..k {
        for j in 0..k {
            for l in 0..k {
                let t = DVec3::new(i as f64, j as f64, l as f64) / (k - 1) as f64;
                let p = b.min + t * b.size();
                let d = p.length() - r;
                if d.abs() > 0.05 * r {
                    assert_eq!(s.phi(p) < 0.0, d < 0.0, "sign at {p}");
                }
            }
        }
    }
    for u in fibonacci_sphere(41, 1.0, DVec3::ZERO).points {
        let (p, ok) = s.project(u * r * 1.02, 1e-12, 50, 0.1);
        assert!(ok);
        assert!((p.length() - r).abs() < 1e-4 * r, "radius {}", p.length());
        let c = curvature_of(&s.local(p)).unwrap();
        assert!((c.k1 * r - 1.0).abs() < 0.03 && (c.k2 * r - 1.0).abs() < 0.03, "k {} {}", c.k1, c.k2);
    }
}

#[test]
fn pou_torus_pwn_interpolates_and_matches_the_dense_fit() {
    let raw = nib_hrbf::input::read_oriented(std::path::Path::new(&model("torus-864.pwn"))).unwrap();
    let (pts, _) = nib_hrbf::clean(&raw, &Default::default()).unwrap();
    let size = pts.bounds().diagonal();
    let (pou, _) = fit_pou(&pts, &PouConfig { leaf_max: 80, ..Default::default() }).unwrap();
    let (ev, en) = interp_error(&pou, &pts);
    assert!(ev <= 1e-9 * size && en <= 1e-9, "{ev} {en}");
    let (dense, _) = fit_dense(&pts, &DenseConfig::default()).unwrap();
    let mut worst: f64 = 0.0;
    for p in &pts.points {
        for q in [*p * 1.003, *p * 0.997] {
            worst = worst.max((pou.value(q) - dense.value(q)).abs());
        }
    }
    eprintln!("torus-864: pou vs dense {:.2e} x size", worst / size);
    assert!(worst < 1e-3 * size, "pou vs dense {}", worst / size);
}

#[test]
fn pou_jets_match_finite_differences_and_batch_matches_single() {
    let pts = ellipsoid(500, DVec3::new(1.0, 0.7, 0.5), 5);
    let (f, _) = fit_pou(&pts, &PouConfig { leaf_max: 50, coarse_samples: 64, ..Default::default() }).unwrap();
    let mut rng = fastrand::Rng::with_seed(8);
    let h = 1e-6;
    let (mut xs, mut ys, mut zs) = (vec![], vec![], vec![]);
    for _ in 0..60 {
        // Mostly near the surface, where several balls overlap.
        let i = rng.usize(..pts.len());
        let p = pts.points[i] * (0.9 + 0.2 * rng.f64()) + 0.05 * DVec3::new(rng.f64(), rng.f64(), rng.f64());
        xs.push(p.x);
        ys.push(p.y);
        zs.push(p.z);
        let j = f.jet(p);
        assert!((j.v - f.value(p)).abs() <= 1e-14 * (1.0 + j.v.abs()));
        for a in 0..3 {
            let e = DVec3::AXES[a] * h;
            let fd = (f.value(p + e) - f.value(p - e)) / (2.0 * h);
            assert!((fd - j.g[a]).abs() < 1e-5 * (1.0 + j.g[a].abs()), "grad {a}: {fd} vs {}", j.g[a]);
            let fdh = (f.jet(p + e).grad() - f.jet(p - e).grad()) / (2.0 * h);
            let col = j.hess().col(a);
            for b in 0..3 {
                assert!((fdh[b] - col[b]).abs() < 1e-4 * (1.0 + col[b].abs()), "hess {a}{b}: {} vs {}", fdh[b], col[b]);
            }
        }
    }
    let mut out = vec![0.0; xs.len()];
    let mut jets = vec![Jet::default(); xs.len()];
    f.values(&xs, &ys, &zs, &mut out);
    f.jets(&xs, &ys, &zs, &mut jets);
    for i in 0..xs.len() {
        let p = DVec3::new(xs[i], ys[i], zs[i]);
        assert_eq!(out[i], f.value(p));
        assert_eq!(jets[i], f.jet(p));
    }
}

#[test]
fn pou_is_deterministic() {
    let pts = ellipsoid(700, DVec3::new(1.0, 0.8, 0.6), 2);
    let cfg = PouConfig { leaf_max: 60, ..Default::default() };
    let (a, sa) = fit_pou(&pts, &cfg).unwrap();
    let (b, sb) = fit_pou(&pts, &cfg).unwrap();
    assert_eq!((sa.fit_leaves, sa.far_leaves), (sb.fit_leaves, sb.far_leaves));
    let mut rng = fastrand::Rng::with_seed(1);
    for _ in 0..200 {
        let p = DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5) * 2.5;
        assert_eq!(a.jet(p), b.jet(p));
    }
}

#[test]
fn build_picks_dense_for_small_and_pou_for_large_sets_and_reports_cleaning() {
    use nib_hrbf::{build, HrbfConfig, Method};
    let mut small = fibonacci_sphere(200, 1.0, DVec3::ZERO);
    small.points.push(small.points[0]);
    small.normals.push(small.normals[0]);
    let (s, rep) = build(&small, &HrbfConfig::default()).unwrap();
    assert_eq!(rep.method, Method::Dense);
    assert_eq!(rep.clean.merged, 1);
    assert!(s.value(DVec3::ZERO) < 0.0 && rep.residuals().0 < 1e-9);
    let large = fibonacci_sphere(1500, 1.0, DVec3::ZERO);
    let (s, rep) = build(&large, &HrbfConfig::default()).unwrap();
    assert_eq!(rep.method, Method::Pou);
    assert!(s.value(DVec3::ZERO) < 0.0 && s.value(DVec3::splat(1.0)) > 0.0 && rep.residuals().0 < 1e-9);
    let r = nib_hrbf::eval_rate(&s, &large, 64, 1, 0.0);
    assert!(r.values_per_s > 0.0 && r.jets_per_s > 0.0);
}
