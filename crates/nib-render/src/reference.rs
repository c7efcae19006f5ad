//! Ground truth: a ray-cast reference and the metric that scores a drawing against it.
//!
//! The reference casts one ray per pixel at `supersample`× the drawing's resolution, keeping
//! depth, hit point and normal. Its rays also find sheets thinner than the march step
//! ([`crate::raycast::first_hit_thin`]): the drawing's own rays walk at the fixed step, and a
//! ground truth that stepped over the goblet's knife-edge rim as they can put its rim up to
//! 1.7 px off the traced crease (and scored the goblet's orbit frames 97.7–99.3 % recall for
//! it). Only fields that bound themselves tightly are searched (no warps, no SDF primitives:
//! [`nib_field::Field::tight_ranges`]), and a ray that grazes a surface for long stops
//! searching after a budget of bounds ([`Reference::thin_capped`] counts them; `nib eval`
//! notes them). Its visible occluding contours lie between neighbouring rays
//! where one hits and the other misses, or where both hit different sheets or one sheet folds
//! between them ([`crate::silhouette::depth_jump`]); each such pair gives one
//! reference point at the midpoint, within ¼ pixel of the true contour at 2×.
//!
//! The metric resamples the drawing's visible strokes every 0.25 px and reports
//! - recall: the fraction of reference points with drawn silhouette or feature ink within
//!   `tol_px` (occluding CSG creases are drawn as feature lines);
//! - precision: the fraction of drawn visible silhouette length within `tol_px` of a reference
//!   point (interior creases are rightly drawn where no contour is, so features are left out);
//! - hidden ink: the fraction of drawn visible silhouette length that the reference says is
//!   hidden (the
//!   surface is nearer than the ink by more than 1 % of the model size at the ink's pixel and
//!   all its neighbours);
//! - hidden feature ink: the same for the drawn visible feature lines.

use crate::camera::Camera;
use crate::drawing::{clip_segment, Drawing, StrokeClass};
use crate::raycast::{first_hit_thin, MarchConfig};
use crate::silhouette::depth_jump;
use glam::{DVec2, DVec3};
use nib_field::Surface;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::HashMap;

/// The reference images and contours.
pub struct Reference {
    /// Supersampling factor.
    pub ss: u32,
    /// Reference image width (pixels at `ss`×).
    pub width: usize,
    /// Reference image height.
    pub height: usize,
    /// Camera depth per reference pixel (`f64::INFINITY` for a miss).
    pub depth: Vec<f64>,
    /// Outward normal per pixel (zero for a miss).
    pub normal: Vec<DVec3>,
    /// Visible occluding contour points, in the drawing's pixel coordinates.
    pub contours: Vec<DVec2>,
    /// Model size the depth tolerance scales with.
    pub size: f64,
    /// Rays whose budget of bounds for thin sheets ran out before their walk ended
    /// ([`first_hit_thin`]; rays grazing a surface for many steps): a sheet thinner than the
    /// march step may be missed on them.
    pub thin_capped: usize,
}

/// Sphere-trace (march) the reference for `cam` at `ss`× resolution.
pub fn reference(s: &Surface, cam: &Camera, march: &MarchConfig, ss: u32) -> Reference {
    reference_noting(s, cam, march, ss, &|| {})
}

