//! Artifact removal as low-pass filtering of chains in image space ([FT] §3.1 step 3).
//!
//! A chain of silhouette edges is a signal whose low frequencies are the true contour and
//! whose high frequencies are the zig-zags of the discrete mesh. Two filters:
//! - **Chaikin** corner cutting, `n` iterations (each point pair `P_i, P_{i+1}` becomes
//!   `¾P_i + ¼P_{i+1}`, `¼P_i + ¾P_{i+1}`; open chains keep their end points). The limit is
//!   the uniform quadratic B-spline of the chain, so straight lines stay straight.
//! - A **global cubic B-spline** smoothing fit: the chain is resampled at a fixed spacing `h`
//!   (pixels), and the control points `c` minimise `Σ|B c − p|² + λ Σ|Δ²c|²` (a P-spline with
//!   a knot per sample; B evaluates the uniform cubic B-spline at the samples). `λ` comes from
//!   the user's cut-off wavelength `w` in pixels, `λ = (w / (2π h))⁴`: features longer than `w`
//!   are kept, shorter ones (zig-zags) are removed — the smoothness/fidelity trade-off. The
//!   banded normal equations are solved by a banded Cholesky factorisation in O(n). Closed
//!   chains are padded by wrapping and the middle kept, which makes the fit periodic up to a
//!   negligible edge effect.
//!
//! Filters are linear in the points, so they are applied to [`Sample`]s that carry the image
//! point, the 3D point and the arc-length parameter together; the parameter lets visibility
//! computed on the raw chain be looked up on the filtered one. Guarantees: a straight,
//! uniformly sampled line is preserved exactly (up to rounding); zig-zag amplitude shrinks
//! (tested). Not guaranteed: exact end points for the B-spline (they are weighted heavily).

use glam::{DVec2, DVec3};
use std::ops::{Add, Mul};

/// A chain point: image position, world position and arc-length parameter (pixels).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// Image position, pixels.
    pub px: DVec2,
    /// World position.
    pub p3: DVec3,
    /// Arc length along the raw chain, pixels (unwrapped for closed chains).
    pub s: f64,
}

impl Add for Sample {
    type Output = Sample;
    fn add(self, o: Sample) -> Sample {
        Sample { px: self.px + o.px, p3: self.p3 + o.p3, s: self.s + o.s }
    }
}

impl Mul<f64> for Sample {
    type Output = Sample;
    fn mul(self, k: f64) -> Sample {
        Sample { px: self.px * k, p3: self.p3 * k, s: self.s * k }
    }
}

/// Which low-pass filter to apply.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum FilterKind {
    /// No filtering (raw edges).
    None,
    /// Chaikin corner cutting.
    Chaikin,
    /// Global cubic B-spline smoothing fit.
    #[default]
    BSpline,
}

/// Filter settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterConfig {
    /// Which filter.
    pub kind: FilterKind,
    /// Chaikin iterations.
    pub chaikin_iterations: usize,
    /// B-spline cut-off wavelength, pixels: larger is smoother, smaller is more faithful.
    pub smooth_px: f64,
    /// B-spline sample spacing, pixels.
    pub spacing_px: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig { kind: FilterKind::BSpline, chaikin_iterations: 3, smooth_px: 12.0, spacing_px: 2.0 }
    }
}

/// Apply the configured filter to a chain.
pub fn filter(pts: &[Sample], closed: bool, cfg: &FilterConfig) -> Vec<Sample> {
    match cfg.kind {
        FilterKind::None => pts.to_vec(),
        FilterKind::Chaikin => chaikin(pts, closed, cfg.chaikin_iterations),
        FilterKind::BSpline => {
            let r = resample(pts, closed, cfg.spacing_px);
            let h = cfg.spacing_px.max(1e-3);
            let lambda = (cfg.smooth_px.max(0.0) / (std::f64::consts::TAU * h)).powi(4);
            bspline_smooth(&r, closed, lambda)
        }
    }
}

/// For a closed chain: the sequence with its first point repeated at the end, parameter
/// shifted by the loop length so it stays monotone.
fn wrap_end(pts: &[Sample]) -> Sample {
    let len = loop_length(pts);
    Sample { s: pts[0].s + len, ..pts[0] }
}

/// Image length of a closed chain (sum of segments including the closing one).
pub fn loop_length(pts: &[Sample]) -> f64 {
    let n = pts.len();
    (0..n).map(|i| (pts[(i + 1) % n].px - pts[i].px).length()).sum()
}

