//! HRBF with the compactly supported Wendland kernel and a sparse solver ([VB10] §7 lists
//! `φ(r) = (1 − r/ρ)⁴₊ (4r/ρ + 1)` among the HRBF kernels: compact support, sparse system).
//!
//! Without a polynomial the Hermite system `[φ, −∇φᵀ; ∇φ, −Hφ](xᵢ − xⱼ)` is symmetric positive
//! definite (φ is positive definite in R³ and C², so its native space holds first
//! derivatives), and sparse: only pairs closer than ρ interact. It is factored by faer's
//! sparse Cholesky (with its fill-reducing ordering).
//!
//! A compact field is zero away from the samples, so on its own it would put "surface"
//! everywhere far away. The fit therefore interpolates the *residual* of a coarse global
//! triharmonic fit `f₀` (a seeded subset of `base_samples` samples):
//! `f = f₀ + Σⱼ αⱼ φ(x − xⱼ) − ⟨βⱼ, ∇φ(x − xⱼ)⟩`, with `f(xᵢ) = 0`, `∇f(xᵢ) = nᵢ`.
//! `f₀` fixes the sign away from the surface; the compact part makes the fit exact.
//!
//! Guarantees: interpolation checked at every sample (as for the dense fit); a matrix that is
//! not numerically positive definite is an [`HrbfError::Singular`]. Not guaranteed: fill-in,
//! and so time and memory, grows quickly with ρ; the surface between samples is only as
//! good as ρ is large relative to the spacing (the default reaches about 40 neighbours).
//! For large sets [`crate::pou`] is the faster and more accurate choice.

use crate::fit::{accept, check_input, fit_dense, DenseConfig, FitStats};
use crate::grid::Grid;
use crate::hrbf::Hrbf;
use crate::input::OrientedPoints;
use crate::kernel::{wendland_jet, wendland_jet3};
use crate::HrbfError;
use faer::prelude::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{MatMut, Side};
use glam::{DMat3, DVec3};
use nib_field::{Aabb, Field, Inside, Jet};
use rayon::prelude::*;
use std::time::Instant;

/// Wendland-fit parameters.
#[derive(Clone, Debug)]
pub struct WendlandConfig {
    /// Support radius ρ in units of the mean sample spacing (`√(area / N)` over the box).
    pub support: f64,
    /// Samples in the coarse triharmonic base fit.
    pub base_samples: usize,
    /// Seed choosing the base samples.
    pub seed: u64,
    /// Largest accepted interpolation residual (as [`DenseConfig::max_residual`]).
    pub max_residual: f64,
    /// Padding of [`Field::bounds`], relative to the diagonal.
    pub pad: f64,
}

impl Default for WendlandConfig {
    fn default() -> Self {
        WendlandConfig { support: 4.0, base_samples: 256, seed: 0x5eed, max_residual: 1e-6, pad: 0.1 }
    }
}

/// Size and timing of a Wendland fit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WendlandStats {
    /// Samples fitted.
    pub samples: usize,
    /// Support radius in world units.
    pub support: f64,
    /// Stored entries of the lower triangle.
    pub nonzeros: usize,
    /// Seconds in the base fit.
    pub base_s: f64,
    /// Seconds assembling.
    pub assemble_s: f64,
    /// Seconds in the sparse Cholesky (symbolic and numeric) and solve.
    pub factor_s: f64,
    /// Largest `|f(xᵢ)|` over the model size.
    pub max_value_residual: f64,
    /// Largest `|∇f(xᵢ) − nᵢ|/|nᵢ|`.
    pub max_normal_residual: f64,
}

/// A Wendland HRBF on top of a coarse triharmonic base (see the module docs).
pub struct WendlandHrbf {
    base: Hrbf,
    centre: DVec3,
    scale: f64,
    rho: f64,
    ys: Vec<DVec3>,
    coef: Vec<[f64; 4]>,
    grid: Grid,
    bounds: Aabb,
}

impl std::fmt::Debug for WendlandHrbf {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WendlandHrbf").field("samples", &self.ys.len()).field("rho", &(self.rho * self.scale)).finish()
    }
}

