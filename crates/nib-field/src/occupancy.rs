//! Which cells of a grid over a surface's box can hold its surface: a one-time classification
//! that rays walk by cell instead of bounding the field along each ray.
//!
//! A model does not change between the frames of a sequence, yet every ray of every frame (the
//! fallback scan's first hits, each visibility ray) bounded the field again along its own
//! stretches: a Lipschitz bound per stretch, each a pass over the subtree its box meets. Here
//! each cell of a uniform grid is proven outside (`φ > 0` on the whole closed cell), proven
//! inside (`φ < 0`), or left mixed, once, from the value at its centre and the field's
//! Lipschitz bound over it (the bound sphere tracing strides by), top-down: a block proven on
//! one side is not split. A ray then steps from cell to cell (Amanatides and Woo's traversal)
//! and needs the field only in mixed and inside cells, where it is sampled at the fixed march
//! step as before, and so with the same tolerance: a solid thinner than the step can be missed
//! there, and nowhere else, since a proven cell holds no crossing.
//!
//! Where it pays: trees of CSG and a few primitives (the goblet's orbit frames took 5 % fewer
//! instructions, the train's 2.5 %). Large blends that bound themselves over segments exactly
//! ([`crate::Field::has_ranges`]) walk better by those bounds: the seashell's shell of mixed
//! cells is a sixth of its grid, and sampling it cost more than the range walk's skips.
//!
//! The grid is a hand-written structure (a couple of hundred lines): its proof per cell is
//! specific to the field's own bounds, and rays need only its traversal.

use crate::field::{Aabb, Surface};
use glam::DVec3;
use rayon::prelude::*;

/// What a cell is proven to be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Cell {
    /// `φ > 0` everywhere in the closed cell: no crossing in it.
    Outside = 0,
    /// `φ < 0` everywhere in the closed cell.
    Inside = 1,
    /// Not proven either way: the surface may pass through it.
    Mixed = 2,
}

/// Cells per side of the blocks classified in parallel (each top-down on its own).
const BLOCK: usize = 16;

/// The most cells a grid holds (one byte each); a coarser cell is taken where the asked one
/// would need more.
pub const MAX_CELLS: usize = 1 << 23;

/// A grid of proven cells over a surface's box ([`Occupancy::build`]).
#[derive(Clone, Debug)]
pub struct Occupancy {
    lo: DVec3,
    h: f64,
    n: [usize; 3],
    cells: Vec<Cell>,
}

impl Occupancy {
    /// Classify the cells of side about `h` over `s`'s bounds; `None` where the bounds are not
    /// finite or the field bounds its slope nowhere (a grid of mixed cells would only cost).
    pub fn build(s: &Surface, h: f64) -> Option<Occupancy> {
        let b = s.bounds();
        if b.is_empty() || !b.is_finite() || !(h > 0.0) || !s.lipschitz(&b).is_finite() {
            return None;
        }
        // A quarter cell of room round the box: every point a ray clipped to the box reaches
        // lies well inside the grid.
        let mut h = h;
        let (lo, n) = loop {
            let lo = b.min - DVec3::splat(0.25 * h);
            let size = b.size() + DVec3::splat(0.5 * h);
            let n = [0, 1, 2].map(|a| ((size[a] / h).ceil() as usize).max(1));
            if n[0] * n[1] * n[2] <= MAX_CELLS {
                break (lo, n);
            }
            h *= 1.25;
        };
        let nb = n.map(|k| k.div_ceil(BLOCK));
        let blocks: Vec<Vec<Cell>> = (0..nb[0] * nb[1] * nb[2])
            .into_par_iter()
            .with_max_len(1)
            .map(|k| {
                let b0 = [k % nb[0], (k / nb[0]) % nb[1], k / (nb[0] * nb[1])].map(|i| i * BLOCK);
                let b1 = [0, 1, 2].map(|a| (b0[a] + BLOCK).min(n[a]));
                let dims = [0, 1, 2].map(|a| b1[a] - b0[a]);
                let mut out = vec![Cell::Mixed; dims[0] * dims[1] * dims[2]];
                classify(s, lo, h, b0, b1, &mut |i0, i1, c| {
                    for z in i0[2]..i1[2] {
                        for y in i0[1]..i1[1] {
                            for x in i0[0]..i1[0] {
                                out[(x - b0[0]) + dims[0] * ((y - b0[1]) + dims[1] * (z - b0[2]))] = c;
                            }
                        }
                    }
                });
                out
            })
            .collect();
        let mut cells = vec![Cell::Mixed; n[0] * n[1] * n[2]];
        for (k, block) in blocks.iter().enumerate() {
            let b0 = [k % nb[0], (k / nb[0]) % nb[1], k / (nb[0] * nb[1])].map(|i| i * BLOCK);
            let dims = [0, 1, 2].map(|a| (b0[a] + BLOCK).min(n[a]) - b0[a]);
            for z in 0..dims[2] {
                for y in 0..dims[1] {
                    let row = dims[0] * (y + dims[1] * z);
                    let at = b0[0] + n[0] * ((b0[1] + y) + n[1] * (b0[2] + z));
                    cells[at..at + dims[0]].copy_from_slice(&block[row..row + dims[0]]);
                }
            }
        }
        Some(Occupancy { lo, h, n, cells })
    }

