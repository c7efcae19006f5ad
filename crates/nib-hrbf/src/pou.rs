//! A scalable HRBF: a partition of unity over an octree of local HRBF fits.
//!
//! [VB10] §9 names the dense fit's cubic cost as the limit on sample counts; this module
//! follows the multi-level partition of unity of Ohtake et al. (MPU, 2003) with the paper's
//! own triharmonic HRBF as the local approximant:
//!
//! - an octree over a padded cube around the samples; each cell has a ball of radius
//!   `overlap · √3 · h` (h the cell's half side), so the balls of the leaves cover the cube;
//!   a cell is split while its ball holds more than `leaf_max` samples;
//! - a *fit leaf* (ball with samples; grown until it holds `min_points`) gets the exact local
//!   HRBF of **all** samples inside its ball; a *far leaf* (ball without samples) uses a
//!   coarse global HRBF of `coarse_samples` randomly chosen samples, which fixes the sign far
//!   from the surface and is also the value outside every ball;
//! - the blend `f = Σ wₖ fₖ / Σ wₖ` with Wendland weights `wₖ = φ(|x − cₖ|)` of support `Rₖ`
//!   (C², so the blend has an exact gradient and Hessian by the product and quotient rules).
//!
//! Evaluation locates the point's leaf cell by descending the octree (each leaf lists every
//! ball meeting its cell, ascending; points outside the cube query a BVH of all balls) and
//! blends the fits of the balls holding it, each evaluated by the dense fit's 8-lane kernel.
//! The batch calls are the single-point calls in a loop, so they agree to the bit.
//!
//! Guarantees: because a ball's weight is zero outside it and every ball that contains a
//! sample fitted that sample, the blend interpolates exactly like the dense fit:
//! `f(xᵢ) = 0` and `∇f(xᵢ) = nᵢ` up to the local solvers' round-off (the fit is checked at
//! every sample, as for the dense fit). Cost is O(N) fits of at most about `leaf_max`
//! samples (measured: max |f(xᵢ)| ≤ 1e-14 of the model size and max |∇f(xᵢ) − nᵢ| ≤ 8e-13
//! for 4,096 and 100,000 armadillo samples). Not guaranteed: the surface *between* samples
//! differs from the dense fit
//! (measured maximum |f_pou − f_dense| near the surface: 6e-7 of the model size on
//! torus-864.pwn, 1.5e-4 on 800 random ellipsoid samples, 2.7e-4 on 4,096 armadillo samples,
//! where normals differ by up to 0.017), and spurious sheets far from the data are only as
//! unlikely as the coarse fit makes them.

use crate::fit::{accept, check_input, fit_dense, solve_system, DenseConfig, DenseSolver, FitStats};
use crate::grid::Grid;
use crate::hrbf::Hrbf;
use crate::input::OrientedPoints;
use crate::kernel::wendland_jet;
use crate::HrbfError;
use faer::Par;
use glam::DVec3;
use nib_field::{bvh::Bvh, Aabb, Field, Inside, Jet};
use rayon::prelude::*;
use std::time::Instant;

/// Partition-of-unity parameters.
#[derive(Clone, Debug)]
pub struct PouConfig {
    /// Split a cell while its ball holds more samples than this.
    pub leaf_max: usize,
    /// Grow a non-empty ball until it holds at least this many samples.
    pub min_points: usize,
    /// Ball radius over the cell's half diagonal (> 1, so balls overlap and cover).
    pub overlap: f64,
    /// Deepest octree level.
    pub max_depth: usize,
    /// Samples in the coarse global fit used far from the data.
    pub coarse_samples: usize,
    /// Seed choosing the coarse samples.
    pub seed: u64,
    /// Padding of the octree cube and of [`Field::bounds`], relative to the diagonal.
    pub pad: f64,
    /// Largest accepted interpolation residual (as [`DenseConfig::max_residual`]).
    pub max_residual: f64,
    /// Evaluate the blend at every sample afterwards (the interpolation check).
    pub check: bool,
}

impl Default for PouConfig {
    fn default() -> Self {
        PouConfig {
            leaf_max: 140,
            min_points: 24,
            overlap: 1.25,
            max_depth: 12,
            coarse_samples: 384,
            seed: 0x5eed,
            pad: 0.1,
            max_residual: 1e-6,
            check: true,
        }
    }
}