/// Fits a Wendland HRBF to cleaned samples.
pub fn fit_wendland(pts: &OrientedPoints, cfg: &WendlandConfig) -> Result<(WendlandHrbf, WendlandStats), HrbfError> {
    check_input(pts)?;
    let n = pts.len();
    let bb = pts.bounds();
    let diag = bb.diagonal().max(1e-300);
    let mut st = WendlandStats { samples: n, ..Default::default() };

    let t = Instant::now();
    let mut idx: Vec<usize> = (0..n).collect();
    fastrand::Rng::with_seed(cfg.seed).shuffle(&mut idx);
    idx.truncate(cfg.base_samples.max(4).min(n));
    idx.sort_unstable();
    let dcfg = DenseConfig { max_residual: cfg.max_residual, bounds_pad: cfg.pad, ..Default::default() };
    let (base, _) = fit_dense(&pts.select(&idx), &dcfg)?;
    st.base_s = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let centre = bb.center();
    let scale = 0.5 * diag;
    let ys: Vec<DVec3> = pts.points.iter().map(|p| (*p - centre) / scale).collect();
    let s = bb.size() / scale;
    let area = 2.0 * (s.x * s.y + s.y * s.z + s.z * s.x);
    let rho = cfg.support * (area / n as f64).sqrt();
    st.support = rho * scale;
    let grid = Grid::new(&ys, rho, 4 * n);
    // Lower-triangle triplets, one column block per sample, built in parallel in fixed chunks.
    let blocks: Vec<Vec<Triplet<usize, usize, f64>>> = (0..n)
        .into_par_iter()
        .map(|j| {
            let mut near = Vec::new();
            grid.within(&ys, ys[j], rho, &mut near);
            let mut out = Vec::with_capacity(16 * near.len());
            for &i in near.iter().filter(|&&i| i >= j) {
                let (v, g, h) = wendland_jet(ys[i] - ys[j], rho);
                let b = hermite_block(v, g, h);
                for c in 0..4 {
                    for r in 0..4 {
                        let (row, col) = (4 * i + r, 4 * j + c);
                        if row >= col {
                            out.push(Triplet::new(row, col, b[r][c]));
                        }
                    }
                }
            }
            out
        })
        .collect();
    let trip: Vec<Triplet<usize, usize, f64>> = blocks.into_iter().flatten().collect();
    st.nonzeros = trip.len();
    let a = SparseColMat::<usize, f64>::try_new_from_triplets(4 * n, 4 * n, &trip)
        .map_err(|e| HrbfError::Singular { samples: n, detail: format!("sparse matrix: {e:?}") })?;
    drop(trip);
    // Right-hand side: what the base leaves to interpolate.
    let mut rhs = vec![0.0; 4 * n];
    for i in 0..n {
        let j = base.jet(pts.points[i]);
        // The compact part lives in normalised coordinates: f_c(x) = s g((x − c)/s).
        rhs[4 * i] = -j.v / scale;
        let g = pts.normals[i] - j.grad();
        rhs[4 * i + 1] = g.x;
        rhs[4 * i + 2] = g.y;
        rhs[4 * i + 3] = g.z;
    }
    st.assemble_s = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let llt = a.sp_cholesky(Side::Lower).map_err(|e| HrbfError::Singular {
        samples: n,
        detail: format!("sparse Cholesky failed ({e:?}): the Wendland system is not numerically positive definite"),
    })?;
    llt.solve_in_place(MatMut::from_column_major_slice_mut(&mut rhs, 4 * n, 1));
    st.factor_s = t.elapsed().as_secs_f64();
    if rhs.iter().any(|v| !v.is_finite()) {
        return Err(HrbfError::Singular { samples: n, detail: "non-finite coefficients".into() });
    }
    let coef = rhs.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
    let f = WendlandHrbf { base, centre, scale, rho, ys, coef, grid, bounds: bb.expand(cfg.pad * diag) };
    let (mut ev, mut en) = (0.0f64, 0.0f64);
    for i in 0..n {
        let j = f.jet(pts.points[i]);
        let e = (j.grad() - pts.normals[i]).length() / pts.normals[i].length();
        if !j.v.is_finite() || !e.is_finite() {
            (ev, en) = (f64::NAN, f64::NAN);
            break;
        }
        ev = ev.max(j.v.abs());
        en = en.max(e);
    }
    st.max_value_residual = ev / diag;
    st.max_normal_residual = en;
    let fs = FitStats {
        samples: n,
        max_value_residual: st.max_value_residual,
        max_normal_residual: en,
        ..Default::default()
    };
    accept(&fs, cfg.max_residual)?;
    Ok((f, st))
}

/// `[φ, −∇φᵀ; ∇φ, −Hφ]`, row-major.
fn hermite_block(v: f64, g: DVec3, h: DMat3) -> [[f64; 4]; 4] {
    let mut b = [[0.0; 4]; 4];
    b[0][0] = v;
    for k in 0..3 {
        b[0][k + 1] = -g[k];
        b[k + 1][0] = g[k];
        for l in 0..3 {
            b[k + 1][l + 1] = -h.col(l)[k];
        }
    }
    b
}

impl WendlandHrbf {
    /// The support radius ρ in world units.
    pub fn support(&self) -> f64 {
        self.rho * self.scale
    }
    /// The coarse base fit.
    pub fn base(&self) -> &Hrbf {
        &self.base
    }
}

impl Field for WendlandHrbf {
    fn value(&self, p: DVec3) -> f64 {
        let y = (p - self.centre) / self.scale;
        let mut acc = 0.0;
        let rho2 = self.rho * self.rho;
        self.grid.for_each_near(y, self.rho, |j| {
            let d = y - self.ys[j];
            if d.length_squared() < rho2 {
                let (v, g, _) = wendland_jet(d, self.rho);
                let c = &self.coef[j];
                acc += c[0] * v - (c[1] * g.x + c[2] * g.y + c[3] * g.z);
            }
        });
        self.base.value(p) + self.scale * acc
    }

    fn jet(&self, p: DVec3) -> Jet {
        let y = (p - self.centre) / self.scale;
        let (mut v, mut g, mut h) = (0.0, DVec3::ZERO, DMat3::ZERO);
        let rho2 = self.rho * self.rho;
        self.grid.for_each_near(y, self.rho, |j| {
            let d = y - self.ys[j];
            if d.length_squared() < rho2 {
                let c = &self.coef[j];
                let beta = DVec3::new(c[1], c[2], c[3]);
                let (pv, pg, ph, t3) = wendland_jet3(d, self.rho, beta);
                v += c[0] * pv - beta.dot(pg);
                g += c[0] * pg - ph * beta;
                h += c[0] * ph - t3;
            }
        });
        let b = self.base.jet(p);
        let is = 1.0 / self.scale;
        Jet {
            v: b.v + self.scale * v,
            g: [b.g[0] + g.x, b.g[1] + g.y, b.g[2] + g.z],
            h: [
                b.h[0] + h.x_axis.x * is,
                b.h[1] + h.y_axis.x * is,
                b.h[2] + h.z_axis.x * is,
                b.h[3] + h.y_axis.y * is,
                b.h[4] + h.z_axis.y * is,
                b.h[5] + h.z_axis.z * is,
            ],
        }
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
