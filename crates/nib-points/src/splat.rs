//! Output of a shaded view: a fast point splatter and the conversion into a
//! [`nib_render::drawing::Drawing`] ([VB10] §6, the paper's "standard graphics pipeline").
//!
//! **Splatter.** Anti-aliased discs (and capsules for enhancement marks): a pixel at distance
//! `d` from the shape gets coverage `k · clamp(R + ½ − d, 0, 1)`, `R = max(r, ½)`,
//! `k = r²/(R² + 1/12)`, so a disc's summed coverage is close to `π r²` at every radius (for a
//! disc, `Σ clamp(R + ½ − d) ≈ π R² + π/12`). Composition per pixel, in this fixed layer order
//! (which reproduces what the paper gets from draw order and the depth buffer):
//! 1. z-buffer: front and silhouette points write their depth at their pixel, spread by a
//!    separable min filter over a square of half-side ≈ [`crate::shade::Radii::z`] (closest wins);
//! 2. silhouette ink (black, "over"), remembering the nearest ink depth per pixel;
//! 3. front ink where the point's depth is within [`PointImage::z_tol`] of the z-buffer (front
//!    ink on a surface hidden by nearer surface is not drawn);
//! 4. masks of front and back points in the background colour, `ink ← ink · (1 − α·cov)`
//!    (order-independent within the layer), only over ink that lies more than `z_tol` behind
//!    the mask — as the paper's depth-tested points do: hidden-line attenuation, and halos where
//!    the (larger) back masks of a near part spill over farther surface beyond its contour.
//!
//! Parallel over bands of rows: [`crate::shade::shade`] already bins the points by band (a point
//! straddling two bands is drawn in both, clipped), each band composes its own rows; the result
//! does not depend on the thread count. Each worker keeps its band buffers across bands and views
//! (fresh ones cost more in page faults than the splatting). A mask is rejected by one look-up
//! when no ink within its stencil's square lies behind it (see `compose`; exact), and on x86-64
//! with AVX2 the compositing runs in a copy compiled for it (same pixels: a test). Written by
//! hand because no crate does ordered, layered coverage splatting.
//!
//! **Drawing.** Each inked point becomes one stroke: a dot ([`StrokeClass::Stipple`] for stipple
//! points, [`StrokeClass::Interior`] for direction points, [`StrokeClass::Silhouette`] for
//! silhouette points) with a [`nib_render::stylize::dot`] fill, or a two-point silhouette mark
//! with a capsule fill. Vector formats have no per-stroke opacity here, so the mask attenuation
//! at a silhouette point (the product of `1 − α` of the masks over its pixel) scales the dot's
//! area (radius × √opacity), and points below 5% are left out; front ink failing the z-test is
//! left out. The masks themselves are not drawn.

use crate::refine::PointKind;
use crate::shade::{PointClass, PointImage, ShadeInput, BAND_ROWS};
use glam::{DVec2, DVec3};
use nib_render::camera::Camera;
use nib_render::drawing::{Drawing, Stroke, StrokeClass};
use rayon::prelude::*;

/// `⌊x⌋` without a libm call (no SSE4.1 `roundss` in the baseline target).
#[inline(always)]
fn floor_i(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x {
        i - 1
    } else {
        i
    }
}

/// `⌈x⌉` without a libm call.
#[inline(always)]
fn ceil_i(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) < x {
        i + 1
    } else {
        i
    }
}

/// Rounding of the instruction set a compose runs with: the same integers either way (floor
/// and ceiling are exact), but with SSE4.1 they are one instruction instead of four.
trait Isa {
    fn floor(x: f32) -> i32;
    fn ceil(x: f32) -> i32;
}

/// The x86-64 baseline (and other targets).
struct Baseline;

impl Isa for Baseline {
    #[inline(always)]
    fn floor(x: f32) -> i32 {
        floor_i(x)
    }
    #[inline(always)]
    fn ceil(x: f32) -> i32 {
        ceil_i(x)
    }
}

/// Inside a function compiled for SSE4.1 or later, `f32::floor` is `roundss`.
#[cfg(target_arch = "x86_64")]
struct Sse41;

#[cfg(target_arch = "x86_64")]
impl Isa for Sse41 {
    #[inline(always)]
    fn floor(x: f32) -> i32 {
        x.floor() as i32
    }
    #[inline(always)]
    fn ceil(x: f32) -> i32 {
        x.ceil() as i32
    }
}

