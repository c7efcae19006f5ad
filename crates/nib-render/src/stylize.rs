//! Ink strokes of smoothly varying width ([F05] §8, after Northrup & Markosian 2000).
//!
//! Width per vertex comes from depth (near = thick) or curvature (broad forms thick, tight
//! turns thin), is smoothed along the stroke, and tapers to a point at the ends of open
//! chains. The outline offsets each vertex along the bisector of its two segments by
//! `w/2 / cos(θ/2)` (the "angled bisector"), with the factor capped by a miter limit so sharp
//! turns give no spikes. A visible run of an open stroke becomes one closed polygon; a fully
//! visible closed stroke becomes two rings of opposite orientation (fill with non-zero rule).

use crate::drawing::Stroke;
use glam::DVec2;

/// How stroke width is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum WidthMode {
    /// Constant `width_px`.
    Constant,
    /// From `width_px` at the nearest depth of the model to `min_width_px` at the farthest.
    #[default]
    Depth,
    /// From the normal curvature along the stroke: broad forms thick, tight turns thin.
    Curvature,
}

/// How ink is laid along a stroke ([FT] Fig. 4.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Ink {
    /// A solid filled outline.
    #[default]
    Filled,
    /// The outline's edges cut into regular teeth.
    Serrated,
    /// Teeth of random depth (seeded per stroke: deterministic).
    SerratedRandom,
    /// A thin filled core with a serrated outer edge.
    SerratedFilled,
    /// Dots along the centre-line, sized by the width.
    Stippled,
    /// Two thin parallel lines at the stroke's edges.
    DoubleLine,
}

/// Stroke style.
#[derive(Clone, Copy, Debug)]
pub struct StrokeStyle {
    /// Ink kind.
    pub ink: Ink,
    /// Tooth or dot spacing along the stroke, pixels (serrated and stippled inks).
    pub period_px: f64,
    /// Largest width, pixels.
    pub width_px: f64,
    /// Smallest width, pixels.
    pub min_width_px: f64,
    /// Width rule.
    pub mode: WidthMode,
    /// Taper length at the ends of open strokes, pixels.
    pub taper_px: f64,
    /// Half-window (vertices) of the moving average applied to widths.
    pub smooth: usize,
    /// Cap on the bisector offset factor `1/cos(θ/2)`.
    pub miter_limit: f64,
}

impl Default for StrokeStyle {
    fn default() -> Self {
        StrokeStyle {
            ink: Ink::Filled,
            period_px: 3.0,
            width_px: 2.4,
            min_width_px: 0.8,
            mode: WidthMode::Depth,
            taper_px: 10.0,
            smooth: 4,
            miter_limit: 2.0,
        }
    }
}

/// Set widths from per-vertex parameters in `[0, 1]` (1 = widest), smooth them, taper ends.
pub fn set_widths(stroke: &mut Stroke, style: &StrokeStyle, weight: &[f64]) {
    let n = stroke.points.len();
    let raw: Vec<f64> = (0..n)
        .map(|i| match style.mode {
            WidthMode::Constant => style.width_px,
            _ => style.min_width_px + (style.width_px - style.min_width_px) * weight[i].clamp(0.0, 1.0),
        })
        .collect();
    let k = style.smooth as isize;
    let mut w: Vec<f64> = (0..n as isize)
        .map(|i| {
            let (mut s, mut c) = (0.0, 0.0);
            for d in -k..=k {
                let j = i + d;
                let j = if stroke.closed {
                    j.rem_euclid(n as isize)
                } else if j < 0 || j >= n as isize {
                    continue;
                } else {
                    j
                };
                s += raw[j as usize];
                c += 1.0;
            }
            s / c
        })
        .collect();
    if !stroke.closed && n > 1 && style.taper_px > 0.0 {
        let mut arc = vec![0.0; n];
        for i in 1..n {
            arc[i] = arc[i - 1] + (stroke.points[i] - stroke.points[i - 1]).length();
        }
        let total = arc[n - 1];
        for i in 0..n {
            let e = arc[i].min(total - arc[i]) / style.taper_px;
            let t = e.clamp(0.0, 1.0);
            // smoothstep, but never thinner than a hairline at the very tip
            w[i] *= (t * t * (3.0 - 2.0 * t)).max(0.15);
        }
    }
    stroke.width = w;
}

