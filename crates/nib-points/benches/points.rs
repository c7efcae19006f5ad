//! Criterion benches of the [VB10] point pipeline: point generation (per model) and the per-view
//! re-render (classification + tone + attenuation + splat) of ~700K points at 1024².
//!
//! `cargo bench -p nib-points -- --sample-size 10 --warm-up-time 1 --measurement-time 3`

use criterion::{criterion_group, criterion_main, Criterion};
use glam::DVec3;
use nib_field::model::*;
use nib_points::{splat, PointSet, PointsConfig, RefineConfig, Rho0, SeedConfig, SeedSource, ShadeConfig};
use nib_render::camera::Camera;

/// `n` points on the unit sphere (Fibonacci spiral): well-spread sample seeds.
fn fibonacci(n: usize, r: f64, c: DVec3) -> Vec<DVec3> {
    let ga = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let s = (1.0 - y * y).sqrt();
            let t = ga * i as f64;
            c + r * DVec3::new(s * t.cos(), y, s * t.sin())
        })
        .collect()
}

fn sphere() -> Model {
    Model::new(Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }), Family::Sdf, None)
}

fn blobby() -> Model {
    let b = |c: DVec3, r: f64| {
        Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius: r, strength: 1.0, falloff: Falloff::Wyvill })
    };
    let kids = (0..8)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 8.0;
            b(DVec3::new(0.8 * a.cos(), 0.3 * (2.0 * a).sin(), 0.8 * a.sin()), 0.7)
        })
        .collect();
    Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None)
}

fn cfg_samples(samples: Vec<DVec3>, levels: usize) -> PointsConfig {
    PointsConfig {
        seeds: SeedConfig { source: SeedSource::Samples(samples), ..Default::default() },
        refine: RefineConfig { stipple_levels: levels, rho0: Rho0::Auto, ..Default::default() },
        ..Default::default()
    }
}

fn generate(c: &mut Criterion) {
    let mut g = c.benchmark_group("generate");
    g.sample_size(10);
    // 2,032 seeds × 4⁴ = 520K stipple points.
    let m = sphere();
    let cfg = cfg_samples(fibonacci(2032, 1.0, DVec3::ZERO), 4);
    g.bench_function("stipple_520k_sdf_sphere", |b| b.iter(|| PointSet::generate(&m, &cfg).unwrap().points.len()));
    // Same count on an 8-ball BlobTree; seeds from its jittered grid, projected.
    let m = blobby();
    let mut cfg = PointsConfig {
        seeds: SeedConfig { resolution: 20, ..Default::default() },
        refine: RefineConfig { stipple_levels: 4, ..Default::default() },
        ..Default::default()
    };
    let n_seeds = PointSet::generate(
        &m,
        &PointsConfig { refine: RefineConfig { stipple_levels: 1, ..cfg.refine }, ..cfg.clone() },
    )
    .unwrap()
    .seeds
    .points
    .len();
    eprintln!("blobby: {n_seeds} grid seeds → {} stipple points", n_seeds * 256);
    cfg.refine.rho0 = Rho0::User(0.05);
    g.bench_function("stipple_grid_blobby_8", |b| b.iter(|| PointSet::generate(&m, &cfg).unwrap().points.len()));
    // Hatch points along principal directions (osculating circles), 2,032 seeds × 2⁶ = 130K.
    let m = sphere();
    let mut cfg = cfg_samples(fibonacci(2032, 1.0, DVec3::ZERO), 0);
    cfg.refine.hatch = Some(nib_points::DirectionField::Principal);
    cfg.refine.hatch_levels = 5;
    g.bench_function("hatch_principal_130k_sdf_sphere", |b| {
        b.iter(|| PointSet::generate(&m, &cfg).unwrap().points.len())
    });
    g.finish();
}

fn per_view(c: &mut Criterion) {
    // 2,734 seeds × 256 = 700K stipple points on the unit sphere, filling a 1024² view.
    let m = sphere();
    let set = PointSet::generate(&m, &cfg_samples(fibonacci(2734, 1.0, DVec3::ZERO), 4)).unwrap();
    let cam = Camera { eye: DVec3::new(0.3, 0.4, 3.2), width: 1024, height: 1024, ..Camera::default() };
    let sc = ShadeConfig::default();
    eprintln!("per-view: {} points", set.points.len());
    let mut g = c.benchmark_group("per_view_700k_1024");
    g.sample_size(10);
    let (mut bufs, mut img) = (nib_points::shade::ShadeBuffers::default(), nib_points::PointImage::default());
    g.bench_function("shade", |b| {
        b.iter(|| {
            set.shade_into(&cam, &sc, &mut bufs, &mut img);
            img.stats.inked
        })
    });
    let mut out = splat::GrayImage::default();
    g.bench_function("splat", |b| b.iter(|| splat::splat_into(&img, &mut out)));
    g.bench_function("shade_and_splat", |b| {
        b.iter(|| {
            set.shade_into(&cam, &sc, &mut bufs, &mut img);
            splat::splat_into(&img, &mut out);
            out.data[0]
        })
    });
    g.finish();
}

criterion_group!(benches, generate, per_view);
criterion_main!(benches);