/// What a partition-of-unity fit built and how long it took.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PouStats {
    /// Samples fitted.
    pub samples: usize,
    /// Leaves with a local fit.
    pub fit_leaves: usize,
    /// Leaves using the coarse fit.
    pub far_leaves: usize,
    /// Balls grown to reach `min_points`.
    pub grown: usize,
    /// Largest local sample count.
    pub max_local: usize,
    /// Mean local sample count.
    pub mean_local: f64,
    /// Deepest leaf.
    pub depth: usize,
    /// Leaves at `max_depth` that still held more than `leaf_max` samples.
    pub depth_capped: usize,
    /// Seconds building the octree and gathering ball members.
    pub build_s: f64,
    /// Seconds fitting the coarse global HRBF.
    pub coarse_s: f64,
    /// Seconds fitting the local HRBFs.
    pub local_s: f64,
    /// Seconds in the interpolation check.
    pub check_s: f64,
    /// Largest `|f(xᵢ)|` over the model size (0 when not checked).
    pub max_value_residual: f64,
    /// Largest `|∇f(xᵢ) − nᵢ|/|nᵢ|` (0 when not checked).
    pub max_normal_residual: f64,
}

impl PouStats {
    /// Total seconds.
    pub fn total_s(&self) -> f64 {
        self.build_s + self.coarse_s + self.local_s + self.check_s
    }
}

#[derive(Clone, Copy, Debug)]
struct Ball {
    c: DVec3,
    r: f64,
    /// Index into `fits`, or `FAR` for the coarse fit.
    fit: u32,
}

const FAR: u32 = u32::MAX;

/// A partition-of-unity HRBF surface (see the module docs). Negative inside, iso 0.
#[derive(Clone, Debug)]
pub struct PouHrbf {
    balls: Vec<Ball>,
    fits: Vec<Hrbf>,
    coarse: Hrbf,
    /// All balls, for points outside the octree's cube.
    bvh: Bvh,
    lookup: Lookup,
    bounds: Aabb,
}

/// The fit's octree again, for point location: a point inside the root cube descends to its
/// leaf cell (at most `max_depth` steps) and finds there the list of every ball that meets
/// that cell. This replaces a BVH query, which over balls this strongly overlapping visits
/// many nodes and cost as much as the local fits themselves (measured: 1.8 µs per point on a
/// 4,096-sample head, where a point lies in about 7 balls).
#[derive(Clone, Debug)]
struct Lookup {
    centre: DVec3,
    half: f64,
    /// Per node: first of its 8 children (octant `o` has `+x` when `o & 1`, as in the build),
    /// or `LEAF`.
    kids: Vec<u32>,
    /// Per node: its range in `cands` (leaves only).
    range: Vec<(u32, u32)>,
    /// Ball indices, ascending within each leaf.
    cands: Vec<u32>,
}

const LEAF: u32 = u32::MAX;

impl Lookup {
    fn build(centre: DVec3, half: f64, balls: &[Ball], depth: &[usize], bvh: &Bvh) -> Lookup {
        let mut lk = Lookup { centre, half, kids: vec![LEAF], range: vec![(0, 0)], cands: vec![] };
        let mut leaves = Vec::with_capacity(balls.len());
        for (b, &d) in balls.iter().zip(depth) {
            // Descend from the root along the ball's centre (its leaf cell's centre), creating
            // the inner nodes on the way; the cell centres are exact binary fractions of the
            // root's, so the octant tests below are exact.
            let (mut node, mut c, mut h) = (0usize, centre, half);
            for _ in 0..d {
                if lk.kids[node] == LEAF {
                    lk.kids[node] = lk.kids.len() as u32;
                    lk.kids.extend([LEAF; 8]);
                    lk.range.extend([(0, 0); 8]);
                }
                let (o, cc) = octant(b.c, c, h);
                node = lk.kids[node] as usize + o;
                c = cc;
                h *= 0.5;
            }
            leaves.push((node, c, h));
        }
        let mut tmp = Vec::new();
        for (node, c, h) in leaves {
            // Every ball that meets the closed cell (conservatively: the evaluation tests the
            // distance again).
            let cell = Aabb::around(c, DVec3::splat(h));
            tmp.clear();
            bvh.query_box(&cell, |i| {
                let b = &balls[i];
                let d = ((b.c - c).abs() - DVec3::splat(h)).max(DVec3::ZERO);
                if d.length_squared() <= b.r * b.r * (1.0 + 1e-9) {
                    tmp.push(i as u32);
                }
            });
            tmp.sort_unstable();
            lk.range[node] = (lk.cands.len() as u32, (lk.cands.len() + tmp.len()) as u32);
            lk.cands.extend_from_slice(&tmp);
        }
        lk
    }