/// An 8-bit grayscale image, row-major, 0 = ink, 255 = paper.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct GrayImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width · height` bytes.
    pub data: Vec<u8>,
}

impl GrayImage {
    /// RGBA8 (ink black on opaque white).
    pub fn to_rgba8(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(self.data.len() * 4);
        for &g in &self.data {
            v.extend_from_slice(&[g, g, g, 255]);
        }
        v
    }
}

/// Precomputed anti-aliased disc coverage for one radius at 8 × 8 sub-pixel offsets, so the
/// inner loop is a table look-up (no square root, no rounding call per pixel).
struct Stencil {
    /// Pixels from the centre pixel to the stencil's edge.
    h: i32,
    side: usize,
    /// Row stride of `data`: `side` rounded up to 4 or 8, zero-padded, so that an unclipped row
    /// is one fixed-width (vectorisable) slice; zero coverage changes no pixel.
    pw: usize,
    data: Vec<f32>,
}

/// Band buffers that stencils write carry this many extra pixels at their end, where a padded
/// row of the last image row may reach (with zero coverage).
const SLACK: usize = 8;

impl Stencil {
    const SUB: usize = 8;
    /// Coverage stencil of radius `r` (see the module docs for the coverage formula).
    fn coverage(r: f32) -> Stencil {
        let rr = r.max(0.5);
        let k = if r > 0.0 { r * r / (rr * rr + 1.0 / 12.0) } else { 0.0 };
        let e = rr + 0.5;
        Self::build(e, |d| k * (e - d).clamp(0.0, 1.0))
    }
    fn build(e: f32, f: impl Fn(f32) -> f32) -> Stencil {
        // Pixel centres sit at `di + ½ − fx`, `fx ∈ [0, 1)`: offsets up to ⌈e + ½⌉ − 1 can be hit.
        let h = (ceil_i(e + 0.5) - 1).max(0);
        let side = (2 * h + 1) as usize;
        let pw = match side {
            0..=4 => 4,
            5..=8 => 8,
            _ => side,
        };
        let mut data = vec![0f32; Self::SUB * Self::SUB * side * pw];
        for sy in 0..Self::SUB {
            for sx in 0..Self::SUB {
                let (fx, fy) = ((sx as f32 + 0.5) / Self::SUB as f32, (sy as f32 + 0.5) / Self::SUB as f32);
                let base = (sy * Self::SUB + sx) * side * pw;
                for j in 0..side {
                    for i in 0..side {
                        let dx = (i as i32 - h) as f32 + 0.5 - fx;
                        let dy = (j as i32 - h) as f32 + 0.5 - fy;
                        data[base + j * pw + i] = f((dx * dx + dy * dy).sqrt());
                    }
                }
            }
        }
        Stencil { h, side, pw, data }
    }
    /// Call `op(first pixel index in band, values)` for each row of the stencil at `c`, clipped
    /// to the band (values may be 0 at the corners). Whole rows, so that the callers' loops zip
    /// slices without bounds checks.
    #[inline(always)]
    fn apply_rows<I: Isa>(&self, band: &Band, c: [f32; 2], mut op: impl FnMut(usize, &[f32])) {
        let (ix, iy) = (I::floor(c[0]), I::floor(c[1]));
        let j0 = (band.y0 - (iy - self.h)).max(0);
        let j1 = (band.y0 + band.rows - (iy - self.h)).min(self.side as i32);
        let i0 = (-(ix - self.h)).max(0);
        let i1 = (band.w - (ix - self.h)).min(self.side as i32);
        // Band straddlers often reach the other band only with their larger shapes.
        if i0 >= i1 || j0 >= j1 {
            return;
        }
        let sx = (((c[0] - ix as f32) * Self::SUB as f32) as usize).min(Self::SUB - 1);
        let sy = (((c[1] - iy as f32) * Self::SUB as f32) as usize).min(Self::SUB - 1);
        let st = &self.data[(sy * Self::SUB + sx) * self.side * self.pw..][..self.side * self.pw];
        let row0 = (iy - self.h - band.y0) * band.w + (ix - self.h);
        // Unclipped rows go whole, padded to a compile-time width (vectorised; the callers'
        // buffers have `SLACK` pixels after the band for the last row's padding).
        match (self.pw, i0 == 0 && i1 == self.side as i32) {
            (4, true) => Self::rows_fixed::<4>(st, row0, band.w, j0, j1, op),
            (8, true) => Self::rows_fixed::<8>(st, row0, band.w, j0, j1, op),
            _ => {
                for j in j0..j1 {
                    let srow = &st[j as usize * self.pw..][..self.side];
                    op((row0 + j * band.w + i0) as usize, &srow[i0 as usize..i1 as usize]);
                }
            }
        }
    }
    #[inline(always)]
    fn rows_fixed<const S: usize>(st: &[f32], row0: i32, w: i32, j0: i32, j1: i32, mut op: impl FnMut(usize, &[f32])) {
        for j in j0..j1 {
            let srow: &[f32; S] = st[j as usize * S..][..S].try_into().expect("stencil row");
            op((row0 + j * w) as usize, srow);
        }
    }
}

