//! One entry point for callers (scene loader, CLI, `nib bench`): clean, pick a fit method,
//! fit, and return one [`Field`] with a report of everything that happened.

use crate::clean::{clean, CleanConfig, CleanReport};
use crate::fit::{fit_dense, DenseConfig, FitStats};
use crate::hrbf::Hrbf;
use crate::input::OrientedPoints;
use crate::pou::{fit_pou, PouConfig, PouHrbf, PouStats};
use crate::wendland::{fit_wendland, WendlandConfig, WendlandHrbf, WendlandStats};
use crate::HrbfError;
use glam::DVec3;
use nib_field::{Aabb, Field, Inside, Jet};
use std::time::Instant;

/// Which fit to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Dense up to [`HrbfConfig::auto_dense_max`] samples, partition of unity above.
    Auto,
    /// The exact triharmonic fit of [VB10] Appendix A (O(N³)).
    Dense,
    /// Partition of unity of local triharmonic fits (O(N)).
    Pou,
    /// Compact Wendland kernel with a sparse solver.
    Wendland,
}

/// Everything [`build`] needs; `Default` gives the automatic choice.
#[derive(Clone, Debug)]
pub struct HrbfConfig {
    /// Which fit.
    pub method: Method,
    /// Sample counts up to this use the dense fit under [`Method::Auto`].
    pub auto_dense_max: usize,
    /// Cleaning.
    pub clean: CleanConfig,
    /// Dense-fit parameters.
    pub dense: DenseConfig,
    /// Partition-of-unity parameters.
    pub pou: PouConfig,
    /// Wendland parameters.
    pub wendland: WendlandConfig,
}

impl Default for HrbfConfig {
    fn default() -> Self {
        HrbfConfig {
            method: Method::Auto,
            auto_dense_max: 1024,
            clean: CleanConfig::default(),
            dense: DenseConfig::default(),
            pou: PouConfig::default(),
            wendland: WendlandConfig::default(),
        }
    }
}

/// What [`build`] did.
#[derive(Clone, Debug)]
pub struct BuildReport {
    /// The cleaning report (print its warnings).
    pub clean: CleanReport,
    /// The method that ran (never `Auto`).
    pub method: Method,
    /// Samples fitted.
    pub samples: usize,
    /// Seconds cleaning.
    pub clean_s: f64,
    /// Seconds fitting.
    pub fit_s: f64,
    /// Dense-fit details, when that ran.
    pub dense: Option<FitStats>,
    /// Partition-of-unity details, when that ran.
    pub pou: Option<PouStats>,
    /// Wendland details, when that ran.
    pub wendland: Option<WendlandStats>,
}

impl BuildReport {
    /// Largest interpolation residuals `(|f(xᵢ)|/size, |∇f(xᵢ) − nᵢ|)` of the fit.
    pub fn residuals(&self) -> (f64, f64) {
        if let Some(s) = &self.dense {
            (s.max_value_residual, s.max_normal_residual)
        } else if let Some(s) = &self.pou {
            (s.max_value_residual, s.max_normal_residual)
        } else if let Some(s) = &self.wendland {
            (s.max_value_residual, s.max_normal_residual)
        } else {
            (0.0, 0.0)
        }
    }
}

/// A fitted HRBF surface of any method (enum dispatch, no boxing).
#[derive(Debug)]
pub enum HrbfSurface {
    /// Dense triharmonic.
    Dense(Hrbf),
    /// Partition of unity.
    Pou(PouHrbf),
    /// Wendland.
    Wendland(WendlandHrbf),
}

/// Cleans `pts` and fits them with the configured method.
pub fn build(pts: &OrientedPoints, cfg: &HrbfConfig) -> Result<(HrbfSurface, BuildReport), HrbfError> {
    let t = Instant::now();
    let (pts, crep) = clean(pts, &cfg.clean)?;
    let clean_s = t.elapsed().as_secs_f64();
    let method = match cfg.method {
        Method::Auto if pts.len() <= cfg.auto_dense_max => Method::Dense,
        Method::Auto => Method::Pou,
        m => m,
    };
    let mut rep = BuildReport {
        clean: crep,
        method,
        samples: pts.len(),
        clean_s,
        fit_s: 0.0,
        dense: None,
        pou: None,
        wendland: None,
    };
    let t = Instant::now();
    let s = match method {
        Method::Dense | Method::Auto => {
            let (f, st) = fit_dense(&pts, &cfg.dense)?;
            rep.dense = Some(st);
            HrbfSurface::Dense(f)
        }
        Method::Pou => {
            let (f, st) = fit_pou(&pts, &cfg.pou)?;
            rep.pou = Some(st);
            HrbfSurface::Pou(f)
        }
        Method::Wendland => {
            let (f, st) = fit_wendland(&pts, &cfg.wendland)?;
            rep.wendland = Some(st);
            HrbfSurface::Wendland(f)
        }
    };
    rep.fit_s = t.elapsed().as_secs_f64();
    Ok((s, rep))
}

impl HrbfSurface {
    fn f(&self) -> &dyn Field {
        match self {
            HrbfSurface::Dense(f) => f,
            HrbfSurface::Pou(f) => f,
            HrbfSurface::Wendland(f) => f,
        }
    }
}

impl Field for HrbfSurface {
    fn value(&self, p: DVec3) -> f64 {
        self.f().value(p)
    }
    fn jet(&self, p: DVec3) -> Jet {
        self.f().jet(p)
    }
    fn bounds(&self) -> Aabb {
        self.f().bounds()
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
    fn values(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
        self.f().values(xs, ys, zs, out)
    }
    fn jets(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [Jet]) {
        self.f().jets(xs, ys, zs, out)
    }
}

/// Evaluation throughput of a field, for `nib bench`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalRate {
    /// Points evaluated per call.
    pub points: usize,
    /// Values per second through [`Field::values`].
    pub values_per_s: f64,
    /// Jets per second through [`Field::jets`].
    pub jets_per_s: f64,
}

/// Times batch evaluation at `points` seeded random points near the samples (offsets up to
/// 1% of the model size), repeated until at least `min_s` seconds have passed.
pub fn eval_rate(f: &dyn Field, samples: &OrientedPoints, points: usize, seed: u64, min_s: f64) -> EvalRate {
    let mut rng = fastrand::Rng::with_seed(seed);
    let size = samples.bounds().diagonal();
    let (mut xs, mut ys, mut zs) = (vec![0.0; points], vec![0.0; points], vec![0.0; points]);
    for i in 0..points {
        let s = if samples.is_empty() { DVec3::ZERO } else { samples.points[rng.usize(..samples.len())] };
        let p = s + 0.01 * size * DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5);
        (xs[i], ys[i], zs[i]) = (p.x, p.y, p.z);
    }
    let mut out = vec![0.0; points];
    let mut jets = vec![Jet::default(); points];
    let mut time = |jet: bool| {
        let t = Instant::now();
        let mut reps = 0usize;
        // Capped so that a very slow field still returns.
        while reps < 1_000_000 {
            if jet {
                f.jets(&xs, &ys, &zs, &mut jets);
            } else {
                f.values(&xs, &ys, &zs, &mut out);
            }
            reps += 1;
            if t.elapsed().as_secs_f64() >= min_s {
                break;
            }
        }
        (reps * points) as f64 / t.elapsed().as_secs_f64().max(1e-12)
    };
    let values_per_s = time(false);
    let jets_per_s = time(true);
    EvalRate { points, values_per_s, jets_per_s }
}
