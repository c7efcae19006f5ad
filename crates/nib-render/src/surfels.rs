//! Hidden-line removal by surfels ([F05] §9.1).
//!
//! Every particle carries a surfel: a disc in its tangent plane. The discs are drawn into a
//! z-buffer at the camera's resolution, and a stroke vertex is visible when nothing in the
//! buffer lies in front of it. It is fast and approximate: the buffer has one depth per pixel
//! and the discs only cover the surface where particles are dense enough.
//!
//! Two sizes decide whether it works, and both come from the surface:
//! - **Radius** from the particle spacing (`radius_scale` × the repulsion radius), so that
//!   neighbouring discs overlap without holes, but no more than `limit / κ_max`, so a disc
//!   stays close to the surface where it bends.
//! - **Displacement behind the surface.** A tangent disc of radius `r` on a surface of
//!   curvature `κ` stands out of it by the sagitta `κr²/2` at its rim; pushed inward along the
//!   normal by at least that (plus `offset_px` pixels), the disc lies under the surface over its
//!   whole extent, so it can never hide a visible point of the surface — a silhouette, a mark —
//!   while it still hides everything behind the solid. [F05] says only "slightly behind"; the
//!   sagitta is what makes "slightly" safe at silhouettes, where neighbouring tangent planes
//!   cross the contour's view ray in front of it.
//! - **Trimming at feature lines.** At a convex crease the tangent plane of one piece runs
//!   outside the other piece and would hide the crease itself, so a disc never reaches past
//!   a feature-line point ([F05]: surfels are "trimmed at feature lines").
//!
//! **Curved surfels** (the default, [`SurfelConfig::curved`]; nib's, not [F05]'s). A flat disc
//! must stay under `0.5/κ` to stay near a bending surface, and on the stalagmite and the
//! seashell that shrank two thirds of the discs and left holes: a fifth of the drawn contour
//! was hidden ink. Each surfel is instead the surface's osculating paraboloid over its disc
//! (`w = −(κ1·u² + κ2·v²)/2` in the principal frame), which follows the surface to second order,
//! so it may reach `1/κ`; it sinks by the flat sagitta plus the paraboloid's own excess over a
//! sphere, `κ³r⁴/8`. And it is cut along the feature line by at most two straight lines
//! ([`trim`]) instead of shrunk to the nearest feature point (which had left a sixth of the
//! train's image without surfels). A pixel's depth is then the nearer root of a quadratic.
//! Measured (`nib eval`, the scenes' own views, with the 2 px depth slack): hidden ink
//! stalagmite 19.5 → 8.2 %, seashell 14.7 → 6.6 %, train 14.5 → 8.7 %, recall the same or
//! higher (seashell 97.7 → 98.4 %).
//!
//! What it does not do: discs thinner than the surface's own thickness are not checked, so a
//! thin sheet seen edge-on can hide lines just behind it, and a region with too few particles
//! leaves holes through which hidden lines show. `nib eval` measures both effects.

use crate::camera::{Camera, CameraFrame, Projected};
use crate::cells::floor;
use crate::particles::Grid;
use glam::{DVec2, DVec3};
use nib_field::Surface;
use rayon::prelude::*;

/// Surfel settings ([F05] §9.1).
#[derive(Clone, Copy, Debug)]
pub struct SurfelConfig {
    /// Disc radius as a multiple of the particles' repulsion radius ([F05] Fig. 8 varies it).
    pub radius_scale: f64,
    /// Largest flat disc's radius as a multiple of `1/κ_max`.
    pub curvature_limit: f64,
    /// Largest curved patch's radius as a multiple of `1/κ_max` ([`SurfelConfig::curved`]).
    pub patch_curvature_limit: f64,
    /// Extra displacement behind the surface, in pixels, on top of the sagitta.
    pub offset_px: f64,
    /// Depth slack of the visibility test, in pixels of world size. Patches near a visible
    /// contour can lie a little in front of it (the surface's third-order terms): 2 px instead
    /// of ¼ px kept 0.65 % more of the seashell's contours and 0.15 % more of the stalagmite's
    /// (`nib eval`) for 0.2–0.7 % more hidden ink.
    pub tolerance_px: f64,
    /// Most bisection steps to place a visibility change along a chain segment.
    pub refine_iters: u32,
    /// Bisection stops once the bracket spans less than this many pixels in the image (as
    /// [`crate::visibility::VisibilityConfig::refine_px`]): the buffer answers per pixel
    /// neighbourhood, so halving past a fraction of a pixel only re-reads the same pixels. At
    /// 1/4 px a change on a 2 px step takes 3 lookups instead of 12; on the train those
    /// lookups were 60 % of the buffer's work.
    pub refine_px: f64,
    /// A contour point is hidden when the pixels of its 3×3 neighbourhood whose centres lie at
    /// least this many pixels outside its outline all have something in front, and one of the
    /// rest has too ([`Neighbourhood::Outward`]): the contour's own surface lies on the inner
    /// side only, and past the sunk discs' band (at least `offset_px`) stands in front of the
    /// contour, so holes between an occluder's discs there showed hidden contours through when
    /// all nine had to be covered. Train, single view: 8.7 → 6.1 % hidden ink, seashell 6.7 →
    /// 4.8 %, stalagmite 8.2 → 5.2 %, for 0.06 % of the train's recall and 0.3 % of the
    /// stalagmite's (contours seen through a pixel or two between patches in front).
    pub contour_outside_px: f64,
    /// Pixels of a feature-line point's nine that may be open (no disc or ribbon in front)
    /// while it still counts as hidden ([`Neighbourhood::AllBut`]). A crease's own pieces lie
    /// on both sides of it, trimmed at it and sunk, so a visible crease leaves the row of pixels
    /// it runs through open; one or two open pixels around a hidden crease are holes between
    /// an occluder's discs (train: 7.0 → 4.7 % hidden feature ink at 2; the goblet, whose rim
    /// is a knife edge, loses 0.06 % of its recall, and 0.27 % at 3).
    pub crease_open: u32,
    /// Close the band inside contours that the sunken discs leave uncovered with
    /// ribbons at the contour's depth ([`ZBuffer::add_contour_ribbons`]).
    pub contour_ribbons: bool,
    /// Curved surfels: each disc bends as the surface's osculating paraboloid, and is cut along
    /// feature lines instead of shrunk to them ([`surfels_with`]).
    pub curved: bool,
    /// Cast rays where the buffer's answer for a stroke point may be wrong: a "visible" it
    /// cannot vouch for ([`ZBuffer::uncertain_in`]), and a "hidden" next to a visible point
    /// (see `verified_vertices`); every other "hidden" stands. Off, the drawing is [F05]'s
    /// surfel method alone.
    pub verify_rays: bool,
    /// How far behind a point, in pixels of world size, a disc still counts as its own surface
    /// for [`SurfelConfig::verify_rays`] (the discs are sunk by the offset and their sagitta):
    /// at 6 px instead of 3, discs of a surface just behind passed for a crease's own on the
    /// train and the goblet (0.12 and 0.13 % hidden ink).
    pub own_px: f64,
    /// Along a run of points the buffer cannot vouch for, a ray at every this many
    /// ([`SurfelConfig::verify_rays`]; as [`crate::visibility::VisibilityConfig::every`]).
    pub verify_every: usize,
}

/// The ray test [`SurfelConfig::verify_rays`] asks: whether a point is visible, given whether it
/// lies on the surface (a chain's vertex) or only near it (a chord's midpoint, to be projected).
pub type Verify<'a> = &'a (dyn Fn(DVec3, bool) -> bool + Sync);

impl Default for SurfelConfig {
    fn default() -> Self {
        SurfelConfig {
            radius_scale: 0.75,
            curvature_limit: 0.5,
            patch_curvature_limit: 1.0,
            offset_px: 0.5,
            tolerance_px: 2.0,
            refine_iters: 12,
            refine_px: 0.25,
            contour_outside_px: 0.5,
            crease_open: 2,
            contour_ribbons: true,
            curved: true,
            verify_rays: false,
            own_px: 3.0,
            verify_every: 4,
        }
    }
}

/// One surfel: a disc in the tangent plane, or the osculating paraboloid over it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surfel {
    /// Centre (already displaced behind the surface).
    pub center: DVec3,
    /// Outward unit normal.
    pub normal: DVec3,
    /// Radius (world units), measured in the tangent plane.
    pub radius: f64,
    /// Principal curvatures of the patch along `d1` and `d2 = normal × d1` (both 0 for a flat
    /// disc): the patch is the graph `w = −(k1·u² + k2·v²)/2` over the disc, with `u`, `v`
    /// along `d1`, `d2` and `w` along the normal ([`nib_field::curvature`]'s signs).
    pub k: [f64; 2],
    /// Unit tangent direction of `k[0]`.
    pub d1: DVec3,
    /// Up to two lines in the tangent plane the patch is cut at: only `(u, v)` with
    /// `a·u + b·v ≤ c` is kept for each `[a, b, c]` (`c = ∞` for none): the trim at feature
    /// lines ([`surfels_with`]).
    pub clip: [[f64; 3]; 2],
}

impl Surfel {
    /// A flat, untrimmed disc.
    pub fn disc(center: DVec3, normal: DVec3, radius: f64) -> Surfel {
        let (d1, _) = nib_field::curvature::tangent_basis(normal);
        Surfel { center, normal, radius, k: [0.0; 2], d1, clip: [NO_CLIP; 2] }
    }

    /// The second tangent direction.
    #[inline]
    pub fn d2(&self) -> DVec3 {
        self.normal.cross(self.d1)
    }

    /// The height range `[w_lo, w_hi]` of the patch over its disc, along the normal.
    fn heights(&self) -> (f64, f64) {
        let rr = self.radius * self.radius;
        let [k1, k2] = self.k;
        (-0.5 * k1.max(k2).max(0.0) * rr, -0.5 * k1.min(k2).min(0.0) * rr)
    }
}

/// No clip line.
const NO_CLIP: [f64; 3] = [0.0, 0.0, f64::INFINITY];

/// The surfels' depth at the camera's resolution, evaluated where it is asked for.
///
/// Only the pixels around the points tested ever matter — a chain vertex or a particle reads the
/// 3×3 pixels around it — and those are a small share of the image the discs cover (each pixel
/// under the model is covered by several discs). So the discs are binned into tiles of
/// [`TILE`]² pixels and a pixel's depth is the nearest of its tile's discs at that pixel,
/// computed on demand. A pixel's depth is the same number either way: [`ZBuffer::raster`]
/// computes the whole buffer with the same per-pixel test, and the minimum does not depend on
/// the order of the discs.
#[derive(Clone, Debug)]
pub struct ZBuffer {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Discs drawn.
    pub surfels: usize,
    raster: Raster,
    /// Front-facing discs with their pixel rectangles `[x0, x1) × [y0, y1)`.
    discs: Vec<(Surfel, [u32; 4])>,
    /// By disc, a lower bound of its depth at every pixel ([`footprint`]): a point nearer than
    /// it needs no test against the disc.
    zmin: Vec<f64>,
    /// By disc, its frame against the camera's ([`Raster::axes`]).
    axes: Vec<DiscAxes>,
    /// Tiles in rows of `tiles_x`: the indices into `discs` overlapping each, nearest first
    /// (by `zmin`, then index).
    tiles: Bins,
    tiles_x: usize,
    /// Contour ribbons ([`ZBuffer::add_contour_ribbons`]) with their pixel rectangles.
    tris: Vec<(Tri, [u32; 4])>,
    /// Per tile, the indices into `tris` overlapping it, nearest first ([`Tri::zmin`]).
    tri_tiles: Bins,
    /// The nearest depths of the pixels asked so far ([`ZBuffer::covered_in_front`]).
    nearest: NearestMemo,
}

