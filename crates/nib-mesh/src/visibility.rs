//! Hidden lines on meshes ([FT] §3.1 stylisation with hidden-line removal; [F05] §9.2 for the
//! ray test).
//!
//! Two methods answer "is this point on a stroke seen by the eye?":
//! - **Ray casting** against a BVH of the triangles: a point is hidden when a triangle lies on
//!   the segment from the point to the eye. Depth-offset rule, so that a silhouette or contour
//!   is never hidden by its own faces: for a stroke along a mesh edge the two faces it
//!   borders are skipped, for an interpolated contour segment the stars of the vertices of
//!   the two edges it joins (see `skips`), and hits closer than `offset` (a fraction of the
//!   mean edge length) to the point are ignored.
//! - A **z-buffer**: triangle depths rasterised at the camera resolution (in fixed chunks of
//!   triangles, one buffer each, merged by `min`, so deterministic). A point is visible when
//!   its depth is at most the largest depth in its 3×3 pixel neighbourhood plus a tolerance —
//!   the neighbourhood maximum lets silhouette points, where the surface is seen edge-on, see
//!   past their own grazing faces. Faster for dense strokes; wrong by up to a pixel or two near
//!   occluding edges.
//!
//! Visibility changes along a stroke are refined by bisection to `refine_px`.
//!
//! The BVH is written here (median-of-centroid-bounds splits, 4 triangles per leaf, flat
//! array, iterative any-hit traversal) rather than taken from a crate: the maintained BVH
//! crates pull in nalgebra or their own vector types and f32 geometry, and this one is ~150
//! lines over glam `DVec3`.

use crate::load::Mesh;
use glam::DVec3;
use nib_render::camera::Camera;
use rayon::prelude::*;

/// Which hidden-line method to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum VisibilityMethod {
    /// Ray casting against the BVH (the reference).
    #[default]
    Raycast,
    /// Image-space z-buffer.
    ZBuffer,
    /// Everything visible.
    Off,
}

/// Hidden-line settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisibilityConfig {
    /// Method.
    pub method: VisibilityMethod,
    /// Test strokes every this many pixels.
    pub sample_px: f64,
    /// Bisect visibility changes down to this length, pixels.
    pub refine_px: f64,
    /// Ignore ray hits closer than this many mean edge lengths.
    pub offset_edges: f64,
    /// Z-buffer depth tolerance in pixels (world size of a pixel at the point).
    pub zbuffer_tolerance_px: f64,
}

