//! Kernel benchmarks for field evaluation: single point vs batch, value vs jet, and the BVH on
//! a blend of many primitives. Run with `cargo bench -p nib-field`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use glam::DVec3;
use nib_field::model::*;
use nib_field::Field;

/// `n` random point primitives, or (with `segments`) random short segments.
fn blob_field_of(n: usize, segments: bool) -> Model {
    let mut s = 0x2545F4914F6CDD1Du64;
    let mut r = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let side = (n as f64).cbrt() * 0.5;
    let kids = (0..n)
        .map(|_| {
            let c = DVec3::new(r(), r(), r()) * side;
            let skeleton = if segments {
                Skeleton::Segment(c, c + DVec3::new(r() - 0.5, r() - 0.5, r() - 0.5) * 0.6)
            } else {
                Skeleton::Point(c)
            };
            Node::Blob(BlobPrim { skeleton, radius: 0.6, strength: 1.0, falloff: Falloff::Wyvill })
        })
        .collect();
    Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None)
}

fn bench(c: &mut Criterion) {
    for (n, segments) in [(3usize, false), (200, false), (13_000, false), (200, true)] {
        let m = blob_field_of(n, segments);
        let n = if segments { format!("{n} segments") } else { n.to_string() };
        let b = m.bounds();
        let pts: Vec<DVec3> = (0..1024)
            .map(|i| {
                b.min
                    + b.size() * DVec3::new((i % 16) as f64 / 16.0, ((i / 16) % 8) as f64 / 8.0, (i / 128) as f64 / 8.0)
            })
            .collect();
        let (xs, ys, zs): (Vec<f64>, Vec<f64>, Vec<f64>) =
            (pts.iter().map(|p| p.x).collect(), pts.iter().map(|p| p.y).collect(), pts.iter().map(|p| p.z).collect());
        let mut out = vec![0.0; pts.len()];
        let mut jets = vec![nib_field::Jet::default(); pts.len()];
        c.bench_function(&format!("value x1024, blend of {n}"), |bch| {
            bch.iter(|| pts.iter().map(|&p| m.value(black_box(p))).sum::<f64>())
        });
        c.bench_function(&format!("values batch x1024, blend of {n}"), |bch| {
            bch.iter(|| m.values(&xs, &ys, &zs, black_box(&mut out)))
        });
        c.bench_function(&format!("jets batch x1024, blend of {n}"), |bch| {
            bch.iter(|| m.jets(&xs, &ys, &zs, black_box(&mut jets)))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