/// [`reference`] that calls `row_done` as each row of reference rays is cast (from any thread),
/// for a progress bar: fields without bounds (an HRBF's) sample every ray at the march step, and
/// the head of `examples/hrbf/head.rhai` took five minutes on two cores.
pub fn reference_noting(
    s: &Surface,
    cam: &Camera,
    march: &MarchConfig,
    ss: u32,
    row_done: &(dyn Fn() + Sync),
) -> Reference {
    let ss = ss.max(1);
    let hi = Camera { width: cam.width * ss, height: cam.height * ss, ..*cam };
    let (w, h) = (hi.width as usize, hi.height as usize);
    // By row, each ray on its own: the same answers in the same order however rows are split.
    let cast: Vec<(Option<(f64, DVec3)>, bool)> = (0..h)
        .into_par_iter()
        .flat_map_iter(|j| {
            let row: Vec<_> = (0..w)
                .map(|i| {
                    let px = DVec2::new(i as f64 + 0.5, j as f64 + 0.5);
                    let (o, d) = hi.ray(px);
                    let (t, capped) = first_hit_thin(s, march, o, d, 0.0, f64::INFINITY);
                    (t.map(|t| (t, o + d * t)), capped)
                })
                .collect();
            row_done();
            row
        })
        .collect();
    let thin_capped = cast.iter().filter(|c| c.1).count();
    let hits: Vec<Option<(f64, DVec3)>> = cast.into_iter().map(|c| c.0).collect();
    let depth: Vec<f64> = hits.iter().map(|h| h.map_or(f64::INFINITY, |(_, p)| cam.project(p).depth)).collect();
    let normal: Vec<DVec3> = hits.par_iter().map(|h| h.and_then(|(_, p)| s.normal(p)).unwrap_or(DVec3::ZERO)).collect();
    let contours = neighbour_contours(w, h, |k, k2| {
        let edge = match (hits[k], hits[k2]) {
            (Some(_), None) | (None, Some(_)) => true,
            (Some(a), Some(b)) => depth_jump(s, cam, a.1, b.1),
            _ => false,
        };
        // Midway between the two pixel centres.
        edge.then(|| {
            let c = |k: usize| DVec2::new((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
            0.5 * (c(k) + c(k2))
        })
    })
    .into_iter()
    .map(|m| m / ss as f64)
    .collect();
    Reference { ss, width: w, height: h, depth, normal, contours, size: s.bounds().diagonal(), thin_capped }
}

/// Contour points between each pixel and its right and lower neighbours of a `w × h` image:
/// `at(k, k2)` gives the point (in the image's pixels) where pixels `k` and `k2` are split by a
/// contour, if they are. Parallel over pixels, collected in pixel order (deterministic). Shared
/// by every reference (implicit surfaces here, meshes in `nib-mesh`).
pub fn neighbour_contours(w: usize, h: usize, at: impl Fn(usize, usize) -> Option<DVec2> + Sync) -> Vec<DVec2> {
    (0..w * h)
        .into_par_iter()
        .with_min_len(1024)
        .flat_map_iter(|k| {
            let (i, j) = (k % w, k / w);
            let right = (i + 1 < w).then(|| k + 1);
            let down = (j + 1 < h).then(|| k + w);
            [right, down].into_iter().flatten().filter_map(|k2| at(k, k2)).collect::<Vec<_>>()
        })
        .collect()
}

/// Scores of a drawing against the reference.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// Fraction of reference contour points covered by drawn visible silhouettes.
    pub recall: f64,
    /// Fraction of drawn visible silhouette length near a reference contour.
    pub precision: f64,
    /// Fraction of drawn visible silhouette length that is hidden in the reference.
    pub hidden_ink: f64,
    /// Reference contour points.
    pub reference_points: usize,
    /// Drawn visible silhouette length, pixels.
    pub drawn_px: f64,
    /// Drawn visible length the reference says is hidden, pixels.
    pub hidden_px: f64,
    /// Fraction of drawn visible feature-line length that is hidden in the reference (the same
    /// depth test as [`EvalReport::hidden_ink`]).
    pub hidden_feature_ink: f64,
    /// Drawn visible feature-line length, pixels.
    pub feature_px: f64,
    /// Drawn visible feature-line length the reference says is hidden, pixels.
    pub hidden_feature_px: f64,
    /// Fraction of drawn visible outline length (silhouettes and feature lines) lying on other
    /// drawn ink: within [`OVERDRAW_PX`] of another stroke, or of the same stroke more than
    /// [`OVERDRAW_ARC_PX`] along it, in runs of at least [`OVERDRAW_RUN_PX`] (shorter runs are
    /// where strokes cross or meet). A contour traced twice is drawn twice (twice the pen passes
    /// on a plotter, heavier ink in SVG), which recall and precision cannot see.
    pub overdraw: f64,
    /// Drawn visible outline length on other drawn ink, pixels.
    pub overdrawn_px: f64,
    /// Distance tolerance, pixels.
    pub tol_px: f64,
    /// Reference rays that may have missed a sheet thinner than the march step
    /// ([`Reference::thin_capped`]).
    pub thin_capped_rays: usize,
    /// Visible silhouette dots in the image: one-point silhouette strokes, as the point
    /// pipeline ([VB10]) stipples its silhouettes. Their ink has no length, so the silhouette
    /// figures above do not see them; the two below do.
    pub silhouette_dots: usize,
    /// Fraction of reference contour points within the tolerance of a silhouette dot (1 where
    /// the reference has no contour).
    pub dot_recall: f64,
    /// Fraction of silhouette dots within the tolerance of a reference contour point (1 where
    /// there are none).
    pub dot_precision: f64,
    /// Reference contour points with no drawn ink near them (for diff images).
    #[serde(skip)]
    pub missed: Vec<DVec2>,
    /// Drawn silhouette samples far from any reference contour.
    #[serde(skip)]
    pub stray: Vec<DVec2>,
    /// Drawn silhouette and feature-line samples the reference says are hidden.
    #[serde(skip)]
    pub hidden: Vec<DVec2>,
}

struct Hash2 {
    h: f64,
    cells: HashMap<(i64, i64), Vec<DVec2>>,
}

impl Hash2 {
    fn new(pts: &[DVec2], h: f64) -> Hash2 {
        let mut cells: HashMap<(i64, i64), Vec<DVec2>> = HashMap::new();
        for &p in pts {
            cells.entry(((p.x / h).floor() as i64, (p.y / h).floor() as i64)).or_default().push(p);
        }
        Hash2 { h, cells }
    }
    fn any_within(&self, p: DVec2, r: f64) -> bool {
        let (cx, cy) = ((p.x / self.h).floor() as i64, (p.y / self.h).floor() as i64);
        let reach = (r / self.h).ceil() as i64;
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                if let Some(v) = self.cells.get(&(cx + dx, cy + dy)) {
                    if v.iter().any(|q| (*q - p).length() <= r) {
                        return true;
                    }
                }
            }
        }
        false
    }
}