/// `out[y][x] = min` of `src` over the `(2h + 1)²` square centred at `(x + h, y + h)`; `src` is
/// `sw × sh` with an apron of `h` on every side around the `w × rows` output.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn min_filter(src: &[f32], sw: usize, sh: usize, h: usize, out: &mut [f32], w: usize, rows: usize, tmp: &mut Vec<f32>) {
    // Horizontal pass into `tmp` (sh × w), then vertical into `out`.
    tmp.clear();
    tmp.resize(sh * w, f32::INFINITY);
    for y in 0..sh {
        let s = &src[y * sw..][..sw];
        let t = &mut tmp[y * w..][..w];
        // Shifted whole-row minima: vectorises, unlike a window per pixel.
        t.copy_from_slice(&s[..w]);
        for dx in 1..=2 * h {
            for (a, &b) in t.iter_mut().zip(&s[dx..dx + w]) {
                *a = a.min(b);
            }
        }
    }
    for y in 0..rows {
        let o = &mut out[y * w..][..w];
        o.copy_from_slice(&tmp[y * w..][..w]);
        for dy in 1..=2 * h {
            for (a, &b) in o.iter_mut().zip(&tmp[(y + dy) * w..][..w]) {
                *a = a.min(b);
            }
        }
    }
}

/// `out` = the maximum of a `w × rows` image (`src(y, row)` fills row `y`) over the square of
/// half-side `h` around each pixel of the `(w + 2h) × (rows + 2h)` image that extends it by `h`
/// on every side (pixels off the source count as −∞): the bound of any stencil of half-side `h`
/// centred there. Separable: rows into `tmp`, then columns.
#[inline(always)]
fn max_filter_apron(
    w: usize,
    rows: usize,
    h: usize,
    src: impl Fn(usize, &mut [f32]),
    out: &mut Vec<f32>,
    tmp: &mut Vec<f32>,
    pad: &mut Vec<f32>,
) {
    let (ow, oh) = (w + 2 * h, rows + 2 * h);
    // Horizontal: source rows padded by 2h of −∞ each side, window of 2h + 1; `tmp` keeps 2h
    // rows of −∞ above and below for the vertical pass.
    let pw = w + 4 * h;
    tmp.clear();
    tmp.resize((rows + 4 * h) * ow, f32::NEG_INFINITY);
    pad.clear();
    pad.resize(pw, f32::NEG_INFINITY);
    for y in 0..rows {
        src(y, &mut pad[2 * h..2 * h + w]);
        let t = &mut tmp[(y + 2 * h) * ow..][..ow];
        t.copy_from_slice(&pad[..ow]);
        for dx in 1..=2 * h {
            for (a, &b) in t.iter_mut().zip(&pad[dx..dx + ow]) {
                *a = a.max(b);
            }
        }
    }
    out.clear();
    out.resize(oh * ow, f32::NEG_INFINITY);
    for y in 0..oh {
        let o = &mut out[y * ow..][..ow];
        o.copy_from_slice(&tmp[y * ow..][..ow]);
        for dy in 1..=2 * h {
            for (a, &b) in o.iter_mut().zip(&tmp[(y + dy) * ow..][..ow]) {
                *a = a.max(b);
            }
        }
    }
}

/// Per-band buffers of the splatter, reused from band to band by each worker (fresh pages
/// per band cost more than the splatting at this size).
#[derive(Default)]
struct BandBufs {
    ink: Vec<f32>,
    zb: Vec<f32>,
    ink_depth: Vec<f32>,
    trans: Vec<f32>,
    zc: Vec<f32>,
    tmp: Vec<f32>,
    /// The mask rejection bounds (deepest ink, deepest hidden ink, around each pixel) and
    /// their filter's scratch.
    cols: (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>),
}