impl Default for VisibilityConfig {
    fn default() -> Self {
        VisibilityConfig {
            method: VisibilityMethod::Raycast,
            sample_px: 3.0,
            refine_px: 0.25,
            offset_edges: 0.3,
            zbuffer_tolerance_px: 2.0,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Node {
    lo: DVec3,
    hi: DVec3,
    /// Leaf: first triangle in leaf order; inner: index of the left child.
    first: u32,
    /// Inner: index of the right child.
    right: u32,
    /// Triangles in a leaf, 0 for an inner node.
    count: u32,
}

/// Bounding-volume hierarchy over a mesh's triangles.
#[derive(Clone, Debug, Default)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Triangle vertices in leaf order.
    tris: Vec<[DVec3; 3]>,
    /// Triangle vertex ids in leaf order (for the skip rule).
    ids: Vec<[u32; 3]>,
    /// Original face index in leaf order.
    faces: Vec<u32>,
    /// Recursion reached its depth cap (leaves then hold more triangles).
    pub depth_capped: bool,
}

const LEAF: usize = 4;
const MAX_DEPTH: usize = 64;
/// Subtrees with more triangles than this are built in parallel.
const PAR_BUILD: usize = 32 * 1024;

/// A triangle's box, centroid and index, moved around during the build (partitioning the
/// items themselves keeps every pass sequential in memory, unlike gathering through indices).
#[derive(Clone, Copy, Debug)]
struct Item {
    lo: DVec3,
    hi: DVec3,
    c: DVec3,
    id: u32,
}

/// Build the subtree of `items` (which start at `base` in leaf order): nodes with the root
/// first, child links local to the returned vector. Split decisions depend only on the data,
/// so the tree is the same with any thread count.
fn build(items: &mut [Item], base: usize, depth: usize) -> (Vec<Node>, bool) {
    let mut lo = DVec3::splat(f64::INFINITY);
    let mut hi = DVec3::splat(f64::NEG_INFINITY);
    let mut clo = lo;
    let mut chi = hi;
    for it in items.iter() {
        lo = lo.min(it.lo);
        hi = hi.max(it.hi);
        clo = clo.min(it.c);
        chi = chi.max(it.c);
    }
    let n = items.len();
    if n <= LEAF || depth >= MAX_DEPTH {
        let capped = n > LEAF;
        return (vec![Node { lo, hi, first: base as u32, right: 0, count: n as u32 }], capped);
    }
    let ext = chi - clo;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = 0.5 * (clo[axis] + chi[axis]);
    let mut m = partition(items, |it| it.c[axis] < mid);
    if m == 0 || m == n {
        // All centroids on one side: split at the median instead.
        m = n / 2;
        items.select_nth_unstable_by(m, |a, b| a.c[axis].total_cmp(&b.c[axis]).then(a.id.cmp(&b.id)));
    }
    let (lo_part, hi_part) = items.split_at_mut(m);
    let ((mut left, c1), (mut right, c2)) = if n > PAR_BUILD {
        rayon::join(|| build(lo_part, base, depth + 1), || build(hi_part, base + m, depth + 1))
    } else {
        (build(lo_part, base, depth + 1), build(hi_part, base + m, depth + 1))
    };
    let mut nodes = Vec::with_capacity(1 + left.len() + right.len());
    let (lofs, rofs) = (1u32, 1 + left.len() as u32);
    nodes.push(Node { lo, hi, first: lofs, right: rofs, count: 0 });
    let shift = |v: &mut Vec<Node>, k: u32| {
        for nd in v.iter_mut().filter(|nd| nd.count == 0) {
            nd.first += k;
            nd.right += k;
        }
    };
    shift(&mut left, lofs);
    nodes.append(&mut left);
    shift(&mut right, rofs);
    nodes.append(&mut right);
    (nodes, c1 || c2)
}

impl Bvh {
    /// Build the BVH of a mesh.
    pub fn new(mesh: &Mesh) -> Bvh {
        let nt = mesh.triangles.len();
        let tri = |f: usize| mesh.triangles[f].map(|i| mesh.positions[i as usize]);
        let mut items: Vec<Item> = (0..nt)
            .into_par_iter()
            .with_min_len(8192)
            .map(|f| {
                let [a, b, c] = tri(f);
                Item { lo: a.min(b).min(c), hi: a.max(b).max(c), c: (a + b + c) / 3.0, id: f as u32 }
            })
            .collect();
        let (nodes, capped) = if nt == 0 { (vec![], false) } else { build(&mut items, 0, 0) };
        let order: Vec<u32> = items.iter().map(|it| it.id).collect();
        let tris = order.par_iter().with_min_len(8192).map(|&f| tri(f as usize)).collect();
        let ids = order.iter().map(|&f| mesh.triangles[f as usize]).collect();
        Bvh { nodes, tris, ids, faces: order, depth_capped: capped }
    }

    /// Is any triangle hit by the ray `o + t d`, `t ∈ (t_min, t_max)`, other than triangles
    /// touching a vertex in `skip`?
    pub fn occluded(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64, skip: &[u32]) -> bool {
        if self.nodes.is_empty() || self.tris.is_empty() {
            return false;
        }
        let inv = DVec3::ONE / d;
        let mut stack = [0u32; 2 * MAX_DEPTH + 8];
        let mut sp = 1;
        stack[0] = 0;
        while sp > 0 {
            sp -= 1;
            let n = self.nodes[stack[sp] as usize];
            // Slab test.
            let t0 = (n.lo - o) * inv;
            let t1 = (n.hi - o) * inv;
            let tn = t0.min(t1).max_element().max(t_min);
            let tf = t0.max(t1).min_element().min(t_max);
            if !(tn <= tf) {
                continue;
            }
            if n.count > 0 {
                for k in n.first as usize..(n.first + n.count) as usize {
                    if skips(&self.ids[k], skip) {
                        continue;
                    }
                    if let Some(t) = intersect(o, d, &self.tris[k]) {
                        if t > t_min && t < t_max {
                            return true;
                        }
                    }
                }
            } else if sp + 2 <= stack.len() {
                stack[sp] = n.right;
                stack[sp + 1] = n.first;
                sp += 2;
            }
        }
        false
    }
}

/// Whether the depth-offset rule exempts triangle `t` for a point on a stroke whose own mesh
/// vertices are `skip`:
/// - two vertices (a stroke along a mesh edge: silhouette, boundary or crease edge): only the
///   triangles containing both, i.e. the faces the edge borders. Skipping the whole stars of
///   the two end points instead let coarse meshes draw silhouette edges through the faces
///   around their end points that really hide them (2.7 % hidden ink on the low-res bunny).
///   An exact silhouette edge is not hidden by the faces beyond these, so nothing visible is
///   lost; hits of faces very near the point are what the `t_min` offset is for.
/// - one vertex (a mark at a vertex) or four (an interpolated contour segment, given by the
///   two edges it joins): the stars of all of them. An interpolated contour is a curve of
///   the smooth surface the vertex normals describe; it lies on faces that may face away,
///   just behind their front-facing neighbours, which must not hide it.
fn skips(t: &[u32; 3], skip: &[u32]) -> bool {
    match skip.len() {
        2 => skip.iter().all(|v| t.contains(v)),
        _ => t.iter().any(|v| skip.contains(v)),
    }
}

impl Bvh {
    /// The nearest triangle hit by the ray `o + t d`, `t ∈ (t_min, t_max)`: `(t, face)`.
    pub fn first_hit(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<(f64, u32)> {
        if self.nodes.is_empty() || self.tris.is_empty() {
            return None;
        }
        let inv = DVec3::ONE / d;
        let mut best: Option<(f64, u32)> = None;
        let mut t_far = t_max;
        let mut stack = [0u32; 2 * MAX_DEPTH + 8];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let n = self.nodes[stack[sp] as usize];
            let t0 = (n.lo - o) * inv;
            let t1 = (n.hi - o) * inv;
            let tn = t0.min(t1).max_element().max(t_min);
            let tf = t0.max(t1).min_element().min(t_far);
            if !(tn <= tf) {
                continue;
            }
            if n.count > 0 {
                for k in n.first as usize..(n.first + n.count) as usize {
                    if let Some(t) = intersect(o, d, &self.tris[k]) {
                        // Ties (a ray through a shared edge) go to the lower face index.
                        let better = best.is_none_or(|(bt, bf)| t < bt || (t == bt && self.faces[k] < bf));
                        if t > t_min && t < t_far + 1e-300 && better {
                            best = Some((t, self.faces[k]));
                            t_far = t;
                        }
                    }
                }
            } else if sp + 2 <= stack.len() {
                stack[sp] = n.right;
                stack[sp + 1] = n.first;
                sp += 2;
            }
        }
        best
    }
}

/// In-place partition: elements satisfying `pred` first; returns their count.
fn partition<T>(v: &mut [T], pred: impl Fn(&T) -> bool) -> usize {
    let mut i = 0;
    for j in 0..v.len() {
        if pred(&v[j]) {
            v.swap(i, j);
            i += 1;
        }
    }
    i
}

/// Möller–Trumbore ray/triangle intersection: the ray parameter of the hit.
#[inline]
fn intersect(o: DVec3, d: DVec3, t: &[DVec3; 3]) -> Option<f64> {
    let e1 = t[1] - t[0];
    let e2 = t[2] - t[0];
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-300 {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - t[0];
    let u = s.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    Some(e2.dot(q) * inv)
}

/// A depth image of the mesh at the camera's resolution.
#[derive(Clone, Debug, Default)]
pub struct ZBuffer {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Depth along the forward axis per pixel (infinity where empty), row-major.
    pub depth: Vec<f32>,
}

impl ZBuffer {
    /// Rasterise all triangles (pixel centres, depth interpolated linearly in screen space —
    /// exact for orthographic cameras, a fraction of a pixel's depth off for perspective).
    pub fn new(mesh: &Mesh, cam: &Camera) -> ZBuffer {
        let (w, h) = (cam.width as usize, cam.height as usize);
        let pr = Projector::new(cam);
        let proj: Vec<(f64, f64, f64)> = mesh.positions.par_iter().with_min_len(8192).map(|&p| pr.project(p)).collect();
        // One buffer per thread's share of the triangles, merged by `min`: exact and
        // order-independent, so the result does not depend on the thread count.
        // Small meshes get one buffer: a second full-size buffer costs more than it saves.
        let share = mesh.triangles.len().div_ceil(rayon::current_num_threads().max(1)).max(64 * 1024);
        let depth = mesh
            .triangles
            .par_chunks(share)
            .map(|chunk| {
                let mut buf = vec![f32::INFINITY; w * h];
                for t in chunk {
                    raster(&mut buf, w, h, t.map(|i| proj[i as usize]));
                }
                buf
            })
            .reduce_with(|mut a, b| {
                a.par_chunks_mut(1 << 16).zip(b.par_chunks(1 << 16)).for_each(|(x, y)| {
                    x.iter_mut().zip(y).for_each(|(p, q)| *p = p.min(*q));
                });
                a
            })
            .unwrap_or_else(|| vec![f32::INFINITY; w * h]);
        ZBuffer { width: w, height: h, depth }
    }

    /// The largest depth in the 3×3 neighbourhood of the pixel holding image point `(x, y)`
    /// (infinity outside the image).
    pub fn neighbourhood_max(&self, x: f64, y: f64) -> f64 {
        let (i, j) = (x.floor() as i64, y.floor() as i64);
        let mut m = 0.0f64;
        for dj in -1..=1 {
            for di in -1..=1 {
                let (a, b) = (i + di, j + dj);
                if a < 0 || b < 0 || a >= self.width as i64 || b >= self.height as i64 {
                    return f64::INFINITY;
                }
                m = m.max(self.depth[b as usize * self.width + a as usize] as f64);
            }
        }
        m
    }
}

/// `Camera::project` with the camera basis computed once (the same formulas).
#[derive(Clone, Copy, Debug)]
pub struct Projector {
    eye: DVec3,
    f: DVec3,
    r: DVec3,
    u: DVec3,
    s: f64,
    persp: bool,
    cx: f64,
    cy: f64,
}

impl Projector {
    /// A projector for a camera.
    pub fn new(cam: &Camera) -> Projector {
        let (f, r, u) = cam.basis();
        let s = match cam.projection {
            nib_render::Projection::Perspective { fov_y_deg } => {
                2.0 * (0.5 * fov_y_deg.to_radians()).tan() / cam.height as f64
            }
            nib_render::Projection::Orthographic { height } => height / cam.height as f64,
        };
        Projector {
            eye: cam.eye,
            f,
            r,
            u,
            s,
            persp: cam.is_perspective(),
            cx: 0.5 * cam.width as f64,
            cy: 0.5 * cam.height as f64,
        }
    }

    /// Image x, y (pixels) and depth along the forward axis.
    #[inline]
    pub fn project(&self, x: DVec3) -> (f64, f64, f64) {
        let d = x - self.eye;
        let depth = d.dot(self.f);
        let k = if self.persp { 1.0 / (depth.max(1e-12) * self.s) } else { 1.0 / self.s };
        (self.cx + d.dot(self.r) * k, self.cy - d.dot(self.u) * k, depth)
    }
}

fn raster(buf: &mut [f32], w: usize, h: usize, v: [(f64, f64, f64); 3]) {
    if v.iter().any(|p| !(p.2 > 0.0) || !p.0.is_finite() || !p.1.is_finite()) {
        return;
    }
    let (x0, x1) =
        (v.iter().map(|p| p.0).fold(f64::INFINITY, f64::min), v.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max));
    let (y0, y1) =
        (v.iter().map(|p| p.1).fold(f64::INFINITY, f64::min), v.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max));
    let i0 = (x0 - 0.5).ceil().max(0.0) as usize;
    let i1 = ((x1 - 0.5).floor().min(w as f64 - 1.0)).max(-1.0);
    let j0 = (y0 - 0.5).ceil().max(0.0) as usize;
    let j1 = ((y1 - 0.5).floor().min(h as f64 - 1.0)).max(-1.0);
    if i1 < 0.0 || j1 < 0.0 {
        return;
    }
    let (i1, j1) = (i1 as usize, j1 as usize);
    let area = (v[1].0 - v[0].0) * (v[2].1 - v[0].1) - (v[2].0 - v[0].0) * (v[1].1 - v[0].1);
    if area.abs() < 1e-12 {
        return;
    }
    let inv = 1.0 / area;
    for j in j0..=j1 {
        let py = j as f64 + 0.5;
        for i in i0..=i1 {
            let px = i as f64 + 0.5;
            let w0 = ((v[1].0 - px) * (v[2].1 - py) - (v[2].0 - px) * (v[1].1 - py)) * inv;
            let w1 = ((v[2].0 - px) * (v[0].1 - py) - (v[0].0 - px) * (v[2].1 - py)) * inv;
            let w2 = 1.0 - w0 - w1;
            if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                continue;
            }
            let z = (w0 * v[0].2 + w1 * v[1].2 + w2 * v[2].2) as f32;
            let o = &mut buf[j * w + i];
            if z < *o {
                *o = z;
            }
        }
    }
}

