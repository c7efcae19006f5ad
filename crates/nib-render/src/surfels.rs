//! Hidden-line removal by surfels ([F05] §9.1).
//!
//! Every particle carries a surfel: a disc in its tangent plane. The discs are drawn into a
//! z-buffer at the camera's resolution, and a stroke vertex is visible when nothing in the
//! buffer lies in front of it. It is fast and approximate: the buffer has one depth per pixel
//! and the discs only cover the surface where particles are dense enough.
//!
//! Two sizes decide whether it works, and both come from the surface:
//! - **Radius** from the particle spacing (`radius_scale` × the repulsion radius), so that
//!   neighbouring discs overlap without holes, but no more than `curvature_limit / κ_max`, so
//!   a disc stays close to the surface where it bends.
//! - **Displacement behind the surface.** A tangent disc of radius `r` on a surface of
//!   curvature `κ` stands out of it by the sagitta `κr²/2` at its rim; pushed inward along the
//!   normal by at least that (plus `offset_px` pixels), the disc lies under the surface over its
//!   whole extent, so it can never hide a visible point of the surface — a silhouette, a mark —
//!   while it still hides everything behind the solid. [F05] says only "slightly behind"; the
//!   sagitta is what makes "slightly" safe at silhouettes, where neighbouring tangent planes
//!   cross the contour's view ray in front of it.
//! - **Trimming at feature lines.** At a convex crease the tangent plane of one piece runs
//!   outside the other piece and would hide the crease itself, so a disc never reaches past
//!   the nearest feature-line point ([F05]: surfels are "trimmed at feature lines").
//!
//! What it does not do: discs thinner than the surface's own thickness are not checked, so a
//! thin sheet seen edge-on can hide lines just behind it, and a region with too few particles
//! leaves holes through which hidden lines show. `nib eval` measures both effects.

use crate::camera::{Camera, CameraFrame};
use crate::particles::Grid;
use glam::{DVec2, DVec3};
use nib_field::Surface;
use rayon::prelude::*;

/// Surfel settings ([F05] §9.1).
#[derive(Clone, Copy, Debug)]
pub struct SurfelConfig {
    /// Disc radius as a multiple of the particles' repulsion radius ([F05] Fig. 8 varies it).
    pub radius_scale: f64,
    /// Largest disc radius as a multiple of `1/κ_max`.
    pub curvature_limit: f64,
    /// Extra displacement behind the surface, in pixels, on top of the sagitta.
    pub offset_px: f64,
    /// Depth slack of the visibility test, in pixels of world size.
    pub tolerance_px: f64,
    /// Bisection steps to place a visibility change along a chain segment.
    pub refine_iters: u32,
    /// Close the band inside contours that the sunken discs leave uncovered with
    /// ribbons at the contour's depth ([`ZBuffer::add_contour_ribbons`]).
    pub contour_ribbons: bool,
}

impl Default for SurfelConfig {
    fn default() -> Self {
        SurfelConfig {
            radius_scale: 0.75,
            curvature_limit: 0.5,
            offset_px: 0.5,
            tolerance_px: 0.25,
            refine_iters: 12,
            contour_ribbons: true,
        }
    }
}

/// One disc.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surfel {
    /// Centre (already displaced behind the surface).
    pub center: DVec3,
    /// Outward unit normal.
    pub normal: DVec3,
    /// Radius (world units).
    pub radius: f64,
}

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
    /// Tiles in rows of `tiles_x`: the indices into `discs` overlapping each, increasing.
    tiles: Bins,
    tiles_x: usize,
    /// Contour ribbons ([`ZBuffer::add_contour_ribbons`]) with their pixel rectangles.
    tris: Vec<(Tri, [u32; 4])>,
    /// Per tile, the indices into `tris` overlapping it, nearest first ([`Tri::zmin`]).
    tri_tiles: Bins,
}

