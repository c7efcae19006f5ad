//! Per-view rendering of render points: [VB10] §6.
//!
//! **Classification** (§6): `ν = n·v` with `v` = [`Camera::view_dir`], the unit vector *from
//! the eye towards the point* (so a normal facing the eye has `ν < 0`). With a threshold
//! `δ > 0`: front if `ν < −δ`, back if `ν > δ`, silhouette otherwise — the paper's convention.
//!
//! **Hidden-line attenuation** (§6.1): front and back points are drawn in the background colour
//! as *masks* with opacity `α_f = |ν|^{2λ}` and `α_b = 0.2 (ln(ν − 0.05) + 5) λ` (clamped to
//! `[0, 1]`, and 0 where `ν ≤ 0.05`, outside the log's domain); `λ = 0` draws no masks, so every
//! silhouette point shows. Silhouette points are always drawn in ink. Enhancement draws a
//! thicker mark along `n × v`. Halo: back masks are `halo_scale` times larger (and scaled with
//! the zoom like the tone), which leaves a white rim where an interior contour passes in front
//! of farther surface.
//!
//! **Tone** (§6.2): each point has a fixed `ξ ∈ [0, 1)`. A front point is inked only when
//! `ξ < P`, `P = (1 − τ_light) · P_depth · P_zoom · P_style`, with `τ_light = max(n·l, 0)^λ_l`
//! (lit regions keep fewer points: the paper's "drawn only if u ≥ τ" with `u = 1 − ξ`), the
//! depth factor `P_depth = 1 − ln(d/d_min)/ln(d_max/d_min)` clamped to `[0, 1]` (farther →
//! fewer; also applied to silhouette points), the zoom factor `P_zoom = exp(−rate (1/z − 1))`
//! capped at 1 with `z` = reference world-per-pixel / current world-per-pixel at the model
//! centre, and the local style weight. One `ξ` tested against a product is a single uniform
//! test of independent factors, and the kept set shrinks monotonically in each factor (coherent
//! tone while the light or camera moves).
//!
//! **Local style** (§6.3): spheres with a style and a decay `G = 1 − (d/r)²` or
//! `exp(−4 (d/r)²)`, 0 outside. A point takes the sphere of largest `G` (first on ties); its
//! kind is drawn with probability `G·[sphere style allows it] + (1 − G)·[global style allows it]`.
//!
//! Output: a compact [`PointImage`] (one 28-byte [`ShadedPoint`] per point that leaves a trace,
//! already binned by bands of [`BAND_ROWS`] image rows for the splatter), which
//! [`crate::splat`] rasterises and [`PointImage::to_drawing`] turns into a
//! [`nib_render::drawing::Drawing`]. Occlusion of front ink by nearer front surface is resolved
//! in the splatter by a point z-buffer (the paper relies on the GPU's depth buffer); nothing here
//! casts rays. Runs in parallel over fixed chunks of points (deterministic), in `f32`.
//!
//! **Back-point cull.** A back point only ever draws its mask, and a mask acts only on ink more
//! than `z_tol` behind it. On a closed surface most back points have no ink behind them, so a
//! second pass drops them before binning, against a conservative per-tile bound on the ink's
//! depth ([`InkDepthGrid`]): the image is bit-identical with and without the cull (a property
//! test), and the splatter handles a third to a half of the points it used to.
//! [`shade_into`] reuses the image's and a [`ShadeBuffers`]' memory between views.

use crate::refine::{PointKind, RenderPoints};
use glam::{DVec3, Vec3};
use nib_render::camera::{Camera, Projection};
use rayon::prelude::*;

/// `x.max(m)` for a non-NaN `m`, as one `maxss` (std's `max` pays for NaN handling in `m` too):
/// the same value, NaN `x` included (both give `m`), up to the sign of a zero result.
#[inline(always)]
pub(crate) fn fmax(x: f32, m: f32) -> f32 {
    if x > m {
        x
    } else {
        m
    }
}

/// `x.min(m)` for a non-NaN `m`, as one `minss` (see [`fmax`]).
#[inline(always)]
pub(crate) fn fmin(x: f32, m: f32) -> f32 {
    if x < m {
        x
    } else {
        m
    }
}

/// Classification of a point for one view.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PointClass {
    /// `ν < −δ`: faces the eye.
    Front,
    /// `ν > δ`: faces away.
    Back,
    /// `|ν| ≤ δ`.
    Silhouette,
}

/// What is drawn ([VB10] §6.3's styles).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// Silhouettes only (no tone points).
    Silhouettes,
    /// Stipple points.
    Stippling,
    /// Points along the first direction.
    FirstDirection,
    /// Points along the second direction.
    SecondDirection,
    /// Both directions.
    BothDirections,
    /// Everything.
    All,
}

impl Style {
    /// Whether front points of `kind` are drawn in this style.
    pub fn allows(self, kind: PointKind) -> bool {
        match self {
            Style::Silhouettes => false,
            Style::Stippling => kind == PointKind::Stipple,
            Style::FirstDirection => kind == PointKind::Dir1,
            Style::SecondDirection => kind == PointKind::Dir2,
            Style::BothDirections => kind != PointKind::Stipple,
            Style::All => true,
        }
    }
}

/// Decay of a local style sphere.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decay {
    /// `G = 1 − (d/r)²`.
    Quadratic,
    /// `G = exp(−4 (d/r)²)`.
    Exponential,
}

/// A local style sphere (§6.3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalStyle {
    /// Centre, world.
    pub center: DVec3,
    /// Radius, world.
    pub radius: f64,
    /// Style inside.
    pub style: Style,
    /// Decay from the centre.
    pub decay: Decay,
}