    /// Side of a cell.
    pub fn cell_size(&self) -> f64 {
        self.h
    }

    /// Cells per axis.
    pub fn dims(&self) -> [usize; 3] {
        self.n
    }

    /// The class of the cell holding `p` (`None` outside the grid).
    pub fn at(&self, p: DVec3) -> Option<Cell> {
        let q = (p - self.lo) / self.h;
        let i = [q.x, q.y, q.z];
        if i.iter().zip(&self.n).any(|(&v, &n)| !(v >= 0.0 && v < n as f64)) {
            return None;
        }
        let [x, y, z] = i.map(|v| v as usize);
        Some(self.cells[x + self.n[0] * (y + self.n[1] * z)])
    }

    /// How many cells are of each class: outside, inside, mixed.
    pub fn counts(&self) -> [usize; 3] {
        let mut c = [0; 3];
        for &k in &self.cells {
            c[k as usize] += 1;
        }
        c
    }

    /// Calls `visit(ta, tb, cell)` for the runs of cells of one class that the ray `o + t·d`
    /// crosses for `t ∈ [t0, t1]`, in order, and stops once `visit` returns true (returning
    /// true). Runs tile `[t0, t1]`; a mixed run is widened by a millionth of a cell on each
    /// side (within `[t0, t1]`), so that rounding at a cell face never leaves a point of a
    /// mixed cell to the proven neighbour. Where the ray leaves the grid before `t1` (only by
    /// rounding: the grid holds the bounds with room) the rest is one mixed run.
    pub fn runs(&self, o: DVec3, d: DVec3, t0: f64, t1: f64, mut visit: impl FnMut(f64, f64, Cell) -> bool) -> bool {
        if !(t0 < t1) || !t0.is_finite() || !t1.is_finite() {
            return false;
        }
        let h = self.h;
        let p = o + d * t0;
        let mut i = [0i64; 3];
        let mut step = [0i64; 3];
        let mut next = [f64::INFINITY; 3];
        let mut delta = [f64::INFINITY; 3];
        for a in 0..3 {
            let q = ((p[a] - self.lo[a]) / h).floor();
            i[a] = if q.is_finite() { (q as i64).clamp(0, self.n[a] as i64 - 1) } else { 0 };
            if d[a] > 0.0 {
                step[a] = 1;
                next[a] = (self.lo[a] + (i[a] + 1) as f64 * h - o[a]) / d[a];
                delta[a] = h / d[a];
            } else if d[a] < 0.0 {
                step[a] = -1;
                next[a] = (self.lo[a] + i[a] as f64 * h - o[a]) / d[a];
                delta[a] = -h / d[a];
            }
        }
        let pad = 1e-6 * h / d.length().max(1e-300);
        let emit = |ta: f64, tb: f64, c: Cell, visit: &mut dyn FnMut(f64, f64, Cell) -> bool| {
            let (ta, tb) = if c == Cell::Mixed { ((ta - pad).max(t0), (tb + pad).min(t1)) } else { (ta, tb) };
            visit(ta, tb, c)
        };
        let idx = |i: &[i64; 3]| i[0] as usize + self.n[0] * (i[1] as usize + self.n[1] * i[2] as usize);
        let (mut enter, mut run_start, mut run) = (t0, t0, self.cells[idx(&i)]);
        // Each step enters a new cell: at most the cells along the three axes.
        let cap = self.n.iter().sum::<usize>() + 8;
        let mut ended = false;
        for _ in 0..cap {
            let c = self.cells[idx(&i)];
            if c != run {
                if emit(run_start, enter, run, &mut visit) {
                    return true;
                }
                (run_start, run) = (enter, c);
            }
            let a = if next[0] <= next[1] && next[0] <= next[2] {
                0
            } else if next[1] <= next[2] {
                1
            } else {
                2
            };
            let exit = next[a].max(enter);
            if exit >= t1 {
                ended = true;
                break;
            }
            i[a] += step[a];
            next[a] += delta[a];
            enter = exit;
            if i[a] < 0 || i[a] >= self.n[a] as i64 {
                // Past the grid (by rounding only): the rest is not proven.
                if run != Cell::Mixed {
                    if emit(run_start, enter, run, &mut visit) {
                        return true;
                    }
                    (run_start, run) = (enter, Cell::Mixed);
                }
                ended = true;
                break;
            }
        }
        if !ended && run != Cell::Mixed {
            // The step cap (not reached by a traversal that advances): the rest is not proven.
            if emit(run_start, enter, run, &mut visit) {
                return true;
            }
            (run_start, run) = (enter, Cell::Mixed);
        }
        emit(run_start, t1, run, &mut visit)
    }
}