/// Each pixel's nearest depth, computed the first time a test asks for it and kept for the
/// rest of the frame, tile by tile (allocated when a tile is first asked).
///
/// Why: a chain's 3×3 tests overlap (points lie 2 px apart, and a bisection asks the pixels of
/// its ends again), so the train's surfel frames asked 86 k pixels but only 22 k distinct ones,
/// and each question searched its tiles' discs and ribbons anew (a fifth of the frame). A
/// pixel's answer does not depend on who asks first: the nearest depth is a minimum, the same
/// number in any order, and `t + tol < depth` holds for some disc or ribbon exactly when it
/// holds for the nearest (rounding is monotone). Two threads asking at once both compute it
/// and store the same bits.
#[derive(Debug, Default)]
struct NearestMemo {
    tiles: Vec<std::sync::OnceLock<Box<[std::sync::atomic::AtomicU64]>>>,
}

/// The bits of "not computed yet": a NaN, which a nearest depth (a minimum that starts at
/// infinity and skips NaN) never is.
const UNASKED: u64 = u64::MAX;

impl NearestMemo {
    fn new(tiles: usize) -> NearestMemo {
        NearestMemo { tiles: (0..tiles).map(|_| std::sync::OnceLock::new()).collect() }
    }

    /// The slot of pixel `(x, y)` of tile `tile`.
    ///
    /// A tile's slots are made before they are offered (`set`, not `get_or_init`): a thread
    /// that finds another installing a tile waits only for a pointer to be stored, not for
    /// 256 slots to be written (`OnceLock` parks a waiting thread). The loser of a race drops
    /// its copy.
    fn slot(&self, tile: usize, x: u32, y: u32) -> Option<&std::sync::atomic::AtomicU64> {
        let cell = self.tiles.get(tile)?;
        let cells = match cell.get() {
            Some(c) => c,
            None => {
                let _ = cell.set((0..TILE * TILE).map(|_| std::sync::atomic::AtomicU64::new(UNASKED)).collect());
                cell.get()?
            }
        };
        cells.get(((y % TILE) * TILE + x % TILE) as usize)
    }
}

/// A copy asks its pixels afresh: the memo only saves work.
impl Clone for NearestMemo {
    fn clone(&self) -> NearestMemo {
        NearestMemo::new(self.tiles.len())
    }
}

/// A ribbon triangle with its pixel rectangle `[x0, x1) × [y0, y1)`.
type Binned = (Tri, [u32; 4]);

/// Items binned into tiles, each tile's list one slice of a flat array (offsets per tile).
///
/// Why not a vector per tile: binning the pear's 1,300 front-facing discs into 1,900 tile
/// vectors took 0.12 ms a frame, nearly all of it growing those vectors.
#[derive(Clone, Debug, Default)]
struct Bins {
    /// Tile side in pixels.
    size: u32,
    /// Tiles per row.
    tiles_x: usize,
    /// `items[start[t]..start[t + 1]]` are tile `t`'s.
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Bins {
    /// Item `i` in every tile of `rects[i]`'s tile range (`[x0, x1) × [y0, y1)` in pixels),
    /// each tile's items in the order of `order` (a permutation of `0..rects.len()`); tiles
    /// of `size`² pixels over a `width × height` image.
    fn new(size: u32, (width, height): (u32, u32), rects: &[[u32; 4]], order: &[u32]) -> Bins {
        let (tiles_x, tiles_y) = (width.div_ceil(size) as usize, height.div_ceil(size) as usize);
        let tile_range = |[x0, x1, y0, y1]: [u32; 4]| {
            ((y0 / size) as usize..=((y1 - 1) / size) as usize, (x0 / size) as usize..=((x1 - 1) / size) as usize)
        };
        let mut count = vec![0u32; tiles_x * tiles_y + 1];
        for &r in rects {
            let (rows, cols) = tile_range(r);
            for j in rows {
                for k in cols.clone() {
                    count[k + j * tiles_x + 1] += 1;
                }
            }
        }
        for t in 1..count.len() {
            count[t] += count[t - 1];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; *count.last().unwrap() as usize];
        for &i in order {
            let (rows, cols) = tile_range(rects[i as usize]);
            for j in rows {
                for k in cols.clone() {
                    let f = &mut fill[k + j * tiles_x];
                    items[*f as usize] = i;
                    *f += 1;
                }
            }
        }
        Bins { size, tiles_x, start: count, items }
    }

    /// [`Bins::new`] with each tile's items nearest first: by `zmin`, then by index.
    ///
    /// Why one sort of all items before binning: sorting each tile's list after it (in
    /// parallel over the tiles) took 0.11 ms of the goblet's 0.3 ms surfel binning, for 6,000
    /// entries in lists of a few each; the order within every tile is the same.
    ///
    /// The sort is of integer pairs, each depth's bits made into an integer that orders as
    /// [`f64::total_cmp`] orders the depths, then the index: the same order as sorting the
    /// indices by a comparison that read the depths through them, which took 91 µs for the
    /// goblet's 2,300 ribbon triangles against 61 µs (medians of 300 surfel frames).
    fn nearest_first(size: u32, image: (u32, u32), rects: &[[u32; 4]], zmin: &[f64]) -> Bins {
        let mut keyed: Vec<(i64, u32)> =
            zmin.iter().enumerate().map(|(i, &z)| (total_order_key(z), i as u32)).collect();
        keyed.sort_unstable();
        let order: Vec<u32> = keyed.into_iter().map(|(_, i)| i).collect();
        Bins::new(size, image, rects, &order)
    }

    /// Tile `t`'s items.
    #[inline]
    fn get(&self, t: usize) -> &[u32] {
        match (self.start.get(t), self.start.get(t + 1)) {
            (Some(&a), Some(&b)) => &self.items[a as usize..b as usize],
            _ => &[],
        }
    }

    /// The items of the tile holding pixel `(x, y)`.
    #[inline]
    fn at(&self, x: u32, y: u32) -> &[u32] {
        if self.size == 0 {
            return &[];
        }
        self.get((x / self.size) as usize + (y / self.size) as usize * self.tiles_x)
    }
}

/// An integer ordered as [`f64::total_cmp`] orders `z`: the transform that method makes of
/// both operands before it compares them as integers.
#[inline]
fn total_order_key(z: f64) -> i64 {
    let b = z.to_bits() as i64;
    b ^ ((((b >> 63) as u64) >> 1) as i64)
}

/// A contour for [`ZBuffer::add_contour_ribbons`].
#[derive(Clone, Debug)]
pub struct RibbonChain<'a> {
    /// Its points.
    pub points: &'a [DVec3],
    /// The outward unit normal at each point (`None` where the gradient vanishes).
    pub normals: &'a [Option<DVec3>],
    /// Whether the last point joins the first.
    pub closed: bool,
}

/// A triangle of a contour ribbon: corner `a` and edges `e1`, `e2`.
#[derive(Clone, Copy, Debug)]
struct Tri {
    a: DVec3,
    e1: DVec3,
    e2: DVec3,
    /// The least depth of its corners (no pixel ray meets it nearer): a pixel whose discs are
    /// already nearer needs no test.
    zmin: f64,
}

impl Tri {
    /// The ray parameter at which `o + t·b` meets the triangle (Möller–Trumbore), if it does.
    #[inline]
    fn hit(&self, o: DVec3, b: DVec3) -> Option<f64> {
        let p = b.cross(self.e2);
        let det = self.e1.dot(p);
        if det.abs() < 1e-300 {
            return None;
        }
        let inv = 1.0 / det;
        let s = o - self.a;
        let u = s.dot(p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return None;
        }
        let q = s.cross(self.e1);
        let v = b.dot(q) * inv;
        if !(v >= 0.0 && u + v <= 1.0) {
            return None;
        }
        let t = self.e2.dot(q) * inv;
        (t > 0.0).then_some(t)
    }
}

/// Tile size (pixels) of the [`ZBuffer`]'s disc bins.
pub const TILE: u32 = 16;

/// Side in pixels of the ribbons' tiles. Smaller than the discs' [`TILE`]: a ribbon triangle
/// spans a step of its contour (2 px) by at most 6 px, so a 16 px tile held dozens of them,
/// nearly all outside any one pixel asked, and their rectangle tests were a third of the
/// train's surfel test.
pub const RIBBON_TILE: u32 = 4;

/// The camera terms of the per-pixel ray–plane test.
#[derive(Clone, Copy, Debug)]
struct Raster {
    eye: DVec3,
    fwd: DVec3,
    right: DVec3,
    up: DVec3,
    scale: f64,
    persp: bool,
    w: u32,
    h: u32,
}

/// One surfel on one pixel row: pixel `x`'s ray is `o + t·b` with depth `t` (`b·forward = 1`),
/// where `o − centre` and `b` are affine in the pixel's image-plane offset `x'`, and so are their
/// coordinates along `d1`, `d2` and the normal: `u(t) = u0 + t·ub`, and so on, each pair of
/// coefficients affine in `x'`. The patch `w + (k1·u² + k2·v²)/2 = 0` then meets the ray where a
/// quadratic in `t` vanishes (a linear one for a flat disc) — a few multiply-adds and a square
/// root per pixel.
#[derive(Clone, Copy, Debug)]
struct DiscRow {
    /// `[u0, v0, w0]` at `x' = 0` and their change per pixel.
    q0: [f64; 3],
    qx: [f64; 3],
    /// `[ub, vb, wb]` likewise.
    b0: [f64; 3],
    bx: [f64; 3],
    k: [f64; 2],
    rr: f64,
    clip: [[f64; 3]; 2],
    half_w: f64,
}

impl Raster {
    fn new(cam: &Camera) -> Raster {
        let (fwd, right, up) = cam.basis();
        Raster {
            eye: cam.eye,
            fwd,
            right,
            up,
            scale: cam.world_per_px(cam.eye + fwd),
            persp: cam.is_perspective(),
            w: cam.width,
            h: cam.height,
        }
    }

    /// Pixel `(x, y)`'s centre ray `o + t·b`, with `b·forward = 1` (so `t` is the depth the
    /// discs' rows give).
    #[inline]
    fn ray(&self, x: u32, y: u32) -> (DVec3, DVec3) {
        let sx = (x as f64 + 0.5 - 0.5 * self.w as f64) * self.scale;
        let sy = (0.5 * self.h as f64 - (y as f64 + 0.5)) * self.scale;
        if self.persp {
            (self.eye, self.fwd + self.right * sx + self.up * sy)
        } else {
            (self.eye + self.right * sx + self.up * sy, self.fwd)
        }
    }

    /// A disc's frame against the camera's, once per disc: each row's coefficients are then a
    /// few multiply-adds ([`Raster::row`]) instead of a dozen dot products.
    fn axes(&self, d: &Surfel) -> DiscAxes {
        let axes = [d.d1, d.d2(), d.normal];
        let on = |v: DVec3| [v.dot(axes[0]), v.dot(axes[1]), v.dot(axes[2])];
        DiscAxes { eye: on(self.eye - d.center), fwd: on(self.fwd), right: on(self.right), up: on(self.up) }
    }

    #[inline]
    fn row(&self, a: &DiscAxes, d: &Surfel, y: u32) -> DiscRow {
        let scale = self.scale;
        let sy = (0.5 * self.h as f64 - (y as f64 + 0.5)) * scale;
        // The ray origin relative to the centre and the direction, each `p + x'·px`, along the
        // disc's axes.
        let mix = |p: [f64; 3], q: [f64; 3], t: f64| [p[0] + q[0] * t, p[1] + q[1] * t, p[2] + q[2] * t];
        let scaled = |p: [f64; 3]| [p[0] * scale, p[1] * scale, p[2] * scale];
        let (q0, qx, b0, bx) = if self.persp {
            (a.eye, [0.0; 3], mix(a.fwd, a.up, sy), scaled(a.right))
        } else {
            (mix(a.eye, a.up, sy), scaled(a.right), a.fwd, [0.0; 3])
        };
        DiscRow { q0, qx, b0, bx, k: d.k, rr: d.radius * d.radius, clip: d.clip, half_w: 0.5 * self.w as f64 }
    }
}