impl BandBufs {
    fn reset(&mut self, n: usize, trans: bool) {
        fn fill(v: &mut Vec<f32>, n: usize, x: f32) {
            v.clear();
            v.resize(n, x);
        }
        fill(&mut self.ink, n + SLACK, 0.0);
        // The z-buffer is overwritten by the min filter, all but the slack.
        self.zb.resize(n, f32::INFINITY);
        self.zb.truncate(n);
        self.zb.resize(n + SLACK, f32::INFINITY);
        fill(&mut self.ink_depth, n + SLACK, f32::INFINITY);
        fill(&mut self.trans, if trans { n + SLACK } else { 0 }, 1.0);
    }
}

thread_local! {
    /// Each worker's band buffers, kept across bands and views: fresh ones cost page faults
    /// that took longer than the splatting. Every band resets what it reads, so the result does
    /// not depend on which thread drew which band before.
    static BAND_BUFS: std::cell::RefCell<BandBufs> = std::cell::RefCell::new(BandBufs::default());
}

/// The coverage stencils of one view's radii (built once per view).
struct Stencils {
    front: Stencil,
    sil: Stencil,
    front_mask: Stencil,
    back_mask: Stencil,
}

impl Stencils {
    fn new(r: &crate::shade::Radii) -> Stencils {
        Stencils {
            front: Stencil::coverage(r.front_ink),
            sil: Stencil::coverage(r.silhouette_ink),
            front_mask: Stencil::coverage(r.front_mask),
            back_mask: Stencil::coverage(r.back_mask),
        }
    }
}

/// Rasterise a shaded view.
pub fn splat(img: &PointImage) -> GrayImage {
    let mut out = GrayImage::default();
    splat_into(img, &mut out);
    out
}

/// [`splat`] into a caller-owned image (its buffer is reused).
pub fn splat_into(img: &PointImage, out: &mut GrayImage) {
    let (w, h) = (img.width as usize, img.height as usize);
    out.width = img.width;
    out.height = img.height;
    // Every band writes all of its pixels: a reused buffer needs no clearing.
    out.data.resize(w * h, 255);
    if w == 0 || h == 0 {
        return;
    }
    let st = Stencils::new(&img.radii);
    out.data.par_chunks_mut(BAND_ROWS * w).enumerate().for_each(|(b, rows)| {
        crate::shade::with_scratch(&BAND_BUFS, |bufs| {
            let nrows = rows.len() / w;
            bufs.reset(nrows * w, false);
            compose(img, &st, b, nrows, w, bufs, false);
            for (o, &v) in rows.iter_mut().zip(&bufs.ink) {
                // In [0.5, 255.5] (or NaN → 0): through `i32`, which vectorises.
                *o = (255.0 * (1.0 - v.clamp(0.0, 1.0)) + 0.5) as i32 as u8;
            }
        })
    });
}

/// Ink coverage in `[0, 1]` per pixel (row-major), before quantisation.
pub fn coverage(img: &PointImage) -> Vec<f32> {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut ink = vec![0f32; w * h];
    if w == 0 || h == 0 {
        return ink;
    }
    let st = Stencils::new(&img.radii);
    ink.par_chunks_mut(BAND_ROWS * w).enumerate().for_each(|(b, rows)| {
        crate::shade::with_scratch(&BAND_BUFS, |bufs| {
            let nrows = rows.len() / w;
            bufs.reset(nrows * w, false);
            compose(img, &st, b, nrows, w, bufs, false);
            rows.copy_from_slice(&bufs.ink[..rows.len()]);
        })
    });
    ink
}

/// Compose the layers of band `b`: z-buffer, ink (silhouette, then z-tested front ink), then
/// masks over the ink behind them. With `to_trans`, masks multiply into `bufs.trans` instead of
/// `bufs.ink` (to measure the attenuation at each point).
fn compose(img: &PointImage, st: &Stencils, b: usize, nrows: usize, w: usize, bufs: &mut BandBufs, to_trans: bool) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has the features `compose_avx2` is compiled for.
        return unsafe { compose_avx2(img, st, b, nrows, w, bufs, to_trans) };
    }
    compose_with::<Baseline, true>(img, st, b, nrows, w, bufs, to_trans)
}

/// [`compose`] compiled for AVX2 (wider filters, one-instruction rounding): the same pixels,
/// since nothing here contracts or reassociates floating-point operations.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn compose_avx2(
    img: &PointImage,
    st: &Stencils,
    b: usize,
    nrows: usize,
    w: usize,
    bufs: &mut BandBufs,
    to_trans: bool,
) {
    compose_with::<Sse41, true>(img, st, b, nrows, w, bufs, to_trans)
}