impl LocalStyle {
    /// The drawing probability `G(d)` at world point `p` (0 outside the sphere).
    pub fn weight(&self, p: DVec3) -> f64 {
        let q = p.distance_squared(self.center) / (self.radius * self.radius).max(1e-300);
        if !(q <= 1.0) {
            return 0.0;
        }
        match self.decay {
            Decay::Quadratic => 1.0 - q,
            Decay::Exponential => (-4.0 * q).exp(),
        }
    }
}

/// Depth attenuation range (`None` ends: the model's bounding sphere as seen from the camera).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DepthRange {
    /// `d_min`: attenuation starts here.
    pub near: Option<f64>,
    /// `d_max`: nothing is drawn beyond.
    pub far: Option<f64>,
}

/// Tone scaling with zoom (§6.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ZoomScaling {
    /// World units per pixel at the model centre at which the tone is as designed (`z = 1`).
    pub reference_world_per_px: f64,
    /// Rate of the exponential.
    pub rate: f64,
}

/// Per-view settings ([VB10] §6).
#[derive(Clone, Debug, PartialEq)]
pub struct ShadeConfig {
    /// Silhouette threshold `δ` on `|n·v|`.
    pub delta: f64,
    /// Hidden-line attenuation `λ` (0: none).
    pub hla_lambda: f64,
    /// Ink dot radius of front points, pixels.
    pub point_radius_px: f64,
    /// Ink dot radius of silhouette points, pixels.
    pub silhouette_radius_px: f64,
    /// Mask radius of front and back points, pixels (`None`: 0.75 × the point spacing in
    /// pixels at the model centre, at least 1, so that the masks cover the surface).
    pub mask_radius_px: Option<f64>,
    /// Back masks are this much larger (halo).
    pub halo_scale: f64,
    /// Draw silhouette points as marks along `n × v`.
    pub silhouette_enhance: bool,
    /// Length of an enhancement mark, pixels.
    pub enhance_length_px: f64,
    /// Half-width (radius) of an enhancement mark, pixels.
    pub enhance_radius_px: f64,
    /// Direction *towards* the light, world (`None`: no lighting tone).
    pub light: Option<DVec3>,
    /// Lighting exponent `λ` of `τ = (n·l)^λ`.
    pub light_exponent: f64,
    /// Depth attenuation (`None`: off).
    pub depth: Option<DepthRange>,
    /// Tone scaling with zoom (`None`: off).
    pub zoom: Option<ZoomScaling>,
    /// Global style.
    pub style: Style,
    /// Local style spheres.
    pub spheres: Vec<LocalStyle>,
    /// Ink opacity of dots and marks.
    pub ink_opacity: f64,
    /// Points per parallel work item (fixed: does not change the output).
    pub chunk: usize,
}

impl Default for ShadeConfig {
    fn default() -> Self {
        ShadeConfig {
            delta: 0.1,
            hla_lambda: 1.0,
            point_radius_px: 0.6,
            silhouette_radius_px: 0.8,
            mask_radius_px: None,
            halo_scale: 2.0,
            silhouette_enhance: false,
            enhance_length_px: 4.0,
            enhance_radius_px: 0.9,
            light: Some(DVec3::new(-1.0, 1.0, 1.0)),
            light_exponent: 1.0,
            depth: None,
            zoom: None,
            style: Style::All,
            spheres: Vec::new(),
            ink_opacity: 1.0,
            chunk: 8192,
        }
    }
}

/// One point's trace in one view: 28 bytes, since a view moves hundreds of thousands of them.
///
/// Radii depend only on the class and are kept once in [`PointImage::radii`]; opacities are
/// quantised to 1/255, the mark vector to 1/64 pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadedPoint {
    /// Image position, pixels.
    pub px: [f32; 2],
    /// Depth along the view axis, world.
    pub depth: f32,
    /// Index of the render point.
    pub index: u32,
    /// Half of the enhancement mark's image vector in 1/64 pixel (zero: a round dot).
    pub mark: [i16; 2],
    /// Ink opacity × 255 (0: no ink).
    pub ink: u8,
    /// Mask opacity × 255 (0: no mask).
    pub mask: u8,
    /// Class.
    pub class: PointClass,
    /// Kind.
    pub kind: PointKind,
    /// True for the copy of a point in a second band of rows (the splatter's binning); skipped
    /// by [`PointImage::points`].
    pub duplicate: bool,
}

impl ShadedPoint {
    /// Ink opacity in `[0, 1]`.
    #[inline]
    pub fn ink_opacity(&self) -> f32 {
        self.ink as f32 * (1.0 / 255.0)
    }
    /// Mask opacity in `[0, 1]`.
    #[inline]
    pub fn mask_opacity(&self) -> f32 {
        self.mask as f32 * (1.0 / 255.0)
    }
    /// Half of the mark's image vector, pixels.
    #[inline]
    pub fn mark_px(&self) -> [f32; 2] {
        [self.mark[0] as f32 * (1.0 / 64.0), self.mark[1] as f32 * (1.0 / 64.0)]
    }
}

/// Radii of one view by class, pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Radii {
    /// Ink dot of a front point.
    pub front_ink: f32,
    /// Ink dot (or mark half-width) of a silhouette point.
    pub silhouette_ink: f32,
    /// Mask of a front point.
    pub front_mask: f32,
    /// Mask of a back point (halo).
    pub back_mask: f32,
    /// Z-buffer footprint of front and silhouette points.
    pub z: f32,
}

impl Radii {
    /// Ink radius of a class.
    #[inline]
    pub fn ink(&self, c: PointClass) -> f32 {
        match c {
            PointClass::Silhouette => self.silhouette_ink,
            _ => self.front_ink,
        }
    }
    /// Mask radius of a class.
    #[inline]
    pub fn mask(&self, c: PointClass) -> f32 {
        match c {
            PointClass::Back => self.back_mask,
            _ => self.front_mask,
        }
    }
    /// The farthest a point's shapes reach from its centre (plus the anti-aliasing rim).
    pub fn reach(&self, max_mark: f32) -> f32 {
        (self.front_ink.max(self.silhouette_ink + max_mark)).max(self.front_mask).max(self.back_mask).max(self.z) + 1.0
    }
}

