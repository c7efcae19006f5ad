//! HRBF implicit surfaces ([VB10] §7 and Appendix A, after Macêdo et al. 2011).
//!
//! An oriented point set (points `xᵢ` with outward normals `nᵢ`) becomes a scalar field `f` with
//! `f(xᵢ) = 0` and `∇f(xᵢ) = nᵢ`, negative inside, that the drawing pipeline uses through
//! [`nib_field::Field`] with exact gradients and Hessians.
//!
//! The tour, in the order data flows:
//! - [`input`]: oriented points from `.pwn`, XYZ text and PLY bytes, or sampled from a triangle
//!   mesh (uniform by area, or blue noise by sample elimination);
//! - [`clean`]: merge near-duplicates, drop bad normals, detect (and optionally fix)
//!   inconsistent orientation, with a [`clean::CleanReport`] to print as warnings;
//! - [`fit`]: the dense triharmonic fit (ψ = |x|³, degree-1 polynomial, the symmetric indefinite
//!   system of size 4N + 4, by faer's Bunch–Kaufman LBLᵀ or by the null-space method with
//!   Cholesky), with a timing breakdown and GFLOP/s;
//! - [`hrbf`]: the fitted [`Hrbf`], a `Field` with batched SoA evaluation;
//! - [`pou`]: a partition of unity over an octree of local fits ([`PouHrbf`]) for large sets;
//! - [`wendland`]: the compactly supported Wendland kernel with a sparse Cholesky solve;
//! - [`surface`]: [`build`] runs cleaning and the chosen fit and returns one [`HrbfSurface`]
//!   with a [`BuildReport`]; [`eval_rate`] times batch evaluation for `nib bench`.
//!
//! ```
//! use nib_hrbf::{fit::{fit_dense, DenseConfig}, input::OrientedPoints};
//! use nib_field::{Field, glam::DVec3};
//! // [VB10] Table 1's sphere: the six axis points with outward normals.
//! let axes = [DVec3::X, -DVec3::X, DVec3::Y, -DVec3::Y, DVec3::Z, -DVec3::Z];
//! let pts = OrientedPoints { points: axes.to_vec(), normals: axes.to_vec() };
//! let (f, _stats) = fit_dense(&pts, &DenseConfig::default()).unwrap();
//! assert!(f.value(DVec3::X).abs() < 1e-9);
//! assert!(f.value(DVec3::ZERO) < 0.0); // negative inside
//! ```
#![warn(missing_docs)]
// `!(x > eps)` is deliberate: unlike `x <= eps` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Block-matrix code indexes several arrays with the same (row, column) numbers, as the math does.
#![allow(clippy::needless_range_loop)]

pub mod clean;
pub mod fit;
mod grid;
pub mod hrbf;
pub mod input;
pub mod kernel;
pub mod pou;
pub mod surface;
pub mod wendland;
pub use wendland::{fit_wendland, WendlandConfig, WendlandHrbf, WendlandStats};

pub use clean::{clean, CleanConfig, CleanReport};
pub use fit::{fit_dense, DenseConfig, DenseSolver, FitStats};
pub use hrbf::Hrbf;
pub use input::OrientedPoints;
pub use pou::{fit_pou, PouConfig, PouHrbf, PouStats};
pub use surface::{build, eval_rate, BuildReport, EvalRate, HrbfConfig, HrbfSurface, Method};

/// Errors of this crate: bad input (with file, line and field), too few points, failed fits.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HrbfError {
    /// A text or PLY file could not be parsed.
    #[error("{path}:{line}: {field}: {msg}")]
    Parse {
        /// The file (as the caller named it).
        path: String,
        /// 1-based line number (0 when the error is not tied to one line, e.g. binary PLY).
        line: usize,
        /// Which field or value was being read (`"x"`, `"nz"`, `"point count"`, ...).
        field: String,
        /// What was wrong.
        msg: String,
    },
    /// A file could not be read.
    #[error("{path}: {msg}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's message.
        msg: String,
    },
    /// A triangle mesh given for sampling is invalid.
    #[error("mesh: face {face}: {msg}")]
    Mesh {
        /// Index of the offending face.
        face: usize,
        /// What was wrong.
        msg: String,
    },
    /// Point and normal arrays differ in length, or a value is not finite.
    #[error("invalid points: {0}")]
    Invalid(String),
    /// Fewer samples than a fit needs.
    #[error("too few points: {got} after cleaning (at least {need} needed)")]
    TooFewPoints {
        /// Points available.
        got: usize,
        /// Points needed.
        need: usize,
    },
    /// The interpolation system is singular or so ill-conditioned that the solution does not
    /// interpolate the samples (checked by evaluating the fit at every sample).
    #[error("singular or ill-conditioned HRBF system ({samples} samples): {detail}")]
    Singular {
        /// Number of samples in the failed system.
        samples: usize,
        /// Which check failed.
        detail: String,
    },
}
