//! Projection of points onto the surface: [VB10] Appendix B.
//!
//! Steepest descent on `½φ²` with Armijo backtracking:
//! `p_{k+1} = p_k − δ^i · φ(p_k)/|∇φ(p_k)|² · ∇φ(p_k)`, `i` the smallest non-negative integer
//! with `φ(p_{k+1})² ≤ φ(p_k)² (1 − 2σδ^i)`; `δ = 0.1`, `σ = 0.01`. Success when `|φ| < tol`
//! (`1e-6`, optionally times the model size); failure after 16 iterations or when
//! `|∇φ| < 1e-6`: the point is discarded and counted by the caller.
//!
//! The full step (`i = 0`) is tried with a jet rather than a value: it is accepted nearly
//! always (the step is Newton's for `φ = 0` along the gradient), and then that jet is the next
//! iterate's, so a step costs one field call instead of a value and a jet. Backtracking
//! trials (`i ≥ 1`) take values only. The iterates and decisions are those of the paper's
//! iteration; only `φ(p_{k+1})` at a full step comes from the field's jet instead of its value
//! (equal up to the field's round-off).
//!
//! Guarantees: no panic for any input (non-finite values are a [`FailReason::NonFinite`]
//! failure); every accepted step satisfies the Armijo decrease condition; the iteration and the
//! backtracking are capped. On success the outcome carries `φ`, `∇φ`, `Hφ` at the returned
//! point (the jet evaluated there), so callers get the normal and curvature without another
//! field call. Not guaranteed: that the point found is the *closest* surface point (descent
//! along the gradient may slide along the surface where `|∇φ|` varies).
//!
//! [`project_batch`] runs the same iteration in lock-step over many points and evaluates the
//! field through its batch methods ([`nib_field::Field::jets`], [`nib_field::Field::values`]),
//! which is where the cost is for HRBF and BlobTree fields; its results are identical to
//! [`project`] point by point.

use glam::DVec3;
use nib_field::{Jet, Local, Surface};

/// Parameters of the Armijo projection (defaults: [VB10] Appendix B).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectionConfig {
    /// Backtracking factor `δ` (0.1).
    pub delta: f64,
    /// Sufficient-decrease constant `σ` (0.01).
    pub sigma: f64,
    /// Success when `|φ| < tol` (1e-6).
    pub tol: f64,
    /// When true, `tol` is multiplied by the model size (bounding-box diagonal), for fields
    /// whose values scale with the model (SDF, HRBF). Default false: the paper's absolute value.
    pub tol_relative: bool,
    /// Failure when `|∇φ| < grad_tol` (1e-6).
    pub grad_tol: f64,
    /// Failure after this many descent steps (16).
    pub max_iter: usize,
    /// Cap on backtracking halvings per step (`δ^40 = 1e-40`: the step has vanished).
    pub max_backtrack: usize,
}

impl Default for ProjectionConfig {
    fn default() -> Self {
        ProjectionConfig {
            delta: 0.1,
            sigma: 0.01,
            tol: 1e-6,
            tol_relative: false,
            grad_tol: 1e-6,
            max_iter: 16,
            max_backtrack: 40,
        }
    }
}

impl ProjectionConfig {
    /// The absolute value tolerance for a surface (applies [`ProjectionConfig::tol_relative`]).
    pub fn value_tol(&self, s: &Surface) -> f64 {
        if self.tol_relative {
            let d = s.bounds().diagonal();
            if d.is_finite() && d > 0.0 {
                return self.tol * d;
            }
        }
        self.tol
    }
}

/// Why a projection failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FailReason {
    /// `max_iter` steps without reaching the tolerance.
    MaxIterations,
    /// `|∇φ| < grad_tol` (flat region: far outside a BlobTree's support, a critical point).
    ZeroGradient,
    /// The backtracking cap was hit without sufficient decrease.
    LineSearch,
    /// The field returned a non-finite value or gradient.
    NonFinite,
}

/// Result of projecting one point.
#[derive(Clone, Copy, Debug)]
pub enum Projected {
    /// Converged: the point, the local jet there (φ, outward ∇φ, Hφ) and the steps taken.
    Converged {
        /// Point with `|φ| < tol`.
        p: DVec3,
        /// `φ`, `∇φ`, `Hφ` at `p`.
        local: Local,
        /// Descent steps taken.
        iterations: usize,
    },
    /// Failed: the last iterate and the reason.
    Failed {
        /// Last iterate.
        p: DVec3,
        /// Why.
        reason: FailReason,
    },
}

impl Projected {
    /// The converged point and its outward unit normal, if converged.
    pub fn point_normal(&self) -> Option<(DVec3, DVec3)> {
        match self {
            Projected::Converged { p, local, .. } => local.normal().map(|n| (*p, n)),
            Projected::Failed { .. } => None,
        }
    }
}

