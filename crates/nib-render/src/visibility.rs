//! Hidden-line removal by ray casting ([F05] §9.2).
//!
//! Every `every`-th point of a chain (and its last point) casts a ray towards the eye; the ray
//! stops at the first sample inside the solid (no exact hit is needed). Between two tested
//! points that disagree every point is tested, and each remaining change of visibility is
//! bisected along the chain to its exact place, where a visible and a hidden copy of the
//! crossing point are inserted so both runs end exactly there. Visibility is per vertex, so a
//! chain can be partly visible.
//!
//! A ray starting on the surface must not hit its own neighbourhood: it starts a tiny distance
//! out along the outward normal and skips a short stretch. At a silhouette the view ray is
//! tangent to the surface; it then stays outside exactly when the radial curvature is positive
//! — the classical condition for a visible contour — so no larger skip is needed.

use crate::camera::Camera;
use crate::raycast::{blocked, MarchConfig};
use glam::DVec3;
use nib_field::Surface;
use rayon::prelude::*;

/// Visibility settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VisibilityConfig {
    /// Test one chain point in this many ([F05]: every 4th).
    pub every: usize,
    /// Start offset along the outward normal, as a fraction of the model diagonal.
    pub normal_offset: f64,
    /// Length of ray skipped at the start, as a fraction of the model diagonal.
    pub skip: f64,
    /// Most bisection steps for a visibility change. Each costs a projection and a ray; 24
    /// cost the seashell a third of its visibility time for no visible difference.
    pub refine_iters: u32,
    /// Bisection stops once the bracket spans less than this many pixels in the image; the
    /// change goes at its midpoint, within half of this of the exact place. At 1/4 px (the
    /// mesh path's figure) a change on a 2 px chain step takes 3 steps: at 1/32 px it took 6,
    /// and those rays were 60 % of the train's visibility rays, for a change placed within
    /// 1/64 instead of 1/8 px — under the width of the stroke that hides the line there.
    pub refine_px: f64,
}

impl Default for VisibilityConfig {
    fn default() -> Self {
        VisibilityConfig { every: 4, normal_offset: 1e-6, skip: 2e-4, refine_iters: 12, refine_px: 0.25 }
    }
}

/// Ray-cast visibility of one surface point.
pub fn point_visible(s: &Surface, cam: &Camera, march: &MarchConfig, cfg: &VisibilityConfig, x: DVec3) -> bool {
    visible_along(s, cam, march, cfg, x, s.normal(x))
}

/// [`point_visible`] given the outward unit normal `n` at `x` (`None` where it has none).
fn visible_along(
    s: &Surface,
    cam: &Camera,
    march: &MarchConfig,
    cfg: &VisibilityConfig,
    x: DVec3,
    n: Option<DVec3>,
) -> bool {
    let diag = s.bounds().diagonal();
    let n = n.unwrap_or(DVec3::ZERO);
    let start = x + n * (cfg.normal_offset * diag);
    let (d, dist) = cam.towards_eye(start);
    !blocked(s, march, start, d, cfg.skip * diag, dist)
}

/// [`point_visible`] with the normal at `x` taken from `normals` where it holds one.
pub fn point_visible_known(
    s: &Surface,
    cam: &Camera,
    march: &MarchConfig,
    cfg: &VisibilityConfig,
    x: DVec3,
    normals: &KnownNormals,
) -> bool {
    visible_along(s, cam, march, cfg, x, normals.normal(s, x))
}

/// Outward unit normals at traced contour points, by the point's bits, from the jets the
/// tracer's corrector computed there: at its last iterate, within
/// [`crate::silhouette::NEWTON_ACCEPT`] of a step, so off by at most that distance times the
/// curvature (millionths of a radian on a torus 70 px thick). The rays' start offsets (a
/// millionth of the model's size) and the thin-part search's lines (a few pixels) do not see
/// the difference.
///
/// Why: the stages after the tracing asked the field for the normal at the same points again —
/// the visibility rays' start offset, the thin-part search's line, the scan's coverage rays,
/// the surfels' contour ribbons, the tracer's own facing tests — a gradient each, some 11,000
/// a frame on the train.
#[derive(Clone, Debug, Default)]
pub struct KnownNormals {
    map: crate::particles::CellMap<(u64, u64, u64), DVec3>,
}

impl KnownNormals {
    /// Record the normal `n` at `x` (the first recorded for a point is kept).
    pub fn insert(&mut self, x: DVec3, n: DVec3) {
        self.map.entry(bits(x)).or_insert(n);
    }

