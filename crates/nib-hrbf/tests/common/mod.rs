//! Shared helpers for the integration tests.
#![allow(dead_code)]
use nib_field::glam::DVec3;
use nib_hrbf::input::OrientedPoints;

/// `n` points on the ellipsoid with semi-axes `s`, with outward unit normals (seeded).
pub fn ellipsoid(n: usize, s: DVec3, seed: u64) -> OrientedPoints {
    let mut rng = fastrand::Rng::with_seed(seed);
    let mut pts = OrientedPoints::default();
    while pts.len() < n {
        let v = DVec3::new(rng.f64() * 2.0 - 1.0, rng.f64() * 2.0 - 1.0, rng.f64() * 2.0 - 1.0);
        let l = v.length();
        if !(l > 0.1 && l <= 1.0) {
            continue;
        }
        let u = v / l;
        let p = u * s;
        pts.points.push(p);
        pts.normals.push((p / (s * s)).normalize());
    }
    pts
}

/// Fibonacci points on a sphere (well spread, deterministic).
pub fn fibonacci_sphere(n: usize, r: f64, c: DVec3) -> OrientedPoints {
    let mut pts = OrientedPoints::default();
    let ga = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let rr = (1.0 - z * z).sqrt();
        let t = ga * i as f64;
        let u = DVec3::new(rr * t.cos(), rr * t.sin(), z);
        pts.points.push(c + r * u);
        pts.normals.push(u);
    }
    pts
}

/// A torus around z with radii `big`, `small`, sampled on a `nu × nv` grid, outward normals.
pub fn torus(nu: usize, nv: usize, big: f64, small: f64) -> OrientedPoints {
    let mut pts = OrientedPoints::default();
    for i in 0..nu {
        for j in 0..nv {
            let u = std::f64::consts::TAU * (i as f64 + 0.5 * (j % 2) as f64) / nu as f64;
            let v = std::f64::consts::TAU * j as f64 / nv as f64;
            let ring = DVec3::new(u.cos(), u.sin(), 0.0);
            let n = ring * v.cos() + DVec3::Z * v.sin();
            pts.points.push(ring * big + n * small);
            pts.normals.push(n);
        }
    }
    pts
}

/// Path of a shared test model.
pub fn model(name: &str) -> String {
    format!("{}/../../../shared/data/models/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// Minimal OBJ `v`/`f` reader for tests (triangulates polygons as fans; 1-based indices).
pub fn read_obj(path: &str) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut v = Vec::new();
    let mut f = Vec::new();
    for l in text.lines() {
        let mut t = l.split_whitespace();
        match t.next() {
            Some("v") => {
                let c: Vec<f64> = t.take(3).map(|x| x.parse().unwrap()).collect();
                v.push(DVec3::new(c[0], c[1], c[2]));
            }
            Some("f") => {
                let idx: Vec<u32> =
                    t.map(|x| x.split('/').next().unwrap().parse::<i64>().unwrap() as u32 - 1).collect();
                for k in 1..idx.len() - 1 {
                    f.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    (v, f)
}