/// Remove consecutive points closer than `eps` (keeping first and last), with their widths.
fn dedupe(pts: &[DVec2], w: &[f64], eps: f64) -> (Vec<DVec2>, Vec<f64>) {
    let mut p: Vec<DVec2> = Vec::with_capacity(pts.len());
    let mut ww: Vec<f64> = Vec::with_capacity(pts.len());
    for (i, (&q, &wi)) in pts.iter().zip(w).enumerate() {
        if let Some(&last) = p.last() {
            if (q - last).length() < eps && i + 1 != pts.len() {
                continue;
            }
            if (q - last).length() < eps {
                p.pop();
                ww.pop();
            }
        }
        p.push(q);
        ww.push(wi);
    }
    (p, ww)
}

fn perp(v: DVec2) -> DVec2 {
    DVec2::new(-v.y, v.x)
}

/// Offset a polyline by half its widths on both sides with angled bisectors.
/// Returns (left, right) sides, vertex for vertex.
pub fn offset_sides(pts: &[DVec2], w: &[f64], closed: bool, miter_limit: f64) -> (Vec<DVec2>, Vec<DVec2>) {
    let n = pts.len();
    let mut left = Vec::with_capacity(n);
    let mut right = Vec::with_capacity(n);
    for i in 0..n {
        let prev = if i > 0 {
            Some(pts[i - 1])
        } else if closed {
            Some(pts[n - 1])
        } else {
            None
        };
        let next = if i + 1 < n {
            Some(pts[i + 1])
        } else if closed {
            Some(pts[0])
        } else {
            None
        };
        let d0 = prev.map(|p| (pts[i] - p).normalize_or_zero());
        let d1 = next.map(|q| (q - pts[i]).normalize_or_zero());
        let (nrm, factor) = match (d0, d1) {
            (Some(a), Some(b)) => {
                let bis = perp(a + b);
                if bis.length_squared() < 1e-18 {
                    (perp(a), 1.0)
                } else {
                    let nb = bis.normalize();
                    let c = nb.dot(perp(a)).abs().max(1e-9);
                    (nb, (1.0 / c).min(miter_limit))
                }
            }
            (Some(a), None) => (perp(a), 1.0),
            (None, Some(b)) => (perp(b), 1.0),
            (None, None) => (DVec2::Y, 1.0),
        };
        let h = 0.5 * w[i] * factor;
        left.push(pts[i] + nrm * h);
        right.push(pts[i] - nrm * h);
    }
    untangle(&mut left, UNTANGLE_WINDOW);
    untangle(&mut right, UNTANGLE_WINDOW);
    (left, right)
}

/// How many segments ahead [`untangle`] looks for a crossing.
pub const UNTANGLE_WINDOW: usize = 12;

/// Remove the small loops an offset side makes on the inside of a sharp turn (where the turn's
/// segments are shorter than the offset): when segment `i` crosses a later segment `j` within
/// `window`, the vertices between them collapse onto the crossing. The vertex count is kept so
/// the two sides still correspond vertex for vertex.
pub fn untangle(side: &mut [DVec2], window: usize) {
    let n = side.len();
    let mut i = 0;
    while i + 3 < n {
        let (a, b) = (side[i], side[i + 1]);
        let mut hit = None;
        for j in (i + 2..(i + 2 + window).min(n - 1)).rev() {
            if let Some(p) = segment_crossing(a, b, side[j], side[j + 1]) {
                hit = Some((j, p));
                break;
            }
        }
        match hit {
            Some((j, p)) => {
                side[i + 1..=j].iter_mut().for_each(|v| *v = p);
                i = j;
            }
            None => i += 1,
        }
    }
}

/// The crossing point of segments `ab` and `cd` when they properly cross.
pub fn segment_crossing(a: DVec2, b: DVec2, c: DVec2, d: DVec2) -> Option<DVec2> {
    let r = b - a;
    let s = d - c;
    let den = r.perp_dot(s);
    if den.abs() < 1e-12 * (r.length_squared() + s.length_squared()).max(1e-300) {
        return None;
    }
    let t = (c - a).perp_dot(s) / den;
    let u = (c - a).perp_dot(r) / den;
    let eps = 1e-9;
    (t > eps && t < 1.0 - eps && u > eps && u < 1.0 - eps).then(|| a + r * t)
}

/// A filled dot (stipple) of radius `r` pixels, as a 12-gon.
pub fn dot(c: DVec2, r: f64) -> Vec<DVec2> {
    (0..12)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 12.0;
            c + DVec2::new(a.cos(), a.sin()) * r
        })
        .collect()
}

