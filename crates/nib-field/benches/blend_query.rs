//! Point queries of big blends: the BVH descent against the grid, on the [F05] Table 1
//! stalagmite's layout (139 rings of 96 point primitives, rebuilt here without the scene
//! loader), at points near its surface, where the pipeline evaluates. Both queries visit the
//! same children in the same order (tested in `bvh.rs`); this measures what each costs.
//! Run with `cargo bench -p nib-field --bench blend_query`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use glam::DVec3;
use nib_field::bvh::Bvh;
use nib_field::model::*;
use nib_field::{Field, Surface};

fn stalagmite() -> Vec<Node> {
    let (levels, per) = (139, 96);
    let mut kids = vec![];
    for k in 0..levels {
        let v = k as f64 / (levels - 1) as f64;
        let y = -1.5 + 3.0 * v;
        let r0 = 0.42 * (1.0 - 0.75 * v) + 0.04;
        for j in 0..per {
            let a = std::f64::consts::TAU * j as f64 / per as f64 + 0.37 * k as f64;
            let knob = 1.0 + 0.16 * (5.0 * a + 4.0 * y).sin() + 0.06 * (13.0 * a - 9.0 * y).sin();
            let r = r0 * knob;
            kids.push(Node::Blob(BlobPrim {
                skeleton: Skeleton::Point(DVec3::new(r * a.cos(), y, r * a.sin())),
                radius: 0.075,
                strength: 0.11,
                falloff: Falloff::Wyvill,
            }));
        }
    }
    kids
}

