//! Overdrawn ink removal: a visible stretch of outline that runs on top of ink already drawn is
//! cut out, so no line is drawn twice. Not from the papers; nib's addition for pen plotters
//! (where a line drawn twice is two pen passes) and for clean SVG.
//!
//! Why lines get drawn twice: the two contours of a part thinner than a pixel (a shell's lip seen
//! edge-on, a distant axle) are both real contours and both traced, but in the image they are
//! one line; a silhouette of one CSG piece can run along a crease that is also drawn as a
//! feature line. `nib eval` measures what is left ([`crate::reference::overdraw`]).
//!
//! What it guarantees: a segment is cut only where points along it no more than `within_px`
//! apart all lie within `within_px` of ink that is kept, so every removed point is within 1.5 ×
//! `within_px` of kept ink and the drawing covers the same image to that distance; only runs of at least `min_run_px` are cut,
//! so strokes that merely cross or meet (at a junction, a T) stay whole. Strokes are kept in a
//! fixed order — feature lines first (exact creases), then silhouettes, longer strokes before
//! shorter, ties by drawing order — so the result is deterministic. Hidden stretches are not
//! touched.

use crate::drawing::{clip_segment, Stroke, StrokeClass};
use glam::DVec2;
use rayon::prelude::*;

/// Overdraw removal settings.
#[derive(Clone, Copy, Debug)]
pub struct OverdrawConfig {
    /// Visible ink within this many pixels of kept ink is drawn twice (0 turns removal off).
    pub within_px: f64,
    /// Shortest run of such ink (in pixels along its stroke) that is cut out.
    pub min_run_px: f64,
}

impl Default for OverdrawConfig {
    fn default() -> Self {
        OverdrawConfig { within_px: 0.75, min_run_px: 3.0 }
    }
}

/// A visible segment of an outline stroke, as ink: its ends, the rank of its stroke in the
/// keeping order, its stroke, its index along that stroke and the arc length of its start.
#[derive(Clone, Copy, Debug)]
struct InkSeg {
    a: DVec2,
    b: DVec2,
    rank: u32,
    stroke: usize,
    k: usize,
    arc: f64,
}

/// All the ink, in a uniform grid over its bounds inside the window (the image with a margin):
/// each cell lists the segments passing through it, in keeping order.
///
/// Why all of it at once: which ink a part is judged against depends only on the keeping order
/// (strokes ranked before its own, and its own segments before its own), never on what was cut
/// (cut ink still counts, as it did when strokes were judged one after another). So the grid is
/// filled once and every part is judged against the segments ranked before it, the strokes in
/// parallel: the same answers as the sequential pass, which was one core's work after the
/// frame's parallel stages. A dense grid filled by counting replaces the hash map of growing
/// lists: a train frame's removal took 17 M instructions on one core, now 5.5 M over both
/// (callgrind, 8-frame orbit); the goblet's 2.9 M, now 2.8 M.
struct Ink {
    cell: f64,
    lo: DVec2,
    hi: DVec2,
    /// The grid's corner and size in cells.
    origin: DVec2,
    nx: usize,
    ny: usize,
    segs: Vec<InkSeg>,
    /// Segment indices by cell: cell `c`'s are `listed[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    listed: Vec<u32>,
}

/// Most cells along a side of [`Ink`]'s grid: a larger drawing gets larger cells (the answers
/// do not depend on the cell size, only the work of finding them).
const MAX_CELLS: f64 = 1024.0;

