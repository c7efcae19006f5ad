//! A bounding-volume hierarchy over the supports of a node's children.
//!
//! A blend of 10,000 primitives must cost about what the few primitives near the point cost
//! ([F05] Table 1's stalagmite): compactly supported children whose box does not contain the
//! point contribute exactly 0 and are skipped. Built once, by median split on the longest axis
//! of the box centres; queried by point or, for a batch chunk, by the chunk's box.
//!
//! Point queries of large sets go through a uniform grid laid over the same boxes instead of
//! descending the tree: the point's cell is found in O(1) and only the boxes listed there are
//! tested. Each cell lists the *leaf positions* (place in the tree's DFS leaf order) of the
//! boxes overlapping it, ascending, so a grid query visits exactly the boxes the tree descent
//! visits, in exactly the same order, and floating-point sums over the visits are bit-identical.
//! A chunk of points is answered by merging its points' cell lists (ascending, without
//! repeats): the boxes holding at least one of the points, again in tree order. The grid is
//! built only when a cell size keeps it within fixed memory caps (entries and cells per box)
//! and every box is bounded; otherwise, and for box queries, the tree answers. The grid is a
//! hand-written structure (a few dozen lines) because its guarantee, same set and same order as
//! the tree, is specific to this use; `grid_visits_equal_tree_visits` tests it.
//!
//! For a model node ([`Node::op`]) the BVH also keeps copies of the primitive children in leaf
//! order, so evaluating what a query finds reads memory in visiting order. Like the node's
//! boxes they are made once, when the node is built.

use crate::field::Aabb;
use crate::model::{BlobPrim, Falloff, Node, Skeleton};
use glam::DVec3;

/// Leaves hold at most this many children.
const LEAF: usize = 4;

#[derive(Clone, Debug)]
struct BvhNode {
    bounds: Aabb,
    /// For a leaf: `[start, start + count)` in `order`; for an inner node: first child at
    /// `start` is `self + 1`, second child at `second`.
    start: u32,
    count: u32,
    second: u32,
}

/// A flattened BVH over a list of boxes.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<BvhNode>,
    order: Vec<u32>,
    boxes: Vec<Aabb>,
    /// Boxed so that a node holding a BVH stays small (model trees keep many in arrays).
    grid: Option<Box<Grid>>,
    /// For a BVH over a model node's children: copies of the primitive children by leaf
    /// position (`None` for others), so that evaluating the children a query finds reads memory
    /// in the order the grid and the tree visit it instead of chasing the child array.
    blobs: Vec<Option<BlobPrim>>,
    /// Whether every attached child is a primitive of non-negative strength (so a sum over the
    /// children only grows as more are added).
    nonneg: bool,
    /// By leaf position: the attached child as a point or segment primitive of Wyvill falloff,
    /// where it is one (empty when none is): the compact form the blend's grid sum reads
    /// (`model::blend_grid`).
    wyvill: Vec<Option<WyvillPrim>>,
    /// By leaf position: a Wyvill point's centre and support radius, `[x, y, z, R]` (`R` NaN
    /// for other children; empty when none is one): what a ray list narrows the point's
    /// interval with (`model::sphere_chord`), a quarter of [`WyvillPrim`]'s bytes.
    spheres: Vec<[f64; 4]>,
}

/// A point or segment primitive of Wyvill falloff: its skeleton's start `a` (a segment's
/// `ab` below; a point's distance is the point's, not a degenerate segment's), `R²`, `1/R²`
/// and strength, and the quotients its terms divide by, computed once here.
///
/// Why the quotients: a jet term took four divisions (`k/R²` and `k/R⁴` for the falloff's
/// derivatives, `1/|ab|²` and `2/|ab|²` for a segment's distance), and a value term on a ray one
/// (`1/|ab|²`), each the same for every point. Made here by the same operations on the same
/// numbers, they are the same bits as made in each term.
#[derive(Clone, Copy, Debug)]
pub(crate) struct WyvillPrim {
    pub(crate) a: DVec3,
    pub(crate) segment: bool,
    pub(crate) r2: f64,
    pub(crate) inv: f64,
    pub(crate) k: f64,
    /// `k/R²` and `k/(R²·R²)`.
    pub(crate) kr: f64,
    pub(crate) krr: f64,
    /// For a segment from `a` to `e`: `ab = e − a`, `|ab|²`, `1/|ab|²` and `2/|ab|²` (for a
    /// point `ab = 0`, unused).
    pub(crate) ab: DVec3,
    pub(crate) l2: f64,
    pub(crate) inv_l2: f64,
    pub(crate) two_l2: f64,
}

