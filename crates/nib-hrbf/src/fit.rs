//! The dense triharmonic HRBF fit ([VB10] Appendix A).
//!
//! Unknowns per sample `j`: `αⱼ` and `βⱼ ∈ R³`, plus the polynomial `b + ⟨a, x⟩`. The
//! conditions `f(xᵢ) = 0`, `∇f(xᵢ) = nᵢ` and the side conditions `Σ αⱼ = 0`,
//! `Σ (αⱼ xⱼ + βⱼ) = 0` give the symmetric indefinite block system
//!
//! ```text
//! [ A   P ] [c]   [r]      A_ij = [ ψ   −∇ψᵀ ] (xᵢ − xⱼ),   P_i = [ 1  xᵢᵀ ],   r_i = [ 0  ]
//! [ Pᵀ  0 ] [p] = [0],            [ ∇ψ  −Hψ  ]                   [ 0  I₃  ]          [ nᵢ ]
//! ```
//!
//! of size 4N + 4 (A is symmetric because ∇ψ is odd and Hψ even). With `nᵢ` the *outward*
//! normals, `f` increases outward: negative inside, as [`nib_field::Inside::Below`] says.
//!
//! The matrix is assembled in parallel (one task per sample's four columns, column-major) and
//! factored in place, so only one n×n matrix is ever allocated (2.1 GB for 4,096 samples), by
//! one of two [`DenseSolver`]s: faer's Bunch–Kaufman LBLᵀ of the whole indefinite system
//! (`faer::linalg::cholesky::lblt`, as the paper's DSYSV), or — the default, about 1.9× faster
//! here — the null-space method: four Householder reflectors `P = QR`, then Cholesky of the
//! positive definite `Q₂ᵀ A Q₂` (ψ = r³ is conditionally positive definite of order 2, so A is
//! positive definite on `null(Pᵀ)`), falling back to LBLᵀ on a non-positive pivot. The fit
//! works in normalised coordinates (bounding-box centre, half-diagonal as unit).
//!
//! Guarantee: a returned fit interpolates — every sample is evaluated afterwards and the fit
//! is rejected with [`HrbfError::Singular`] when `|f(xᵢ)|` (relative to the model size) or
//! `|∇f(xᵢ) − nᵢ|` exceeds [`DenseConfig::max_residual`] or anything is non-finite. So a
//! singular system (e.g. duplicate points: clean first) is an error, never a NaN surface.
//! Not guaranteed: a good surface between samples (that needs well-spread samples), or
//! determinism across different thread counts (faer's parallel factorisation may reorder
//! sums; with a fixed thread count results are repeatable).

use crate::hrbf::Hrbf;
use crate::input::OrientedPoints;
use crate::kernel::triharmonic_block;
use crate::HrbfError;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::{Conj, MatMut, Par};
use glam::DVec3;
use nib_field::Aabb;
use rayon::prelude::*;
use std::time::Instant;

/// Dense-fit parameters.
#[derive(Clone, Debug)]
pub struct DenseConfig {
    /// Largest accepted interpolation residual: `|f(xᵢ)|` relative to the bounding-box
    /// diagonal and `|∇f(xᵢ) − nᵢ|` relative to `|nᵢ|`.
    pub max_residual: f64,
    /// Use all rayon threads for assembly, factorisation and the check (else one thread).
    pub parallel: bool,
    /// Padding of [`nib_field::Field::bounds`] around the samples, relative to the diagonal.
    pub bounds_pad: f64,
    /// Which dense factorisation solves the system.
    pub solver: DenseSolver,
}

impl Default for DenseConfig {
    fn default() -> Self {
        DenseConfig { max_residual: 1e-6, parallel: true, bounds_pad: 0.1, solver: DenseSolver::NullSpaceCholesky }
    }
}

