//! Overdrawn ink removal: a visible stretch of outline that runs on top of ink already drawn is
//! cut out, so no line is drawn twice. Not from the papers; nib's addition for pen plotters
//! (where a line drawn twice is two pen passes) and for clean SVG.
//!
//! Why lines get drawn twice: the two contours of a part thinner than a pixel (a shell's lip seen
//! edge-on, a distant axle) are both real contours and both traced, but in the image they are
//! one line; a silhouette of one CSG piece can run along a crease that is also drawn as a
//! feature line. `nib eval` measures what is left ([`crate::reference::overdraw`]).
//!
//! What it guarantees: every removed point lies within `within_px` of ink that is kept, so the
//! drawing covers the same image to that distance; only runs of at least `min_run_px` are cut,
//! so strokes that merely cross or meet (at a junction, a T) stay whole. Strokes are kept in a
//! fixed order — feature lines first (exact creases), then silhouettes, longer strokes before
//! shorter, ties by drawing order — so the result is deterministic. Hidden stretches are not
//! touched.

use crate::drawing::{Stroke, StrokeClass};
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

/// Kept ink: image segments in a uniform grid.
struct Ink {
    cell: f64,
    cells: CellMap<(i64, i64), Vec<Segment>>,
}

impl Ink {
    fn key(&self, p: DVec2) -> (i64, i64) {
        ((p.x / self.cell).floor() as i64, (p.y / self.cell).floor() as i64)
    }

    fn add(&mut self, a: DVec2, b: DVec2, stroke: usize, arc: f64) {
        let (lo, hi) = (self.key(a.min(b)), self.key(a.max(b)));
        for x in lo.0..=hi.0 {
            for y in lo.1..=hi.1 {
                self.cells.entry((x, y)).or_default().push((a, b, stroke, arc));
            }
        }
    }

    /// Whether kept ink passes within `r` of `p` (ink of stroke `own` only if more than `gap`
    /// along it from arc length `arc`; `len` is that stroke's length if closed).
    fn near(&self, p: DVec2, r: f64, own: usize, arc: f64, gap: f64, len: f64) -> bool {
        let (cx, cy) = self.key(p);
        let reach = (r / self.cell).ceil() as i64;
        for x in cx - reach..=cx + reach {
            for y in cy - reach..=cy + reach {
                let Some(v) = self.cells.get(&(x, y)) else { continue };
                for &(a, b, s, at) in v {
                    if s == own {
                        let d = (at - arc).abs();
                        if d.min(len - d) <= gap + (b - a).length() {
                            continue;
                        }
                    }
                    let ab = b - a;
                    let l2 = ab.length_squared();
                    let t = if l2 > 0.0 { ((p - a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
                    if (a + ab * t - p).length() <= r {
                        return true;
                    }
                }
            }
        }
        false
    }
}

/// Remove overdrawn visible ink from the silhouette and feature strokes (other classes pass
/// through unchanged). A stroke with a stretch cut out becomes open pieces, in order.
pub fn remove_overdraw(strokes: Vec<Stroke>, cfg: &OverdrawConfig) -> Vec<Stroke> {
    let r = cfg.within_px;
    if !(r > 0.0) {
        return strokes;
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
    let mut ink = Ink { cell: 4.0 * r, cells: CellMap::default() };
    // Per stroke, which vertices are cut out.
    let mut cut: Vec<Vec<bool>> = strokes.iter().map(|s| vec![false; s.points.len()]).collect();
    for &si in &order {
        let s = &strokes[si];
        let n = s.points.len();
        if n == 0 {
            continue;
        }
        let mut arc = vec![0.0; n];
        for i in 1..n {
            let l = (s.points[i] - s.points[i - 1]).length();
            arc[i] = arc[i - 1] + if l.is_finite() { l } else { 0.0 };
        }
        let len = if s.closed { arc[n - 1] + (s.points[0] - s.points[n - 1]).length() } else { f64::INFINITY };
        let gap = cfg.min_run_px.max(2.0 * r);
        // A vertex is on kept ink when it is visible and near ink kept before it (other strokes,
        // or this one further back along it); its own ink is added as it goes.
        let mut on = vec![false; n];
        let segs = if s.closed { n } else { n - 1 };
        for i in 0..n {
            on[i] = s.visible[i] && s.points[i].is_finite() && ink.near(s.points[i], r, si, arc[i], gap, len);
            if i < segs && i + 1 < n && s.visible[i] && s.visible[i + 1] {
                ink.add(s.points[i], s.points[i + 1], si, arc[i]);
            }
        }
        if s.closed && n > 1 && s.visible[n - 1] && s.visible[0] {
            ink.add(s.points[n - 1], s.points[0], si, arc[n - 1]);
        }
        // Cut runs of such vertices at least `min_run_px` long, keeping the run's two end
        // vertices in the pieces beside it: they lie on kept ink, so each piece reaches it.
        let mut i = 0;
        while i < n {
            if !on[i] {
                i += 1;
                continue;
            }
            let mut j = i;
            while j + 1 < n && on[j + 1] {
                j += 1;
            }
            if j >= i + 2 && arc[j] - arc[i] >= cfg.min_run_px {
                cut[si][i + 1..j].iter_mut().for_each(|c| *c = true);
            }
            i = j + 1;
        }
    }
    let mut out = Vec::with_capacity(strokes.len());
    for (s, cut) in strokes.into_iter().zip(cut) {
        if !cut.iter().any(|&c| c) {
            out.push(s);
            continue;
        }
        // The kept pieces, open; a closed stroke's piece that wraps round joins its two ends.
        let n = s.points.len();
        let mut pieces: Vec<Vec<usize>> = vec![];
        let mut cur: Vec<usize> = vec![];
        for (i, &c) in cut.iter().enumerate() {
            if c {
                if !cur.is_empty() {
                    pieces.push(std::mem::take(&mut cur));
                }
            } else {
                cur.push(i);
            }
        }
        if !cur.is_empty() {
            if s.closed && !cut[0] && !pieces.is_empty() && pieces[0][0] == 0 {
                let first = pieces.remove(0);
                cur.extend(first);
                pieces.insert(0, cur);
            } else {
                pieces.push(cur);
            }
        }
        for idx in pieces.into_iter().filter(|p| p.len() >= 2 || (p.len() == 1 && n == 1)) {
            out.push(Stroke {
                class: s.class,
                points: idx.iter().map(|&i| s.points[i]).collect(),
                points3: idx.iter().map(|&i| s.points3[i]).collect(),
                width: if s.width.len() == n { idx.iter().map(|&i| s.width[i]).collect() } else { vec![] },
                visible: idx.iter().map(|&i| s.visible[i]).collect(),
                closed: false,
                fills: vec![],
                hidden_fills: vec![],
            });
        }
    }
    out
}
