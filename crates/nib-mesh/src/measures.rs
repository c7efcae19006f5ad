//! Edge shape measures for interior strokes ([FT] §3.2), from an edge's two faces only.
//!
//! For an edge `e` with faces `f0, f1` (unit normals `n0, n1`, areas `A0, A1`):
//! - **dihedral angle** `θ`: the angle between `n0` and `n1`, positive where the edge is
//!   convex (the far vertex of `f1` lies below the plane of `f0`);
//! - **mean curvature** `H = θ |e| / (2 (A0 + A1))`: the normal curvature across the edge is
//!   `θ / w` with `w = (A0 + A1)/|e|` the width of the strip the two faces span, and the
//!   curvature along the edge is zero, so `H = θ / (2w)` (exact in the limit on a cylinder
//!   of radius `r`: `1/(2r)` across its ruling edges). **Positive** and **negative mean
//!   curvature** are its two halves (`max(H, 0)`, `max(−H, 0)`);
//! - **slope steepness**: the angle between the edge normal `normalize(n0 + n1)` and the up
//!   vector, degrees (0 = flat ground, 90 = a vertical wall, 180 = an overhang facing down);
//! - **slope aspect**: the compass direction of the normal's horizontal part, degrees
//!   clockwise from `north` seen from above (geomorphology's aspect), 0 for flat edges.
//!
//! Boundary and non-manifold edges get θ = H = 0 and the normal of their first face. Nothing
//! here depends on the view, so it is computed once in preprocessing.
//!
//! Per-vertex principal curvatures and directions ([`vertex_curvatures`]) follow Rusinkiewicz
//! (2004): a second fundamental form per face, fitted by least squares to the differences of
//! the vertex normals along its three edges, rotated into each corner's vertex frame and
//! averaged with corner-area weights, then diagonalised. Results use `nib_field::Curvature`
//! (sign: positive where the surface bends away from the outward normal, a sphere of radius r
//! has κ1 = κ2 = 1/r), so the implicit pipeline's hatching conventions carry over. Degenerate
//! faces are skipped and counted.

use crate::edge_buffer::EdgeBuffer;
use crate::load::Mesh;
use glam::{DMat3, DVec3};
use nib_field::Curvature;
use rayon::prelude::*;

/// Per-edge measures (indexed like the edge buffer's edges).
#[derive(Clone, Debug, Default)]
pub struct EdgeMeasures {
    /// Signed dihedral angle, radians (convex positive).
    pub dihedral: Vec<f64>,
    /// Edge-based mean curvature estimate, 1/world units (convex positive).
    pub mean_curvature: Vec<f64>,
    /// Slope steepness, degrees in `[0, 180]`.
    pub steepness_deg: Vec<f64>,
    /// Slope aspect, degrees in `[0, 360)`.
    pub aspect_deg: Vec<f64>,
    /// Edge normal (unit).
    pub normal: Vec<DVec3>,
}

impl EdgeMeasures {
    /// Compute the measures with the given up and north directions.
    pub fn new(mesh: &Mesh, eb: &EdgeBuffer, up: DVec3, north: DVec3) -> EdgeMeasures {
        let up = up.normalize_or(DVec3::Y);
        let north = (north - up * north.dot(up)).normalize_or(up.any_orthonormal_vector());
        let east = north.cross(up);
        let rows: Vec<(f64, f64, f64, f64, DVec3)> = (0..eb.topo.len())
            .into_par_iter()
            .with_min_len(crate::edge_buffer::CHUNK)
            .map(|e| {
                let fs = eb.topo.faces(e);
                let theta = eb.dihedral[e];
                let [a, b] = eb.topo.edges[e];
                let len = (mesh.positions[a as usize] - mesh.positions[b as usize]).length();
                let (h, n) = if fs.len() == 2 {
                    let area = eb.face_areas[fs[0] as usize] + eb.face_areas[fs[1] as usize];
                    let h = if area > 0.0 { theta * len / (2.0 * area) } else { 0.0 };
                    let n = (eb.face_normals[fs[0] as usize] + eb.face_normals[fs[1] as usize]).normalize_or_zero();
                    (h, n)
                } else {
                    (0.0, fs.first().map_or(DVec3::ZERO, |&f| eb.face_normals[f as usize]))
                };
                let steep = n.dot(up).clamp(-1.0, 1.0).acos().to_degrees();
                let hz = n - up * n.dot(up);
                let aspect = if hz.length() < 1e-9 {
                    0.0
                } else {
                    hz.dot(east).atan2(hz.dot(north)).to_degrees().rem_euclid(360.0)
                };
                (theta, h, steep, aspect, n)
            })
            .collect();
        EdgeMeasures {
            dihedral: rows.iter().map(|r| r.0).collect(),
            mean_curvature: rows.iter().map(|r| r.1).collect(),
            steepness_deg: rows.iter().map(|r| r.2).collect(),
            aspect_deg: rows.iter().map(|r| r.3).collect(),
            normal: rows.iter().map(|r| r.4).collect(),
        }
    }

    /// `max(H, 0)` of edge `e`.
    pub fn positive_mean_curvature(&self, e: usize) -> f64 {
        self.mean_curvature[e].max(0.0)
    }

