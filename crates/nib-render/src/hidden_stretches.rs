//! Contour stretches an orbit's earlier frames found deep in hidden territory, which the next
//! frames need not trace again (nib's addition to [F05] §5 and §9.2).
//!
//! Off by default ([`crate::silhouette::SilhouetteConfig::prune_hidden_px`] 0): it pays on
//! some models and costs on others. The renderer keeps it with either hidden-line test, fed
//! the rays' or the surfel buffer's answers (see `Renderer::frame`).
//!
//! Why: on the large models more than half of every frame's traced contour is hidden (0.6 of
//! the seashell's chain points, 0.7 of the stalagmite's), and [`crate::silhouette`] traces it
//! all, corrector and straddle tests included, only for the visibility stage to drop it. A walk
//! that reaches a point remembered here ends there ([`crate::silhouette::End::Hidden`]).
//!
//! Measured on the 3° orbit, `prune_hidden_px: 24` against 0, 2026-12-20: single-thread frame
//! time, median of three alternating runs, stalagmite 0.75, seashell 1.03, train 1.03–1.13
//! (its hidden contours are short and near visible ink, so little is remembered and the
//! bookkeeping costs more than it saves; on the seashell the walks saved are paid for by the
//! boundary seeds and end checks). Orbit recall: stalagmite (24 frames) 99.47 → 99.39 %, min
//! 98.11 % both; seashell and train (12 frames) 99.46 → 99.49 % and 98.70 → 98.70 %.
//! Measured again on 2026-12-24, once chains skipped whole were carried on (below, "Kept
//! whole"), by instructions over orbit frames 40–56 (callgrind, one thread): seashell 0.935
//! with ray-cast hidden lines and 0.963 with surfels, its orbit recall 99.64 % (least 99.11)
//! against 99.66 (99.13), surfel quality the same, so its scene turns it on too; train 1.25,
//! so its scene leaves it off.
//!
//! What keeps it safe:
//! - **A margin along the contour.** Only hidden points at least `margin_px` of contour (in the
//!   image) from every visible point of their chain are remembered. A visibility change moves
//!   along a contour by a few pixels between orbit frames, so a walk still traces past this
//!   frame's change and ends in hidden territory. An end of a chain that is not itself a
//!   `Hidden` end (a crease, a join, a stuck corrector) counts as visible: what lies past it is
//!   not known.
//! - **Clear of the ink.** A walk ends only on points at least [`CLEAR_PX`] from the last
//!   frame's visible ink. A stretch comes into view in its middle where an occluder's outline
//!   moves off it: on the stalagmite's folds every such point (all the recall the first version
//!   of this lost, 0.3–0.45 % of the orbit) lay within 8 px of the last frame's ink. Where a
//!   stretch passes from clear to near the ink, the next frame seeds a walk ([`Self::seeds`]),
//!   since the walks that end on the clear part never reach the rest. (Trusting only whole
//!   stretches clear of the ink left 8–11 % of the points prunable, and was slower than none.)
//! - **A check of every `Hidden` end.** After tracing, each such end casts a visibility ray;
//!   one that turns out visible (a change that moved further than the margin) is walked on
//!   without this memory ([`crate::silhouette::trace_silhouettes_beside`]).
//! - **Facing.** A walk matches a remembered point only on a sheet facing the same way (the two
//!   contours of a thin part lie close together and face apart).
//! - **Expiry.** A remembered point is trusted for a few frames only (4 to 7, staggered by
//!   chain so that not every stretch is traced again in the same frame): then its stretch is
//!   traced in full once and remembered afresh.
//! - **Refutation.** Points in the grid cells where this frame's chains were visible are
//!   dropped.
//! - **Kept whole.** A carried chain whose every seed is skipped here (none traced) goes on to
//!   the next frame as one seed ([`crate::silhouette::SilhouetteStats::hidden_kept`]), so
//!   that it is traced again once its memory no longer holds; dropped, it waited for a
//!   particle or the fallback scan (the stalagmite's least orbit frame, 98.93 → 99.04 %).
//!
//! What limits it: a contour slides over the surface as the view turns (about 3 px a frame on
//! the test's back sphere at 2°), so a stretch remembered two frames ago no longer matches
//! within [`crate::silhouette::HIDDEN_MATCH`] steps and is traced again: many stretches are
//! pruned only every other frame.

use crate::cells::floor;
use crate::particles::{any_cell_within, CellMap};
use glam::{DVec2, DVec3};
use rayon::prelude::*;