/// With `REJECT` = false every mask is applied (the reference the rejection test compares to).
#[inline(always)]
fn compose_with<I: Isa, const REJECT: bool>(
    img: &PointImage,
    st: &Stencils,
    b: usize,
    nrows: usize,
    w: usize,
    bufs: &mut BandBufs,
    to_trans: bool,
) {
    let band = Band { y0: (b * BAND_ROWS) as i32, rows: nrows as i32, w: w as i32 };
    let r = img.radii;
    let (st_front, st_sil, st_fm, st_bm) = (&st.front, &st.sil, &st.front_mask, &st.back_mask);
    let tol = img.z_tol;
    let BandBufs { ink, zb, ink_depth, trans, zc, tmp, cols: bufs_cols } = bufs;
    // 1. z-buffer: each point writes its depth at its centre pixel (in a band buffer with an
    // apron of `hz` rows), then a separable min filter over the stencil's square spreads it:
    // O(pixels) vectorisable work instead of a disc per point. The footprint is the square of
    // half-side `hz` ≈ the z radius (a square covers the gaps between points at least as well).
    let hz = (r.z.round() as i32).max(0);
    let (zw, zh) = (w + 2 * hz as usize, nrows + 2 * hz as usize);
    zc.clear();
    zc.resize(zw * zh, f32::INFINITY);
    for list in img.band(b) {
        for p in list {
            if p.class != PointClass::Back {
                let (x, y) = (I::floor(p.px[0]) + hz, I::floor(p.px[1]) - band.y0 + hz);
                if x >= 0 && y >= 0 && (x as usize) < zw && (y as usize) < zh {
                    let k = y as usize * zw + x as usize;
                    zc[k] = zc[k].min(p.depth);
                }
            }
        }
    }
    min_filter(zc, zw, zh, hz as usize, zb, w, nrows, tmp);
    // 2. ink: silhouette points always, front points where the z-buffer shows their surface.
    for list in img.band(b) {
        for p in list {
            if p.ink == 0 || p.class == PointClass::Back {
                continue;
            }
            let (a, d) = (p.ink_opacity(), p.depth);
            if p.class == PointClass::Silhouette && p.mark != [0, 0] {
                band.raster::<I>(p.px, p.mark_px(), r.silhouette_ink, |k, c| {
                    ink[k] += a * c * (1.0 - ink[k]);
                    ink_depth[k] = ink_depth[k].min(d);
                });
            } else {
                let front = p.class == PointClass::Front;
                let st = if front { st_front } else { st_sil };
                // Front ink only where the z-buffer shows its surface (silhouettes: always).
                st.apply_rows::<I>(&band, p.px, |k0, vals| {
                    let n = vals.len();
                    let px = ink[k0..k0 + n].iter_mut().zip(&mut ink_depth[k0..k0 + n]).zip(&zb[k0..k0 + n]);
                    // Branch-free (the zero corners of a stencil are unpredictable): `c = 0`
                    // adds exactly 0 to the ink and must not mark the depth.
                    for (&c, ((i, id), &z)) in vals.iter().zip(px) {
                        let on = (c > 0.0) & (!front | (d <= z + tol));
                        let add = a * c * (1.0 - *i);
                        *i += if on { add } else { 0.0 };
                        *id = if on { id.min(d) } else { *id };
                    }
                });
            }
        }
    }
    // 3. masks, over the ink they are in front of. Most masks have no ink behind them, and a
    // per-pixel bound rejects those without touching their stencil: the deepest ink within the
    // stencil's square around each pixel (a separable max filter). A back mask needs ink deeper
    // than itself (none inside a closed surface's image); a front mask whose stencil's support
    // lies inside the z-buffer footprint (half-side `hz` pixels around its own pixel, where its
    // own depth was written) covers only pixels whose z-buffer is at most its own depth, so it
    // can only act on *hidden* ink, ink more than `tol` behind the z-buffer. Exact: a rejected
    // mask would have changed no pixel.
    let front_hidden_only = st_fm.h <= hz;
    let (deep_any, deep_hidden, deep_tmp, pad) =
        (&mut bufs_cols.0, &mut bufs_cols.1, &mut bufs_cols.2, &mut bufs_cols.3);
    // `ink_depth` is +∞ where no ink was drawn: those pixels count as −∞ (nothing to act on).
    let any_of = |y: usize, row: &mut [f32]| {
        for (v, &d) in row.iter_mut().zip(&ink_depth[y * w..][..w]) {
            *v = if d < f32::INFINITY { d } else { f32::NEG_INFINITY };
        }
    };
    let hidden_of = |y: usize, row: &mut [f32]| {
        for ((v, &d), &z) in row.iter_mut().zip(&ink_depth[y * w..][..w]).zip(&zb[y * w..][..w]) {
            *v = if d < f32::INFINITY && d > z + tol { d } else { f32::NEG_INFINITY };
        }
    };
    let (hb, hf) = (st_bm.h.max(0) as usize, st_fm.h.max(0) as usize);
    max_filter_apron(w, nrows, hb, any_of, deep_any, deep_tmp, pad);
    if front_hidden_only {
        max_filter_apron(w, nrows, hf, hidden_of, deep_hidden, deep_tmp, pad);
    } else {
        max_filter_apron(w, nrows, hf, any_of, deep_hidden, deep_tmp, pad);
    }
    let target: &mut [f32] = if to_trans { trans } else { ink };
    for list in img.band(b) {
        for p in list {
            if p.mask == 0 {
                continue;
            }
            let (a, d) = (p.mask_opacity(), p.depth + tol);
            let back = p.class == PointClass::Back;
            let (deep, hm, st) = if back { (&*deep_any, hb, st_bm) } else { (&*deep_hidden, hf, st_fm) };
            // The stencil covers the square of half-side `hm` around the pixel of its centre.
            let (x, y) = (I::floor(p.px[0]) + hm as i32, I::floor(p.px[1]) - band.y0 + hm as i32);
            let (dw, dh) = (w + 2 * hm, nrows + 2 * hm);
            let outside = x < 0 || y < 0 || x as usize >= dw || y as usize >= dh;
            if REJECT && (outside || !(deep[y as usize * dw + x as usize] > d)) {
                continue;
            }
            st.apply_rows::<I>(&band, p.px, |k0, vals| {
                let n = vals.len();
                for (&c, (t, &id)) in vals.iter().zip(target[k0..k0 + n].iter_mut().zip(&ink_depth[k0..k0 + n])) {
                    *t *= if d < id { 1.0 - a * c } else { 1.0 };
                }
            });
        }
    }
}

