//! Ray marching against a [`Surface`]: first hits, all crossings, and occlusion tests.
//!
//! Where a field bounds its gradient over a box (BlobTree and SDF trees do, see
//! [`nib_field::Field::lipschitz`]) rays stride by `|φ|/L` through empty space, which cannot
//! step over the surface (sphere tracing generalised to any Lipschitz field); near the surface,
//! and for fields without a useful bound, rays are sampled at a fixed step, eight samples per
//! batch call. A solid thinner than that step can be missed there; the step is a documented
//! tolerance ([`MarchConfig::step`]), by default 1/400 of the model's diagonal. Sign changes
//! are refined by bisection.

use glam::DVec3;
use nib_field::{Aabb, Surface, LANES};

/// Ray-marching tolerances.
#[derive(Clone, Copy, Debug)]
pub struct MarchConfig {
    /// Sampling step along the ray, world units.
    pub step: f64,
    /// Bisection iterations for a crossing (each halves the bracket).
    pub bisect: u32,
}

impl MarchConfig {
    /// Defaults scaled to a model box: step = diagonal / 400, 40 bisections.
    pub fn for_bounds(b: &Aabb) -> MarchConfig {
        MarchConfig { step: b.diagonal() / 400.0, bisect: 40 }
    }
}

/// The ray's parameter interval inside `b` (grown slightly), clipped to `[t_min, t_max]`.
pub fn clip(b: &Aabb, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<(f64, f64)> {
    let (a, c) = b.expand(1e-9 * b.diagonal().max(1e-300)).ray_interval(o, d)?;
    let (a, c) = (a.max(t_min), c.min(t_max));
    (a < c).then_some((a, c))
}

/// Segments per ray for the Lipschitz bounds (each segment gets its own, tighter bound).
const SEGMENTS: usize = 16;
/// Cap on adaptive steps per ray; past it the rest of the ray is sampled at the fixed step.
const MAX_ADAPTIVE: usize = 4_000;

/// Walks the ray from `t0` to `t1`; calls `on(t_prev, phi_prev, t, phi)` for each pair of
/// consecutive samples and stops when it returns `true`. Returns whether it stopped early.
///
/// Where the field bounds its gradient ([`nib_field::Field::lipschitz`]) the walk strides
/// `|φ|/L`, which cannot step over the surface, for as long as that is longer than the fixed
/// step; near the surface (or where the bound is loose) it samples at the fixed `step`, eight
/// samples per batch call.
fn walk(
    s: &Surface,
    o: DVec3,
    d: DVec3,
    t0: f64,
    t1: f64,
    step: f64,
    mut on: impl FnMut(f64, f64, f64, f64) -> bool,
) -> bool {
    let h_min = step;
    let seg = (t1 - t0) / SEGMENTS as f64;
    let mut t = t0;
    let mut f = s.phi(o + d * t0);
    let mut adaptive = 0usize;
    for k in 0..SEGMENTS {
        let end = if k + 1 == SEGMENTS { t1 } else { t0 + seg * (k + 1) as f64 };
        let l = s.lipschitz(&Aabb::of_points([o + d * t, o + d * end]));
        if l == 0.0 {
            // The field is constant along this segment: no crossing inside it.
            let fe = s.phi(o + d * end);
            if on(t, f, end, fe) {
                return true;
            }
            (t, f) = (end, fe);
        } else if l.is_finite() && adaptive < MAX_ADAPTIVE && f.abs() / l > 2.0 * step {
            // Stride while the bound allows steps longer than the fixed one; once it does not
            // (near the surface, or a loose bound), the batched fixed steps are cheaper.
            let mut short = 0;
            while t < end {
                let h = f.abs() / l;
                short = if h < step { short + 1 } else { 0 };
                if short > 3 {
                    break;
                }
                let tn = (t + h.max(h_min)).min(end);
                let fe = s.phi(o + d * tn);
                if on(t, f, tn, fe) {
                    return true;
                }
                (t, f) = (tn, fe);
                adaptive += 1;
                if adaptive >= MAX_ADAPTIVE {
                    break;
                }
            }
        }
        if t < end {
            match walk_fixed(s, o, d, t, f, end, step, &mut on) {
                Ok(()) => (t, f) = (end, s.phi(o + d * end)),
                Err(()) => return true,
            }
        }
    }
    false
}

/// Fixed-step sampling of `[t0, t1]` in batches of eight; `Err` when `on` stopped the walk.
#[allow(clippy::too_many_arguments)]
fn walk_fixed(
    s: &Surface,
    o: DVec3,
    d: DVec3,
    t0: f64,
    f0: f64,
    t1: f64,
    step: f64,
    on: &mut impl FnMut(f64, f64, f64, f64) -> bool,
) -> Result<(), ()> {
    let n = (((t1 - t0) / step).ceil() as usize).clamp(1, 1_000_000);
    let dt = (t1 - t0) / n as f64;
    let (mut prev_t, mut prev) = (t0, f0);
    let (mut xs, mut ys, mut zs, mut out) = ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
    let mut i = 1;
    while i <= n {
        let m = LANES.min(n + 1 - i);
        for l in 0..m {
            let p = o + d * (t0 + dt * (i + l) as f64);
            xs[l] = p.x;
            ys[l] = p.y;
            zs[l] = p.z;
        }
        s.phis(&xs[..m], &ys[..m], &zs[..m], &mut out[..m]);
        for (l, &v) in out[..m].iter().enumerate() {
            let t = t0 + dt * (i + l) as f64;
            if on(prev_t, prev, t, v) {
                return Err(());
            }
            prev_t = t;
            prev = v;
        }
        i += m;
    }
    Ok(())
}

/// Bisect a sign change of `φ` on `[a, b]` along the ray.
pub fn bisect(s: &Surface, o: DVec3, d: DVec3, mut a: f64, mut b: f64, iters: u32) -> f64 {
    let mut fa = s.phi(o + d * a);
    for _ in 0..iters {
        let m = 0.5 * (a + b);
        let fm = s.phi(o + d * m);
        if (fm < 0.0) == (fa < 0.0) {
            a = m;
            fa = fm;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// The first point where the ray enters the solid, as a ray parameter.
pub fn first_hit(s: &Surface, cfg: &MarchConfig, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<f64> {
    let (t0, t1) = clip(&s.bounds(), o, d, t_min, t_max)?;
    if s.phi(o + d * t0) < 0.0 {
        return Some(t0);
    }
    let mut hit = None;
    walk(s, o, d, t0, t1, cfg.step, |ta, _, tb, fb| {
        if fb < 0.0 {
            hit = Some((ta, tb));
            true
        } else {
            false
        }
    });
    hit.map(|(a, b)| bisect(s, o, d, a, b, cfg.bisect))
}

/// All surface crossings along the ray inside the bounds, as ray parameters, in order.
pub fn crossings(s: &Surface, cfg: &MarchConfig, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Vec<f64> {
    let mut out = vec![];
    let Some((t0, t1)) = clip(&s.bounds(), o, d, t_min, t_max) else { return out };
    let mut brackets = vec![];
    walk(s, o, d, t0, t1, cfg.step, |ta, fa, tb, fb| {
        if (fa < 0.0) != (fb < 0.0) {
            brackets.push((ta, tb));
        }
        false
    });
    for (a, b) in brackets {
        out.push(bisect(s, o, d, a, b, cfg.bisect));
    }
    out
}

/// True when some point of the segment `o + t d`, `t ∈ [t_min, t_max]`, is inside the solid
/// ([F05] §9.2: "as soon as the collision test finds a point inside, the occlusion test can
/// stop" — no exact hit is needed).
pub fn blocked(s: &Surface, cfg: &MarchConfig, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> bool {
    let Some((t0, t1)) = clip(&s.bounds(), o, d, t_min, t_max) else { return false };
    walk(s, o, d, t0, t1, cfg.step, |_, _, _, fb| fb < 0.0) || s.phi(o + d * t0) < 0.0
}