/// The dense solver for the (4N + 4)-sized saddle-point system.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DenseSolver {
    /// Bunch–Kaufman LBLᵀ of the whole symmetric indefinite system ([VB10]: LAPACK DSYSV).
    Lblt,
    /// Null-space method: with `P = QR` (four Householder reflectors) the coefficients lie in
    /// `null(Pᵀ)`, where the triharmonic Hermite matrix is positive definite (ψ = r³ is
    /// conditionally positive definite of order 2), so `Q₂ᵀ A Q₂` (size 4N − 4) is factored by
    /// Cholesky, about 1.5× faster than LBLᵀ here. Falls back to LBLᵀ if Cholesky meets a
    /// non-positive pivot.
    NullSpaceCholesky,
}

/// Timing and accuracy of one fit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FitStats {
    /// Samples fitted.
    pub samples: usize,
    /// System size (4N + 4).
    pub unknowns: usize,
    /// Seconds assembling the matrix.
    pub assemble_s: f64,
    /// Seconds in the LBLᵀ factorisation.
    pub factor_s: f64,
    /// Seconds in the triangular solves.
    pub solve_s: f64,
    /// Seconds evaluating the fit at every sample (the interpolation check).
    pub check_s: f64,
    /// Factorisation rate, `n³/3` flops (n the factored size) over `factor_s`, in GFLOP/s.
    pub factor_gflops: f64,
    /// The solver that produced the solution (after any fallback).
    pub solver: Option<DenseSolver>,
    /// Largest `|f(xᵢ)|` divided by the bounding-box diagonal.
    pub max_value_residual: f64,
    /// Largest `|∇f(xᵢ) − nᵢ| / |nᵢ|`.
    pub max_normal_residual: f64,
}

impl FitStats {
    /// Total seconds.
    pub fn total_s(&self) -> f64 {
        self.assemble_s + self.factor_s + self.solve_s + self.check_s
    }
}

pub(crate) fn check_input(pts: &OrientedPoints) -> Result<(), HrbfError> {
    pts.check_lengths()?;
    if pts.len() < 4 {
        return Err(HrbfError::TooFewPoints { got: pts.len(), need: 4 });
    }
    for (i, (p, n)) in pts.points.iter().zip(&pts.normals).enumerate() {
        if !p.is_finite() || !n.is_finite() {
            return Err(HrbfError::Invalid(format!("sample {i}: non-finite position or normal (clean the set first)")));
        }
    }
    Ok(())
}

/// Fits the exact triharmonic HRBF to all samples (see the module docs). Returns the surface
/// and its timing breakdown. Pass cleaned samples (see [`crate::clean`]).
pub fn fit_dense(pts: &OrientedPoints, cfg: &DenseConfig) -> Result<(Hrbf, FitStats), HrbfError> {
    check_input(pts)?;
    let bb = pts.bounds();
    let centre = bb.center();
    let scale = (0.5 * bb.diagonal()).max(1e-300);
    let par = if cfg.parallel { Par::rayon(0) } else { Par::Seq };
    let ys: Vec<DVec3> = pts.points.iter().map(|p| (*p - centre) / scale).collect();
    let (coef, mut stats) = solve_system(&ys, &pts.normals, par, cfg.solver)?;
    let n = ys.len();
    let poly = [coef[4 * n], coef[4 * n + 1], coef[4 * n + 2], coef[4 * n + 3]];
    let bounds = bb.expand(cfg.bounds_pad * bb.diagonal());
    let h = Hrbf::from_parts(centre, scale, &ys, &coef, poly, bounds);
    let t = Instant::now();
    let (ev, en) = interpolation_residual(&h, pts, cfg.parallel);
    stats.check_s = t.elapsed().as_secs_f64();
    stats.max_value_residual = ev / bb.diagonal().max(1e-300);
    stats.max_normal_residual = en;
    accept(&stats, cfg.max_residual)?;
    Ok((h, stats))
}

pub(crate) fn accept(stats: &FitStats, tol: f64) -> Result<(), HrbfError> {
    let (ev, en) = (stats.max_value_residual, stats.max_normal_residual);
    if !(ev <= tol) || !(en <= tol) {
        return Err(HrbfError::Singular {
            samples: stats.samples,
            detail: format!(
                "the solution does not interpolate: max |f(x_i)|/size = {ev:.3e}, max |grad f(x_i) - n_i| = {en:.3e} (limit {tol:.1e})"
            ),
        });
    }
    Ok(())
}