impl WyvillPrim {
    fn new(a: DVec3, e: DVec3, segment: bool, radius: f64, k: f64) -> WyvillPrim {
        let r2 = radius * radius;
        let ab = e - a;
        let l2 = ab.length_squared();
        WyvillPrim {
            a,
            segment,
            r2,
            inv: 1.0 / r2,
            k,
            kr: k / r2,
            krr: k / (r2 * r2),
            ab,
            l2,
            inv_l2: 1.0 / l2,
            two_l2: 2.0 / l2,
        }
    }
}

impl Bvh {
    /// Build over `boxes` (empty boxes are never returned by queries).
    pub fn build(boxes: &[Aabb]) -> Bvh {
        let mut order: Vec<u32> = (0..boxes.len() as u32).filter(|&i| !boxes[i as usize].is_empty()).collect();
        let mut nodes = Vec::with_capacity(2 * order.len() / LEAF + 1);
        let n = order.len();
        if n > 0 {
            build_rec(boxes, &mut order, 0, n, &mut nodes);
        }
        // Leaf boxes in leaf order: a query reads them contiguously, not scattered by index.
        let boxes: Vec<Aabb> = order.iter().map(|&i| boxes[i as usize]).collect();
        let grid = (boxes.len() >= GRID_MIN_BOXES).then(|| Grid::build(&boxes).map(Box::new)).flatten();
        Bvh { nodes, order, boxes, grid, blobs: vec![], nonneg: false, wyvill: vec![], spheres: vec![] }
    }

    /// Keep copies of the primitive children of a model node by leaf position (`kids` are the
    /// children whose boxes this BVH was built over).
    pub(crate) fn attach_blobs(&mut self, kids: &[Node]) {
        self.blobs = self
            .order
            .iter()
            .map(|&i| match &kids[i as usize] {
                Node::Blob(b) => Some(b.clone()),
                _ => None,
            })
            .collect();
        self.nonneg = self.blobs.iter().all(|b| b.as_ref().is_some_and(|b| b.strength >= 0.0));
        let wyvill: Vec<Option<WyvillPrim>> = self
            .blobs
            .iter()
            .map(|b| {
                let b = b.as_ref().filter(|b| b.falloff == Falloff::Wyvill)?;
                let (a, e, segment) = match b.skeleton {
                    Skeleton::Point(c) => (c, c, false),
                    Skeleton::Segment(a, e) => (a, e, true),
                    _ => return None,
                };
                Some(WyvillPrim::new(a, e, segment, b.radius, b.strength))
            })
            .collect();
        self.wyvill = if wyvill.iter().any(Option::is_some) { wyvill } else { vec![] };
        let spheres: Vec<[f64; 4]> = self
            .blobs
            .iter()
            .map(|b| match b {
                Some(BlobPrim { skeleton: Skeleton::Point(c), radius, falloff: Falloff::Wyvill, .. }) => {
                    [c.x, c.y, c.z, *radius]
                }
                _ => [0.0, 0.0, 0.0, f64::NAN],
            })
            .collect();
        self.spheres = if spheres.iter().any(|s| !s[3].is_nan()) { spheres } else { vec![] };
    }

    /// The child at leaf position `k` as a point or segment primitive of Wyvill falloff, if it
    /// is one.
    #[inline]
    pub(crate) fn wyvill_at(&self, k: usize) -> Option<&WyvillPrim> {
        self.wyvill.get(k).and_then(Option::as_ref)
    }