    /// The normal recorded for exactly `x`, if any.
    pub fn get(&self, x: DVec3) -> Option<DVec3> {
        self.map.get(&bits(x)).copied()
    }

    /// The normal at `x`: the one recorded, else the surface's.
    pub fn normal(&self, s: &Surface, x: DVec3) -> Option<DVec3> {
        self.get(x).or_else(|| s.normal(x))
    }

    /// Number of normals kept.
    pub fn len(&self) -> usize {
        self.map.len()
    }

    /// Whether none are kept.
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
}

/// Answers of [`point_visible`] already found this frame, by the point's bits (the fallback
/// scan's coverage test casts rays from every other chain point near the transitions it
/// tests; see [`chain_visibility_known`]), and the normals of traced points its rays and the
/// rest start from ([`KnownNormals`]).
#[derive(Clone, Debug, Default)]
pub struct KnownVisibility {
    map: crate::particles::CellMap<(u64, u64, u64), bool>,
    /// The normals the answers' rays started from, and the rays still to cast will.
    pub normals: KnownNormals,
}

/// A point's bits as a key: a tuple, so the hasher takes three words (an array is hashed as
/// its 24 bytes, one at a time by [`crate::particles::CellHasher`]).
fn bits(x: DVec3) -> (u64, u64, u64) {
    (x.x.to_bits(), x.y.to_bits(), x.z.to_bits())
}

impl KnownVisibility {
    /// Record the answer for `x`.
    pub fn insert(&mut self, x: DVec3, visible: bool) {
        self.map.insert(bits(x), visible);
    }

    /// The answer recorded for exactly `x`, if any.
    pub fn get(&self, x: DVec3) -> Option<bool> {
        self.map.get(&bits(x)).copied()
    }

    /// Take over every answer of `other` (and its normals, where this has none).
    pub fn merge(&mut self, other: KnownVisibility) {
        self.map.extend(other.map);
        for (k, n) in other.normals.map {
            self.normals.map.entry(k).or_insert(n);
        }
    }

    /// Number of answers kept.
    pub fn len(&self) -> usize {
        self.map.len()
    }

    /// Whether none are kept.
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
}

/// Visibility of a chain's points. Returns the chain with crossing points inserted and the
/// per-vertex flags.
pub fn chain_visibility(
    s: &Surface,
    cam: &Camera,
    march: &MarchConfig,
    cfg: &VisibilityConfig,
    pts: &[DVec3],
    closed: bool,
) -> (Vec<DVec3>, Vec<bool>) {
    chain_visibility_known(s, cam, march, cfg, pts, closed, &KnownVisibility::default())
}