/// Counts of one view.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ShadeStats {
    /// Front points (on screen).
    pub front: usize,
    /// Back points (on screen).
    pub back: usize,
    /// Silhouette points (on screen).
    pub silhouette: usize,
    /// Points inked.
    pub inked: usize,
    /// Points off screen or behind the eye.
    pub offscreen: usize,
}

/// Largest dot, mark or mask radius, pixels (larger settings are capped).
pub const MAX_RADIUS_PX: f32 = 512.0;

/// Rows per band of the splatter; [`PointImage`] is binned by band as it is made.
pub const BAND_ROWS: usize = 64;

/// The shaded points of one view, binned by bands of [`BAND_ROWS`] image rows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointImage {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Per fixed chunk of render points, per band, the points that leave a trace there (ink,
    /// mask or depth), in point order (front and silhouette points, then back points); a point
    /// reaching two bands appears in both, the second time with `duplicate` set. Every listed
    /// point's image position lies within [`PointImage::MAX_REACH`] pixels of the image.
    pub chunks: Vec<Vec<Vec<ShadedPoint>>>,
    /// Radii by class.
    pub radii: Radii,
    /// Depth tolerance of the front-ink z-test and of the masks, world.
    pub z_tol: f32,
    /// Counts.
    pub stats: ShadeStats,
}

impl PointImage {
    /// How far outside the image a listed point's centre may lie, pixels: its shapes reach at
    /// most this far (marks are at most 500 px long, radii at most a few hundred).
    pub const MAX_REACH: f32 = 2048.0;
    /// Number of bands.
    pub fn bands(&self) -> usize {
        (self.height as usize).div_ceil(BAND_ROWS)
    }
    /// Every shaded point once (no band duplicates), chunk by chunk.
    pub fn points(&self) -> impl Iterator<Item = &ShadedPoint> + '_ {
        self.chunks.iter().flatten().flatten().filter(|p| !p.duplicate)
    }
    /// The points of band `b` (duplicates included), chunk by chunk.
    pub fn band(&self, b: usize) -> impl Iterator<Item = &[ShadedPoint]> + '_ {
        self.chunks.iter().map(move |c| c.get(b).map_or(&[][..], Vec::as_slice))
    }
    /// A view made of given points (in one chunk), e.g. for tests and other producers.
    pub fn from_points(width: u32, height: u32, radii: Radii, z_tol: f32, pts: &[ShadedPoint]) -> PointImage {
        let mut img = PointImage { width, height, radii, z_tol, ..Default::default() };
        let reach = Reach::new(&img, max_mark(pts));
        let mut bands = vec![Vec::new(); reach.nb];
        for p in pts {
            push_banded(&mut bands, &reach, *p);
        }
        img.chunks.push(bands);
        img
    }
}

fn max_mark(pts: &[ShadedPoint]) -> f32 {
    pts.iter().map(|p| (p.mark[1].unsigned_abs() as f32) / 64.0).fold(0.0, f32::max)
}

/// Vertical reach of a point's shapes by class (ink, mask, z-buffer footprint; plus the rim).
#[derive(Clone, Copy)]
struct Reach {
    front: f32,
    back: f32,
    /// Reach of a point's ink alone (dot or mark, plus the rim).
    ink: f32,
    h: f32,
    /// Largest `|x|` of a listed centre (see [`PointImage::MAX_REACH`]).
    w_lim: f32,
    nb: usize,
}

impl Reach {
    fn new(img: &PointImage, mark: f32) -> Reach {
        let r = &img.radii;
        let front = r.front_ink.max(r.silhouette_ink + mark).max(r.front_mask).max(r.z + 0.5) + 1.0;
        let ink = r.front_ink.max(r.silhouette_ink + mark) + 1.0;
        let w_lim = img.width as f32 + PointImage::MAX_REACH;
        Reach { front, back: r.back_mask + 1.0, ink, h: img.height as f32, w_lim, nb: img.bands().max(1) }
    }
    /// First and last band a point reaches, or `None` when it is above or below the image.
    #[inline]
    fn bands(&self, p: &ShadedPoint) -> Option<(u16, u16)> {
        let e = if p.class == PointClass::Back { self.back } else { self.front };
        let (lo, hi) = (p.px[1] - e, p.px[1] + e);
        if !(hi >= 0.0 && lo < self.h && p.px[0] >= -PointImage::MAX_REACH && p.px[0] <= self.w_lim) {
            return None;
        }
        // Through `i32` (one instruction; the values are small and non-negative here).
        let b0 = (fmax(lo, 0.0) as i32 as usize / BAND_ROWS).min(self.nb - 1);
        let b1 = (fmax(fmin(hi, self.h - 1.0), 0.0) as i32 as usize / BAND_ROWS).min(self.nb - 1);
        Some((b0 as u16, b1 as u16))
    }
}

/// Append `p` to the lists of the bands it reaches (the copies after the first marked
/// `duplicate`); points above, below or far beside the image are dropped (false).
#[inline]
fn push_banded(bands: &mut [Vec<ShadedPoint>], reach: &Reach, p: ShadedPoint) -> bool {
    let Some((b0, b1)) = reach.bands(&p) else { return false };
    bands[b0 as usize].push(p);
    for list in &mut bands[b0 as usize + 1..=b1 as usize] {
        list.push(ShadedPoint { duplicate: true, ..p });
    }
    true
}

