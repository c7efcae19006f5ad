//! Cleaning an oriented point set before a fit (issue 4 §1, "bad input").
//!
//! HRBF interpolation needs distinct points and meaningful normals: two samples closer than
//! the solver's resolution make the system singular, and a zero normal asks for a vanishing
//! gradient on the surface. [`clean`] therefore
//! 1. drops samples with a non-finite position, or a zero or non-finite normal;
//! 2. merges samples closer than `merge_tol ×` the bounding-box diagonal (grid hash; the
//!    merged sample is the group's mean position with the normalised sum of its normals;
//!    a group whose normals cancel is dropped);
//! 3. normalises every normal;
//! 4. checks orientation: a sample *disagrees* when most of its `k` nearest neighbours that
//!    lie near its tangent plane (so not across a thin part) have normals facing the other
//!    way (negative dot product), and globally counts normals
//!    pointing away from the centroid. With `fix_orientation` the disagreeing samples are
//!    flipped, and a set whose normals mostly point inward is flipped as a whole.
//!
//! Guarantees: the output has unit normals, finite positions, no two samples within the merge
//! tolerance, at least `min_points` samples (else [`HrbfError::TooFewPoints`]), and the
//! report counts every change. Not guaranteed: orientation checks are heuristics (thin parts
//! and creases produce disagreement legitimately), and no global consistent-orientation
//! propagation is attempted.

use crate::grid::Grid;
use crate::input::OrientedPoints;
use crate::HrbfError;
use glam::DVec3;

/// Cleaning parameters.
#[derive(Clone, Debug)]
pub struct CleanConfig {
    /// Merge distance as a fraction of the bounding-box diagonal.
    pub merge_tol: f64,
    /// Neighbours used for the orientation check (0 disables it).
    pub knn: usize,
    /// Flip normals that disagree with their neighbours (and all of them when most point
    /// inward); otherwise only report.
    pub fix_orientation: bool,
    /// Fewest samples accepted (a fit needs 4: the polynomial has 4 coefficients).
    pub min_points: usize,
}

impl Default for CleanConfig {
    fn default() -> Self {
        CleanConfig { merge_tol: 1e-6, knn: 8, fix_orientation: false, min_points: 4 }
    }
}

/// What [`clean`] changed or found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CleanReport {
    /// Samples given.
    pub input: usize,
    /// Samples dropped for a non-finite position.
    pub bad_points: usize,
    /// Samples dropped for a zero or non-finite normal.
    pub bad_normals: usize,
    /// Samples removed by merging into another (a group of k merged samples counts k − 1).
    pub merged: usize,
    /// Merged groups dropped because their normals cancelled.
    pub cancelled: usize,
    /// Samples whose normal disagrees with most of their nearest neighbours (before fixing).
    pub disagreeing: usize,
    /// Fraction of nearest-neighbour pairs (near the tangent plane) with opposite normals.
    pub negative_pair_fraction: f64,
    /// Fraction of normals pointing away from the centroid (low values suggest an inverted
    /// set; about 1 for convex shapes).
    pub outward_fraction: f64,
    /// Normals flipped by `fix_orientation`.
    pub flipped: usize,
    /// True when `fix_orientation` flipped the whole set because most normals pointed inward.
    pub flipped_all: bool,
    /// Samples returned.
    pub output: usize,
}

/// Below this outward fraction the set is considered inverted.
const INVERTED_BELOW: f64 = 0.35;

impl CleanReport {
    /// Human-readable warnings, one per finding (empty when the input was clean).
    pub fn warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if self.bad_points > 0 {
            w.push(format!("dropped {} samples with non-finite positions", self.bad_points));
        }
        if self.bad_normals > 0 {
            w.push(format!("dropped {} samples with zero or non-finite normals", self.bad_normals));
        }
        if self.merged > 0 {
            w.push(format!("merged {} duplicate or near-duplicate samples", self.merged));
        }
        if self.cancelled > 0 {
            w.push(format!("dropped {} merged samples whose normals cancelled", self.cancelled));
        }
        if self.disagreeing > 0 {
            w.push(format!(
                "{} samples have normals opposite to most of their neighbours ({:.2}% of neighbour pairs disagree){}",
                self.disagreeing,
                100.0 * self.negative_pair_fraction,
                if self.flipped > 0 { format!("; flipped {}", self.flipped) } else { String::new() }
            ));
        }
        if self.outward_fraction < INVERTED_BELOW {
            w.push(format!(
                "only {:.1}% of normals point away from the centroid: the normals may be inverted{}",
                100.0 * self.outward_fraction,
                if self.flipped_all { "; flipped all" } else { "" }
            ));
        }
        w
    }
}