/// Everything a visibility query needs for one view.
pub struct VisibilityOracle<'a> {
    /// Camera.
    pub cam: &'a Camera,
    /// BVH (ray casting).
    pub bvh: &'a Bvh,
    /// Depth image (z-buffer method).
    pub zbuf: Option<&'a ZBuffer>,
    /// Settings.
    pub cfg: &'a VisibilityConfig,
    /// Ray offset in world units.
    pub offset: f64,
}

impl VisibilityOracle<'_> {
    /// Is world point `x` visible, skipping triangles touching the vertices in `skip`?
    pub fn visible(&self, x: DVec3, skip: &[u32]) -> bool {
        match self.cfg.method {
            VisibilityMethod::Off => true,
            VisibilityMethod::Raycast => {
                let (d, dist) = self.cam.towards_eye(x);
                !self.bvh.occluded(x, d, self.offset, dist, skip)
            }
            VisibilityMethod::ZBuffer => {
                let Some(z) = self.zbuf else { return true };
                let p = self.cam.project(x);
                let tol = self.cfg.zbuffer_tolerance_px * self.cam.world_per_px(x);
                p.depth <= z.neighbourhood_max(p.px.x, p.px.y) + tol
            }
        }
    }
}

/// Visibility along a chain as a function of its arc-length parameter `s` (pixels).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VisRuns {
    /// Visibility at `s = 0`.
    pub start_visible: bool,
    /// Parameters where visibility flips, increasing.
    pub toggles: Vec<f64>,
    /// Loop length for closed chains (`s` is taken modulo it), infinity for open ones.
    pub period: f64,
}