/// Render points in the `f32` structure-of-arrays layout the per-view pass reads (so that the
/// projection and `n·v` vectorise).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ShadeInput {
    /// Positions, x.
    pub x: Vec<f32>,
    /// Positions, y.
    pub y: Vec<f32>,
    /// Positions, z.
    pub z: Vec<f32>,
    /// Outward unit normals, x.
    pub nx: Vec<f32>,
    /// Outward unit normals, y.
    pub ny: Vec<f32>,
    /// Outward unit normals, z.
    pub nz: Vec<f32>,
    /// Kinds.
    pub kind: Vec<PointKind>,
    /// Fixed random numbers.
    pub xi: Vec<f32>,
    /// Centre of the points' bounding sphere.
    pub center: DVec3,
    /// Radius of the points' bounding sphere.
    pub radius: f64,
    /// Typical spacing of neighbouring points, world (the last level's `2ρ`).
    pub spacing: f64,
}

impl ShadeInput {
    /// The `f32` copy of render points; `spacing` is the neighbour spacing (world).
    pub fn new(p: &RenderPoints, spacing: f64) -> ShadeInput {
        let b = nib_field::Aabb::of_points(p.pos.iter().copied());
        let (center, radius) = if b.is_empty() { (DVec3::ZERO, 0.0) } else { (b.center(), 0.5 * b.diagonal()) };
        let c = |v: &[DVec3], k: usize| v.iter().map(|q| q[k] as f32).collect::<Vec<f32>>();
        ShadeInput {
            x: c(&p.pos, 0),
            y: c(&p.pos, 1),
            z: c(&p.pos, 2),
            nx: c(&p.normal, 0),
            ny: c(&p.normal, 1),
            nz: c(&p.normal, 2),
            kind: p.kind.clone(),
            xi: p.xi.clone(),
            center,
            radius,
            spacing,
        }
    }
    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
    /// Position of point `i`.
    pub fn pos(&self, i: usize) -> Option<Vec3> {
        (i < self.len()).then(|| Vec3::new(self.x[i], self.y[i], self.z[i]))
    }
    /// Normal of point `i`.
    pub fn normal(&self, i: usize) -> Option<Vec3> {
        (i < self.len()).then(|| Vec3::new(self.nx[i], self.ny[i], self.nz[i]))
    }
}

thread_local! {
    /// Each worker's projection scratch, kept across chunks and views.
    static PROJECTED: std::cell::RefCell<Projected> = std::cell::RefCell::new(Projected::default());
}

/// Run `f` with this thread's scratch in `key` (fresh scratch if the thread re-enters). Every
/// user resets what it reads, so results do not depend on which thread ran what before.
pub(crate) fn with_scratch<T: Default + 'static, R>(
    key: &'static std::thread::LocalKey<std::cell::RefCell<T>>,
    f: impl FnOnce(&mut T) -> R,
) -> R {
    key.with(|c| match c.try_borrow_mut() {
        Ok(mut t) => f(&mut t),
        Err(_) => f(&mut T::default()),
    })
}

/// Per-chunk projected quantities, computed in one vectorisable pass.
#[derive(Default)]
struct Projected {
    sx: Vec<f32>,
    sy: Vec<f32>,
    depth: Vec<f32>,
    nu: Vec<f32>,
    nl: Vec<f32>,
}