    /// The largest coordinate magnitude of the boxes (every support centre lies within it).
    #[inline]
    pub(crate) fn reach(&self) -> f64 {
        self.nodes.first().map_or(0.0, |n| n.bounds.min.abs().max(n.bounds.max.abs()).max_element())
    }

    /// The centre and support radius of the child at leaf position `k` where it is a Wyvill
    /// point.
    #[inline]
    pub(crate) fn sphere_at(&self, k: usize) -> Option<(DVec3, f64)> {
        let s = self.spheres.get(k)?;
        (!s[3].is_nan()).then(|| (DVec3::new(s[0], s[1], s[2]), s[3]))
    }

    /// Whether some attached child is a point or segment primitive of Wyvill falloff.
    #[inline]
    pub(crate) fn has_wyvill(&self) -> bool {
        !self.wyvill.is_empty()
    }

    /// Number of (non-empty) boxes.
    pub fn len(&self) -> usize {
        self.boxes.len()
    }

    /// True when there are no boxes.
    pub fn is_empty(&self) -> bool {
        self.boxes.is_empty()
    }

    /// Whether every child is a primitive of non-negative strength ([`Bvh::attach_blobs`]).
    #[inline]
    pub(crate) fn nonneg(&self) -> bool {
        self.nonneg
    }

    /// The primitive child at leaf position `k`, if it is one and was attached.
    #[inline]
    pub(crate) fn blob_at(&self, k: usize) -> Option<&BlobPrim> {
        self.blobs.get(k).and_then(Option::as_ref)
    }

    /// The leaf positions listed in `p`'s grid cell, ascending (`None` without a grid): a
    /// superset of the boxes holding `p`, in the order [`Bvh::query_point_at`] visits them.
    #[inline]
    pub(crate) fn grid_cell(&self, p: DVec3) -> Option<&[u32]> {
        self.grid.as_ref().map(|g| g.cell(p))
    }

    /// The child index of leaf position `k`.
    #[inline]
    pub(crate) fn order_at(&self, k: usize) -> usize {
        self.order[k] as usize
    }

    /// Calls `visit(i)` for every box that contains `p`, in a fixed order.
    #[inline]
    pub fn query_point(&self, p: DVec3, mut visit: impl FnMut(usize)) {
        self.query_point_at(p, |_, i| visit(i));
    }

    /// Calls `visit(k, i)` for every box `i` that contains `p`, in the order of
    /// [`Bvh::query_point`], with `k` its leaf position.
    #[inline]
    pub(crate) fn query_point_at(&self, p: DVec3, mut visit: impl FnMut(usize, usize)) {
        match &self.grid {
            Some(g) => {
                for &k in g.cell(p) {
                    let k = k as usize;
                    if self.boxes[k].contains(p) {
                        visit(k, self.order[k] as usize);
                    }
                }
            }
            None => self.query(|b| b.contains(p), &mut visit),
        }
    }

    /// Calls `visit(k, i)` for every box `i` that contains at least one of `pts`, in the order
    /// of [`Bvh::query_box`] (ascending leaf position `k`): through the grid, the sorted lists
    /// of the points' cells merged without repeats; else the tree over the points' box.
    pub(crate) fn query_points_at(&self, pts: &[DVec3], mut visit: impl FnMut(usize, usize)) {
        let any = |b: &Aabb| pts.iter().any(|&p| b.contains(p));
        let Some(g) = &self.grid else {
            let q = Aabb::of_points(pts.iter().copied());
            self.query(|b| b.overlaps(&q), &mut |k, i| {
                if any(&self.boxes[k]) {
                    visit(k, i)
                }
            });
            return;
        };
        // The distinct cells of the points (a chunk of nearby points mostly shares one).
        let mut cells = [0usize; MERGE_MAX];
        let mut nc = 0;
        for &p in pts {
            let c = g.cell_index(p);
            if !cells[..nc].contains(&c) {
                if nc == MERGE_MAX {
                    // More distinct cells than the merge holds: the tree does it.
                    let q = Aabb::of_points(pts.iter().copied());
                    self.query(|b| b.overlaps(&q), &mut |k, i| {
                        if any(&self.boxes[k]) {
                            visit(k, i)
                        }
                    });
                    return;
                }
                cells[nc] = c;
                nc += 1;
            }
        }
        // A box holding one of the points meets their box: the cheap test first.
        let q = Aabb::of_points(pts.iter().copied());
        let test = |k: usize| {
            let b = &self.boxes[k];
            if b.overlaps(&q) && any(b) {
                visit(k, self.order[k] as usize);
            }
        };
        g.merge(&cells[..nc], test);
    }