/// The eye (relative to a disc's centre) and the camera's axes in the disc's frame
/// `[d1, d2, normal]`.
#[derive(Clone, Copy, Debug)]
struct DiscAxes {
    eye: [f64; 3],
    fwd: [f64; 3],
    right: [f64; 3],
    up: [f64; 3],
}

impl DiscRow {
    /// The depth at which pixel `x`'s ray first meets the patch, if it does.
    #[inline]
    fn depth(&self, x: u32) -> Option<f64> {
        let s = x as f64 + 0.5 - self.half_w;
        let at = |i: usize| (self.q0[i] + s * self.qx[i], self.b0[i] + s * self.bx[i]);
        let ((u0, ub), (v0, vb), (w0, wb)) = (at(0), at(1), at(2));
        let [k1, k2] = self.k;
        let on = |t: f64| {
            let (u, v) = (u0 + t * ub, v0 + t * vb);
            t > 0.0 && !(u * u + v * v > self.rr) && self.clip.iter().all(|&[a, b, c]| !(a * u + b * v > c))
        };
        // w(t) + (k1·u(t)² + k2·v(t)²)/2 = qa·t² + qb·t + qc.
        let qa = 0.5 * (k1 * ub * ub + k2 * vb * vb);
        let qb = wb + k1 * u0 * ub + k2 * v0 * vb;
        let qc = w0 + 0.5 * (k1 * u0 * u0 + k2 * v0 * v0);
        if qa == 0.0 {
            if qb.abs() < 1e-12 {
                return None;
            }
            let t = -qc / qb;
            return on(t).then_some(t);
        }
        let disc = qb * qb - 4.0 * qa * qc;
        if !(disc >= 0.0) {
            return None;
        }
        // The roots without cancellation: q/qa and qc/q.
        let q = -0.5 * (qb + disc.sqrt().copysign(qb));
        if q == 0.0 {
            return None;
        }
        let (r1, r2) = (q / qa, qc / q);
        let (lo, hi) = if r1 <= r2 { (r1, r2) } else { (r2, r1) };
        if on(lo) {
            Some(lo)
        } else if on(hi) {
            Some(hi)
        } else {
            None
        }
    }
}

/// The surfels of a set of particles, trimmed at the given feature-line points.
pub fn surfels(
    s: &Surface,
    cam: &Camera,
    cfg: &SurfelConfig,
    particles: &[DVec3],
    spacing: f64,
    feature_points: &[DVec3],
) -> Vec<Surfel> {
    let curv: Vec<_> = particles.par_iter().map(|&x| s.curvature(x)).collect();
    surfels_with(cam, cfg, particles, &curv, spacing, feature_points)
}

/// [`surfels`] from the curvature at each particle, taken already (a particle at rest keeps
/// its measures, [`crate::particles::Particles::measure`]).
pub fn surfels_with(
    cam: &Camera,
    cfg: &SurfelConfig,
    particles: &[DVec3],
    curvatures: &[Option<nib_field::curvature::Curvature>],
    spacing: f64,
    feature_points: &[DVec3],
) -> Vec<Surfel> {
    assert_eq!(particles.len(), curvatures.len(), "a curvature for every particle");
    let frame = cam.frame();
    let base = cfg.radius_scale * spacing;
    let fgrid = (!feature_points.is_empty()).then(|| Grid::new(feature_points, base.max(1e-300)));
    particles
        .par_iter()
        .zip(curvatures)
        .filter_map(|(&x, c)| {
            let c = (*c)?;
            let kmax = c.k1.abs().max(c.k2.abs());
            let wpp = frame.world_per_px(x);
            let curved = cfg.curved;
            let limit = if curved { cfg.patch_curvature_limit } else { cfg.curvature_limit };
            let mut r = base;
            if kmax > 0.0 {
                r = r.min(limit / kmax);
            }
            let mut clip = [NO_CLIP; 2];
            if let Some(g) = &fgrid {
                if curved {
                    r = trim(g, feature_points, x, c.d1, c.d2, r, 0.5 * wpp, &mut clip);
                } else {
                    let mut d2 = f64::INFINITY;
                    g.for_neighbours(x, |j| d2 = d2.min(feature_points[j].distance_squared(x)));
                    r = r.min(d2.sqrt());
                }
            }
            let flat_sag = 0.5 * kmax * r * r;
            let (k, back) = if curved {
                // The osculating paraboloid of a sphere stands out of it by κ³r⁴/8 at the rim;
                // the flat disc's sagitta on top covers the surface's third-order terms
                // (measured with ¼ px of slack: half of it lost about 1 % of the seashell's and
                // the stalagmite's visible contours, a tenth of it 3 %).
                ([c.k1, c.k2], 0.125 * kmax.powi(3) * r.powi(4) + flat_sag)
            } else {
                ([0.0; 2], flat_sag)
            };
            let back = back + cfg.offset_px * wpp;
            Some(Surfel { center: x - c.normal * back, normal: c.normal, radius: r, k, d1: c.d1, clip })
        })
        .collect()
}

/// The radius of a patch at `x` (tangent frame `d1`, `d2`, at most `r`) and its clip lines so
/// that it never reaches past a feature-line point by more than `tol` in the tangent plane.
///
/// A convex crease's tangent plane runs outside the other piece and would hide the crease
/// itself, so the patch must stop at the crease. Shrinking the disc to the nearest crease
/// point ([F05]: surfels are "trimmed at feature lines") left a sixth of the train's image
/// without discs; a cut along the crease keeps the rest of the disc. The first line passes
/// through the nearest feature point, across the direction to it; the second through the
/// nearest point the first does not cut off (the other side of a thin part, a corner); the
/// radius then stops at the nearest point neither cuts off.
#[allow(clippy::too_many_arguments)]
fn trim(g: &Grid, pts: &[DVec3], x: DVec3, d1: DVec3, d2: DVec3, r: f64, tol: f64, clip: &mut [[f64; 3]; 2]) -> f64 {
    let uv = |j: usize| {
        let d = pts[j] - x;
        (d.dot(d1), d.dot(d2))
    };
    let cut = |clip: &[[f64; 3]; 2], (u, v): (f64, f64)| clip.iter().any(|&[a, b, c]| a * u + b * v >= c - tol);
    for line in 0..2 {
        // The nearest point within `r` not cut off yet.
        let mut best: Option<(f64, (f64, f64))> = None;
        g.for_neighbours(x, |j| {
            let p = uv(j);
            let dd = p.0 * p.0 + p.1 * p.1;
            if dd < r * r && !cut(clip, p) && best.is_none_or(|(b, _)| dd < b) {
                best = Some((dd, p));
            }
        });
        let Some((dd, (u, v))) = best else { return r };
        let d = dd.sqrt();
        if d <= tol {
            // On the crease: no direction to cut along.
            return d;
        }
        clip[line] = [u / d, v / d, d];
    }
    let mut rr = r * r;
    g.for_neighbours(x, |j| {
        let p = uv(j);
        let dd = p.0 * p.0 + p.1 * p.1;
        if dd < rr && !cut(clip, p) {
            rr = dd;
        }
    });
    rr.sqrt()
}

/// Pixel rectangle `[x0, x1) × [y0, y1)` a disc can cover (clipped to the image), and a lower
/// bound of its depth at every pixel.
///
/// A curved patch lies in the cylinder over its disc between its height bounds: the convex
/// hull of the disc raised to either bound, so its image lies in the hull of theirs, and the
/// box of those two ellipses bounds it ([`CameraFrame::circle_bounds`]); so does the least
/// depth of either for its depth (depth is affine in position). The depth bound is lowered by
/// a billionth, far beyond the rounding of a pixel's computed depth, so that a disc is never
/// passed over for a pixel it meets ([`ZBuffer::disc_depths_before`]).
fn footprint(cam: &CameraFrame, (w, h): (u32, u32), sf: &Surfel) -> Option<([u32; 4], f64)> {
    let (t1, t2) = nib_field::curvature::tangent_basis(sf.normal);
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    let mut zmin = f64::INFINITY;
    let (w_lo, w_hi) = sf.heights();
    let levels: &[f64] = if w_lo == w_hi { &[w_lo] } else { &[w_lo, w_hi] };
    let r = sf.radius;
    let (c0, a, b, n) =
        (cam.to_view(sf.center - cam.eye()), cam.to_view(t1 * r), cam.to_view(t2 * r), cam.to_view(sf.normal));
    for &w in levels {
        let (l, h, z) = cam.circle_bounds(c0 + n * w, a, b)?;
        lo = lo.min(l);
        hi = hi.max(h);
        zmin = zmin.min(z);
    }
    let (w, h) = (w as f64, h as f64);
    let x0 = floor(lo.x).max(0.0);
    let y0 = floor(lo.y).max(0.0);
    let x1 = (hi.x.ceil() + 1.0).min(w);
    let y1 = (hi.y.ceil() + 1.0).min(h);
    let zmin = zmin - 1e-9 * zmin.abs();
    (x0 < x1 && y0 < y1).then_some(([x0 as u32, x1 as u32, y0 as u32, y1 as u32], zmin))
}

/// Which pixels of a point's 3×3 neighbourhood the visibility test asks
/// ([`ZBuffer::visible_by`]), and how many must have a disc or ribbon in front of the point for
/// it to be hidden.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Neighbourhood {
    /// All nine.
    All,
    /// All nine, but up to this many may be open (only where all nine lie in the image).
    AllBut(u32),
    /// A contour's: the point is hidden when each pixel whose centre lies at least
    /// `outside_px` beyond the line through it across the unit image direction `dir` (its
    /// outward direction) has something in front, and so does one of the others at least
    /// (where none does, the contour is seen in a sliver between its own surface and a nearer
    /// outline beside it). All nine if `dir` is zero, or if none of those pixels lies in the
    /// image.
    Outward {
        /// Outward unit direction in the image.
        dir: DVec2,
        /// How far outside, in pixels, a pixel centre must lie to be asked.
        outside_px: f64,
    },
}

impl ZBuffer {
    /// Bin the discs. A back-facing disc lies behind the front of a closed solid everywhere it
    /// could be seen, so it is culled: it would only double the work. Deterministic: bins list
    /// discs in input order.
    pub fn draw(cam: &Camera, discs: &[Surfel]) -> ZBuffer {
        let (w, h) = (cam.width, cam.height);
        let frame = cam.frame();
        // rayon's collect keeps the input order.
        let kept: Vec<((Surfel, [u32; 4]), f64)> = discs
            .par_iter()
            .filter(|d| !(d.normal.dot(cam.view_dir(d.center)) > 0.0))
            .filter_map(|d| footprint(&frame, (w, h), d).map(|(rect, zmin)| ((*d, rect), zmin)))
            .collect();
        let (kept, zmin): (Vec<_>, Vec<_>) = kept.into_iter().unzip();
        let raster = Raster::new(cam);
        let axes = kept.iter().map(|(d, _)| raster.axes(d)).collect();
        let (tx, ty) = (w.div_ceil(TILE) as usize, h.div_ceil(TILE) as usize);
        // Nearest bound first, so that a pixel's search for its nearest depth stops at the
        // first disc whose bound is not nearer than what it has ([`ZBuffer::nearest_depth`]),
        // and [`ZBuffer::disc_depths_before`]'s at the first that cannot be in front.
        let rects: Vec<[u32; 4]> = kept.iter().map(|(_, r)| *r).collect();
        let tiles = Bins::nearest_first(TILE, (w, h), &rects, &zmin);
        ZBuffer {
            width: w,
            height: h,
            surfels: discs.len(),
            raster,
            discs: kept,
            zmin,
            axes,
            tiles,
            tiles_x: tx,
            tris: vec![],
            tri_tiles: Bins::default(),
            nearest: NearestMemo::new(tx * ty),
        }
    }

