//! The [`Field`] trait: all the drawing pipeline knows of a surface.
//!
//! A field is a scalar function `f` with an iso-value; the surface is `f = iso`. Families differ
//! in which side is inside: BlobTree fields are large inside (the gradient points inward), SDFs
//! and HRBFs are negative inside. [`Field::inside`] declares it and [`Surface`] is the *one*
//! place that turns it into the oriented function `φ = σ·(f − iso)`, negative inside, whose
//! gradient points outward. The pipeline only ever uses `φ` and the outward normal.

use crate::jet::Jet;
use glam::{DMat3, DVec3};

/// Which side of the iso-surface is the solid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Inside {
    /// Inside where `f > iso` (BlobTree: field 1 at the skeleton, 0 far away).
    Above,
    /// Inside where `f < iso` (signed distance fields, HRBF implicits).
    Below,
}

/// An axis-aligned box; may be empty (`min > max`) or unbounded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: DVec3,
    /// Upper corner.
    pub max: DVec3,
}

impl Aabb {
    /// The empty box (the identity of [`Aabb::union`]).
    pub const EMPTY: Aabb = Aabb { min: DVec3::splat(f64::INFINITY), max: DVec3::splat(f64::NEG_INFINITY) };
    /// All of space (the identity of [`Aabb::intersect`]).
    pub const ALL: Aabb = Aabb { min: DVec3::splat(f64::NEG_INFINITY), max: DVec3::splat(f64::INFINITY) };

    /// A box from two corners.
    pub fn new(min: DVec3, max: DVec3) -> Aabb {
        Aabb { min, max }
    }
    /// The box around a centre with half-extents.
    pub fn around(c: DVec3, half: DVec3) -> Aabb {
        Aabb { min: c - half, max: c + half }
    }
    /// The smallest box containing points.
    pub fn of_points(pts: impl IntoIterator<Item = DVec3>) -> Aabb {
        pts.into_iter().fold(Aabb::EMPTY, |b, p| Aabb { min: b.min.min(p), max: b.max.max(p) })
    }
    /// Smallest box containing both.
    pub fn union(&self, o: &Aabb) -> Aabb {
        Aabb { min: self.min.min(o.min), max: self.max.max(o.max) }
    }
    /// Overlap of both.
    pub fn intersect(&self, o: &Aabb) -> Aabb {
        Aabb { min: self.min.max(o.min), max: self.max.min(o.max) }
    }
    /// Grown by `d` on every side.
    pub fn expand(&self, d: f64) -> Aabb {
        Aabb { min: self.min - DVec3::splat(d), max: self.max + DVec3::splat(d) }
    }
    /// True when it contains no point.
    pub fn is_empty(&self) -> bool {
        self.min.x > self.max.x || self.min.y > self.max.y || self.min.z > self.max.z
    }
    /// True when every side is finite.
    pub fn is_finite(&self) -> bool {
        self.min.is_finite() && self.max.is_finite()
    }
    /// True when `p` is inside or on the boundary.
    #[inline]
    pub fn contains(&self, p: DVec3) -> bool {
        // Axis by axis, so a point outside stops at the first axis that says so (the lane
        // masks of `cmpge(..).all()` took every comparison every time).
        p.x >= self.min.x
            && p.x <= self.max.x
            && p.y >= self.min.y
            && p.y <= self.max.y
            && p.z >= self.min.z
            && p.z <= self.max.z
    }
    /// True when the boxes share a point.
    #[inline]
    pub fn overlaps(&self, o: &Aabb) -> bool {
        self.min.cmple(o.max).all() && o.min.cmple(self.max).all()
    }
    /// Centre.
    pub fn center(&self) -> DVec3 {
        0.5 * (self.min + self.max)
    }
    /// Diagonal vector.
    pub fn size(&self) -> DVec3 {
        self.max - self.min
    }
    /// Length of the diagonal: the "model size" that tolerances scale with.
    pub fn diagonal(&self) -> f64 {
        self.size().length()
    }
    /// The eight corners.
    pub fn corners(&self) -> [DVec3; 8] {
        let (a, b) = (self.min, self.max);
        [
            DVec3::new(a.x, a.y, a.z),
            DVec3::new(b.x, a.y, a.z),
            DVec3::new(a.x, b.y, a.z),
            DVec3::new(b.x, b.y, a.z),
            DVec3::new(a.x, a.y, b.z),
            DVec3::new(b.x, a.y, b.z),
            DVec3::new(a.x, b.y, b.z),
            DVec3::new(b.x, b.y, b.z),
        ]
    }
    /// Parameter interval `[t0, t1]` where the ray `o + t d` is inside, if any.
    pub fn ray_interval(&self, o: DVec3, d: DVec3) -> Option<(f64, f64)> {
        let inv = d.recip();
        let ta = (self.min - o) * inv;
        let tb = (self.max - o) * inv;
        let lo = ta.min(tb);
        let hi = ta.max(tb);
        // NaN (0·∞ for an axis-parallel ray on a face) must not poison the interval.
        let t0 = [lo.x, lo.y, lo.z].into_iter().filter(|v| !v.is_nan()).fold(f64::NEG_INFINITY, f64::max);
        let t1 = [hi.x, hi.y, hi.z].into_iter().filter(|v| !v.is_nan()).fold(f64::INFINITY, f64::min);
        (t0 <= t1).then_some((t0, t1))
    }
}

