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

use crate::camera::Camera;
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
}

impl Default for SurfelConfig {
    fn default() -> Self {
        SurfelConfig { radius_scale: 0.75, curvature_limit: 0.5, offset_px: 0.5, tolerance_px: 0.25, refine_iters: 12 }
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

/// A depth buffer of surfels at the camera's resolution.
#[derive(Clone, Debug)]
pub struct ZBuffer {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Depth per pixel, row-major; infinity where no disc covers it.
    pub depth: Vec<f64>,
    /// Discs drawn.
    pub surfels: usize,
    /// Pixels written (a measure of the work).
    pub fragments: usize,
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
    let base = cfg.radius_scale * spacing;
    let fgrid = (!feature_points.is_empty()).then(|| Grid::new(feature_points, base.max(1e-300)));
    particles
        .par_iter()
        .filter_map(|&x| {
            let c = s.curvature(x)?;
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
            let back = sag + cfg.offset_px * cam.world_per_px(x);
            Some(Surfel { center: x - c.normal * back, normal: c.normal, radius: r })
        })
        .collect()
}

/// Pixel rectangle `[x0, x1) × [y0, y1)` a disc can cover (clipped to the image).
fn footprint(cam: &Camera, sf: &Surfel) -> Option<(u32, u32, u32, u32)> {
    let (t1, t2) = nib_field::curvature::tangent_basis(sf.normal);
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    for k in 0..8 {
        let a = k as f64 * std::f64::consts::FRAC_PI_4;
        // The octagon through these points contains the disc when scaled by 1/cos(π/8).
        let p = sf.center + (t1 * a.cos() + t2 * a.sin()) * (sf.radius * 1.0824);
        let q = cam.project(p);
        if !(q.depth > 0.0) {
            return None;
        }
        lo = lo.min(q.px);
        hi = hi.max(q.px);
    }
    let (w, h) = (cam.width as f64, cam.height as f64);
    let x0 = lo.x.floor().max(0.0);
    let y0 = lo.y.floor().max(0.0);
    let x1 = (hi.x.ceil() + 1.0).min(w);
    let y1 = (hi.y.ceil() + 1.0).min(h);
    (x0 < x1 && y0 < y1).then_some((x0 as u32, x1 as u32, y0 as u32, y1 as u32))
}

impl ZBuffer {
    /// Draw the discs. Rows are split into fixed bands processed in parallel; a pixel keeps the
    /// nearest depth, which does not depend on the order, so the buffer is deterministic.
    pub fn draw(cam: &Camera, discs: &[Surfel]) -> ZBuffer {
        let (w, h) = (cam.width, cam.height);
        // A back-facing disc lies behind the front of a closed solid everywhere it could be
        // seen, so it is culled: it would only double the fragments.
        let rects: Vec<Option<(u32, u32, u32, u32)>> = discs
            .par_iter()
            .map(|d| if d.normal.dot(cam.view_dir(d.center)) > 0.0 { None } else { footprint(cam, d) })
            .collect();
        let band = 16u32;
        let (fwd, right, up) = cam.basis();
        let scale = cam.world_per_px(cam.eye + fwd);
        let persp = cam.is_perspective();
        let mut depth = vec![f64::INFINITY; w as usize * h as usize];
        let frags: usize = depth
            .par_chunks_mut(band as usize * w as usize)
            .enumerate()
            .map(|(bi, rows)| {
                let by0 = bi as u32 * band;
                let by1 = (by0 + band).min(h);
                let mut frags = 0usize;
                for (d, rect) in discs.iter().zip(&rects) {
                    let Some((x0, x1, y0, y1)) = *rect else { continue };
                    let (ya, yb) = (y0.max(by0), y1.min(by1));
                    let rr = d.radius * d.radius;
                    // Pixel (x, y)'s ray is a + t·b with depth t (b·forward = 1), where a and b
                    // are affine in the pixel's image-plane offsets: the plane-hit depth is
                    // t = (num − x·dnum)/(den + x·dden) and the hit, relative to the centre,
                    // q0 + x·qx + t·(b0 + x·bx) — a few multiply-adds per pixel.
                    let (nr, nf) = (d.normal.dot(right) * scale, d.normal.dot(fwd));
                    let cx = |x: u32| x as f64 + 0.5 - 0.5 * w as f64;
                    for y in ya..yb {
                        let sy = (0.5 * h as f64 - (y as f64 + 0.5)) * scale;
                        let (q0, qx, b0, bx, num, dnum, den, dden) = if persp {
                            let b0 = fwd + up * sy;
                            (
                                cam.eye - d.center,
                                DVec3::ZERO,
                                b0,
                                right * scale,
                                (d.center - cam.eye).dot(d.normal),
                                0.0,
                                b0.dot(d.normal),
                                nr,
                            )
                        } else {
                            let a0 = cam.eye + up * sy;
                            (a0 - d.center, right * scale, fwd, DVec3::ZERO, (d.center - a0).dot(d.normal), nr, nf, 0.0)
                        };
                        let row = &mut rows[((y - by0) * w) as usize..][..w as usize];
                        for x in x0..x1 {
                            let u = cx(x);
                            let dn = den + u * dden;
                            if dn.abs() < 1e-12 {
                                continue;
                            }
                            let t = (num - u * dnum) / dn;
                            let q = q0 + qx * u + (b0 + bx * u) * t;
                            if !(t > 0.0) || q.length_squared() > rr {
                                continue;
                            }
                            let cell = &mut row[x as usize];
                            if t < *cell {
                                *cell = t;
                            }
                            frags += 1;
                        }
                    }
                }
                frags
            })
            .sum();
        ZBuffer { width: w, height: h, depth, surfels: discs.len(), fragments: frags }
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
        let q = cam.project(x);
        let (px, py) = (q.px.x.floor(), q.px.y.floor());
        if px < 0.0 || py < 0.0 || px >= self.width as f64 || py >= self.height as f64 {
            return true;
        }
        let (px, py, w, h) = (px as usize, py as usize, self.width as usize, self.height as usize);
        let mut far = f64::NEG_INFINITY;
        for y in py.saturating_sub(1)..=(py + 1).min(h - 1) {
            for x in px.saturating_sub(1)..=(px + 1).min(w - 1) {
                far = far.max(self.depth[y * w + x]);
            }
        }
        !(far + tol < q.depth)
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
    let tol = |x: DVec3| cfg.tolerance_px * cam.world_per_px(x);
    let vis: Vec<bool> = pts.iter().map(|&x| zb.visible(cam, x, tol(x))).collect();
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
                if zb.visible(cam, m, tol(m)) == vis[i] {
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
    particles
        .par_iter()
        .zip(wanted)
        .map(|(&x, &w)| w && zb.visible(cam, x, cfg.tolerance_px * cam.world_per_px(x)))
        .collect()
}