    /// Close the band the sunken discs leave uncovered inside every contour.
    ///
    /// A disc is pushed back along its normal by its sagitta plus `offset_px` (so it never hides
    /// its own surface), and next to a contour, where the normal is perpendicular to the view,
    /// that moves its image inwards by as much: a band inside each outline is left without
    /// discs, and contours and lines passing just behind the outline showed through it (a
    /// quarter of the stalagmite's drawn ink was hidden ink). On the inner side of a contour
    /// (along `−n`) the surface's own fold covers that band, nearer than the contour where the
    /// radial curvature is positive (a visible-type contour), and where it is negative the sheet
    /// hiding the contour is nearer still. So a ribbon at the contour's depth, reaching
    /// `width(x)` world units inwards from each stretch, hides only what lies behind the fold
    /// there. Hidden contours get ribbons too: they sit behind what hides them, and testing
    /// which stretches are visible first doubled the cost of surfel visibility.
    ///
    /// `width` should stay under the narrowest part's image width: a ribbon wider than the part
    /// reaches past its far outline.
    pub fn add_contour_ribbons(&mut self, cam: &Camera, width: &(dyn Fn(DVec3) -> f64 + Sync), chains: &[RibbonChain]) {
        // One camera frame for all projections (the basis and the field of view's tangent were
        // recomputed per point); triangles per chain in parallel, collected in chain order.
        let frame = cam.frame();
        let (w, h) = (self.width as f64, self.height as f64);
        // Each contour point and its ribbon's inner corner, projected once (each was projected
        // five times, by the two triangles of either segment it ends), in parallel over all
        // points, in chain order.
        let corners: Vec<Option<[(DVec3, Projected); 2]>> = chains
            .iter()
            .flat_map(|ch| ch.points.iter().enumerate().map(|(i, &a)| (a, ch.normals.get(i).copied().flatten())))
            .collect::<Vec<_>>()
            .par_iter()
            .map(|&(a, n)| {
                let ia = a - n? * width(a);
                Some([(a, frame.project(a)), (ia, frame.project(ia))])
            })
            .collect();
        // A triangle of three projected corners with its pixel rectangle, clipped to the image
        // (none if off it or behind the eye).
        let bin = |c: [&(DVec3, Projected); 3]| {
            if c.iter().any(|(_, q)| !(q.depth > 0.0)) {
                return None;
            }
            let lo = c[0].1.px.min(c[1].1.px).min(c[2].1.px);
            let hi = c[0].1.px.max(c[1].1.px).max(c[2].1.px);
            let (x0, y0) = (floor(lo.x).max(0.0), floor(lo.y).max(0.0));
            let (x1, y1) = ((hi.x.ceil() + 1.0).min(w), (hi.y.ceil() + 1.0).min(h));
            let a = c[0].0;
            let zmin = c[0].1.depth.min(c[1].1.depth).min(c[2].1.depth);
            let t = Tri { a, e1: c[1].0 - a, e2: c[2].0 - a, zmin };
            (x0 < x1 && y0 < y1).then_some((t, [x0 as u32, x1 as u32, y0 as u32, y1 as u32]))
        };
        // Segments of all chains in one parallel pass (a model of one or two contours, the
        // peanut's, left the other core idle), in chain order: the outer edge `a b`, the inner
        // `ia ib`.
        let mut first = 0;
        let segments: Vec<(usize, usize)> = chains
            .iter()
            .flat_map(|ch| {
                let n = ch.points.len();
                let segs = if ch.closed && n > 2 { n } else { n.saturating_sub(1) };
                let at = first;
                first += n;
                (0..segs).map(move |i| (at + i, at + (i + 1) % n))
            })
            .collect();
        let per_segment: Vec<[Option<Binned>; 2]> = segments
            .par_iter()
            .map(|&(i, j)| {
                let (Some([a, ia]), Some([b, ib])) = (&corners[i], &corners[j]) else { return [None, None] };
                [bin([a, b, ib]), bin([a, ib, ia])]
            })
            .collect();
        let kept: Vec<Binned> = per_segment.into_iter().flatten().flatten().collect();
        // Nearest first, so that a pixel's search stops at the first triangle that cannot be
        // nearer than what it has (`ribbon_depth_at`).
        let rects: Vec<[u32; 4]> = kept.iter().map(|(_, r)| *r).collect();
        let zmin: Vec<f64> = kept.iter().map(|(t, _)| t.zmin).collect();
        let tiles = Bins::nearest_first(RIBBON_TILE, (self.width, self.height), &rects, &zmin);
        self.tris = kept;
        self.tri_tiles = tiles;
        // Depths asked before the ribbons were drawn are stale.
        self.nearest = NearestMemo::new(self.nearest.tiles.len());
    }

    /// Contour-ribbon triangles drawn ([`ZBuffer::add_contour_ribbons`]).
    pub fn ribbon_triangles(&self) -> usize {
        self.tris.len()
    }

    /// The depths of pixel `(x, y)`'s ray at the discs of its tile that it meets.
    #[inline]
    fn disc_depths(&self, x: u32, y: u32) -> impl Iterator<Item = f64> + '_ {
        self.disc_depths_before(x, y, 0.0, f64::INFINITY)
    }

    /// [`ZBuffer::disc_depths`] of the discs whose depth `t` may have `t + tol < depth` (by
    /// their `zmin` bound; rounding is monotone, so `zmin + tol < depth` misses
    /// none): the visibility test asks only for those, and most discs around a visible point lie
    /// behind it. The tile's list is sorted by `zmin`, so the search ends at the first disc
    /// past the bound.
    #[inline]
    fn disc_depths_before(&self, x: u32, y: u32, tol: f64, depth: f64) -> impl Iterator<Item = f64> + '_ {
        let list = self.tiles.at(x, y);
        list.iter().take_while(move |&&i| self.zmin[i as usize] + tol < depth).filter_map(move |&i| {
            let (d, [x0, x1, y0, y1]) = &self.discs[i as usize];
            if x < *x0 || x >= *x1 || y < *y0 || y >= *y1 {
                return None;
            }
            self.raster.row(&self.axes[i as usize], d, y).depth(x)
        })
    }

    /// The depths of pixel `(x, y)`'s ray at the ribbon triangles of its tile that it meets,
    /// nearest-bound first, for as long as `keep` holds for a triangle's `zmin` (a lower bound
    /// of its depth: a triangle's depth is an affine function of position, at least its
    /// vertices' least, and the tile's list is sorted by it).
    #[inline]
    fn ribbon_depths<'s>(&'s self, x: u32, y: u32, keep: impl Fn(f64) -> bool + 's) -> impl Iterator<Item = f64> + 's {
        let list = if self.tris.is_empty() { &[][..] } else { self.tri_tiles.at(x, y) };
        let ray = (!list.is_empty()).then(|| self.raster.ray(x, y));
        list.iter().map(|&i| &self.tris[i as usize]).take_while(move |(t, _)| keep(t.zmin)).filter_map(
            move |(t, [x0, x1, y0, y1])| {
                if x < *x0 || x >= *x1 || y < *y0 || y >= *y1 {
                    return None;
                }
                let (o, b) = ray?;
                t.hit(o, b)
            },
        )
    }

    /// The nearest ribbon depth at pixel `(x, y)` if nearer than `best`, else `best`.
    #[inline]
    fn ribbon_depth_at(&self, x: u32, y: u32, best: f64) -> f64 {
        self.ribbon_depths(x, y, |z| z < best).fold(best, f64::min)
    }

    /// The nearest disc depth at pixel `(x, y)` (inside the image); infinity where no disc
    /// covers it.
    pub fn depth_at(&self, x: u32, y: u32) -> f64 {
        let best = self.disc_depths(x, y).fold(f64::INFINITY, f64::min);
        self.ribbon_depth_at(x, y, best)
    }

    /// The whole buffer, row-major, disc by disc and row by row (in 16-row bands in parallel),
    /// and the number of pixels written: what [`ZBuffer::depth_at`] gives at every pixel, for
    /// tests and pictures.
    pub fn raster(&self) -> (Vec<f64>, usize) {
        let (w, h) = (self.width, self.height);
        let band = 16u32;
        let mut depth = vec![f64::INFINITY; w as usize * h as usize];
        let frags: usize = depth
            .par_chunks_mut(band as usize * w as usize)
            .enumerate()
            .map(|(bi, rows)| {
                let by0 = bi as u32 * band;
                let by1 = (by0 + band).min(h);
                let mut frags = 0usize;
                for ((d, [x0, x1, y0, y1]), a) in self.discs.iter().zip(&self.axes) {
                    for y in (*y0).max(by0)..(*y1).min(by1) {
                        let r = self.raster.row(a, d, y);
                        let row = &mut rows[((y - by0) * w) as usize..][..w as usize];
                        for x in *x0..*x1 {
                            if let Some(t) = r.depth(x) {
                                let cell = &mut row[x as usize];
                                if t < *cell {
                                    *cell = t;
                                }
                                frags += 1;
                            }
                        }
                    }
                }
                for y in by0..by1 {
                    for x in 0..w {
                        let cell = &mut rows[((y - by0) * w + x) as usize];
                        *cell = self.ribbon_depth_at(x, y, *cell);
                    }
                }
                frags
            })
            .sum();
        (depth, frags)
    }

    /// Whether a world point is in front of the discs at its pixel (with `tol` world units of
    /// slack). Points outside the image are visible.
    ///
    /// The test uses the farthest depth of the pixel's 3×3 neighbourhood: a pixel's centre ray
    /// is not the ray of the point tested in it, and next to a contour, where depth changes
    /// steeply across a pixel, the centre ray meets the surface well in front of the contour
    /// point. The neighbourhood keeps a contour visible and costs at most a pixel of hidden
    /// line next to an occluding outline.
    pub fn visible(&self, cam: &Camera, x: DVec3, tol: f64) -> bool {
        self.visible_in(&cam.frame(), x, tol, Neighbourhood::All)
    }

    /// [`ZBuffer::visible`] asking the pixels `nb` names.
    pub fn visible_by(&self, cam: &Camera, x: DVec3, tol: f64, nb: Neighbourhood) -> bool {
        self.visible_in(&cam.frame(), x, tol, nb)
    }

    /// [`ZBuffer::visible_by`] with the camera's frame computed once by the caller.
    fn visible_in(&self, frame: &CameraFrame, x: DVec3, tol: f64, nb: Neighbourhood) -> bool {
        let Some((q, px, py)) = self.pixel_of(frame, x) else { return true };
        let (w, h) = (self.width, self.height);
        let full = px >= 1 && py >= 1 && px + 1 < w && py + 1 < h;
        let (allow, side) = match nb {
            Neighbourhood::All => (0, None),
            // At the image's edge the neighbourhood is cut short: all of it is asked.
            Neighbourhood::AllBut(k) => (if full { k } else { 0 }, None),
            Neighbourhood::Outward { dir, outside_px } => (0, (dir != DVec2::ZERO).then_some((dir, outside_px))),
        };
        // Hidden only if each pixel asked has a disc or ribbon in front (all but `allow`): its
        // nearest depth `t` has `t + tol < depth`, kept once asked ([`NearestMemo`]).
        let outer = |x: u32, y: u32| {
            side.is_none_or(|(d, outside)| (DVec2::new(x as f64 + 0.5, y as f64 + 0.5) - q.px).dot(d) >= outside)
        };
        let (xs, ys) = (px.saturating_sub(1)..=(px + 1).min(w - 1), py.saturating_sub(1)..=(py + 1).min(h - 1));
        let (mut open, mut asked) = (0, 0);
        for y in ys.clone() {
            for x in xs.clone() {
                if outer(x, y) {
                    asked += 1;
                    if !self.covered_in_front(x, y, tol, q.depth) {
                        open += 1;
                        if open > allow {
                            return true;
                        }
                    }
                }
            }
        }
        if side.is_none() {
            return false;
        }
        if asked == 0 {
            // The pixels outside the outline lie off the image: all nine are asked.
            return self.visible_in(frame, x, tol, Neighbourhood::All);
        }
        // Outside the outline all in front: hidden if something in front shows inside it too.
        // Where nothing does, the contour is seen in a sliver between its own surface and a
        // nearer outline running beside it (the train seen end on, each car's top just under
        // the next one's).
        for y in ys {
            for x in xs.clone() {
                if !outer(x, y) && self.covered_in_front(x, y, tol, q.depth) {
                    return false;
                }
            }
        }
        true
    }

    /// Whether the buffer's "visible" for `x` may be wrong ([`SurfelConfig::verify_rays`]):
    /// something lies in front of it at one of its nine pixels, or no disc at any of them lies
    /// near its own depth (within `tol` in front and `own` behind), so that the buffer holds no
    /// surface there to test it against (parts too small for the particles to give them discs:
    /// the train's wheels and hubs). A contour's ribbons do not count as its surface: they are
    /// drawn from the contour itself, and counting them let contours just behind the train's
    /// disc-less wheel faces through (94.8 % precision on a frame where rays score 99.9 %).
    /// All nine pixels are asked, a contour's inner ones too, although
    /// its own surface stands in front of it there: asking only those outside its outline cast
    /// a third of the rays on the seashell and stalagmite, and left 1.4 and 2.4 % hidden ink
    /// instead of 0.36 and 0.03 % (single views, measured with ribbons counted and before the
    /// walk into hidden runs: contours behind an occluder whose outline runs just outside
    /// them, and holes between the occluder's discs).
    fn uncertain_in(&self, frame: &CameraFrame, x: DVec3, tol: f64, own: f64) -> bool {
        let Some((q, px, py)) = self.pixel_of(frame, x) else { return false };
        let (w, h) = (self.width, self.height);
        let (lo, hi) = (q.depth - tol, q.depth + own);
        let near = |t: f64| t >= lo && t <= hi;
        let mut seen_own = false;
        for y in py.saturating_sub(1)..=(py + 1).min(h - 1) {
            for x in px.saturating_sub(1)..=(px + 1).min(w - 1) {
                if self.covered_in_front(x, y, tol, q.depth) {
                    return true;
                }
                seen_own = seen_own || self.disc_depths_before(x, y, -own, q.depth).any(near);
            }
        }
        !seen_own
    }

    /// `x` projected, with the pixel it falls in; `None` outside the image.
    fn pixel_of(&self, frame: &CameraFrame, x: DVec3) -> Option<(Projected, u32, u32)> {
        let q = frame.project(x);
        let (px, py) = (floor(q.px.x), floor(q.px.y));
        let inside = px >= 0.0 && py >= 0.0 && px < self.width as f64 && py < self.height as f64;
        inside.then_some((q, px as u32, py as u32))
    }

    /// Whether some disc or ribbon at pixel `(x, y)` has a depth `t` with `t + tol < depth`:
    /// the same answer as `depth_at(x, y) + tol < depth`.
    fn covered_in_front(&self, x: u32, y: u32, tol: f64, depth: f64) -> bool {
        self.nearest_depth(x, y) + tol < depth
    }

    /// [`ZBuffer::depth_at`], kept once asked ([`NearestMemo`]).
    fn nearest_depth(&self, x: u32, y: u32) -> f64 {
        let tile = (x / TILE) as usize + (y / TILE) as usize * self.tiles_x;
        let slot = self.nearest.slot(tile, x, y);
        if let Some(bits) = slot.map(|s| s.load(std::sync::atomic::Ordering::Relaxed)).filter(|&b| b != UNASKED) {
            return f64::from_bits(bits);
        }
        // Discs nearest-bound first: the search ends at the first whose bound is not nearer
        // than the depth found so far.
        let mut best = f64::INFINITY;
        for &i in self.tiles.get(tile) {
            let i = i as usize;
            if !(self.zmin[i] < best) {
                break;
            }
            let (d, [x0, x1, y0, y1]) = &self.discs[i];
            if x < *x0 || x >= *x1 || y < *y0 || y >= *y1 {
                continue;
            }
            if let Some(t) = self.raster.row(&self.axes[i], d, y).depth(x) {
                best = best.min(t);
            }
        }
        let best = self.ribbon_depth_at(x, y, best);
        if let Some(s) = slot {
            s.store(best.to_bits(), std::sync::atomic::Ordering::Relaxed);
        }
        best
    }
}