struct Band {
    y0: i32,
    rows: i32,
    w: i32,
}

impl Band {
    /// Call `op(pixel index in band, coverage)` for the capsule `c ± m` of radius `r`.
    #[inline(always)]
    fn raster<I: Isa>(&self, c: [f32; 2], m: [f32; 2], r: f32, mut op: impl FnMut(usize, f32)) {
        if !(r > 0.0) {
            return;
        }
        let rr = r.max(0.5);
        let k = r * r / (rr * rr + 1.0 / 12.0);
        let e = rr + 0.5;
        let (mx, my) = (m[0].abs(), m[1].abs());
        let seg = m[0] * m[0] + m[1] * m[1];
        if seg == 0.0 {
            // A disc: walk the exact span of each row; sqrt only in the anti-aliased rim.
            let inner2 = (rr - 0.5) * (rr - 0.5);
            self.spans::<I>(c, e, |row, x0, x1, dy2| {
                for x in x0..=x1 {
                    let dx = x as f32 + 0.5 - c[0];
                    let d2 = dx * dx + dy2;
                    let cov = if d2 <= inner2 { 1.0 } else { (e - d2.sqrt()).clamp(0.0, 1.0) };
                    if cov > 0.0 {
                        op(row + x as usize, k * cov);
                    }
                }
            });
            return;
        }
        let x0 = I::floor(c[0] - mx - e).max(0);
        let x1 = I::ceil(c[0] + mx + e).min(self.w - 1);
        let y0 = I::floor(c[1] - my - e).max(self.y0);
        let y1 = I::ceil(c[1] + my + e).min(self.y0 + self.rows - 1);
        for y in y0..=y1 {
            let py = y as f32 + 0.5 - c[1];
            let row = ((y - self.y0) * self.w) as usize;
            for x in x0..=x1 {
                let px = x as f32 + 0.5 - c[0];
                // Distance to the segment from −m to m.
                let t = ((px * m[0] + py * m[1]) / seg).clamp(-1.0, 1.0);
                let (qx, qy) = (px - t * m[0], py - t * m[1]);
                let cov = (e - (qx * qx + qy * qy).sqrt()).clamp(0.0, 1.0);
                if cov > 0.0 {
                    op(row + x as usize, k * cov);
                }
            }
        }
    }