impl Ink {
    /// The grid of `segs` (in keeping order) over the window `[lo, hi]`, with cells at least
    /// `cell` pixels wide.
    fn new(cell: f64, lo: DVec2, hi: DVec2, segs: Vec<InkSeg>) -> Ink {
        // The ink's part inside the window lies in the box of its ends, clipped to it.
        let (mut blo, mut bhi) = (hi, lo);
        for g in &segs {
            blo = blo.min(g.a.min(g.b));
            bhi = bhi.max(g.a.max(g.b));
        }
        let (blo, bhi) = (blo.max(lo), bhi.min(hi));
        let ext = (bhi - blo).max(DVec2::ZERO);
        let ext = if ext.is_finite() { ext } else { DVec2::ZERO };
        let cell = cell.max(ext.max_element() / MAX_CELLS);
        let (nx, ny) = ((ext.x / cell) as usize + 1, (ext.y / cell) as usize + 1);
        let mut ink = Ink { cell, lo, hi, origin: blo, nx, ny, segs: vec![], start: vec![], listed: vec![] };
        // Counting sort of the (cell, segment) pairs, in segment order.
        let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(2 * segs.len());
        for (i, g) in segs.iter().enumerate() {
            ink.cells_of(g.a, g.b, |c| pairs.push((c as u32, i as u32)));
        }
        let mut start = vec![0u32; nx * ny + 1];
        for &(c, _) in &pairs {
            start[c as usize + 1] += 1;
        }
        for c in 0..nx * ny {
            start[c + 1] += start[c];
        }
        let mut next = start.clone();
        let mut listed = vec![0u32; pairs.len()];
        for &(c, i) in &pairs {
            listed[next[c as usize] as usize] = i;
            next[c as usize] += 1;
        }
        (ink.start, ink.listed, ink.segs) = (start, listed, segs);
        ink
    }

