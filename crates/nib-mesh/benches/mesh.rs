//! Mesh pipeline benchmarks ([FT] Table 3.1 sizes): preprocessing (`MeshModel::new`) and one
//! view (`render`), and error removal (filtering) at ~45K faces.
//! `cargo bench -p nib-mesh -- --sample-size 10 --warm-up-time 1 --measurement-time 3`

use criterion::{criterion_group, criterion_main, Criterion};
use glam::DVec3;
use nib_mesh::filter::{filter, FilterConfig, FilterKind, Sample};
use nib_mesh::visibility::VisibilityMethod;
use nib_mesh::{load, render, subdivide_to, ContourMode, Mesh, MeshModel, MeshRenderConfig};
use nib_render::camera::Camera;
use rayon::prelude::*;
use std::hint::black_box;

fn model(name: &str) -> Mesh {
    load(format!("{}/../../../shared/data/models/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap().0
}

fn camera(m: &MeshModel) -> Camera {
    let (lo, hi) = m.mesh.bounds();
    let c = 0.5 * (lo + hi);
    Camera {
        eye: c + DVec3::new(0.6, 0.35, 1.0).normalize() * 1.7 * m.diagonal,
        target: c,
        width: 1024,
        height: 1024,
        ..Camera::default()
    }
}

fn meshes() -> Vec<(String, Mesh)> {
    let bunny = subdivide_to(&model("bunny-manifold-3k.obj"), 100_000);
    let hand = subdivide_to(&model("hand-closed.obj"), 250_000);
    let elephant = subdivide_to(&model("elephant.obj"), 700_000);
    vec![
        ("bunny-lowres-3.7K".into(), model("bunny-lowres.obj")),
        ("armadillo-86K".into(), model("armadillo.obj")),
        (format!("bunny-loop-{}K", bunny.triangles.len() / 1000), bunny),
        (format!("hand-loop-{}K", hand.triangles.len() / 1000), hand),
        (format!("elephant-loop-{}K", elephant.triangles.len() / 1000), elephant),
    ]
}

fn bench(c: &mut Criterion) {
    let cfg = MeshRenderConfig::default();
    for (name, mesh) in meshes() {
        let mut g = c.benchmark_group(name.clone());
        g.bench_function("preprocess", |b| b.iter(|| black_box(MeshModel::new(mesh.clone(), &cfg))));
        let m = MeshModel::new(mesh, &cfg);
        let cam = camera(&m);
        for (label, mode, vis) in [
            ("view-interpolated-raycast", ContourMode::Interpolated, VisibilityMethod::Raycast),
            ("view-edges-raycast", ContourMode::Edges, VisibilityMethod::Raycast),
            ("view-interpolated-zbuffer", ContourMode::Interpolated, VisibilityMethod::ZBuffer),
        ] {
            let mut c2 = MeshRenderConfig { contour: mode, ..cfg };
            c2.visibility.method = vis;
            g.bench_function(label, |b| b.iter(|| black_box(render(&m, &cam, &c2))));
        }
        let mut ci = cfg;
        ci.interior.enabled = true;
        g.bench_function("view-with-interior", |b| b.iter(|| black_box(render(&m, &cam, &ci))));
        g.finish();
    }
}

/// Error removal alone ([FT]: 60 ms at 45K faces): the raw silhouette-edge chains of the
/// dragon (47.8K faces) filtered with each filter, chains in parallel as `render` does.
fn error_removal(c: &mut Criterion) {
    let m = MeshModel::new(model("dragon-res3.ply"), &MeshRenderConfig::default());
    let cam = camera(&m);
    let mut cfg = MeshRenderConfig { contour: ContourMode::Edges, ..MeshRenderConfig::default() };
    cfg.filter.kind = FilterKind::None;
    cfg.visibility.method = VisibilityMethod::Off;
    let (d, _) = render(&m, &cam, &cfg);
    let chains: Vec<(Vec<Sample>, bool)> = d
        .strokes
        .iter()
        .map(|s| {
            let mut acc = 0.0;
            let pts = s
                .points
                .iter()
                .zip(&s.points3)
                .enumerate()
                .map(|(i, (&px, &p3))| {
                    if i > 0 {
                        acc += (px - s.points[i - 1]).length();
                    }
                    Sample { px, p3, s: acc }
                })
                .collect();
            (pts, s.closed)
        })
        .collect();
    let mut g = c.benchmark_group(format!("error-removal-dragon-{}K", m.mesh.triangles.len() / 1000));
    for kind in [FilterKind::Chaikin, FilterKind::BSpline] {
        let fc = FilterConfig { kind, ..FilterConfig::default() };
        g.bench_function(format!("{kind:?}"), |b| {
            b.iter(|| chains.par_iter().map(|(p, closed)| filter(p, *closed, &fc).len()).sum::<usize>())
        });
    }
    g.finish();
}

criterion_group!(benches, bench, error_removal);
criterion_main!(benches);