/// Largest `|f(xᵢ)|` (world units) and `|∇f(xᵢ) − nᵢ|/|nᵢ|` over the samples; NaN-propagating.
pub(crate) fn interpolation_residual(h: &Hrbf, pts: &OrientedPoints, parallel: bool) -> (f64, f64) {
    use nib_field::Field;
    let one = |i: usize| {
        let j = h.jet(pts.points[i]);
        let en = (j.grad() - pts.normals[i]).length() / pts.normals[i].length().max(1e-300);
        (j.v.abs(), en)
    };
    // NaN must win the reduction so that a broken solve is never accepted.
    let worst = |a: (f64, f64), b: (f64, f64)| {
        let m = |x: f64, y: f64| if x.is_nan() || y.is_nan() { f64::NAN } else { x.max(y) };
        (m(a.0, b.0), m(a.1, b.1))
    };
    if parallel {
        // Fixed chunks reduced in order: the same answer on every run.
        let parts: Vec<(f64, f64)> = (0..pts.len())
            .collect::<Vec<_>>()
            .par_chunks(256)
            .map(|c| c.iter().map(|&i| one(i)).fold((0.0, 0.0), worst))
            .collect();
        parts.into_iter().fold((0.0, 0.0), worst)
    } else {
        (0..pts.len()).map(one).fold((0.0, 0.0), worst)
    }
}

/// Solves with `solver`, falling back from Cholesky to LBLᵀ when the reduced matrix is not
/// numerically positive definite.
pub(crate) fn solve_system(
    ys: &[DVec3],
    normals: &[DVec3],
    par: Par,
    solver: DenseSolver,
) -> Result<(Vec<f64>, FitStats), HrbfError> {
    if solver == DenseSolver::NullSpaceCholesky {
        if let Some(r) = solve_nullspace(ys, normals, par)? {
            return Ok(r);
        }
    }
    let mut r = solve_hermite(ys, normals, par)?;
    r.1.solver = Some(DenseSolver::Lblt);
    Ok(r)
}

/// Column-major Hermite matrix `A` (4N × 4N) written into the top-left of a `dim × dim`
/// buffer, one parallel task per sample's four columns.
fn assemble(ys: &[DVec3], dim: usize, par: Par) -> Vec<f64> {
    let n = ys.len();
    let mut a = vec![0.0f64; dim * dim];
    let fill = |jb: usize, cols: &mut [f64]| {
        if jb >= n {
            return;
        }
        let xj = ys[jb];
        for (i, xi) in ys.iter().enumerate() {
            let b = triharmonic_block(*xi - xj);
            for c in 0..4 {
                for r in 0..4 {
                    cols[c * dim + 4 * i + r] = b[r][c];
                }
            }
        }
    };
    if matches!(par, Par::Seq) {
        a.chunks_mut(4 * dim).enumerate().for_each(|(jb, c)| fill(jb, c));
    } else {
        a.par_chunks_mut(4 * dim).enumerate().for_each(|(jb, c)| fill(jb, c));
    }
    a
}

/// One Householder reflector `I − τ v vᵀ` (v zero above its start index).
struct Reflector {
    v: Vec<f64>,
    tau: f64,
}

impl Reflector {
    fn apply(&self, x: &mut [f64]) {
        let s: f64 = self.v.iter().zip(x.iter()).map(|(a, b)| a * b).sum::<f64>() * self.tau;
        for (xi, vi) in x.iter_mut().zip(&self.v) {
            *xi -= s * vi;
        }
    }
}

