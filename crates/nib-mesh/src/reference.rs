//! A ray-cast reference for meshes, in the form `nib_render::reference::evaluate` scores
//! against, so `nib eval` works for meshes as for implicit surfaces.
//!
//! One ray per pixel at `ss`× resolution, nearest hit from the BVH, interpolated vertex normal.
//! Visible occluding contour points lie between neighbouring rays where one hits and the other
//! misses, or where both hit but their hit points are farther apart than `jump_px` pixel
//! footprints (a depth discontinuity: one sheet occludes another). Each such pair gives one
//! point at the midpoint. The second rule also fires on strongly grazing (|n·V| < 1/jump_px)
//! parts of one sheet, which lie next to a contour anyway; it cannot see contours where two
//! sheets touch without a depth gap.

use crate::MeshModel;
use glam::{DVec2, DVec3};
use nib_render::camera::Camera;
use nib_render::reference::Reference;
use rayon::prelude::*;

/// Ray-cast the reference of a preprocessed mesh for `cam` at `ss`× resolution.
pub fn reference(model: &MeshModel, cam: &Camera, ss: u32) -> Reference {
    let ss = ss.max(1);
    let hi = Camera { width: cam.width * ss, height: cam.height * ss, ..*cam };
    let (w, h) = (hi.width as usize, hi.height as usize);
    let hits: Vec<Option<(DVec3, u32)>> = (0..w * h)
        .into_par_iter()
        .with_min_len(1024)
        .map(|k| {
            let px = DVec2::new((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
            let (o, d) = hi.ray(px);
            model.bvh.first_hit(o, d, 0.0, f64::INFINITY).map(|(t, f)| (o + d * t, f))
        })
        .collect();
    let depth: Vec<f64> = hits.iter().map(|h| h.map_or(f64::INFINITY, |(p, _)| cam.project(p).depth)).collect();
    let normal: Vec<DVec3> = hits
        .par_iter()
        .with_min_len(1024)
        .map(|h| h.map_or(DVec3::ZERO, |(p, f)| interpolated_normal(model, f as usize, p)))
        .collect();
    let jump_px = 8.0;
    let contours: Vec<DVec2> = (0..w * h)
        .into_par_iter()
        .with_min_len(1024)
        .flat_map_iter(|k| {
            let (i, j) = (k % w, k / w);
            let mut out = Vec::new();
            for (di, dj) in [(1usize, 0usize), (0, 1)] {
                let (i2, j2) = (i + di, j + dj);
                if i2 >= w || j2 >= h {
                    continue;
                }
                let k2 = i2 + j2 * w;
                let edge = match (hits[k], hits[k2]) {
                    (Some(_), None) | (None, Some(_)) => true,
                    (Some((a, _)), Some((b, _))) => (a - b).length() > jump_px * hi.world_per_px(a.lerp(b, 0.5)),
                    _ => false,
                };
                if edge {
                    let m = DVec2::new(i as f64 + 0.5 + 0.5 * di as f64, j as f64 + 0.5 + 0.5 * dj as f64);
                    out.push(m / ss as f64);
                }
            }
            out
        })
        .collect();
    Reference { ss, width: w, height: h, depth, normal, contours, size: model.diagonal }
}

/// The barycentric blend of face `f`'s vertex normals at `p`.
fn interpolated_normal(model: &MeshModel, f: usize, p: DVec3) -> DVec3 {
    let t = model.mesh.triangles[f];
    let [a, b, c] = t.map(|i| model.mesh.positions[i as usize]);
    let n = (b - a).cross(c - a);
    let area2 = n.length_squared();
    if area2 <= 0.0 {
        return model.edges.face_normals[f];
    }
    let wa = (b - p).cross(c - p).dot(n) / area2;
    let wb = (c - p).cross(a - p).dot(n) / area2;
    let wc = 1.0 - wa - wb;
    let vn = |i: u32| model.vertex_normals[i as usize];
    (vn(t[0]) * wa + vn(t[1]) * wb + vn(t[2]) * wc).normalize_or(model.edges.face_normals[f])
}
