//! Edge adjacency of a triangle soup: the unique edges, the faces around each edge and the
//! edges of each face (the static half of the edge buffer, [FT] §3.1 after Buchanan & Sousa).
//!
//! Built in O(n) with a counting sort on the lower vertex of each edge, so it costs a few tens
//! of milliseconds at 725K triangles. Edge order is by `(lower vertex, higher vertex)`, faces
//! around an edge in increasing face order: the result depends only on the input.
//! Written here rather than taken from a crate because the mesh crates that offer it
//! (half-edge libraries) reject exactly the non-manifold input this crate must accept.

/// Edges and their faces. Works for any triangle list, manifold or not.
#[derive(Clone, Debug, Default)]
pub struct Topology {
    /// Unique edges as `[lower, higher]` vertex indices.
    pub edges: Vec<[u32; 2]>,
    /// `edge_faces[edge_face_start[e]..edge_face_start[e + 1]]` are the faces of edge `e`.
    pub edge_face_start: Vec<u32>,
    /// Faces around each edge (see `edge_face_start`).
    pub edge_faces: Vec<u32>,
    /// The edges of each face: `face_edges[f][k]` joins corners `k` and `(k + 1) % 3`.
    pub face_edges: Vec<[u32; 3]>,
}

impl Topology {
    /// Build the adjacency of `triangles` over `n_vertices` vertices (indices must be in range).
    pub fn new(triangles: &[[u32; 3]], n_vertices: usize) -> Topology {
        // Counting sort of the 3F half-edges by their lower vertex.
        let mut start = vec![0u32; n_vertices + 1];
        for t in triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                start[a.min(b) as usize + 1] += 1;
            }
        }
        for i in 0..n_vertices {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        // (higher vertex, face, corner) per half-edge.
        let mut half = vec![(0u32, 0u32, 0u8); 3 * triangles.len()];
        for (f, t) in triangles.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                let lo = a.min(b) as usize;
                half[fill[lo] as usize] = (a.max(b), f as u32, k as u8);
                fill[lo] += 1;
            }
        }
        let mut edges = Vec::with_capacity(3 * triangles.len() / 2 + 16);
        let mut edge_face_start = Vec::with_capacity(edges.capacity() + 1);
        let mut edge_faces = Vec::with_capacity(3 * triangles.len());
        let mut face_edges = vec![[u32::MAX; 3]; triangles.len()];
        for lo in 0..n_vertices {
            let bucket = &mut half[start[lo] as usize..start[lo + 1] as usize];
            bucket.sort_unstable();
            let mut i = 0;
            while i < bucket.len() {
                let hi = bucket[i].0;
                let e = edges.len() as u32;
                edges.push([lo as u32, hi]);
                edge_face_start.push(edge_faces.len() as u32);
                while i < bucket.len() && bucket[i].0 == hi {
                    let (_, f, k) = bucket[i];
                    // A face listing the same edge twice cannot happen for non-degenerate
                    // triangles; keep the face once.
                    let first_of_edge = edge_face_start[e as usize] as usize == edge_faces.len();
                    if first_of_edge || edge_faces.last() != Some(&f) {
                        edge_faces.push(f);
                    }
                    face_edges[f as usize][k as usize] = e;
                    i += 1;
                }
            }
        }
        edge_face_start.push(edge_faces.len() as u32);
        Topology { edges, edge_face_start, edge_faces, face_edges }
    }

    /// Number of edges.
    pub fn len(&self) -> usize {
        self.edges.len()
    }

    /// True when there are no edges.
    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }

    /// Faces of edge `e`.
    #[inline]
    pub fn faces(&self, e: usize) -> &[u32] {
        &self.edge_faces[self.edge_face_start[e] as usize..self.edge_face_start[e + 1] as usize]
    }

    /// Edges with exactly one face.
    pub fn boundary_count(&self) -> usize {
        (0..self.len()).filter(|&e| self.faces(e).len() == 1).count()
    }

    /// Edges with more than two faces.
    pub fn nonmanifold_count(&self) -> usize {
        (0..self.len()).filter(|&e| self.faces(e).len() > 2).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tetrahedron_has_six_edges_with_two_faces() {
        let t = Topology::new(&[[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]], 4);
        assert_eq!(t.len(), 6);
        assert!((0..6).all(|e| t.faces(e).len() == 2));
        assert!(t.face_edges.iter().flatten().all(|&e| e < 6));
    }
}