/// Bounds of a field over a segment from its value `v` at the midpoint, a bound `l` of its
/// gradient there and the segment's half length: `v ± l·half` (unbounded where that is NaN).
pub(crate) fn lipschitz_range(v: f64, l: f64, half: f64) -> (f64, f64) {
    let r = if half > 0.0 { l * half } else { 0.0 };
    if r.is_nan() || v.is_nan() {
        return (f64::NEG_INFINITY, f64::INFINITY);
    }
    (v - r, v + r)
}

/// What a field keeps of one ray for the many segment bounds and samples a ray march takes
/// along it ([`Field::ray_list`]): a large blend lists, once, the children whose supports the
/// ray meets and the ray-parameter interval each occupies, so that every later bound or batch
/// of samples filters that short list by interval instead of querying its BVH again. On the
/// seashell the BVH's segment queries were a seventh of a frame's CPU: each one walks up to
/// eight grid cells of some sixty entries, for a ray that meets two or three hundred supports
/// in all. Listing again (a later stretch of the same ray) keeps the buffers.
#[derive(Clone, Debug, Default)]
pub struct RayList {
    pub(crate) o: DVec3,
    pub(crate) d: DVec3,
    /// Leaf positions in the field's BVH, ascending: the order its queries visit children in,
    /// so sums over the list keep their bits.
    pub(crate) ks: Vec<u32>,
    /// The interval `[tin, tout]` of the ray inside each child's box, widened by a margin far
    /// above rounding: a child may be listed for a stretch it misses (it adds an exact 0), but
    /// never left out of one it meets.
    pub(crate) tin: Vec<f64>,
    pub(crate) tout: Vec<f64>,
}

impl RayList {
    /// The ray's point at parameter `t`: `o + d·t`, computed as ray marching computes it.
    #[inline]
    pub fn at(&self, t: f64) -> DVec3 {
        self.o + self.d * t
    }
    /// Number of children listed.
    pub fn len(&self) -> usize {
        self.ks.len()
    }
    /// True when no child is listed.
    pub fn is_empty(&self) -> bool {
        self.ks.is_empty()
    }
    pub(crate) fn reset(&mut self, o: DVec3, d: DVec3) {
        self.o = o;
        self.d = d;
        self.ks.clear();
        self.tin.clear();
        self.tout.clear();
    }
}

/// Number of lanes in one batch chunk; batch evaluators work on this many points at a time.
pub const LANES: usize = 8;