impl VisRuns {
    /// Visibility at parameter `s`.
    pub fn at(&self, s: f64) -> bool {
        let s = if self.period.is_finite() && self.period > 0.0 { s.rem_euclid(self.period) } else { s };
        let k = self.toggles.partition_point(|&t| t <= s);
        self.start_visible ^ (k % 2 == 1)
    }

    /// Fraction of the parameter range `[0, len]` that is visible.
    pub fn visible_fraction(&self, len: f64) -> f64 {
        if len <= 0.0 {
            return if self.start_visible { 1.0 } else { 0.0 };
        }
        let mut vis = self.start_visible;
        let mut last = 0.0;
        let mut acc = 0.0;
        for &t in &self.toggles {
            if vis {
                acc += t.min(len) - last;
            }
            last = t.min(len);
            vis = !vis;
        }
        if vis {
            acc += len - last;
        }
        acc / len
    }
}

/// Sample a raw chain (`pts` with `s` = image arc length, `skip(i)` the vertex ids whose
/// triangles may not hide segment `i`) every `sample_px`, and bisect every change.
/// Returns the runs and the number of visibility queries made.
pub fn chain_visibility(
    pts: &[crate::filter::Sample],
    closed: bool,
    skip: &dyn Fn(usize) -> [u32; 4],
    vis: &VisibilityOracle,
) -> (VisRuns, usize) {
    let n = pts.len();
    let mut queries = 0;
    let period = if closed { crate::filter::loop_length(pts) } else { f64::INFINITY };
    if n == 0 || vis.cfg.method == VisibilityMethod::Off {
        return (VisRuns { start_visible: true, toggles: vec![], period }, 0);
    }
    let segs = if closed { n } else { n - 1 };
    let end = |i: usize| if i + 1 < n { pts[i + 1] } else { crate::filter::Sample { s: pts[0].s + period, ..pts[0] } };
    // The point at arc length `s` and the segment it lies on.
    let at = |s: f64| -> (DVec3, usize) {
        if segs == 0 {
            return (pts[0].p3, 0);
        }
        let seg = pts[..segs].partition_point(|p| p.s <= s).saturating_sub(1).min(segs - 1);
        let (a, b) = (pts[seg], end(seg));
        let l = b.s - a.s;
        let u = if l > 0.0 { ((s - a.s) / l).clamp(0.0, 1.0) } else { 0.0 };
        (a.p3.lerp(b.p3, u), seg)
    };
    let test = |s: f64, q: &mut usize| -> bool {
        *q += 1;
        let (x, seg) = at(s);
        let sk = skip(seg);
        let k = sk.iter().position(|&v| v == u32::MAX).unwrap_or(4);
        vis.visible(x, &sk[..k])
    };
    // Samples every `sample_px` of image arc length (not at every mesh vertex: dense meshes
    // have many vertices per pixel), then bisection at each change.
    let s0 = pts[0].s;
    let total = if segs == 0 { 0.0 } else { end(segs - 1).s - s0 };
    let step = vis.cfg.sample_px.max(0.1);
    let m = ((total / step).ceil() as usize).max(1);
    let first = test(s0, &mut queries);
    let mut toggles = vec![];
    let mut state = first;
    let mut prev = s0;
    for j in 1..=m {
        if total <= 0.0 {
            break;
        }
        let sj = s0 + total * j as f64 / m as f64;
        let v = test(sj, &mut queries);
        if v != state {
            // Bisect in (prev, sj]; capped by the iteration count.
            let (mut lo, mut hi) = (prev, sj);
            for _ in 0..40 {
                if hi - lo <= vis.cfg.refine_px {
                    break;
                }
                let mid = 0.5 * (lo + hi);
                if test(mid, &mut queries) == state {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            toggles.push(0.5 * (lo + hi) - s0);
            state = v;
        }
        prev = sj;
    }
    (VisRuns { start_visible: first, toggles, period }, queries)
}