    /// Row spans of the pixels whose centres lie within `e` of `c`, clipped to the band:
    /// `op(row offset, x0, x1, dy²)`.
    #[inline(always)]
    fn spans<I: Isa>(&self, c: [f32; 2], e: f32, mut op: impl FnMut(usize, i32, i32, f32)) {
        let y0 = I::ceil(c[1] - e - 0.5).max(self.y0);
        let y1 = I::floor(c[1] + e - 0.5).min(self.y0 + self.rows - 1);
        for y in y0..=y1 {
            let dy = y as f32 + 0.5 - c[1];
            let s2 = e * e - dy * dy;
            if s2 < 0.0 {
                continue;
            }
            let s = s2.sqrt();
            let x0 = I::ceil(c[0] - s - 0.5).max(0);
            let x1 = I::floor(c[0] + s - 0.5).min(self.w - 1);
            if x0 <= x1 {
                op(((y - self.y0) * self.w) as usize, x0, x1, dy * dy);
            }
        }
    }
}

/// Per-point drawing decision: effective ink opacity of every entry (0: not drawn), per chunk.
fn effective_opacity(img: &PointImage) -> Vec<Vec<Vec<f32>>> {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut eff: Vec<Vec<Vec<f32>>> =
        img.chunks.iter().map(|c| c.iter().map(|l| vec![0f32; l.len()]).collect()).collect();
    if w == 0 || h == 0 {
        return eff;
    }
    // Per band: z-buffer and mask transmittance, then a look-up at each point's own pixel.
    let st = Stencils::new(&img.radii);
    let per_band: Vec<Vec<(u64, f32)>> = (0..img.bands())
        .into_par_iter()
        .map_init(BandBufs::default, |bufs, b| {
            let y0 = b * BAND_ROWS;
            let nrows = BAND_ROWS.min(h - y0);
            bufs.reset(nrows * w, true);
            compose(img, &st, b, nrows, w, bufs, true);
            let mut v = Vec::new();
            for (c, list) in img.band(b).enumerate() {
                for (j, p) in list.iter().enumerate() {
                    let (x, y) = (floor_i(p.px[0]) as i64, floor_i(p.px[1]) as i64);
                    if p.ink == 0 || x < 0 || x >= w as i64 || y < y0 as i64 || y >= (y0 + nrows) as i64 {
                        continue;
                    }
                    let k = (y as usize - y0) * w + x as usize;
                    let o = match p.class {
                        PointClass::Silhouette => p.ink_opacity() * bufs.trans[k],
                        PointClass::Front if p.depth <= bufs.zb[k] + img.z_tol => p.ink_opacity() * bufs.trans[k],
                        _ => 0.0,
                    };
                    eff_push(&mut v, c, j, o);
                }
            }
            v
        })
        .collect();
    for (b, v) in per_band.into_iter().enumerate() {
        for (cj, o) in v {
            eff[(cj >> 32) as usize][b][(cj & 0xffff_ffff) as usize] = o;
        }
    }
    eff
}

/// Record opacity `o` of entry `j` of chunk `c` (one word per key).
#[inline]
fn eff_push(v: &mut Vec<(u64, f32)>, c: usize, j: usize, o: f32) {
    v.push(((c as u64) << 32 | j as u64, o));
}

/// The capsule polygon of a mark from `a` to `b` with radius `r` (two half 12-gons).
fn capsule(a: DVec2, b: DVec2, r: f64) -> Vec<DVec2> {
    let d = (b - a).normalize_or(DVec2::X);
    let n = DVec2::new(-d.y, d.x);
    let mut v = Vec::with_capacity(14);
    for k in 0..=6 {
        let t = std::f64::consts::PI * k as f64 / 6.0;
        v.push(b + (n * t.cos() + d * t.sin()) * r);
    }
    for k in 0..=6 {
        let t = std::f64::consts::PI * k as f64 / 6.0;
        v.push(a + (-n * t.cos() - d * t.sin()) * r);
    }
    v
}

