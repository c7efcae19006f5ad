//! Smooth-surface contours by interpolation ([FT] §3.1, after Hertzmann & Zorin 2000).
//!
//! Per-vertex normals (angle-weighted), `g = n·(x − E)` per vertex (or `n·d` for an
//! orthographic camera), and on each face the segment joining the zero crossings of `g` on its
//! edges. Chained, these give contours with far fewer zig-zags than silhouette edges because
//! the zero set of a linearly interpolated function has no steps.

use crate::load::Mesh;
use glam::DVec3;

/// Angle-weighted unit vertex normals (Thürmer & Wüthrich); vertices without faces get zero.
pub fn vertex_normals(mesh: &Mesh) -> Vec<DVec3> {
    use rayon::prelude::*;
    // Corner contributions in parallel, then a sequential scatter (deterministic sums).
    let corners: Vec<[DVec3; 3]> = mesh
        .triangles
        .par_iter()
        .with_min_len(crate::edge_buffer::CHUNK)
        .map(|t| {
            let p = t.map(|i| mesh.positions[i as usize]);
            let fn_ = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
            let e = [
                (p[1] - p[0]).normalize_or_zero(),
                (p[2] - p[1]).normalize_or_zero(),
                (p[0] - p[2]).normalize_or_zero(),
            ];
            // Corner k lies between edge k (outgoing) and edge k+2 (incoming, reversed).
            [0, 1, 2].map(|k| {
                let (a, b) = (e[k], -e[(k + 2) % 3]);
                fn_ * a.cross(b).length().atan2(a.dot(b))
            })
        })
        .collect();
    let mut n = vec![DVec3::ZERO; mesh.positions.len()];
    for (t, c) in mesh.triangles.iter().zip(&corners) {
        for k in 0..3 {
            n[t[k] as usize] += c[k];
        }
    }
    n.par_iter_mut().with_min_len(crate::edge_buffer::CHUNK).for_each(|v| *v = v.normalize_or_zero());
    n
}

/// The contour of one view: `g = n·(x − E)` per vertex (or `n·d` orthographic) and the
/// zero-crossing segments, one per face whose vertices disagree in sign.
#[derive(Clone, Debug, Default)]
pub struct Contour {
    /// `g` per vertex.
    pub g: Vec<f64>,
    /// Segments as pairs of mesh edge ids (the crossing on each edge is a chain node).
    pub segments: Vec<[u32; 2]>,
}

/// Zero-crossing segments of `n·V` for one view (a face with `g ≥ 0` at all vertices, or
/// `< 0` at all, has none; zero counts as positive so each crossing is found once). Faces
/// flagged in `skip_face` get no segment.
pub fn contour(
    mesh: &Mesh,
    normals: &[DVec3],
    faces_edges: &[[u32; 3]],
    skip_face: Option<&[bool]>,
    cam: &nib_render::Camera,
) -> Contour {
    use rayon::prelude::*;
    let persp = cam.is_perspective();
    let fwd = cam.basis().0;
    let g: Vec<f64> = mesh
        .positions
        .par_iter()
        .zip(normals)
        .with_min_len(crate::edge_buffer::CHUNK)
        .map(|(&x, n)| if persp { n.dot(x - cam.eye) } else { n.dot(fwd) })
        .collect();
    let segments = mesh
        .triangles
        .par_chunks(crate::edge_buffer::CHUNK)
        .zip(faces_edges.par_chunks(crate::edge_buffer::CHUNK))
        .enumerate()
        .map(|(c, (tris, fes))| {
            let mut out = vec![];
            for (k, (t, fe)) in tris.iter().zip(fes).enumerate() {
                if skip_face.is_some_and(|sf| sf[c * crate::edge_buffer::CHUNK + k]) {
                    continue;
                }
                let s = t.map(|i| g[i as usize] >= 0.0);
                if s[0] == s[1] && s[1] == s[2] {
                    continue;
                }
                let mut pair = [u32::MAX; 2];
                let mut k = 0;
                for j in 0..3 {
                    if s[j] != s[(j + 1) % 3] && k < 2 {
                        pair[k] = fe[j];
                        k += 1;
                    }
                }
                if k == 2 {
                    out.push(pair);
                }
            }
            out
        })
        .collect::<Vec<Vec<[u32; 2]>>>()
        .concat();
    Contour { g, segments }
}

/// The zero crossing of `g` on edge `[a, b]`.
pub fn crossing(mesh: &Mesh, g: &[f64], edge: [u32; 2]) -> DVec3 {
    let (a, b) = (edge[0] as usize, edge[1] as usize);
    let (ga, gb) = (g[a], g[b]);
    let t = if (ga - gb).abs() > 0.0 { (ga / (ga - gb)).clamp(0.0, 1.0) } else { 0.5 };
    mesh.positions[a].lerp(mesh.positions[b], t)
}