/// One accepted Armijo step, for inspection (see [`project_traced`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// `φ(p_k)²`.
    pub f2: f64,
    /// `φ(p_{k+1})²`.
    pub f2_next: f64,
    /// The accepted step factor `δ^i`.
    pub t: f64,
}

/// Project one point (see the module docs).
pub fn project(s: &Surface, p: DVec3, cfg: &ProjectionConfig) -> Projected {
    project_traced(s, p, cfg, &mut |_| {})
}

/// Like [`project`], calling `on_step` for every accepted step.
pub fn project_traced(s: &Surface, p0: DVec3, cfg: &ProjectionConfig, on_step: &mut dyn FnMut(Step)) -> Projected {
    let tol = cfg.value_tol(s);
    let mut p = p0;
    let mut l = s.local(p);
    let mut k = 0;
    loop {
        match check(&l, k, tol, cfg) {
            Check::Done => return Projected::Converged { p, local: l, iterations: k },
            Check::Fail(reason) => return Projected::Failed { p, reason },
            Check::Step(d) => {
                let f2 = l.phi * l.phi;
                let mut t = 1.0;
                let mut accepted = false;
                for b in 0..=cfg.max_backtrack {
                    let q = p - t * d;
                    // The full step is usually accepted: its trial takes the whole jet, which
                    // is then the next iterate's (one field call per step instead of two).
                    let lq = if b == 0 { Some(s.local(q)) } else { None };
                    let fq = lq.map_or_else(|| s.phi(q), |l| l.phi);
                    if !fq.is_finite() {
                        return Projected::Failed { p, reason: FailReason::NonFinite };
                    }
                    if fq * fq <= f2 * (1.0 - 2.0 * cfg.sigma * t) {
                        on_step(Step { f2, f2_next: fq * fq, t });
                        p = q;
                        l = lq.unwrap_or_else(|| s.local(q));
                        accepted = true;
                        break;
                    }
                    t *= cfg.delta;
                }
                if !accepted {
                    return Projected::Failed { p, reason: FailReason::LineSearch };
                }
                k += 1;
            }
        }
    }
}

enum Check {
    Done,
    Fail(FailReason),
    /// The full Newton-like step `φ/|∇φ|² ∇φ` (subtracted, scaled by `δ^i`).
    Step(DVec3),
}

#[inline]
fn check(l: &Local, k: usize, tol: f64, cfg: &ProjectionConfig) -> Check {
    if !l.phi.is_finite() || !l.grad.is_finite() {
        return Check::Fail(FailReason::NonFinite);
    }
    if l.phi.abs() < tol {
        // A converged point still needs a normal; a vanishing gradient there is a failure.
        return if l.grad.length() < cfg.grad_tol { Check::Fail(FailReason::ZeroGradient) } else { Check::Done };
    }
    let g2 = l.grad.length_squared();
    if g2.sqrt() < cfg.grad_tol {
        return Check::Fail(FailReason::ZeroGradient);
    }
    if k >= cfg.max_iter {
        return Check::Fail(FailReason::MaxIterations);
    }
    Check::Step(l.phi / g2 * l.grad)
}

/// Reusable buffers for [`project_batch_with`].
#[derive(Default)]
pub struct Scratch {
    xs: Vec<f64>,
    ys: Vec<f64>,
    zs: Vec<f64>,
    vals: Vec<f64>,
    jets: Vec<Jet>,
}

/// Project many points (lock-step, batch field calls); `out[i]` is the outcome for `pts[i]`.
pub fn project_batch(s: &Surface, pts: &[DVec3], cfg: &ProjectionConfig) -> Vec<Projected> {
    project_batch_with(s, pts, cfg, &mut Scratch::default())
}

