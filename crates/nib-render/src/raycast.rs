//! Ray marching against a [`Surface`]: first hits, all crossings, and occlusion tests.
//!
//! Where a field bounds its gradient over a box (BlobTree and SDF trees do, see
//! [`nib_field::Field::lipschitz`]) rays stride by `|φ|/L` through empty space, which cannot
//! step over the surface (sphere tracing generalised to any Lipschitz field); near the surface,
//! and for fields without a useful bound, rays are sampled at a fixed step, eight samples per
//! batch call. A solid thinner than that step can be missed there; the step is a documented
//! tolerance ([`MarchConfig::step`]), by default 1/400 of the model's diagonal. Fields that
//! bound their value over a segment ([`nib_field::Field::has_ranges`]: large blends) skip
//! whole stretches that cannot hold a crossing instead, and sample only the rest; a large blend
//! lists the supports along the part of the ray being walked once (`RayWindow`), for all of
//! that part's bounds and samples. Where the model's grid cells are proven outside or inside
//! once for all frames ([`nib_field::occupancy`]), first hits and occlusion walk by them
//! instead. Sign changes are refined by bisection.

use glam::DVec3;
use nib_field::{Aabb, Cell, Occupancy, RayList, Surface, LANES};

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

/// Most rays one parallel task casts in a row (`with_max_len`).
///
/// Why: rayon cuts a parallel loop into four runs when neither core steals from the other,
/// and a run, once begun, is not cut again. The fallback scan's rays are cast while the other
/// core traces silhouettes: when it came to help, the run the first core was in went on alone,
/// and on the seashell's orbit a scan ended on one core for 4 ms a frame (a run of a quarter of
/// its rays, some hitting a blend of 1,500 primitives, others culled at once).
pub const PAR_RAYS: usize = 64;

/// Segments per ray for the Lipschitz bounds (each segment gets its own, tighter bound).
const SEGMENTS: usize = 16;
/// Segments for [`crossings`] and [`blocked`], which mostly walk rays to their end (all lines
/// of particle initialisation; visibility rays from visible points): fewer, looser bounds.
/// On a model of 13,000 nodes one bound costs some twenty field values; with 4 instead of 16,
/// stalagmite initialisation ran a third faster and its ray-cast visibility 2.5 times, and the
/// small models' visibility twice as fast too.
const FEW_SEGMENTS: usize = 4;
/// Cap on adaptive steps per ray; past it the rest of the ray is sampled at the fixed step.
const MAX_ADAPTIVE: usize = 4_000;

/// Walks the ray from `t0` to `t1`; calls `on(t_prev, phi_prev, t, phi)` for each pair of
/// consecutive samples and stops when it returns `true`. Returns whether it stopped early.
///
/// Where the field bounds its gradient ([`nib_field::Field::lipschitz`]) the walk strides
/// `|φ|/L`, which cannot step over the surface, for as long as that is longer than the fixed
/// step; near the surface (or where the bound is loose) it samples at the fixed `step`, eight
/// samples per batch call. `(grow, segments)`: whether fixed-step batches start small (for
/// walks that stop at a crossing) and how many pieces the ray is cut into for its bounds.
#[allow(clippy::too_many_arguments)]
fn walk(
    s: &Surface,
    o: DVec3,
    d: DVec3,
    t0: f64,
    t1: f64,
    step: f64,
    (grow, segments): (bool, usize),
    mut on: impl FnMut(f64, f64, f64, f64) -> bool,
) -> bool {
    if s.has_ranges() {
        return walk_ranges(s, o, d, t0, t1, step, grow, on);
    }
    let h_min = step;
    let seg = (t1 - t0) / segments as f64;
    let mut t = t0;
    let mut f = s.phi(o + d * t0);
    let mut adaptive = 0usize;
    for k in 0..segments {
        let end = if k + 1 == segments { t1 } else { t0 + seg * (k + 1) as f64 };
        // Only a bound under |φ|/(2·step) lets the walk stride: a larger one need not be summed.
        let l = s.lipschitz_capped(&Aabb::of_points([o + d * t, o + d * end]), f.abs() / (2.0 * step));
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
            match walk_fixed(s, None, o, d, t, f, end, step, grow, &mut on) {
                Ok(()) => (t, f) = (end, s.phi(o + d * end)),
                Err(()) => return true,
            }
        }
    }
    false
}