/// A scalar field whose iso-surface is the model.
///
/// Implement [`Field::value`], [`Field::jet`], [`Field::bounds`], [`Field::iso`] and
/// [`Field::inside`]; the batch methods default to per-point loops and are overridden where a
/// model can share work across the points of a chunk (BVH queries, tree dispatch).
pub trait Field: Send + Sync {
    /// `f(p)`.
    fn value(&self, p: DVec3) -> f64;
    /// `f(p)` with its exact gradient and Hessian.
    fn jet(&self, p: DVec3) -> Jet;
    /// A box outside which the point is certainly not inside the solid. May be infinite.
    fn bounds(&self) -> Aabb;
    /// The iso-value of the surface.
    fn iso(&self) -> f64;
    /// Which side of the iso-value is the solid.
    fn inside(&self) -> Inside;

    /// Which smooth piece of the surface `p` belongs to: a signature of the branches that win at
    /// the CSG operators (max/min) on the way down the tree, 0 where nothing distinguishes
    /// pieces. Two surface points with different regions straddle a crease ([F05] §6: the
    /// straddling function "implemented as a traversal of the BlobTree"). Black-box fields
    /// keep the default and are handled by the gradient-angle test instead.
    fn region(&self, _p: DVec3) -> u64 {
        0
    }

    /// [`Field::jet`] and [`Field::region`] at one point, with their bits. The default asks
    /// each; a CSG tree answers both from one descent (the silhouette walk asks both at every
    /// predicted point, and a region key alone cost two thirds of a jet on the train).
    fn jet_region(&self, p: DVec3) -> (Jet, u64) {
        (self.jet(p), self.region(p))
    }

    /// [`Field::grad`] and [`Field::region`] at one point, with their bits (the fallback scan
    /// asks both at every hit).
    fn grad_region(&self, p: DVec3) -> ((f64, DVec3), u64) {
        (self.grad(p), self.region(p))
    }

    /// Whether [`Field::region`] is meaningful (the field knows its CSG structure). When it is,
    /// a region that never changes means the surface has no creases at all.
    fn has_regions(&self) -> bool {
        false
    }

    /// Whether the surface can have creases at all (false for a field that knows it is smooth,
    /// e.g. a pure blend), so feature-line search can be skipped.
    fn has_creases(&self) -> bool {
        true
    }

    /// An upper bound of `|∇f|` over the box `b` (a Lipschitz constant there), or infinity
    /// when the field cannot bound it. Ray marching steps `|f − iso| / L` with it and so never
    /// steps over a part of the surface, however thin (sphere tracing, generalised).
    fn lipschitz(&self, _b: &Aabb) -> f64 {
        f64::INFINITY
    }

    /// [`Field::lipschitz`] where the caller only uses a bound up to `cap`: the exact bound
    /// when it is at most `cap`, otherwise the exact bound or infinity. A ray march that cannot
    /// stride with a bound over `cap` asks this, and a large blend stops summing its children's
    /// slopes once their sum passes it.
    fn lipschitz_capped(&self, b: &Aabb, _cap: f64) -> f64 {
        self.lipschitz(b)
    }

