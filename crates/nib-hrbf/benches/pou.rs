//! Criterion benches of partition-of-unity evaluation: a 4,096-sample fit of the Max Planck head,
//! values and jets at 4,096 points near its surface (where the balls overlap most), single and
//! batch calls.
use criterion::{criterion_group, criterion_main, Criterion};
use nib_field::{glam::DVec3, Field, Jet};
use nib_hrbf::{fit_pou, PouConfig};

fn head() -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/models/max-planck-decimated.obj");
    let (models, _) = tobj::load_obj(path, &tobj::LoadOptions { triangulate: true, ..Default::default() }).unwrap();
    let (mut v, mut f) = (vec![], vec![]);
    for m in models {
        let base = v.len() as u32;
        let p = &m.mesh.positions;
        v.extend((0..p.len() / 3).map(|i| DVec3::new(p[3 * i] as f64, p[3 * i + 1] as f64, p[3 * i + 2] as f64)));
        f.extend(m.mesh.indices.chunks(3).map(|t| [base + t[0], base + t[1], base + t[2]]));
    }
    (v, f)
}

fn benches(c: &mut Criterion) {
    let (v, f) = head();
    let pts = nib_hrbf::input::sample_blue_noise(&v, &f, 4096, 6, 1).unwrap();
    let (pou, _) = fit_pou(&pts, &PouConfig::default()).unwrap();
    let size = pts.bounds().diagonal();
    let mut rng = fastrand::Rng::with_seed(3);
    let q: Vec<DVec3> = (0..4096)
        .map(|_| {
            let p = pts.points[rng.usize(..pts.len())];
            p + 0.01 * size * DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5)
        })
        .collect();
    let xs: Vec<f64> = q.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = q.iter().map(|p| p.y).collect();
    let zs: Vec<f64> = q.iter().map(|p| p.z).collect();
    let mut out = vec![0.0; q.len()];
    let mut jets = vec![Jet::default(); q.len()];
    let mut g = c.benchmark_group("pou_head_4096");
    g.sample_size(10);
    g.bench_function("value_single_x4096", |b| b.iter(|| q.iter().map(|&p| pou.value(p)).sum::<f64>()));
    g.bench_function("jet_single_x4096", |b| b.iter(|| q.iter().map(|&p| pou.jet(p).v).sum::<f64>()));
    g.bench_function("values_batch_4096", |b| b.iter(|| pou.values(&xs, &ys, &zs, &mut out)));
    g.bench_function("jets_batch_4096", |b| b.iter(|| pou.jets(&xs, &ys, &zs, &mut jets)));
    g.finish();
}

criterion_group!(group, benches);
criterion_main!(group);