/// What a chain's points are, for the pixels their test asks ([`Neighbourhood`]).
#[derive(Clone, Copy, Debug)]
pub enum ChainKind<'a> {
    /// A contour, with the surface's outward normal at each point (`None` where it has none):
    /// its own surface lies on the side of `−n`.
    Contour(&'a [Option<DVec3>]),
    /// A feature line: its own pieces lie on both sides.
    Crease,
}

/// Surfel visibility of a chain's points: every vertex is tested (a buffer lookup is cheap),
/// and each change is placed by bisection on the straight segment, with a visible and a hidden
/// copy of the crossing point inserted, as in the ray-cast version. A contour's points ask
/// only the pixels outside its outline ([`SurfelConfig::contour_outside_px`]); a crease's
/// all nine but [`SurfelConfig::crease_open`].
pub fn chain_visibility(
    zb: &ZBuffer,
    cam: &Camera,
    cfg: &SurfelConfig,
    pts: &[DVec3],
    closed: bool,
    kind: ChainKind,
    verify: Option<Verify>,
) -> (Vec<DVec3>, Vec<bool>) {
    let n = pts.len();
    let frame = cam.frame();
    let segs = if closed { n } else { n.saturating_sub(1) };
    let (vis, by_ray) = match verify {
        None => (vertex_visibility(zb, cam, cfg, pts, kind), vec![]),
        Some(ray) => verified_vertices(zb, &frame, cfg, pts, closed, kind, ray),
    };
    // A change with a ray's answer at either end is placed by rays (the buffer's answer there
    // is the one in doubt); the others by the buffer, with rays where it cannot vouch.
    let test = |x: DVec3, nrm: Option<DVec3>, rays: bool| match verify {
        Some(ray) if rays => ray(x, false),
        _ => judge(zb, &frame, cfg, x, kind.at(cfg, &frame, x, nrm), verify),
    };
    let mut out_p = Vec::with_capacity(n + 4);
    let mut out_v = Vec::with_capacity(n + 4);
    for i in 0..n {
        out_p.push(pts[i]);
        out_v.push(vis[i]);
        let j = (i + 1) % n;
        if i < segs && vis[i] != vis[j] {
            let (mut a, mut b) = (pts[i], pts[j]);
            // Between two contour points the normal turns little (a step is 2 px): their mean.
            let nm = match (kind.normal(i), kind.normal(j)) {
                (Some(p), Some(q)) => (p + q).try_normalize(),
                (p, q) => p.or(q),
            };
            let rays = by_ray.get(i).is_some_and(|&r| r) || by_ray.get(j).is_some_and(|&r| r);
            for _ in 0..cfg.refine_iters {
                if !(frame.project(a).px.distance(frame.project(b).px) >= cfg.refine_px) {
                    break;
                }
                let m = 0.5 * (a + b);
                if test(m, nm, rays) == vis[i] {
                    a = m;
                } else {
                    b = m;
                }
            }
            let c = 0.5 * (a + b);
            out_p.extend([c, c]);
            out_v.extend([vis[i], !vis[i]]);
        }
    }
    (out_p, out_v)
}

/// The surfel test of each of a chain's points, as [`chain_visibility`] takes it (in parallel
/// over the points: one or two long contours, the peanut's, kept one core).
pub fn vertex_visibility(zb: &ZBuffer, cam: &Camera, cfg: &SurfelConfig, pts: &[DVec3], kind: ChainKind) -> Vec<bool> {
    let frame = cam.frame();
    (0..pts.len())
        .into_par_iter()
        .map(|i| {
            let x = pts[i];
            zb.visible_in(&frame, x, tol(cfg, &frame, x), kind.at(cfg, &frame, x, kind.normal(i)))
        })
        .collect()
}

/// [`vertex_visibility`] with `ray` asked where the buffer may be wrong
/// ([`SurfelConfig::verify_rays`]), and whether each answer is a ray's.
///
/// Where the buffer finds a point visible but cannot vouch for it: along a run of such points,
/// as in the ray-cast test, a ray is cast at every [`SurfelConfig::verify_every`]-th point and
/// at the run's ends, and at the points between two that disagree; the others take their
/// neighbours' answer. Where it finds a point hidden next to a visible one: an occluder's discs
/// overhang its outline by up to their radius, so the buffer hides a contour a little before it
/// passes behind (the seashell lost 1.1 % of its recall so); rays walk into the hidden run
/// until one agrees.
fn verified_vertices(
    zb: &ZBuffer,
    frame: &CameraFrame,
    cfg: &SurfelConfig,
    pts: &[DVec3],
    closed: bool,
    kind: ChainKind,
    ray: Verify,
) -> (Vec<bool>, Vec<bool>) {
    let judged: Vec<(bool, bool)> = (0..pts.len())
        .into_par_iter()
        .map(|i| {
            let x = pts[i];
            let (t, nb) = (tol(cfg, frame, x), kind.at(cfg, frame, x, kind.normal(i)));
            let seen = zb.visible_in(frame, x, t, nb);
            (seen, seen && zb.uncertain_in(frame, x, t, cfg.own_px * frame.world_per_px(x)))
        })
        .collect();
    let mut vis: Vec<bool> = judged.iter().map(|j| j.0).collect();
    let every = cfg.verify_every.max(1);
    // The runs of uncertain points, `[a, b]`, and the points of each asked first.
    let mut runs = vec![];
    let mut i = 0;
    while i < pts.len() {
        if judged[i].1 {
            let a = i;
            while i + 1 < pts.len() && judged[i + 1].1 {
                i += 1;
            }
            runs.push((a, i));
        }
        i += 1;
    }
    let first: Vec<usize> =
        runs.iter().flat_map(|&(a, b)| (a..=b).step_by(every).chain(((b - a) % every != 0).then_some(b))).collect();
    let answers: Vec<bool> = first.par_iter().map(|&i| ray(pts[i], true)).collect();
    let mut between = vec![];
    for (w, (&i, &v)) in first.iter().zip(&answers).enumerate() {
        vis[i] = v;
        if let (Some(&j), Some(&u)) = (first.get(w + 1), answers.get(w + 1)) {
            // Consecutive tested points of one run are at most `every` apart.
            if j > i && j - i <= every && judged[i + 1..j].iter().all(|p| p.1) {
                if u == v {
                    vis[i + 1..j].iter_mut().for_each(|x| *x = v);
                } else {
                    between.extend(i + 1..j);
                }
            }
        }
    }
    let rest: Vec<bool> = between.par_iter().map(|&i| ray(pts[i], true)).collect();
    let mut by_ray: Vec<bool> = judged.iter().map(|j| j.1).collect();
    for (&i, v) in between.iter().zip(rest) {
        vis[i] = v;
    }
    // Into each hidden run from its visible neighbour, while the rays see the points.
    let n = pts.len();
    let segs = if closed { n } else { n.saturating_sub(1) };
    let step = |k: usize, fwd: bool| match (fwd, closed) {
        (true, _) if k + 1 < n => Some(k + 1),
        (true, true) => Some(0),
        (false, _) if k > 0 => Some(k - 1),
        (false, true) => Some(n - 1),
        _ => None,
    };
    let entries: Vec<(usize, bool)> = (0..segs)
        .filter_map(|i| {
            let j = (i + 1) % n;
            match (vis[i], vis[j]) {
                (true, false) if !by_ray[j] => Some((j, true)),
                (false, true) if !by_ray[i] => Some((i, false)),
                _ => None,
            }
        })
        .collect();
    let walked: Vec<(Vec<usize>, Option<usize>)> = entries
        .par_iter()
        .map(|&(h, fwd)| {
            let (mut seen, mut k) = (vec![], Some(h));
            // At most the chain's length: each point is asked once.
            while let Some(i) = k.filter(|&i| !vis[i] && !by_ray[i] && seen.len() < n) {
                if !ray(pts[i], true) {
                    return (seen, Some(i));
                }
                seen.push(i);
                k = step(i, fwd);
            }
            (seen, None)
        })
        .collect();
    for (seen, confirmed) in walked {
        for i in seen {
            (vis[i], by_ray[i]) = (true, true);
        }
        if let Some(i) = confirmed {
            by_ray[i] = true;
        }
    }
    (vis, by_ray)
}