/// [`chain_visibility`] that takes the answer for a point from `known` where it holds one
/// instead of casting its ray, and the normal its ray starts from from `known.normals`: the
/// same function of the same point (`known` must come from [`point_visible_known`] with the
/// same settings, same camera, march step and normals), so the result is the same bits.
pub fn chain_visibility_known(
    s: &Surface,
    cam: &Camera,
    march: &MarchConfig,
    cfg: &VisibilityConfig,
    pts: &[DVec3],
    closed: bool,
    known: &KnownVisibility,
) -> (Vec<DVec3>, Vec<bool>) {
    let n = pts.len();
    if n == 0 {
        return (vec![], vec![]);
    }
    let every = cfg.every.max(1);
    let vis_at =
        |i: usize| known.get(pts[i]).unwrap_or_else(|| point_visible_known(s, cam, march, cfg, pts[i], &known.normals));
    let mut tested: Vec<usize> = (0..n).step_by(every).collect();
    if *tested.last().unwrap() != n - 1 {
        tested.push(n - 1);
    }
    let tv: Vec<bool> = tested.par_iter().map(|&i| vis_at(i)).collect();
    let mut vis: Vec<Option<bool>> = vec![None; n];
    for (&i, &v) in tested.iter().zip(&tv) {
        vis[i] = Some(v);
    }
    // Where two tested points disagree, test everything between them; where they agree, the
    // points between take their answer.
    let mut to_test = vec![];
    for w in 0..tested.len() - 1 {
        let (a, b) = (tested[w], tested[w + 1]);
        if tv[w] != tv[w + 1] {
            to_test.extend(a + 1..b);
        } else {
            for v in vis.iter_mut().take(b).skip(a + 1) {
                *v = Some(tv[w]);
            }
        }
    }
    let extra: Vec<bool> = to_test.par_iter().map(|&i| vis_at(i)).collect();
    for (&i, v) in to_test.iter().zip(extra) {
        vis[i] = Some(v);
    }
    let vis: Vec<bool> = vis.into_iter().map(|v| v.unwrap_or(true)).collect();
    // Bisect each change to its exact place.
    let segs = if closed { n } else { n - 1 };
    let changes: Vec<usize> = (0..segs).filter(|&i| vis[i] != vis[(i + 1) % n]).collect();
    let crossings: Vec<DVec3> = changes
        .par_iter()
        .map(|&i| {
            let (mut a, mut b) = (pts[i], pts[(i + 1) % n]);
            let va = vis[i];
            for _ in 0..cfg.refine_iters {
                if !(cam.project(a).px.distance(cam.project(b).px) >= cfg.refine_px) {
                    break;
                }
                // The normal for the ray's start from the projection's last gradient, taken a
                // step under 1e-12 of the model's size away (one gradient a bisection step less:
                // these projections were a third of the train's visibility instructions).
                let (m, _, last) = s.newton_last(0.5 * (a + b), 1e-12 * s.bounds().diagonal(), 8, (b - a).length());
                let n = last.and_then(|(_, g)| nib_field::unit_normal(g));
                if visible_along(s, cam, march, cfg, m, n) == va {
                    a = m;
                } else {
                    b = m;
                }
            }
            0.5 * (a + b)
        })
        .collect();
    let mut out_p = Vec::with_capacity(n + 2 * changes.len());
    let mut out_v = Vec::with_capacity(n + 2 * changes.len());
    let mut ci = 0;
    for i in 0..n {
        out_p.push(pts[i]);
        out_v.push(vis[i]);
        if ci < changes.len() && changes[ci] == i {
            out_p.push(crossings[ci]);
            out_v.push(vis[i]);
            out_p.push(crossings[ci]);
            out_v.push(!vis[i]);
            ci += 1;
        }
    }
    (out_p, out_v)
}

/// Visibility of particles by one test ray per grid cell with the 3×3×3 consensus of [F05]
/// §9.2: a cell whose neighbourhood's test rays all agree takes their answer; otherwise each of
/// its particles casts its own ray. Particles with `wanted[i] == false` are not tested (false).
/// Returns the flags and the number of rays cast.
pub fn particle_visibility(
    s: &Surface,
    cam: &Camera,
    march: &MarchConfig,
    cfg: &VisibilityConfig,
    particles: &[DVec3],
    wanted: &[bool],
    cell: f64,
) -> (Vec<bool>, usize) {
    use std::collections::HashMap;
    let key = |p: DVec3| crate::cells::key3(p, cell);
    // Cells in order of their first wanted particle (deterministic), with that test particle.
    let mut cells: HashMap<(i64, i64, i64), usize> = HashMap::new();
    let mut order = vec![];
    for (i, &p) in particles.iter().enumerate() {
        if wanted[i] {
            let k = key(p);
            if let std::collections::hash_map::Entry::Vacant(e) = cells.entry(k) {
                e.insert(order.len());
                order.push((k, i));
            }
        }
    }
    let test: Vec<bool> = order.par_iter().map(|&(_, i)| point_visible(s, cam, march, cfg, particles[i])).collect();
    let mut rays = order.len();
    let consensus: Vec<Option<bool>> = order
        .iter()
        .map(|&((x, y, z), _)| {
            let mut seen: Option<bool> = None;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(&c) = cells.get(&(x + dx, y + dy, z + dz)) {
                            match seen {
                                None => seen = Some(test[c]),
                                Some(v) if v != test[c] => return None,
                                _ => {}
                            }
                        }
                    }
                }
            }
            seen
        })
        .collect();
    let out: Vec<Option<bool>> = (0..particles.len())
        .into_par_iter()
        .map(|i| {
            if !wanted[i] {
                return Some(false);
            }
            let c = cells[&key(particles[i])];
            match consensus[c] {
                Some(v) => Some(v),
                None if order[c].1 == i => Some(test[c]),
                None => None,
            }
        })
        .collect();
    let todo: Vec<usize> = (0..particles.len()).filter(|&i| out[i].is_none()).collect();
    let extra: Vec<bool> = todo.par_iter().map(|&i| point_visible(s, cam, march, cfg, particles[i])).collect();
    rays += todo.len();
    let mut flags: Vec<bool> = out.into_iter().map(|v| v.unwrap_or(false)).collect();
    for (&i, v) in todo.iter().zip(extra) {
        flags[i] = v;
    }
    (flags, rays)
}