impl View {
    /// Project points `a..b` of `inp`: image position, depth, `ν = n·v`, and `n·l`.
    fn project_chunk(&self, inp: &ShadeInput, a: usize, b: usize, l: Vec3, out: &mut Projected) {
        let m = b - a;
        for v in [&mut out.sx, &mut out.sy, &mut out.depth, &mut out.nu, &mut out.nl] {
            v.clear();
            v.resize(m, 0.0);
        }
        let (x, y, z) = (&inp.x[a..b], &inp.y[a..b], &inp.z[a..b]);
        let (nx, ny, nz) = (&inp.nx[a..b], &inp.ny[a..b], &inp.nz[a..b]);
        let (sx, sy, dp, nu, nl) =
            (&mut out.sx[..m], &mut out.sy[..m], &mut out.depth[..m], &mut out.nu[..m], &mut out.nl[..m]);
        let (e, f, r, u) = (self.eye, self.f, self.r, self.u);
        for j in 0..m {
            let (dx, dy, dz) = (x[j] - e.x, y[j] - e.y, z[j] - e.z);
            let depth = dx * f.x + dy * f.y + dz * f.z;
            let pr = dx * r.x + dy * r.y + dz * r.z;
            let pu = dx * u.x + dy * u.y + dz * u.z;
            dp[j] = depth;
            nl[j] = nx[j] * l.x + ny[j] * l.y + nz[j] * l.z;
            if self.persp {
                let k = self.inv_s / fmax(depth, 1e-12);
                sx[j] = self.hw + pr * k;
                sy[j] = self.hh - pu * k;
            } else {
                sx[j] = self.hw + pr * self.inv_s;
                sy[j] = self.hh - pu * self.inv_s;
            }
            nu[j] = self.nu([dx, dy, dz], [nx[j], ny[j], nz[j]]);
        }
    }
    /// `ν = n·v` at offset `d` = point − eye with normal `n`.
    #[inline(always)]
    fn nu(&self, d: [f32; 3], n: [f32; 3]) -> f32 {
        if self.persp {
            let len = fmax((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(), 1e-30);
            (n[0] * d[0] + n[1] * d[1] + n[2] * d[2]) / len
        } else {
            n[0] * self.f.x + n[1] * self.f.y + n[2] * self.f.z
        }
    }
}

/// A tone curve on `[0, 1]`: the common exponents exactly, others by table.
enum Curve {
    /// `x ↦ 0`.
    Zero,
    /// `x ↦ x`.
    Identity,
    /// `x ↦ x²`.
    Square,
    /// Anything else.
    Table(Lut),
}

impl Curve {
    /// The curve `f` on `[0, 1]`, known to be `x^e` there: exact for `e` = 1 or 2, else `f`'s
    /// table.
    fn power(e: f64, f: impl Fn(f64) -> f64) -> Curve {
        match e {
            1.0 => Curve::Identity,
            2.0 => Curve::Square,
            _ => Curve::Table(Lut::new(f)),
        }
    }
    #[inline(always)]
    fn at(&self, x: f32) -> f32 {
        match self {
            Curve::Zero => 0.0,
            Curve::Identity => x.clamp(0.0, 1.0),
            Curve::Square => {
                let c = x.clamp(0.0, 1.0);
                c * c
            }
            Curve::Table(l) => l.at(x),
        }
    }
}

/// A monotone-argument lookup table over `[0, 1]` with linear interpolation (replaces a `powf`
/// or `ln` per point).
struct Lut {
    v: Vec<f32>,
}

impl Lut {
    const N: usize = 1024;
    fn new(f: impl Fn(f64) -> f64) -> Lut {
        Lut { v: (0..=Self::N).map(|i| f(i as f64 / Self::N as f64).clamp(0.0, 1.0) as f32).collect() }
    }
    #[inline]
    fn at(&self, x: f32) -> f32 {
        let t = x.clamp(0.0, 1.0) * Self::N as f32;
        let i = (t as usize).min(Self::N - 1);
        let f = t - i as f32;
        self.v[i] + (self.v[i + 1] - self.v[i]) * f
    }
}

/// The front mask opacity `α_f = |ν|^{2λ}` (0 for `λ = 0`).
pub fn alpha_front(nu: f64, lambda: f64) -> f64 {
    if lambda <= 0.0 {
        0.0
    } else {
        nu.abs().powf(2.0 * lambda).clamp(0.0, 1.0)
    }
}

/// The back mask opacity `α_b = 0.2 (ln(ν − 0.05) + 5) λ`, clamped to `[0, 1]`, 0 for `ν ≤ 0.05`.
pub fn alpha_back(nu: f64, lambda: f64) -> f64 {
    if lambda <= 0.0 || !(nu > 0.05) {
        0.0
    } else {
        (0.2 * ((nu - 0.05).ln() + 5.0) * lambda).clamp(0.0, 1.0)
    }
}

/// The depth-attenuation drawing probability `1 − ln(d/d_min)/ln(d_max/d_min)`, clamped.
pub fn depth_probability(d: f64, near: f64, far: f64) -> f64 {
    if !(far > near && near > 0.0) {
        return 1.0;
    }
    if d <= near {
        return 1.0;
    }
    (1.0 - (d / near).ln() / (far / near).ln()).clamp(0.0, 1.0)
}

/// The lighting tone `τ = max(n·l, 0)^λ`.
pub fn light_tone(n_dot_l: f64, lambda: f64) -> f64 {
    n_dot_l.max(0.0).powf(lambda).clamp(0.0, 1.0)
}

/// Camera in `f32` for the per-point loop.
struct View {
    eye: Vec3,
    f: Vec3,
    r: Vec3,
    u: Vec3,
    inv_s: f32,
    persp: bool,
    hw: f32,
    hh: f32,
}

impl View {
    fn new(cam: &Camera) -> View {
        let (f, r, u) = cam.basis();
        let s = match cam.projection {
            Projection::Perspective { fov_y_deg } => 2.0 * (0.5 * fov_y_deg.to_radians()).tan() / cam.height as f64,
            Projection::Orthographic { height } => height / cam.height as f64,
        };
        View {
            eye: cam.eye.as_vec3(),
            f: f.as_vec3(),
            r: r.as_vec3(),
            u: u.as_vec3(),
            inv_s: (1.0 / s) as f32,
            persp: cam.is_perspective(),
            hw: 0.5 * cam.width as f32,
            hh: 0.5 * cam.height as f32,
        }
    }
    /// Image-space direction (unit, pixels) of a tangent `t` at `x`.
    #[inline]
    fn image_dir(&self, x: Vec3, t: Vec3) -> [f32; 2] {
        let d = x - self.eye;
        let (dx, dy) = if self.persp {
            let z = d.dot(self.f).max(1e-12);
            let tz = t.dot(self.f);
            (t.dot(self.r) - d.dot(self.r) / z * tz, -(t.dot(self.u) - d.dot(self.u) / z * tz))
        } else {
            (t.dot(self.r), -t.dot(self.u))
        };
        let l = (dx * dx + dy * dy).sqrt();
        if l > 1e-20 {
            [dx / l, dy / l]
        } else {
            [0.0, 0.0]
        }
    }
}

/// Scratch memory of [`shade_into`], kept between views so that re-rendering an orbit
/// allocates (and page-faults) nothing.
#[derive(Default)]
pub struct ShadeBuffers {
    parts: Vec<Part>,
}

impl std::fmt::Debug for ShadeBuffers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShadeBuffers").field("chunks", &self.parts.len()).finish()
    }
}

/// Shade render points for one view.
pub fn shade(input: &ShadeInput, cam: &Camera, cfg: &ShadeConfig) -> PointImage {
    let mut img = PointImage::default();
    shade_into(input, cam, cfg, &mut ShadeBuffers::default(), &mut img);
    img
}

/// [`shade`] into a caller-owned image, reusing its memory and `bufs` (same result).
pub fn shade_into(input: &ShadeInput, cam: &Camera, cfg: &ShadeConfig, bufs: &mut ShadeBuffers, img: &mut PointImage) {
    shade_impl(input, cam, cfg, bufs, img, true)
}

