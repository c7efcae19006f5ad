//! Seed placement and seed editing: [VB10] §4.
//!
//! Seeds come either from given sample points (the HRBF's own samples, "well distributed
//! input"), or from the bounding box filled with a grid of cubic cells, `R = 8` cells along the
//! largest side, one point per cell centre jittered by up to `αL` per axis (`α = 0.25`, `L` the
//! cell side). Either way each point is projected onto the surface with the Appendix B operator
//! ([`crate::projection`]); failures are discarded and counted.
//!
//! The paper's mouse tools come in batch form ([`SeedEdit`]): delete or halve the seeds inside
//! a screen rectangle (front-facing seeds only, standing in for "visible"; no occlusion test) or
//! a world sphere; add a seed under an image position by marching the camera ray with a
//! constant step to the first sign change of `φ`, bisecting, then projecting. Every march and
//! bisection is capped and reported.
//!
//! Deterministic: all randomness is a `fastrand::Rng` seeded from the config.

use crate::projection::{project, project_batch, FailCounts, Projected, ProjectionConfig};
use glam::{DVec2, DVec3};
use nib_field::Surface;
use nib_render::camera::Camera;

/// Where seeds come from.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum SeedSource {
    /// The jittered bounding-box grid.
    #[default]
    Grid,
    /// Given sample points (projected too, which is one jet when they are on the surface).
    Samples(Vec<DVec3>),
}

/// Seed placement settings ([VB10] §4).
#[derive(Clone, Debug, PartialEq)]
pub struct SeedConfig {
    /// Where the seeds come from.
    pub source: SeedSource,
    /// Grid cells along the largest side of the box (`R = 8`).
    pub resolution: usize,
    /// Jitter as a fraction of the cell side (`α = 0.25`).
    pub jitter: f64,
    /// Random seed of the jitter.
    pub seed: u64,
    /// Edits applied in order after placement.
    pub edits: Vec<SeedEdit>,
    /// Camera for the screen-space edits (needed by [`SeedEdit::DeleteRect`] and
    /// [`SeedEdit::AddAt`]; those edits are skipped and counted without one).
    pub camera: Option<Camera>,
    /// Ray march for [`SeedEdit::AddAt`].
    pub march: MarchConfig,
}

impl Default for SeedConfig {
    fn default() -> Self {
        SeedConfig {
            source: SeedSource::Grid,
            resolution: 8,
            jitter: 0.25,
            seed: 1,
            edits: Vec::new(),
            camera: None,
            march: MarchConfig::default(),
        }
    }
}

/// Constant-step ray march with bisection, for adding seeds under image positions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarchConfig {
    /// Step as a fraction of the model size (bounding-box diagonal), 1/256.
    pub step_rel: f64,
    /// Cap on march steps (4096).
    pub max_steps: usize,
    /// Bisection steps after the sign change (40: the bracket shrinks by 2⁻⁴⁰).
    pub bisections: usize,
}

impl Default for MarchConfig {
    fn default() -> Self {
        MarchConfig { step_rel: 1.0 / 256.0, max_steps: 4096, bisections: 40 }
    }
}

/// One seed edit (the paper's mouse tools in batch form).
#[derive(Clone, Debug, PartialEq)]
pub enum SeedEdit {
    /// Delete (or with `halve`, delete a random half of) the front-facing seeds whose image
    /// position lies in the rectangle `[min_px, max_px]`.
    DeleteRect {
        /// Top-left corner, pixels.
        min_px: DVec2,
        /// Bottom-right corner, pixels.
        max_px: DVec2,
        /// Delete only half, chosen at random.
        halve: bool,
    },
    /// Delete (or halve) the seeds inside a world sphere.
    DeleteSphere {
        /// Centre.
        center: DVec3,
        /// Radius.
        radius: f64,
        /// Delete only half, chosen at random.
        halve: bool,
    },
    /// Add seeds under image positions (first surface crossing along the camera ray).
    AddAt {
        /// Image positions, pixels.
        px: Vec<DVec2>,
    },
}

/// Seeds on the surface with their outward normals.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Seeds {
    /// Positions.
    pub points: Vec<DVec3>,
    /// Outward unit normals.
    pub normals: Vec<DVec3>,
    /// Grid cell side `L` when the seeds came from the grid.
    pub cell: Option<f64>,
    /// Mean nearest-neighbour distance of the input samples when they came from samples.
    pub mean_nn: Option<f64>,
    /// What happened.
    pub stats: SeedStats,
}

/// Seed placement counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SeedStats {
    /// Points tried (grid cells or samples).
    pub tried: usize,
    /// Projection failures (discarded).
    pub failed: FailCounts,
    /// Seeds deleted by edits.
    pub deleted: usize,
    /// Seeds added by edits.
    pub added: usize,
    /// Additions that found no crossing within the march cap, or whose projection failed.
    pub add_failed: usize,
    /// Marches that hit the step cap.
    pub march_capped: usize,
    /// Screen edits skipped for want of a camera.
    pub skipped_no_camera: usize,
}