/// The null-space solve (see [`DenseSolver::NullSpaceCholesky`]); `Ok(None)` when Cholesky
/// fails and the caller should fall back.
fn solve_nullspace(ys: &[DVec3], normals: &[DVec3], par: Par) -> Result<Option<(Vec<f64>, FitStats)>, HrbfError> {
    let n = ys.len();
    let m = 4 * n;
    let mut stats =
        FitStats { samples: n, unknowns: m + 4, solver: Some(DenseSolver::NullSpaceCholesky), ..Default::default() };
    let t = Instant::now();
    let mut a = assemble(ys, m, par);
    let mut r = vec![0.0f64; m];
    for (i, nn) in normals.iter().enumerate() {
        r[4 * i + 1] = nn.x;
        r[4 * i + 2] = nn.y;
        r[4 * i + 3] = nn.z;
    }
    // P (m × 4), rows [1 xᵢᵀ] and [0 e_k].
    let mut p = vec![[0.0f64; 4]; m];
    for (i, y) in ys.iter().enumerate() {
        p[4 * i] = [1.0, y.x, y.y, y.z];
        for k in 0..3 {
            p[4 * i + 1 + k][k + 1] = 1.0;
        }
    }
    // Householder QR of P.
    let mut refl = Vec::with_capacity(4);
    let mut rr = [[0.0f64; 4]; 4];
    for k in 0..4 {
        let norm = (k..m).map(|i| p[i][k] * p[i][k]).sum::<f64>().sqrt();
        let alpha = if p[k][k] >= 0.0 { -norm } else { norm };
        let mut v = vec![0.0; m];
        for i in k..m {
            v[i] = p[i][k];
        }
        v[k] -= alpha;
        let vv: f64 = v.iter().map(|x| x * x).sum();
        let tau = if vv > 0.0 { 2.0 / vv } else { 0.0 };
        for c in k..4 {
            let s = tau * (k..m).map(|i| v[i] * p[i][c]).sum::<f64>();
            for i in k..m {
                p[i][c] -= s * v[i];
            }
        }
        for c in k..4 {
            rr[k][c] = p[k][c];
        }
        refl.push(Reflector { v, tau });
    }
    // QᵀAQ in one read pass and one update pass (compact WY: Q = I − V T Vᵀ, Schreiber–Van
    // Loan), instead of four memory-bound passes per reflector.
    let mut tt = [[0.0f64; 4]; 4];
    for j in 0..4 {
        tt[j][j] = refl[j].tau;
        // T[0..j, j] = −τⱼ T[0..j, 0..j] (V[:, 0..j]ᵀ vⱼ).
        let vtv: Vec<f64> = (0..j).map(|i| refl[i].v.iter().zip(&refl[j].v).map(|(x, y)| x * y).sum()).collect();
        for i in 0..j {
            tt[i][j] = -refl[j].tau * (i..j).map(|l| tt[i][l] * vtv[l]).sum::<f64>();
        }
    }
    let vrow: Vec<[f64; 4]> = (0..m).map(|i| [refl[0].v[i], refl[1].v[i], refl[2].v[i], refl[3].v[i]]).collect();
    // W = A V (A symmetric: row i of A is column i).
    let wrow = |i: usize| -> [f64; 4] {
        let mut w = [0.0; 4];
        for (x, v) in a[i * m..(i + 1) * m].iter().zip(&vrow) {
            for k in 0..4 {
                w[k] += x * v[k];
            }
        }
        w
    };
    let w: Vec<[f64; 4]> =
        if matches!(par, Par::Seq) { (0..m).map(wrow).collect() } else { (0..m).into_par_iter().map(wrow).collect() };
    // X = W T, M = Tᵀ (Vᵀ W) T, Y = X − ½ V M; then QᵀAQ = A − Y Vᵀ − V Yᵀ.
    let mul4 = |x: &[f64; 4], t: &[[f64; 4]; 4]| -> [f64; 4] {
        let mut o = [0.0; 4];
        for c in 0..4 {
            o[c] = (0..4).map(|k| x[k] * t[k][c]).sum();
        }
        o
    };
    let mut vtw = [[0.0f64; 4]; 4];
    for (v, wi) in vrow.iter().zip(&w) {
        for r in 0..4 {
            for c in 0..4 {
                vtw[r][c] += v[r] * wi[c];
            }
        }
    }
    let mut mm = [[0.0f64; 4]; 4];
    for r in 0..4 {
        for c in 0..4 {
            mm[r][c] = (0..4).map(|i| (0..4).map(|j| tt[i][r] * vtw[i][j] * tt[j][c]).sum::<f64>()).sum();
        }
    }
    let y: Vec<[f64; 4]> = vrow
        .iter()
        .zip(&w)
        .map(|(v, wi)| {
            let x = mul4(wi, &tt);
            let vm = mul4(v, &mm);
            [x[0] - 0.5 * vm[0], x[1] - 0.5 * vm[1], x[2] - 0.5 * vm[2], x[3] - 0.5 * vm[3]]
        })
        .collect();
    let upd = |(j, col): (usize, &mut [f64])| {
        let (yj, vj) = (y[j], vrow[j]);
        for ((c, vi), yi) in col.iter_mut().zip(&vrow).zip(&y) {
            *c -= (yi[0] * vj[0] + yi[1] * vj[1] + yi[2] * vj[2] + yi[3] * vj[3])
                + (vi[0] * yj[0] + vi[1] * yj[1] + vi[2] * yj[2] + vi[3] * yj[3]);
        }
    };
    if matches!(par, Par::Seq) {
        a.chunks_mut(m).enumerate().for_each(upd);
    } else {
        a.par_chunks_mut(m).enumerate().for_each(upd);
    }
    for h in &refl {
        h.apply(&mut r);
    }
    stats.assemble_s = t.elapsed().as_secs_f64();

    let t = Instant::now();
    use faer::linalg::cholesky::llt;
    let k = m - 4;
    let req = llt::factor::cholesky_in_place_scratch::<f64>(k, par, Default::default())
        .or(llt::solve::solve_in_place_scratch::<f64>(k, 1, par));
    let mut mem = MemBuffer::new(req);
    let mut full = MatMut::from_column_major_slice_mut(&mut a, m, m);
    let mut b = full.as_mut().submatrix_mut(4, 4, k, k);
    let ok = llt::factor::cholesky_in_place(
        b.as_mut(),
        Default::default(),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    );
    stats.factor_s = t.elapsed().as_secs_f64();
    stats.factor_gflops = (k as f64).powi(3) / 3.0 / stats.factor_s.max(1e-12) / 1e9;
    if ok.is_err() {
        return Ok(None);
    }
    let t = Instant::now();
    let mut z = r[4..].to_vec();
    llt::solve::solve_in_place_with_conj(
        b.as_ref(),
        Conj::No,
        MatMut::from_column_major_slice_mut(&mut z, k, 1),
        par,
        MemStack::new(&mut mem),
    );
    // R p = (Qᵀr)₁ − (QᵀAQ)₁₂ z.
    let mut tp = [0.0f64; 4];
    for (row, t) in tp.iter_mut().enumerate() {
        *t = r[row] - (0..k).map(|j| full[(row, 4 + j)] * z[j]).sum::<f64>();
    }
    let mut poly = [0.0f64; 4];
    for row in (0..4).rev() {
        let s: f64 = (row + 1..4).map(|c| rr[row][c] * poly[c]).sum();
        poly[row] = (tp[row] - s) / rr[row][row];
    }
    // c = Q [0; z].
    let mut c = vec![0.0f64; m];
    c[4..].copy_from_slice(&z);
    for h in refl.iter().rev() {
        h.apply(&mut c);
    }
    c.extend_from_slice(&poly);
    stats.solve_s = t.elapsed().as_secs_f64();
    if c.iter().any(|v| !v.is_finite()) {
        return Err(HrbfError::Singular {
            samples: n,
            detail: "the factorisation produced non-finite coefficients".into(),
        });
    }
    Ok(Some((c, stats)))
}