/// Frames a remembered point is trusted for at least; each chain adds `index % SPREAD`.
pub const LIFE: u64 = 4;
/// See [`LIFE`].
pub const SPREAD: u64 = 4;

/// One chain of a frame as the visibility stage left it.
pub struct SeenChain<'a> {
    /// Points (with the visibility stage's crossing points).
    pub points3: &'a [DVec3],
    /// Their image positions in pixels.
    pub points: &'a [DVec2],
    /// Per-point visibility.
    pub visible: &'a [bool],
    /// Whether the chain is a loop.
    pub closed: bool,
    /// Whether each end (start, end) is a `Hidden` end: the contour goes on, hidden, past it.
    pub hidden_ends: [bool; 2],
}

/// How far (relatively) the wanted cell size may move from the memory's before its grid is
/// rebuilt at the new size ([`HiddenStretches::update`]).
pub const CELL_SLACK: f64 = 0.1;

/// A walk ends only on remembered points at least this many pixels from the last frame's
/// visible ink: nearer, an occluder's outline may move off the contour there by the next frame.
pub const CLEAR_PX: f64 = 8.0;

/// A remembered point: where, the last frame it is trusted in, whether it is clear of the last
/// frame's visible ink ([`CLEAR_PX`]), and its stretch and place along it.
#[derive(Clone, Copy, Debug)]
struct Entry {
    p: DVec3,
    until: u64,
    clear: bool,
    stretch: u32,
    ord: u32,
}

impl Entry {
    fn clear(&self) -> bool {
        self.clear
    }
}

/// Hidden contour points, by grid cell.
#[derive(Clone, Debug, Default)]
pub struct HiddenStretches {
    cell: f64,
    grid: CellMap<(i64, i64, i64), Vec<Entry>>,
    len: usize,
    next_stretch: u32,
    seeds: Vec<DVec3>,
}

/// Visible ink points by image cell, for distances up to [`CLEAR_PX`].
struct Ink {
    grid: CellMap<(i64, i64, i64), Vec<DVec2>>,
}

impl Ink {
    fn new(points: &[DVec2]) -> Ink {
        let mut grid: CellMap<(i64, i64, i64), Vec<DVec2>> = CellMap::default();
        for &q in points.iter().filter(|q| q.is_finite()) {
            grid.entry(Self::key(q)).or_default().push(q);
        }
        Ink { grid }
    }

    fn key(q: DVec2) -> (i64, i64, i64) {
        (floor(q.x / CLEAR_PX) as i64, floor(q.y / CLEAR_PX) as i64, 0)
    }

    /// Whether `q` is clear of the ink: no ink point nearer than [`CLEAR_PX`] (never off the
    /// image plane). The first nearer point ends the search.
    fn clear(&self, q: DVec2) -> bool {
        if !q.is_finite() {
            return false;
        }
        let (kx, ky, _) = Self::key(q);
        let near = CLEAR_PX * CLEAR_PX;
        for dx in -1..=1 {
            for dy in -1..=1 {
                if self.grid.get(&(kx + dx, ky + dy, 0)).is_some_and(|v| v.iter().any(|p| p.distance_squared(q) < near))
                {
                    return false;
                }
            }
        }
        true
    }
}

impl HiddenStretches {
    fn key(cell: f64, x: DVec3) -> (i64, i64, i64) {
        crate::cells::key3(x, cell)
    }

    /// Number of points remembered.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether none are.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The first remembered point trusted in `frame` and clear of the ink ([`CLEAR_PX`]),
    /// within `r` of `x`, that `accept` takes (the caller's facing test).
    pub fn near(&self, frame: u64, x: DVec3, r: f64, mut accept: impl FnMut(DVec3) -> bool) -> Option<DVec3> {
        if self.len == 0 || !(self.cell > 0.0) {
            return None;
        }
        let mut found = None;
        any_cell_within(&self.grid, x, self.cell, r, |v| {
            found =
                v.iter().find(|e| e.until >= frame && e.clear() && (e.p - x).length() < r && accept(e.p)).map(|e| e.p);
            found.is_some()
        });
        found
    }

    /// Where the next frame seeds walks: each remembered point near the ink ([`CLEAR_PX`]) next
    /// to a clear one along its stretch. Walks end on the clear points, so without these the
    /// stretch's part near the ink beyond them would go untraced, and that is where a stretch
    /// comes into view in its middle.
    pub fn seeds(&self) -> &[DVec3] {
        &self.seeds
    }