/// The buffer's answer for `x`, asked of `verify` instead where it finds `x` visible but
/// uncertain.
fn judge(
    zb: &ZBuffer,
    frame: &CameraFrame,
    cfg: &SurfelConfig,
    x: DVec3,
    nb: Neighbourhood,
    verify: Option<Verify>,
) -> bool {
    let t = tol(cfg, frame, x);
    let seen = zb.visible_in(frame, x, t, nb);
    match verify {
        Some(ray) if seen && zb.uncertain_in(frame, x, t, cfg.own_px * frame.world_per_px(x)) => ray(x, false),
        _ => seen,
    }
}

/// The visibility test's depth slack at `x`, in world units.
fn tol(cfg: &SurfelConfig, frame: &CameraFrame, x: DVec3) -> f64 {
    cfg.tolerance_px * frame.world_per_px(x)
}

impl ChainKind<'_> {
    /// The normal at point `i` (a contour's).
    fn normal(&self, i: usize) -> Option<DVec3> {
        match self {
            ChainKind::Contour(ns) => ns.get(i).copied().flatten(),
            ChainKind::Crease => None,
        }
    }

    /// The pixels asked for a point `x` of this kind with normal `nrm`: a contour's normal
    /// points out of its outline in the image, since `n·V = 0` there.
    fn at(&self, cfg: &SurfelConfig, frame: &CameraFrame, x: DVec3, nrm: Option<DVec3>) -> Neighbourhood {
        match (self, nrm) {
            (ChainKind::Crease, _) => Neighbourhood::AllBut(cfg.crease_open),
            (ChainKind::Contour(_), Some(nrm)) => {
                let wpp = frame.world_per_px(x);
                let dir = (frame.project(x + nrm * wpp).px - frame.project(x).px).normalize_or_zero();
                Neighbourhood::Outward { dir, outside_px: cfg.contour_outside_px }
            }
            (ChainKind::Contour(_), None) => Neighbourhood::All,
        }
    }
}