/// Points near the surface: on rays in towards the axis, where φ first turns negative.
fn surface_points(m: &Model, n: usize) -> Vec<DVec3> {
    let s = Surface::new(m);
    let mut rng = fastrand_like(7);
    let mut pts = vec![];
    while pts.len() < n {
        let y = -1.45 + 2.9 * rng();
        let a = std::f64::consts::TAU * rng();
        let d = DVec3::new(a.cos(), 0.0, a.sin());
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

fn fastrand_like(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed.wrapping_mul(0x9E3779B97F4A7C15) | 1;
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn bench(c: &mut Criterion) {
    let kids = stalagmite();
    let boxes: Vec<_> = kids.iter().map(|k| k.bounds()).collect();
    let bvh = Bvh::build(&boxes);
    let m = Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None);
    let pts = surface_points(&m, 1024);
    let hits: usize = pts
        .iter()
        .map(|&p| {
            let mut n = 0;
            bvh.query_point(p, |_| n += 1);
            n
        })
        .sum();
    println!("{} points, {:.1} boxes contain each on average", pts.len(), hits as f64 / pts.len() as f64);
    c.bench_function("stalagmite query x1024, tree", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for &p in &pts {
                bvh.query_point_tree(black_box(p), |i| n += i);
            }
            n
        })
    });
    c.bench_function("stalagmite query x1024, grid", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for &p in &pts {
                bvh.query_point(black_box(p), |i| n += i);
            }
            n
        })
    });
    // Ray-march chunks: 8 samples 0.01 apart along a fixed direction across each surface point.
    let dir = DVec3::new(0.1, 0.15, -1.0).normalize();
    let ray: Vec<DVec3> =
        pts.iter().take(256).flat_map(|&p| (0..8).map(move |i| p + dir * (0.01 * (i as f64 - 3.5)))).collect();
    let (xs, ys, zs): (Vec<f64>, Vec<f64>, Vec<f64>) =
        (ray.iter().map(|p| p.x).collect(), ray.iter().map(|p| p.y).collect(), ray.iter().map(|p| p.z).collect());
    let mut out = vec![0.0; ray.len()];
    let mut jets = vec![nib_field::Jet::default(); ray.len()];
    c.bench_function("stalagmite values batch x2048 (ray chunks)", |b| {
        b.iter(|| m.values(&xs, &ys, &zs, black_box(&mut out)))
    });
    c.bench_function("stalagmite jets batch x2048 (ray chunks)", |b| {
        b.iter(|| m.jets(&xs, &ys, &zs, black_box(&mut jets)))
    });
    // Range bounds over ray stretches of 8 and 64 marching steps (diagonal/400 each) from the
    // surface points outward, as the ray march asks them.
    let diag = m.bounds().diagonal();
    for steps in [8.0, 64.0] {
        let segs: Vec<(DVec3, DVec3)> = pts.iter().map(|&p| (p, p + dir * (steps * diag / 400.0))).collect();
        c.bench_function(&format!("stalagmite range x1024 ({steps} steps)"), |b| {
            b.iter(|| segs.iter().map(|&(a, e)| m.range_on_segment(black_box(a), e).1).sum::<f64>())
        });
        c.bench_function(&format!("stalagmite range capped x1024 ({steps} steps)"), |b| {
            b.iter(|| {
                segs.iter().map(|&(a, e)| m.range_on_segment_capped(black_box(a), e, 0.5).1.min(1.0)).sum::<f64>()
            })
        });
    }
    // One ray's worth of march work from each surface point outward, as `walk_ranges` asks it:
    // four capped bounds over 16-step stretches and a batch of 8 samples in the first, through
    // the BVH's segment and point queries, or through the ray's candidate list built once.
    let step = diag / 400.0;
    let walk_bvh = |p: DVec3| {
        let mut acc = 0.0;
        for k in 0..4 {
            let (a, e) = (p + dir * (16.0 * step * k as f64), p + dir * (16.0 * step * (k + 1) as f64));
            acc += m.range_on_segment_capped(a, e, 0.5).1.min(1.0);
        }
        let q: Vec<DVec3> = (1..=8).map(|i| p + dir * (step * i as f64)).collect();
        let (xs, ys, zs): ([f64; 8], [f64; 8], [f64; 8]) =
            (std::array::from_fn(|i| q[i].x), std::array::from_fn(|i| q[i].y), std::array::from_fn(|i| q[i].z));
        let mut out = [0.0; 8];
        m.values(&xs, &ys, &zs, &mut out);
        acc + out.iter().sum::<f64>()
    };
    let mut list = nib_field::RayList::default();
    let s = nib_field::Surface::new(&m);
    let mut walk_list = |p: DVec3| {
        s.ray_list(p, dir, 0.0, 64.0 * step, &mut list);
        let mut acc = 0.0;
        for k in 0..4 {
            acc += m.range_along(&list, 16.0 * step * k as f64, 16.0 * step * (k + 1) as f64, 0.5).1.min(1.0);
        }
        let q: Vec<DVec3> = (1..=8).map(|i| p + dir * (step * i as f64)).collect();
        let (xs, ys, zs): ([f64; 8], [f64; 8], [f64; 8]) =
            (std::array::from_fn(|i| q[i].x), std::array::from_fn(|i| q[i].y), std::array::from_fn(|i| q[i].z));
        let mut out = [0.0; 8];
        m.values_along(&list, (step, 8.0 * step), &xs, &ys, &zs, &mut out);
        acc + out.iter().sum::<f64>()
    };
    c.bench_function("stalagmite ray walk x1024, BVH queries", |b| {
        b.iter(|| pts.iter().map(|&p| walk_bvh(black_box(p))).sum::<f64>())
    });
    c.bench_function("stalagmite ray walk x1024, ray list", |b| {
        b.iter(|| pts.iter().map(|&p| walk_list(black_box(p))).sum::<f64>())
    });
    c.bench_function("stalagmite value x1024", |b| b.iter(|| pts.iter().map(|&p| m.value(black_box(p))).sum::<f64>()));
    c.bench_function("stalagmite jet x1024", |b| b.iter(|| pts.iter().map(|&p| m.jet(black_box(p)).v).sum::<f64>()));
}

criterion_group!(benches, bench);
criterion_main!(benches);
