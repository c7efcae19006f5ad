//! Interior marks: hatching and stippling placed at particles by shape measures ([F05] §7,
//! §8.2, Eqs. 20–27).
//!
//! Only front-facing, visible particles get marks. Each has a measure in `[0, 1]`:
//! - `depth`: 1 at the nearest point of the model, 0 at the farthest;
//! - `silhouette`: `1 − |V·n|` (Eq. 21), large near the silhouette;
//! - `curvature`: `|γ| / (|γ| + 1/size)`, γ the mean curvature (Eq. 5);
//! - `light`: darkness `1 − max(0, n·L)` from the scene's point lights (Eq. 20, outward normal).
//!
//! Selection with thresholds `lower < upper` (Eq. 22): below `lower` never, above `upper`
//! always, between them when the measure exceeds `ε_i = (i/n)(upper − lower) + lower`, `i` the
//! particle's index. Since ε depends only on the index, the same particles give the same marks
//! every frame — no flicker.
//!
//! Directions: contour `n × V` (Eq. 23), first or second principal direction, both
//! (cross-hatching), or none (a stipple dot). Marks are straight, or curved: the surface's
//! normal section along the mark is, to second order, `x + s·t − ½κₙs²·n` (κₙ the normal
//! curvature along t, positive where the surface bends away from the outward normal n); the mark
//! is that parabola, written as the cubic Bézier it equals, so it hugs the surface and stays
//! straight where the surface is flat. (This replaces the garbled signs of Eqs. 24–27.)

use crate::camera::Camera;
use crate::Light;
use glam::DVec3;
use nib_field::{Curvature, Surface};
use rayon::prelude::*;

/// Which measure selects particles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Measure {
    /// Nearness to the eye.
    Depth,
    /// Closeness to the silhouette (Eq. 21).
    Silhouette,
    /// Mean curvature magnitude (Eq. 5).
    Curvature,
    /// Darkness under the scene's lights (Eq. 20).
    #[default]
    Light,
}

/// Mark direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Direction {
    /// Along the contour direction `n × V` (Eq. 23).
    Contour,
    /// First principal curvature direction.
    #[default]
    First,
    /// Second principal curvature direction.
    Second,
    /// Both principal directions (cross-hatching).
    Cross,
    /// No direction: a stipple dot.
    Stipple,
}

/// Interior-mark settings.
#[derive(Clone, Copy, Debug)]
pub struct InteriorConfig {
    /// Draw interior marks at all.
    pub enabled: bool,
    /// Selecting measure.
    pub measure: Measure,
    /// Lower threshold (Eq. 22).
    pub lower: f64,
    /// Upper threshold (Eq. 22).
    pub upper: f64,
    /// Mark direction.
    pub direction: Direction,
    /// Mark length in pixels.
    pub length_px: f64,
    /// Scale the length by curvature: marks shorten where the surface turns quickly.
    pub length_by_curvature: bool,
    /// Curved (surface-hugging) marks instead of straight ones.
    pub curved: bool,
    /// Mark width in pixels (stipple dot diameter for [`Direction::Stipple`]).
    pub width_px: f64,
}

impl Default for InteriorConfig {
    fn default() -> Self {
        InteriorConfig {
            enabled: false,
            measure: Measure::Light,
            lower: 0.3,
            upper: 0.8,
            direction: Direction::First,
            length_px: 10.0,
            length_by_curvature: false,
            curved: true,
            width_px: 0.7,
        }
    }
}

/// The deterministic ε blend of Eq. 22: is particle `i` of `n` with measure `m` selected?
pub fn selected(m: f64, i: usize, n: usize, lower: f64, upper: f64) -> bool {
    if m < lower {
        return false;
    }
    if m > upper {
        return true;
    }
    let eps = (i as f64 / n.max(1) as f64) * (upper - lower) + lower;
    m > eps
}

/// A mark in world space: sample points along it (a dot has one).
#[derive(Clone, Debug, PartialEq)]
pub struct Mark {
    /// Index of the particle it belongs to.
    pub particle: usize,
    /// World points along the mark.
    pub points: Vec<DVec3>,
}