/// A ribbon triangle with its pixel rectangle `[x0, x1) × [y0, y1)`.
type Binned = (Tri, [u32; 4]);

/// Items binned into tiles, each tile's list one slice of a flat array (offsets per tile).
///
/// Why not a vector per tile: binning the pear's 1,300 front-facing discs into 1,900 tile
/// vectors took 0.12 ms a frame, nearly all of it growing those vectors.
#[derive(Clone, Debug, Default)]
struct Bins {
    /// `items[start[t]..start[t + 1]]` are tile `t`'s.
    start: Vec<u32>,
    items: Vec<u32>,
}

impl Bins {
    /// Item `i` in every tile of `rects[i]`'s tile range (`[x0, x1) × [y0, y1)` in pixels),
    /// in increasing order within each tile; `tiles_x × tiles_y` tiles of [`TILE`]² pixels.
    fn new(tiles_x: usize, tiles_y: usize, rects: impl Iterator<Item = [u32; 4]> + Clone) -> Bins {
        let tile_range = |[x0, x1, y0, y1]: [u32; 4]| {
            ((y0 / TILE) as usize..=((y1 - 1) / TILE) as usize, (x0 / TILE) as usize..=((x1 - 1) / TILE) as usize)
        };
        let mut count = vec![0u32; tiles_x * tiles_y + 1];
        for r in rects.clone() {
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
        for (i, r) in rects.enumerate() {
            let (rows, cols) = tile_range(r);
            for j in rows {
                for k in cols.clone() {
                    let f = &mut fill[k + j * tiles_x];
                    items[*f as usize] = i as u32;
                    *f += 1;
                }
            }
        }
        Bins { start: count, items }
    }

    /// Tile `t`'s items.
    #[inline]
    fn get(&self, t: usize) -> &[u32] {
        match (self.start.get(t), self.start.get(t + 1)) {
            (Some(&a), Some(&b)) => &self.items[a as usize..b as usize],
            _ => &[],
        }
    }

    /// Each tile's items, sorted by `key`.
    fn sort_each(&mut self, key: impl Fn(u32, u32) -> std::cmp::Ordering + Sync) {
        let mut rest: &mut [u32] = &mut self.items;
        let mut lists = Vec::with_capacity(self.start.len().saturating_sub(1));
        for w in self.start.windows(2) {
            let (list, tail) = rest.split_at_mut((w[1] - w[0]) as usize);
            lists.push(list);
            rest = tail;
        }
        lists.par_iter_mut().for_each(|list| list.sort_by(|&a, &b| key(a, b)));
    }
}

/// A contour for [`ZBuffer::add_contour_ribbons`].
#[derive(Clone, Debug)]
pub struct RibbonChain<'a> {
    /// Its points.
    pub points: &'a [DVec3],
    /// The outward unit normal at each point (`None` where the gradient vanishes).
    pub normals: Vec<Option<DVec3>>,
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

/// One disc on one pixel row: pixel `x`'s ray is `a + t·b` with depth `t` (`b·forward = 1`),
/// where `a` and `b` are affine in the pixel's image-plane offset `u`, so the plane-hit depth
/// is `t = (num − u·dnum)/(den + u·dden)` and the hit, relative to the centre,
/// `q0 + u·qx + t·(b0 + u·bx)` — a few multiply-adds per pixel.
#[derive(Clone, Copy, Debug)]
struct DiscRow {
    q0: DVec3,
    qx: DVec3,
    b0: DVec3,
    bx: DVec3,
    num: f64,
    dnum: f64,
    den: f64,
    dden: f64,
    rr: f64,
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

