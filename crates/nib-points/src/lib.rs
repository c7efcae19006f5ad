//! The point-based shape-and-tone pipeline of [VB10] (Vital Brazil et al. 2010, §4–6 and
//! Appendix B) over any [`nib_field::Field`]: BlobTree, SDF or HRBF.
//!
//! Stages, one module each, in the order they run:
//! * [`projection`] — Appendix B: Armijo projection onto the surface.
//! * [`seeds`] — §4: seeds from samples or a jittered grid, and batch seed editing.
//! * [`refine`] — §5: multi-level refinement into stipple and direction (hatch) points.
//! * [`shade`] — §6: per view classification, hidden-line attenuation, tone, local style.
//! * [`splat`] — output: a fast anti-aliased point splatter and the [`Drawing`] conversion.
//!
//! [`PointSet::generate`] runs the per-model stages once; [`PointSet::shade`] the per-view
//! stage; [`render_points`] does both.
//!
//! ```
//! use nib_field::model::*;
//! use nib_points::{render_points, PointsConfig};
//! use nib_render::camera::Camera;
//! use glam::DVec3;
//! let ball = Model::new(Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 }), Family::Sdf, None);
//! let mut cfg = PointsConfig::default();
//! cfg.seeds.resolution = 4;
//! cfg.refine.stipple_levels = 2;
//! let (drawing, stats) = render_points(&ball, &Camera::default(), &cfg).unwrap();
//! assert!(stats.points > 0 && !drawing.strokes.is_empty());
//! ```
#![warn(missing_docs)]
// `!(x > eps)` is deliberate: unlike `x <= eps` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod projection;
pub mod refine;
pub mod seeds;
pub mod shade;
pub mod splat;

use nib_field::{Field, Surface};
use nib_render::camera::Camera;
use nib_render::drawing::Drawing;

pub use projection::{FailCounts, FailReason, Projected, ProjectionConfig};
pub use refine::{DirectionField, PointKind, RefineConfig, RefineStats, RenderPoints, Rho0};
pub use seeds::{SeedConfig, SeedEdit, SeedSource, SeedStats, Seeds};
pub use shade::{Decay, DepthRange, LocalStyle, PointClass, PointImage, ShadeConfig, ShadeInput, Style, ZoomScaling};
pub use splat::GrayImage;

/// All settings of the point pipeline.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointsConfig {
    /// Projection (Appendix B).
    pub projection: ProjectionConfig,
    /// Seeds and seed edits (§4).
    pub seeds: SeedConfig,
    /// Refinement (§5).
    pub refine: RefineConfig,
    /// Per-view rendering (§6).
    pub shade: ShadeConfig,
}

/// Errors of the point pipeline.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PointsError {
    /// Seed placement failed.
    #[error(transparent)]
    Seeds(#[from] seeds::SeedError),
    /// Refinement failed.
    #[error(transparent)]
    Refine(#[from] refine::RefineError),
    /// No seed reached the surface.
    #[error("points: no seed reached the surface ({tried} tried, {failed} projections failed)")]
    NoSeeds {
        /// Candidates tried.
        tried: usize,
        /// Failed projections.
        failed: usize,
    },
}

/// Render points of one model, ready for any number of views.
#[derive(Clone, Debug, Default)]
pub struct PointSet {
    /// The seeds they grew from.
    pub seeds: Seeds,
    /// The render points (stipple points first, then direction points).
    pub points: RenderPoints,
    /// Refinement counts.
    pub refine: RefineStats,
    /// The `f32` copy the per-view pass reads.
    pub input: ShadeInput,
}

/// Counts of one render.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PointStats {
    /// Seeds.
    pub seeds: usize,
    /// Seed projections failed.
    pub seed_failures: usize,
    /// Render points.
    pub points: usize,
    /// Stipple points.
    pub stipple: usize,
    /// Direction points.
    pub hatch: usize,
    /// Refinement projections failed.
    pub refine_failures: usize,
    /// The `ρ0` used.
    pub rho0: f64,
    /// Per-view counts.
    pub view: shade::ShadeStats,
}

impl PointSet {
    /// Seeds, edits and refinement (per model, once).
    pub fn generate(field: &dyn Field, cfg: &PointsConfig) -> Result<PointSet, PointsError> {
        let s = Surface::new(field);
        let seeds = seeds::place(&s, &cfg.seeds, &cfg.projection)?;
        if seeds.points.is_empty() {
            return Err(PointsError::NoSeeds { tried: seeds.stats.tried, failed: seeds.stats.failed.total() });
        }
        let (points, refine) = refine::refine(&s, &seeds, &cfg.refine, &cfg.projection)?;
        let levels =
            cfg.refine.stipple_levels.max(if cfg.refine.hatch.is_some() { cfg.refine.hatch_levels } else { 0 });
        // Neighbour spacing of the last level: children sit 2ρ apart.
        let spacing = 2.0 * refine.rho0 / 3f64.powi(levels.max(1) as i32 - 1);
        let input = ShadeInput::new(&points, spacing);
        Ok(PointSet { seeds, points, refine, input })
    }

    /// Classification, attenuation, tone and style for one view (per view).
    pub fn shade(&self, cam: &Camera, cfg: &ShadeConfig) -> PointImage {
        shade::shade(&self.input, cam, cfg)
    }

    /// [`PointSet::shade`] into a reused image and scratch: what an interactive re-render or an
    /// orbit calls each view (same result, no allocation once warm).
    pub fn shade_into(&self, cam: &Camera, cfg: &ShadeConfig, bufs: &mut shade::ShadeBuffers, img: &mut PointImage) {
        shade::shade_into(&self.input, cam, cfg, bufs, img)
    }

    /// Counts, with the per-view counts of `img`.
    pub fn stats(&self, img: Option<&PointImage>) -> PointStats {
        PointStats {
            seeds: self.seeds.points.len(),
            seed_failures: self.seeds.stats.failed.total(),
            points: self.points.len(),
            stipple: self.refine.stipple,
            hatch: self.refine.hatch,
            refine_failures: self.refine.failed.total(),
            rho0: self.refine.rho0,
            view: img.map(|i| i.stats).unwrap_or_default(),
        }
    }
}

/// The whole point pipeline for one view: generate, shade, convert to a [`Drawing`].
pub fn render_points(
    field: &dyn Field,
    cam: &Camera,
    cfg: &PointsConfig,
) -> Result<(Drawing, PointStats), PointsError> {
    let set = PointSet::generate(field, cfg)?;
    let img = set.shade(cam, &cfg.shade);
    let drawing = img.to_drawing(cam, Some(&set.input));
    Ok((drawing, set.stats(Some(&img))))
}