/// Measure of one particle, or `None` if it gets no mark (back-facing or degenerate).
#[allow(clippy::too_many_arguments)]
fn measure(
    cfg: &InteriorConfig,
    cam: &Camera,
    lights: &[Light],
    x: DVec3,
    c: &Curvature,
    dnear: f64,
    dfar: f64,
    size: f64,
) -> Option<f64> {
    let v = cam.view_dir(x);
    let ndv = c.normal.dot(v);
    if ndv >= 0.0 {
        return None; // back-facing ([F05] §7: only front-facing particles)
    }
    Some(
        match cfg.measure {
            Measure::Depth => 1.0 - (cam.project(x).depth - dnear) / (dfar - dnear).max(1e-300),
            Measure::Silhouette => 1.0 - ndv.abs(),
            Measure::Curvature => {
                let g = c.mean().abs();
                g / (g + 1.0 / size)
            }
            Measure::Light => {
                if lights.is_empty() {
                    // A headlight over the viewer's shoulder when the scene has none.
                    let l = (cam.eye - x).normalize_or_zero();
                    1.0 - c.normal.dot(l).max(0.0)
                } else {
                    let lit: f64 = lights
                        .iter()
                        .map(|l| l.intensity * c.normal.dot((l.position - x).normalize_or_zero()).max(0.0))
                        .sum::<f64>()
                        .min(1.0);
                    1.0 - lit
                }
            }
        }
        .clamp(0.0, 1.0),
    )
}

/// Sample the surface-hugging mark through `x` along unit tangent `t` with half-length `h`.
fn mark_points(x: DVec3, t: DVec3, n: DVec3, kn: f64, h: f64, curved: bool) -> Vec<DVec3> {
    if !curved {
        return vec![x - t * h, x + t * h];
    }
    // The parabola x + s t − ½ κ s² n, s ∈ [−h, h], sampled (it is its own cubic Bézier).
    let k = 6;
    (0..=k)
        .map(|j| {
            let s = -h + 2.0 * h * j as f64 / k as f64;
            x + t * s - n * (0.5 * kn * s * s)
        })
        .collect()
}

/// Interior marks for the given particles and their visibility.
#[allow(clippy::too_many_arguments)]
pub fn interior_marks(
    s: &Surface,
    cam: &Camera,
    lights: &[Light],
    cfg: &InteriorConfig,
    particles: &[DVec3],
    visible: &[bool],
    dnear: f64,
    dfar: f64,
) -> Vec<Mark> {
    if !cfg.enabled {
        return vec![];
    }
    let n = particles.len();
    let size = s.bounds().diagonal();
    let per: Vec<Vec<Mark>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let x = particles[i];
            if !visible[i] {
                return vec![];
            }
            let Some(c) = s.curvature(x) else { return vec![] };
            let Some(m) = measure(cfg, cam, lights, x, &c, dnear, dfar, size) else { return vec![] };
            if !selected(m, i, n, cfg.lower, cfg.upper) {
                return vec![];
            }
            let wpp = cam.world_per_px(x);
            let mut h = 0.5 * cfg.length_px * wpp;
            if cfg.length_by_curvature {
                let k = c.k1.abs().max(c.k2.abs());
                h /= 1.0 + k * h * 4.0;
            }
            let dirs: Vec<DVec3> = match cfg.direction {
                Direction::Stipple => return vec![Mark { particle: i, points: vec![x] }],
                Direction::Contour => vec![c.normal.cross(cam.view_dir(x)).normalize_or(c.d1)],
                Direction::First => vec![c.d1],
                Direction::Second => vec![c.d2],
                Direction::Cross => vec![c.d1, c.d2],
            };
            dirs.into_iter()
                .map(|t| Mark {
                    particle: i,
                    points: mark_points(x, t, c.normal, c.normal_curvature(t), h, cfg.curved),
                })
                .collect()
        })
        .collect();
    per.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epsilon_blend_is_the_papers_rule() {
        // With lower = 0, upper = 1 and every measure 0.5, exactly the particles with
        // i/n < 0.5 are drawn (ε_i = i/n).
        let n = 1000;
        let sel: Vec<usize> = (0..n).filter(|&i| selected(0.5, i, n, 0.0, 1.0)).collect();
        assert_eq!(sel, (0..500).collect::<Vec<_>>());
        assert!(!selected(0.1, 0, n, 0.2, 0.8), "below lower: never");
        assert!(selected(0.9, n - 1, n, 0.2, 0.8), "above upper: always");
    }

    #[test]
    fn curved_mark_hugs_a_sphere() {
        // On a unit sphere (κ = 1) at x = (0, 0, 1), the mark's points lie on the sphere to
        // fourth order in the half-length.
        let x = DVec3::Z;
        let pts = mark_points(x, DVec3::X, DVec3::Z, 1.0, 0.1, true);
        for p in &pts {
            assert!((p.length() - 1.0).abs() < 1e-4, "{p}");
        }
        let flat = mark_points(x, DVec3::X, DVec3::Z, 0.0, 0.1, true);
        assert!(flat.iter().all(|p| (p.z - 1.0).abs() < 1e-15), "straight on a plane");
    }
}