/// [`project_batch`] with caller-owned buffers.
pub fn project_batch_with(s: &Surface, pts: &[DVec3], cfg: &ProjectionConfig, sc: &mut Scratch) -> Vec<Projected> {
    let tol = cfg.value_tol(s);
    let field = s.field();
    // Orientation: φ = sign (f − iso), from a probe of the Surface (the one owner of it).
    let iso = field.iso();
    let sign = match field.inside() {
        nib_field::Inside::Above => -1.0,
        nib_field::Inside::Below => 1.0,
    };
    let n = pts.len();
    let mut p: Vec<DVec3> = pts.to_vec();
    let mut out: Vec<Option<Projected>> = vec![None; n];
    let mut iter = vec![0usize; n];
    let local = |jt: &Jet| Local { phi: sign * (jt.v - iso), grad: sign * jt.grad(), hess: sign * jt.hess() };
    // Lanes with the jet at their current iterate, ascending by lane.
    let all: Vec<usize> = (0..n).collect();
    gather(&p, &all, sc);
    sc.jets.clear();
    sc.jets.resize(n, Jet::default());
    field.jets(&sc.xs, &sc.ys, &sc.zs, &mut sc.jets);
    let mut ready: Vec<(usize, Local)> = all.iter().map(|&lane| (lane, local(&sc.jets[lane]))).collect();
    // Lanes needing a jet at their current iterate (accepted after backtracking).
    let mut need_jet: Vec<usize> = Vec::new();
    // Lanes in a line search: (lane, f², direction, t, backtracks).
    let mut trial: Vec<(usize, f64, DVec3, f64, usize)> = Vec::new();
    while !ready.is_empty() {
        trial.clear();
        for &(lane, l) in &ready {
            match check(&l, iter[lane], tol, cfg) {
                Check::Done => out[lane] = Some(Projected::Converged { p: p[lane], local: l, iterations: iter[lane] }),
                Check::Fail(reason) => out[lane] = Some(Projected::Failed { p: p[lane], reason }),
                Check::Step(d) => trial.push((lane, l.phi * l.phi, d, 1.0, 0)),
            }
        }
        ready.clear();
        need_jet.clear();
        // Line searches in lock-step until every lane has accepted or failed. The first round
        // (full steps, usually accepted) takes jets, which become the next iterates' jets;
        // later rounds take values only (as [`project_traced`]).
        let mut first = true;
        while !trial.is_empty() {
            sc.xs.clear();
            sc.ys.clear();
            sc.zs.clear();
            for &(lane, _, d, t, _) in &trial {
                let q = p[lane] - t * d;
                sc.xs.push(q.x);
                sc.ys.push(q.y);
                sc.zs.push(q.z);
            }
            if first {
                sc.jets.clear();
                sc.jets.resize(trial.len(), Jet::default());
                field.jets(&sc.xs, &sc.ys, &sc.zs, &mut sc.jets);
            } else {
                sc.vals.clear();
                sc.vals.resize(trial.len(), 0.0);
                field.values(&sc.xs, &sc.ys, &sc.zs, &mut sc.vals);
            }
            let mut keep = 0;
            for j in 0..trial.len() {
                let (lane, f2, d, t, b) = trial[j];
                let fq = if first { sign * (sc.jets[j].v - iso) } else { sign * (sc.vals[j] - iso) };
                if !fq.is_finite() {
                    out[lane] = Some(Projected::Failed { p: p[lane], reason: FailReason::NonFinite });
                } else if fq * fq <= f2 * (1.0 - 2.0 * cfg.sigma * t) {
                    p[lane] -= t * d;
                    iter[lane] += 1;
                    if first {
                        ready.push((lane, local(&sc.jets[j])));
                    } else {
                        need_jet.push(lane);
                    }
                } else if b >= cfg.max_backtrack {
                    out[lane] = Some(Projected::Failed { p: p[lane], reason: FailReason::LineSearch });
                } else {
                    trial[keep] = (lane, f2, d, t * cfg.delta, b + 1);
                    keep += 1;
                }
            }
            trial.truncate(keep);
            first = false;
        }
        if !need_jet.is_empty() {
            need_jet.sort_unstable();
            gather(&p, &need_jet, sc);
            sc.jets.clear();
            sc.jets.resize(need_jet.len(), Jet::default());
            field.jets(&sc.xs, &sc.ys, &sc.zs, &mut sc.jets);
            ready.extend(need_jet.iter().zip(&sc.jets).map(|(&lane, jt)| (lane, local(jt))));
        }
        // Lane order does not change any lane's result; ascending keeps the batches tidy.
        ready.sort_unstable_by_key(|&(lane, _)| lane);
    }
    out.into_iter()
        .zip(p)
        .map(|(o, q)| o.unwrap_or(Projected::Failed { p: q, reason: FailReason::MaxIterations }))
        .collect()
}

fn gather(p: &[DVec3], lanes: &[usize], sc: &mut Scratch) {
    sc.xs.clear();
    sc.ys.clear();
    sc.zs.clear();
    for &l in lanes {
        sc.xs.push(p[l].x);
        sc.ys.push(p[l].y);
        sc.zs.push(p[l].z);
    }
}

/// Failure counts by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FailCounts {
    /// [`FailReason::MaxIterations`].
    pub max_iterations: usize,
    /// [`FailReason::ZeroGradient`].
    pub zero_gradient: usize,
    /// [`FailReason::LineSearch`].
    pub line_search: usize,
    /// [`FailReason::NonFinite`].
    pub non_finite: usize,
}

impl FailCounts {
    /// Count one failure.
    pub fn add(&mut self, r: FailReason) {
        match r {
            FailReason::MaxIterations => self.max_iterations += 1,
            FailReason::ZeroGradient => self.zero_gradient += 1,
            FailReason::LineSearch => self.line_search += 1,
            FailReason::NonFinite => self.non_finite += 1,
        }
    }
    /// Add another set of counts.
    pub fn merge(&mut self, o: &FailCounts) {
        self.max_iterations += o.max_iterations;
        self.zero_gradient += o.zero_gradient;
        self.line_search += o.line_search;
        self.non_finite += o.non_finite;
    }
    /// All failures.
    pub fn total(&self) -> usize {
        self.max_iterations + self.zero_gradient + self.line_search + self.non_finite
    }
}