    /// The candidate balls of the leaf cell holding `p`, or `None` outside the root cube.
    #[inline]
    fn cell(&self, p: DVec3) -> Option<&[u32]> {
        let (mut c, mut h) = (self.centre, self.half);
        if !((p - c).abs().max_element() <= h) {
            return None;
        }
        let mut node = 0usize;
        while self.kids[node] != LEAF {
            let (o, cc) = octant(p, c, h);
            node = self.kids[node] as usize + o;
            c = cc;
            h *= 0.5;
        }
        let (a, b) = self.range[node];
        Some(&self.cands[a as usize..b as usize])
    }
}

/// The child octant of the cell `(c, h)` holding `p` (upper half on ties), and its centre.
#[inline]
fn octant(p: DVec3, c: DVec3, h: f64) -> (usize, DVec3) {
    let (bx, by, bz) = (p.x >= c.x, p.y >= c.y, p.z >= c.z);
    let o = bx as usize | (by as usize) << 1 | (bz as usize) << 2;
    let q = 0.5 * h;
    let s = |b: bool| if b { q } else { -q };
    (o, c + DVec3::new(s(bx), s(by), s(bz)))
}

/// Fits a partition-of-unity HRBF to cleaned samples.
pub fn fit_pou(pts: &OrientedPoints, cfg: &PouConfig) -> Result<(PouHrbf, PouStats), HrbfError> {
    check_input(pts)?;
    let n = pts.len();
    let mut stats = PouStats { samples: n, ..Default::default() };
    let bb = pts.bounds();
    let diag = bb.diagonal().max(1e-300);

    // Coarse global fit on a seeded random subset.
    let t = Instant::now();
    let mut idx: Vec<usize> = (0..n).collect();
    let mut rng = fastrand::Rng::with_seed(cfg.seed);
    rng.shuffle(&mut idx);
    idx.truncate(cfg.coarse_samples.max(4).min(n));
    idx.sort_unstable();
    let dense_cfg = DenseConfig { max_residual: cfg.max_residual, bounds_pad: cfg.pad, ..Default::default() };
    let (coarse, _) = fit_dense(&pts.select(&idx), &dense_cfg)?;
    stats.coarse_s = t.elapsed().as_secs_f64();

    // Octree; balls in depth-first order (deterministic).
    let t = Instant::now();
    let half = 0.5 * bb.size().max_element() + cfg.pad * diag;
    let s = bb.size();
    let area = 2.0 * (s.x * s.y + s.y * s.z + s.z * s.x);
    let spacing = (area / n as f64).sqrt().max(diag * 1e-9);
    let grid = Grid::new(&pts.points, 2.0 * spacing, 4 * n);
    let ratio = cfg.overlap.max(1.0001) * 3f64.sqrt();
    let mut balls = Vec::new();
    // Octree depth of each ball's leaf cell (for the lookup tree).
    let mut leaf_depth: Vec<usize> = Vec::new();
    let mut members: Vec<Vec<usize>> = Vec::new();
    let mut stack = vec![(bb.center(), half, 0usize)];
    let mut tmp = Vec::new();
    while let Some((c, h, depth)) = stack.pop() {
        let mut r = ratio * h;
        grid.within(&pts.points, c, r, &mut tmp);
        if tmp.len() > cfg.leaf_max && depth < cfg.max_depth {
            // Children pushed in reverse so that they pop in octant order.
            for o in (0..8).rev() {
                let d = DVec3::new(
                    if o & 1 != 0 { 0.5 } else { -0.5 },
                    if o & 2 != 0 { 0.5 } else { -0.5 },
                    if o & 4 != 0 { 0.5 } else { -0.5 },
                );
                stack.push((c + d * h, 0.5 * h, depth + 1));
            }
            continue;
        }
        stats.depth = stats.depth.max(depth);
        if tmp.is_empty() {
            balls.push(Ball { c, r, fit: FAR });
            leaf_depth.push(depth);
            continue;
        }
        if tmp.len() > cfg.leaf_max {
            stats.depth_capped += 1;
        }
        let need = cfg.min_points.min(n);
        if tmp.len() < need {
            // Grow geometrically until enough samples are inside, then bisect back so that a
            // ball reaching a dense region at once (e.g. centred on the axis of a limb) does
            // not swallow hundreds of samples. Both loops are capped.
            let mut lo = r;
            let mut it = 0;
            while tmp.len() < need && it < 200 {
                lo = r;
                r *= 1.25;
                grid.within(&pts.points, c, r, &mut tmp);
                it += 1;
            }
            let mut hi = r;
            if tmp.len() > cfg.leaf_max {
                for _ in 0..40 {
                    let m = 0.5 * (lo + hi);
                    grid.within(&pts.points, c, m, &mut tmp);
                    if tmp.len() >= need {
                        hi = m;
                    } else {
                        lo = m;
                    }
                }
                r = hi;
                grid.within(&pts.points, c, r, &mut tmp);
            }
            stats.grown += 1;
        }
        balls.push(Ball { c, r, fit: members.len() as u32 });
        leaf_depth.push(depth);
        members.push(tmp.clone());
    }
    stats.build_s = t.elapsed().as_secs_f64();

    // Local fits, in parallel over leaves (each solve single-threaded), collected in order.
    let t = Instant::now();
    let leaf_balls: Vec<Ball> = balls.iter().copied().filter(|b| b.fit != FAR).collect();
    let fits: Vec<Result<Hrbf, HrbfError>> =
        leaf_balls.par_iter().zip(members.par_iter()).map(|(b, m)| local_fit(pts, b, m, cfg.max_residual)).collect();
    let fits = fits.into_iter().collect::<Result<Vec<_>, _>>()?;
    stats.local_s = t.elapsed().as_secs_f64();
    stats.fit_leaves = fits.len();
    stats.far_leaves = balls.len() - fits.len();
    stats.max_local = members.iter().map(|m| m.len()).max().unwrap_or(0);
    stats.mean_local = members.iter().map(|m| m.len()).sum::<usize>() as f64 / members.len().max(1) as f64;

    let boxes: Vec<Aabb> = balls.iter().map(|b| Aabb::around(b.c, DVec3::splat(b.r))).collect();
    let bvh = Bvh::build(&boxes);
    let lookup = Lookup::build(bb.center(), half, &balls, &leaf_depth, &bvh);
    let pou = PouHrbf { bvh, lookup, balls, fits, coarse, bounds: bb.expand(cfg.pad * diag) };

    if cfg.check {
        let t = Instant::now();
        let parts: Vec<(f64, f64)> = (0..n)
            .collect::<Vec<_>>()
            .par_chunks(512)
            .map(|c| {
                c.iter().fold((0.0f64, 0.0f64), |acc, &i| {
                    let j = pou.jet(pts.points[i]);
                    let en = (j.grad() - pts.normals[i]).length() / pts.normals[i].length().max(1e-300);
                    let m = |x: f64, y: f64| if x.is_nan() || y.is_nan() { f64::NAN } else { x.max(y) };
                    (m(acc.0, j.v.abs()), m(acc.1, en))
                })
            })
            .collect();
        let (ev, en) = parts.into_iter().fold((0.0, 0.0), |a, b| {
            let m = |x: f64, y: f64| if x.is_nan() || y.is_nan() { f64::NAN } else { x.max(y) };
            (m(a.0, b.0), m(a.1, b.1))
        });
        stats.check_s = t.elapsed().as_secs_f64();
        stats.max_value_residual = ev / diag;
        stats.max_normal_residual = en;
        let fs = FitStats {
            samples: n,
            max_value_residual: stats.max_value_residual,
            max_normal_residual: en,
            ..Default::default()
        };
        accept(&fs, cfg.max_residual)?;
    }
    Ok((pou, stats))
}