    #[inline]
    fn row(&self, d: &Surfel, y: u32) -> DiscRow {
        let (fwd, right, up, scale) = (self.fwd, self.right, self.up, self.scale);
        let (nr, nf) = (d.normal.dot(right) * scale, d.normal.dot(fwd));
        let sy = (0.5 * self.h as f64 - (y as f64 + 0.5)) * scale;
        let (q0, qx, b0, bx, num, dnum, den, dden) = if self.persp {
            let b0 = fwd + up * sy;
            (
                self.eye - d.center,
                DVec3::ZERO,
                b0,
                right * scale,
                (d.center - self.eye).dot(d.normal),
                0.0,
                b0.dot(d.normal),
                nr,
            )
        } else {
            let a0 = self.eye + up * sy;
            (a0 - d.center, right * scale, fwd, DVec3::ZERO, (d.center - a0).dot(d.normal), nr, nf, 0.0)
        };
        DiscRow { q0, qx, b0, bx, num, dnum, den, dden, rr: d.radius * d.radius, half_w: 0.5 * self.w as f64 }
    }
}

impl DiscRow {
    /// The depth at which pixel `x`'s ray meets the disc, if it does.
    #[inline]
    fn depth(&self, x: u32) -> Option<f64> {
        let u = x as f64 + 0.5 - self.half_w;
        let dn = self.den + u * self.dden;
        if dn.abs() < 1e-12 {
            return None;
        }
        let t = (self.num - u * self.dnum) / dn;
        let q = self.q0 + self.qx * u + (self.b0 + self.bx * u) * t;
        (t > 0.0 && !(q.length_squared() > self.rr)).then_some(t)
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
            let mut r = base;
            if kmax > 0.0 {
                r = r.min(cfg.curvature_limit / kmax);
            }
            if let Some(g) = &fgrid {
                let mut d2 = f64::INFINITY;
                g.for_neighbours(x, |j| d2 = d2.min(feature_points[j].distance_squared(x)));
                r = r.min(d2.sqrt());
            }
            let sag = 0.5 * kmax * r * r;
            let back = sag + cfg.offset_px * frame.world_per_px(x);
            Some(Surfel { center: x - c.normal * back, normal: c.normal, radius: r })
        })
        .collect()
}

/// Pixel rectangle `[x0, x1) × [y0, y1)` a disc can cover (clipped to the image).
fn footprint(cam: &CameraFrame, (w, h): (u32, u32), sf: &Surfel) -> Option<(u32, u32, u32, u32)> {
    let (t1, t2) = nib_field::curvature::tangent_basis(sf.normal);
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    for &(c, s) in octagon() {
        // The octagon through these points contains the disc when scaled by 1/cos(π/8).
        let p = sf.center + (t1 * c + t2 * s) * (sf.radius * 1.0824);
        let q = cam.project(p);
        if !(q.depth > 0.0) {
            return None;
        }
        lo = lo.min(q.px);
        hi = hi.max(q.px);
    }
    let (w, h) = (w as f64, h as f64);
    let x0 = lo.x.floor().max(0.0);
    let y0 = lo.y.floor().max(0.0);
    let x1 = (hi.x.ceil() + 1.0).min(w);
    let y1 = (hi.y.ceil() + 1.0).min(h);
    (x0 < x1 && y0 < y1).then_some((x0 as u32, x1 as u32, y0 as u32, y1 as u32))
}

/// The cosines and sines of `k·π/4`, `k = 0..8`, computed once (sixteen calls of the math
/// library a disc were a fifth of the footprints' time).
fn octagon() -> &'static [(f64, f64); 8] {
    static OCT: std::sync::OnceLock<[(f64, f64); 8]> = std::sync::OnceLock::new();
    OCT.get_or_init(|| {
        std::array::from_fn(|k| {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            (a.cos(), a.sin())
        })
    })
}

