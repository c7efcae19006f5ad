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

use crate::cells::floor;
use crate::drawing::{clip_segment, Stroke, StrokeClass};
use crate::particles::CellMap;
use glam::DVec2;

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

/// A kept segment: its ends, its stroke and the arc length of its start along that stroke.
type Segment = (DVec2, DVec2, usize, f64);

/// Kept ink: image segments in a uniform grid, over a window (the image with a margin).
struct Ink {
    cell: f64,
    cells: CellMap<(i64, i64), Vec<Segment>>,
    lo: DVec2,
    hi: DVec2,
}

impl Ink {
    fn key(&self, p: DVec2) -> (i64, i64) {
        (floor(p.x / self.cell) as i64, floor(p.y / self.cell) as i64)
    }

    fn inside(&self, p: DVec2) -> bool {
        p.cmpge(self.lo).all() && p.cmple(self.hi).all()
    }

    /// File segment `a → b` (its part inside the window) in the cells it passes through: the
    /// cells under each piece of it at most a cell long, so a long segment costs cells in
    /// proportion to its length, not to its bounding box.
    fn add(&mut self, a: DVec2, b: DVec2, stroke: usize, arc: f64) {
        let Some((t0, t1)) = clip_segment(a, b, self.lo, self.hi) else { return };
        let l = (b - a).length() * (t1 - t0);
        let k = ((l / self.cell).ceil() as usize).max(1);
        for j in 0..k {
            let (p, q) = (
                a.lerp(b, t0 + (t1 - t0) * j as f64 / k as f64),
                a.lerp(b, t0 + (t1 - t0) * (j + 1) as f64 / k as f64),
            );
            let (lo, hi) = (self.key(p.min(q)), self.key(p.max(q)));
            for x in lo.0..=hi.0 {
                for y in lo.1..=hi.1 {
                    // Neighbouring pieces share cells: file the segment once per cell.
                    let v = self.cells.entry((x, y)).or_default();
                    if v.last().is_none_or(|e| (e.2, e.3, e.0, e.1) != (stroke, arc, a, b)) {
                        v.push((a, b, stroke, arc));
                    }
                }
            }
        }
    }

    /// Whether kept ink passes within `r` of `p`, which lies at arc length `arc` along stroke
    /// `own`. That stroke's own ink counts only where its nearest point is more than `gap`
    /// along the stroke from `arc` (either way round if it is closed, of length `len`): the ink
    /// just before `p` is not a second pass, a hairpin turning back along itself is.
    fn near(&self, p: DVec2, r: f64, own: usize, arc: f64, gap: f64, len: f64) -> bool {
        // Only the cells the square of half-side r around p overlaps (one to four of them).
        let (lo, hi) = (self.key(p - DVec2::splat(r)), self.key(p + DVec2::splat(r)));
        for x in lo.0..=hi.0 {
            for y in lo.1..=hi.1 {
                let Some(v) = self.cells.get(&(x, y)) else { continue };
                for &(a, b, s, at) in v {
                    let ab = b - a;
                    let l2 = ab.length_squared();
                    let t = if l2 > 0.0 { ((p - a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
                    if (a + ab * t - p).length() > r {
                        continue;
                    }
                    if s == own {
                        let d = (at + t * l2.sqrt() - arc).abs();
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
    let mut ink = Ink { cell, cells: CellMap::default(), lo, hi };
    // Per stroke, its segments' parts (see below) and which of them are cut out.
    let mut plans: Vec<Option<Parts>> = (0..strokes.len()).map(|_| None).collect();
    for &si in &order {
        let s = &strokes[si];
        let n = s.points.len();
        if n < 2 {
            continue;
        }
        let mut arc = vec![0.0; n];
        for i in 1..n {
            let l = (s.points[i] - s.points[i - 1]).length();
            arc[i] = arc[i - 1] + if l.is_finite() { l } else { 0.0 };
        }
        let len = if s.closed { arc[n - 1] + (s.points[0] - s.points[n - 1]).length() } else { f64::INFINITY };
        let gap = cfg.min_run_px.max(2.0 * r);
        let segs = if s.closed { n } else { n - 1 };
        let ok = |i: usize| s.visible[i] && s.points[i].is_finite();
        // Each segment is split into equal parts at most `r` long (one for most traced strokes'
        // segments, many for a long straight mesh edge). A part is on kept ink when its segment
        // is visible and its midpoint is near ink kept before it: other strokes, or this one
        // further back along it. A segment's own ink is added after its parts are judged.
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
                plan.cut.push(visible && ink.near(pa.lerp(pb, f), r, si, arc[a] + f * l, gap, len));
                part_len.push(if visible { l / m as f64 } else { 0.0 });
            }
            if ok(a) && ok(b) {
                ink.add(pa, pb, si, arc[a]);
            }
        }
        plan.first.push(plan.cut.len());
        // Keep only runs of such parts at least `min_run_px` long as cut (a run may wrap round
        // a closed stroke). Each cut run's two ends stay in the pieces beside it: they lie
        // within r / 2 of an on-ink midpoint, so each piece reaches the kept ink.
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
        if plan.cut.iter().any(|&c| c) {
            plans[si] = Some(plan);
        }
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