fn local_fit(pts: &OrientedPoints, b: &Ball, m: &[usize], tol: f64) -> Result<Hrbf, HrbfError> {
    let ys: Vec<DVec3> = m.iter().map(|&i| (pts.points[i] - b.c) / b.r).collect();
    let ns: Vec<DVec3> = m.iter().map(|&i| pts.normals[i]).collect();
    let (coef, mut st) =
        solve_system(&ys, &ns, Par::Seq, DenseSolver::NullSpaceCholesky).map_err(|e| local_err(e, b))?;
    let k = ys.len();
    let poly = [coef[4 * k], coef[4 * k + 1], coef[4 * k + 2], coef[4 * k + 3]];
    let h = Hrbf::from_parts(b.c, b.r, &ys, &coef, poly, Aabb::around(b.c, DVec3::splat(b.r)));
    let (ev, en) = crate::fit::interpolation_residual(&h, &pts.select(m), false);
    // Relative to the ball's diameter: the local model size.
    st.max_value_residual = ev / (2.0 * b.r);
    st.max_normal_residual = en;
    accept(&st, tol).map_err(|e| local_err(e, b))?;
    Ok(h)
}

fn local_err(e: HrbfError, b: &Ball) -> HrbfError {
    match e {
        HrbfError::Singular { samples, detail } => HrbfError::Singular {
            samples,
            detail: format!("local fit in the ball at {} radius {:.3e}: {detail}", b.c, b.r),
        },
        e => e,
    }
}