    /// Calls `visit(k, i)` for every box `i` (leaf position `k`) that `hit` accepts, where
    /// `hit` accepts only boxes that meet `q` and every node box holding an accepted box (such
    /// as meeting a segment whose box is `q`), in a fixed order: through the grid when `q` spans
    /// at most [`MERGE_MAX`] cells (a short segment), cell by cell, each box in the first cell
    /// of the range that lists it; else down the tree.
    pub(crate) fn query_within(&self, q: &Aabb, hit: impl Fn(&Aabb) -> bool, mut visit: impl FnMut(usize, usize)) {
        if let Some(g) = &self.grid {
            let (lo, hi) = (g.coords(q.min), g.coords(q.max));
            let n: usize = (0..3).map(|a| hi[a] + 1 - lo[a]).product();
            if n <= MERGE_MAX && q.is_finite() {
                for z in lo[2]..=hi[2] {
                    for y in lo[1]..=hi[1] {
                        for x in lo[0]..=hi[0] {
                            for &k in g.list(g.index([x, y, z])) {
                                let k = k as usize;
                                // Each box in the first cell of the range it is listed in.
                                let f = g.first[k];
                                let first = (f[0] as usize).max(lo[0]) == x
                                    && (f[1] as usize).max(lo[1]) == y
                                    && (f[2] as usize).max(lo[2]) == z;
                                if first && hit(&self.boxes[k]) {
                                    visit(k, self.order[k] as usize)
                                }
                            }
                        }
                    }
                }
                return;
            }
        }
        self.query(hit, &mut visit);
    }

    /// The box at leaf position `k`.
    #[inline]
    pub(crate) fn box_at(&self, k: usize) -> &Aabb {
        &self.boxes[k]
    }

    /// [`Bvh::query_point`] by descending the tree, never through the grid (the reference the
    /// grid is tested against).
    pub fn query_point_tree(&self, p: DVec3, mut visit: impl FnMut(usize)) {
        self.query(|b| b.contains(p), &mut |_, i| visit(i));
    }

    /// True when point queries go through a grid.
    pub fn has_grid(&self) -> bool {
        self.grid.is_some()
    }

    /// Calls `visit(i)` for every box that overlaps `q`, in a fixed order.
    #[inline]
    pub fn query_box(&self, q: &Aabb, mut visit: impl FnMut(usize)) {
        self.query(|b| b.overlaps(q), &mut |_, i| visit(i));
    }

    /// [`Bvh::query_box`] that stops as soon as `visit` returns false.
    pub(crate) fn query_box_while(&self, q: &Aabb, mut visit: impl FnMut(usize) -> bool) {
        let go = std::cell::Cell::new(true);
        self.query(|b| go.get() && b.overlaps(q), &mut |_, i| {
            if go.get() && !visit(i) {
                go.set(false);
            }
        });
    }

    fn query(&self, hit: impl Fn(&Aabb) -> bool, visit: &mut impl FnMut(usize, usize)) {
        if self.nodes.is_empty() {
            return;
        }
        // A few boxes are tested in a row: the tree's stack and unpredictable branches cost
        // more than the tests it saves (a fifth of the train's frame went to descending the
        // trees over its 15 cars, 12 wheel parts and 8 body segments). Leaves are laid out in
        // the order the descent visits them, so the order, and every sum, stays the same.
        if self.boxes.len() <= LINEAR_MAX {
            for (k, b) in self.boxes.iter().enumerate() {
                if hit(b) {
                    visit(k, self.order[k] as usize);
                }
            }
            return;
        }
        self.descend(hit, visit);
    }