/// One resampled point of a drawn stroke: image point, world point, its share of the stroke's
/// length, the stroke's index and the arc length (pixels) along it.
#[derive(Clone, Copy, Debug)]
struct Sample {
    p: DVec2,
    x: DVec3,
    len: f64,
    stroke: usize,
    arc: f64,
}

/// Resample the visible segments of the drawing's strokes of `classes` every `spacing` pixels.
/// Only samples inside the image count: the reference has no contours outside it, so ink there
/// (a model partly out of frame on an orbit) would read as stray.
fn visible_samples(d: &Drawing, spacing: f64, classes: &[StrokeClass]) -> Vec<Sample> {
    let (w, h) = d.size();
    // Segments are clipped to the image before sampling (a point near the eye's plane
    // projects far off it: see `clip_segment`); without a camera, to a large window.
    let (lo, hi) =
        if w == 0 { (DVec2::splat(-1e6), DVec2::splat(1e6)) } else { (DVec2::ZERO, DVec2::new(w as f64, h as f64)) };
    let mut out = vec![];
    for (si, s) in d.strokes.iter().enumerate().filter(|(_, s)| classes.contains(&s.class())) {
        let n = s.points.len();
        let segs = if s.closed { n } else { n.saturating_sub(1) };
        let mut arc = 0.0;
        for i in 0..segs {
            let j = (i + 1) % n;
            let (a, b) = (s.points[i], s.points[j]);
            let l = (b - a).length();
            if !(l > 0.0 && l.is_finite()) {
                continue;
            }
            if let Some((t0, t1)) = (s.visible[i] && s.visible[j]).then(|| clip_segment(a, b, lo, hi)).flatten() {
                let k = (l * (t1 - t0) / spacing).ceil().max(1.0) as usize;
                for m in 0..k {
                    let u = t0 + (t1 - t0) * (m as f64 + 0.5) / k as f64;
                    let p = a.lerp(b, u);
                    let x = s.points3[i].lerp(s.points3[j], u);
                    out.push(Sample { p, x, len: l * (t1 - t0) / k as f64, stroke: si, arc: arc + u * l });
                }
            }
            arc += l;
        }
    }
    out
}

/// The image points of the drawing's visible one-point silhouette strokes inside the image
/// (the point pipeline's stippled silhouettes; see [`EvalReport::silhouette_dots`]).
fn visible_dots(d: &Drawing) -> Vec<DVec2> {
    let (w, h) = d.size();
    let inside = |p: DVec2| w == 0 || (p.x >= 0.0 && p.y >= 0.0 && p.x <= w as f64 && p.y <= h as f64);
    d.strokes
        .iter()
        .filter(|s| s.class() == StrokeClass::Silhouette && s.points.len() == 1 && s.visible.first() == Some(&true))
        .map(|s| s.points[0])
        .filter(|&p| inside(p))
        .collect()
}