    /// After frame `frame`: drop the points expired by then and those in the cells (about `cell`
    /// wide: the grid keeps its cell size while within [`CELL_SLACK`] of `cell`) that `traced`
    /// (the frame's visible chain points) passes through, then add
    /// the points of `chains` that lie at least `margin_px` of contour from any visible point,
    /// each run of them a new stretch. Chain `i`'s points are trusted until frame
    /// `frame + LIFE + i % SPREAD`. Every point kept is tested (at its image position by
    /// `project`) for being clear of the frame's visible `ink`.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        frame: u64,
        cell: f64,
        traced: &[DVec3],
        chains: &[SeenChain],
        margin_px: f64,
        ink: &[DVec2],
        project: &(dyn Fn(DVec3) -> DVec2 + Sync),
    ) {
        if !(cell > 0.0) || !(margin_px > 0.0) {
            *self = HiddenStretches::default();
            return;
        }
        // The cell size follows the pixel's, which an orbit moves by a few parts in a million a
        // frame: kept while near, the cells stay the same and are emptied in place.
        let cell = if (cell / self.cell - 1.0).abs() <= CELL_SLACK { self.cell } else { cell };
        let ink = Ink::new(ink);
        let seen: std::collections::HashSet<
            (i64, i64, i64),
            std::hash::BuildHasherDefault<crate::particles::CellHasher>,
        > = traced.iter().map(|&x| Self::key(cell, x)).collect();
        let mut old = std::mem::take(&mut self.grid);
        let next_stretch = self.next_stretch;
        let same_cells = self.cell.to_bits() == cell.to_bits();
        *self = HiddenStretches { cell, next_stretch, ..HiddenStretches::default() };
        if same_cells {
            // The cells as they are, emptied of what expired or was seen: each point keeps its
            // cell (the same key) and its place in it, so the memory is the one a rebuild in
            // key order gives, without freeing and growing a vector per cell (which had become
            // most of this update on the stalagmite).
            old.retain(|k, v| {
                if seen.contains(k) {
                    return false;
                }
                v.retain(|e| e.until > frame);
                !v.is_empty()
            });
            let mut kept: Vec<&mut Entry> = old.values_mut().flatten().collect();
            kept.par_iter_mut().for_each(|e| e.clear = ink.clear(project(e.p)));
            self.len = kept.len();
            self.grid = old;
        } else {
            // Old points in a deterministic order: by cell key, then as stored.
            let mut cells: Vec<((i64, i64, i64), Vec<Entry>)> = old.into_iter().collect();
            cells.sort_by_key(|c| c.0);
            let kept: Vec<((i64, i64, i64), Entry)> = cells
                .into_iter()
                .flat_map(|(_, v)| v)
                .map(|e| (Self::key(cell, e.p), e))
                .filter(|(k, e)| e.until > frame && !seen.contains(k))
                .collect();
            // The ink tests in parallel (collected in order): they were most of this update,
            // which held one core beside stylization on the stalagmite.
            let clear: Vec<bool> = kept.par_iter().map(|(_, e)| ink.clear(project(e.p))).collect();
            for ((k, e), clear) in kept.into_iter().zip(clear) {
                self.push(k, Entry { clear, ..e });
            }
        }
        // Per chain, its deep hidden points and whether each is clear of the ink.
        let deep: Vec<Vec<Option<bool>>> = chains
            .par_iter()
            .map(|c| {
                let deep = deep_hidden(c, margin_px);
                deep.iter().enumerate().map(|(j, &d)| d.then(|| ink.clear(c.points[j]))).collect()
            })
            .collect();
        for (i, (c, deep)) in chains.iter().zip(deep).enumerate() {
            let until = frame + LIFE + i as u64 % SPREAD;
            let mut ord = None;
            for (j, clear) in deep.into_iter().enumerate() {
                let Some(clear) = clear else {
                    ord = None;
                    continue;
                };
                let o = match ord {
                    Some(o) => o + 1,
                    None => {
                        self.next_stretch = self.next_stretch.wrapping_add(1);
                        0
                    }
                };
                ord = Some(o);
                let p = c.points3[j];
                let e = Entry { p, until, clear, stretch: self.next_stretch, ord: o };
                self.push(Self::key(cell, p), e);
            }
        }
        // Seeds where a stretch passes from clear of the ink to near it, in stretch order.
        let mut along: Vec<Entry> = self.grid.values().flatten().copied().collect();
        along.sort_by_key(|e| (e.stretch, e.ord));
        self.seeds = along
            .windows(2)
            .filter(|w| w[0].stretch == w[1].stretch && w[0].clear() != w[1].clear())
            .map(|w| if w[0].clear() { w[1].p } else { w[0].p })
            .collect();
    }

    fn push(&mut self, k: (i64, i64, i64), e: Entry) {
        self.grid.entry(k).or_default().push(e);
        self.len += 1;
    }
}