    /// The tree descent of [`Bvh::query`]: leaves in ascending leaf position.
    #[inline(always)]
    fn descend(&self, hit: impl Fn(&Aabb) -> bool, visit: &mut impl FnMut(usize, usize)) {
        self.descend_leaves(&hit, |leaf| {
            for (k, (&i, b)) in leaf.clone().zip(self.order[leaf.clone()].iter().zip(&self.boxes[leaf])) {
                if hit(b) {
                    visit(k, i as usize);
                }
            }
        });
    }

    /// The nodes `hit` accepts, depth first: `leaves(range)` for each leaf's range of leaf
    /// positions, in ascending order.
    #[inline(always)]
    fn descend_leaves(&self, hit: &impl Fn(&Aabb) -> bool, mut leaves: impl FnMut(std::ops::Range<usize>)) {
        let mut stack = [0u32; 64];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let ni = stack[sp] as usize;
            let node = &self.nodes[ni];
            if !hit(&node.bounds) {
                continue;
            }
            if node.count > 0 {
                leaves(node.start as usize..(node.start + node.count) as usize);
            } else if sp + 2 <= stack.len() {
                stack[sp] = node.second;
                stack[sp + 1] = ni as u32 + 1;
                sp += 2;
            }
        }
    }

    /// Calls `leaf(k, box)` for every leaf box of every tree node that `hit` accepts, in
    /// ascending leaf position (every box, for a set small enough to be queried linearly);
    /// `leaf` tests the box itself. For ray lists, which test a Wyvill point by its sphere
    /// instead of its box. (Routing [`Bvh::query`] through this, its leaf test in `leaf`, made
    /// the train's frames 3.5 % longer: its queries inlined worse.)
    pub(crate) fn query_leaves(&self, hit: impl Fn(&Aabb) -> bool, mut leaf: impl FnMut(usize, &Aabb)) {
        if self.nodes.is_empty() {
            return;
        }
        if self.boxes.len() <= LINEAR_MAX {
            self.boxes.iter().enumerate().for_each(|(k, b)| leaf(k, b));
            return;
        }
        self.descend_leaves(&hit, |at| at.clone().zip(&self.boxes[at]).for_each(|(k, b)| leaf(k, b)));
    }
}

/// Sets of at most this many boxes are queried by testing every box in leaf order.
const LINEAR_MAX: usize = 16;

/// Sets of at least this many boxes get a grid for point queries.
const GRID_MIN_BOXES: usize = 16;
/// A grid may hold at most this many cell entries per box (memory cap). At 128 cells of a
/// sixth of the median box did not fit (7³ = 343 cells per box) and the grids took a quarter:
/// the seashell's jets sifted 139 entries for 49 terms. At 400: the seashell's orbit frames
/// 10–15 % fewer instructions, the stalagmite's 4.5 % (its initialisation 10 % more, and its
/// peak memory 52 → 90 MB).
const GRID_MAX_ENTRIES_PER_BOX: usize = 400;
/// A grid may have at most this many cells per box, plus [`GRID_EXTRA_CELLS`].
const GRID_MAX_CELLS_PER_BOX: usize = 64;
/// Cells a grid may always have, however few its boxes.
const GRID_EXTRA_CELLS: usize = 4096;

/// The most distinct cells [`Bvh::query_points_at`] merges.
const MERGE_MAX: usize = 8;

/// A uniform grid of cubic cells over the union of the boxes; cell `c` lists, ascending, the
/// leaf positions of the boxes that overlap it.
#[derive(Clone, Debug)]
struct Grid {
    min: DVec3,
    /// Cells per unit length (the same on every axis).
    inv: f64,
    dims: [usize; 3],
    /// Cell `c`'s entries are `items[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    items: Vec<u32>,
    /// By leaf position: the cell of the box's min corner (where a query over a range of
    /// cells takes the box, so that it is visited once without merging the lists).
    first: Vec<[u32; 3]>,
}

