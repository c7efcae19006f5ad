//! The first-order path against the second-order one: `Field::grad` vs `Field::jet` (one point)
//! and `Field::grads` vs `Field::jets` (batch of 128 ray chunks of 8), on a peanut ([F05] Table 1: two point
//! primitives in a blend) and on the stalagmite's 13,344-primitive blend, at points near the
//! surface, where the pipeline asks for normals and Newton steps. Both paths give the same bits
//! (tested in tests/field.rs); this measures what dropping the Hessian saves.
//! Run with `cargo bench -p nib-field --bench grad`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use glam::DVec3;
use nib_field::model::*;
use nib_field::{Field, Surface};
use std::time::Duration;

fn point(c: DVec3, r: f64, strength: f64) -> Node {
    Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius: r, strength, falloff: Falloff::Wyvill })
}

fn peanut() -> Model {
    let kids = vec![point(DVec3::new(-0.5, 0.0, 0.0), 1.0, 1.0), point(DVec3::new(0.5, 0.0, 0.0), 1.0, 1.0)];
    Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None)
}

fn stalagmite() -> Model {
    let (levels, per) = (139, 96);
    let mut kids = vec![];
    for k in 0..levels {
        let v = k as f64 / (levels - 1) as f64;
        let y = -1.5 + 3.0 * v;
        let r0 = 0.42 * (1.0 - 0.75 * v) + 0.04;
        for j in 0..per {
            let a = std::f64::consts::TAU * j as f64 / per as f64 + 0.37 * k as f64;
            let knob = 1.0 + 0.16 * (5.0 * a + 4.0 * y).sin() + 0.06 * (13.0 * a - 9.0 * y).sin();
            kids.push(point(DVec3::new(r0 * knob * a.cos(), y, r0 * knob * a.sin()), 0.075, 0.11));
        }
    }
    Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None)
}

/// Points near the surface: on rays in towards the y axis, where φ first turns negative.
fn surface_points(m: &Model, n: usize, y_range: f64, reach: f64) -> Vec<DVec3> {
    let s = Surface::new(m);
    let mut st = 0x9E3779B97F4A7C15u64;
    let mut rng = move || {
        st ^= st << 13;
        st ^= st >> 7;
        st ^= st << 17;
        (st >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut pts = vec![];
    while pts.len() < n {
        let y = y_range * (2.0 * rng() - 1.0);
        let a = std::f64::consts::TAU * rng();
        let d = DVec3::new(a.cos(), 0.0, a.sin()) * reach;
        let mut last = DVec3::new(0.0, y, 0.0) + d;
        for i in 1..200 {
            let p = DVec3::new(0.0, y, 0.0) + d * (1.0 - i as f64 * 0.005);
            if s.phi(p) < 0.0 {
                pts.push(0.5 * (p + last));
                break;
            }
            last = p;
        }
    }
    pts
}

fn bench(c: &mut Criterion) {
    // The peanut's long axis is x: sweep it along y-rays rotated onto x by swapping coordinates.
    let models = [
        (
            "peanut",
            peanut(),
            surface_points(&peanut(), 1024, 1.2, 2.0).iter().map(|p| DVec3::new(p.y, p.x, p.z)).collect::<Vec<_>>(),
        ),
        ("stalagmite", stalagmite(), vec![]),
    ];
    let mut g = c.benchmark_group("grad");
    g.measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_millis(500));
    for (name, m, pts) in models {
        let pts = if pts.is_empty() { surface_points(&m, 1024, 1.45, 1.0) } else { pts };
        // Batches as the pipeline forms them: chunks of nearby points (8 samples 0.01 apart on a
        // ray through each of 128 surface points).
        let dir = DVec3::new(0.1, 0.15, -1.0).normalize();
        let ray: Vec<DVec3> =
            pts.iter().take(128).flat_map(|&p| (0..8).map(move |i| p + dir * (0.01 * (i as f64 - 3.5)))).collect();
        let (xs, ys, zs): (Vec<f64>, Vec<f64>, Vec<f64>) =
            (ray.iter().map(|p| p.x).collect(), ray.iter().map(|p| p.y).collect(), ray.iter().map(|p| p.z).collect());
        let mut jets = vec![nib_field::Jet::default(); pts.len()];
        let (mut vals, mut grads) = (vec![0.0; pts.len()], vec![DVec3::ZERO; pts.len()]);
        g.bench_function(format!("{name} jet x1024"), |b| {
            b.iter(|| pts.iter().map(|&p| m.jet(black_box(p)).g[0]).sum::<f64>())
        });
        g.bench_function(format!("{name} grad x1024"), |b| {
            b.iter(|| pts.iter().map(|&p| m.grad(black_box(p)).1.x).sum::<f64>())
        });
        g.bench_function(format!("{name} jets batch x1024"), |b| {
            b.iter(|| m.jets(&xs, &ys, &zs, black_box(&mut jets)))
        });
        g.bench_function(format!("{name} grads batch x1024"), |b| {
            b.iter(|| m.grads(&xs, &ys, &zs, black_box(&mut vals), black_box(&mut grads)))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