/// Surfel visibility of particles: front-facing wanted particles whose depth passes the buffer.
pub fn particle_visibility(
    zb: &ZBuffer,
    cam: &Camera,
    cfg: &SurfelConfig,
    particles: &[DVec3],
    wanted: &[bool],
) -> Vec<bool> {
    let frame = cam.frame();
    particles
        .par_iter()
        .zip(wanted)
        .map(|(&x, &w)| w && zb.visible_in(&frame, x, cfg.tolerance_px * frame.world_per_px(x), Neighbourhood::All))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The visibility test as it was: the farthest of the nine pixels' nearest depths.
    fn visible_by_nearest(zb: &ZBuffer, cam: &Camera, x: DVec3, tol: f64) -> bool {
        let q = cam.frame().project(x);
        let (px, py) = (q.px.x.floor(), q.px.y.floor());
        if px < 0.0 || py < 0.0 || px >= zb.width as f64 || py >= zb.height as f64 {
            return true;
        }
        let (px, py) = (px as u32, py as u32);
        let mut far = f64::NEG_INFINITY;
        for y in py.saturating_sub(1)..=(py + 1).min(zb.height - 1) {
            for x in px.saturating_sub(1)..=(px + 1).min(zb.width - 1) {
                far = far.max(zb.depth_at(x, y));
            }
        }
        !(far + tol < q.depth)
    }

    /// [`ZBuffer::visible_by`] from the nearest depths: the pixels asked (those at least
    /// `outside` beyond the line across `dir`, or all), counted open where the nearest depth is
    /// not in front, visible once more than `allow` are, or with a side where none of the rest
    /// is in front (all nine if no pixel of that side lies in the image).
    fn visible_by_nearest_of(
        zb: &ZBuffer,
        cam: &Camera,
        x: DVec3,
        tol: f64,
        allow: u32,
        side: Option<(DVec2, f64)>,
    ) -> bool {
        let q = cam.frame().project(x);
        let (px, py) = (q.px.x.floor(), q.px.y.floor());
        if px < 0.0 || py < 0.0 || px >= zb.width as f64 || py >= zb.height as f64 {
            return true;
        }
        let (px, py) = (px as u32, py as u32);
        let full = px >= 1 && py >= 1 && px + 1 < zb.width && py + 1 < zb.height;
        let (mut open, mut asked_any, mut inside_front, mut any_open) = (0, false, false, false);
        for y in py.saturating_sub(1)..=(py + 1).min(zb.height - 1) {
            for x in px.saturating_sub(1)..=(px + 1).min(zb.width - 1) {
                let asked = side.is_none_or(|(d, o)| (DVec2::new(x as f64 + 0.5, y as f64 + 0.5) - q.px).dot(d) >= o);
                let front = zb.depth_at(x, y) + tol < q.depth;
                asked_any |= asked;
                any_open |= !front;
                if asked && !front {
                    open += 1;
                }
                if !asked && front {
                    inside_front = true;
                }
            }
        }
        if side.is_some() && !asked_any {
            return any_open;
        }
        open > (if full { allow } else { 0 }) || (side.is_some() && !inside_front)
    }

    /// A chain segment running from behind a disc out past its rim: the change is placed within
    /// half of `refine_px` (the bracket's midpoint) of where the buffer's answer flips, found
    /// by sampling the segment at 1/1000 px. With the default 1/4 px and with 1/32 px.
    #[test]
    fn surfel_visibility_change_lies_within_half_the_bracket() {
        let c = test_camera(crate::camera::Projection::Perspective { fov_y_deg: 30.0 });
        let frame = c.frame();
        // A disc in front, facing the eye, and a chain behind it running out past its rim.
        let disc = Surfel::disc(DVec3::new(0.0, 0.0, 1.0), (c.eye - DVec3::new(0.0, 0.0, 1.0)).normalize(), 0.4);
        let zb = ZBuffer::draw(&c, &[disc]);
        // About 2 px apart (30 px per unit at this depth).
        let pts: Vec<DVec3> = (0..40).map(|i| DVec3::new(0.07 * i as f64, 0.05, -0.5)).collect();
        let normals = vec![Some(DVec3::Y); pts.len()];
        for (kind, refine_px) in [
            (ChainKind::Crease, 0.25),
            (ChainKind::Crease, 1.0 / 32.0),
            (ChainKind::Contour(&normals), 0.25),
            (ChainKind::Contour(&normals), 1.0 / 32.0),
        ] {
            let cfg = SurfelConfig { refine_px, ..Default::default() };
            let tol = |x: DVec3| cfg.tolerance_px * frame.world_per_px(x);
            let nb = |x: DVec3| match kind {
                ChainKind::Crease => Neighbourhood::AllBut(cfg.crease_open),
                ChainKind::Contour(_) => {
                    let dir = (frame.project(x + DVec3::Y * 1e-3).px - frame.project(x).px).normalize();
                    Neighbourhood::Outward { dir, outside_px: cfg.contour_outside_px }
                }
            };
            let (out, vis) = chain_visibility(&zb, &c, &cfg, &pts, false, kind, None);
            let changes: Vec<usize> =
                (1..out.len()).filter(|&i| out[i] == out[i - 1] && vis[i] != vis[i - 1]).collect();
            assert_eq!(changes.len(), 1, "one change (hidden behind the disc, then visible past it)");
            let at = out[changes[0]];
            // The segment holding it, and the flip by dense sampling.
            let k = pts.iter().position(|p| p.x > at.x).expect("the change lies inside the chain") - 1;
            let (p, q) = (pts[k], pts[k + 1]);
            let v0 = zb.visible_in(&frame, p, tol(p), nb(p));
            let flip = (1..=1000)
                .map(|i| p + (q - p) * (i as f64 / 1000.0))
                .find(|&m| zb.visible_in(&frame, m, tol(m), nb(m)) != v0)
                .expect("the answer flips on the segment");
            let err = frame.project(at).px.distance(frame.project(flip).px);
            assert!(err <= 0.5 * refine_px + 2e-3, "{kind:?} refine_px {refine_px}: change {err} px from the flip");
            assert!(!vis[0] && *vis.last().unwrap(), "hidden behind the disc, visible past its rim");
        }
    }

    /// A chain point behind two discs that leave a narrow gap beside it: a contour's test asks
    /// the pixels outside its outline, so the gap shows the point only when it lies on the
    /// outer side; a crease's allows [`SurfelConfig::crease_open`] open pixels, fewer than the
    /// gap's column of three; the test of all nine sees the gap. And a contour whose outside is
    /// covered but nothing in front shows inside is seen, in a sliver beside a nearer outline.
    #[test]
    fn a_hole_inside_a_contour_does_not_show_it() {
        let c = test_camera(crate::camera::Projection::Perspective { fov_y_deg: 30.0 });
        let facing = |p: DVec3| (c.eye - p).normalize();
        let (a, b) = (DVec3::new(-0.43, 0.0, 1.0), DVec3::new(0.43, 0.0, 1.0));
        let zb = ZBuffer::draw(&c, &[Surfel::disc(a, facing(a), 0.4), Surfel::disc(b, facing(b), 0.4)]);
        // The first open pixel of the gap on the row through the discs' centres, and its width.
        let row = c.project(DVec3::new(0.0, 0.0, 1.0)).px.y.floor() as u32;
        let from = c.project(a).px.x as u32;
        let gap = (from..c.width).find(|&x| zb.depth_at(x, row).is_infinite()).expect("a gap between the discs");
        let width = (gap..c.width).take_while(|&x| zb.depth_at(x, row).is_infinite()).count();
        assert!((1..=3).contains(&width), "gap {width} px wide");
        for y in row - 1..=row + 1 {
            assert!(
                zb.depth_at(gap - 1, y).is_finite() && zb.depth_at(gap, y).is_infinite(),
                "the gap's edge is straight"
            );
        }
        // A point behind the discs, at the centre of the pixel left of the gap.
        let (o, d) = c.ray(DVec2::new(gap as f64 - 0.5, row as f64 + 0.5));
        let p = o + d * ((-0.5 - o.z) / d.z);
        let cfg = SurfelConfig::default();
        let vis = |kind| vertex_visibility(&zb, &c, &cfg, &[p], kind)[0];
        assert!(vis(ChainKind::Contour(&[Some(DVec3::X)])), "the gap lies outside the outline");
        assert!(!vis(ChainKind::Contour(&[Some(DVec3::NEG_X)])), "the gap lies inside the outline");
        assert!(vis(ChainKind::Contour(&[None])), "no normal: all nine asked");
        assert!(zb.visible(&c, p, tol(&cfg, &c.frame(), p)), "all nine");
        assert!(vis(ChainKind::Crease), "three open pixels are more than a crease's two");
        let lax = SurfelConfig { crease_open: 3, ..cfg };
        assert!(!vertex_visibility(&zb, &c, &lax, &[p], ChainKind::Crease)[0], "three allowed");
        // A contour seen in the sliver beside a nearer outline: covered outside, nothing in
        // front inside (the left disc alone, the point on the first pixel past its rim).
        let zb = ZBuffer::draw(&c, &[Surfel::disc(a, facing(a), 0.4)]);
        let (o, d) = c.ray(DVec2::new(gap as f64 + 0.5, row as f64 + 0.5));
        let p = o + d * ((-0.5 - o.z) / d.z);
        assert!(vertex_visibility(&zb, &c, &cfg, &[p], ChainKind::Contour(&[Some(DVec3::NEG_X)]))[0], "the sliver");
    }

    /// A contour point on the image's first column whose outward side lies off the image: all
    /// nine are asked, so the open pixel beside it (a disc's rim between the first and second
    /// columns) shows it, as the plain test does.
    #[test]
    fn a_contour_facing_off_the_image_asks_all_nine() {
        let c = test_camera(crate::camera::Projection::Perspective { fov_y_deg: 30.0 });
        let facing = |p: DVec3| (c.eye - p).normalize();
        let row = c.height / 2;
        // Slide a disc leftwards until its right rim lies between columns 0 and 1 on `row`.
        let (o, d) = c.ray(DVec2::new(1.0, row as f64 + 0.5));
        let edge = o + d * ((1.0 - o.z) / d.z);
        let zb = (0..2000)
            .map(|k| {
                let a = edge - DVec3::new(0.3 + 0.0002 * k as f64, 0.0, 0.0);
                ZBuffer::draw(&c, &[Surfel::disc(a, facing(a), 0.4)])
            })
            .find(|zb| (row - 1..=row + 1).all(|y| zb.depth_at(0, y).is_finite() && zb.depth_at(1, y).is_infinite()))
            .expect("a disc whose rim runs between the first two columns");
        let (o, d) = c.ray(DVec2::new(0.5, row as f64 + 0.5));
        let p = o + d * ((-0.5 - o.z) / d.z);
        let cfg = SurfelConfig::default();
        assert!(zb.visible(&c, p, tol(&cfg, &c.frame(), p)), "all nine: the second column is open");
        assert!(vertex_visibility(&zb, &c, &cfg, &[p], ChainKind::Contour(&[Some(DVec3::NEG_X)]))[0]);
    }

    /// [`SurfelConfig::verify_rays`] asks a ray only where the buffer cannot vouch for its
    /// "visible": not for a point on its own disc with nothing in front, nor for a point the
    /// buffer hides with no visible neighbour, but for a point with no disc of its own (a part
    /// the particles gave no discs), whose ray's answer is taken.
    #[test]
    fn verify_asks_rays_only_where_the_buffer_cannot_vouch() {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let c = test_camera(crate::camera::Projection::Perspective { fov_y_deg: 30.0 });
        let facing = |p: DVec3| (c.eye - p).normalize();
        let d = DVec3::new(0.0, 0.0, 1.0);
        let zb = ZBuffer::draw(&c, &[Surfel::disc(d, facing(d), 0.4)]);
        let cfg = SurfelConfig { verify_rays: true, ..SurfelConfig::default() };
        let asked = AtomicUsize::new(0);
        let hidden_by_ray = |_: DVec3, _: bool| {
            asked.fetch_add(1, Ordering::Relaxed);
            false
        };
        let one = |p: DVec3| {
            asked.store(0, Ordering::Relaxed);
            let (_, vis) = chain_visibility(&zb, &c, &cfg, &[p], false, ChainKind::Crease, Some(&hidden_by_ray));
            (vis[0], asked.load(Ordering::Relaxed))
        };
        assert_eq!(one(d), (true, 0), "on its own disc, nothing in front");
        assert_eq!(one(DVec3::new(0.0, 0.0, -0.5)), (false, 0), "behind the disc");
        let bare = DVec3::new(-0.7, 0.0, 1.0);
        assert!(vertex_visibility(&zb, &c, &cfg, &[bare], ChainKind::Crease)[0], "the buffer alone sees it");
        assert_eq!(one(bare), (false, 1), "no disc of its own: the ray decides");
    }

    /// An occluder's discs overhang its outline: a chain running behind it is hidden by the
    /// buffer a few pixels early. With [`SurfelConfig::verify_rays`] rays walk from the last
    /// visible point into the hidden run until one agrees, the change is placed by rays, and
    /// the points deeper in the run are not asked.
    #[test]
    fn verify_walks_into_a_hidden_run_while_rays_see_it() {
        use std::sync::atomic::{AtomicUsize, Ordering};
        let c = test_camera(crate::camera::Projection::Perspective { fov_y_deg: 30.0 });
        let facing = |p: DVec3| (c.eye - p).normalize();
        let (front, back) = (DVec3::new(0.2, 0.0, 1.0), DVec3::new(0.0, 0.0, -0.5));
        // The chain's own surface behind (a large disc it lies on), the occluder in front.
        let zb = ZBuffer::draw(&c, &[Surfel::disc(back, facing(back), 3.0), Surfel::disc(front, facing(front), 0.4)]);
        let row = c.project(front).px.y.floor() as u32;
        let mid = 0.5 * (c.frame().project(front).depth + c.frame().project(back).depth);
        let rim = (0..c.width).find(|&x| zb.depth_at(x, row) < mid).expect("the occluder's left rim");
        let on_back = |px: f64| {
            let (o, d) = c.ray(DVec2::new(px, row as f64 + 0.5));
            o + d * ((back.z - o.z) / d.z)
        };
        let pts: Vec<DVec3> = (0..24).map(|k| on_back(rim as f64 - 14.5 + 2.0 * k as f64)).collect();
        // The true outline lies 6 px inside the discs' rim.
        let cut = rim as f64 + 6.0;
        let asked = AtomicUsize::new(0);
        let truth = |x: DVec3, _: bool| {
            asked.fetch_add(1, Ordering::Relaxed);
            c.project(x).px.x < cut
        };
        let plain = SurfelConfig::default();
        let cfg = SurfelConfig { verify_rays: true, ..plain };
        let px = |x: &DVec3| c.project(*x).px.x;
        let (_, alone) = chain_visibility(&zb, &c, &plain, &pts, false, ChainKind::Crease, None);
        assert!(pts.iter().zip(&alone).any(|(x, &v)| !v && px(x) < cut), "the buffer hides some seen points");
        let (out, vis) = chain_visibility(&zb, &c, &cfg, &pts, false, ChainKind::Crease, Some(&truth));
        let at_vertices: Vec<bool> = out.iter().zip(&vis).filter(|(x, _)| pts.contains(x)).map(|(_, &v)| v).collect();
        let want: Vec<bool> = pts.iter().map(|x| px(x) < cut).collect();
        assert_eq!(at_vertices, want);
        let changes: Vec<f64> =
            out.windows(2).zip(vis.windows(2)).filter(|(_, v)| v[0] != v[1]).map(|(x, _)| px(&x[1])).collect();
        assert_eq!(changes.len(), 1, "one change: {changes:?}");
        assert!((changes[0] - cut).abs() <= plain.refine_px, "placed by rays: {} against {cut}", changes[0]);
        assert!(asked.load(Ordering::Relaxed) < pts.len(), "the run's far end is not asked");
    }

    fn test_camera(projection: crate::camera::Projection) -> Camera {
        Camera { eye: DVec3::new(0.3, 0.4, 4.0), target: DVec3::ZERO, up: DVec3::Y, projection, width: 96, height: 72 }
    }

    /// `w + (k1·u² + k2·v²)/2` at the ray point `o + t·b` in the patch's frame, and whether
    /// that point lies over the patch (disc and clip lines).
    fn patch_eq(d: &Surfel, o: DVec3, b: DVec3, t: f64) -> (f64, bool) {
        let q = o + b * t - d.center;
        let (u, v, w) = (q.dot(d.d1), q.dot(d.d2()), q.dot(d.normal));
        let on = u * u + v * v <= d.radius * d.radius && d.clip.iter().all(|&[a, b, c]| a * u + b * v <= c);
        (w + 0.5 * (d.k[0] * u * u + d.k[1] * v * v), on)
    }

    /// A curved, clipped patch's buffer depth is the first point along each pixel's ray where
    /// the ray crosses the paraboloid over the patch: found here by sampling the ray densely
    /// and bisecting each sign change, for convex, concave and saddle patches, in perspective
    /// and orthographic projection. Pixels whose ray grazes the patch, its rim or a clip line
    /// may go either way and are skipped.
    #[test]
    fn curved_patch_depth_is_the_paraboloid_under_each_pixel() {
        use crate::camera::Projection;
        let mut rng = fastrand::Rng::with_seed(7);
        let mut checked = 0;
        let mut hits = 0;
        for projection in [Projection::Perspective { fov_y_deg: 30.0 }, Projection::Orthographic { height: 3.0 }] {
            let c = test_camera(projection);
            let raster = Raster::new(&c);
            for case in 0..12 {
                // Facing the eye, tilted, and nearly edge-on (where a ray can cross a curved
                // patch twice and the nearer crossing counts).
                let tilt = [0.8, 0.3, 0.05][case % 3];
                let mut n = DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, tilt).normalize();
                let k = [8.0 * rng.f64() - 4.0, 8.0 * rng.f64() - 4.0];
                let a = std::f64::consts::TAU * rng.f64();
                let clip = if case % 4 == 0 { [[a.cos(), a.sin(), 0.2], NO_CLIP] } else { [NO_CLIP; 2] };
                let center = DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5);
                // Facing the eye (the buffer culls back-facing discs).
                if n.dot(c.view_dir(center)) > 0.0 {
                    n = -n;
                }
                let disc = Surfel { k, clip, ..Surfel::disc(center, n, 0.6) };
                let zb = ZBuffer::draw(&c, &[disc]);
                for y in 0..c.height {
                    for x in 0..c.width {
                        let (o, b) = raster.ray(x, y);
                        // The first crossing over the patch, by sampling depths 0..8. A ray
                        // that touches the paraboloid without crossing it, crosses it at a
                        // shallow angle, or passes the rim or a clip line next to it grazes.
                        let steps = 4000;
                        let mut want = None;
                        let mut grazes = false;
                        let (mut t0, (mut g0, mut on0)) = (0.0, patch_eq(&disc, o, b, 0.0));
                        for i in 1..=steps {
                            let t1 = 8.0 * i as f64 / steps as f64;
                            let (g1, on1) = patch_eq(&disc, o, b, t1);
                            if want.is_some() {
                                break;
                            }
                            if on0 != on1 && g1.abs().min(g0.abs()) < 5e-2 {
                                grazes = true;
                            }
                            if on1 && g1.abs() < 1e-4 {
                                grazes = true;
                            }
                            if g0.signum() != g1.signum() {
                                let slope = (g1 - g0) / (t1 - t0);
                                let (mut lo, mut hi) = (t0, t1);
                                for _ in 0..80 {
                                    let m = 0.5 * (lo + hi);
                                    if patch_eq(&disc, o, b, m).0.signum() == g0.signum() {
                                        lo = m;
                                    } else {
                                        hi = m;
                                    }
                                }
                                let t = 0.5 * (lo + hi);
                                if patch_eq(&disc, o, b, t).1 {
                                    want = Some(t);
                                    grazes |= slope.abs() < 0.05;
                                }
                            }
                            (t0, g0, on0) = (t1, g1, on1);
                        }
                        let got = zb.depth_at(x, y);
                        if grazes {
                            continue;
                        }
                        checked += 1;
                        match want {
                            Some(t) => {
                                hits += 1;
                                assert!((got - t).abs() < 1e-9, "{projection:?} case {case} ({x}, {y}): {got} vs {t}");
                            }
                            None => {
                                assert!(got.is_infinite(), "{projection:?} case {case} ({x}, {y}): {got}, no crossing")
                            }
                        }
                    }
                }
            }
        }
        assert!(checked > 100_000 && hits > 10_000, "checked {checked}, hits {hits}");
    }

    /// Points on a line across the tangent plane at distance `d`.
    fn crease(x: DVec3, d1: DVec3, d2: DVec3, dir: f64, d: f64) -> Vec<DVec3> {
        let (c, s) = (dir.cos(), dir.sin());
        let across = d1 * c + d2 * s;
        let along = d2 * c - d1 * s;
        (-40..=40).map(|i| x + across * d + along * (0.02 * i as f64)).collect()
    }

    /// Trimmed at a straight crease, a patch is cut along it and keeps its full radius (the old
    /// trim shrank it to the crease's distance); at a thin strip between two creases it is cut
    /// on both sides.
    #[test]
    fn a_straight_crease_cuts_the_patch_instead_of_shrinking_it() {
        let (x, d1, d2) = (DVec3::new(0.1, 0.2, 0.3), DVec3::X, DVec3::Y);
        let tol = 1e-3;
        let pts = crease(x, d1, d2, 0.7, 0.1);
        let g = Grid::new(&pts, 0.5);
        let mut clip = [NO_CLIP; 2];
        let r = trim(&g, &pts, x, d1, d2, 0.5, tol, &mut clip);
        assert_eq!(r, 0.5, "the patch keeps its radius");
        let [a, b, c] = clip[0];
        assert!((a - 0.7f64.cos()).abs() < 1e-12 && (b - 0.7f64.sin()).abs() < 1e-12 && (c - 0.1).abs() < 1e-12);
        assert_eq!(clip[1], NO_CLIP, "one line cuts off the whole crease");

        let mut pts = crease(x, d1, d2, 0.0, 0.1);
        pts.extend(crease(x, d1, d2, std::f64::consts::PI, 0.15));
        let g = Grid::new(&pts, 0.5);
        let mut clip = [NO_CLIP; 2];
        let r = trim(&g, &pts, x, d1, d2, 0.5, tol, &mut clip);
        assert_eq!(r, 0.5);
        assert!((clip[0][0] - 1.0).abs() < 1e-12 && (clip[0][2] - 0.1).abs() < 1e-12, "{clip:?}");
        assert!((clip[1][0] + 1.0).abs() < 1e-12 && (clip[1][2] - 0.15).abs() < 1e-12, "{clip:?}");
    }

    proptest! {
        /// The test of [`ZBuffer::visible`] (early out, nearest depths kept once asked)
        /// answers as the nearest depths do, with discs and contour ribbons, for points in
        /// front of, among and behind them; so do [`ZBuffer::visible_by`]'s other
        /// neighbourhoods. Points reach past the image's edges, where the neighbourhood is cut
        /// short. The same points are asked before the ribbons are drawn too: what was kept
        /// then must not answer after.
        #[test]
        fn visibility_stops_early_with_the_nearest_depths_answer(
            discs in prop::collection::vec(
                ((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), (-1.0f64..1.0, -1.0f64..1.0, 0.2f64..1.0), 0.05f64..0.4, (-3.0f64..3.0, -3.0f64..3.0)),
                1..80,
            ),
            ribbon in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -0.5f64..0.5), 2..12),
            points in prop::collection::vec((-2.6f64..2.6, -2.0f64..2.0, -1.5f64..1.5), 1..60),
            tol in 0.0f64..0.05,
        ) {
            let cam = Camera {
                eye: DVec3::new(0.0, 0.0, 5.0),
                target: DVec3::ZERO,
                up: DVec3::Y,
                projection: crate::camera::Projection::Perspective { fov_y_deg: 40.0 },
                width: 120,
                height: 90,
            };
            let discs: Vec<Surfel> = discs
                .iter()
                .map(|&((x, y, z), (a, b, c), r, k)| Surfel {
                    k: [k.0, k.1],
                    ..Surfel::disc(DVec3::new(x, y, z), DVec3::new(a, b, c).normalize(), r)
                })
                .collect();
            let mut zb = ZBuffer::draw(&cam, &discs);
            for &(x, y, z) in &points {
                let p = DVec3::new(x, y, z);
                prop_assert_eq!(zb.visible(&cam, p, tol), visible_by_nearest(&zb, &cam, p, tol), "discs alone, {:?}", p);
            }
            let pts: Vec<DVec3> = ribbon.iter().map(|&(x, y, z)| DVec3::new(x, y, z)).collect();
            let normals = vec![Some(DVec3::X); pts.len()];
            zb.add_contour_ribbons(&cam, &|_| 0.1, &[RibbonChain { points: &pts, normals: &normals, closed: false }]);
            for &(x, y, z) in &points {
                let p = DVec3::new(x, y, z);
                prop_assert_eq!(zb.visible(&cam, p, tol), visible_by_nearest(&zb, &cam, p, tol), "{:?}", p);
                // The other neighbourhoods, with a direction and an allowance from the point.
                let dir = DVec2::new(x + 0.3, y - 0.2).normalize_or_zero();
                let (allow, outside) = ((x.abs() * 10.0) as u32 % 4, z * 0.6);
                let nb = Neighbourhood::AllBut(allow);
                prop_assert_eq!(zb.visible_by(&cam, p, tol, nb), visible_by_nearest_of(&zb, &cam, p, tol, allow, None));
                let nb = Neighbourhood::Outward { dir, outside_px: outside };
                let side = (dir != DVec2::ZERO).then_some((dir, outside));
                prop_assert_eq!(zb.visible_by(&cam, p, tol, nb), visible_by_nearest_of(&zb, &cam, p, tol, 0, side));
            }
        }

        /// Whatever feature points lie around it, a trimmed patch covers none of them by more
        /// than the tolerance, and is never smaller than the disc shrunk to the nearest one.
        #[test]
        fn a_trimmed_patch_covers_no_feature_point(
            raw in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -0.3f64..0.3), 0..40),
            lines in prop::collection::vec((0.0f64..6.3, 0.02f64..0.6), 0..3),
            r in 0.05f64..0.6,
        ) {
            let (x, n) = (DVec3::new(0.2, -0.1, 0.4), DVec3::new(0.2, 0.3, 1.0).normalize());
            let (d1, d2) = nib_field::curvature::tangent_basis(n);
            let mut pts: Vec<DVec3> = raw.iter().map(|&(a, b, c)| x + d1 * a + d2 * b + n * c).collect();
            for &(dir, d) in &lines {
                pts.extend(crease(x, d1, d2, dir, d));
            }
            prop_assume!(!pts.is_empty());
            let tol = 1e-3;
            let g = Grid::new(&pts, 1.0);
            let mut clip = [NO_CLIP; 2];
            let got = trim(&g, &pts, x, d1, d2, r, tol, &mut clip);
            let nearest = pts
                .iter()
                .map(|p| {
                    let d = *p - x;
                    d.dot(d1).hypot(d.dot(d2))
                })
                .fold(r, f64::min);
            prop_assert!(got >= nearest - 1e-12, "radius {} below the nearest point's {}", got, nearest);
            prop_assert!(got <= r);
            for p in &pts {
                let d = *p - x;
                let (u, v) = (d.dot(d1), d.dot(d2));
                // (The radius is a square root of a point's `u² + v²`: one rounding.)
                let inside = u * u + v * v < got * got * (1.0 - 1e-12) && clip.iter().all(|&[a, b, c]| a * u + b * v < c - tol);
                prop_assert!(!inside, "feature point ({}, {}) on the patch: radius {}, clip {:?}", u, v, got, clip);
            }
        }

        /// The integer key orders depths as `total_cmp` does: zeros of either sign,
        /// infinities, NaNs of either sign and subnormals included.
        #[test]
        fn depth_keys_order_as_total_cmp(
            a in prop::num::f64::ANY,
            b in prop::num::f64::ANY,
            pick in 0usize..8,
        ) {
            let special =
                [0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, -f64::NAN, f64::MIN_POSITIVE / 4.0, -1e-300];
            for (x, y) in [(a, b), (a, special[pick]), (special[pick], b), (a, a)] {
                prop_assert_eq!(total_order_key(x).cmp(&total_order_key(y)), x.total_cmp(&y), "{} against {}", x, y);
            }
        }

        /// Each tile lists exactly the rectangles that reach into it, in the order given, and
        /// nearest first (ties by index) when binned by depth.
        #[test]
        fn bins_list_the_rectangles_meeting_each_tile(
            raw in prop::collection::vec((0u32..100, 1u32..40, 0u32..70, 1u32..30, -3i8..4), 0..60),
            size in prop::sample::select(vec![RIBBON_TILE, TILE, 7]),
        ) {
            let (w, h) = (100u32, 70u32);
            let rects: Vec<[u32; 4]> =
                raw.iter().map(|&(x0, dx, y0, dy, _)| [x0, (x0 + dx).min(w), y0, (y0 + dy).min(h)]).collect();
            let keep: Vec<bool> = rects.iter().map(|r| r[0] < r[1] && r[2] < r[3]).collect();
            let zmin: Vec<f64> = raw.iter().zip(&keep).filter(|(_, &k)| k).map(|(r, _)| r.4 as f64).collect();
            let rects: Vec<[u32; 4]> = rects.into_iter().zip(&keep).filter(|(_, &k)| k).map(|(r, _)| r).collect();
            let (tx, ty) = (w.div_ceil(size) as usize, h.div_ceil(size) as usize);
            let bins = Bins::new(size, (w, h), &rects, &(0..rects.len() as u32).collect::<Vec<_>>());
            for t in 0..tx * ty {
                let (cx, cy) = ((t % tx) as u32 * size, (t / tx) as u32 * size);
                let want: Vec<u32> = (0..rects.len() as u32)
                    .filter(|&i| {
                        let [x0, x1, y0, y1] = rects[i as usize];
                        x0 < cx + size && x1 > cx && y0 < cy + size && y1 > cy
                    })
                    .collect();
                prop_assert_eq!(bins.get(t), &want[..], "tile {}", t);
                prop_assert_eq!(bins.at(cx + size - 1, cy), &want[..], "tile {} by pixel", t);
            }
            prop_assert!(bins.get(tx * ty).is_empty());
            let reversed = Bins::new(size, (w, h), &rects, &(0..rects.len() as u32).rev().collect::<Vec<_>>());
            let near = Bins::nearest_first(size, (w, h), &rects, &zmin);
            for t in 0..tx * ty {
                let mut want = bins.get(t).to_vec();
                want.reverse();
                prop_assert_eq!(reversed.get(t), &want[..], "tile {} in the order given", t);
                want.sort_by(|&a, &b| zmin[a as usize].total_cmp(&zmin[b as usize]).then(a.cmp(&b)));
                prop_assert_eq!(near.get(t), &want[..], "tile {} nearest first", t);
            }
        }
    }
}