/// Ink within this many pixels of other ink counts as drawn twice ([`EvalReport::overdraw`]).
pub const OVERDRAW_PX: f64 = 0.5;
/// Along one stroke, ink this many pixels apart (in arc length) or less is the same stretch.
pub const OVERDRAW_ARC_PX: f64 = 4.0;
/// Overdrawn ink counts in runs along a stroke at least this long; shorter ones are crossings
/// and junctions (on the train, after overdraw removal, 720 px of ink lay within half a pixel
/// of other ink, all in runs under 5 px, 600 px of it under 2 px).
pub const OVERDRAW_RUN_PX: f64 = 3.0;

/// The visible outline length (pixels) of `d` that lies on other drawn ink, and the total: see
/// [`EvalReport::overdraw`], inside the image. Samples every quarter pixel; a cusp, where a contour turns back on
/// itself, counts where its two branches stay closer than [`OVERDRAW_PX`] for a run.
pub fn overdraw(d: &Drawing) -> (f64, f64) {
    let samples = visible_samples(d, 0.25, &[StrokeClass::Silhouette, StrokeClass::Feature]);
    // Each closed stroke's length, for arc distances both ways round it.
    let lengths: Vec<f64> = d
        .strokes
        .iter()
        .map(|s| {
            let n = s.points.len();
            if !(s.closed && n > 2) {
                return f64::INFINITY;
            }
            (0..n).map(|i| (s.points[(i + 1) % n] - s.points[i]).length()).filter(|l| l.is_finite()).sum()
        })
        .collect();
    let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    let key = |p: DVec2| ((p.x / OVERDRAW_PX).floor() as i64, (p.y / OVERDRAW_PX).floor() as i64);
    for (k, s) in samples.iter().enumerate() {
        cells.entry(key(s.p)).or_default().push(k);
    }
    let on_other: Vec<bool> = samples
        .par_iter()
        .map(|&Sample { p, stroke: si, arc, .. }| {
            let (cx, cy) = key(p);
            (-1..=1).any(|dx| {
                (-1..=1).any(|dy| {
                    cells.get(&(cx + dx, cy + dy)).is_some_and(|v| {
                        v.iter().any(|&k| {
                            let Sample { p: q, stroke: sj, arc: arc_q, .. } = samples[k];
                            if (q - p).length() > OVERDRAW_PX {
                                return false;
                            }
                            if sj != si {
                                return true;
                            }
                            // Same stroke: far enough along it, both ways round a closed one.
                            let da = (arc_q - arc).abs();
                            da.min(lengths[si] - da) > OVERDRAW_ARC_PX
                        })
                    })
                })
            })
        })
        .collect();
    let total: f64 = samples.iter().map(|s| s.len).sum();
    // Sum the runs: consecutive samples of one stroke, each a sample's length from the last.
    let mut over = 0.0;
    let mut run = 0.0;
    let mut flush = |run: &mut f64| {
        if *run >= OVERDRAW_RUN_PX {
            over += *run;
        }
        *run = 0.0;
    };
    for k in 0..samples.len() {
        let Sample { stroke: si, arc, len: l, .. } = samples[k];
        let joined = k > 0 && {
            let q = &samples[k - 1];
            q.stroke == si && arc - q.arc <= 1.01 * l.max(q.len)
        };
        if !(on_other[k] && joined && on_other[k - 1]) {
            flush(&mut run);
        }
        if on_other[k] {
            run += l;
        }
    }
    flush(&mut run);
    (over, total)
}

