//! The [`Drawing`]: what the pipeline produces and every writer consumes.
//!
//! Strokes are polylines in image coordinates with their 3D points, per-vertex width and
//! visibility, and a class. Stylization adds filled outlines for the visible runs. The core
//! never writes files; writers in `nib-io` turn a drawing into SVG, PNG, PDF or JSON.

use crate::camera::Camera;
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// What a stroke depicts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StrokeClass {
    /// Occluding contour: `φ = 0`, `∇φ·V = 0` ([F05] §5).
    Silhouette,
    /// CSG junction or abrupt blend ([F05] §6).
    Feature,
    /// Interior hatching mark ([F05] §7).
    Interior,
    /// Stipple dot.
    Stipple,
}

impl StrokeClass {
    /// All classes, in drawing order (bottom to top).
    pub const ALL: [StrokeClass; 4] =
        [StrokeClass::Stipple, StrokeClass::Interior, StrokeClass::Feature, StrokeClass::Silhouette];
    /// Lower-case name (layer and JSON name).
    pub fn name(self) -> &'static str {
        match self {
            StrokeClass::Silhouette => "silhouette",
            StrokeClass::Feature => "feature",
            StrokeClass::Interior => "interior",
            StrokeClass::Stipple => "stipple",
        }
    }
}

/// One stroke.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stroke {
    /// What it depicts.
    pub class: Option<StrokeClass>,
    /// Image positions, pixels.
    pub points: Vec<DVec2>,
    /// World positions.
    pub points3: Vec<DVec3>,
    /// Ink width at each vertex, pixels.
    pub width: Vec<f64>,
    /// Whether each vertex is visible.
    pub visible: Vec<bool>,
    /// True when the last vertex connects back to the first.
    pub closed: bool,
    /// Filled outlines of the visible runs (each a closed polygon, pixels), from stylization.
    pub fills: Vec<Vec<DVec2>>,
    /// Filled outlines of the hidden runs, for drawing hidden lines lighter ("ghost").
    #[serde(default)]
    pub hidden_fills: Vec<Vec<DVec2>>,
}

impl Stroke {
    /// The stroke's class (strokes built by the pipeline always have one).
    pub fn class(&self) -> StrokeClass {
        self.class.unwrap_or(StrokeClass::Silhouette)
    }

    /// Maximal runs of consecutive vertices with the given visibility, as index ranges
    /// `[a, b]` inclusive. A closed stroke whose run wraps around is returned as one run with
    /// `b < a` meaning "a..len then 0..=b".
    pub fn runs(&self, visible: bool) -> Vec<(usize, usize)> {
        let n = self.points.len();
        let mut runs = vec![];
        if n == 0 {
            return runs;
        }
        if self.visible.iter().all(|&v| v == visible) {
            return vec![(0, n - 1)];
        }
        let mut i = 0;
        while i < n {
            if self.visible[i] != visible {
                i += 1;
                continue;
            }
            let a = i;
            while i < n && self.visible[i] == visible {
                i += 1;
            }
            runs.push((a, i - 1));
        }
        if self.closed && runs.len() > 1 {
            let first = runs[0];
            let last = *runs.last().unwrap();
            if first.0 == 0 && last.1 == n - 1 {
                runs.pop();
                runs[0] = (last.0, first.1);
            }
        }
        runs
    }

    /// The vertex indices of a run (handles wrap-around of closed strokes; a fully visible
    /// closed stroke repeats its first vertex at the end).
    pub fn run_indices(&self, run: (usize, usize)) -> Vec<usize> {
        let n = self.points.len();
        let (a, b) = run;
        if a <= b {
            let mut v: Vec<usize> = (a..=b).collect();
            if self.closed && a == 0 && b == n - 1 && n > 2 {
                v.push(0);
            }
            v
        } else {
            (a..n).chain(0..=b).collect()
        }
    }

    /// Length in pixels of the visible (or hidden) part.
    pub fn length_px(&self, visible: bool) -> f64 {
        let n = self.points.len();
        let segs = if self.closed { n } else { n.saturating_sub(1) };
        (0..segs)
            .filter(|&i| self.visible[i] == visible && self.visible[(i + 1) % n] == visible)
            .map(|i| (self.points[(i + 1) % n] - self.points[i]).length())
            .sum()
    }
}

/// A complete drawing.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Drawing {
    /// The camera it was drawn with (so other tools can re-project the 3D points).
    pub camera: Option<Camera>,
    /// All strokes, in drawing order.
    pub strokes: Vec<Stroke>,
}

impl Drawing {
    /// Image width and height in pixels.
    pub fn size(&self) -> (u32, u32) {
        self.camera.map(|c| (c.width, c.height)).unwrap_or((0, 0))
    }
    /// Strokes of one class.
    pub fn of_class(&self, c: StrokeClass) -> impl Iterator<Item = &Stroke> {
        self.strokes.iter().filter(move |s| s.class() == c)
    }
}

/// The part of the segment `a → b` inside the rectangle `[lo, hi]`, as the parameter range
/// `t0 ≤ t1` within `[0, 1]` (Liang–Barsky); `None` if it misses the rectangle or is not
/// finite.
///
/// Why: a contour point close to the eye's plane projects thousands of pixels, or 1e12 pixels,
/// off the image, and anything that samples a segment per pixel (the overdraw grid, `nib
/// eval`) must first clip it to the image, or its work is unbounded (the train seen from its
/// tail, with the camera beside the last cars, took 24 GB).
pub fn clip_segment(a: DVec2, b: DVec2, lo: DVec2, hi: DVec2) -> Option<(f64, f64)> {
    if !(a.is_finite() && b.is_finite()) {
        return None;
    }
    let d = b - a;
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-d.x, a.x - lo.x), (d.x, hi.x - a.x), (-d.y, a.y - lo.y), (d.y, hi.y - a.y)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    (t0 <= t1).then_some((t0, t1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stroke(vis: &[bool], closed: bool) -> Stroke {
        let n = vis.len();
        Stroke {
            class: Some(StrokeClass::Silhouette),
            points: (0..n).map(|i| DVec2::new(i as f64, 0.0)).collect(),
            points3: vec![DVec3::ZERO; n],
            width: vec![1.0; n],
            visible: vis.to_vec(),
            closed,
            fills: vec![],
            hidden_fills: vec![],
        }
    }

    #[test]
    fn runs_split_and_wrap() {
        let s = stroke(&[true, true, false, false, true], false);
        assert_eq!(s.runs(true), vec![(0, 1), (4, 4)]);
        assert_eq!(s.runs(false), vec![(2, 3)]);
        let c = stroke(&[true, true, false, false, true], true);
        assert_eq!(c.runs(true), vec![(4, 1)]);
        assert_eq!(c.run_indices((4, 1)), vec![4, 0, 1]);
        assert!((s.length_px(true) - 1.0).abs() < 1e-12);
    }
}
