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
    bvh: Bvh,
    bounds: Aabb,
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
    let pou = PouHrbf { bvh: Bvh::build(&boxes), balls, fits, coarse, bounds: bb.expand(cfg.pad * diag) };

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

impl Field for PouHrbf {
    fn value(&self, p: DVec3) -> f64 {
        let (mut num, mut den, mut far) = (0.0, 0.0, 0.0);
        self.bvh.query_point(p, |i| {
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
        self.bvh.query_point(p, |i| {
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