/// [`walk`] for fields that bound themselves over segments ([`Surface::phi_range`]): a stretch
/// whose bounds keep `φ` on the side it has at its start holds no crossing, whatever it passes
/// near, and is skipped whole; the stretch tried doubles after each skip. Where one fails, its
/// first [`RANGE_SAMPLE_STEPS`] fixed steps are sampled as [`walk_fixed`] does and the next
/// stretch tried is half as long (not shorter than those steps). Measured on the seashell:
/// visible points' rays to the eye took 11 values and 5 bounds instead of 56 values, and a
/// bound over a few steps costs two to three values. On a blend of many primitives the
/// Lipschitz strides of [`walk`] hardly ever beat the
/// fixed step (the slopes of the dozens of supports a box meets add up): 96 % of the seashell's
/// ray samples were fixed steps. `on` sees the sampled pairs only; a skipped stretch has no
/// crossing for it to see. Capped at [`MAX_RANGE_TESTS`] bounds per walk, after which the rest
/// is sampled at the fixed step.
#[allow(clippy::too_many_arguments)]
fn walk_ranges(
    s: &Surface,
    o: DVec3,
    d: DVec3,
    t0: f64,
    t1: f64,
    step: f64,
    grow: bool,
    mut on: impl FnMut(f64, f64, f64, f64) -> bool,
) -> bool {
    let at = |t: f64| o + d * t;
    let mut t = t0;
    // φ at `t` when known (a skip leaves only its sign known), and that sign.
    let f0 = s.phi(at(t0));
    let (mut f, mut inside) = (Some(f0), f0 < 0.0);
    let sample = RANGE_SAMPLE_STEPS * step;
    let mut h = 2.0 * sample;
    let mut tests = 0;
    let mut win = RayWindow::new(t1, WINDOW_SAMPLES * sample);
    while t < t1 {
        if tests >= MAX_RANGE_TESTS {
            let ft = f.unwrap_or_else(|| s.phi(at(t)));
            let ray = win.cover(s, o, d, t, t1);
            return walk_fixed(s, ray, o, d, t, ft, t1, step, grow, &mut on).is_err();
        }
        tests += 1;
        let e = (t + h).min(t1);
        let ray = win.cover(s, o, d, t, e);
        let clear = match (ray, inside) {
            (Some(r), true) => s.phi_range_along(r, t, e).1 < 0.0,
            (Some(r), false) => s.clear_outside_along(r, t, e),
            (None, true) => s.phi_range(at(t), at(e)).1 < 0.0,
            (None, false) => s.clear_outside(at(t), at(e)),
        };
        if clear {
            t = e;
            f = None;
            h *= 2.0;
            continue;
        }
        // A stretch that may hold a crossing: sample its first few steps, and try a shorter
        // one after them.
        let e = (t + sample).min(t1);
        h = (0.5 * h).max(sample);
        let ft = f.unwrap_or_else(|| s.phi(at(t)));
        let ray = win.cover(s, o, d, t, e);
        let Ok(last) = walk_fixed_last(s, ray, o, d, (t, ft), e, step, grow, &mut on) else { return true };
        t = e;
        f = Some(last);
        inside = last < 0.0;
    }
    false
}

/// The candidate list ([`RayList`]) of the part of a ray a walk is in: built over a window
/// ahead of the walk, and built again, over a window twice as long, when the walk needs past
/// it. Most walks stop at a crossing part way: the scan's first hits, and the visibility rays
/// of hidden points. Listing the whole ray up front spent a tenth of the stalagmite's frame in
/// the BVH for supports behind the crossing.
struct RayWindow {
    list: RayList,
    /// Whether the field lists rays at all (known after the first try).
    listed: bool,
    /// The stretch of the ray the list holds, and the length of the next one.
    lo: f64,
    hi: f64,
    len: f64,
    t1: f64,
}

thread_local! {
    /// A list whose buffers the next [`RayWindow`] on this thread reuses: every ray of a large
    /// blend builds one, and growing three fresh vectors to a hundred children each time made
    /// the allocator 3 % of the seashell's CPU.
    static SPARE_LIST: std::cell::Cell<Option<RayList>> = const { std::cell::Cell::new(None) };
}