impl PointImage {
    /// The view as a [`Drawing`] (see the module docs); `cam` is recorded in it, `points` (the
    /// input of [`crate::shade::shade`]) gives each stroke its 3D point (else the origin).
    pub fn to_drawing(&self, cam: &Camera, points: Option<&ShadeInput>) -> Drawing {
        let eff = effective_opacity(self);
        let mut strokes = Vec::new();
        for (p, &o) in self.chunks.iter().flatten().flatten().zip(eff.iter().flatten().flatten()) {
            {
                // A point is looked up in the band of its own pixel, which may hold its duplicate.
                if o < 0.05 {
                    continue;
                }
                let r = self.radii.ink(p.class) as f64 * (o as f64).sqrt();
                let c = DVec2::new(p.px[0] as f64, p.px[1] as f64);
                let class = match (p.class, p.kind) {
                    (PointClass::Silhouette, _) => StrokeClass::Silhouette,
                    (_, PointKind::Stipple) => StrokeClass::Stipple,
                    _ => StrokeClass::Interior,
                };
                let mk = p.mark_px();
                let m = DVec2::new(mk[0] as f64, mk[1] as f64);
                let x3 = points.and_then(|s| s.pos(p.index as usize)).map_or(DVec3::ZERO, |v| v.as_dvec3());
                let st = if m != DVec2::ZERO {
                    let (a, b) = (c - m, c + m);
                    Stroke {
                        class: Some(class),
                        points: vec![a, b],
                        points3: vec![x3; 2],
                        width: vec![2.0 * r; 2],
                        visible: vec![true; 2],
                        closed: false,
                        fills: vec![capsule(a, b, r)],
                        hidden_fills: vec![],
                    }
                } else {
                    Stroke {
                        class: Some(class),
                        points: vec![c],
                        points3: vec![x3],
                        width: vec![2.0 * r],
                        visible: vec![true],
                        closed: false,
                        fills: vec![nib_render::stylize::dot(c, r)],
                        hidden_fills: vec![],
                    }
                };
                strokes.push(st);
            }
        }
        // Writers draw in stroke order: tone under silhouettes.
        strokes.sort_by_key(|s| match s.class() {
            StrokeClass::Stipple => 0,
            StrokeClass::Interior => 1,
            StrokeClass::Feature => 2,
            StrokeClass::Silhouette => 3,
        });
        Drawing { camera: Some(*cam), strokes }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shade::{Radii, ShadedPoint};

    /// Random points of every class, with marks, masks and depths, some off the image.
    fn random_view(seed: u64) -> PointImage {
        let mut rng = fastrand::Rng::with_seed(seed);
        let (w, h) = (97u32, 150u32);
        let pts: Vec<ShadedPoint> = (0..3000)
            .map(|i| {
                let class = [PointClass::Front, PointClass::Back, PointClass::Silhouette][rng.usize(0..3)];
                let mark = if class == PointClass::Silhouette && rng.bool() {
                    [rng.i16(-200..200), rng.i16(-200..200)]
                } else {
                    [0, 0]
                };
                ShadedPoint {
                    px: [rng.f32() * (w as f32 + 20.0) - 10.0, rng.f32() * (h as f32 + 20.0) - 10.0],
                    depth: 1.0 + rng.f32(),
                    index: i,
                    mark,
                    ink: if class == PointClass::Back { 0 } else { rng.u8(..) },
                    mask: rng.u8(..),
                    class,
                    kind: PointKind::Stipple,
                    duplicate: false,
                }
            })
            .collect();
        let radii = Radii { front_ink: 0.6, silhouette_ink: 0.9, front_mask: 1.3, back_mask: 2.6, z: 1.2 };
        PointImage::from_points(w, h, radii, 0.05, &pts)
    }

    #[test]
    fn every_instruction_set_and_the_mask_rejection_compose_the_same_bits() {
        for seed in 0..4 {
            let img = random_view(seed);
            let (w, h) = (img.width as usize, img.height as usize);
            let st = Stencils::new(&img.radii);
            for b in 0..img.bands() {
                let nrows = BAND_ROWS.min(h - b * BAND_ROWS);
                let (mut fast, mut base) = (BandBufs::default(), BandBufs::default());
                for (bufs, to_trans) in [(&mut fast, false), (&mut base, false)] {
                    bufs.reset(nrows * w, to_trans);
                }
                compose(&img, &st, b, nrows, w, &mut fast, false);
                compose_with::<Baseline, true>(&img, &st, b, nrows, w, &mut base, false);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
                assert_eq!(bits(&fast.ink), bits(&base.ink), "seed {seed}, band {b}");
                // Rejecting masks by the ink-depth bound changes no pixel.
                let mut all = BandBufs::default();
                all.reset(nrows * w, false);
                compose_with::<Baseline, false>(&img, &st, b, nrows, w, &mut all, false);
                assert_eq!(bits(&all.ink), bits(&base.ink), "mask rejection, seed {seed}, band {b}");
                assert!(fast.ink.iter().any(|&v| v > 0.0));
            }
        }
    }
}