/// Filled outlines of the visible runs of a stroke, and of its hidden runs for "ghost"
/// drawing ([FT] Ch. 4 transparency) — call after [`set_widths`].
pub fn outline(stroke: &mut Stroke, style: &StrokeStyle) {
    stroke.fills = run_fills(stroke, style, true);
    stroke.hidden_fills = run_fills(stroke, style, false);
}

fn run_fills(stroke: &Stroke, style: &StrokeStyle, visible: bool) -> Vec<Vec<DVec2>> {
    let mut fills = vec![];
    for run in stroke.runs(visible) {
        if stroke.visible.is_empty() || stroke.visible[run.0] != visible {
            continue;
        }
        let idx = stroke.run_indices(run);
        let full_loop = stroke.closed && run.0 == 0 && run.1 == stroke.points.len() - 1;
        let pts: Vec<DVec2> = idx.iter().map(|&i| stroke.points[i]).collect();
        let ws: Vec<f64> = idx.iter().map(|&i| stroke.width[i]).collect();
        let (mut pts, mut ws) = dedupe(&pts, &ws, 1e-3);
        if full_loop && pts.len() > 2 && (pts[0] - *pts.last().unwrap()).length() < 1e-3 {
            pts.pop();
            ws.pop();
        }
        if pts.len() < 2 {
            continue;
        }
        if style.ink != Ink::Filled {
            let salt = stroke
                .points3
                .first()
                .map_or(0, |p| p.x.to_bits() ^ p.y.to_bits().rotate_left(21) ^ p.z.to_bits().rotate_left(42));
            styled_fills(&mut fills, &pts, &ws, full_loop, style, salt);
            continue;
        }
        let (l, r) = offset_sides(&pts, &ws, full_loop, style.miter_limit);
        push_band(&mut fills, l, r, full_loop);
    }
    fills
}

/// Push the band between the two offset sides of a run: one polygon for an open run, two rings
/// of opposite orientation for a closed loop (filled with the non-zero rule).
fn push_band(fills: &mut Vec<Vec<DVec2>>, left: Vec<DVec2>, mut right: Vec<DVec2>, closed: bool) {
    right.reverse();
    if closed {
        fills.push(left);
        fills.push(right);
    } else {
        let mut poly = left;
        poly.extend(right);
        fills.push(poly);
    }
}

/// Resample a polyline at spacing `h` (arc length), interpolating widths.
fn resample(pts: &[DVec2], ws: &[f64], closed: bool, h: f64) -> (Vec<DVec2>, Vec<f64>) {
    let mut p = pts.to_vec();
    let mut w = ws.to_vec();
    if closed {
        p.push(pts[0]);
        w.push(ws[0]);
    }
    let mut out = vec![p[0]];
    let mut ow = vec![w[0]];
    let mut carry = 0.0;
    for i in 0..p.len() - 1 {
        let l = (p[i + 1] - p[i]).length();
        let mut t = h - carry;
        while t <= l {
            let u = t / l;
            out.push(p[i].lerp(p[i + 1], u));
            ow.push(w[i] + (w[i + 1] - w[i]) * u);
            t += h;
        }
        carry = l - (t - h);
    }
    if !closed {
        out.push(*p.last().unwrap());
        ow.push(*w.last().unwrap());
    }
    (out, ow)
}