impl ZBuffer {
    /// Bin the discs. A back-facing disc lies behind the front of a closed solid everywhere it
    /// could be seen, so it is culled: it would only double the work. Deterministic: bins list
    /// discs in input order.
    pub fn draw(cam: &Camera, discs: &[Surfel]) -> ZBuffer {
        let (w, h) = (cam.width, cam.height);
        let frame = cam.frame();
        // rayon's collect keeps the input order.
        let kept: Vec<(Surfel, [u32; 4])> = discs
            .par_iter()
            .filter(|d| !(d.normal.dot(cam.view_dir(d.center)) > 0.0))
            .filter_map(|d| footprint(&frame, (w, h), d).map(|(x0, x1, y0, y1)| (*d, [x0, x1, y0, y1])))
            .collect();
        let (tx, ty) = (w.div_ceil(TILE) as usize, h.div_ceil(TILE) as usize);
        let tiles = Bins::new(tx, ty, kept.iter().map(|(_, r)| *r));
        ZBuffer {
            width: w,
            height: h,
            surfels: discs.len(),
            raster: Raster::new(cam),
            discs: kept,
            tiles,
            tiles_x: tx,
            tris: vec![],
            tri_tiles: Bins::default(),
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
        // A triangle with its pixel rectangle, clipped to the image (none if off it or behind
        // the eye).
        let bin = |t: Tri| {
            let mut lo = DVec2::splat(f64::INFINITY);
            let mut hi = DVec2::splat(f64::NEG_INFINITY);
            for c in [t.a, t.a + t.e1, t.a + t.e2] {
                let q = frame.project(c);
                if !(q.depth > 0.0) {
                    return None;
                }
                lo = lo.min(q.px);
                hi = hi.max(q.px);
            }
            let (x0, y0) = (lo.x.floor().max(0.0), lo.y.floor().max(0.0));
            let (x1, y1) = ((hi.x.ceil() + 1.0).min(w), (hi.y.ceil() + 1.0).min(h));
            (x0 < x1 && y0 < y1).then_some((t, [x0 as u32, x1 as u32, y0 as u32, y1 as u32]))
        };
        // Segments of all chains in one parallel pass (a model of one or two contours, the
        // peanut's, left the other core idle), in chain order.
        let segments: Vec<(usize, usize)> = chains
            .iter()
            .enumerate()
            .flat_map(|(c, ch)| {
                let n = ch.points.len();
                let segs = if ch.closed && n > 2 { n } else { n.saturating_sub(1) };
                (0..segs).map(move |i| (c, i))
            })
            .collect();
        let per_segment: Vec<[Option<Binned>; 2]> = segments
            .par_iter()
            .map(|&(c, i)| {
                let RibbonChain { points: pts, normals, .. } = &chains[c];
                let j = (i + 1) % pts.len();
                let (Some(na), Some(nb)) = (normals[i], normals[j]) else { return [None, None] };
                let (a, b) = (pts[i], pts[j]);
                let (ia, ib) = (a - na * width(a), b - nb * width(b));
                let z = |p: DVec3| frame.project(p).depth;
                [
                    bin(Tri { a, e1: b - a, e2: ib - a, zmin: z(a).min(z(b)).min(z(ib)) }),
                    bin(Tri { a, e1: ib - a, e2: ia - a, zmin: z(a).min(z(ib)).min(z(ia)) }),
                ]
            })
            .collect();
        let kept: Vec<Binned> = per_segment.into_iter().flatten().flatten().collect();
        let ty = (self.height.div_ceil(TILE)) as usize;
        let mut tiles = Bins::new(self.tiles_x, ty, kept.iter().map(|(_, r)| *r));
        // Nearest first, so that a pixel's search stops at the first triangle that cannot be
        // nearer than what it has (`ribbon_depth_at`).
        tiles.sort_each(|a, b| kept[a as usize].0.zmin.total_cmp(&kept[b as usize].0.zmin).then(a.cmp(&b)));
        self.tris = kept;
        self.tri_tiles = tiles;
    }

    /// Contour-ribbon triangles drawn ([`ZBuffer::add_contour_ribbons`]).
    pub fn ribbon_triangles(&self) -> usize {
        self.tris.len()
    }

    /// The depths of pixel `(x, y)`'s ray at the discs of its tile that it meets.
    #[inline]
    fn disc_depths(&self, x: u32, y: u32) -> impl Iterator<Item = f64> + '_ {
        self.tiles.get((x / TILE) as usize + (y / TILE) as usize * self.tiles_x).iter().filter_map(move |&i| {
            let (d, [x0, x1, y0, y1]) = &self.discs[i as usize];
            if x < *x0 || x >= *x1 || y < *y0 || y >= *y1 {
                return None;
            }
            self.raster.row(d, y).depth(x)
        })
    }