/// Chaikin corner cutting, `iters` times.
pub fn chaikin<T>(pts: &[T], closed: bool, iters: usize) -> Vec<T>
where
    T: Copy + Add<Output = T> + Mul<f64, Output = T> + Wrap,
{
    let mut cur = pts.to_vec();
    for _ in 0..iters {
        let n = cur.len();
        if n < 3 {
            break;
        }
        let mut out = Vec::with_capacity(2 * n);
        if closed {
            for i in 0..n {
                let a = cur[i];
                let b = if i + 1 < n { cur[i + 1] } else { T::wrap(&cur) };
                out.push(a * 0.75 + b * 0.25);
                out.push(a * 0.25 + b * 0.75);
            }
        } else {
            out.push(cur[0]);
            for i in 0..n - 1 {
                let (a, b) = (cur[i], cur[i + 1]);
                if i > 0 {
                    out.push(a * 0.75 + b * 0.25);
                }
                if i + 2 < n {
                    out.push(a * 0.25 + b * 0.75);
                }
            }
            out.push(cur[n - 1]);
        }
        cur = out;
    }
    cur
}

/// The point that follows the last one of a closed chain (the first, re-parameterised).
pub trait Wrap: Sized {
    /// The closing point of a closed sequence.
    fn wrap(pts: &[Self]) -> Self;
}
impl Wrap for Sample {
    fn wrap(pts: &[Sample]) -> Sample {
        wrap_end(pts)
    }
}
impl Wrap for DVec2 {
    fn wrap(pts: &[DVec2]) -> DVec2 {
        pts[0]
    }
}

/// Resample a chain at spacing `h` in the image (keeps the end points of open chains).
pub fn resample(pts: &[Sample], closed: bool, h: f64) -> Vec<Sample> {
    let h = h.max(1e-3);
    if pts.len() < 2 {
        return pts.to_vec();
    }
    let mut seq = pts.to_vec();
    if closed {
        seq.push(wrap_end(pts));
    }
    let total: f64 = seq.windows(2).map(|w| (w[1].px - w[0].px).length()).sum();
    let m = ((total / h).round() as usize).max(if closed { 3 } else { 1 });
    let step = total / m as f64;
    let mut out = Vec::with_capacity(m + 1);
    let mut seg = 0;
    let mut acc = 0.0; // arc length at seq[seg]
    let count = if closed { m } else { m + 1 };
    for k in 0..count {
        let target = k as f64 * step;
        loop {
            let l = (seq[seg + 1].px - seq[seg].px).length();
            if acc + l >= target || seg + 2 >= seq.len() {
                let u = if l > 0.0 { ((target - acc) / l).clamp(0.0, 1.0) } else { 0.0 };
                out.push(seq[seg] * (1.0 - u) + seq[seg + 1] * u);
                break;
            }
            acc += l;
            seg += 1;
        }
    }
    out
}

/// Penalised cubic B-spline fit with smoothing weight `lambda` (see module docs).
pub fn bspline_smooth(pts: &[Sample], closed: bool, lambda: f64) -> Vec<Sample> {
    let n = pts.len();
    if n < 4 || lambda <= 0.0 {
        return pts.to_vec();
    }
    if closed {
        // Pad by wrapping: the influence of the cut decays like exp(-k / λ^¼).
        let pad = ((6.0 * lambda.powf(0.25)).ceil() as usize + 4).min(4 * n);
        let len = loop_length(pts);
        let ext: Vec<Sample> = (0..n + 2 * pad)
            .map(|j| {
                let i = j as isize - pad as isize;
                let wraps = i.div_euclid(n as isize);
                let p = pts[i.rem_euclid(n as isize) as usize];
                Sample { s: p.s + wraps as f64 * len, ..p }
            })
            .collect();
        let fit = fit_open(&ext, lambda, 1.0);
        return fit[pad..pad + n].to_vec();
    }
    fit_open(pts, lambda, 1e4)
}