#[inline]
fn weight_jet(x: DVec3, b: &Ball) -> Jet {
    let (v, g, h) = wendland_jet(x - b.c, b.r);
    Jet { v, g: g.to_array(), h: [h.x_axis.x, h.y_axis.x, h.z_axis.x, h.y_axis.y, h.z_axis.y, h.z_axis.z] }
}

impl PouHrbf {
    /// Number of local fits.
    pub fn local_fits(&self) -> usize {
        self.fits.len()
    }
    /// The coarse global fit used far from the data.
    pub fn coarse(&self) -> &Hrbf {
        &self.coarse
    }
    /// The balls `(centre, radius, has_local_fit)` of the partition.
    pub fn balls(&self) -> Vec<(DVec3, f64, bool)> {
        self.balls.iter().map(|b| (b.c, b.r, b.fit != FAR)).collect()
    }
}

impl PouHrbf {
    /// Calls `visit(i)` for every ball that may contain `p` (the caller tests the distance),
    /// in a fixed order for a given `p`.
    #[inline]
    fn for_balls(&self, p: DVec3, mut visit: impl FnMut(usize)) {
        match self.lookup.cell(p) {
            Some(c) => c.iter().for_each(|&i| visit(i as usize)),
            None => self.bvh.query_point(p, visit),
        }
    }
}

impl Field for PouHrbf {
    fn value(&self, p: DVec3) -> f64 {
        let (mut num, mut den, mut far) = (0.0, 0.0, 0.0);
        self.for_balls(p, |i| {
            let b = &self.balls[i];
            let r2 = (p - b.c).length_squared();
            if r2 >= b.r * b.r {
                return;
            }
            let t = r2.sqrt() / b.r;
            let s = 1.0 - t;
            let w = s * s * s * s * (4.0 * t + 1.0);
            if b.fit == FAR {
                far += w;
            } else {
                num += w * self.fits[b.fit as usize].value(p);
            }
            den += w;
        });
        if !(den > 0.0) {
            return self.coarse.value(p);
        }
        if far > 0.0 {
            num += far * self.coarse.value(p);
        }
        num / den
    }

    fn jet(&self, p: DVec3) -> Jet {
        let mut num = Jet::default();
        let mut den = Jet::default();
        let mut far = Jet::default();
        let mut any_far = false;
        self.for_balls(p, |i| {
            let b = &self.balls[i];
            if (p - b.c).length_squared() >= b.r * b.r {
                return;
            }
            let w = weight_jet(p, b);
            if b.fit == FAR {
                far = far + w;
                any_far = true;
            } else {
                num = num + w * self.fits[b.fit as usize].jet(p);
            }
            den = den + w;
        });
        if !(den.v > 0.0) {
            return self.coarse.jet(p);
        }
        if any_far {
            num = num + far * self.coarse.jet(p);
        }
        num / den
    }