    /// Bounds `(lo, hi)` of `f` over the segment from `a` to `b`: `lo ≤ f(x) ≤ hi` at every
    /// point `x` of it. A ray march skips a stretch whose bounds keep `f` on one side of the
    /// iso-value, however close it passes to the surface. The default is the value at the
    /// midpoint widened by the Lipschitz bound over the segment's box (unbounded without one).
    fn range_on_segment(&self, a: DVec3, b: DVec3) -> (f64, f64) {
        lipschitz_range(self.value(0.5 * (a + b)), self.lipschitz(&Aabb::of_points([a, b])), 0.5 * a.distance(b))
    }
    /// [`Field::range_on_segment`] where the caller only asks whether `hi < cap`: exact when
    /// `hi ≤ cap`, otherwise `hi` may be infinity (a large blend stops summing once past it).
    fn range_on_segment_capped(&self, a: DVec3, b: DVec3, _cap: f64) -> (f64, f64) {
        self.range_on_segment(a, b)
    }
    /// A lower bound of the field over the segment from `a` to `b`, where the caller only asks
    /// whether it exceeds `cap`: a large blend may stop summing once past it (returning a value
    /// above `cap`). Default: [`Field::range_on_segment`]'s lower bound.
    fn lower_on_segment_capped(&self, a: DVec3, b: DVec3, _cap: f64) -> f64 {
        self.range_on_segment(a, b).0
    }
    /// Whether [`Field::range_on_segment`] is tighter than its Lipschitz default (a model
    /// that bounds each primitive over a segment exactly), so ray marching should use it.
    fn has_ranges(&self) -> bool {
        false
    }
    /// Whether [`Field::range_on_segment`] bounds the field tightly enough for short
    /// stretches near the surface to be cleared by halving them (the ground truth's search for
    /// sheets thinner than the march step): a model of primitives and operators, not one
    /// whose bounds widen a value by a Lipschitz bound (warps, SDF primitives, the default).
    fn tight_ranges(&self) -> bool {
        false
    }
    /// Prepare `list` for bounds and samples along the ray `o + t·d`, `t ∈ [t0, t1]`
    /// ([`RayList`]); false where the field has no use for it (the default), and then the
    /// `_along` methods below fall back to [`Field::range_on_segment_capped`] and
    /// [`Field::values`].
    fn ray_list(&self, _o: DVec3, _d: DVec3, _t0: f64, _t1: f64, _list: &mut RayList) -> bool {
        false
    }
    /// [`Field::range_on_segment_capped`] over the stretch `[ta, tb]` of the ray `list` was
    /// prepared for (within its `[t0, t1]`), with the same bounds up to rounding.
    fn range_along(&self, list: &RayList, ta: f64, tb: f64, cap: f64) -> (f64, f64) {
        self.range_on_segment_capped(list.at(ta), list.at(tb), cap)
    }
    /// [`Field::values`] at points of the ray `list` was prepared for, whose parameters lie in
    /// `span`: the same bits.
    fn values_along(&self, _list: &RayList, _span: (f64, f64), xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
        self.values(xs, ys, zs, out)
    }
    /// Values at points given as structure-of-arrays; `out.len() == xs.len()`.
    fn values(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
        for i in 0..out.len() {
            out[i] = self.value(DVec3::new(xs[i], ys[i], zs[i]));
        }
    }
    /// Jets at points given as structure-of-arrays; `out.len() == xs.len()`.
    fn jets(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [Jet]) {
        for i in 0..out.len() {
            out[i] = self.jet(DVec3::new(xs[i], ys[i], zs[i]));
        }
    }

    /// `f(p)` and its exact gradient: the first-order part of [`Field::jet`], with the same
    /// bits (`jet(p).v`, `jet(p).grad()`). Override where it can be had without the Hessian.
    fn grad(&self, p: DVec3) -> (f64, DVec3) {
        let j = self.jet(p);
        (j.v, j.grad())
    }
    /// Values and gradients at points given as structure-of-arrays, `vals.len() == grads.len()
    /// == xs.len()`: the first-order part of [`Field::jets`], with its bits. The default goes
    /// through `jets` in chunks of [`LANES`], so a field's batch path is kept.
    fn grads(&self, xs: &[f64], ys: &[f64], zs: &[f64], vals: &mut [f64], grads: &mut [DVec3]) {
        debug_assert!(vals.len() == grads.len() && vals.len() <= xs.len());
        let mut tmp = [Jet::default(); LANES];
        for (c, (v, g)) in vals.chunks_mut(LANES).zip(grads.chunks_mut(LANES)).enumerate() {
            let (o, n) = (c * LANES, v.len());
            self.jets(&xs[o..o + n], &ys[o..o + n], &zs[o..o + n], &mut tmp[..n]);
            for l in 0..n {
                v[l] = tmp[l].v;
                g[l] = tmp[l].grad();
            }
        }
    }
}