/// Score a drawing's visible silhouettes against the reference.
pub fn evaluate(r: &Reference, d: &Drawing, tol_px: f64) -> EvalReport {
    let cam = d.camera.unwrap_or_default();
    // Recall counts every outline stroke (an occluding CSG crease is drawn as a feature line);
    // precision and hidden ink are measured on the silhouettes, since interior creases are
    // rightly drawn where the reference has no contour.
    let outline: Vec<DVec2> =
        visible_samples(d, 0.25, &[StrokeClass::Silhouette, StrokeClass::Feature]).into_iter().map(|s| s.p).collect();
    let samples = visible_samples(d, 0.25, &[StrokeClass::Silhouette]);
    let drawn = Hash2::new(&outline, 1.0);
    let refs = Hash2::new(&r.contours, 1.0);
    let missed: Vec<DVec2> = r.contours.par_iter().copied().filter(|&p| !drawn.any_within(p, tol_px)).collect();
    let covered = r.contours.len() - missed.len();
    let near_flags: Vec<bool> = samples.par_iter().map(|s| refs.any_within(s.p, tol_px)).collect();
    let near: f64 = samples.iter().zip(&near_flags).filter(|(_, &f)| f).map(|(s, _)| s.len).sum();
    let stray: Vec<DVec2> = samples.iter().zip(&near_flags).filter(|(_, &f)| !f).map(|(s, _)| s.p).collect();
    // Sums folded from +0 here and below: an empty `sum` of f64 is −0, which `nib eval` printed
    // as `-0.0 px drawn` for a stippled drawing.
    let total = samples.iter().fold(0.0, |a, s| a + s.len);
    let tol_depth = 0.01 * r.size;
    let hidden_in = |samples: &[Sample]| -> Vec<(DVec2, f64)> {
        samples
            .par_iter()
            .filter(|&&Sample { p, x, .. }| {
                let depth = cam.project(x).depth;
                let ci = (p.x * r.ss as f64).floor() as i64;
                let cj = (p.y * r.ss as f64).floor() as i64;
                (-1..=1).all(|dj| {
                    (-1..=1).all(|di| {
                        let (i, j) = (ci + di, cj + dj);
                        if i < 0 || j < 0 || i >= r.width as i64 || j >= r.height as i64 {
                            return false;
                        }
                        r.depth[i as usize + j as usize * r.width] < depth - tol_depth
                    })
                })
            })
            .map(|s| (s.p, s.len))
            .collect()
    };
    let hidden_samples = hidden_in(&samples);
    // Folded from +0: an empty `sum` of f64 is −0, which `nib eval --json` printed as `-0.0`.
    let hidden = hidden_samples.iter().fold(0.0, |a, s| a + s.1);
    // Feature lines get the same depth test (the test needs only the ink's depth, so an
    // interior crease is judged like a contour): a crease drawn through the solid in front of
    // it is phantom ink as much as a contour is.
    let feature_samples = visible_samples(d, 0.25, &[StrokeClass::Feature]);
    let feature_total = feature_samples.iter().fold(0.0, |a, s| a + s.len);
    let hidden_features = hidden_in(&feature_samples);
    let hidden_feature = hidden_features.iter().fold(0.0, |a, s| a + s.1);
    let (over, outline_px) = overdraw(d);
    let dots = visible_dots(d);
    let dots_near = Hash2::new(&dots, 1.0);
    let dot_covered = r.contours.par_iter().filter(|&&p| dots_near.any_within(p, tol_px)).count();
    let dots_on = dots.par_iter().filter(|&&p| refs.any_within(p, tol_px)).count();
    EvalReport {
        overdraw: if outline_px > 0.0 { over / outline_px } else { 0.0 },
        overdrawn_px: over,
        recall: if r.contours.is_empty() { 1.0 } else { covered as f64 / r.contours.len() as f64 },
        precision: if total > 0.0 { (near / total).min(1.0) } else { 1.0 },
        hidden_ink: if total > 0.0 { (hidden / total).clamp(0.0, 1.0) } else { 0.0 },
        reference_points: r.contours.len(),
        drawn_px: total,
        hidden_px: hidden.max(0.0),
        hidden_feature_ink: if feature_total > 0.0 { (hidden_feature / feature_total).clamp(0.0, 1.0) } else { 0.0 },
        feature_px: feature_total,
        hidden_feature_px: hidden_feature.max(0.0),
        tol_px,
        thin_capped_rays: r.thin_capped,
        silhouette_dots: dots.len(),
        dot_recall: if r.contours.is_empty() { 1.0 } else { dot_covered as f64 / r.contours.len() as f64 },
        dot_precision: if dots.is_empty() { 1.0 } else { dots_on as f64 / dots.len() as f64 },
        hidden: hidden_samples.iter().chain(&hidden_features).map(|s| s.0).collect(),
        missed,
        stray,
    }
}