/// [`shade_into`]; `cull` = false keeps every back point with a mask (the reference that the
/// tests compare the cull against).
fn shade_impl(
    input: &ShadeInput,
    cam: &Camera,
    cfg: &ShadeConfig,
    bufs: &mut ShadeBuffers,
    img: &mut PointImage,
    cull: bool,
) {
    let view = View::new(cam);
    let lambda = cfg.hla_lambda.max(0.0);
    let lut_front = if lambda > 0.0 { Curve::power(2.0 * lambda, |x| alpha_front(x, lambda)) } else { Curve::Zero };
    let lut_back = Lut::new(|x| alpha_back(x, lambda));
    let le = cfg.light_exponent.max(0.0);
    let lut_light = Curve::power(le, |x| light_tone(x, le));
    let light = cfg.light.and_then(|l| l.try_normalize()).map(|l| l.as_vec3());
    let center_depth = cam.project(input.center).depth;
    let depth = cfg.depth.map(|d| {
        let near = d.near.unwrap_or((center_depth - input.radius).max(1e-6 * input.radius.max(1e-300)));
        let far = d.far.unwrap_or(center_depth + input.radius);
        (near, far)
    });
    let lut_depth = depth.map(|(near, far)| Lut::new(|t| depth_probability(near + t * (far - near), near, far)));
    let wpp = cam.world_per_px(input.center).max(1e-300);
    let zoom = cfg.zoom.map_or(1.0, |z| {
        let zf = z.reference_world_per_px / wpp;
        if zf > 0.0 && zf.is_finite() {
            (-z.rate * (1.0 / zf - 1.0)).exp().min(1.0)
        } else {
            1.0
        }
    }) as f32;
    let delta = cfg.delta as f32;
    let (w, h) = (cam.width as f32, cam.height as f32);
    let ink_q = (cfg.ink_opacity.clamp(0.0, 1.0) * 255.0).round() as u8;
    let q = |a: f32| (a.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    let spacing_px = (input.spacing / wpp) as f32;
    let mr = cfg.mask_radius_px.map_or((0.75 * spacing_px).max(1.0), |r| r as f32);
    // Radii are capped so that every shape stays within `PointImage::MAX_REACH` of its centre.
    let cap = |r: f32| r.clamp(0.0, MAX_RADIUS_PX);
    let radii = Radii {
        front_ink: cap(cfg.point_radius_px as f32),
        silhouette_ink: cap(
            if cfg.silhouette_enhance { cfg.enhance_radius_px } else { cfg.silhouette_radius_px } as f32
        ),
        front_mask: cap(mr),
        back_mask: cap(mr * cfg.halo_scale as f32 * zoom),
        z: (0.75 * spacing_px).clamp(0.75, 16.0),
    };
    let half_mark = if cfg.silhouette_enhance { (0.5 * cfg.enhance_length_px as f32).clamp(0.0, 500.0) } else { 0.0 };
    let margin = radii.reach(half_mark) + 1.0;
    let spheres: Vec<(Vec3, f32, Style, Decay)> =
        cfg.spheres.iter().map(|s| (s.center.as_vec3(), s.radius as f32, s.style, s.decay)).collect();
    let chunk = cfg.chunk.max(1);
    let n = input.len();
    let starts: Vec<usize> = (0..n).step_by(chunk).collect();
    img.width = cam.width;
    img.height = cam.height;
    img.radii = radii;
    img.z_tol = (3.0 * input.spacing).max(2.0 * wpp) as f32;
    img.stats = ShadeStats::default();
    let reach = Reach::new(img, half_mark);
    // Pass 1: classify, tone and attenuate every point, in fixed chunks.
    let parts = &mut bufs.parts;
    parts.resize_with(starts.len(), Part::default);
    img.chunks.resize_with(starts.len(), Vec::new);
    // Each worker also records, per tile, the deepest ink it listed (a maximum is exact in any
    // order, so rayon's grouping cannot change the result).
    let tiles = InkTiles::new(img.width, img.height);
    let no_ink = || vec![f32::NEG_INFINITY; tiles.len()];
    // At least 8 chunks per fold: fewer tile grids to clear and merge.
    let own = parts.par_iter_mut().zip(img.chunks.par_iter_mut()).zip(&starts).with_min_len(8).fold(
        no_ink,
        |mut deep, ((part, bands), &a)| {
            with_scratch(&PROJECTED, |pj| {
                let b = (a + chunk).min(n);
                let Part { backs, stats: st } = part;
                bands.resize_with(reach.nb, Vec::new);
                bands.iter_mut().for_each(Vec::clear);
                backs.clear();
                *st = ShadeStats::default();
                view.project_chunk(input, a, b, light.unwrap_or(Vec3::ZERO), pj);
                for i in a..b {
                    let j = i - a;
                    let (px, d, nu) = ([pj.sx[j], pj.sy[j]], pj.depth[j], pj.nu[j]);
                    if !(d > 0.0) || px[0] < -margin || px[1] < -margin || px[0] > w + margin || px[1] > h + margin {
                        st.offscreen += 1;
                        continue;
                    }
                    let xi = input.xi[i];
                    let kind = input.kind[i];
                    let p_depth = match (&lut_depth, depth) {
                        (Some(l), Some((near, far))) => l.at(((d as f64 - near) / (far - near)) as f32),
                        _ => 1.0,
                    };
                    let mut sp = ShadedPoint {
                        px,
                        depth: d,
                        index: i as u32,
                        mark: [0, 0],
                        ink: 0,
                        mask: 0,
                        class: PointClass::Front,
                        kind,
                        duplicate: false,
                    };
                    if nu < -delta {
                        st.front += 1;
                        sp.mask = q(lut_front.at(-nu));
                        let mut p = p_depth * zoom;
                        if light.is_some() {
                            p *= 1.0 - lut_light.at(pj.nl[j]);
                        }
                        if !spheres.is_empty() || !cfg.style.allows(kind) {
                            let x = Vec3::new(input.x[i], input.y[i], input.z[i]);
                            p *= style_probability(cfg.style, &spheres, x, kind);
                        }
                        if xi < p {
                            sp.ink = ink_q;
                            st.inked += 1;
                        }
                    } else if nu > delta {
                        st.back += 1;
                        // α_b = 0 up to ν = 0.05. The mask is computed in pass 2, for the few
                        // back points that survive.
                        if nu > 0.05 && lambda > 0.0 {
                            backs.push(BackCandidate { index: i as u32, px, depth: d, nu });
                        }
                        continue;
                    } else {
                        st.silhouette += 1;
                        sp.class = PointClass::Silhouette;
                        if xi < p_depth {
                            sp.ink = ink_q;
                            st.inked += 1;
                            if half_mark > 0.0 {
                                let x = Vec3::new(input.x[i], input.y[i], input.z[i]);
                                let nrm = Vec3::new(input.nx[i], input.ny[i], input.nz[i]);
                                let v = if view.persp { (x - view.eye).normalize_or_zero() } else { view.f };
                                let t = nrm.cross(v);
                                let dir = view.image_dir(x, t);
                                sp.mark = [(dir[0] * half_mark * 64.0) as i16, (dir[1] * half_mark * 64.0) as i16];
                            }
                        }
                    }
                    if push_banded(bands, &reach, sp) && sp.ink > 0 {
                        // Ink centred off the image may still reach into it: clamp to the border tile.
                        let k = tiles.clamped(px);
                        deep[k] = fmax(d, deep[k]);
                    }
                }
            });
            deep
        },
    );
    let own = own.reduce(no_ink, |mut a, b| {
        a.iter_mut().zip(&b).for_each(|(x, &y)| *x = x.max(y));
        a
    });
    // Pass 2: a back point only ever draws its mask, and a mask acts only on ink more than
    // `z_tol` behind it. Most back points (the far side of a closed surface) have no ink behind
    // them at all: drop those before binning, by a conservative tile bound on the ink's depth.
    let deepest = InkDepthGrid::new(tiles, own, &reach);
    let z_tol = img.z_tol;
    parts.par_iter_mut().zip(img.chunks.par_iter_mut()).for_each(|(part, bands)| {
        for c in part.backs.iter() {
            let mut sp = ShadedPoint {
                px: c.px,
                depth: c.depth,
                index: c.index,
                mark: [0, 0],
                ink: 0,
                mask: 0,
                class: PointClass::Back,
                kind: input.kind[c.index as usize],
                duplicate: false,
            };
            if cull && !deepest.any_deeper(&sp, c.depth + z_tol) {
                continue;
            }
            sp.mask = q(lut_back.at(c.nu));
            if sp.mask > 0 {
                push_banded(bands, &reach, sp);
            }
        }
    });
    for s in parts.iter().map(|p| p.stats) {
        img.stats.front += s.front;
        img.stats.back += s.back;
        img.stats.silhouette += s.silhouette;
        img.stats.inked += s.inked;
        img.stats.offscreen += s.offscreen;
    }
}

/// One chunk's output of the first pass: its front and silhouette points (with their bands)
/// and the back points that may carry a mask.
#[derive(Default)]
struct Part {
    backs: Vec<BackCandidate>,
    stats: ShadeStats,
}

/// A back-facing point before the test of [`InkDepthGrid`].
struct BackCandidate {
    index: u32,
    px: [f32; 2],
    depth: f32,
    nu: f32,
}

/// Tile size of [`InkDepthGrid`], pixels.
const INK_TILE: usize = 8;

/// Per 8 × 8 pixel tile, an upper bound on the depth of any ink a back mask centred in the tile
/// could reach: the greatest depth of the inked points centred within `k` tiles, where `k`
/// tiles cover the ink's reach plus the back mask's (−∞: no ink). One write per inked point and
/// one read per back point.
struct InkDepthGrid {
    tiles: InkTiles,
    max_depth: Vec<f32>,
}

/// The tiling of [`InkDepthGrid`].
#[derive(Clone, Copy)]
struct InkTiles {
    gw: usize,
    gh: usize,
}

impl InkTiles {
    fn new(width: u32, height: u32) -> InkTiles {
        InkTiles { gw: (width as usize).div_ceil(INK_TILE).max(1), gh: (height as usize).div_ceil(INK_TILE).max(1) }
    }
    fn len(&self) -> usize {
        self.gw * self.gh
    }
    /// The tile of image position `c`, clamped to the grid.
    #[inline]
    fn clamped(&self, c: [f32; 2]) -> usize {
        // Truncation is the floor once clamped at 0 (and `floorf` is a libm call here).
        let t = |v: f32, n: usize| (fmax(v * (1.0 / INK_TILE as f32), 0.0) as i32 as usize).min(n - 1);
        t(c[1], self.gh) * self.gw + t(c[0], self.gw)
    }
}

impl InkDepthGrid {
    /// From the deepest ink centred in each tile, `own`.
    fn new(tiles: InkTiles, own: Vec<f32>, reach: &Reach) -> InkDepthGrid {
        let InkTiles { gw, gh } = tiles;
        // Dilate by the tiles a mask centre can be from an ink centre and still overlap it:
        // centres less than `D` apart lie in tiles at most ⌈D / T⌉ apart (and clamping to the
        // border only brings them closer).
        let k = ((reach.ink + reach.back) / INK_TILE as f32).ceil().max(1.0) as usize;
        let mut rows = vec![f32::NEG_INFINITY; gw * gh];
        for y in 0..gh {
            for x in 0..gw {
                let (x0, x1) = (x.saturating_sub(k), (x + k).min(gw - 1));
                rows[y * gw + x] = own[y * gw + x0..=y * gw + x1].iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
            }
        }
        let mut max_depth = vec![f32::NEG_INFINITY; gw * gh];
        for y in 0..gh {
            for y2 in y.saturating_sub(k)..=(y + k).min(gh - 1) {
                for x in 0..gw {
                    max_depth[y * gw + x] = max_depth[y * gw + x].max(rows[y2 * gw + x]);
                }
            }
        }
        InkDepthGrid { tiles, max_depth }
    }
    /// Whether ink deeper than `depth` may lie under a back mask centred at `p`.
    #[inline]
    fn any_deeper(&self, p: &ShadedPoint, depth: f32) -> bool {
        self.max_depth[self.tiles.clamped(p.px)] > depth
    }
}

#[inline]
fn style_probability(global: Style, spheres: &[(Vec3, f32, Style, Decay)], x: Vec3, kind: PointKind) -> f32 {
    let g_allows = global.allows(kind) as u8 as f32;
    if spheres.is_empty() {
        return g_allows;
    }
    let mut best = 0.0f32;
    let mut style = global;
    for &(c, r, s, decay) in spheres {
        let q = x.distance_squared(c) / (r * r).max(1e-30);
        if q <= 1.0 {
            let g = match decay {
                Decay::Quadratic => 1.0 - q,
                Decay::Exponential => (-4.0 * q).exp(),
            };
            if g > best {
                best = g;
                style = s;
            }
        }
    }
    best * style.allows(kind) as u8 as f32 + (1.0 - best) * g_allows
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::splat;
    use proptest::prelude::*;

    /// Points on a torus (major radius 1, minor 0.35) with exact normals: from an oblique eye
    /// the near tube's back side lies in front of the far tube, so back masks matter.
    fn torus_points(n_u: usize, n_v: usize, seed: u64) -> ShadeInput {
        let mut rng = fastrand::Rng::with_seed(seed);
        let mut inp = ShadeInput { center: DVec3::ZERO, radius: 1.35, spacing: 6.3 / n_u as f64, ..Default::default() };
        for i in 0..n_u {
            for j in 0..n_v {
                let (u, v) = (
                    std::f64::consts::TAU * (i as f64 + rng.f64()) / n_u as f64,
                    std::f64::consts::TAU * (j as f64 + rng.f64()) / n_v as f64,
                );
                let n = DVec3::new(v.cos() * u.cos(), v.sin(), v.cos() * u.sin());
                let p = DVec3::new(u.cos(), 0.0, u.sin()) + 0.35 * n;
                for (vec, val) in [(&mut inp.x, p.x), (&mut inp.y, p.y), (&mut inp.z, p.z)] {
                    vec.push(val as f32);
                }
                for (vec, val) in [(&mut inp.nx, n.x), (&mut inp.ny, n.y), (&mut inp.nz, n.z)] {
                    vec.push(val as f32);
                }
                inp.kind.push(PointKind::Stipple);
                inp.xi.push(rng.f32());
            }
        }
        inp
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(12))]
        /// Dropping back points whose mask has no ink behind it is exact: the same pixels and
        /// the same vector drawing as keeping every back point, from any side, with halos.
        #[test]
        fn back_mask_cull_never_changes_the_image(
            az in 0.0f64..6.3, el in -1.2f64..1.2, dist in 2.2f64..6.0, seed in 0u64..1000, halo in 1.0f64..3.0,
        ) {
            let inp = torus_points(400, 120, seed);
            let eye = dist * DVec3::new(el.cos() * az.cos(), el.sin(), el.cos() * az.sin());
            let cam = Camera { eye, width: 160, height: 120, ..Camera::default() };
            let cfg = ShadeConfig { halo_scale: halo, chunk: 4096, ..Default::default() };
            let (mut a, mut b) = (PointImage::default(), PointImage::default());
            shade_impl(&inp, &cam, &cfg, &mut ShadeBuffers::default(), &mut a, true);
            shade_impl(&inp, &cam, &cfg, &mut ShadeBuffers::default(), &mut b, false);
            let (na, nb) = (a.points().count(), b.points().count());
            prop_assert!(na <= nb);
            prop_assert_eq!(a.stats, b.stats);
            prop_assert_eq!(splat::splat(&a).data, splat::splat(&b).data);
            let (da, db) = (a.to_drawing(&cam, Some(&inp)), b.to_drawing(&cam, Some(&inp)));
            prop_assert_eq!(da.strokes.len(), db.strokes.len());
            for (sa, sb) in da.strokes.iter().zip(&db.strokes) {
                prop_assert_eq!(&sa.points, &sb.points);
                prop_assert_eq!(&sa.width, &sb.width);
            }
        }
    }

    #[test]
    fn the_cull_drops_most_back_points_of_a_torus_and_reused_buffers_change_nothing() {
        let inp = torus_points(800, 240, 7);
        let cam = Camera { eye: DVec3::new(0.5, 2.5, 3.0), width: 640, height: 480, ..Camera::default() };
        let cfg = ShadeConfig::default();
        let fresh = shade(&inp, &cam, &cfg);
        let count = |img: &PointImage, c: PointClass| img.points().filter(|p| p.class == c).count();
        let mut all = PointImage::default();
        shade_impl(&inp, &cam, &cfg, &mut ShadeBuffers::default(), &mut all, false);
        // Most back points lie behind the front surface with no ink behind them.
        let (kept, every) = (count(&fresh, PointClass::Back), count(&all, PointClass::Back));
        assert!(kept * 2 < every, "{kept} of {every} back points kept");
        // A reused image and scratch (after a different view) give the same image.
        let (mut bufs, mut img) = (ShadeBuffers::default(), PointImage::default());
        let other = Camera { eye: DVec3::new(-3.0, 0.3, 0.4), ..cam };
        shade_into(&inp, &other, &cfg, &mut bufs, &mut img);
        shade_into(&inp, &cam, &cfg, &mut bufs, &mut img);
        assert_eq!(img, fresh);
    }
}