    /// `max(−H, 0)` of edge `e`.
    pub fn negative_mean_curvature(&self, e: usize) -> f64 {
        (-self.mean_curvature[e]).max(0.0)
    }
}

/// Rotate the frame `(u, v)` perpendicular to `n_old` so it is perpendicular to `n_new`
/// (the minimal rotation taking one normal to the other).
fn rotate_frame(u: DVec3, v: DVec3, n_old: DVec3, n_new: DVec3) -> (DVec3, DVec3) {
    let d = n_old.dot(n_new);
    if d <= -1.0 + 1e-12 {
        return (-u, -v);
    }
    let perp = n_new - n_old * d;
    let dperp = (n_old + n_new) / (1.0 + d);
    (u - dperp * u.dot(perp), v - dperp * v.dot(perp))
}

/// Principal curvatures and directions per vertex, and the number of faces skipped as
/// degenerate. `normals` are the unit vertex normals.
pub fn vertex_curvatures(mesh: &Mesh, normals: &[DVec3]) -> (Vec<Curvature>, usize) {
    let nv = mesh.positions.len();
    // Per face: frame (t, b, n_f), tensor (e, f, g) and area; None if degenerate.
    let faces: Vec<Option<FaceForm>> = mesh
        .triangles
        .par_iter()
        .with_min_len(crate::edge_buffer::CHUNK)
        .map(|t| {
            let p = t.map(|i| mesh.positions[i as usize]);
            let n = t.map(|i| normals[i as usize]);
            let cr = (p[1] - p[0]).cross(p[2] - p[0]);
            let area = 0.5 * cr.length();
            let nf = cr.normalize_or_zero();
            let tt = (p[2] - p[1]).normalize_or_zero();
            if nf == DVec3::ZERO || tt == DVec3::ZERO {
                return None;
            }
            let bb = nf.cross(tt);
            let mut m = DMat3::ZERO;
            let mut rhs = DVec3::ZERO;
            for i in 0..3 {
                let e = p[(i + 2) % 3] - p[(i + 1) % 3];
                let dn = n[(i + 2) % 3] - n[(i + 1) % 3];
                let (eu, ev) = (e.dot(tt), e.dot(bb));
                let (nu, nvv) = (dn.dot(tt), dn.dot(bb));
                let r1 = DVec3::new(eu, ev, 0.0);
                let r2 = DVec3::new(0.0, eu, ev);
                m += outer(r1, r1) + outer(r2, r2);
                rhs += r1 * nu + r2 * nvv;
            }
            if m.determinant().abs() < 1e-300 {
                return None;
            }
            let x = m.inverse() * rhs;
            Some((tt, bb, nf, [x.x, x.y, x.z], area))
        })
        .collect();
    let skipped = faces.iter().filter(|f| f.is_none()).count();
    // Vertex frames.
    let frames: Vec<(DVec3, DVec3)> = normals
        .iter()
        .map(|n| {
            let u = n.any_orthonormal_vector();
            (u, n.cross(u))
        })
        .collect();
    let mut acc = vec![([0.0f64; 3], 0.0f64); nv];
    for (t, f) in mesh.triangles.iter().zip(&faces) {
        let Some((tt, bb, nf, [e, ff, g], area)) = *f else { continue };
        for &vi in t {
            let v = vi as usize;
            let (uv, vv) = frames[v];
            let (tu, tv) = rotate_frame(tt, bb, nf, normals[v]);
            let (u1, v1) = (uv.dot(tu), uv.dot(tv));
            let (u2, v2) = (vv.dot(tu), vv.dot(tv));
            let ii = |a: (f64, f64), b: (f64, f64)| a.0 * (e * b.0 + ff * b.1) + a.1 * (ff * b.0 + g * b.1);
            let w = area / 3.0;
            let a = &mut acc[v];
            a.0[0] += w * ii((u1, v1), (u1, v1));
            a.0[1] += w * ii((u1, v1), (u2, v2));
            a.0[2] += w * ii((u2, v2), (u2, v2));
            a.1 += w;
        }
    }
    let out = (0..nv)
        .map(|v| {
            let n = normals[v];
            let (u, w) = frames[v];
            let (s, wt) = acc[v];
            if wt <= 0.0 {
                return Curvature { normal: n, k1: 0.0, k2: 0.0, d1: u, d2: w, umbilic: true };
            }
            let (e, f, g) = (s[0] / wt, s[1] / wt, s[2] / wt);
            // Eigen-decomposition of [[e, f], [f, g]].
            let mean = 0.5 * (e + g);
            let r = (0.25 * (e - g) * (e - g) + f * f).sqrt();
            let (k1, k2) = (mean + r, mean - r);
            let ang = 0.5 * (2.0 * f).atan2(e - g);
            let d1 = (u * ang.cos() + w * ang.sin()).normalize_or(u);
            let d2 = n.cross(d1);
            Curvature { normal: n, k1, k2, d1, d2, umbilic: r <= 1e-3 * (k1.abs() + k2.abs()) }
        })
        .collect();
    (out, skipped)
}

/// A face's frame `(t, b, n)`, second fundamental form `(e, f, g)` in it, and its area.
type FaceForm = (DVec3, DVec3, DVec3, [f64; 3], f64);

fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}
