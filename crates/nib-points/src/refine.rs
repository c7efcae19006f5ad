//! Multi-level refinement of seeds into render points: [VB10] §5.
//!
//! Each seed places new points at distance `ρ`, they are projected ([`crate::projection`]),
//! become seeds of the next level, and `ρ ← ρ/3`. Only the last level's points are render
//! points (so a seed yields `4^levels` stipple points, minus failures), unless
//! [`RefineConfig::keep_all_levels`] is set.
//!
//! * **Stipple points** (§5.2): tangent basis `r' = R n` (`R` a fixed rotation by 90° about the
//!   axis `a = (1, 2, 3)/√14`), `u = n × r'`, `r = n × u`, normalised; four children
//!   `p_ij = p + i ρ r + j ρ u` with `i, j = ±1 + ξ`, `ξ ~ U[−0.125, 0.125]` drawn per
//!   coordinate. The basis is undefined only at `n = ±a` (the paper's two points of
//!   discontinuity); there [`nib_field::curvature::tangent_basis`] is used instead.
//! * **Direction points** (§5.3): `p ± ρ w` along a tangent field `w`; at the first level a seed
//!   emits along both of its directions, after that each point keeps its parent's set and the
//!   parent's orientation of `w` (the field's direction at the point, sign-aligned with the
//!   parent's), so the points of a seed line up into short dotted strokes. Fields:
//!   [`DirectionField::Principal`] (principal directions from the Hessian,
//!   [`nib_field::curvature`]; the point is placed on the osculating circle of the normal
//!   section along `w`, arc length `ρ`, then projected; at umbilics the parent's direction is
//!   carried over) and [`DirectionField::Combing`] (see [`combing_frame`]; tangent-plane
//!   placement).
//!
//! Descendants of one seed stay within `1.5 ρ0` of it for direction points (offsets of
//! exactly `ρ`, chords of the osculating circle are shorter) when projection does not move the
//! points along the surface; stipple offsets reach `1.125·√2·ρ` per level, so their bound is
//! `1.5 · 1.125 · √2 · ρ0 ≈ 2.39 ρ0` (the paper's `1.5 ρ0` holds for unit offsets only).
//!
//! Parallel over seeds in fixed chunks (rayon); every seed has its own `fastrand::Rng` seeded
//! from the config seed and its index, so the output is the same with any thread count or
//! chunk size. Field calls are batched per chunk and level through
//! [`crate::projection::project_batch_with`].

use crate::projection::{project_batch_with, FailCounts, Projected, ProjectionConfig, Scratch};
use crate::seeds::Seeds;
use glam::DVec3;
use nib_field::{curvature, Jet, Local, Surface};
use rayon::prelude::*;

/// What a render point is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum PointKind {
    /// A stipple point (§5.2).
    Stipple,
    /// A direction point along the first direction (principal `d1`, larger curvature; or the
    /// combing field's `r`).
    Dir1,
    /// A direction point along the second direction (principal `d2`; or combing `u`).
    Dir2,
}

/// The tangent field that direction points follow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DirectionField {
    /// Principal curvature directions (osculating-circle placement).
    Principal,
    /// Curvature-independent combing directions ([`combing_frame`]).
    Combing,
}

/// The initial spacing `ρ0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rho0 {
    /// Voxel diameter `√3 L` for grid seeds; mean nearest-neighbour distance of the samples
    /// for sample seeds (the paper's "mean empty-ball diameter").
    Auto,
    /// Given in world units.
    User(f64),
}

/// Refinement settings ([VB10] §5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineConfig {
    /// Stipple refinement levels (0: no stipple points).
    pub stipple_levels: usize,
    /// Direction field of the hatch points (`None`: no hatch points).
    pub hatch: Option<DirectionField>,
    /// Hatch refinement levels.
    pub hatch_levels: usize,
    /// Initial spacing.
    pub rho0: Rho0,
    /// Stipple jitter half-range `0.125`.
    pub jitter: f64,
    /// Random seed.
    pub seed: u64,
    /// Keep the points of every level, not only the last.
    pub keep_all_levels: bool,
    /// Seeds per parallel work item (fixed: does not change the output).
    pub chunk: usize,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            stipple_levels: 4,
            hatch: None,
            hatch_levels: 5,
            rho0: Rho0::Auto,
            jitter: 0.125,
            seed: 7,
            keep_all_levels: false,
            chunk: 16,
        }
    }
}

