//! Criterion benches: a 1,024-sample dense fit; values and jets at 1,024 points.
use criterion::{criterion_group, criterion_main, Criterion};
use nib_field::{glam::DVec3, Field, Jet};
use nib_hrbf::{fit_dense, DenseConfig, OrientedPoints};

fn sphere(n: usize) -> OrientedPoints {
    let ga = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut p = OrientedPoints::default();
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
        let r = (1.0 - z * z).sqrt();
        let u = DVec3::new(r * (ga * i as f64).cos(), r * (ga * i as f64).sin(), z);
        p.points.push(u * DVec3::new(1.0, 0.8, 0.6));
        p.normals.push((u / DVec3::new(1.0, 0.8, 0.6)).normalize());
    }
    p
}

fn benches(c: &mut Criterion) {
    let pts = sphere(1024);
    let mut g = c.benchmark_group("hrbf");
    g.sample_size(10);
    g.bench_function("fit_dense_1024", |b| b.iter(|| fit_dense(&pts, &DenseConfig::default()).unwrap()));
    let (f, _) = fit_dense(&pts, &DenseConfig::default()).unwrap();
    let mut rng = fastrand::Rng::with_seed(1);
    let q: Vec<DVec3> =
        (0..1024).map(|_| DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5) * 2.0).collect();
    let xs: Vec<f64> = q.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = q.iter().map(|p| p.y).collect();
    let zs: Vec<f64> = q.iter().map(|p| p.z).collect();
    let mut out = vec![0.0; 1024];
    let mut jets = vec![Jet::default(); 1024];
    g.sample_size(20);
    g.bench_function("values_1024x1024", |b| b.iter(|| f.values(&xs, &ys, &zs, &mut out)));
    g.bench_function("jets_1024x1024", |b| b.iter(|| f.jets(&xs, &ys, &zs, &mut jets)));
    g.finish();
}

criterion_group!(group, benches);
criterion_main!(group);
