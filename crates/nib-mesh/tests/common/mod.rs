//! Generated test meshes.
#![allow(dead_code)]

use glam::DVec3;
use nib_mesh::{subdivide, Mesh};

/// Icosphere of radius `r` at `c`, `level` subdivisions (20·4^level faces), outward.
pub fn icosphere(level: usize, r: f64, c: DVec3) -> Mesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let p = [
        (-1., t, 0.),
        (1., t, 0.),
        (-1., -t, 0.),
        (1., -t, 0.),
        (0., -1., t),
        (0., 1., t),
        (0., -1., -t),
        (0., 1., -t),
        (t, 0., -1.),
        (t, 0., 1.),
        (-t, 0., -1.),
        (-t, 0., 1.),
    ];
    let f = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let mut m = Mesh::new(p.iter().map(|&(x, y, z)| DVec3::new(x, y, z)).collect(), f.to_vec());
    for _ in 0..level {
        m = subdivide(&m);
    }
    for q in &mut m.positions {
        *q = c + q.normalize() * r;
    }
    m
}

/// Unit cube `[-1, 1]³`, two triangles per side, outward.
pub fn cube() -> Mesh {
    let p: Vec<DVec3> = (0..8)
        .map(|i| {
            DVec3::new(
                if i & 1 == 0 { -1. } else { 1. },
                if i & 2 == 0 { -1. } else { 1. },
                if i & 4 == 0 { -1. } else { 1. },
            )
        })
        .collect();
    let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let mut t = vec![];
    for q in quads {
        t.push([q[0], q[1], q[2]]);
        t.push([q[0], q[2], q[3]]);
    }
    Mesh::new(p, t)
}

/// Open cylinder about +Y: `n` segments around, `m` rings along, radius `r`, height `h`,
/// outward (or inward with `inward`).
pub fn cylinder(n: u32, m: u32, r: f64, h: f64, inward: bool) -> Mesh {
    let mut p = vec![];
    for j in 0..=m {
        for i in 0..n {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            p.push(DVec3::new(r * a.cos(), h * j as f64 / m as f64, -r * a.sin()));
        }
    }
    let mut t = vec![];
    for j in 0..m {
        for i in 0..n {
            let (a, b) = (j * n + i, j * n + (i + 1) % n);
            let (c, d) = (a + n, b + n);
            if inward {
                t.push([a, c, b]);
                t.push([b, c, d]);
            } else {
                t.push([a, b, c]);
                t.push([b, d, c]);
            }
        }
    }
    Mesh::new(p, t)
}

/// A square in the plane `z = z0`, half-size `a`, `k × k` quads, facing +Z.
pub fn plane(a: f64, z0: f64, k: u32) -> Mesh {
    let mut p = vec![];
    for j in 0..=k {
        for i in 0..=k {
            p.push(DVec3::new(-a + 2.0 * a * i as f64 / k as f64, -a + 2.0 * a * j as f64 / k as f64, z0));
        }
    }
    let mut t = vec![];
    for j in 0..k {
        for i in 0..k {
            let v = j * (k + 1) + i;
            t.push([v, v + 1, v + k + 2]);
            t.push([v, v + k + 2, v + k + 1]);
        }
    }
    Mesh::new(p, t)
}

/// Two meshes as one.
pub fn merge(a: &Mesh, b: &Mesh) -> Mesh {
    let n = a.positions.len() as u32;
    let mut m = a.clone();
    m.positions.extend(&b.positions);
    m.triangles.extend(b.triangles.iter().map(|t| t.map(|i| i + n)));
    m
}