impl Grid {
    /// A grid over `boxes` (leaf order), or `None` when no cell size keeps it within the caps
    /// or a box is unbounded.
    fn build(boxes: &[Aabb]) -> Option<Grid> {
        let all = boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(b));
        if !all.is_finite() || all.is_empty() || boxes.iter().any(|b| !b.is_finite()) {
            return None;
        }
        let mut ext: Vec<f64> = boxes.iter().map(|b| b.size().max_element()).collect();
        let mid = ext.len() / 2;
        let median = *ext.select_nth_unstable_by(mid, f64::total_cmp).1;
        let size = all.size();
        let max_entries = GRID_MAX_ENTRIES_PER_BOX * boxes.len();
        let max_cells = GRID_MAX_CELLS_PER_BOX * boxes.len() + GRID_EXTRA_CELLS;
        // Finest first: a cell a sixth of a typical box tests few boxes that miss the point;
        // coarser cells when the fine grid would break a cap (an eighth saved the stalagmite
        // another 2 % for 15 % more initialisation, and the seashell nothing).
        for div in [6.0, 4.0, 3.0, 2.0, 1.5, 1.0, 0.5, 0.25] {
            let cell = median / div;
            if !(cell > 0.0) || !cell.is_finite() {
                continue;
            }
            let inv = 1.0 / cell;
            let dims = [0, 1, 2].map(|a| ((size[a] * inv).floor() as usize).saturating_add(1));
            let cells = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
            let Some(cells) = cells.filter(|&c| c <= max_cells) else {
                continue;
            };
            let g = Grid { min: all.min, inv, dims, start: vec![], items: vec![], first: vec![] };
            let entries: usize = boxes
                .iter()
                .map(|b| {
                    let (lo, hi) = (g.coords(b.min), g.coords(b.max));
                    (0..3).map(|a| hi[a] - lo[a] + 1).product::<usize>()
                })
                .sum();
            if entries <= max_entries && entries < u32::MAX as usize {
                return Some(g.fill(boxes, cells));
            }
        }
        None
    }

    /// The cell coordinates of `p`, clamped into the grid. Monotone in every coordinate (a
    /// subtraction, a multiplication by a positive constant, a truncation and a clamp, each
    /// monotone under rounding), so a box's cell range contains the cell of every point of it.
    #[inline]
    fn coords(&self, p: DVec3) -> [usize; 3] {
        let f = (p - self.min) * self.inv;
        // `as usize` saturates: negatives and NaN give 0, which the clamp keeps in range.
        [
            (f.x as usize).min(self.dims[0] - 1),
            (f.y as usize).min(self.dims[1] - 1),
            (f.z as usize).min(self.dims[2] - 1),
        ]
    }

    #[inline]
    fn index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Counting sort of (cell, leaf position) pairs; positions go in ascending, so every cell's
    /// list comes out ascending.
    fn fill(mut self, boxes: &[Aabb], cells: usize) -> Grid {
        let mut count = vec![0u32; cells + 1];
        let each = |g: &Grid, b: &Aabb, f: &mut dyn FnMut(usize)| {
            let (lo, hi) = (g.coords(b.min), g.coords(b.max));
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        f(g.index([x, y, z]));
                    }
                }
            }
        };
        for b in boxes {
            each(&self, b, &mut |c| count[c + 1] += 1);
        }
        for c in 0..cells {
            count[c + 1] += count[c];
        }
        let mut next = count.clone();
        let mut items = vec![0u32; count[cells] as usize];
        for (k, b) in boxes.iter().enumerate() {
            each(&self, b, &mut |c| {
                items[next[c] as usize] = k as u32;
                next[c] += 1;
            });
        }
        self.start = count;
        self.items = items;
        self.first = boxes.iter().map(|b| self.coords(b.min).map(|c| c as u32)).collect();
        self
    }

    /// The leaf positions listed in `p`'s cell (a superset of the boxes containing `p`).
    #[inline]
    fn cell(&self, p: DVec3) -> &[u32] {
        self.list(self.cell_index(p))
    }

    #[inline]
    fn cell_index(&self, p: DVec3) -> usize {
        self.index(self.coords(p))
    }

    /// Calls `test(k)` for every leaf position listed in any of `cells`, once each, ascending
    /// (a k-way merge of the ascending lists).
    fn merge(&self, cells: &[usize], mut test: impl FnMut(usize)) {
        if let [c] = cells {
            self.list(*c).iter().for_each(|&k| test(k as usize));
            return;
        }
        let mut lists: [&[u32]; MERGE_MAX] = [&[]; MERGE_MAX];
        for (l, &c) in lists.iter_mut().zip(cells) {
            *l = self.list(c);
        }
        let lists = &mut lists[..cells.len()];
        loop {
            let mut best = u32::MAX;
            for l in lists.iter() {
                if let Some(&h) = l.first() {
                    best = best.min(h);
                }
            }
            if best == u32::MAX {
                break;
            }
            for l in lists.iter_mut() {
                if l.first() == Some(&best) {
                    *l = &l[1..];
                }
            }
            test(best as usize);
        }
    }

    /// Cell `c`'s ascending leaf positions.
    #[inline]
    fn list(&self, c: usize) -> &[u32] {
        &self.items[self.start[c] as usize..self.start[c + 1] as usize]
    }
}

