//! Interior strokes, one per mesh edge ([FT] §3.2).
//!
//! Each selected edge becomes one short stroke at the edge, with the edge's length and
//! position: temporally coherent (nothing is redistributed per frame) and not chained. An
//! edge is selected when any enabled measure passes its threshold (see [`crate::measures`]);
//! only edges with a front-facing face and a visible midpoint are drawn. Thickness grows with
//! |mean curvature| (scaled by the model size) and with nearness to the eye (the depth effect).
//! Marks use the pen styles of `nib_render::stylize` (filled, serrated, stippled, …).

use crate::measures::EdgeMeasures;
use glam::DVec3;
use nib_render::stylize::{Ink, StrokeStyle, WidthMode};

/// Interior-stroke settings: thresholds per measure (`None` = measure not used).
#[derive(Clone, Copy, Debug)]
pub struct InteriorConfig {
    /// Draw interior strokes at all.
    pub enabled: bool,
    /// Select edges with `H · diagonal ≥` this (convex, ridges).
    pub positive_curvature: Option<f64>,
    /// Select edges with `−H · diagonal ≥` this (concave, valleys).
    pub negative_curvature: Option<f64>,
    /// Select edges with slope steepness in this range, degrees.
    pub steepness_deg: Option<(f64, f64)>,
    /// Select edges with slope aspect in this range, degrees (may wrap through 360).
    pub aspect_deg: Option<(f64, f64)>,
    /// Select edges with |dihedral angle| at least this, degrees.
    pub dihedral_deg: Option<f64>,
    /// `|H| · diagonal` at which the stroke reaches full width.
    pub curvature_for_full_width: f64,
    /// Depth effect in `[0, 1]`: 0 = none, 1 = the farthest strokes get the minimum width.
    pub depth_effect: f64,
    /// Up direction for steepness and aspect.
    pub up: DVec3,
    /// North direction for aspect.
    pub north: DVec3,
    /// Pen style of the marks.
    pub style: StrokeStyle,
}

impl Default for InteriorConfig {
    fn default() -> Self {
        InteriorConfig {
            enabled: false,
            positive_curvature: None,
            negative_curvature: Some(8.0),
            steepness_deg: None,
            aspect_deg: None,
            dihedral_deg: None,
            curvature_for_full_width: 40.0,
            depth_effect: 0.7,
            up: DVec3::Y,
            north: DVec3::NEG_Z,
            style: StrokeStyle {
                ink: Ink::Filled,
                width_px: 1.4,
                min_width_px: 0.3,
                mode: WidthMode::Depth,
                taper_px: 1.5,
                smooth: 0,
                ..StrokeStyle::default()
            },
        }
    }
}

impl InteriorConfig {
    /// Does edge `e` pass any enabled threshold?
    pub fn selects(&self, m: &EdgeMeasures, e: usize, diagonal: f64) -> bool {
        let h = m.mean_curvature[e] * diagonal;
        let in_range = |v: f64, (lo, hi): (f64, f64)| if lo <= hi { v >= lo && v <= hi } else { v >= lo || v <= hi };
        self.positive_curvature.is_some_and(|t| h >= t)
            || self.negative_curvature.is_some_and(|t| -h >= t)
            || self.steepness_deg.is_some_and(|r| in_range(m.steepness_deg[e], r))
            || self.aspect_deg.is_some_and(|r| in_range(m.aspect_deg[e], r))
            || self.dihedral_deg.is_some_and(|t| m.dihedral[e].abs().to_degrees() >= t)
    }

    /// Width parameter in `[0, 1]` from curvature and depth (`depth_t` = 0 nearest, 1 farthest).
    pub fn weight(&self, m: &EdgeMeasures, e: usize, diagonal: f64, depth_t: f64) -> f64 {
        let k = (m.mean_curvature[e].abs() * diagonal / self.curvature_for_full_width.max(1e-9)).clamp(0.0, 1.0);
        let d = 1.0 - self.depth_effect.clamp(0.0, 1.0) * depth_t.clamp(0.0, 1.0);
        (0.25 + 0.75 * k) * d
    }
}

/// Hatching and stippling at mesh vertices by tone, along principal directions ([F05] §7,
/// §8.2 on meshes): the implicit pipeline's mark settings and its deterministic ε-selection
/// (`nib_render::interior::selected`), applied to every `stride`-th vertex, with curvature
/// from [`crate::measures::vertex_curvatures`].
#[derive(Clone, Copy, Debug)]
pub struct HatchConfig {
    /// Mark settings shared with the implicit pipeline (`enabled`, measure, thresholds,
    /// direction, length, width, curved).
    pub marks: nib_render::interior::InteriorConfig,
    /// At most about this many candidate vertices (every `V / max_marks`-th vertex).
    pub max_marks: usize,
    /// Direction towards a distant light for the `Light` measure; `None` = a headlight.
    pub light_dir: Option<DVec3>,
}

impl Default for HatchConfig {
    fn default() -> Self {
        HatchConfig { marks: nib_render::interior::InteriorConfig::default(), max_marks: 4000, light_dir: None }
    }
}