impl RayWindow {
    fn new(t1: f64, len: f64) -> RayWindow {
        // A window opened while another is open on this thread finds no spare and starts empty.
        let list = SPARE_LIST.with(|c| c.take()).unwrap_or_default();
        RayWindow { list, listed: true, lo: f64::INFINITY, hi: f64::NEG_INFINITY, len, t1 }
    }
    /// The list covering `[a, b]` (`a` where the walk is, `b ≤ t1`), or `None` where the field
    /// does without.
    fn cover(&mut self, s: &Surface, o: DVec3, d: DVec3, a: f64, b: f64) -> Option<&RayList> {
        if self.listed && (a < self.lo || b > self.hi) {
            let hi = (a + self.len).max(b).min(self.t1);
            self.listed = s.ray_list(o, d, a, hi, &mut self.list);
            (self.lo, self.hi) = (a, hi);
            self.len *= 2.0;
        }
        self.listed.then_some(&self.list)
    }
}

impl Drop for RayWindow {
    fn drop(&mut self) {
        let list = std::mem::take(&mut self.list);
        SPARE_LIST.with(|c| c.set(Some(list)));
    }
}

/// The first window of [`RayWindow`], in sampled stretches of [`walk_ranges`].
const WINDOW_SAMPLES: f64 = 2.0;

/// Fixed steps per sampled stretch of [`walk_ranges`] (the least stretch it bounds).
const RANGE_SAMPLE_STEPS: f64 = 8.0;
/// Cap on range tests per walk ([`walk_ranges`]).
const MAX_RANGE_TESTS: usize = 20_000;