/// Render points as structure-of-arrays (one index per point).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RenderPoints {
    /// Positions on the surface.
    pub pos: Vec<DVec3>,
    /// Outward unit normals.
    pub normal: Vec<DVec3>,
    /// Tangent direction of the dotted line (zero for stipple points).
    pub dir: Vec<DVec3>,
    /// Kind.
    pub kind: Vec<PointKind>,
    /// Refinement level (1 = children of the seeds).
    pub level: Vec<u8>,
    /// Random number in `[0, 1)` fixed at creation (tone thresholds).
    pub xi: Vec<f32>,
    /// Index of the seed the point descends from.
    pub seed: Vec<u32>,
}

impl RenderPoints {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.pos.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
    fn append(&mut self, mut o: RenderPoints) {
        self.pos.append(&mut o.pos);
        self.normal.append(&mut o.normal);
        self.dir.append(&mut o.dir);
        self.kind.append(&mut o.kind);
        self.level.append(&mut o.level);
        self.xi.append(&mut o.xi);
        self.seed.append(&mut o.seed);
    }
    fn push(&mut self, n: &Node, level: usize, xi: f32) {
        self.pos.push(n.p);
        self.normal.push(n.n);
        self.dir.push(n.w);
        self.kind.push(n.kind);
        self.level.push(level.min(255) as u8);
        self.xi.push(xi);
        self.seed.push(n.seed);
    }
}

/// Refinement counts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefineStats {
    /// The `ρ0` used.
    pub rho0: f64,
    /// Stipple points made.
    pub stipple: usize,
    /// Direction points made.
    pub hatch: usize,
    /// Projection failures (children discarded, with their would-be descendants).
    pub failed: FailCounts,
    /// Seeds without a usable normal or Hessian (skipped).
    pub bad_seeds: usize,
}

/// Errors of refinement.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RefineError {
    /// `ρ0` is not positive and finite.
    #[error("refine: rho0 must be positive and finite (got {0})")]
    BadRho0(f64),
    /// Too many levels (the point count would overflow memory).
    #[error("refine: {field} = {value} is more than 12 levels")]
    TooManyLevels {
        /// Which setting.
        field: &'static str,
        /// Its value.
        value: usize,
    },
}

/// The `ρ0` for these seeds and settings.
pub fn rho0_for(seeds: &Seeds, cfg: &RefineConfig) -> f64 {
    match cfg.rho0 {
        Rho0::User(r) => r,
        Rho0::Auto => match (seeds.cell, seeds.mean_nn) {
            (Some(l), _) => l * 3f64.sqrt(),
            (None, Some(d)) => d,
            (None, None) => 0.0,
        },
    }
}

#[derive(Clone, Copy)]
struct Node {
    p: DVec3,
    n: DVec3,
    local: Local,
    w: DVec3,
    kind: PointKind,
    seed: u32,
}

/// Per-seed random generator: independent of chunking and threads.
fn seed_rng(base: u64, index: usize) -> fastrand::Rng {
    // splitmix64 of (base, index), so neighbouring seeds get unrelated streams.
    let mut z = base ^ (index as u64).wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    fastrand::Rng::with_seed(z ^ (z >> 31))
}