/// Which points of `c` are hidden and at least `margin_px` of contour, in the image, from every
/// visible point (and from every end that is not a hidden end, which counts as visible).
pub fn deep_hidden(c: &SeenChain, margin_px: f64) -> Vec<bool> {
    let n = c.points.len().min(c.visible.len()).min(c.points3.len());
    if n == 0 {
        return vec![];
    }
    let seg = |i: usize| {
        let d = c.points[i].distance(c.points[(i + 1) % n]);
        if d.is_finite() {
            d
        } else {
            f64::INFINITY
        }
    };
    // Distance along the contour to the nearest anchor (a visible point, or an open end that is
    // not hidden), swept forward then backward; a loop is swept twice round.
    let anchor =
        |i: usize| c.visible[i] || (!c.closed && ((i == 0 && !c.hidden_ends[0]) || (i + 1 == n && !c.hidden_ends[1])));
    let mut dist = vec![f64::INFINITY; n];
    let rounds = if c.closed { 2 } else { 1 };
    let mut d = f64::INFINITY;
    for k in 0..rounds * n {
        let i = k % n;
        if k > 0 {
            let prev = (i + n - 1) % n;
            if c.closed || i > 0 {
                d += seg(prev);
            }
        }
        if anchor(i) {
            d = 0.0;
        }
        dist[i] = dist[i].min(d);
    }
    d = f64::INFINITY;
    for k in 0..rounds * n {
        let i = n - 1 - k % n;
        if k > 0 && (c.closed || i + 1 < n) {
            d += seg(i);
        }
        if anchor(i) {
            d = 0.0;
        }
        dist[i] = dist[i].min(d);
    }
    (0..n).map(|i| !c.visible[i] && dist[i] >= margin_px).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(vis: &[bool]) -> (Vec<DVec3>, Vec<DVec2>) {
        let p3 = (0..vis.len()).map(|i| DVec3::new(i as f64, 0.0, 0.0)).collect();
        let p2 = (0..vis.len()).map(|i| DVec2::new(2.0 * i as f64, 0.0)).collect();
        (p3, p2)
    }

    /// A chain of hidden points, both ends hidden ends.
    fn hidden_line<'a>(p3: &'a [DVec3], p2: &'a [DVec2], vis: &'a [bool]) -> SeenChain<'a> {
        SeenChain { points3: p3, points: p2, visible: vis, closed: false, hidden_ends: [true, true] }
    }

    /// The image of the tests' lines: 2 px per unit of x.
    fn proj(p: DVec3) -> DVec2 {
        2.0 * p.truncate()
    }

    /// A memory of 20 hidden points on the x axis (2 px apart in the image), unit cells, after
    /// frame `frame` with visible `ink`.
    fn remembered_line(frame: u64, ink: &[DVec2]) -> HiddenStretches {
        let vis = vec![false; 20];
        let (p3, p2) = line(&vis);
        let mut m = HiddenStretches::default();
        m.update(frame, 1.0, &[], &[hidden_line(&p3, &p2, &vis)], 1.0, ink, &proj);
        m
    }

    #[test]
    fn deep_points_are_the_margin_away_from_visible_ones_and_plain_ends() {
        // 2 px apart; visible at 0..=2; the rest hidden; the far end a hidden end.
        let vis: Vec<bool> = (0..12).map(|i| i <= 2).collect();
        let (p3, p2) = line(&vis);
        let c = SeenChain { points3: &p3, points: &p2, visible: &vis, closed: false, hidden_ends: [false, true] };
        let deep = deep_hidden(&c, 6.0);
        // Point i is 2·(i − 2) px from the last visible point: deep from i = 5 on.
        assert_eq!(deep, (0..12).map(|i| i >= 5).collect::<Vec<_>>());
        // The far end a plain end: it counts as visible, so the points within 6 px of it are not.
        let c = SeenChain { hidden_ends: [false, false], ..c };
        assert_eq!(deep_hidden(&c, 6.0), (0..12).map(|i| (5..=8).contains(&i)).collect::<Vec<_>>());
    }

    #[test]
    fn a_loop_measures_its_margin_round_the_join() {
        // A loop of 10 points 2 px apart, visible only at point 0: point 9 is 2 px from it
        // across the join, point 5 the farthest (10 px).
        let vis: Vec<bool> = (0..10).map(|i| i == 0).collect();
        let (p3, _) = line(&vis);
        let p2: Vec<DVec2> = (0..10)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / 10.0;
                DVec2::new(a.cos(), a.sin()) * (2.0 / (2.0 * (std::f64::consts::PI / 10.0).sin()))
            })
            .collect();
        let c = SeenChain { points3: &p3, points: &p2, visible: &vis, closed: true, hidden_ends: [false; 2] };
        let deep = deep_hidden(&c, 7.9);
        assert_eq!(deep, (0..10).map(|i| (4..=6).contains(&i)).collect::<Vec<_>>());
    }

    #[test]
    fn walks_end_only_clear_of_the_ink_and_its_edges_seed() {
        // 20 hidden points 2 px apart in the image; ink at (20, 3) px: points 7..=13 lie within
        // 8 px of it (|2i − 20|² + 9 < 64).
        let m = remembered_line(0, &[DVec2::new(20.0, 3.0)]);
        let all = |_| true;
        assert!(m.near(1, DVec3::new(3.0, 0.0, 0.0), 0.5, all).is_some());
        assert!(m.near(1, DVec3::new(10.0, 0.0, 0.0), 0.5, all).is_none());
        assert!(m.near(1, DVec3::new(13.0, 0.0, 0.0), 0.5, all).is_none());
        assert!(m.near(1, DVec3::new(14.0, 0.0, 0.0), 0.5, all).is_some());
        assert_eq!(m.seeds(), &[DVec3::new(7.0, 0.0, 0.0), DVec3::new(13.0, 0.0, 0.0)]);
    }

    #[test]
    fn the_cell_size_holds_within_its_slack() {
        let mut m = remembered_line(10, &[]);
        assert_eq!((m.len(), m.cell), (20, 1.0));
        // 5 % larger: the unit cells stay. A visible point at x = 3.5 refutes the cell of point
        // 3 (in cells 1.05 wide it would have been point 4's).
        m.update(11, 1.05, &[DVec3::new(3.5, 0.2, 0.0)], &[], 1.0, &[], &proj);
        assert_eq!((m.len(), m.cell), (19, 1.0));
        let all = |_| true;
        assert!(m.near(12, DVec3::new(3.0, 0.0, 0.0), 0.1, all).is_none());
        assert!(m.near(12, DVec3::new(4.0, 0.0, 0.0), 0.1, all).is_some());
        // Twice as large: the points move to cells of the new size, none lost.
        m.update(12, 2.0, &[], &[], 1.0, &[], &proj);
        assert_eq!((m.len(), m.cell), (19, 2.0));
        assert!(m.near(13, DVec3::new(4.0, 0.0, 0.0), 0.1, all).is_some());
        assert!(m.near(13, DVec3::new(3.0, 0.0, 0.0), 0.1, all).is_none());
    }

    #[test]
    fn points_expire_and_traced_cells_are_refuted() {
        let mut m = remembered_line(10, &[]);
        assert_eq!(m.len(), 20);
        let all = |_| true;
        assert_eq!(m.near(11, DVec3::new(3.2, 0.1, 0.0), 0.5, all), Some(DVec3::new(3.0, 0.0, 0.0)));
        assert_eq!(m.near(11, DVec3::new(3.5, 0.6, 0.0), 0.5, all), None);
        assert_eq!(m.near(11, DVec3::new(3.2, 0.1, 0.0), 0.5, |_| false), None);
        // Chain 0 is trusted until frame 10 + LIFE.
        assert!(m.near(10 + LIFE, DVec3::new(3.0, 0.0, 0.0), 0.5, all).is_some());
        assert!(m.near(11 + LIFE, DVec3::new(3.0, 0.0, 0.0), 0.5, all).is_none());
        // A frame that traced through the cells of points 3 and 4 drops them.
        m.update(11, 1.0, &[DVec3::new(3.5, 0.2, 0.0), DVec3::new(4.1, 0.3, 0.0)], &[], 1.0, &[], &proj);
        assert_eq!(m.len(), 18);
        assert_eq!(m.near(12, DVec3::new(3.2, 0.1, 0.0), 0.5, all), None);
        assert!(m.near(12, DVec3::new(6.0, 0.0, 0.0), 0.5, all).is_some());
        m.update(10 + LIFE, 1.0, &[], &[], 1.0, &[], &proj);
        assert!(m.is_empty());
    }
}