/// Smart pointers to fields are fields (forwarding every method, batch paths included).
macro_rules! forward_field {
    ($($ptr:ty),*) => {$(
        impl<F: Field + ?Sized> Field for $ptr {
            fn value(&self, p: DVec3) -> f64 {
                (**self).value(p)
            }
            fn jet(&self, p: DVec3) -> Jet {
                (**self).jet(p)
            }
            fn bounds(&self) -> Aabb {
                (**self).bounds()
            }
            fn iso(&self) -> f64 {
                (**self).iso()
            }
            fn inside(&self) -> Inside {
                (**self).inside()
            }
            fn region(&self, p: DVec3) -> u64 {
                (**self).region(p)
            }
            fn jet_region(&self, p: DVec3) -> (Jet, u64) {
                (**self).jet_region(p)
            }
            fn grad_region(&self, p: DVec3) -> ((f64, DVec3), u64) {
                (**self).grad_region(p)
            }
            fn has_regions(&self) -> bool {
                (**self).has_regions()
            }
            fn has_creases(&self) -> bool {
                (**self).has_creases()
            }
            fn lipschitz(&self, b: &Aabb) -> f64 {
                (**self).lipschitz(b)
            }
            fn lipschitz_capped(&self, b: &Aabb, cap: f64) -> f64 {
                (**self).lipschitz_capped(b, cap)
            }
            fn range_on_segment(&self, a: DVec3, b: DVec3) -> (f64, f64) {
                (**self).range_on_segment(a, b)
            }
            fn range_on_segment_capped(&self, a: DVec3, b: DVec3, cap: f64) -> (f64, f64) {
                (**self).range_on_segment_capped(a, b, cap)
            }
            fn has_ranges(&self) -> bool {
                (**self).has_ranges()
            }
            fn tight_ranges(&self) -> bool {
                (**self).tight_ranges()
            }
            fn lower_on_segment_capped(&self, a: DVec3, b: DVec3, cap: f64) -> f64 {
                (**self).lower_on_segment_capped(a, b, cap)
            }
            fn values(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
                (**self).values(xs, ys, zs, out)
            }
            fn ray_list(&self, o: DVec3, d: DVec3, t0: f64, t1: f64, list: &mut RayList) -> bool {
                (**self).ray_list(o, d, t0, t1, list)
            }
            fn range_along(&self, list: &RayList, ta: f64, tb: f64, cap: f64) -> (f64, f64) {
                (**self).range_along(list, ta, tb, cap)
            }
            fn values_along(&self, list: &RayList, span: (f64, f64), xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
                (**self).values_along(list, span, xs, ys, zs, out)
            }
            fn jets(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [Jet]) {
                (**self).jets(xs, ys, zs, out)
            }
            fn grad(&self, p: DVec3) -> (f64, DVec3) {
                (**self).grad(p)
            }
            fn grads(&self, xs: &[f64], ys: &[f64], zs: &[f64], vals: &mut [f64], grads: &mut [DVec3]) {
                (**self).grads(xs, ys, zs, vals, grads)
            }
        }
    )*};
}
forward_field!(Box<F>, std::sync::Arc<F>);

/// The oriented view of a field: `φ = σ(f − iso)`, negative inside, gradient outward.
///
/// This is the single owner of the orientation convention. Everything in the pipeline is
/// written with `φ`, its gradient `∇φ` (pointing out of the solid) and the outward normal.
#[derive(Clone, Copy)]
pub struct Surface<'a> {
    field: &'a dyn Field,
    sign: f64,
    iso: f64,
    /// Proven cells over the bounds, for rays ([`crate::occupancy`]); `None` unless given.
    occupancy: Option<&'a crate::occupancy::Occupancy>,
}

/// `φ`, `∇φ` and `Hφ` at one point of a [`Surface`].
#[derive(Clone, Copy, Debug)]
pub struct Local {
    /// Oriented value `φ` (negative inside).
    pub phi: f64,
    /// Outward-pointing gradient `∇φ`.
    pub grad: DVec3,
    /// Hessian of `φ`.
    pub hess: DMat3,
}

/// The outward unit normal of an outward gradient `g`, or `None` where it vanishes (or is not
/// finite): the one rule every normal in the pipeline is taken by, so a normal from any
/// gradient of the same point has the same bits.
#[inline]
pub fn unit_normal(g: DVec3) -> Option<DVec3> {
    let l = g.length();
    (l > 1e-300 && l.is_finite()).then(|| g / l)
}