/// Cleans `pts` (see the module docs). Deterministic: the output order follows the input.
pub fn clean(pts: &OrientedPoints, cfg: &CleanConfig) -> Result<(OrientedPoints, CleanReport), HrbfError> {
    pts.check_lengths()?;
    let mut rep = CleanReport { input: pts.len(), ..Default::default() };
    // 1. Drop bad samples.
    let mut p = Vec::with_capacity(pts.len());
    let mut n = Vec::with_capacity(pts.len());
    for (&x, &nx) in pts.points.iter().zip(&pts.normals) {
        if !x.is_finite() {
            rep.bad_points += 1;
            continue;
        }
        let l = nx.length();
        if !(l > 1e-300) || !l.is_finite() {
            rep.bad_normals += 1;
            continue;
        }
        p.push(x);
        n.push(nx / l);
    }
    // 2. Merge near-duplicates. Each sample joins the earliest representative within tol.
    let diag = nib_field::Aabb::of_points(p.iter().copied()).diagonal();
    let tol = cfg.merge_tol * diag;
    let (p, n) = if tol > 0.0 && p.len() > 1 {
        let grid = Grid::new(&p, tol, 4 * p.len());
        let mut rep_of = vec![usize::MAX; p.len()];
        let tol2 = tol * tol;
        for i in 0..p.len() {
            let mut best = i;
            grid.for_each_near(p[i], tol, |j| {
                if j < best && rep_of[j] == j && p[j].distance_squared(p[i]) <= tol2 {
                    best = j;
                }
            });
            rep_of[i] = best;
        }
        let mut sum_p = vec![DVec3::ZERO; p.len()];
        let mut sum_n = vec![DVec3::ZERO; p.len()];
        let mut count = vec![0usize; p.len()];
        for i in 0..p.len() {
            let r = rep_of[i];
            sum_p[r] += p[i];
            sum_n[r] += n[i];
            count[r] += 1;
        }
        let (mut q, mut m) = (Vec::new(), Vec::new());
        for i in 0..p.len() {
            if count[i] == 0 {
                continue;
            }
            rep.merged += count[i] - 1;
            let l = sum_n[i].length();
            if !(l > 1e-6 * count[i] as f64) {
                rep.cancelled += 1;
                continue;
            }
            q.push(sum_p[i] / count[i] as f64);
            m.push(sum_n[i] / l);
        }
        (q, m)
    } else {
        (p, n)
    };
    let mut out = OrientedPoints { points: p, normals: n };
    if out.len() < cfg.min_points.max(1) {
        return Err(HrbfError::TooFewPoints { got: out.len(), need: cfg.min_points.max(1) });
    }
    // 4. Orientation.
    let k = cfg.knn.min(out.len() - 1);
    if k > 0 {
        let diag = out.bounds().diagonal().max(1e-300);
        // Cells of about the sample spacing of a surface spread over the box's faces.
        let s = out.bounds().size();
        let area = 2.0 * (s.x * s.y + s.y * s.z + s.z * s.x);
        let cell = (area / out.len() as f64).sqrt().max(diag * 1e-6) * 1.5;
        let grid = Grid::new(&out.points, cell, 2 * out.len());
        let mut nn = Vec::new();
        let mut disagree = vec![false; out.len()];
        let (mut neg_pairs, mut pairs) = (0usize, 0usize);
        for i in 0..out.len() {
            grid.knn(&out.points, i, k, &mut nn);
            let (mut neg, mut same_sheet) = (0usize, 0usize);
            for &(_, j) in &nn {
                // Only neighbours near the tangent plane (within 30°) count: across a thin part
                // the nearest samples lie on the opposite sheet and rightly face the other way.
                let u = out.points[j] - out.points[i];
                if out.normals[i].dot(u).abs() > 0.5 * u.length() {
                    continue;
                }
                same_sheet += 1;
                neg += (out.normals[i].dot(out.normals[j]) < 0.0) as usize;
            }
            neg_pairs += neg;
            pairs += same_sheet;
            disagree[i] = same_sheet >= 2 && 2 * neg > same_sheet;
        }
        rep.disagreeing = disagree.iter().filter(|&&d| d).count();
        rep.negative_pair_fraction = neg_pairs as f64 / pairs.max(1) as f64;
        if cfg.fix_orientation {
            for (nrm, &d) in out.normals.iter_mut().zip(&disagree) {
                if d {
                    *nrm = -*nrm;
                    rep.flipped += 1;
                }
            }
        }
    }
    let centroid = out.points.iter().copied().sum::<DVec3>() / out.len() as f64;
    let outward = out.points.iter().zip(&out.normals).filter(|(x, nx)| (**x - centroid).dot(**nx) > 0.0).count();
    rep.outward_fraction = outward as f64 / out.len() as f64;
    if cfg.fix_orientation && rep.outward_fraction < INVERTED_BELOW {
        out.flip_normals();
        rep.flipped_all = true;
    }
    rep.output = out.len();
    Ok((out, rep))
}
