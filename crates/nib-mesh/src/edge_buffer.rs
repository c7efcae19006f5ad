//! The edge buffer ([FT] §3.1 step 1, after Buchanan & Sousa 2000).
//!
//! Static part (built once): unique edges with their faces, unit face normals, the plane
//! offset `N·X` of each face (X its centroid), and the signed dihedral angle of each edge with
//! two faces. Per view, each face gets a front bit from the face test `N·(X − E) < 0` (with an
//! orthographic camera: `N·d < 0`, d the forward axis), and each edge is classified from the
//! bits of its faces: **silhouette** (a front and a back face), **boundary** (one face) or
//! **crease** (|dihedral| above a threshold, at least one face in front). A silhouette that is
//! also a crease is reported as a silhouette only.
//!
//! The per-view work is two flat passes (faces, then edges) in fixed chunks with rayon, so the
//! result is the same with any thread count. Guarantee: every silhouette edge has a front and a
//! back face (property-tested). Edges with more than two faces are silhouettes when their faces
//! disagree, and never creases.

use crate::load::Mesh;
use crate::topology::Topology;
use glam::DVec3;
use nib_render::camera::Camera;
use rayon::prelude::*;

/// Work is split into chunks of this many faces or edges (fixed: deterministic reductions).
pub const CHUNK: usize = 16 * 1024;

/// The static edge buffer of a mesh.
#[derive(Clone, Debug, Default)]
pub struct EdgeBuffer {
    /// Edges and faces.
    pub topo: Topology,
    /// Unit face normals (zero for degenerate faces).
    pub face_normals: Vec<DVec3>,
    /// Face centroids (the midpoint X of the face test).
    pub face_centroids: Vec<DVec3>,
    /// Face areas.
    pub face_areas: Vec<f64>,
    /// `N·X` per face, so the face test is `N·X − N·E < 0`.
    face_offset: Vec<f64>,
    /// Signed dihedral angle (radians) per edge: the angle between the two face normals,
    /// positive where the edge is convex, zero for edges without exactly two faces.
    pub dihedral: Vec<f64>,
    /// Boundary edges (one face), increasing.
    pub boundary: Vec<u32>,
    /// Two-face edges with |dihedral| above [`CREASE_CANDIDATE_RAD`], by decreasing |dihedral|
    /// (ties by index): the creases of any threshold above that are a prefix.
    crease_candidates: Vec<u32>,
}

/// Crease thresholds above this use the precomputed candidate list (no pass over all edges).
pub const CREASE_CANDIDATE_RAD: f64 = 0.1745; // 10°

/// Edge classes of one view (edge indices, increasing).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EdgeClasses {
    /// A front and a back face.
    pub silhouette: Vec<u32>,
    /// A single face.
    pub boundary: Vec<u32>,
    /// Dihedral angle above the threshold, some face in front, not a silhouette.
    pub crease: Vec<u32>,
}