/// Solve `(BᵀWB + λDᵀD) c = BᵀW p` (half-bandwidth 2) and return `B c`.
// Banded matrix code reads best with explicit indices.
#[allow(clippy::needless_range_loop)]
fn fit_open(p: &[Sample], lambda: f64, end_weight: f64) -> Vec<Sample> {
    let n = p.len();
    // B rows: ends interpolate c_0 / c_{n−1}; inside (1, 4, 1)/6.
    let row = |i: usize| -> [(usize, f64); 3] {
        if i == 0 || i == n - 1 {
            [(i, 1.0), (i, 0.0), (i, 0.0)]
        } else {
            [(i - 1, 1.0 / 6.0), (i, 4.0 / 6.0), (i + 1, 1.0 / 6.0)]
        }
    };
    // Banded symmetric matrix: a[i][d] = A[i][i+d], d = 0..=2.
    let mut a = vec![[0.0f64; 3]; n];
    let mut rhs = vec![Sample::default(); n];
    for i in 0..n {
        let w = if i == 0 || i == n - 1 { end_weight } else { 1.0 };
        let r = row(i);
        for &(j, bj) in &r {
            if bj == 0.0 {
                continue;
            }
            rhs[j] = rhs[j] + p[i] * (w * bj);
            for &(k, bk) in &r {
                if bk != 0.0 && k >= j {
                    a[j][k - j] += w * bj * bk;
                }
            }
        }
    }
    for i in 1..n - 1 {
        let d = [(i - 1, 1.0), (i, -2.0), (i + 1, 1.0)];
        for &(j, dj) in &d {
            for &(k, dk) in &d {
                if k >= j {
                    a[j][k - j] += lambda * dj * dk;
                }
            }
        }
    }
    // Banded Cholesky: L with l[i][d] = L[i][i−d], d = 0..=2.
    let mut l = vec![[0.0f64; 3]; n];
    for i in 0..n {
        for d in (1..=2).rev() {
            if i < d {
                continue;
            }
            let j = i - d;
            // L[i][j] = (A[j][i] − Σ_k L[i][k] L[j][k]) / L[j][j], k < j within band.
            let mut s = a[j][d];
            for k in j.saturating_sub(2)..j {
                if i - k <= 2 {
                    s -= l[i][i - k] * l[j][j - k];
                }
            }
            l[i][d] = s / l[j][0];
        }
        let mut s = a[i][0];
        for d in 1..=2 {
            if i >= d {
                s -= l[i][d] * l[i][d];
            }
        }
        l[i][0] = s.max(1e-300).sqrt();
    }
    // Forward then backward substitution.
    let mut y = rhs;
    for i in 0..n {
        let mut s = y[i];
        for d in 1..=2 {
            if i >= d {
                s = s + y[i - d] * (-l[i][d]);
            }
        }
        y[i] = s * (1.0 / l[i][0]);
    }
    let mut c = y;
    for i in (0..n).rev() {
        let mut s = c[i];
        for d in 1..=2 {
            if i + d < n {
                s = s + c[i + d] * (-l[i + d][d]);
            }
        }
        c[i] = s * (1.0 / l[i][0]);
    }
    (0..n).map(|i| row(i).iter().fold(Sample::default(), |acc, &(j, b)| acc + c[j] * b)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize) -> Vec<Sample> {
        (0..n)
            .map(|i| {
                let t = i as f64;
                Sample { px: DVec2::new(3.0 * t, 2.0 * t + 1.0), p3: DVec3::new(t, 0.0, 0.0), s: t }
            })
            .collect()
    }

    fn zigzag(n: usize, amp: f64) -> Vec<Sample> {
        (0..n)
            .map(|i| Sample {
                px: DVec2::new(3.0 * i as f64, if i % 2 == 0 { amp } else { -amp }),
                ..Sample::default()
            })
            .collect()
    }

    fn max_dev_from_line(pts: &[Sample], a: DVec2, b: DVec2) -> f64 {
        let d = (b - a).normalize();
        pts.iter().map(|p| (p.px - a).perp_dot(d).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn straight_lines_are_preserved() {
        let l = line(30);
        let (a, b) = (l[0].px, l[29].px);
        for k in [FilterKind::Chaikin, FilterKind::BSpline] {
            let f = filter(&l, false, &FilterConfig { kind: k, ..FilterConfig::default() });
            assert!(max_dev_from_line(&f, a, b) < 1e-6, "{k:?}");
            assert!((f[0].px - a).length() < 1e-3 && (f.last().unwrap().px - b).length() < 1e-3, "{k:?}");
        }
    }

    #[test]
    fn zigzag_amplitude_shrinks() {
        let z = zigzag(60, 1.0);
        let ch = chaikin(&z, false, 3);
        let amp = |p: &[Sample]| p[5..p.len() - 5].iter().map(|q| q.px.y.abs()).fold(0.0, f64::max);
        assert!(amp(&ch) < 0.6, "{}", amp(&ch));
        // Zig-zag wavelength 6 px, half the default cut-off: reduced at least 5×.
        let bs = filter(&z, false, &FilterConfig::default());
        assert!(amp(&bs) < 0.2, "{}", amp(&bs));
        // A 60 px wave (5× the cut-off) is a feature: kept.
        let wave: Vec<Sample> = (0..200)
            .map(|i| {
                let x = i as f64;
                Sample { px: DVec2::new(x, (std::f64::consts::TAU * x / 60.0).sin()), ..Sample::default() }
            })
            .collect();
        let w = filter(&wave, false, &FilterConfig::default());
        assert!(amp(&w) > 0.9, "{}", amp(&w));
    }

    #[test]
    fn closed_circle_keeps_its_radius() {
        let n = 200;
        let pts: Vec<Sample> = (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                let r = 100.0 + if i % 2 == 0 { 0.7 } else { -0.7 };
                Sample { px: DVec2::new(r * a.cos(), r * a.sin()), s: i as f64, ..Sample::default() }
            })
            .collect();
        for k in [FilterKind::Chaikin, FilterKind::BSpline] {
            let f = filter(&pts, true, &FilterConfig { kind: k, ..FilterConfig::default() });
            let err = f.iter().map(|p| (p.px.length() - 100.0).abs()).fold(0.0, f64::max);
            // From ±0.7 px: Chaikin at least halves it, the B-spline removes most of it.
            let tol = if k == FilterKind::Chaikin { 0.37 } else { 0.15 };
            assert!(err < tol, "{k:?}: {err}");
        }
    }
}