/// Refine seeds into render points (stipple, then hatch points, each in seed order).
pub fn refine(
    s: &Surface,
    seeds: &Seeds,
    cfg: &RefineConfig,
    proj: &ProjectionConfig,
) -> Result<(RenderPoints, RefineStats), RefineError> {
    for (field, value) in [("stipple_levels", cfg.stipple_levels), ("hatch_levels", cfg.hatch_levels)] {
        if value > 12 {
            return Err(RefineError::TooManyLevels { field, value });
        }
    }
    let rho0 = rho0_for(seeds, cfg);
    if !(rho0 > 0.0 && rho0.is_finite()) {
        return Err(RefineError::BadRho0(rho0));
    }
    let chunk = cfg.chunk.max(1);
    let idx: Vec<usize> = (0..seeds.points.len()).collect();
    let parts: Vec<(RenderPoints, RenderPoints, FailCounts, usize)> = idx
        .par_chunks(chunk)
        .map(|ids| {
            let mut sc = Scratch::default();
            let mut fails = FailCounts::default();
            // Jets at the seeds: the principal field needs their Hessians.
            let xs: Vec<f64> = ids.iter().map(|&i| seeds.points[i].x).collect();
            let ys: Vec<f64> = ids.iter().map(|&i| seeds.points[i].y).collect();
            let zs: Vec<f64> = ids.iter().map(|&i| seeds.points[i].z).collect();
            let mut jets = vec![Jet::default(); ids.len()];
            s.field().jets(&xs, &ys, &zs, &mut jets);
            let sign = match s.field().inside() {
                nib_field::Inside::Above => -1.0,
                nib_field::Inside::Below => 1.0,
            };
            let iso = s.field().iso();
            let mut bad = 0;
            let mut roots = Vec::with_capacity(ids.len());
            for (k, &i) in ids.iter().enumerate() {
                let j = &jets[k];
                let local = Local { phi: sign * (j.v - iso), grad: sign * j.grad(), hess: sign * j.hess() };
                let n = seeds.normals[i];
                if !n.is_finite() || !local.grad.is_finite() {
                    bad += 1;
                    continue;
                }
                roots.push(Node {
                    p: seeds.points[i],
                    n,
                    local,
                    w: DVec3::ZERO,
                    kind: PointKind::Stipple,
                    seed: i as u32,
                });
            }
            let mut rngs: Vec<fastrand::Rng> = ids.iter().map(|&i| seed_rng(cfg.seed, i)).collect();
            let base = ids[0];
            let st = if cfg.stipple_levels > 0 {
                run_levels(s, &roots, cfg.stipple_levels, rho0, cfg, None, proj, &mut rngs, base, &mut sc, &mut fails)
            } else {
                RenderPoints::default()
            };
            let ht = match cfg.hatch {
                Some(f) if cfg.hatch_levels > 0 => run_levels(
                    s,
                    &roots,
                    cfg.hatch_levels,
                    rho0,
                    cfg,
                    Some(f),
                    proj,
                    &mut rngs,
                    base,
                    &mut sc,
                    &mut fails,
                ),
                _ => RenderPoints::default(),
            };
            (st, ht, fails, bad)
        })
        .collect();
    let mut stats = RefineStats { rho0, ..Default::default() };
    let mut st = RenderPoints::default();
    let mut ht = RenderPoints::default();
    for (a, b, f, bad) in parts {
        st.append(a);
        ht.append(b);
        stats.failed.merge(&f);
        stats.bad_seeds += bad;
    }
    stats.stipple = st.len();
    stats.hatch = ht.len();
    st.append(ht);
    Ok((st, stats))
}

#[allow(clippy::too_many_arguments)]
fn run_levels(
    s: &Surface,
    roots: &[Node],
    levels: usize,
    rho0: f64,
    cfg: &RefineConfig,
    field: Option<DirectionField>,
    proj: &ProjectionConfig,
    rngs: &mut [fastrand::Rng],
    base: usize,
    sc: &mut Scratch,
    fails: &mut FailCounts,
) -> RenderPoints {
    let mut out = RenderPoints::default();
    let mut nodes: Vec<Node> = roots.to_vec();
    let mut rho = rho0;
    let mut cands: Vec<DVec3> = Vec::new();
    let mut meta: Vec<(PointKind, DVec3, u32)> = Vec::new();
    for level in 1..=levels {
        cands.clear();
        meta.clear();
        for nd in &nodes {
            let rng = &mut rngs[nd.seed as usize - base];
            match field {
                None => {
                    let (r, u) = stipple_basis(nd.n);
                    for (i, j) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                        let a = i + cfg.jitter * (2.0 * rng.f64() - 1.0);
                        let b = j + cfg.jitter * (2.0 * rng.f64() - 1.0);
                        cands.push(nd.p + rho * (a * r + b * u));
                        meta.push((PointKind::Stipple, DVec3::ZERO, nd.seed));
                    }
                }
                Some(f) => {
                    let sets: &[PointKind] =
                        if level == 1 { &[PointKind::Dir1, PointKind::Dir2] } else { std::slice::from_ref(&nd.kind) };
                    for &kind in sets {
                        let (w, kappa) = direction(f, &nd.local, nd.n, kind, nd.w);
                        for sgn in [1.0, -1.0] {
                            cands.push(place_along(nd.p, nd.n, sgn * w, kappa, rho));
                            meta.push((kind, w, nd.seed));
                        }
                    }
                }
            }
        }
        let res = project_batch_with(s, &cands, proj, sc);
        let mut next = Vec::with_capacity(res.len());
        for (r, &(kind, w, seed)) in res.iter().zip(&meta) {
            match *r {
                Projected::Converged { p, local, .. } => match local.normal() {
                    Some(n) => {
                        // Keep the parent's orientation, transported to the new tangent plane.
                        let wt = w - w.dot(n) * n;
                        let w = if field.is_some() { wt.normalize_or_zero() } else { DVec3::ZERO };
                        next.push(Node { p, n, local, w, kind, seed });
                    }
                    None => fails.add(crate::projection::FailReason::ZeroGradient),
                },
                Projected::Failed { reason, .. } => fails.add(reason),
            }
        }
        nodes = next;
        if level == levels || cfg.keep_all_levels {
            for nd in &nodes {
                let xi = rngs[nd.seed as usize - base].f32();
                let mut nd2 = *nd;
                if field.is_some() {
                    // The stored direction is the field's own at the point (for marks).
                    nd2.w = direction(field.unwrap_or(DirectionField::Combing), &nd.local, nd.n, nd.kind, nd.w).0;
                }
                out.push(&nd2, level, xi);
            }
        }
        rho /= 3.0;
    }
    out
}