impl Local {
    /// The outward unit normal, or `None` where the gradient vanishes.
    pub fn normal(&self) -> Option<DVec3> {
        unit_normal(self.grad)
    }
}

impl<'a> Surface<'a> {
    /// The oriented view of `field`.
    pub fn new(field: &'a dyn Field) -> Surface<'a> {
        let sign = match field.inside() {
            Inside::Above => -1.0,
            Inside::Below => 1.0,
        };
        Surface { field, sign, iso: field.iso(), occupancy: None }
    }
    /// This surface with the proven cells `occ` (built for it by
    /// [`crate::Occupancy::build`]), which ray marching then walks by.
    pub fn with_occupancy(self, occ: Option<&'a crate::occupancy::Occupancy>) -> Surface<'a> {
        Surface { occupancy: occ, ..self }
    }
    /// The proven cells rays walk by, if given ([`Surface::with_occupancy`]).
    pub fn occupancy(&self) -> Option<&'a crate::occupancy::Occupancy> {
        self.occupancy
    }
    /// The underlying field.
    pub fn field(&self) -> &'a dyn Field {
        self.field
    }
    /// `φ(p)`: negative inside, zero on the surface.
    #[inline]
    pub fn phi(&self, p: DVec3) -> f64 {
        self.sign * (self.field.value(p) - self.iso)
    }
    /// True when `p` is strictly inside the solid.
    #[inline]
    pub fn is_inside(&self, p: DVec3) -> bool {
        self.phi(p) < 0.0
    }
    /// `φ`, `∇φ`, `Hφ` at `p`.
    #[inline]
    pub fn local(&self, p: DVec3) -> Local {
        self.oriented_jet(self.field.jet(p))
    }
    /// A jet of `f` as `φ`, `∇φ`, `Hφ`.
    #[inline]
    fn oriented_jet(&self, j: Jet) -> Local {
        Local { phi: self.sign * (j.v - self.iso), grad: self.sign * j.grad(), hess: self.sign * j.hess() }
    }
    /// [`Surface::local`] and [`Surface::region`] at `p`, with their bits, from one
    /// evaluation where the field allows ([`Field::jet_region`]).
    #[inline]
    pub fn local_region(&self, p: DVec3) -> (Local, u64) {
        let (j, r) = self.field.jet_region(p);
        (self.oriented_jet(j), r)
    }
    /// `φ` and `∇φ` at `p` without the Hessian: the same bits as `local(p).phi` and
    /// `local(p).grad`, through [`Field::grad`].
    #[inline]
    pub fn grad_local(&self, p: DVec3) -> (f64, DVec3) {
        self.oriented_grad(self.field.grad(p))
    }
    /// `f` and `∇f` as `φ` and `∇φ`.
    #[inline]
    fn oriented_grad(&self, (v, g): (f64, DVec3)) -> (f64, DVec3) {
        (self.sign * (v - self.iso), self.sign * g)
    }
    /// [`Surface::grad_local`] and [`Surface::region`] at `p`, with their bits, from one
    /// evaluation where the field allows ([`Field::grad_region`]).
    #[inline]
    pub fn grad_local_region(&self, p: DVec3) -> ((f64, DVec3), u64) {
        let (g, r) = self.field.grad_region(p);
        (self.oriented_grad(g), r)
    }
    /// `φ` and `∇φ` at many points (structure-of-arrays), through the field's batch path
    /// [`Field::grads`]; `phis.len() == grads.len() == xs.len()`.
    pub fn grad_locals(&self, xs: &[f64], ys: &[f64], zs: &[f64], phis: &mut [f64], grads: &mut [DVec3]) {
        self.field.grads(xs, ys, zs, phis, grads);
        for (v, g) in phis.iter_mut().zip(grads.iter_mut()) {
            *v = self.sign * (*v - self.iso);
            *g = self.sign * *g;
        }
    }
    /// `φ` at many points (structure-of-arrays), through the field's batch path.
    pub fn phis(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
        self.field.values(xs, ys, zs, out);
        for v in out.iter_mut() {
            *v = self.sign * (*v - self.iso);
        }
    }
    /// Bounds `(lo, hi)` of `φ` over the segment from `a` to `b` ([`Field::range_on_segment`]),
    /// widened by a relative 1e-9 so that rounding in the field's own sums (in another order
    /// than the bounds') cannot put a value outside them.
    pub fn phi_range(&self, a: DVec3, b: DVec3) -> (f64, f64) {
        self.oriented_range(self.field.range_on_segment(a, b))
    }
    /// [`Surface::phi_range`] from bounds of `f`.
    fn oriented_range(&self, (lo, hi): (f64, f64)) -> (f64, f64) {
        let (lo, hi) = if self.sign > 0.0 { (lo - self.iso, hi - self.iso) } else { (self.iso - hi, self.iso - lo) };
        let m = 1e-9 * (lo.abs().max(hi.abs()) + self.iso.abs());
        (lo - m, hi + m)
    }
    /// Whether `φ > 0` (outside) at every point of the segment from `a` to `b`, by
    /// [`Field::range_on_segment_capped`] with the margin of [`Surface::phi_range`]. Where the
    /// solid is the field above its iso-value (BlobTrees), only the upper bound is asked for,
    /// capped at the iso-value.
    pub fn clear_outside(&self, a: DVec3, b: DVec3) -> bool {
        self.clear_by(|cap| self.field.range_on_segment_capped(a, b, cap))
    }
    /// [`Surface::clear_outside`] given the field's capped segment bounds.
    fn clear_by(&self, range: impl Fn(f64) -> (f64, f64)) -> bool {
        let m = 1e-9;
        if self.sign < 0.0 {
            let cap = self.iso - m * (self.iso.abs() + 1e-300);
            let (_, hi) = range(cap);
            hi + m * hi.abs() < cap
        } else {
            self.oriented_range(range(f64::INFINITY)).0 > 0.0
        }
    }
    /// Prepare `list` for the ray `o + t·d`, `t ∈ [t0, t1]` ([`Field::ray_list`]); false when
    /// the field does without (the `_along` methods then query it point by point).
    pub fn ray_list(&self, o: DVec3, d: DVec3, t0: f64, t1: f64, list: &mut RayList) -> bool {
        list.reset(o, d);
        self.field.ray_list(o, d, t0, t1, list)
    }
    /// [`Surface::phi_range`] over the stretch `[ta, tb]` of `list`'s ray.
    pub fn phi_range_along(&self, list: &RayList, ta: f64, tb: f64) -> (f64, f64) {
        self.oriented_range(self.field.range_along(list, ta, tb, f64::INFINITY))
    }
    /// [`Surface::clear_outside`] over the stretch `[ta, tb]` of `list`'s ray.
    pub fn clear_outside_along(&self, list: &RayList, ta: f64, tb: f64) -> bool {
        self.clear_by(|cap| self.field.range_along(list, ta, tb, cap))
    }
    /// [`Surface::phis`] at points of `list`'s ray with parameters in `span`: the same bits.
    pub fn phis_along(&self, list: &RayList, span: (f64, f64), xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
        self.field.values_along(list, span, xs, ys, zs, out);
        for v in out.iter_mut() {
            *v = self.sign * (*v - self.iso);
        }
    }
    /// Whether `φ < 0` (inside) at every point of the segment from `a` to `b`, proven by the
    /// field's bounds with a margin of `2e-9` of the iso-value, far above their rounding. Where
    /// the solid is the field above its iso-value (BlobTrees), only a lower bound of the field
    /// is asked for ([`Field::lower_on_segment_capped`]).
    pub fn inside_segment(&self, a: DVec3, b: DVec3) -> bool {
        if self.sign > 0.0 {
            return self.phi_range(a, b).1 < 0.0;
        }
        let cap = self.iso + 2e-9 * self.iso.abs();
        self.field.lower_on_segment_capped(a, b, cap) > cap
    }
    /// Whether [`Surface::phi_range`] beats Lipschitz strides ([`Field::has_ranges`]).
    pub fn has_ranges(&self) -> bool {
        self.field.has_ranges()
    }
    /// Whether [`Surface::phi_range`] is tight near the surface ([`Field::tight_ranges`]).
    pub fn tight_ranges(&self) -> bool {
        self.field.tight_ranges()
    }
    /// A bound of `|∇φ|` over `b` (see [`Field::lipschitz`]).
    pub fn lipschitz(&self, b: &Aabb) -> f64 {
        self.field.lipschitz(b)
    }
    /// [`Field::lipschitz_capped`].
    pub fn lipschitz_capped(&self, b: &Aabb, cap: f64) -> f64 {
        self.field.lipschitz_capped(b, cap)
    }
    /// Whether the surface can have creases (see [`Field::has_creases`]).
    pub fn has_creases(&self) -> bool {
        self.field.has_creases()
    }
    /// Whether the field reports CSG regions (see [`Field::has_regions`]).
    pub fn has_regions(&self) -> bool {
        self.field.has_regions()
    }
    /// The CSG region of `p` (see [`Field::region`]).
    pub fn region(&self, p: DVec3) -> u64 {
        self.field.region(p)
    }
    /// The box outside which nothing is inside.
    pub fn bounds(&self) -> Aabb {
        self.field.bounds()
    }