    /// The grid column and row of `p`, clamped to the grid.
    fn key(&self, p: DVec2) -> (usize, usize) {
        let q = (p - self.origin) / self.cell;
        // Truncation is the floor of a non-negative value (NaN goes to 0, past the end to the end).
        let clamp = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 1);
        (clamp(q.x, self.nx), clamp(q.y, self.ny))
    }

    fn inside(&self, p: DVec2) -> bool {
        p.cmpge(self.lo).all() && p.cmple(self.hi).all()
    }

    /// The cells segment `a → b` (its part inside the window) passes through, each once: the
    /// cells under each piece of it at most a cell long, so a long segment costs cells in
    /// proportion to its length, not to its bounding box. A cell shared with the piece before
    /// is skipped (the pieces run one way, so a cell two pieces share is in every piece
    /// between them).
    fn cells_of(&self, a: DVec2, b: DVec2, mut cell: impl FnMut(usize)) {
        let Some((t0, t1)) = clip_segment(a, b, self.lo, self.hi) else { return };
        let l = (b - a).length() * (t1 - t0);
        let k = ((l / self.cell).ceil() as usize).max(1);
        let mut prev: Option<((usize, usize), (usize, usize))> = None;
        for j in 0..k {
            let (p, q) = (
                a.lerp(b, t0 + (t1 - t0) * j as f64 / k as f64),
                a.lerp(b, t0 + (t1 - t0) * (j + 1) as f64 / k as f64),
            );
            let (lo, hi) = (self.key(p.min(q)), self.key(p.max(q)));
            for x in lo.0..=hi.0 {
                for y in lo.1..=hi.1 {
                    let seen = prev.is_some_and(|(l, h)| x >= l.0 && x <= h.0 && y >= l.1 && y <= h.1);
                    if !seen {
                        cell(x + y * self.nx);
                    }
                }
            }
            prev = Some((lo, hi));
        }
    }

    /// Whether ink kept before `p` passes within `r` of it, where `p` lies at arc length `arc`
    /// along segment `k` of stroke `own` (of rank `rank`): the segments of strokes ranked before
    /// it, and its own segments before `k`. Those count only where their nearest point is more
    /// than `gap` along the stroke from `arc` (either way round if it is closed, of length
    /// `len`): the ink just before `p` is not a second pass, a hairpin turning back along
    /// itself is.
    fn near(&self, p: DVec2, r: f64, (rank, own, k): (u32, usize, usize), arc: f64, gap: f64, len: f64) -> bool {
        // Only the cells the square of half-side r around p overlaps (one to four of them).
        let (lo, hi) = (self.key(p - DVec2::splat(r)), self.key(p + DVec2::splat(r)));
        for y in lo.1..=hi.1 {
            for x in lo.0..=hi.0 {
                let c = x + y * self.nx;
                for &i in &self.listed[self.start[c] as usize..self.start[c + 1] as usize] {
                    let g = &self.segs[i as usize];
                    let before = if g.stroke == own { g.k < k } else { g.rank < rank };
                    if !before {
                        continue;
                    }
                    let ab = g.b - g.a;
                    let l2 = ab.length_squared();
                    let t = if l2 > 0.0 { ((p - g.a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
                    if (g.a + ab * t - p).length() > r {
                        continue;
                    }
                    if g.stroke == own {
                        let d = (g.arc + t * l2.sqrt() - arc).abs();
                        if d.min(len - d) <= gap {
                            continue;
                        }
                    }
                    return true;
                }
            }
        }
        false
    }
}

/// Outline points from which the strokes are judged on both cores (a dozen strokes, the
/// goblet's, cost more to hand out than to judge).
const PARALLEL_POINTS: usize = 4096;

/// Whether point `i` of `s` is visible ink (visible and in the image plane).
fn inked(s: &Stroke, i: usize) -> bool {
    s.visible[i] && s.points[i].is_finite()
}

/// Arc length at each point of an image polyline (non-finite steps count 0).
fn arc_lengths(pts: &[DVec2]) -> Vec<f64> {
    let mut arc = vec![0.0; pts.len()];
    for i in 1..pts.len() {
        let l = (pts[i] - pts[i - 1]).length();
        arc[i] = arc[i - 1] + if l.is_finite() { l } else { 0.0 };
    }
    arc
}

/// Remove overdrawn visible ink from the silhouette and feature strokes (other classes pass
/// through unchanged). A stroke with a stretch cut out becomes open pieces, in order.
/// Only ink inside the image of size `frame` (pixels; `None`: within a million pixels of
/// the origin) is judged and cut: strokes may leave the image, and ink off it is not seen.
pub fn remove_overdraw(strokes: Vec<Stroke>, cfg: &OverdrawConfig, frame: Option<(u32, u32)>) -> Vec<Stroke> {
    remove_overdraw_indexed(strokes, cfg, frame).into_iter().map(|(s, _)| s).collect()
}

/// [`remove_overdraw`], each kept stroke or piece paired with the index of the input stroke it
/// came from (in input order), so a caller can carry per-stroke data (a style) across the cut.
pub fn remove_overdraw_indexed(
    strokes: Vec<Stroke>,
    cfg: &OverdrawConfig,
    frame: Option<(u32, u32)>,
) -> Vec<(Stroke, usize)> {
    let r = cfg.within_px;
    if !(r > 0.0) {
        return strokes.into_iter().enumerate().map(|(i, s)| (s, i)).collect();
    }
    let outline = |s: &Stroke| matches!(s.class(), StrokeClass::Silhouette | StrokeClass::Feature);
    let visible_len = |s: &Stroke| {
        let n = s.points.len();
        let segs = if s.closed { n } else { n.saturating_sub(1) };
        (0..segs)
            .filter(|&i| s.visible[i] && s.visible[(i + 1) % n])
            .map(|i| (s.points[(i + 1) % n] - s.points[i]).length())
            .filter(|l| l.is_finite())
            .sum::<f64>()
    };
    let mut order: Vec<usize> = (0..strokes.len()).filter(|&i| outline(&strokes[i])).collect();
    let lens: Vec<f64> = strokes.iter().map(visible_len).collect();
    order.sort_by(|&a, &b| {
        let rank = |i: usize| u8::from(strokes[i].class() != StrokeClass::Feature);
        rank(a).cmp(&rank(b)).then(lens[b].total_cmp(&lens[a])).then(a.cmp(&b))
    });
    // The window: the image and a margin (ink just off it can lie on ink just inside it).
    let cell = 4.0 * r;
    let (lo, hi) = match frame {
        Some((w, h)) if w > 0 && h > 0 => {
            let pad = DVec2::splat(2.0 * r + cell);
            (-pad, DVec2::new(w as f64, h as f64) + pad)
        }
        _ => (DVec2::splat(-1e6), DVec2::splat(1e6)),
    };
    let mut rank = vec![u32::MAX; strokes.len()];
    for (k, &si) in order.iter().enumerate() {
        rank[si] = k as u32;
    }
    let points: usize = order.iter().map(|&si| strokes[si].points.len()).sum();
    let min_len = if points >= PARALLEL_POINTS { 1 } else { usize::MAX };
    let arcs: Vec<Vec<f64>> =
        order.par_iter().with_min_len(min_len).map(|&si| arc_lengths(&strokes[si].points)).collect();
    // Every visible segment of the outline strokes, in keeping order.
    let segs: Vec<InkSeg> = order
        .iter()
        .zip(&arcs)
        .flat_map(|(&si, arc)| {
            let (s, rank) = (&strokes[si], rank[si]);
            let n = s.points.len();
            let segs = if n < 2 {
                0
            } else if s.closed {
                n
            } else {
                n - 1
            };
            (0..segs).filter_map(move |k| {
                let (a, b) = (k, (k + 1) % n);
                (inked(s, a) && inked(s, b)).then(|| InkSeg {
                    a: s.points[a],
                    b: s.points[b],
                    rank,
                    stroke: si,
                    k,
                    arc: arc[a],
                })
            })
        })
        .collect();
    let ink = Ink::new(cell, lo, hi, segs);
    // Per stroke, its segments' parts (see below) and which of them are cut out; in parallel,
    // each against the ink ranked before it.
    let mut plans: Vec<Option<Parts>> = (0..strokes.len()).map(|_| None).collect();
    let judged: Vec<(usize, Option<Parts>)> = order
        .par_iter()
        .with_min_len(min_len)
        .zip(&arcs)
        .map(|(&si, arc)| (si, plan_cuts(&strokes[si], si, rank[si], arc, &ink, cfg)))
        .collect();
    for (si, plan) in judged {
        plans[si] = plan;
    }
    let mut out = Vec::with_capacity(strokes.len());
    for (si, (s, plan)) in strokes.into_iter().zip(plans).enumerate() {
        let Some(plan) = plan else {
            out.push((s, si));
            continue;
        };
        for piece in plan.pieces(&s) {
            out.push((piece, si));
        }
    }
    out
}

/// Which parts of stroke `s` (number `si`, of rank `rank`, with arc lengths `arc`) are cut out
/// as overdrawn, or `None` if none is.
fn plan_cuts(s: &Stroke, si: usize, rank: u32, arc: &[f64], ink: &Ink, cfg: &OverdrawConfig) -> Option<Parts> {
    let r = cfg.within_px;
    let n = s.points.len();
    if n < 2 {
        return None;
    }
    let len = if s.closed { arc[n - 1] + (s.points[0] - s.points[n - 1]).length() } else { f64::INFINITY };
    let gap = cfg.min_run_px.max(2.0 * r);
    let segs = if s.closed { n } else { n - 1 };
    let ok = |i: usize| inked(s, i);
    // Each segment is split into equal parts at most `r` long (one for most traced strokes'
    // segments, many for a long straight mesh edge). A part is on kept ink when its segment is
    // visible and its midpoint is near ink kept before it: other strokes, or this one further
    // back along it.
    let mut plan = Parts { first: Vec::with_capacity(segs + 1), cut: vec![] };
    let mut part_len = vec![];
    for k in 0..segs {
        let (a, b) = (k, (k + 1) % n);
        let (pa, pb) = (s.points[a], s.points[b]);
        let l = (pb - pa).length();
        // Segments leaving the window are not judged (one part, never cut).
        let visible = ok(a) && ok(b) && ink.inside(s.points[a]) && ink.inside(s.points[b]);
        let m = if visible { ((l / r).ceil() as usize).max(1) } else { 1 };
        plan.first.push(plan.cut.len());
        for t in 0..m {
            let f = (t as f64 + 0.5) / m as f64;
            plan.cut.push(visible && ink.near(pa.lerp(pb, f), r, (rank, si, k), arc[a] + f * l, gap, len));
            part_len.push(if visible { l / m as f64 } else { 0.0 });
        }
    }
    plan.first.push(plan.cut.len());
    // Keep only runs of such parts at least `min_run_px` long as cut (a run may wrap round a
    // closed stroke). Each cut run's two ends stay in the pieces beside it: they lie within
    // r / 2 of an on-ink midpoint, so each piece reaches the kept ink.
    let on = std::mem::take(&mut plan.cut);
    let np = on.len();
    plan.cut = vec![false; np];
    let start = if s.closed { on.iter().position(|&o| !o) } else { Some(0) };
    match start {
        None => {
            if part_len.iter().sum::<f64>() >= cfg.min_run_px {
                plan.cut.iter_mut().for_each(|c| *c = true);
            }
        }
        Some(start) => {
            let mut q = 0;
            while q < np {
                let p = (start + q) % np;
                if !on[p] {
                    q += 1;
                    continue;
                }
                let mut e = q;
                let mut run = 0.0;
                while e < np && on[(start + e) % np] {
                    run += part_len[(start + e) % np];
                    e += 1;
                }
                if run >= cfg.min_run_px {
                    (q..e).for_each(|x| plan.cut[(start + x) % np] = true);
                }
                q = e;
            }
        }
    }
    plan.cut.iter().any(|&c| c).then_some(plan)
}

/// A stroke's segments split into parts: segment `k` is parts `first[k]..first[k + 1]`, equal in
/// length; `cut[p]` says part `p` is cut out.
struct Parts {
    first: Vec<usize>,
    cut: Vec<bool>,
}

impl Parts {
    /// The kept pieces of `s`, open, in order along it. A closed stroke is walked from just
    /// after a cut part so that no piece wraps round. Cut boundaries inside a segment become
    /// new vertices, interpolated.
    fn pieces(&self, s: &Stroke) -> Vec<Stroke> {
        let n = s.points.len();
        let np = self.cut.len();
        let seg_of = |p: usize| self.first.partition_point(|&f| f <= p) - 1;
        // Where part p starts (`at_end` false) or ends, as (segment, fraction along it).
        let point = |p: usize, at_end: bool| {
            let k = seg_of(p);
            let m = self.first[k + 1] - self.first[k];
            let j = p - self.first[k] + usize::from(at_end);
            (k, j as f64 / m as f64)
        };
        let with_width = s.width.len() == n;
        let mut out = vec![];
        let mut cur = Stroke {
            class: s.class,
            points: vec![],
            points3: vec![],
            width: vec![],
            visible: vec![],
            closed: false,
            fills: vec![],
            hidden_fills: vec![],
        };
        let push = |cur: &mut Stroke, (k, f): (usize, f64)| {
            let (a, b) = (k, (k + 1) % n);
            // At a segment's end, its vertex exactly (a vertex's flags, no interpolation).
            let (i, f) = if f <= 0.0 {
                (a, None)
            } else if f >= 1.0 {
                (b, None)
            } else {
                (a, Some(f))
            };
            match f {
                None => {
                    cur.points.push(s.points[i]);
                    cur.points3.push(s.points3[i]);
                    cur.visible.push(s.visible[i]);
                    if with_width {
                        cur.width.push(s.width[i]);
                    }
                }
                Some(f) => {
                    cur.points.push(s.points[a].lerp(s.points[b], f));
                    cur.points3.push(s.points3[a].lerp(s.points3[b], f));
                    cur.visible.push(s.visible[a] && s.visible[b]);
                    if with_width {
                        cur.width.push(s.width[a] + f * (s.width[b] - s.width[a]));
                    }
                }
            }
        };
        let start = if s.closed { (self.cut.iter().position(|&c| c).unwrap_or(0) + 1) % np } else { 0 };
        for q in 0..np {
            let p = (start + q) % np;
            if self.cut[p] {
                if cur.points.len() >= 2 {
                    out.push(cur.clone());
                }
                cur.points.clear();
                cur.points3.clear();
                cur.visible.clear();
                cur.width.clear();
                continue;
            }
            if cur.points.is_empty() {
                push(&mut cur, point(p, false));
            }
            let (k, f) = point(p, true);
            let next_cut = q + 1 < np && self.cut[(p + 1) % np];
            if f >= 1.0 || next_cut || q + 1 == np {
                push(&mut cur, (k, f));
            }
        }
        if cur.points.len() >= 2 {
            out.push(cur);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The grid finds exactly the ink a scan of every segment finds: random segments of all
    /// lengths (one to hundreds of cells, so both the piecewise filing and the larger cells of a
    /// wide drawing are used), queried at random points inside and outside their bounds, as
    /// every stroke rank and segment index.
    #[test]
    fn the_grid_finds_what_a_scan_of_every_segment_finds() {
        let mut rng = fastrand::Rng::with_seed(7);
        for (case, spread) in [(0, 60.0), (1, 400.0), (2, 5000.0)] {
            let mut segs = vec![];
            for stroke in 0..12usize {
                let mut p = DVec2::new(rng.f64() * spread, rng.f64() * spread);
                let mut arc = 0.0;
                for k in 0..40usize {
                    let len = if rng.u32(0..8) == 0 { rng.f64() * spread * 0.3 } else { rng.f64() * 3.0 };
                    let a = rng.f64() * std::f64::consts::TAU;
                    let q = p + DVec2::new(a.cos(), a.sin()) * len;
                    segs.push(InkSeg { a: p, b: q, rank: stroke as u32, stroke, k, arc });
                    arc += len;
                    p = q;
                }
            }
            let (lo, hi) = (DVec2::splat(-1e6), DVec2::splat(1e6));
            let ink = Ink::new(3.0, lo, hi, segs.clone());
            let scan = |p: DVec2, r: f64, (rank, own, k): (u32, usize, usize), arc: f64, gap: f64, len: f64| {
                segs.iter().any(|g| {
                    let before = if g.stroke == own { g.k < k } else { g.rank < rank };
                    let ab = g.b - g.a;
                    let l2 = ab.length_squared();
                    let t = if l2 > 0.0 { ((p - g.a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
                    let d = (g.arc + t * l2.sqrt() - arc).abs();
                    before && (g.a + ab * t - p).length() <= r && !(g.stroke == own && d.min(len - d) <= gap)
                })
            };
            let mut found = 0;
            for _ in 0..4000 {
                let p = DVec2::new(rng.f64() * 1.2 - 0.1, rng.f64() * 1.2 - 0.1) * spread;
                // Half the queries next to a segment, where the answer is often yes.
                let p = if rng.bool() {
                    let g = &segs[rng.usize(0..segs.len())];
                    g.a.lerp(g.b, rng.f64()) + DVec2::new(rng.f64() - 0.5, rng.f64() - 0.5) * 2.0
                } else {
                    p
                };
                let own = rng.usize(0..12);
                let who = (own as u32, own, rng.usize(0..41));
                let (arc, gap, len) = (rng.f64() * 100.0, 3.0, if rng.bool() { f64::INFINITY } else { 150.0 });
                let want = scan(p, 0.75, who, arc, gap, len);
                assert_eq!(ink.near(p, 0.75, who, arc, gap, len), want, "case {case}: {p} as {who:?}");
                found += usize::from(want);
            }
            assert!(found > 400, "case {case}: only {found} queries near ink");
        }
    }
}