/// Tangent direction of `kind` at a point and the normal curvature along it (0 for combing).
/// `parent` (possibly zero) fixes the sign and stands in at umbilics.
fn direction(f: DirectionField, local: &Local, n: DVec3, kind: PointKind, parent: DVec3) -> (DVec3, f64) {
    let (w, kappa) = match f {
        DirectionField::Combing => {
            let (r, u, _) = combing_frame(n);
            (if kind == PointKind::Dir2 { u } else { r }, 0.0)
        }
        DirectionField::Principal => match curvature::curvature_of(local) {
            Some(c) if !c.umbilic || parent == DVec3::ZERO => {
                if kind == PointKind::Dir2 {
                    (c.d2, c.k2)
                } else {
                    (c.d1, c.k1)
                }
            }
            Some(c) => (parent, c.normal_curvature(parent)),
            None => (parent, 0.0),
        },
    };
    if parent != DVec3::ZERO && w.dot(parent) < 0.0 {
        (-w, kappa)
    } else {
        (w, kappa)
    }
}

/// The point at arc length `rho` from `p` along unit tangent `w` on the osculating circle of the
/// normal section (curvature `kappa`, positive where the surface bends away from `n`).
pub fn place_along(p: DVec3, n: DVec3, w: DVec3, kappa: f64, rho: f64) -> DVec3 {
    let th = kappa * rho;
    if !th.is_finite() || th.abs() < 1e-6 {
        // Second-order Taylor of the circle: exact enough, and well defined at κ = 0.
        return p + rho * w - 0.5 * kappa.clamp(-1e12, 1e12) * rho * rho * n;
    }
    // More than a quarter turn would fold the point back: cap the angle.
    let th = th.clamp(-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2);
    p + (th.sin() / kappa) * w - ((1.0 - th.cos()) / kappa) * n
}

/// The stipple tangent basis of §5.2 (`r' = R n`, `u = n × r'`, `r = n × u`, normalised).
pub fn stipple_basis(n: DVec3) -> (DVec3, DVec3) {
    // R: a quarter turn about the fixed axis a = (1, 2, 3)/√14 (Rodrigues: R n = (a·n) a + a × n).
    const A: DVec3 = DVec3::new(0.267_261_241_912_424_4, 0.534_522_483_824_848_8, 0.801_783_725_737_273_2);
    let rp = A.dot(n) * A + A.cross(n);
    let u = n.cross(rp);
    let l = u.length();
    if !(l > 1e-9) {
        // n = ±a: the basis is undefined; any tangent frame will do.
        return curvature::tangent_basis(n);
    }
    let u = u / l;
    let r = n.cross(u).normalize();
    (r, u)
}

/// The combing frame at unit normal `n`: tangent directions `(r, u)` and the region index.
///
/// Construction (ours; the paper cites a piecewise basis that splits the sphere of normals into
/// 12 regions): a region is the dominant axis `a` of `n` (largest `|n_a|`, 3 choices), the sign of
/// `n_a` (2) and which of the two other axes has the larger `|component|` (2): 12 regions, the
/// cells of the cube-face/diagonal subdivision of the sphere. Each region has the reference
/// vector `e = sign(n_a) · e_min`, `e_min` the axis of the smallest `|component|`;
/// `r = normalize(e − (e·n) n)`, `u = n × r`. Since `|n_min| ≤ 1/√3`, `|e − (e·n)n|² ≥ 2/3`: the
/// frame is never degenerate. Within a region the frame is smooth; it jumps on region
/// boundaries where the reference changes (it is continuous across the others), which is the
/// curvature-independent "combed" look of [VB10] Fig. 10.
pub fn combing_frame(n: DVec3) -> (DVec3, DVec3, u8) {
    let a = n.abs();
    let arr = [a.x, a.y, a.z];
    let dom = if a.x >= a.y && a.x >= a.z {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    };
    let (o1, o2) = ((dom + 1) % 3, (dom + 2) % 3);
    let (mid, min) = if arr[o1] >= arr[o2] { (0u8, o2) } else { (1u8, o1) };
    let s = if n.to_array()[dom] >= 0.0 { 1.0 } else { -1.0 };
    let mut e = DVec3::ZERO;
    e[min] = s;
    let r = (e - e.dot(n) * n).normalize();
    let u = n.cross(r);
    let region = (dom as u8) * 4 + if s > 0.0 { 0 } else { 2 } + mid;
    (r, u, region)
}