/// Errors of seed placement.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SeedError {
    /// The field's bounds are empty or infinite, so there is no box to fill.
    #[error("seed grid: the field's bounds are empty or infinite ({0:?}); give sample seeds")]
    UnboundedField(nib_field::Aabb),
    /// A configuration value is out of range.
    #[error("seed config: `{field}` {reason}")]
    Invalid {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        reason: &'static str,
    },
}

/// Place seeds, then apply the edits.
pub fn place(s: &Surface, cfg: &SeedConfig, proj: &ProjectionConfig) -> Result<Seeds, SeedError> {
    if !(cfg.jitter >= 0.0 && cfg.jitter <= 0.5) {
        return Err(SeedError::Invalid { field: "jitter", reason: "must be in [0, 0.5]" });
    }
    let mut rng = fastrand::Rng::with_seed(cfg.seed);
    let (cands, cell, mean_nn) = match &cfg.source {
        SeedSource::Grid => {
            if cfg.resolution == 0 || cfg.resolution > 1024 {
                return Err(SeedError::Invalid { field: "resolution", reason: "must be in 1..=1024" });
            }
            let b = s.bounds();
            if b.is_empty() || !b.is_finite() {
                return Err(SeedError::UnboundedField(b));
            }
            let (pts, l) = jittered_grid(&b, cfg.resolution, cfg.jitter, &mut rng);
            (pts, Some(l), None)
        }
        SeedSource::Samples(v) => (v.clone(), None, Some(mean_nearest_distance(v))),
    };
    let mut out = Seeds { cell, mean_nn, ..Default::default() };
    out.stats.tried = cands.len();
    for r in project_batch(s, &cands, proj) {
        match r {
            Projected::Converged { .. } => {
                if let Some((p, n)) = r.point_normal() {
                    out.points.push(p);
                    out.normals.push(n);
                }
            }
            Projected::Failed { reason, .. } => out.stats.failed.add(reason),
        }
    }
    for e in &cfg.edits {
        apply_edit(s, &mut out, e, cfg, proj, &mut rng);
    }
    Ok(out)
}

/// Cell centres of the grid over `b` (`r` cells along the largest side, the others rounded
/// up), each jittered uniformly by up to `α L` per axis. Returns the points and `L`.
pub fn jittered_grid(b: &nib_field::Aabb, r: usize, alpha: f64, rng: &mut fastrand::Rng) -> (Vec<DVec3>, f64) {
    let size = b.size();
    let l = size.max_element() / r as f64;
    let n = |s: f64| ((s / l - 1e-9).ceil() as usize).max(1);
    let (nx, ny, nz) = (n(size.x), n(size.y), n(size.z));
    // Centre the (possibly larger) grid on the box.
    let origin = b.center() - 0.5 * l * DVec3::new(nx as f64, ny as f64, nz as f64);
    let mut pts = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let c = origin + l * DVec3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5);
                let jit = DVec3::new(rng.f64() * 2.0 - 1.0, rng.f64() * 2.0 - 1.0, rng.f64() * 2.0 - 1.0);
                pts.push(c + alpha * l * jit);
            }
        }
    }
    (pts, l)
}