/// Fills for the non-solid inks of one visible run.
fn styled_fills(fills: &mut Vec<Vec<DVec2>>, pts: &[DVec2], ws: &[f64], closed: bool, style: &StrokeStyle, salt: u64) {
    let period = style.period_px.max(0.5);
    match style.ink {
        Ink::Filled => {}
        Ink::Stippled => {
            let (p, w) = resample(pts, ws, closed, period);
            for (q, wi) in p.iter().zip(&w) {
                fills.push(dot(*q, 0.5 * wi));
            }
        }
        Ink::DoubleLine => {
            let (l, r) = offset_sides(pts, ws, closed, style.miter_limit);
            let thin = vec![0.35f64.min(0.5 * style.min_width_px.max(0.2)); pts.len()];
            for side in [l, r] {
                let (a, b) = offset_sides(&side, &thin, closed, style.miter_limit);
                push_band(fills, a, b, closed);
            }
        }
        Ink::Serrated | Ink::SerratedRandom | Ink::SerratedFilled => {
            // Teeth: every other resampled vertex of the edges pulled in towards the centre.
            let (p, w) = resample(pts, ws, closed, 0.5 * period);
            let mut rng = fastrand::Rng::with_seed(salt);
            let depth: Vec<f64> = (0..p.len())
                .map(|i| {
                    if i % 2 == 0 {
                        1.0
                    } else {
                        match style.ink {
                            Ink::SerratedRandom => 0.15 + 0.6 * rng.f64(),
                            Ink::SerratedFilled => 0.55,
                            _ => 0.3,
                        }
                    }
                })
                .collect();
            let wl: Vec<f64> = w.iter().zip(&depth).map(|(wi, d)| wi * d).collect();
            let wr: Vec<f64> = if style.ink == Ink::SerratedFilled { w.clone() } else { wl.clone() };
            let (l, _) = offset_sides(&p, &wl, closed, style.miter_limit);
            let (_, r) = offset_sides(&p, &wr, closed, style.miter_limit);
            push_band(fills, l, r, closed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_ink_covers_the_stroke_and_stays_within_its_width() {
        let pts: Vec<DVec2> = (0..40).map(|i| DVec2::new(i as f64, 0.0)).collect();
        let ws = vec![2.0; 40];
        for ink in [Ink::Serrated, Ink::SerratedRandom, Ink::SerratedFilled, Ink::Stippled, Ink::DoubleLine] {
            let mut fills = vec![];
            let style = StrokeStyle { ink, ..StrokeStyle::default() };
            styled_fills(&mut fills, &pts, &ws, false, &style, 7);
            assert!(!fills.is_empty(), "{ink:?}");
            for f in &fills {
                for q in f {
                    assert!(q.y.abs() <= 1.0 + 0.35 + 1e-9, "{ink:?}: {q} outside the stroke");
                    assert!(q.x >= -1.5 && q.x <= 40.5, "{ink:?}: {q}");
                }
            }
        }
    }

    proptest::proptest! {
        /// [F05] §8: outlines have no self-overlaps at sharp turns — neither offset side of any
        /// polyline, however tight its turns relative to its width, crosses itself locally.
        #[test]
        fn offset_sides_do_not_cross_themselves(
            steps in proptest::collection::vec((0.2f64..6.0, -3.0f64..3.0), 3..40),
            width in 0.5f64..8.0,
        ) {
            let mut p = DVec2::ZERO;
            let mut heading: f64 = 0.0;
            let mut pts = vec![p];
            for &(len, turn) in &steps {
                heading += turn;
                p += DVec2::new(heading.cos(), heading.sin()) * len;
                pts.push(p);
            }
            let ws = vec![width; pts.len()];
            let (l, r) = offset_sides(&pts, &ws, false, 4.0);
            for side in [&l, &r] {
                for i in 0..side.len() - 1 {
                    for j in i + 2..(i + 2 + UNTANGLE_WINDOW).min(side.len() - 1) {
                        let x = segment_crossing(side[i], side[i + 1], side[j], side[j + 1]);
                        proptest::prop_assert!(x.is_none(), "segments {} and {} cross at {:?}", i, j, x);
                    }
                }
            }
        }
    }

    #[test]
    fn resample_spacing() {
        let pts = [DVec2::ZERO, DVec2::new(10.0, 0.0)];
        let (p, _) = resample(&pts, &[1.0, 1.0], false, 2.5);
        assert_eq!(p.len(), 6);
        assert!((p[1].x - 2.5).abs() < 1e-12 && (p[4].x - 10.0).abs() < 1e-12);
    }

    #[test]
    fn straight_line_outline_has_exact_width() {
        let pts: Vec<DVec2> = (0..5).map(|i| DVec2::new(i as f64, 0.0)).collect();
        let (l, r) = offset_sides(&pts, &[2.0; 5], false, 2.0);
        for (a, b) in l.iter().zip(&r) {
            assert!(((*a - *b).length() - 2.0).abs() < 1e-12);
        }
    }

    #[test]
    fn right_angle_uses_bisector_length() {
        let pts = [DVec2::new(0.0, 0.0), DVec2::new(1.0, 0.0), DVec2::new(1.0, 1.0)];
        let (l, _) = offset_sides(&pts, &[2.0; 3], false, 4.0);
        // At the corner the offset is w/2 / cos(45°) = sqrt(2) along the bisector.
        assert!(((l[1] - pts[1]).length() - 2f64.sqrt()).abs() < 1e-12);
    }
}