impl EdgeBuffer {
    /// Build the edge buffer of a mesh.
    pub fn new(mesh: &Mesh) -> EdgeBuffer {
        let topo = Topology::new(&mesh.triangles, mesh.positions.len());
        let per_face: Vec<(DVec3, DVec3, f64)> = mesh
            .triangles
            .par_iter()
            .with_min_len(CHUNK)
            .map(|t| {
                let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
                let cr = (b - a).cross(c - a);
                (cr.normalize_or_zero(), (a + b + c) / 3.0, 0.5 * cr.length())
            })
            .collect();
        let face_normals: Vec<DVec3> = per_face.iter().map(|f| f.0).collect();
        let face_centroids: Vec<DVec3> = per_face.iter().map(|f| f.1).collect();
        let face_areas = per_face.iter().map(|f| f.2).collect();
        let face_offset = face_normals.iter().zip(&face_centroids).map(|(n, x)| n.dot(*x)).collect();
        let dihedral: Vec<f64> = (0..topo.len())
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|e| {
                let fs = topo.faces(e);
                if fs.len() != 2 {
                    return 0.0;
                }
                let (n0, n1) = (face_normals[fs[0] as usize], face_normals[fs[1] as usize]);
                // atan2 keeps small angles exact (acos loses half the digits near 1).
                let ang = n0.cross(n1).length().atan2(n0.dot(n1));
                // Convex when the far vertex of face 1 lies below the plane of face 0.
                let t1 = mesh.triangles[fs[1] as usize];
                let [u, v] = topo.edges[e];
                let far = t1.iter().copied().find(|&i| i != u && i != v).unwrap_or(u);
                let d = (mesh.positions[far as usize] - mesh.positions[u as usize]).dot(n0);
                if d > 0.0 {
                    -ang
                } else {
                    ang
                }
            })
            .collect();
        let boundary = (0..topo.len() as u32).filter(|&e| topo.faces(e as usize).len() == 1).collect();
        let mut crease_candidates: Vec<u32> = (0..topo.len() as u32)
            .filter(|&e| topo.faces(e as usize).len() == 2 && dihedral[e as usize].abs() > CREASE_CANDIDATE_RAD)
            .collect();
        crease_candidates
            .sort_by(|&a, &b| dihedral[b as usize].abs().total_cmp(&dihedral[a as usize].abs()).then(a.cmp(&b)));
        EdgeBuffer {
            topo,
            face_normals,
            face_centroids,
            face_areas,
            face_offset,
            dihedral,
            boundary,
            crease_candidates,
        }
    }

    /// Number of faces.
    pub fn faces(&self) -> usize {
        self.face_normals.len()
    }

    /// Front bits of all faces for a camera into `front` (resized): `N·(X − E) < 0`.
    pub fn front_faces(&self, cam: &Camera, front: &mut Vec<bool>) {
        front.resize(self.faces(), false);
        let persp = cam.is_perspective();
        let (e, d) = (cam.eye, cam.basis().0);
        front.par_chunks_mut(CHUNK).enumerate().for_each(|(c, out)| {
            let base = c * CHUNK;
            for (k, o) in out.iter_mut().enumerate() {
                let n = self.face_normals[base + k];
                *o = if persp { self.face_offset[base + k] - n.dot(e) < 0.0 } else { n.dot(d) < 0.0 };
            }
        });
    }

    /// Classify the edges for one view, given the front bits of [`EdgeBuffer::front_faces`].
    pub fn classify(&self, front: &[bool], crease_angle_rad: f64) -> EdgeClasses {
        let n = self.topo.len();
        let parts: Vec<EdgeClasses> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let mut out = EdgeClasses::default();
                for e in c * CHUNK..((c + 1) * CHUNK).min(n) {
                    let fs = self.topo.faces(e);
                    let nf = fs.iter().filter(|&&f| front[f as usize]).count();
                    if fs.len() == 1 {
                        out.boundary.push(e as u32);
                    } else if nf > 0 && nf < fs.len() {
                        out.silhouette.push(e as u32);
                    } else if nf > 0 && fs.len() == 2 && self.dihedral[e].abs() > crease_angle_rad {
                        out.crease.push(e as u32);
                    }
                }
                out
            })
            .collect();
        let mut all = EdgeClasses::default();
        for p in parts {
            all.silhouette.extend(p.silhouette);
            all.boundary.extend(p.boundary);
            all.crease.extend(p.crease);
        }
        all
    }

    /// Crease edges (two faces, |dihedral| above the threshold) in decreasing |dihedral|;
    /// uses the precomputed candidates for thresholds above [`CREASE_CANDIDATE_RAD`].
    fn crease_list(&self, crease_angle_rad: f64) -> Vec<u32> {
        if crease_angle_rad > CREASE_CANDIDATE_RAD {
            let k = self.crease_candidates.partition_point(|&e| self.dihedral[e as usize].abs() > crease_angle_rad);
            self.crease_candidates[..k].to_vec()
        } else {
            self.creases(crease_angle_rad)
        }
    }

    /// The classes for interpolated contours: boundaries, creases with a front face, and as
    /// "silhouettes" only the silhouette edges that are also creases (sharp outlines, where
    /// interpolated normals mean nothing). Looks only at crease candidates, not every edge.
    pub fn classify_features(&self, front: &[bool], crease_angle_rad: f64) -> EdgeClasses {
        let mut out = EdgeClasses { boundary: self.boundary.clone(), ..EdgeClasses::default() };
        for e in self.crease_list(crease_angle_rad) {
            let fs = self.topo.faces(e as usize);
            match fs.iter().filter(|&&f| front[f as usize]).count() {
                0 => {}
                1 => out.silhouette.push(e),
                _ => out.crease.push(e),
            }
        }
        out.silhouette.sort_unstable();
        out.crease.sort_unstable();
        out
    }

    /// Faces touching a crease edge: their interpolated contour is not drawn (the sharp edge's
    /// silhouette is, see [`EdgeBuffer::classify_features`]).
    pub fn sharp_faces(&self, crease_angle_rad: f64) -> Vec<bool> {
        let mut sharp = vec![false; self.faces()];
        for e in self.crease_list(crease_angle_rad) {
            for &f in self.topo.faces(e as usize) {
                sharp[f as usize] = true;
            }
        }
        sharp
    }

    /// Edges whose |dihedral| exceeds the threshold, independent of view.
    pub fn creases(&self, crease_angle_rad: f64) -> Vec<u32> {
        (0..self.topo.len() as u32).filter(|&e| self.dihedral[e as usize].abs() > crease_angle_rad).collect()
    }

    /// Mean edge length (the mesh resolution that ray offsets scale with).
    pub fn mean_edge_length(&self, mesh: &Mesh) -> f64 {
        if self.topo.is_empty() {
            return 0.0;
        }
        let s: f64 = self
            .topo
            .edges
            .iter()
            .map(|&[a, b]| (mesh.positions[a as usize] - mesh.positions[b as usize]).length())
            .sum();
        s / self.topo.len() as f64
    }
}