/// Mean distance from each point to its nearest other point (0 for fewer than two points).
/// A uniform hash grid with ring search: O(n) for well-spread samples.
pub fn mean_nearest_distance(pts: &[DVec3]) -> f64 {
    if pts.len() < 2 {
        return 0.0;
    }
    let b = nib_field::Aabb::of_points(pts.iter().copied());
    let ext = b.size().max_element().max(1e-300);
    let per_axis = ((pts.len() as f64).cbrt().ceil() as usize).clamp(1, 256);
    let h = ext / per_axis as f64;
    let dims = ((b.size() / h).floor().as_uvec3() + glam::UVec3::ONE).min(glam::UVec3::splat(256));
    let key = |p: DVec3| -> glam::IVec3 {
        (((p - b.min) / h).floor().as_ivec3()).clamp(glam::IVec3::ZERO, dims.as_ivec3() - glam::IVec3::ONE)
    };
    let idx = |c: glam::IVec3| (c.x as usize) + dims.x as usize * (c.y as usize + dims.y as usize * c.z as usize);
    let ncell = (dims.x * dims.y * dims.z) as usize;
    let mut start = vec![0usize; ncell + 1];
    for &p in pts {
        start[idx(key(p)) + 1] += 1;
    }
    for i in 0..ncell {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut order = vec![0usize; pts.len()];
    for (i, &p) in pts.iter().enumerate() {
        let c = idx(key(p));
        order[fill[c]] = i;
        fill[c] += 1;
    }
    let maxr = dims.max_element() as i32;
    let mut sum = 0.0;
    for (i, &p) in pts.iter().enumerate() {
        let c = key(p);
        let mut best = f64::INFINITY;
        // Ring r covers all points within distance r·h; stop once the best is closer than that.
        for r in 0..=maxr {
            if best <= (r as f64 - 1.0).max(0.0) * h {
                break;
            }
            for dz in -r..=r {
                for dy in -r..=r {
                    for dx in -r..=r {
                        if dx.abs().max(dy.abs()).max(dz.abs()) != r {
                            continue;
                        }
                        let q = c + glam::IVec3::new(dx, dy, dz);
                        if q.cmplt(glam::IVec3::ZERO).any() || q.cmpge(dims.as_ivec3()).any() {
                            continue;
                        }
                        let ci = idx(q);
                        for &j in &order[start[ci]..start[ci + 1]] {
                            if j != i {
                                best = best.min(p.distance(pts[j]));
                            }
                        }
                    }
                }
            }
        }
        if best.is_finite() {
            sum += best;
        }
    }
    sum / pts.len() as f64
}

fn apply_edit(
    s: &Surface,
    seeds: &mut Seeds,
    e: &SeedEdit,
    cfg: &SeedConfig,
    proj: &ProjectionConfig,
    rng: &mut fastrand::Rng,
) {
    let select: Box<dyn Fn(DVec3, DVec3) -> bool> = match e {
        SeedEdit::DeleteRect { min_px, max_px, .. } => {
            let Some(cam) = cfg.camera else {
                seeds.stats.skipped_no_camera += 1;
                return;
            };
            let (lo, hi) = (min_px.min(*max_px), min_px.max(*max_px));
            Box::new(move |p, n| {
                let q = cam.project(p);
                q.depth > 0.0 && q.px.cmpge(lo).all() && q.px.cmple(hi).all() && n.dot(cam.view_dir(p)) < 0.0
            })
        }
        SeedEdit::DeleteSphere { center, radius, .. } => {
            let (c, r2) = (*center, radius * radius);
            Box::new(move |p, _| p.distance_squared(c) <= r2)
        }
        SeedEdit::AddAt { px } => {
            let Some(cam) = cfg.camera else {
                seeds.stats.skipped_no_camera += 1;
                return;
            };
            for &q in px {
                match add_under(s, &cam, q, &cfg.march, proj) {
                    AddOutcome::Added(p, n) => {
                        seeds.points.push(p);
                        seeds.normals.push(n);
                        seeds.stats.added += 1;
                    }
                    AddOutcome::Capped => {
                        seeds.stats.march_capped += 1;
                        seeds.stats.add_failed += 1;
                    }
                    AddOutcome::Missed => seeds.stats.add_failed += 1,
                }
            }
            return;
        }
    };
    let halve = matches!(e, SeedEdit::DeleteRect { halve: true, .. } | SeedEdit::DeleteSphere { halve: true, .. });
    let (mut pts, mut nrm) = (Vec::with_capacity(seeds.points.len()), Vec::with_capacity(seeds.points.len()));
    for (&p, &n) in seeds.points.iter().zip(&seeds.normals) {
        // Halving: each selected seed is deleted with probability ½ (the paper's "50% are
        // randomly chosen"); the draw is made for selected seeds only, in seed order.
        let delete = select(p, n) && (!halve || rng.bool());
        if delete {
            seeds.stats.deleted += 1;
        } else {
            pts.push(p);
            nrm.push(n);
        }
    }
    seeds.points = pts;
    seeds.normals = nrm;
}

/// Outcome of [`add_under`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AddOutcome {
    /// A seed on the surface with its normal.
    Added(DVec3, DVec3),
    /// The march left the box or the projection failed.
    Missed,
    /// The march hit its step cap.
    Capped,
}

/// The seed under image position `px`: march the camera ray with a constant step to the first
/// sign change of `φ`, bisect the bracket, then project ([VB10] §4, Fig. 5).
pub fn add_under(s: &Surface, cam: &Camera, px: DVec2, m: &MarchConfig, proj: &ProjectionConfig) -> AddOutcome {
    let size0 = s.bounds().diagonal();
    let h = (m.step_rel * if size0.is_finite() { size0 } else { 1.0 }).max(1e-12);
    // Start a step outside the box, so a surface touching the box is crossed, not started on.
    let b = s.bounds().expand(h);
    let (o, d) = cam.ray(px);
    let (t0, t1) = if b.is_finite() && !b.is_empty() {
        match b.ray_interval(o, d) {
            Some((a, c)) => (a.max(0.0), c),
            None => return AddOutcome::Missed,
        }
    } else {
        (0.0, 1e3)
    };
    let mut t = t0;
    let mut f = s.phi(o + t * d);
    for _ in 0..m.max_steps {
        if t >= t1 {
            return AddOutcome::Missed;
        }
        let tn = (t + h).min(t1);
        let fnext = s.phi(o + tn * d);
        if f.is_finite() && fnext.is_finite() && (f > 0.0) != (fnext > 0.0) {
            let (mut a, mut c, fa) = (t, tn, f);
            for _ in 0..m.bisections {
                let mid = 0.5 * (a + c);
                let fm = s.phi(o + mid * d);
                if (fm > 0.0) == (fa > 0.0) {
                    a = mid;
                } else {
                    c = mid;
                }
            }
            return match project(s, o + 0.5 * (a + c) * d, proj).point_normal() {
                Some((p, n)) => AddOutcome::Added(p, n),
                None => AddOutcome::Missed,
            };
        }
        t = tn;
        f = fnext;
    }
    AddOutcome::Capped
}