fn build_rec(boxes: &[Aabb], order: &mut [u32], start: usize, end: usize, nodes: &mut Vec<BvhNode>) -> usize {
    let slice = &mut order[start..end];
    let bounds = slice.iter().fold(Aabb::EMPTY, |b, &i| b.union(&boxes[i as usize]));
    let me = nodes.len();
    nodes.push(BvhNode { bounds, start: start as u32, count: 0, second: 0 });
    let n = end - start;
    // Depth is at most log2(n / LEAF) + 1 with median splits, far below the 64-entry stack.
    if n <= LEAF {
        nodes[me].count = n as u32;
        return me;
    }
    let cb = Aabb::of_points(slice.iter().map(|&i| boxes[i as usize].center()));
    let ext = cb.size();
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = n / 2;
    slice.select_nth_unstable_by(mid, |&a, &b| {
        let ca = boxes[a as usize].center()[axis];
        let cb = boxes[b as usize].center()[axis];
        ca.total_cmp(&cb).then(a.cmp(&b))
    });
    build_rec(boxes, order, start, start + mid, nodes);
    let second = build_rec(boxes, order, start + mid, end, nodes);
    nodes[me].second = second as u32;
    me
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Xorshift64 numbers in `[0, 1)` from a non-zero state.
    use crate::test_uniform as uniform;

    /// Boxes of mixed sizes (some flat, some tiny) from a seed, and query points: random ones
    /// plus every box's corners and centre, so that points on cell and box boundaries are hit.
    fn scene(seed: u64, n: usize, spread: f64) -> (Vec<Aabb>, Vec<DVec3>) {
        let mut next = uniform(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
        let boxes: Vec<Aabb> = (0..n)
            .map(|i| {
                let c = DVec3::new(next(), next(), next()) * spread - DVec3::splat(0.3 * spread);
                let mut h = DVec3::new(next(), next(), next()) * (0.02 + next()) * 0.5;
                if i % 7 == 0 {
                    h.y = 0.0;
                }
                Aabb::around(c, h)
            })
            .collect();
        let mut pts: Vec<DVec3> = (0..300).map(|_| DVec3::new(next(), next(), next()) * 1.2 * spread).collect();
        for b in &boxes {
            pts.extend(b.corners());
            pts.push(b.center());
        }
        (boxes, pts)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// The grid returns exactly the tree's visits, in the tree's order, point by point, and
        /// so does the merged chunk query against the tree's box query filtered to the chunk.
        #[test]
        fn grid_visits_equal_tree_visits(seed in any::<u64>(), n in 16usize..400, spread in 0.5f64..20.0) {
            let (boxes, pts) = scene(seed, n, spread);
            let bvh = Bvh::build(&boxes);
            // A few sparse scenes (a couple of dozen small boxes spread wide) get no grid: no
            // cell size keeps it under the cell cap. Nothing to compare there.
            prop_assume!(bvh.has_grid());
            for &p in &pts {
                let (mut got, mut want) = (vec![], vec![]);
                bvh.query_point_at(p, |k, i| got.push((k, i)));
                bvh.query(|b| b.contains(p), &mut |k, i| want.push((k, i)));
                prop_assert_eq!(&got, &want, "point {:?}", p);
                let brute: Vec<usize> = {
                    let mut v: Vec<usize> = (0..boxes.len()).filter(|&i| boxes[i].contains(p)).collect();
                    v.sort_unstable();
                    v
                };
                let mut ids: Vec<usize> = got.iter().map(|e| e.1).collect();
                ids.sort_unstable();
                prop_assert_eq!(ids, brute);
            }
            // Chunks: consecutive points (near each other: a box's corners) and scattered ones.
            for chunk in pts.chunks(8).chain(pts.iter().step_by(37).copied().collect::<Vec<_>>().chunks(8)) {
                let (mut got, mut want) = (vec![], vec![]);
                bvh.query_points_at(chunk, |k, i| got.push((k, i)));
                let q = Aabb::of_points(chunk.iter().copied());
                bvh.query(|b| b.overlaps(&q), &mut |k, i| {
                    if chunk.iter().any(|&p| boxes[i].contains(p)) {
                        want.push((k, i));
                    }
                });
                prop_assert_eq!(got, want);
            }
        }
    }

    #[test]
    fn grid_respects_its_caps_and_skips_unbounded_boxes() {
        let (boxes, _) = scene(3, 2000, 10.0);
        let g = Grid::build(&boxes).expect("a grid for bounded boxes");
        assert!(g.items.len() <= GRID_MAX_ENTRIES_PER_BOX * boxes.len());
        assert!(g.start.len() - 1 <= GRID_MAX_CELLS_PER_BOX * boxes.len() + GRID_EXTRA_CELLS);
        let mut with_plane = boxes.clone();
        with_plane.push(Aabb::new(DVec3::splat(f64::NEG_INFINITY), DVec3::new(f64::INFINITY, 0.0, f64::INFINITY)));
        assert!(Grid::build(&with_plane).is_none());
        // Small sets keep the tree.
        assert!(!Bvh::build(&boxes[..GRID_MIN_BOXES - 1]).has_grid());
    }

    #[test]
    fn a_few_boxes_are_visited_in_the_order_of_the_tree_descent() {
        // The linear scan of small sets must keep the descent's order (blend sums keep bits).
        let mut next = uniform(987654321);
        for n in 2..=LINEAR_MAX {
            let boxes: Vec<Aabb> = (0..n)
                .map(|_| {
                    let c = DVec3::new(next(), next(), next()) * 4.0;
                    Aabb::around(c, DVec3::splat(0.3 + next()))
                })
                .collect();
            let bvh = Bvh::build(&boxes);
            for _ in 0..20 {
                let p = DVec3::new(next(), next(), next()) * 4.0;
                let (mut a, mut b) = (vec![], vec![]);
                bvh.query(|x| x.contains(p), &mut |k, i| a.push((k, i)));
                bvh.descend(|x| x.contains(p), &mut |k, i| b.push((k, i)));
                assert_eq!(a, b, "{n} boxes at {p}");
            }
        }
    }

    #[test]
    fn query_finds_exactly_the_containing_boxes() {
        let mut next = uniform(12345);
        let boxes: Vec<Aabb> = (0..500)
            .map(|_| {
                let c = DVec3::new(next(), next(), next()) * 10.0;
                Aabb::around(c, DVec3::splat(0.2 + next()))
            })
            .collect();
        let bvh = Bvh::build(&boxes);
        for _ in 0..200 {
            let p = DVec3::new(next(), next(), next()) * 10.0;
            let mut got = vec![];
            bvh.query_point(p, |i| got.push(i));
            got.sort();
            let want: Vec<usize> = (0..boxes.len()).filter(|&i| boxes[i].contains(p)).collect();
            assert_eq!(got, want);
        }
    }
}