    /// The depths of pixel `(x, y)`'s ray at the ribbon triangles of its tile that it meets,
    /// nearest-bound first, for as long as `keep` holds for a triangle's `zmin` (a lower bound
    /// of its depth: a triangle's depth is an affine function of position, at least its
    /// vertices' least, and the tile's list is sorted by it).
    #[inline]
    fn ribbon_depths<'s>(&'s self, x: u32, y: u32, keep: impl Fn(f64) -> bool + 's) -> impl Iterator<Item = f64> + 's {
        let list = if self.tris.is_empty() {
            &[][..]
        } else {
            self.tri_tiles.get((x / TILE) as usize + (y / TILE) as usize * self.tiles_x)
        };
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
                for (d, [x0, x1, y0, y1]) in &self.discs {
                    for y in (*y0).max(by0)..(*y1).min(by1) {
                        let r = self.raster.row(d, y);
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
        self.visible_in(&cam.frame(), x, tol)
    }

    /// [`ZBuffer::visible`] with the camera's frame computed once by the caller.
    fn visible_in(&self, frame: &CameraFrame, x: DVec3, tol: f64) -> bool {
        let q = frame.project(x);
        let (px, py) = (q.px.x.floor(), q.px.y.floor());
        if px < 0.0 || py < 0.0 || px >= self.width as f64 || py >= self.height as f64 {
            return true;
        }
        let (px, py, w, h) = (px as u32, py as u32, self.width, self.height);
        // Hidden only if each of the nine pixels has a disc or ribbon in front. A pixel's
        // nearest depth `t` is in front when `t + tol < depth`, which holds exactly when some
        // disc's or ribbon's does (the nearest is one of them): the search of a pixel stops at
        // the first (on the peanut's large discs a tile held dozens, and the nearest of all was
        // taken for every pixel).
        for y in py.saturating_sub(1)..=(py + 1).min(h - 1) {
            for x in px.saturating_sub(1)..=(px + 1).min(w - 1) {
                if !self.covered_in_front(x, y, tol, q.depth) {
                    return true;
                }
            }
        }
        false
    }

    /// Whether some disc or ribbon at pixel `(x, y)` has a depth `t` with `t + tol < depth`:
    /// the same answer as `depth_at(x, y) + tol < depth`.
    fn covered_in_front(&self, x: u32, y: u32, tol: f64, depth: f64) -> bool {
        let in_front = |t: f64| t + tol < depth;
        self.disc_depths(x, y).any(in_front) || self.ribbon_depths(x, y, in_front).any(in_front)
    }
}

/// Surfel visibility of a chain's points: every vertex is tested (a buffer lookup is cheap),
/// and each change is placed by bisection on the straight segment, with a visible and a hidden
/// copy of the crossing point inserted, as in the ray-cast version.
pub fn chain_visibility(
    zb: &ZBuffer,
    cam: &Camera,
    cfg: &SurfelConfig,
    pts: &[DVec3],
    closed: bool,
) -> (Vec<DVec3>, Vec<bool>) {
    let n = pts.len();
    let frame = cam.frame();
    let tol = |x: DVec3| cfg.tolerance_px * frame.world_per_px(x);
    // In parallel over the points: one or two long contours (the peanut's) kept one core.
    let vis: Vec<bool> = pts.par_iter().map(|&x| zb.visible_in(&frame, x, tol(x))).collect();
    let segs = if closed { n } else { n.saturating_sub(1) };
    let mut out_p = Vec::with_capacity(n + 4);
    let mut out_v = Vec::with_capacity(n + 4);
    for i in 0..n {
        out_p.push(pts[i]);
        out_v.push(vis[i]);
        let j = (i + 1) % n;
        if i < segs && vis[i] != vis[j] {
            let (mut a, mut b) = (pts[i], pts[j]);
            for _ in 0..cfg.refine_iters {
                let m = 0.5 * (a + b);
                if zb.visible_in(&frame, m, tol(m)) == vis[i] {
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
        .map(|(&x, &w)| w && zb.visible_in(&frame, x, cfg.tolerance_px * frame.world_per_px(x)))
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

    proptest! {
        /// The early-out test of [`ZBuffer::visible`] answers as the nearest depths do, with
        /// discs and contour ribbons, for points in front of, among and behind them.
        #[test]
        fn visibility_stops_early_with_the_nearest_depths_answer(
            discs in prop::collection::vec(
                ((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), (-1.0f64..1.0, -1.0f64..1.0, 0.2f64..1.0), 0.05f64..0.4),
                1..80,
            ),
            ribbon in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -0.5f64..0.5), 2..12),
            points in prop::collection::vec((-1.2f64..1.2, -1.2f64..1.2, -1.5f64..1.5), 1..60),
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
                .map(|&((x, y, z), (a, b, c), r)| Surfel {
                    center: DVec3::new(x, y, z),
                    normal: DVec3::new(a, b, c).normalize(),
                    radius: r,
                })
                .collect();
            let mut zb = ZBuffer::draw(&cam, &discs);
            let pts: Vec<DVec3> = ribbon.iter().map(|&(x, y, z)| DVec3::new(x, y, z)).collect();
            let normals = vec![Some(DVec3::X); pts.len()];
            zb.add_contour_ribbons(&cam, &|_| 0.1, &[RibbonChain { points: &pts, normals, closed: false }]);
            for &(x, y, z) in &points {
                let p = DVec3::new(x, y, z);
                prop_assert_eq!(zb.visible(&cam, p, tol), visible_by_nearest(&zb, &cam, p, tol), "{:?}", p);
            }
        }

        /// Each tile lists exactly the rectangles that reach into it, in increasing order, and
        /// sorting a tile's list reorders only that list.
        #[test]
        fn bins_list_the_rectangles_meeting_each_tile(
            raw in prop::collection::vec((0u32..100, 1u32..40, 0u32..70, 1u32..30), 0..60)
        ) {
            let (w, h) = (100u32, 70u32);
            let rects: Vec<[u32; 4]> =
                raw.iter().map(|&(x0, dx, y0, dy)| [x0, (x0 + dx).min(w), y0, (y0 + dy).min(h)]).collect();
            let rects: Vec<[u32; 4]> = rects.into_iter().filter(|r| r[0] < r[1] && r[2] < r[3]).collect();
            let (tx, ty) = (w.div_ceil(TILE) as usize, h.div_ceil(TILE) as usize);
            let mut bins = Bins::new(tx, ty, rects.iter().copied());
            for t in 0..tx * ty {
                let (cx, cy) = ((t % tx) as u32 * TILE, (t / tx) as u32 * TILE);
                let want: Vec<u32> = (0..rects.len() as u32)
                    .filter(|&i| {
                        let [x0, x1, y0, y1] = rects[i as usize];
                        x0 < cx + TILE && x1 > cx && y0 < cy + TILE && y1 > cy
                    })
                    .collect();
                prop_assert_eq!(bins.get(t), &want[..], "tile {}", t);
            }
            prop_assert!(bins.get(tx * ty).is_empty());
            bins.sort_each(|a, b| b.cmp(&a));
            for t in 0..tx * ty {
                let got = bins.get(t);
                prop_assert!(got.windows(2).all(|p| p[0] > p[1]), "tile {} sorted descending", t);
            }
        }
    }
}
