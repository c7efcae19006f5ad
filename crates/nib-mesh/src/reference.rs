//! A ray-cast reference for meshes, in the form `nib_render::reference::evaluate` scores
//! against, so `nib eval` works for meshes as for implicit surfaces.
//!
//! One ray per pixel at `ss`× resolution, nearest hit from the BVH, interpolated vertex normal.
//! Visible occluding contour points lie between neighbouring rays where one hits and the other
//! misses, or where both hit but the depth is discontinuous between them (one sheet occludes
//! another). Each such pair gives one point, placed by bisecting the image segment between
//! the two rays ([`BISECTIONS`] halvings, so within 1/64 of a reference pixel of the
//! transition on the ray grid line).
//!
//! Depth discontinuity is decided by bisection, not by the size of the gap alone: a pair whose
//! hit points are more than [`SCREEN_PX`] pixel footprints apart is a candidate, and the
//! segment is halved towards the larger gap; a true occlusion keeps its gap (at least half of
//! it) down to the finest interval, while a grazing part of one continuous sheet — common on
//! coarse meshes, where one facet seen nearly edge-on spans several pixels — has a gap that
//! halves with the interval. A gap-only rule (the first version of this file used 8
//! footprints) marks such facets as contours across their whole width and so charges a
//! correct outline with misses up to several pixels inside it (it was most of the bunny's and
//! skull's "missed" reference points). Not seen: contours where two sheets touch with a gap of
//! less than [`SCREEN_PX`] footprints, and contours thinner than the ray spacing.

use crate::MeshModel;
use glam::{DVec2, DVec3};
use nib_render::camera::Camera;
use nib_render::reference::Reference;
use rayon::prelude::*;

/// A neighbour pair whose hit points are farther apart than this many pixel footprints is a
/// candidate depth discontinuity (confirmed or rejected by bisection).
pub const SCREEN_PX: f64 = 2.0;

/// Halvings of a candidate pair's image segment (2⁻⁷ of the ray spacing).
pub const BISECTIONS: usize = 7;

/// Ray-cast the reference of a preprocessed mesh for `cam` at `ss`× resolution.
pub fn reference(model: &MeshModel, cam: &Camera, ss: u32) -> Reference {
    let ss = ss.max(1);
    let hi = Camera { width: cam.width * ss, height: cam.height * ss, ..*cam };
    let (w, h) = (hi.width as usize, hi.height as usize);
    let cast = |px: DVec2| -> Option<(DVec3, u32)> {
        let (o, d) = hi.ray(px);
        model.bvh.first_hit(o, d, 0.0, f64::INFINITY).map(|(t, f)| (o + d * t, f))
    };
    let centre = |k: usize| DVec2::new((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
    let hits: Vec<Option<(DVec3, u32)>> =
        (0..w * h).into_par_iter().with_min_len(1024).map(|k| cast(centre(k))).collect();
    let depth: Vec<f64> = hits.iter().map(|h| h.map_or(f64::INFINITY, |(p, _)| cam.project(p).depth)).collect();
    let normal: Vec<DVec3> = hits
        .par_iter()
        .with_min_len(1024)
        .map(|h| h.map_or(DVec3::ZERO, |(p, f)| interpolated_normal(model, f as usize, p)))
        .collect();
    let contours = nib_render::reference::neighbour_contours(w, h, |k, k2| {
        let (ha, hb) = (hits[k].map(|h| h.0), hits[k2].map(|h| h.0));
        transition(&hi, &|px| cast(px).map(|h| h.0), centre(k), centre(k2), ha, hb).map(|m| m / ss as f64)
    });
    // Triangles are hit exactly: no sheet is stepped over.
    Reference { ss, width: w, height: h, depth, normal, contours, size: model.diagonal, thin_capped: 0 }
}

/// The occluding contour point between neighbouring rays through image points `pa` and `pb`
/// (hits `ha`, `hb`), if there is one: see the module docs.
fn transition(
    hi: &Camera,
    cast: &impl Fn(DVec2) -> Option<DVec3>,
    pa: DVec2,
    pb: DVec2,
    ha: Option<DVec3>,
    hb: Option<DVec3>,
) -> Option<DVec2> {
    let (mut a, mut b) = (pa, pb);
    let (mut xa, mut xb) = (ha, hb);
    let gap0 = match (ha, hb) {
        (None, None) => return None,
        (Some(x), Some(y)) => {
            let g = (x - y).length();
            if !(g > SCREEN_PX * hi.world_per_px(x.lerp(y, 0.5))) {
                return None;
            }
            Some(g)
        }
        _ => None,
    };
    // A miss on one side is a contour whatever the gap did before it.
    let mut silhouette = gap0.is_none();
    for _ in 0..BISECTIONS {
        let m = 0.5 * (a + b);
        let xm = cast(m);
        match (xa, xm, xb) {
            // Keep the half with the hit/miss change.
            (Some(_), None, _) | (None, Some(_), Some(_)) => {
                silhouette = true;
                (b, xb) = (m, xm);
            }
            (None, None, _) | (_, Some(_), None) => (a, xa) = (m, xm),
            (Some(p), Some(q), Some(r)) => {
                if (p - q).length() >= (q - r).length() {
                    (b, xb) = (m, xm);
                } else {
                    (a, xa) = (m, xm);
                }
            }
        }
    }
    let keep = silhouette
        || match (gap0, xa, xb) {
            (Some(g), Some(p), Some(q)) => (p - q).length() > 0.5 * g,
            _ => false,
        };
    keep.then_some(0.5 * (a + b))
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