/// Assembles and solves the Hermite system for normalised points `ys`; returns the 4N + 4
/// coefficients `[α₀, β₀, …, b, a]` and the timings (no residual check).
pub(crate) fn solve_hermite(ys: &[DVec3], normals: &[DVec3], par: Par) -> Result<(Vec<f64>, FitStats), HrbfError> {
    let n = ys.len();
    let dim = 4 * n + 4;
    let mut stats = FitStats { samples: n, unknowns: dim, ..Default::default() };
    let t = Instant::now();
    let mut a = vec![0.0f64; dim * dim];
    let fill = |jb: usize, cols: &mut [f64]| {
        // `cols` holds columns 4jb..4jb+4, each of length `dim` (column-major).
        if jb < n {
            let xj = ys[jb];
            for (i, xi) in ys.iter().enumerate() {
                let b = triharmonic_block(*xi - xj);
                for c in 0..4 {
                    let col = &mut cols[c * dim..(c + 1) * dim];
                    for r in 0..4 {
                        col[4 * i + r] = b[r][c];
                    }
                }
            }
            // Side-condition rows: Pⱼᵀ = [1 0; xⱼ I].
            let base = 4 * n;
            cols[base] = 1.0;
            cols[base + 1] = xj.x;
            cols[base + 2] = xj.y;
            cols[base + 3] = xj.z;
            for l in 0..3 {
                cols[(l + 1) * dim + base + 1 + l] = 1.0;
            }
        } else {
            // Polynomial columns: P = [1 xᵢᵀ; 0 I] stacked over the samples.
            for i in 0..n {
                cols[4 * i] = 1.0;
                let xi = [ys[i].x, ys[i].y, ys[i].z];
                for m in 0..3 {
                    cols[(m + 1) * dim + 4 * i] = xi[m];
                    cols[(m + 1) * dim + 4 * i + 1 + m] = 1.0;
                }
            }
        }
    };
    if matches!(par, Par::Seq) {
        a.chunks_mut(4 * dim).enumerate().for_each(|(jb, c)| fill(jb, c));
    } else {
        a.par_chunks_mut(4 * dim).enumerate().for_each(|(jb, c)| fill(jb, c));
    }
    let mut rhs = vec![0.0f64; dim];
    for (i, nn) in normals.iter().enumerate() {
        rhs[4 * i + 1] = nn.x;
        rhs[4 * i + 2] = nn.y;
        rhs[4 * i + 3] = nn.z;
    }
    stats.assemble_s = t.elapsed().as_secs_f64();

    let t = Instant::now();
    use faer::linalg::cholesky::lblt;
    let mut subdiag = faer::diag::Diag::<f64>::zeros(dim);
    let mut perm = vec![0usize; dim];
    let mut perm_inv = vec![0usize; dim];
    let req = lblt::factor::cholesky_in_place_scratch::<usize, f64>(dim, par, Default::default())
        .or(lblt::solve::solve_in_place_scratch::<usize, f64>(dim, 1, par));
    let mut mem = MemBuffer::new(req);
    let stack = MemStack::new(&mut mem);
    let mut mat = MatMut::from_column_major_slice_mut(&mut a, dim, dim);
    let (_, p) = lblt::factor::cholesky_in_place(
        mat.as_mut(),
        subdiag.as_mut(),
        &mut perm,
        &mut perm_inv,
        par,
        stack,
        Default::default(),
    );
    stats.factor_s = t.elapsed().as_secs_f64();
    stats.factor_gflops = (dim as f64).powi(3) / 3.0 / stats.factor_s.max(1e-12) / 1e9;

    let t = Instant::now();
    let mut diag = faer::diag::Diag::<f64>::zeros(dim);
    for i in 0..dim {
        diag[i] = mat[(i, i)];
    }
    {
        let rhs_mat = MatMut::from_column_major_slice_mut(&mut rhs, dim, 1);
        let stack = MemStack::new(&mut mem);
        lblt::solve::solve_in_place_with_conj(
            mat.as_ref(),
            diag.as_ref(),
            subdiag.as_ref(),
            Conj::No,
            p,
            rhs_mat,
            par,
            stack,
        );
    }
    stats.solve_s = t.elapsed().as_secs_f64();
    if rhs.iter().any(|v| !v.is_finite()) {
        return Err(HrbfError::Singular {
            samples: n,
            detail: "the factorisation produced non-finite coefficients".into(),
        });
    }
    Ok((rhs, stats))
}

/// The model size (bounding-box diagonal) of a sample set, which tolerances scale with.
pub fn model_size(pts: &OrientedPoints) -> f64 {
    Aabb::of_points(pts.points.iter().copied()).diagonal()
}