    fn bounds(&self) -> Aabb {
        self.bounds
    }
    fn iso(&self) -> f64 {
        0.0
    }
    fn inside(&self) -> Inside {
        Inside::Below
    }
    fn has_creases(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ellipsoid(n: usize) -> OrientedPoints {
        let mut rng = fastrand::Rng::with_seed(21);
        let s = DVec3::new(1.1, 0.8, 0.5);
        let mut pts = OrientedPoints::default();
        while pts.len() < n {
            let v = DVec3::new(rng.f64() * 2.0 - 1.0, rng.f64() * 2.0 - 1.0, rng.f64() * 2.0 - 1.0);
            let l = v.length();
            if l > 0.1 && l <= 1.0 {
                let p = v / l * s;
                pts.points.push(p);
                pts.normals.push((p / (s * s)).normalize());
            }
        }
        pts
    }

    /// The balls holding `p` by the octree lookup and by a plain scan of all balls.
    fn holders(f: &PouHrbf, p: DVec3) -> (Vec<usize>, Vec<usize>) {
        let inside = |i: usize| (p - f.balls[i].c).length_squared() < f.balls[i].r * f.balls[i].r;
        let mut a = vec![];
        f.for_balls(p, |i| {
            if inside(i) {
                a.push(i)
            }
        });
        a.sort_unstable();
        (a, (0..f.balls.len()).filter(|&i| inside(i)).collect())
    }

    #[test]
    fn octree_lookup_finds_exactly_the_balls_holding_a_point() {
        let pts = ellipsoid(900);
        let (f, st) = fit_pou(&pts, &PouConfig { leaf_max: 40, coarse_samples: 80, ..Default::default() }).unwrap();
        assert!(st.depth >= 3, "a deep enough octree: {st:?}");
        let cube = (f.lookup.centre, f.lookup.half);
        let mut rng = fastrand::Rng::with_seed(5);
        let mut outside = 0;
        for k in 0..6000 {
            // Near the samples, anywhere in (and beyond) the cube, and on cell faces, where the
            // octant test breaks ties.
            let p = match k % 3 {
                0 => pts.points[rng.usize(..pts.len())] + 0.05 * DVec3::new(rng.f64(), rng.f64(), rng.f64()),
                1 => cube.0 + 1.3 * cube.1 * DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5) * 2.0,
                _ => {
                    let h = cube.1 / (1 << rng.usize(1..4)) as f64;
                    let snap = |v: f64, c: f64| c + ((v - c) / h).round() * h;
                    let q = pts.points[rng.usize(..pts.len())];
                    DVec3::new(snap(q.x, cube.0.x), q.y, snap(q.z, cube.0.z))
                }
            };
            outside += f.lookup.cell(p).is_none() as usize;
            let (a, b) = holders(&f, p);
            assert_eq!(a, b, "at {p}");
        }
        assert!(outside > 100, "some points outside the cube took the BVH path: {outside}");
    }

    #[test]
    fn lookup_blend_matches_the_bvh_blend() {
        // The blend in the BVH's visiting order (the previous evaluation) against the octree's:
        // the same terms summed in another order.
        let pts = ellipsoid(700);
        let (f, _) = fit_pou(&pts, &PouConfig { leaf_max: 50, coarse_samples: 64, ..Default::default() }).unwrap();
        let reference = |p: DVec3| {
            let (mut num, mut den, mut far, mut any) = (Jet::default(), Jet::default(), Jet::default(), false);
            f.bvh.query_point(p, |i| {
                let b = &f.balls[i];
                if (p - b.c).length_squared() >= b.r * b.r {
                    return;
                }
                let w = weight_jet(p, b);
                if b.fit == FAR {
                    far = far + w;
                    any = true;
                } else {
                    num = num + w * f.fits[b.fit as usize].jet(p);
                }
                den = den + w;
            });
            if !(den.v > 0.0) {
                return f.coarse.jet(p);
            }
            if any {
                num = num + far * f.coarse.jet(p);
            }
            num / den
        };
        let mut rng = fastrand::Rng::with_seed(9);
        for _ in 0..2000 {
            let p = pts.points[rng.usize(..pts.len())] * (0.8 + 0.4 * rng.f64());
            let (a, b) = (f.jet(p), reference(p));
            let scale = 1.0 + b.grad().length();
            assert!((a.v - b.v).abs() <= 1e-12 * scale, "value {} vs {}", a.v, b.v);
            for k in 0..3 {
                assert!((a.g[k] - b.g[k]).abs() <= 1e-12 * scale, "gradient");
            }
            let hs = 1.0 + b.h.iter().fold(0.0f64, |m, h| m.max(h.abs()));
            for k in 0..6 {
                assert!((a.h[k] - b.h[k]).abs() <= 1e-12 * hs, "hessian {k}: {} vs {}", a.h[k], b.h[k]);
            }
            assert!((f.value(p) - b.v).abs() <= 1e-12 * scale);
        }
    }
}