    /// Newton projection onto `φ = 0`: `x ← x − φ ∇φ / |∇φ|²`, at most `max_iter` steps, each
    /// step capped at `max_step`. Returns the point and whether `|φ|/|∇φ| < tol` was reached.
    pub fn project(&self, x: DVec3, tol: f64, max_iter: usize, max_step: f64) -> (DVec3, bool) {
        let (x, done) = self.newton(x, tol, max_iter, max_step);
        if let Some(ok) = done {
            return (x, ok);
        }
        let (phi, grad) = self.grad_local(x);
        let ok = phi.abs() / grad.length().max(1e-300) < tol;
        (x, ok)
    }

    /// The Newton steps of [`Surface::project`] without its final check: the point, and
    /// `Some(true)` if a step fell below `tol`, `Some(false)` if the gradient vanished, `None`
    /// if the steps ran out (where `project` tests `|φ|/|∇φ|` once more). Particle relaxation
    /// keeps the point either way and saves that gradient per particle per frame.
    pub fn newton(&self, x: DVec3, tol: f64, max_iter: usize, max_step: f64) -> (DVec3, Option<bool>) {
        let (x, done, _) = self.newton_last(x, tol, max_iter, max_step);
        (x, done)
    }

    /// [`Surface::newton`], also returning the last step taken: its length (before the cap)
    /// and the gradient it was computed from (`None` if no step was taken). Particle
    /// relaxation keeps that gradient for the next frame's step.
    pub fn newton_last(
        &self,
        mut x: DVec3,
        tol: f64,
        max_iter: usize,
        max_step: f64,
    ) -> (DVec3, Option<bool>, Option<(f64, DVec3)>) {
        let mut last = None;
        for _ in 0..max_iter {
            // First order only: the step needs no Hessian (same bits as `local`).
            let (phi, grad) = self.grad_local(x);
            let g2 = grad.length_squared();
            if !(g2 > 1e-300) || !g2.is_finite() {
                return (x, Some(false), last);
            }
            let mut d = -phi / g2 * grad;
            let dl = d.length();
            if dl > max_step {
                d *= max_step / dl;
            }
            x += d;
            last = Some((dl, grad));
            if dl < tol {
                return (x, Some(true), last);
            }
        }
        (x, None, last)
    }

    /// The outward unit normal at `p`, or `None` where the gradient vanishes: the same bits as
    /// `local(p).normal()`, through [`Field::grad`] (no Hessian).
    #[inline]
    pub fn normal(&self, p: DVec3) -> Option<DVec3> {
        unit_normal(self.grad_local(p).1)
    }
}