/// Fixed-step sampling of `[t0, t1]` in batches of eight; `Err` when `on` stopped the walk.
/// With the ray's [`RayList`], batches are evaluated through it (the same bits).
#[allow(clippy::too_many_arguments)]
fn walk_fixed(
    s: &Surface,
    ray: Option<&RayList>,
    o: DVec3,
    d: DVec3,
    t0: f64,
    f0: f64,
    t1: f64,
    step: f64,
    grow: bool,
    on: &mut impl FnMut(f64, f64, f64, f64) -> bool,
) -> Result<(), ()> {
    let n = (((t1 - t0) / step).ceil() as usize).clamp(1, 1_000_000);
    let dt = (t1 - t0) / n as f64;
    let (mut prev_t, mut prev) = (t0, f0);
    let (mut xs, mut ys, mut zs, mut out) = ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
    let mut i = 1;
    // With `grow`, batches grow 2, 4, 8, 8, …: a walk that stops at the first crossing usually
    // enters here a step or two from the surface, and samples past it are wasted. Walks over
    // the whole ray keep full batches (one BVH query per batch on large models). The samples
    // themselves, and so every result, do not depend on the batching.
    let mut batch = if grow { 2 } else { LANES };
    while i <= n {
        let m = batch.min(n + 1 - i);
        batch = (2 * batch).min(LANES);
        for l in 0..m {
            let p = o + d * (t0 + dt * (i + l) as f64);
            xs[l] = p.x;
            ys[l] = p.y;
            zs[l] = p.z;
        }
        match ray {
            Some(r) => {
                let (ta, tb) = (t0 + dt * i as f64, t0 + dt * (i + m - 1) as f64);
                s.phis_along(r, (ta, tb), &xs[..m], &ys[..m], &zs[..m], &mut out[..m]);
            }
            None => s.phis(&xs[..m], &ys[..m], &zs[..m], &mut out[..m]),
        }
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

/// [`walk_fixed`] from `(t0, f0)` to `t1` that returns `φ` at `t1` (its last sample), `Err`
/// when `on` stopped the walk.
#[allow(clippy::too_many_arguments)]
fn walk_fixed_last(
    s: &Surface,
    ray: Option<&RayList>,
    o: DVec3,
    d: DVec3,
    (t0, f0): (f64, f64),
    t1: f64,
    step: f64,
    grow: bool,
    on: &mut impl FnMut(f64, f64, f64, f64) -> bool,
) -> Result<f64, ()> {
    let mut last = f0;
    let mut track = |ta: f64, fa: f64, tb: f64, fb: f64| {
        last = fb;
        on(ta, fa, tb, fb)
    };
    walk_fixed(s, ray, o, d, t0, f0, t1, step, grow, &mut track)?;
    Ok(last)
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
    walk(s, o, d, t0, t1, cfg.step, (true, SEGMENTS), |ta, _, tb, fb| {
        if fb < 0.0 {
            hit = Some((ta, tb));
            true
        } else {
            false
        }
    });
    hit.map(|(a, b)| bisect(s, o, d, a, b, cfg.bisect))
}

/// [`first_hit`] that also finds sheets thinner than the march step, for the ground truth
/// ([`crate::reference`]). A fixed-step walk sees only its samples: a solid thinner than a step
/// between two outside samples is stepped over (the goblet's rim, where the cup's outer and
/// inner surfaces meet at a knife edge: the reference put the rim of orbit views up to 1.7 px
/// off the true one). Here every short step whose ends are both outside is bounded by
/// [`Surface::phi_range`]; one the bounds cannot clear is halved, down to
/// `step / 2^THIN_LEVELS`, until a sample inside is found or every piece is cleared.
///
/// Only fields whose bounds are tight ([`Surface::tight_ranges`]) are searched: where they
/// are loose (a warp's, an SDF's: a value widened by a Lipschitz bound) they clear nothing
/// and the halving would take hundreds of bounds per step. At most [`THIN_BUDGET`] bounds are
/// taken per ray (rays that graze a surface for many steps), the rest of such a ray walking as
/// [`first_hit`] does. Returns the hit and whether the budget ran out while a step was left to
/// search (a thin sheet may be missed there, and the hit lie behind it).
pub fn first_hit_thin(
    s: &Surface,
    cfg: &MarchConfig,
    o: DVec3,
    d: DVec3,
    t_min: f64,
    t_max: f64,
) -> (Option<f64>, bool) {
    let Some((t0, t1)) = clip(&s.bounds(), o, d, t_min, t_max) else { return (None, false) };
    if s.phi(o + d * t0) < 0.0 {
        return (Some(t0), false);
    }
    let mut hit = None;
    let mut budget = THIN_BUDGET;
    // The ray up to here is cleared by one bound over several steps (one bound per step would
    // double the reference's cost on the stalagmite).
    let mut clear_to = t0;
    // Whether a step that should have been searched was not, or not to the end.
    let mut ran_out = false;
    walk(s, o, d, t0, t1, cfg.step, (true, SEGMENTS), |ta, _, tb, fb| {
        if fb < 0.0 {
            hit = Some((ta, tb));
        } else if tb - ta <= 1.5 * cfg.step && tb > clear_to && s.tight_ranges() {
            // Longer pairs are Lipschitz strides, which cannot pass a crossing.
            if budget == 0 {
                ran_out = true;
                return false;
            }
            let e = (ta + THIN_SPAN as f64 * cfg.step).min(t1);
            budget -= 1;
            if s.phi_range(o + d * ta, o + d * e).0 > 0.0 {
                clear_to = e;
            } else {
                hit = thin_crossing(s, o, d, (ta, tb), THIN_LEVELS, &mut budget);
                ran_out |= hit.is_none() && budget == 0;
            }
        }
        hit.is_some()
    });
    (hit.map(|(a, b)| bisect(s, o, d, a, b, cfg.bisect)), ran_out)
}

/// Halvings of a march step [`first_hit_thin`] looks for a thin sheet in.
const THIN_LEVELS: u32 = 8;
/// Steps [`first_hit_thin`] tries to clear with one bound.
const THIN_SPAN: usize = 8;
/// Bounds [`first_hit_thin`] may take per ray.
pub const THIN_BUDGET: usize = 48;

/// A bracket `(a, m)` with `φ(a) > 0 > φ(m)` on the stretch `[a, b]` of the ray whose ends are
/// outside, or `None` where the bounds clear every piece down to `levels` halvings (or the
/// field has none, or `budget` bounds have been taken).
fn thin_crossing(
    s: &Surface,
    o: DVec3,
    d: DVec3,
    (a, b): (f64, f64),
    levels: u32,
    budget: &mut usize,
) -> Option<(f64, f64)> {
    if *budget == 0 {
        return None;
    }
    *budget -= 1;
    let lo = s.phi_range(o + d * a, o + d * b).0;
    if !(lo < 0.0 && lo.is_finite()) || levels == 0 {
        return None;
    }
    let m = 0.5 * (a + b);
    if s.phi(o + d * m) < 0.0 {
        return Some((a, m));
    }
    thin_crossing(s, o, d, (a, m), levels - 1, budget).or_else(|| thin_crossing(s, o, d, (m, b), levels - 1, budget))
}

/// [`first_hit`] refined to a bracket of `tol` by the Illinois variant of regula falsi instead
/// of bisection: the same crossing (the first sign change the walk brackets), a handful of
/// evaluations where bisection takes one per halving. The bracket is kept, so the answer is
/// never further than `tol` from a sign change; a bisection step is forced whenever two secant
/// steps in a row fail to halve it, and at most `cfg.bisect` steps are taken. It stops when the
/// bracket is narrower than `tol` or the secant through the bracket ends puts the root within
/// `tol/4` of the last iterate. Where the surface has proven cells ([`Surface::occupancy`]) the
/// walk goes by them, cell by cell.
pub fn first_hit_tol(
    s: &Surface,
    cfg: &MarchConfig,
    o: DVec3,
    d: DVec3,
    t_min: f64,
    t_max: f64,
    tol: f64,
) -> Option<f64> {
    let (t0, t1) = clip(&s.bounds(), o, d, t_min, t_max)?;
    let f0 = s.phi(o + d * t0);
    if f0 < 0.0 {
        return Some(t0);
    }
    let mut hit = None;
    let on = |ta, fa, tb, fb: f64| {
        if fb < 0.0 {
            hit = Some((ta, fa, tb, fb));
            true
        } else {
            false
        }
    };
    match s.occupancy() {
        Some(occ) => walk_cells(s, occ, o, d, (t0, f0), t1, cfg.step, false, on),
        None => walk(s, o, d, t0, t1, cfg.step, (true, FEW_SEGMENTS), on),
    };
    let (a, fa, b, fb) = hit?;
    Some(illinois(|t| s.phi(o + d * t), (a, fa), (b, fb), tol, cfg.bisect))
}

/// [`walk`] through the proven cells of `occ` ([`nib_field::occupancy`]): outside runs are
/// skipped whole, mixed and inside ones sampled at the fixed step as [`walk_fixed`] samples
/// (batches growing from two). `on` sees the sampled pairs only; a run after a skip starts from
/// a fresh sample at its start, and a negative one there is reported as the pair of that point
/// with itself (the crossing lies at the run's edge, within rounding). `(t0, f0)`: the start
/// and `φ` there. With `stop_inside`, an inside run ends the walk at once (returns true): for
/// occlusion, any point inside is enough.
#[allow(clippy::too_many_arguments)]
fn walk_cells(
    s: &Surface,
    occ: &Occupancy,
    o: DVec3,
    d: DVec3,
    (t0, f0): (f64, f64),
    t1: f64,
    step: f64,
    stop_inside: bool,
    mut on: impl FnMut(f64, f64, f64, f64) -> bool,
) -> bool {
    // The last sample, while the walk is contiguous with it.
    let mut last = Some((t0, f0));
    occ.runs(o, d, t0, t1, |ta, tb, c| {
        if c == Cell::Outside {
            last = None;
            return false;
        }
        if stop_inside && c == Cell::Inside {
            return true;
        }
        let (ts, fs) = match last {
            Some((t, f)) if t >= ta => (t, f),
            _ => {
                let f = s.phi(o + d * ta);
                if f < 0.0 && on(ta, f, ta, f) {
                    return true;
                }
                (ta, f)
            }
        };
        if !(tb > ts) {
            last = Some((ts, fs));
            return false;
        }
        let Ok(end) = walk_fixed_last(s, None, o, d, (ts, fs), tb, step, true, &mut on) else { return true };
        last = Some((tb, end));
        false
    })
}

/// A sign change of `φ` on the line `o + t·d` between `t0` and `t1` (either order, `φ` there
/// `f0` and `f1` of opposite signs), within `tol` in `t`: the Illinois refinement below, a
/// handful of evaluations where halving the bracket to full precision took 48.
pub fn refine_sign_change(
    s: &Surface,
    o: DVec3,
    d: DVec3,
    (t0, f0): (f64, f64),
    (t1, f1): (f64, f64),
    tol: f64,
) -> f64 {
    let ((a, fa), (b, fb)) = if t0 <= t1 { ((t0, f0), (t1, f1)) } else { ((t1, f1), (t0, f0)) };
    let sign = if fa > 0.0 || (fa == 0.0 && fb < 0.0) { 1.0 } else { -1.0 };
    illinois(|t| sign * s.phi(o + d * t), (a, sign * fa), (b, sign * fb), tol, 60)
}

/// The Illinois variant of regula falsi on a bracket `a < b` with `f(a) > 0 > f(b)` (see
/// [`first_hit_tol`]): a point within `tol` of a sign change of `f`, in at most `iters`
/// evaluations.
fn illinois(
    f: impl Fn(f64) -> f64,
    (mut a, mut fa): (f64, f64),
    (mut b, mut fb): (f64, f64),
    tol: f64,
    iters: u32,
) -> f64 {
    // Which end the last two steps moved (-1: a, 1: b), for the Illinois halving.
    let mut last = 0i8;
    let mut slow = 0;
    for _ in 0..iters {
        let w = b - a;
        if !(w > tol) {
            break;
        }
        let secant = if fa > 0.0 && fb < 0.0 { b - fb * w / (fb - fa) } else { f64::NAN };
        let m = if slow >= 2 || !(secant > a && secant < b) { 0.5 * (a + b) } else { secant };
        let fm = f(m);
        if fm < 0.0 {
            (b, fb) = (m, fm);
            if last == 1 {
                fa *= 0.5;
            }
            last = 1;
        } else {
            (a, fa) = (m, fm);
            if last == -1 {
                fb *= 0.5;
            }
            last = -1;
        }
        slow = if b - a > 0.5 * w { slow + 1 } else { 0 };
        if slow > 2 {
            slow = 2;
        }
        // Done when the secant model puts the root within tol/4 of the iterate (the bracket
        // need not have shrunk to tol on both sides for that).
        let slope = (fb - fa) / (b - a);
        if fm == 0.0 || (slope < 0.0 && (fm / slope).abs() < 0.25 * tol) {
            return m;
        }
    }
    0.5 * (a + b)
}

/// All surface crossings along the ray inside the bounds, as ray parameters, in order, each
/// within `tol` of a sign change of `φ` (refined as in [`first_hit_tol`]: a handful of values
/// per crossing where bisection to the same width takes one per halving).
pub fn crossings(s: &Surface, cfg: &MarchConfig, o: DVec3, d: DVec3, t_min: f64, t_max: f64, tol: f64) -> Vec<f64> {
    let mut out = vec![];
    let Some((t0, t1)) = clip(&s.bounds(), o, d, t_min, t_max) else { return out };
    let mut brackets = vec![];
    walk(s, o, d, t0, t1, cfg.step, (false, FEW_SEGMENTS), |ta, fa, tb, fb| {
        if (fa < 0.0) != (fb < 0.0) {
            brackets.push((ta, fa, tb, fb));
        }
        false
    });
    for (a, fa, b, fb) in brackets {
        // Entering the solid φ goes from ≥ 0 to < 0; leaving it, the other way: refine −φ there.
        let sign = if fa < 0.0 { -1.0 } else { 1.0 };
        out.push(illinois(|t| sign * s.phi(o + d * t), (a, sign * fa), (b, sign * fb), tol, cfg.bisect));
    }
    out
}

/// True when some point of the segment `o + t d`, `t ∈ [t_min, t_max]`, is inside the solid
/// ([F05] §9.2: "as soon as the collision test finds a point inside, the occlusion test can
/// stop" — no exact hit is needed).
///
/// Where the surface has proven cells ([`Surface::occupancy`]) the walk goes by them and stops
/// at the first inside cell. Otherwise a ray across at most
/// [`SHORT_RAY_STEPS`] fixed steps of the model's box is sampled at the fixed step without
/// bounds, unless the field marches by ranges.
pub fn blocked(s: &Surface, cfg: &MarchConfig, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> bool {
    let Some((t0, t1)) = clip(&s.bounds(), o, d, t_min, t_max) else { return false };
    if let Some(occ) = s.occupancy() {
        let f0 = s.phi(o + d * t0);
        return f0 < 0.0 || walk_cells(s, occ, o, d, (t0, f0), t1, cfg.step, true, |_, _, _, fb| fb < 0.0);
    }
    if !s.has_ranges() && t1 - t0 <= SHORT_RAY_STEPS * cfg.step {
        let f0 = s.phi(o + d * t0);
        return f0 < 0.0 || walk_fixed(s, None, o, d, t0, f0, t1, cfg.step, true, &mut |_, _, _, fb| fb < 0.0).is_err();
    }
    walk(s, o, d, t0, t1, cfg.step, (true, FEW_SEGMENTS), |_, _, _, fb| fb < 0.0) || s.phi(o + d * t0) < 0.0
}

/// Fixed steps up to which [`blocked`] samples a ray without Lipschitz bounds. A visibility ray
/// leaves the model's box within a few steps where the model is flat across the view (the
/// train's rays crossed nine on average): there [`walk`]'s four bounds, each a pass over the
/// subtree the segment's box meets, cost more than the samples they could skip. On the train
/// the visibility stage took 22 % fewer instructions (callgrind, 8-frame orbit); the goblet's
/// are unchanged, and blends marched by ranges keep their walk.
const SHORT_RAY_STEPS: f64 = 32.0;

/// A bundle of rays: a cone from an apex (perspective) or a cylinder along an axis
/// (orthographic). At axial depth `u` (distance along `axis` from `origin`) it is the disc of
/// radius `r0 + k·u` around `origin + axis·u`; the rays of an image rectangle lie inside the
/// beam built for it ([`Beam::of_rect`]).
#[derive(Clone, Copy, Debug)]
pub struct Beam {
    /// Apex (perspective) or the centre ray's origin (orthographic).
    pub origin: DVec3,
    /// Unit axis.
    pub axis: DVec3,
    /// Radius at the origin (0 for a cone).
    pub r0: f64,
    /// Radius growth per unit axial depth (`tan` of the half-angle; 0 for a cylinder).
    pub k: f64,
}

/// What [`beam_clear`] proved about a beam.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BeamClear {
    /// No point of the beam inside the model's bounds is inside the solid: every ray in it
    /// misses.
    Empty,
    /// Every point of the beam at axial depth `≤` this is outside the solid (`φ > 0`); rays
    /// in the beam may start marching there.
    Until(f64),
}

impl Beam {
    /// The beam holding the camera rays through every point of the image rectangle
    /// `[lo, hi]` (pixels). A circular cone is convex, so holding the four corner rays it holds
    /// every ray between them.
    pub fn of_rect(cam: &crate::camera::Camera, lo: glam::DVec2, hi: glam::DVec2) -> Beam {
        Beam::of_rect_in(&cam.frame(), cam.is_perspective(), lo, hi)
    }

    /// [`Beam::of_rect`] for a camera whose frame is already computed.
    pub fn of_rect_in(cam: &crate::camera::CameraFrame, perspective: bool, lo: glam::DVec2, hi: glam::DVec2) -> Beam {
        let (o, axis) = cam.ray(0.5 * (lo + hi));
        let corners = [lo, hi, glam::DVec2::new(lo.x, hi.y), glam::DVec2::new(hi.x, lo.y)];
        if perspective {
            let k = corners
                .iter()
                .map(|&c| {
                    let cos = cam.ray(c).1.dot(axis).clamp(-1.0, 1.0);
                    if cos <= 1e-6 {
                        f64::INFINITY
                    } else {
                        (1.0 - cos * cos).max(0.0).sqrt() / cos
                    }
                })
                .fold(0.0, f64::max);
            // A relative margin against rounding in the corner directions.
            Beam { origin: o, axis, r0: 0.0, k: k * (1.0 + 1e-6) + 1e-12 }
        } else {
            let r = corners.iter().map(|&c| (cam.ray(c).0 - o).length()).fold(0.0, f64::max);
            Beam { origin: o, axis, r0: r * (1.0 + 1e-6) + 1e-12, k: 0.0 }
        }
    }

    /// The ray parameter on the unit-direction ray `(o, d)` of this beam at axial depth `u`.
    /// Rays of a cone start at its apex; those of a cylinder on the plane through its origin
    /// perpendicular to the axis, so in both cases axial depth is `t·(d·axis)`.
    pub fn ray_t(&self, d: DVec3, u: f64) -> f64 {
        let c = d.dot(self.axis);
        if c > 1e-9 {
            u / c
        } else {
            0.0
        }
    }

    fn radius(&self, u: f64) -> f64 {
        self.r0 + self.k * u
    }
}

/// Cap on steps of one [`beam_clear`] march.
const MAX_BEAM_STEPS: usize = 1_000;

/// Cone marching ([`Beam`]) with the field's Lipschitz bound: walks the beam's axis from axial
/// depth `from` and proves, for as long as it can, that the whole beam is outside the solid.
///
/// At an axis point `c` with `φ(c) > 0` and a bound `L` of `|∇φ|` over a box holding the beam's
/// stretch, every point within `φ(c)/L` of `c` is outside; the stretch of axial length `Δ` ahead
/// lies within `Δ + r(u + Δ)` of `c`, so the walk advances by `Δ < (φ/L − r(u))/(1 + k)`. It
/// stops (returning [`BeamClear::Until`]) where that room falls below `min_room`, where `φ ≤ 0`
/// on the axis, where the field gives no finite bound, or after [`MAX_BEAM_STEPS`]. Exact as far
/// as the Lipschitz bound is: a ray of the beam that [`first_hit`] would find inside the solid is
/// never declared empty, whatever its sampling.
pub fn beam_clear(s: &Surface, beam: &Beam, from: f64, min_room: f64) -> BeamClear {
    let bb = s.bounds();
    if !bb.is_finite() || !beam.k.is_finite() {
        return BeamClear::Until(from);
    }
    let bb = bb.expand(1e-9 * bb.diagonal().max(1e-300));
    let depths = bb.corners().map(|c| (c - beam.origin).dot(beam.axis));
    let (dmin, dmax) = depths.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let u0 = from.max(dmin).max(0.0);
    if u0 >= dmax {
        return BeamClear::Empty;
    }
    let at = |u: f64| beam.origin + beam.axis * u;
    let ball_box = |u: f64| Aabb::around(at(u), DVec3::splat(beam.radius(u)));
    let nseg = SEGMENTS;
    let seg = (dmax - u0) / nseg as f64;
    let mut u = u0;
    let mut steps = 0;
    for k in 0..nseg {
        let end = if k + 1 == nseg { dmax } else { u0 + seg * (k + 1) as f64 };
        // The stretch's box: the bounding box of the balls at its two ends holds the truncated
        // cone (the convex hull of its end discs), and with it every segment from an axis point
        // to a beam point of the stretch.
        //
        // The walk's first step needs room `f/l − r(u) > min_room`, so a bound over
        // `f/(r(u) + min_room)` stops it there whatever its value: the sum is capped just above
        // that (a relative 1e-9, far above rounding, so that a capped bound always stops it).
        // Uncapped, deep stretches of the stalagmite's beams summed the slopes of thousands of
        // supports only to stop: 4 % of a frame's CPU samples, 2 % of its instructions.
        let f0 = s.phi(at(u));
        if !(f0 > 0.0) {
            return BeamClear::Until(u);
        }
        let need = beam.radius(u) + min_room;
        let cap = if need > 0.0 { f0 / need * (1.0 + 1e-9) } else { f64::INFINITY };
        let l = s.lipschitz_capped(&ball_box(u).union(&ball_box(end)), cap);
        if l == 0.0 {
            // Constant over the stretch: its sign is that of the axis point.
            u = end;
            continue;
        }
        if !l.is_finite() {
            return BeamClear::Until(u);
        }
        let mut first = Some(f0);
        while u < end {
            steps += 1;
            let f = first.take().unwrap_or_else(|| s.phi(at(u)));
            let room = if f > 0.0 { f / l - beam.radius(u) } else { -1.0 };
            if !(room > min_room) || steps > MAX_BEAM_STEPS {
                return BeamClear::Until(u);
            }
            u = (u + 0.999 * room / (1.0 + beam.k)).min(end);
        }
    }
    BeamClear::Empty
}