/// Classify the cells `[i0, i1)` top-down: proven whole from the centre's value and the slope
/// bound over their box, else split in two along every axis longer than one cell.
fn classify(
    s: &Surface,
    lo: DVec3,
    h: f64,
    i0: [usize; 3],
    i1: [usize; 3],
    fill: &mut dyn FnMut([usize; 3], [usize; 3], Cell),
) {
    let corner = |i: [usize; 3]| lo + DVec3::new(i[0] as f64, i[1] as f64, i[2] as f64) * h;
    let b = Aabb::new(corner(i0), corner(i1));
    let c = b.center();
    let r = 0.5 * b.size().length();
    let v = s.phi(c);
    if v.is_finite() && v != 0.0 {
        // The bound need only be known below |φ|/r; the slack covers the rounding of the
        // centre's value and of the box.
        let l = s.lipschitz_capped(&b, v.abs() / r);
        if l.is_finite() && l * r * (1.0 + 1e-6) + 1e-12 * h < v.abs() {
            fill(i0, i1, if v > 0.0 { Cell::Outside } else { Cell::Inside });
            return;
        }
    }
    if (0..3).all(|a| i1[a] - i0[a] <= 1) {
        fill(i0, i1, Cell::Mixed);
        return;
    }
    let halves = |a: usize| -> Vec<(usize, usize)> {
        if i1[a] - i0[a] > 1 {
            let m = i0[a] + (i1[a] - i0[a]) / 2;
            vec![(i0[a], m), (m, i1[a])]
        } else {
            vec![(i0[a], i1[a])]
        }
    };
    for &(z0, z1) in &halves(2) {
        for &(y0, y1) in &halves(1) {
            for &(x0, x1) in &halves(0) {
                classify(s, lo, h, [x0, y0, z0], [x1, y1, z1], fill);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{BlobPrim, Falloff, Family, Model, Node, Op, SdfPrim, Skeleton};
    use proptest::prelude::*;

    /// A torus minus a box, with a ball in the hole: CSG and three primitives.
    fn csg() -> Model {
        let torus = Node::Sdf(SdfPrim::Torus { center: DVec3::ZERO, major: 1.0, minor: 0.35 });
        let cut = Node::Sdf(SdfPrim::Box { center: DVec3::new(0.8, 0.0, 0.0), half: DVec3::splat(0.4), round: 0.0 });
        let ball = Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 0.3 });
        let ring = Node::op(Op::Difference, vec![torus, cut], Family::Sdf);
        Model::new(Node::op(Op::Union, vec![ring, ball], Family::Sdf), Family::Sdf, None)
    }

    /// Two overlapping blobs.
    fn blobs() -> Model {
        let blob = |c: DVec3| {
            Node::Blob(BlobPrim { skeleton: Skeleton::Point(c), radius: 1.0, strength: 1.0, falloff: Falloff::Wyvill })
        };
        let kids = vec![blob(DVec3::new(-0.4, 0.0, 0.0)), blob(DVec3::new(0.45, 0.1, 0.0))];
        Model::new(Node::op(Op::Blend, kids, Family::Blob), Family::Blob, None)
    }

    fn uniform(seed: u64) -> impl FnMut() -> f64 {
        crate::test_uniform(seed | 1)
    }

    /// Every point of a proven cell has the sign proven: sampled at random inside cells of each
    /// class, and at their corners. Fails with the slope bound dropped from the test (cells
    /// proven from their centre's value alone).
    #[test]
    fn proven_cells_hold_their_sign() {
        for m in [csg(), blobs()] {
            let s = Surface::new(&m);
            let h = s.bounds().diagonal() / 60.0;
            let occ = Occupancy::build(&s, h).expect("a grid");
            let [outside, inside, mixed] = occ.counts();
            assert!(outside > 0 && inside > 0 && mixed > 0, "{:?}", occ.counts());
            // The mixed cells are a shell about the surface, not most of the grid.
            assert!(mixed < outside + inside, "{:?}", occ.counts());
            let mut next = uniform(7);
            let [nx, ny, nz] = occ.dims();
            let mut tested = [0usize; 2];
            for _ in 0..20_000 {
                let i = [next() * nx as f64, next() * ny as f64, next() * nz as f64].map(|v| v.floor());
                let cell = occ.lo + DVec3::new(i[0], i[1], i[2]) * occ.h;
                let corner = DVec3::new(next().round(), next().round(), next().round());
                for p in [cell + DVec3::new(next(), next(), next()) * occ.h, cell + corner * occ.h] {
                    let c = occ.cells[i[0] as usize + nx * (i[1] as usize + ny * i[2] as usize)];
                    match c {
                        Cell::Outside => assert!(s.phi(p) > 0.0, "outside cell at {p}: φ = {}", s.phi(p)),
                        Cell::Inside => assert!(s.phi(p) < 0.0, "inside cell at {p}: φ = {}", s.phi(p)),
                        Cell::Mixed => continue,
                    }
                    tested[c as usize] += 1;
                }
            }
            assert!(tested[0] > 1000 && tested[1] > 100, "{tested:?}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The runs of a ray tile its interval in order, each cell's class is the class of its
        /// run at the run's inner points, and no point of a mixed cell lies in a proven run.
        #[test]
        fn runs_tile_the_ray_with_the_cells_classes(seed in any::<u64>(), t0 in 0.0f64..2.0, len in 0.01f64..6.0) {
            let m = csg();
            let s = Surface::new(&m);
            let occ = Occupancy::build(&s, s.bounds().diagonal() / 50.0).unwrap();
            let mut next = uniform(seed);
            let o = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * 3.0;
            let d = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
            prop_assume!(d.length() > 1e-3);
            // Within the grid: clip the ray to its box.
            let grid = Aabb::new(occ.lo, occ.lo + DVec3::new(occ.n[0] as f64, occ.n[1] as f64, occ.n[2] as f64) * occ.h);
            let Some((a, b)) = grid.expand(-1e-9).ray_interval(o, d) else { return Ok(()) };
            let (t0, t1) = (a.max(t0.min(b)), b.min(a.max(t0.min(b)) + len));
            prop_assume!(t0 < t1);
            let mut runs = vec![];
            occ.runs(o, d, t0, t1, |ta, tb, c| {
                runs.push((ta, tb, c));
                false
            });
            prop_assert!(!runs.is_empty());
            prop_assert_eq!(runs[0].0, t0);
            prop_assert_eq!(runs.last().unwrap().1, t1);
            let pad = 1e-5 * occ.h / d.length();
            for w in runs.windows(2) {
                prop_assert!(w[0].2 != w[1].2 || w[0].2 == Cell::Mixed);
                prop_assert!(w[1].0 <= w[0].1 + 1e-12 && w[1].0 >= w[0].1 - pad, "{:?}", w);
            }
            // Dense samples: a point's cell is the class of the run it lies in (away from the
            // faces, where rounding may put it either side).
            for k in 0..400 {
                let t = t0 + (t1 - t0) * (k as f64 + 0.5) / 400.0;
                let c = occ.at(o + d * t).unwrap();
                let near_face = runs.iter().any(|r| (t - r.0).abs() < pad || (t - r.1).abs() < pad);
                if near_face {
                    continue;
                }
                let holding: Vec<Cell> = runs.iter().filter(|r| r.0 <= t && t <= r.1).map(|r| r.2).collect();
                prop_assert!(holding.contains(&c), "t {} cell {:?} runs {:?}", t, c, holding);
            }
        }
    }
}
