//! Model trees: BlobTree skeletal implicits ([F05] §2) and signed distance fields.
//!
//! One [`Node`] tree type serves both families; the [`Family`] of the [`Model`] fixes what the
//! operators mean (a BlobTree union is `max`, an SDF union is `min`) and which side is inside.
//! Every node is evaluated generically over [`Num`], so the same code yields values (`f64`),
//! exact value–gradient jets ([`Jet1`], for [`Field::grad`]) or value–gradient–Hessian jets
//! ([`Jet`]); warps and affine transforms compose by the chain rule for free. Since the three
//! run the same code, `grad` returns exactly the bits of `jet`'s value and gradient (tested).
//!
//! BlobTree conventions: each skeletal primitive has a radius of influence R and a falloff that
//! is 1 on the skeleton and 0 from distance R on; the default Wyvill falloff is
//! `(1 − d²/R²)³`; the default iso-value is 0.5. Blends of many children (and BlobTree unions
//! and Ricci blends) keep a [`Bvh`] over the children's supports.
//!
//! Bounds are exact boxes of the support for primitives, transforms, twists and tapers; the bend
//! warp's box is estimated by mapping samples of its child's box (documented on [`Warp::Bend`]).

use crate::bvh::{Bvh, WyvillPrim};
use crate::field::{Aabb, Field, Inside, RayList, LANES};
use crate::jet::{affine_c, dot_c, len2, sub_c, Jet, Jet1, Num, P3};
use glam::{DMat3, DVec3};

/// Which family a model belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// BlobTree: fields in `[0, ∞)`, large inside, iso 0.5 by default.
    Blob,
    /// Signed distance: negative inside, iso 0.
    Sdf,
}

/// Falloff of a skeletal primitive as a function of `s = d²/R²`, 1 at 0 and 0 from 1 on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Falloff {
    /// Wyvill `(1 − s)³`.
    #[default]
    Wyvill,
    /// Wyvill–McPheeters soft objects `1 − 4/9 s³ + 17/9 s² − 22/9 s`.
    Soft,
}

/// The skeleton of a BlobTree primitive.
#[derive(Clone, Debug, PartialEq)]
pub enum Skeleton {
    /// A point.
    Point(DVec3),
    /// An anisotropic point: distance measured in coordinates divided by `scale`.
    Ellipsoid {
        /// Centre.
        center: DVec3,
        /// Per-axis scale (the influence radius along axis i is `R·scale_i`).
        scale: DVec3,
    },
    /// A line segment.
    Segment(DVec3, DVec3),
    /// A circle (ring) of `radius` around `center` in the plane normal to `normal`.
    Ring {
        /// Centre.
        center: DVec3,
        /// Unit normal of the circle's plane.
        normal: DVec3,
        /// Circle radius.
        radius: f64,
    },
    /// A filled disc.
    Disc {
        /// Centre.
        center: DVec3,
        /// Unit normal of the disc's plane.
        normal: DVec3,
        /// Disc radius.
        radius: f64,
    },
}

/// A BlobTree skeletal primitive.
#[derive(Clone, Debug, PartialEq)]
pub struct BlobPrim {
    /// The skeleton.
    pub skeleton: Skeleton,
    /// Radius of influence R.
    pub radius: f64,
    /// Field value on the skeleton (1 by default).
    pub strength: f64,
    /// Falloff shape.
    pub falloff: Falloff,
}

/// An SDF primitive (exact or near-exact distances, negative inside).
#[derive(Clone, Debug, PartialEq)]
pub enum SdfPrim {
    /// Sphere.
    Sphere {
        /// Centre.
        center: DVec3,
        /// Radius.
        radius: f64,
    },
    /// Axis-aligned box, optionally with rounded edges (`round` > 0).
    Box {
        /// Centre.
        center: DVec3,
        /// Half extents (of the outer shape, rounding included).
        half: DVec3,
        /// Edge rounding radius.
        round: f64,
    },
    /// Torus around the y axis.
    Torus {
        /// Centre.
        center: DVec3,
        /// Major radius.
        major: f64,
        /// Tube radius.
        minor: f64,
    },
    /// Capsule: all points within `radius` of the segment.
    Capsule {
        /// One end.
        a: DVec3,
        /// Other end.
        b: DVec3,
        /// Radius.
        radius: f64,
    },
    /// Capped cylinder along the y axis.
    Cylinder {
        /// Centre.
        center: DVec3,
        /// Radius.
        radius: f64,
        /// Half height.
        half_height: f64,
    },
    /// Half-space `n·p ≤ offset` (n unit).
    Plane {
        /// Outward unit normal.
        normal: DVec3,
        /// Offset along the normal.
        offset: f64,
    },
}

/// An n-ary operator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Op {
    /// BlobTree summation blend.
    Blend,
    /// Ricci blend `(Σ fᵢᵏ)^(1/k)`.
    Ricci(f64),
    /// Union (BlobTree `max`, SDF `min`).
    Union,
    /// Intersection (BlobTree `min`, SDF `max`).
    Intersection,
    /// The first child minus all others (BlobTree `min(a, 2·iso − b)`, SDF `max(a, −b)`).
    Difference,
    /// SDF smooth union with blend radius k (polynomial smooth minimum).
    SmoothUnion(f64),
    /// SDF smooth intersection with blend radius k.
    SmoothIntersection(f64),
    /// SDF smooth difference with blend radius k.
    SmoothDifference(f64),
}

/// A space warp of its child, in the child's local frame (axis z for twist and taper).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Warp {
    /// Rotate about z by `rate·z` radians.
    Twist {
        /// Radians per unit of z.
        rate: f64,
    },
    /// Scale x and y by `1 + rate·z` (kept ≥ 0.05).
    Taper {
        /// Scale change per unit of z.
        rate: f64,
    },
    /// Bend the x axis into a circle of radius `1/rate` in the x–y plane (Barr 1984).
    ///
    /// The bounds of a bend are estimated from 9×9 samples per face of the child's box,
    /// grown by 5 %: the only bound in this module that is not exact.
    Bend {
        /// Curvature of the bent x axis (1/radius); its sign picks the side.
        rate: f64,
    },
}

/// A model tree node.
#[derive(Clone, Debug)]
pub enum Node {
    /// BlobTree primitive.
    Blob(BlobPrim),
    /// SDF primitive.
    Sdf(SdfPrim),
    /// Operator over children, with their boxes and (for many children) a BVH.
    Op {
        /// The operator.
        op: Op,
        /// Children.
        kids: Vec<Node>,
        /// Children's bounds.
        boxes: Vec<Aabb>,
        /// BVH over `boxes` where culling is exact (BlobTree blend, union, Ricci).
        bvh: Option<Bvh>,
    },
    /// A warped child.
    Warp(Warp, Box<Node>),
    /// An affinely transformed child: the child is evaluated at `inv·p + inv_t`.
    Transform {
        /// World-from-local matrix.
        fwd: DMat3,
        /// World-from-local offset.
        t: DVec3,
        /// Local-from-world matrix.
        inv: DMat3,
        /// Local-from-world offset.
        inv_t: DVec3,
        /// The child.
        child: Box<Node>,
    },
}

/// A root blend of at least this many non-negative primitives marches rays by ranges
/// ([`Field::has_ranges`]).
const RANGE_MIN_KIDS: usize = 256;

/// Operators with at least this many children get a BVH.
const BVH_MIN_KIDS: usize = 6;

impl Node {
    /// An operator node (builds the BVH when it pays and is exact for the family).
    pub fn op(op: Op, kids: Vec<Node>, family: Family) -> Node {
        let boxes: Vec<Aabb> = kids.iter().map(|k| k.bounds()).collect();
        let cullable = family == Family::Blob && matches!(op, Op::Blend | Op::Union | Op::Ricci(_));
        let bvh = (cullable && kids.len() >= BVH_MIN_KIDS).then(|| {
            let mut b = Bvh::build(&boxes);
            b.attach_blobs(&kids);
            b
        });
        Node::Op { op, kids, boxes, bvh }
    }

    /// An affine transform `p_world = m·p_local + t` of `child`; `None` if `m` is singular.
    pub fn transform(m: DMat3, t: DVec3, child: Node) -> Option<Node> {
        let det = m.determinant();
        if !(det.abs() > 1e-300) || !det.is_finite() {
            return None;
        }
        let inv = m.inverse();
        Some(Node::Transform { fwd: m, t, inv, inv_t: -(inv * t), child: Box::new(child) })
    }

    /// Number of nodes in this subtree (primitives, operators, warps and transforms).
    pub fn count(&self) -> usize {
        match self {
            Node::Blob(_) | Node::Sdf(_) => 1,
            Node::Op { kids, .. } => 1 + kids.iter().map(Node::count).sum::<usize>(),
            Node::Warp(_, c) | Node::Transform { child: c, .. } => 1 + c.count(),
        }
    }

    /// Number of primitives in this subtree.
    pub fn primitives(&self) -> usize {
        match self {
            Node::Blob(_) | Node::Sdf(_) => 1,
            Node::Op { kids, .. } => kids.iter().map(Node::primitives).sum(),
            Node::Warp(_, c) | Node::Transform { child: c, .. } => c.primitives(),
        }
    }

    /// A box outside which the subtree is not inside the solid.
    pub fn bounds(&self) -> Aabb {
        match self {
            Node::Blob(p) => p.bounds(),
            Node::Sdf(p) => p.bounds(),
            Node::Op { op, boxes, .. } => {
                let grow = match op {
                    Op::SmoothUnion(k) | Op::SmoothIntersection(k) | Op::SmoothDifference(k) => 0.25 * k.abs(),
                    _ => 0.0,
                };
                let b = match op {
                    Op::Blend | Op::Ricci(_) | Op::Union | Op::SmoothUnion(_) => {
                        boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(b))
                    }
                    Op::Intersection | Op::SmoothIntersection(_) => boxes.iter().fold(Aabb::ALL, |a, b| a.intersect(b)),
                    Op::Difference | Op::SmoothDifference(_) => boxes.first().copied().unwrap_or(Aabb::EMPTY),
                };
                if b.is_empty() {
                    b
                } else {
                    b.expand(grow)
                }
            }
            Node::Warp(w, c) => warp_bounds(*w, &c.bounds()),
            Node::Transform { fwd, t, child, .. } => {
                let b = child.bounds();
                if b.is_empty() || !b.is_finite() {
                    return if b.is_empty() { b } else { Aabb::ALL };
                }
                Aabb::of_points(b.corners().map(|c| *fwd * c + *t))
            }
        }
    }

    /// Evaluate at one point.
    pub fn eval<T: Lanes>(&self, family: Family, iso: f64, p: P3<T>) -> T {
        self.eval_c(family, iso, &p, T::is_coords(&p))
    }

    /// [`Node::eval`] with `coords` = [`Lanes::is_coords`]`(p)` known: operators hand their
    /// point on unchanged, so only warps and transforms test it again (on jets the test is 27
    /// comparisons, and the train's CSG tree made it at every node of a walk's jets). The point
    /// goes by reference: three jets are 240 bytes, copied at every level of the tree when
    /// passed by value (5 % of a jet's instructions on the train).
    fn eval_c<T: Lanes>(&self, family: Family, iso: f64, p: &P3<T>, coords: bool) -> T {
        match self {
            Node::Blob(prim) => prim.eval_at(p, coords),
            Node::Sdf(prim) => prim.eval(p),
            Node::Op { op, kids, boxes, bvh } => {
                let mut acc = Acc::new(*op, family, iso);
                match bvh {
                    Some(bvh) => {
                        let pv = DVec3::new(p[0].val(), p[1].val(), p[2].val());
                        if *op == Op::Blend && family == Family::Blob && coords {
                            if let Some(v) = blend_grid(bvh, kids, family, iso, p, pv) {
                                return v;
                            }
                        }
                        // A primitive child's copy by leaf position is the same computation as
                        // `kids[i].eval`, read from memory laid out in visiting order.
                        bvh.query_point_at(pv, |k, i| {
                            acc.push(match bvh.blob_at(k) {
                                Some(b) => b.eval_at(p, coords),
                                None => kids[i].eval_c(family, iso, p, coords),
                            })
                        });
                    }
                    None => {
                        for (k, b) in kids.iter().zip(boxes) {
                            // A BlobTree child is exactly 0 outside its support box.
                            if family == Family::Blob && !b.contains(pval(p)) {
                                acc.push(T::cst(0.0));
                            } else {
                                acc.push(k.eval_c(family, iso, p, coords));
                            }
                        }
                    }
                }
                acc.finish()
            }
            Node::Warp(w, c) => c.eval(family, iso, warp_point(*w, p)),
            Node::Transform { inv, inv_t, child, .. } => child.eval(family, iso, affine_c(p, inv, *inv_t)),
        }
    }

    /// Evaluate at up to [`LANES`] points at once; operators with a BVH query it once for the
    /// whole chunk's box.
    pub fn eval_chunk<T: Lanes>(&self, family: Family, iso: f64, pts: &[P3<T>], out: &mut [T]) {
        debug_assert!(pts.len() <= LANES && out.len() == pts.len());
        match self {
            Node::Blob(b) => T::blob_lanes(b, pts, out, pts.iter().all(T::is_coords)),
            Node::Sdf(_) => {
                for (o, p) in out.iter_mut().zip(pts) {
                    *o = self.eval(family, iso, *p);
                }
            }
            Node::Op { op, kids, bvh, boxes } => {
                let n = pts.len();
                let mut acc = LaneAcc::new(*op, family, iso);
                let mut tmp = [T::cst(0.0); LANES];
                match bvh {
                    Some(bvh) => {
                        // The children whose box holds at least one of the points, in tree order.
                        let mut pv = [DVec3::ZERO; LANES];
                        pv.iter_mut().zip(pts).for_each(|(v, p)| *v = pval(p));
                        let coords = pts.iter().all(T::is_coords);
                        bvh.query_points_at(&pv[..n], |k, i| {
                            match bvh.blob_at(k) {
                                Some(b) => T::blob_lanes(b, pts, &mut tmp[..n], coords),
                                None => kids[i].eval_chunk(family, iso, pts, &mut tmp[..n]),
                            }
                            acc.push(&tmp[..n]);
                        });
                    }
                    None => {
                        for (k, b) in kids.iter().zip(boxes) {
                            // A BlobTree child is exactly 0 outside its support box, as in
                            // [`Node::eval_c`]: a chunk none of whose points is in the box
                            // skips it (the train's windows, six a car body, were evaluated at
                            // every sample of every ray that came near the car).
                            if family == Family::Blob && !pts.iter().any(|p| b.contains(pval(p))) {
                                tmp[..n].fill(T::cst(0.0));
                            } else {
                                k.eval_chunk(family, iso, pts, &mut tmp[..n]);
                            }
                            acc.push(&tmp[..n]);
                        }
                    }
                }
                acc.finish(out);
            }
            Node::Warp(w, c) => {
                let mut q = [[T::cst(0.0); 3]; LANES];
                for (qi, p) in q.iter_mut().zip(pts) {
                    *qi = warp_point(*w, p);
                }
                c.eval_chunk(family, iso, &q[..pts.len()], out);
            }
            Node::Transform { inv, inv_t, child, .. } => {
                let mut q = [[T::cst(0.0); 3]; LANES];
                for (qi, p) in q.iter_mut().zip(pts) {
                    *qi = affine_c(p, inv, *inv_t);
                }
                child.eval_chunk(family, iso, &q[..pts.len()], out);
            }
        }
    }
}

/// A segment for [`Node::range_seg`], with its box.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Seg {
    a: DVec3,
    b: DVec3,
    bx: Aabb,
    /// `1/(b − a)` per axis, for the slab test.
    inv: DVec3,
}

impl Seg {
    pub(crate) fn new(a: DVec3, b: DVec3) -> Seg {
        Seg { a, b, bx: Aabb::of_points([a, b]), inv: (b - a).recip() }
    }
    /// Whether the segment meets the box `q`: the boxes overlap, and the slab test. An axis the
    /// segment does not move along (infinite `inv`) is settled by the overlap already.
    #[inline]
    fn hits(&self, q: &Aabb) -> bool {
        if !self.bx.overlaps(q) {
            return false;
        }
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for ax in 0..3 {
            let iv = self.inv[ax];
            if iv.is_finite() {
                let (u, v) = ((q.min[ax] - self.a[ax]) * iv, (q.max[ax] - self.a[ax]) * iv);
                t0 = t0.max(u.min(v));
                t1 = t1.min(u.max(v));
            }
        }
        t0 <= t1
    }
    fn mid(&self) -> DVec3 {
        0.5 * (self.a + self.b)
    }
    fn half_len(&self) -> f64 {
        0.5 * self.a.distance(self.b)
    }
    /// The value at the midpoint widened by `l` times the half length (a Lipschitz range).
    fn lipschitz_range(&self, v: f64, l: f64) -> (f64, f64) {
        crate::field::lipschitz_range(v, l, self.half_len())
    }
}

/// Squared distance between the segments `p0p1` and `q0q1` (closest points by clamping the
/// parameters of the two lines' closest approach, each against the other).
fn segment_segment_d2(p0: DVec3, p1: DVec3, q0: DVec3, q1: DVec3) -> f64 {
    let (d1, d2, r) = (p1 - p0, q1 - q0, p0 - q0);
    let (a, e, f) = (d1.length_squared(), d2.length_squared(), d2.dot(r));
    let pt = |x: DVec3, a: DVec3, b: DVec3| segment_d2::<f64>(&x.to_array(), a, b);
    if a <= 1e-300 {
        return pt(p0, q0, q1);
    }
    if e <= 1e-300 {
        return pt(q0, p0, p1);
    }
    let (b, c) = (d1.dot(d2), d1.dot(r));
    let den = a * e - b * b;
    // Parallel (or nearly): the nearest pair includes an end of one of them.
    let s = if den > 1e-12 * a * e { ((b * f - c * e) / den).clamp(0.0, 1.0) } else { 0.0 };
    let mut t = (b * s + f) / e;
    let s = if t < 0.0 {
        t = 0.0;
        (-c / a).clamp(0.0, 1.0)
    } else if t > 1.0 {
        t = 1.0;
        ((b - c) / a).clamp(0.0, 1.0)
    } else {
        s
    };
    let d = (p0 + d1 * s) - (q0 + d2 * t);
    // The four end-to-segment distances bound it from above; the closest pair can only be
    // nearer, so take the least (guards the nearly-parallel branch).
    d.length_squared().min(pt(p0, q0, q1)).min(pt(p1, q0, q1)).min(pt(q0, p0, p1)).min(pt(q1, p0, p1))
}

/// Half the box of a circle of `radius` about the unit `normal`: along axis i,
/// radius·sqrt(1 − n_i²).
fn circle_half_extent(normal: DVec3, radius: f64) -> DVec3 {
    let e = (DVec3::ONE - normal * normal).max(DVec3::ZERO);
    DVec3::new(e.x.sqrt(), e.y.sqrt(), e.z.sqrt()) * radius
}

/// Squared distance from `p` to the segment `ab`.
#[inline(always)]
fn segment_d2<T: Num>(p: &P3<T>, a: DVec3, b: DVec3) -> T {
    let ab = b - a;
    let l2 = ab.length_squared();
    segment_d2_pre(p, a, ab, l2, 1.0 / l2)
}

/// [`segment_d2`] given `ab = b − a`, `l2 = |ab|²` and `inv_l2 = 1/l2` (the same operations).
#[inline(always)]
fn segment_d2_pre<T: Num>(p: &P3<T>, a: DVec3, ab: DVec3, l2: f64, inv_l2: f64) -> T {
    let q = sub_c(p, a);
    if l2 <= 0.0 {
        return len2(&q);
    }
    let t = (dot_c(&q, ab) * inv_l2).clamp(0.0, 1.0);
    let r = [q[0] - t * ab.x, q[1] - t * ab.y, q[2] - t * ab.z];
    len2(&r)
}

/// For jets at [`Lanes::is_coords`] points: the value of [`segment_d2`] by the same scalar
/// operations, with `r = q − t·ab` the offset from the nearest skeleton point, the gradient `2r`
/// and the Hessian `2(I − ab abᵀ/|ab|²)` inside the segment's span (`2I` beyond its ends,
/// where `t` is clamped): what the product rule gives, up to rounding, in a fraction of the work.
#[inline(always)]
fn segment_d2_coords(x: DVec3, a: DVec3, b: DVec3) -> (f64, [f64; 3], [f64; 6]) {
    let ab = b - a;
    let l2 = ab.length_squared();
    segment_d2_coords_pre(x, a, ab, l2, 1.0 / l2, 2.0 / l2)
}

/// [`segment_d2_coords`] given `ab = b − a`, `l2 = |ab|²`, `inv_l2 = 1/l2` and `two_l2 = 2/l2`
/// (the same operations).
#[inline(always)]
fn segment_d2_coords_pre(
    x: DVec3,
    a: DVec3,
    ab: DVec3,
    l2: f64,
    inv_l2: f64,
    two_l2: f64,
) -> (f64, [f64; 3], [f64; 6]) {
    let q = [x.x - a.x, x.y - a.y, x.z - a.z];
    let (r, span) = if l2 <= 0.0 {
        (q, false)
    } else {
        let t = (q[0] * ab.x + q[1] * ab.y + q[2] * ab.z) * inv_l2;
        let span = !(t < 0.0) && !(t > 1.0);
        let t = t.clamp(0.0, 1.0);
        ([q[0] - t * ab.x, q[1] - t * ab.y, q[2] - t * ab.z], span)
    };
    let v = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    let mut h = [2.0, 0.0, 0.0, 2.0, 0.0, 2.0];
    if span {
        let k = two_l2;
        let u = [ab.x, ab.y, ab.z];
        let mut i = 0;
        for m in 0..3 {
            for n in m..3 {
                h[i] -= k * u[m] * u[n];
                i += 1;
            }
        }
    }
    (v, r.map(|c| 2.0 * c), h)
}

/// The number types of the batch path ([`Node::eval_chunk`]): how a primitive is evaluated at
/// a chunk's points. Jets take the points one by one; `f64` has a straight-line kernel per
/// skeleton that the compiler turns into vector code.
pub trait Lanes: Num {
    /// Whether `p` is the point's own coordinates (each coordinate's gradient a unit vector,
    /// its Hessian zero), as at a tree's root or under nothing but blends and CSG.
    #[inline(always)]
    fn is_coords(_p: &P3<Self>) -> bool {
        true
    }
    /// `|p − c|²` for `p` that [`Lanes::is_coords`]. For jets it is built directly — value
    /// `|q|²`, gradient `2q`, Hessian `2I` — which is what the product rule gives, without
    /// three jet products and two jet sums per primitive: most of a primitive's jet cost.
    #[inline(always)]
    fn coords_d2(p: &P3<Self>, c: DVec3) -> Self {
        len2(&sub_c(p, c))
    }
    /// [`segment_d2`] for `p` that [`Lanes::is_coords`] (jets: [`segment_d2_coords`]).
    #[inline(always)]
    fn coords_segment_d2(p: &P3<Self>, a: DVec3, b: DVec3) -> Self {
        segment_d2(p, a, b)
    }
    /// [`Lanes::coords_segment_d2`] given `ab = b − a`, `l2 = |ab|²`, `1/l2` and `2/l2` (a grid
    /// blend's segment keeps them: [`WyvillPrim`]).
    #[inline(always)]
    fn coords_segment_d2_pre(p: &P3<Self>, a: DVec3, ab: DVec3, l2: f64, inv_l2: f64, _two_l2: f64) -> Self {
        segment_d2_pre(p, a, ab, l2, inv_l2)
    }
    /// `out[l] = b.eval(pts[l])` for every lane; `coords` when every point
    /// [`Lanes::is_coords`].
    #[inline(always)]
    fn blob_lanes(b: &BlobPrim, pts: &[P3<Self>], out: &mut [Self], coords: bool) {
        for (o, p) in out.iter_mut().zip(pts) {
            *o = b.eval_at(p, coords);
        }
    }
}

/// A blend's sum at `p` (which [`Lanes::is_coords`]) through its BVH's grid, in the order and
/// with the bits of [`Node::eval`]'s query: `None` without a grid or without point or segment
/// primitives of Wyvill falloff.
///
/// On the stalagmite a point is in some fifty boxes of the hundred its cell lists and in about
/// half of those supports, and which ones is a coin toss for branch prediction. So the cell's
/// children are first sifted by values alone — in box, and for a Wyvill point or segment in
/// support, with no branch — into a short list of at most [`SIFT`], and only those terms are
/// computed, in the cell's order. Against computing every listed Wyvill term and selecting it
/// (the loop before), at surface points of the stalagmite values took 11 %, gradients 30 % and
/// second-order jets 14 % less time (`blend_query` and `grad` benches), though more
/// instructions; whole single-threaded orbits of the stalagmite about 1 % less, of the
/// seashell the same.
///
/// The same bits as adding every child's term: the terms skipped are `−0` (outside the box, as
/// if never visited: the identity of addition) and, in the box outside the support, `+0` in the
/// value part (what `BlobPrim::falloff` returns there); gradients and Hessians start from `+0`
/// and add only `+0` there. A `+0` term can change a sum only by turning a `−0` into `+0`, and
/// once it has, no later term makes it `−0` again (in round-to-nearest only `−0 + −0` is `−0`,
/// and exact cancellation gives `+0`); so one `+0` added at the end, where any was skipped,
/// gives what the interleaved ones gave. Other children are evaluated where their box holds `p`.
#[inline(always)]
fn blend_grid<T: Lanes>(bvh: &Bvh, kids: &[Node], family: Family, iso: f64, p: &P3<T>, pv: DVec3) -> Option<T> {
    if !bvh.has_wyvill() {
        return None;
    }
    let cell = bvh.grid_cell(pv)?;
    let mut acc = T::cst(-0.0);
    let (mut any, mut skipped_pos) = (false, false);
    let mut live = [0u32; SIFT];
    for batch in cell.chunks(SIFT) {
        let mut n = 0;
        for &k in batch {
            let b = bvh.box_at(k as usize);
            let inside = (pv.cmpge(b.min) & pv.cmple(b.max)).all();
            any |= inside;
            let keep = match bvh.wyvill_at(k as usize) {
                Some(w) => {
                    // The value operations of the jet path ([`segment_d2_pre`], `len2(p − a)`),
                    // so the sift keeps a term exactly where the term is non-zero.
                    let p = [pv.x, pv.y, pv.z];
                    let d2 = if w.segment {
                        segment_d2_pre::<f64>(&p, w.a, w.ab, w.l2, w.inv_l2)
                    } else {
                        len2(&sub_c(&p, w.a))
                    };
                    let supp = d2 < w.r2;
                    skipped_pos |= inside & !supp;
                    inside & supp
                }
                None => inside,
            };
            live[n] = k;
            n += keep as usize;
        }
        for &k in &live[..n] {
            let k = k as usize;
            acc = acc
                + match (bvh.wyvill_at(k), bvh.blob_at(k)) {
                    (Some(w), _) => {
                        let d2 = if w.segment {
                            T::coords_segment_d2_pre(p, w.a, w.ab, w.l2, w.inv_l2, w.two_l2)
                        } else {
                            T::coords_d2(p, w.a)
                        };
                        wyvill_w(d2, w)
                    }
                    (None, Some(prim)) => prim.eval_at(p, true),
                    (None, None) => kids[bvh.order_at(k)].eval_c(family, iso, p, true),
                };
        }
    }
    Some(match (any, skipped_pos) {
        (false, _) => T::cst(0.0),
        (true, true) => acc + T::cst(0.0),
        (true, false) => acc,
    })
}

/// How many of a grid cell's children [`blend_grid`] sifts before computing the terms kept.
const SIFT: usize = 64;

/// Lists in `list` the children of `bvh` whose supports may meet the ray's stretch `[lo, hi]`,
/// each with the interval of ray parameters where it may: the tree's boxes are tested by the
/// interval `slab` gives a box (widened by the caller's margin), a leaf by its box's interval,
/// or, for a Wyvill point, by `chord`, the ray's chord through its support sphere
/// ([`sphere_chord`]).
///
/// Why the spheres: a box's interval reaches past its sphere towards the corners, and a ray
/// through a corner misses the sphere, so every chunk of samples there computed the point's
/// exact zeros. Listed by their spheres, the seashell's visibility rays list 37 % fewer
/// points, and a chunk of samples meets 35 % fewer (its orbit frames take 6 % fewer
/// instructions). A child listed for a stretch it misses adds exact zeros, as before; none that
/// meets one is left out, since the chord is widened far above rounding.
#[inline(always)]
fn list_ray(
    bvh: &Bvh,
    list: &mut RayList,
    (lo, hi): (f64, f64),
    slab: impl Fn(&Aabb) -> (f64, f64),
    chord: impl Fn(DVec3, f64) -> Option<(f64, f64)>,
) {
    bvh.query_leaves(
        |b| {
            let (a, c) = slab(b);
            a.max(lo) <= c.min(hi)
        },
        |k, b| {
            let Some((a, c)) = (match bvh.sphere_at(k) {
                Some((centre, r)) => chord(centre, r),
                None => Some(slab(b)),
            }) else {
                return;
            };
            if a.max(lo) <= c.min(hi) {
                list.ks.push(k as u32);
                list.tin.push(a);
                list.tout.push(c);
            }
        },
    );
}

/// What [`sphere_chord`] needs of a ray, once per ray: its origin and direction, `1/|d|²`,
/// `1/|d|`, the slack added to every radius and the margin added to every chord (in `t`).
struct ChordRay {
    o: DVec3,
    d: DVec3,
    inv_dd: f64,
    inv_len: f64,
    slack: f64,
    margin: f64,
}

impl ChordRay {
    /// `None` for a ray whose direction is zero or not finite (its points are listed as their
    /// boxes list them). `reach` bounds the coordinates of every support centre (the blend's
    /// bounds); `margin` is the caller's, far above the rounding of `o + d·t`.
    fn new(o: DVec3, d: DVec3, reach: f64, margin: f64) -> Option<ChordRay> {
        let dd = d.length_squared();
        let ok = dd > 0.0 && dd.is_finite() && o.is_finite() && reach.is_finite();
        // The closest approach to a centre `a` lies within `|o − a|` of `o`, so every number
        // the chord is made of is at most a few times `|o|∞ + reach` (plus the radius).
        ok.then(|| ChordRay {
            o,
            d,
            inv_dd: 1.0 / dd,
            inv_len: 1.0 / dd.sqrt(),
            slack: 1e-9 * (o.abs().max_element() + reach),
            margin,
        })
    }
}

/// The interval of ray parameters `t` at which `o + d·t` may lie within the support sphere of a
/// Wyvill point (centre `c`, radius `r`), widened far above rounding, or `None` where the ray
/// passes that far outside it.
///
/// Why it is safe: a sample is kept where its rounded `|p − c|²` is under the rounded `r²`,
/// which puts `p` within `r` of `c` up to a relative error near 1e-16 of the magnitudes
/// involved; the sphere is grown by 1e-9 of them and the chord by the caller's margin, so no
/// sample with a non-zero term falls outside the interval. The closest approach and its
/// distance carry rounding errors of the same small order.
#[inline(always)]
fn sphere_chord(ray: &ChordRay, c: DVec3, r: f64) -> Option<(f64, f64)> {
    let oc = ray.o - c;
    let t0 = -oc.dot(ray.d) * ray.inv_dd;
    let pc = oc + ray.d * t0;
    let grown = r + 1e-9 * r + ray.slack;
    let room = grown * grown - pc.length_squared();
    if !(room > 0.0) {
        return None;
    }
    let h = room.sqrt() * ray.inv_len * (1.0 + 1e-9) + ray.margin;
    Some((t0 - h, t0 + h))
}

/// The Wyvill falloff `(1 − d²/R²)³` times the strength `k`, applied to the jet of `d2` in one
/// chain-rule step, for `d2` inside the support (`BlobPrim::falloff` tests that first);
/// `inv = 1/R²`.
#[inline(always)]
fn wyvill<T: Num>(d2: T, r2: f64, inv: f64, k: f64) -> T {
    wyvill_k(d2, inv, k, k / r2, k / (r2 * r2))
}

/// [`wyvill`] given `kr = k/R²` and `krr = k/(R²·R²)` (the same operations).
#[inline(always)]
fn wyvill_k<T: Num>(d2: T, inv: f64, k: f64, kr: f64, krr: f64) -> T {
    let s = d2.val() * inv;
    let t = -s + 1.0;
    let (w, dw, ddw) = (t * t * t, -3.0 * t * t, 6.0 * t);
    d2.chain(w * k, dw * kr, ddw * krr)
}

/// [`wyvill`] of a grid blend's primitive, from its precomputed quotients.
#[inline(always)]
fn wyvill_w<T: Num>(d2: T, w: &WyvillPrim) -> T {
    wyvill_k(d2, w.inv, w.k, w.kr, w.krr)
}

impl Lanes for Jet {
    #[inline(always)]
    fn is_coords(p: &P3<Jet>) -> bool {
        (0..3).all(|a| p[a].h == [0.0; 6] && (0..3).all(|b| p[a].g[b] == if a == b { 1.0 } else { 0.0 }))
    }
    #[inline(always)]
    fn coords_d2(p: &P3<Jet>, c: DVec3) -> Jet {
        let q = [p[0].v - c.x, p[1].v - c.y, p[2].v - c.z];
        Jet { v: q[0] * q[0] + q[1] * q[1] + q[2] * q[2], g: q.map(|x| 2.0 * x), h: [2.0, 0.0, 0.0, 2.0, 0.0, 2.0] }
    }
    #[inline(always)]
    fn coords_segment_d2(p: &P3<Jet>, a: DVec3, b: DVec3) -> Jet {
        let (v, g, h) = segment_d2_coords(DVec3::new(p[0].v, p[1].v, p[2].v), a, b);
        Jet { v, g, h }
    }
    #[inline(always)]
    fn coords_segment_d2_pre(p: &P3<Jet>, a: DVec3, ab: DVec3, l2: f64, inv_l2: f64, two_l2: f64) -> Jet {
        let (v, g, h) = segment_d2_coords_pre(DVec3::new(p[0].v, p[1].v, p[2].v), a, ab, l2, inv_l2, two_l2);
        Jet { v, g, h }
    }
}

impl Lanes for Jet1 {
    #[inline(always)]
    fn is_coords(p: &P3<Jet1>) -> bool {
        (0..3).all(|a| (0..3).all(|b| p[a].g[b] == if a == b { 1.0 } else { 0.0 }))
    }
    #[inline(always)]
    fn coords_d2(p: &P3<Jet1>, c: DVec3) -> Jet1 {
        let q = [p[0].v - c.x, p[1].v - c.y, p[2].v - c.z];
        Jet1 { v: q[0] * q[0] + q[1] * q[1] + q[2] * q[2], g: q.map(|x| 2.0 * x) }
    }
    #[inline(always)]
    fn coords_segment_d2(p: &P3<Jet1>, a: DVec3, b: DVec3) -> Jet1 {
        let (v, g, _) = segment_d2_coords(DVec3::new(p[0].v, p[1].v, p[2].v), a, b);
        Jet1 { v, g }
    }
    #[inline(always)]
    fn coords_segment_d2_pre(p: &P3<Jet1>, a: DVec3, ab: DVec3, l2: f64, inv_l2: f64, two_l2: f64) -> Jet1 {
        let (v, g, _) = segment_d2_coords_pre(DVec3::new(p[0].v, p[1].v, p[2].v), a, ab, l2, inv_l2, two_l2);
        Jet1 { v, g }
    }
}

impl Lanes for f64 {
    /// Point skeletons (the tubes and blobs of large blends, ~40 overlapping a surface point on
    /// the seashell) run as one loop over all [`LANES`] lanes with the support test as a
    /// select, the same operations in the same order as [`BlobPrim::eval`], so the same bits.
    /// The falloff polynomials are written out again here on purpose: calling
    /// `BlobPrim::falloff` per lane (its early return) made the batch bench 25 % slower.
    /// Other skeletons take the general path.
    #[inline(always)]
    fn blob_lanes(b: &BlobPrim, pts: &[P3<f64>], out: &mut [f64], _coords: bool) {
        let Skeleton::Point(c) = b.skeleton else {
            for (o, p) in out.iter_mut().zip(pts) {
                *o = b.eval(p);
            }
            return;
        };
        let n = pts.len().min(LANES);
        let (mut x, mut y, mut z) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
        for l in 0..n {
            [x[l], y[l], z[l]] = pts[l];
        }
        let r2 = b.radius * b.radius;
        let inv = 1.0 / r2;
        let k = b.strength;
        let mut v = [0.0; LANES];
        match b.falloff {
            Falloff::Wyvill => {
                for l in 0..LANES {
                    let (dx, dy, dz) = (x[l] - c.x, y[l] - c.y, z[l] - c.z);
                    let d2 = dx * dx + dy * dy + dz * dz;
                    let t = -(d2 * inv) + 1.0;
                    let w = t * t * t * k;
                    v[l] = if d2 >= r2 { 0.0 } else { w };
                }
            }
            Falloff::Soft => {
                for l in 0..LANES {
                    let (dx, dy, dz) = (x[l] - c.x, y[l] - c.y, z[l] - c.z);
                    let d2 = dx * dx + dy * dy + dz * dz;
                    let s = d2 * inv;
                    let s2 = s * s;
                    let w = (-(s2 * s) * (4.0 / 9.0) + s2 * (17.0 / 9.0) - s * (22.0 / 9.0) + 1.0) * k;
                    v[l] = if d2 >= r2 { 0.0 } else { w };
                }
            }
        }
        out[..n].copy_from_slice(&v[..n]);
    }
}

#[inline]
fn pval<T: Num>(p: &P3<T>) -> DVec3 {
    DVec3::new(p[0].val(), p[1].val(), p[2].val())
}

/// Running fold of an operator's children (shared by the point and chunk paths).
#[derive(Clone, Copy)]
struct Acc<T> {
    op: Op,
    family: Family,
    iso: f64,
    /// The fold so far; meaningful once `count > 0`.
    acc: T,
    count: usize,
}

// Forced inline: the fold runs once per child per point, and only inlined into the loop does the
// operator dispatch become loop-invariant (inlining changes no arithmetic, so no bits).
// The fold is kept as a plain value with the count saying whether it has begun, not an
// `Option`: taking a jet out of an option and putting the result back moved it twice per child
// (on the train 6 % of a jet's instructions).
impl<T: Num> Acc<T> {
    #[inline(always)]
    fn new(op: Op, family: Family, iso: f64) -> Self {
        Acc { op, family, iso, acc: T::cst(0.0), count: 0 }
    }
    #[inline(always)]
    fn push(&mut self, v: T) {
        let blob = self.family == Family::Blob;
        let v = fold_prep(self.op, blob, self.iso, v, self.count == 0);
        if self.count == 0 {
            self.acc = v;
        } else {
            // The sharp operators as [`fold_join`]'s `max`/`min` (ties to the fold so far),
            // written as a replacement that moves the jet only when the new child wins.
            match fold_pick(self.op, blob) {
                Some(true) if !(self.acc.val() >= v.val()) => self.acc = v,
                Some(false) if !(self.acc.val() <= v.val()) => self.acc = v,
                Some(_) => {}
                None => self.acc = fold_join(self.op, blob, self.acc, v),
            }
        }
        self.count += 1;
    }
    #[inline(always)]
    fn finish(self) -> T {
        fold_finish(self.op, self.family, (self.count > 0).then_some(self.acc))
    }
}

/// What an operator does to a child's value before folding it in (the first child of a
/// difference is kept as it is).
#[inline(always)]
fn fold_prep<T: Num>(op: Op, blob: bool, iso: f64, v: T, first: bool) -> T {
    match op {
        Op::Ricci(k) => v.powf(k),
        Op::Difference if !first => {
            if blob {
                -v + 2.0 * iso
            } else {
                -v
            }
        }
        Op::SmoothDifference(_) if !first => -v,
        _ => v,
    }
}

/// An operator's fold of the value so far `a` with the next child's prepared value `v`.
#[inline(always)]
fn fold_join<T: Num>(op: Op, blob: bool, a: T, v: T) -> T {
    match op {
        Op::Blend | Op::Ricci(_) => a + v,
        Op::Union => {
            if blob {
                a.max(v)
            } else {
                a.min(v)
            }
        }
        Op::Intersection | Op::Difference => {
            if blob {
                a.min(v)
            } else {
                a.max(v)
            }
        }
        Op::SmoothUnion(k) => smin(a, v, k),
        Op::SmoothIntersection(k) | Op::SmoothDifference(k) => -smin(-a, -v, k),
    }
}

/// Whether a sharp operator's [`fold_join`] keeps the larger (`Some(true)`) or the smaller
/// (`Some(false)`) operand; `None` for the others.
#[inline(always)]
fn fold_pick(op: Op, blob: bool) -> Option<bool> {
    match op {
        Op::Union => Some(blob),
        Op::Intersection | Op::Difference => Some(!blob),
        _ => None,
    }
}

/// The operator's value from its fold (`None`: no child contributes).
#[inline(always)]
fn fold_finish<T: Num>(op: Op, family: Family, acc: Option<T>) -> T {
    match (op, acc) {
        (Op::Ricci(k), Some(a)) => a.powf(1.0 / k),
        (_, Some(a)) => a,
        // No child contributes: BlobTree fields vanish there; an empty SDF is "far away".
        (_, None) => T::cst(if family == Family::Blob { 0.0 } else { f64::MAX }),
    }
}

/// [`Acc`] for a chunk of lanes: every child visited for a chunk is folded into every lane, so
/// one count serves all lanes and the operator's dispatch sits outside the lane loop (a blend
/// becomes one vector add per child). The same operations in the same order as one [`Acc`]
/// per lane, so the same bits.
struct LaneAcc<T> {
    op: Op,
    family: Family,
    iso: f64,
    acc: [T; LANES],
    count: usize,
}

impl<T: Num> LaneAcc<T> {
    #[inline(always)]
    fn new(op: Op, family: Family, iso: f64) -> Self {
        LaneAcc { op, family, iso, acc: [T::cst(0.0); LANES], count: 0 }
    }
    #[inline(always)]
    fn push(&mut self, v: &[T]) {
        let blob = self.family == Family::Blob;
        let first = self.count == 0;
        self.count += 1;
        let (op, iso) = (self.op, self.iso);
        let acc = &mut self.acc[..v.len()];
        if first {
            for (a, &x) in acc.iter_mut().zip(v) {
                *a = fold_prep(op, blob, iso, x, true);
            }
        } else if op == Op::Blend {
            for (a, &x) in acc.iter_mut().zip(v) {
                *a = *a + x;
            }
        } else {
            for (a, &x) in acc.iter_mut().zip(v) {
                *a = fold_join(op, blob, *a, fold_prep(op, blob, iso, x, false));
            }
        }
    }
    #[inline(always)]
    fn finish(&self, out: &mut [T]) {
        for (o, &a) in out.iter_mut().zip(&self.acc) {
            *o = fold_finish(self.op, self.family, (self.count > 0).then_some(a));
        }
    }
}

/// Polynomial smooth minimum with blend radius `k` (exact `min` where `|a − b| ≥ k`).
fn smin<T: Num>(a: T, b: T, k: f64) -> T {
    if k <= 0.0 {
        return a.min(b);
    }
    let h = (T::cst(k) - (a - b).abs()).max(T::cst(0.0)) * (1.0 / k);
    a.min(b) - h * h * (0.25 * k)
}

impl BlobPrim {
    #[inline]
    fn d2<T: Num>(&self, p: &P3<T>) -> T {
        match &self.skeleton {
            Skeleton::Point(c) => len2(&sub_c(p, *c)),
            Skeleton::Ellipsoid { center, scale } => {
                let q = sub_c(p, *center);
                let a = q[0] * (1.0 / scale.x);
                let b = q[1] * (1.0 / scale.y);
                let c = q[2] * (1.0 / scale.z);
                a * a + b * b + c * c
            }
            Skeleton::Segment(a, b) => segment_d2(p, *a, *b),
            Skeleton::Ring { center, normal, radius } => {
                let q = sub_c(p, *center);
                let z = dot_c(&q, *normal);
                let rho = (len2(&q) - z * z).max(T::cst(0.0)).sqrt();
                let d = rho - *radius;
                d * d + z * z
            }
            Skeleton::Disc { center, normal, radius } => {
                let q = sub_c(p, *center);
                let z = dot_c(&q, *normal);
                let rho = (len2(&q) - z * z).max(T::cst(0.0)).sqrt();
                let d = (rho - *radius).max(T::cst(0.0));
                d * d + z * z
            }
        }
    }

    /// [`BlobPrim::eval`], with `coords` when `p` [`Lanes::is_coords`] (a point skeleton's
    /// distance is then built directly).
    #[inline]
    fn eval_at<T: Lanes>(&self, p: &P3<T>, coords: bool) -> T {
        match self.skeleton {
            Skeleton::Point(c) if coords => self.falloff(T::coords_d2(p, c)),
            Skeleton::Segment(a, b) if coords => self.falloff(T::coords_segment_d2(p, a, b)),
            _ => self.eval(p),
        }
    }

    #[inline]
    fn eval<T: Num>(&self, p: &P3<T>) -> T {
        self.falloff(self.d2(p))
    }

    /// The field at squared skeleton distance `d2`.
    #[inline(always)]
    fn falloff<T: Num>(&self, d2: T) -> T {
        let r2 = self.radius * self.radius;
        if d2.val() >= r2 {
            return T::cst(0.0);
        }
        self.falloff_within(d2)
    }

    /// [`BlobPrim::falloff`] for `d2` inside the support (`d2 < R²`; outside it the polynomial
    /// is not the field), without the test.
    #[inline(always)]
    fn falloff_within<T: Num>(&self, d2: T) -> T {
        // The falloff is a polynomial in s = d²/R²: its value and first two derivatives in s
        // are applied to the jet of d² in one chain-rule step, where jet arithmetic on s (a
        // scale, two or three jet products, the sums) cost several times as much. The value is
        // the same scalar arithmetic as before, bit for bit.
        let r2 = self.radius * self.radius;
        let k = self.strength;
        match self.falloff {
            Falloff::Wyvill => wyvill(d2, r2, 1.0 / r2, k),
            Falloff::Soft => {
                let s = d2.val() * (1.0 / r2);
                let s2 = s * s;
                let (w, dw, ddw) = (
                    -(s2 * s) * (4.0 / 9.0) + s2 * (17.0 / 9.0) - s * (22.0 / 9.0) + 1.0,
                    -s2 * (4.0 / 3.0) + s * (34.0 / 9.0) - 22.0 / 9.0,
                    -s * (8.0 / 3.0) + 34.0 / 9.0,
                );
                d2.chain(w * k, dw * (k / r2), ddw * (k / (r2 * r2)))
            }
        }
    }

    /// The bound of the gradient norm anywhere (what [`Node::lipschitz`] returns for a box that
    /// meets the support).
    pub(crate) fn lipschitz_const(&self) -> f64 {
        // max |d/dd falloff(d²/R²)|·R: Wyvill 6/√5·(4/5)² ≈ 1.7175; soft ≈ 1.585.
        let c = match self.falloff {
            Falloff::Wyvill => 1.7176,
            Falloff::Soft => 1.59,
        };
        let r = match &self.skeleton {
            Skeleton::Ellipsoid { scale, .. } => self.radius * scale.abs().min_element(),
            _ => self.radius,
        };
        self.strength.abs() * c / r
    }

    /// A bound of the gradient norm over the box `b`, which must meet the support.
    ///
    /// Why not the constant: in a large blend a box meets dozens of supports (about 40 on the
    /// seashell's tube), mostly their outer parts where the falloff is nearly flat, and the sum
    /// of their peak slopes made ray marching and cone marching creep. For point, segment, ring
    /// and disc skeletons the field depends on the distance `d` to the skeleton only, with
    /// `|∇d| = 1`, and `|df/dd|` rises from 0 at the skeleton to its peak at `d*` (`R/√5` for
    /// Wyvill, `0.50347·R` for soft) and falls to 0 at `R`. The distance from `b` to the
    /// skeleton's box is a lower bound `d₀` of `d` over `b`, so the slope there is at most its
    /// value at `d₀` when `d₀` is past the peak, and the peak otherwise.
    pub(crate) fn lipschitz_over(&self, b: &Aabb) -> f64 {
        let sk = match &self.skeleton {
            Skeleton::Point(c) => Aabb::around(*c, DVec3::ZERO),
            Skeleton::Segment(a, b) => Aabb::of_points([*a, *b]),
            Skeleton::Ring { center, normal, radius } | Skeleton::Disc { center, normal, radius } => {
                Aabb::around(*center, circle_half_extent(*normal, *radius))
            }
            Skeleton::Ellipsoid { .. } => return self.lipschitz_const(),
        };
        let gap = (sk.min - b.max).max(b.min - sk.max).max(DVec3::ZERO);
        let u = gap.length() / self.radius;
        // Past the peak (rounded up), the slope in units of strength/R, with a relative margin
        // far above its rounding error.
        let slope = match self.falloff {
            Falloff::Wyvill if u > 0.4473 => {
                let t = 1.0 - u * u;
                6.0 * t * t * u
            }
            Falloff::Soft if u > 0.5036 => {
                let s = u * u;
                2.0 * u * (s * s * (4.0 / 3.0) - s * (34.0 / 9.0) + 22.0 / 9.0)
            }
            _ => return self.lipschitz_const(),
        };
        if !(u < 1.0) {
            return 0.0;
        }
        self.strength.abs() * slope.max(0.0) * (1.0 + 1e-9) / self.radius
    }

    /// Bounds of the field over the segment: the falloff decreases with the distance to the
    /// skeleton, so the least and greatest squared distances over the segment give them
    /// exactly. For convex skeletons (point, ellipsoid, segment, disc) the greatest distance is
    /// at an end (a distance to a convex set is convex along a line); the least is exact for
    /// points, ellipsoids and segments, and for rings and discs it is the midpoint's less the
    /// half length (a distance is 1-Lipschitz).
    fn range_on(&self, seg: &Seg) -> (f64, f64) {
        let d2 = |x: DVec3| self.d2::<f64>(&x.to_array());
        let (a, b) = (seg.a, seg.b);
        let r2 = self.radius * self.radius;
        let (lo2, hi2) = match &self.skeleton {
            Skeleton::Point(_) | Skeleton::Segment(..) => {
                let lo2 = self.least_d2(seg).unwrap_or(0.0);
                if lo2 >= r2 {
                    return (0.0, 0.0);
                }
                (lo2, d2(a).max(d2(b)))
            }
            Skeleton::Ellipsoid { center, scale } => {
                let (ea, eb) = ((a - *center) / *scale, (b - *center) / *scale);
                (segment_d2::<f64>(&[0.0; 3], ea, eb), ea.length_squared().max(eb.length_squared()))
            }
            Skeleton::Disc { .. } | Skeleton::Ring { .. } => {
                let dm = d2(seg.mid()).sqrt();
                let h = seg.half_len();
                let lo = (dm - h).max(0.0);
                let hi2 =
                    if matches!(self.skeleton, Skeleton::Disc { .. }) { d2(a).max(d2(b)) } else { (dm + h) * (dm + h) };
                (lo * lo, hi2)
            }
        };
        let (u, v) = (self.falloff::<f64>(hi2), self.falloff::<f64>(lo2));
        (u.min(v), u.max(v))
    }

    /// The upper bound of [`BlobPrim::range_on`] alone, for a primitive of non-negative
    /// strength whose skeleton is a point or a segment (others take `range_on`).
    #[inline]
    fn upper_on(&self, seg: &Seg) -> f64 {
        match self.least_d2(seg) {
            Some(lo2) => self.falloff::<f64>(lo2),
            None => self.range_on(seg).1,
        }
    }

    /// The lower bound of [`BlobPrim::range_on`] alone, for a primitive of non-negative
    /// strength: for a point or segment skeleton the falloff at the larger of the two ends'
    /// squared distances (the squared distance to a point or a segment is convex along the
    /// segment, so it is largest at an end, and the falloff decreases with it); others take
    /// `range_on`. It skips the least distance, the costly part of `range_on` for segments.
    #[inline]
    fn lower_on(&self, a: DVec3, b: DVec3) -> f64 {
        match &self.skeleton {
            Skeleton::Point(_) | Skeleton::Segment(..) => {
                let d2 = |x: DVec3| self.d2::<f64>(&x.to_array());
                self.falloff::<f64>(d2(a).max(d2(b)))
            }
            _ => self.range_on(&Seg::new(a, b)).0,
        }
    }

    /// The least squared distance from the segment to a point or segment skeleton (`None` for
    /// other skeletons).
    #[inline]
    fn least_d2(&self, seg: &Seg) -> Option<f64> {
        match &self.skeleton {
            Skeleton::Point(c) => Some(segment_d2::<f64>(&c.to_array(), seg.a, seg.b)),
            Skeleton::Segment(p, q) => Some(segment_segment_d2(seg.a, seg.b, *p, *q)),
            _ => None,
        }
    }

    /// Box of the support (where the field is non-zero).
    pub fn bounds(&self) -> Aabb {
        let r = self.radius;
        match &self.skeleton {
            Skeleton::Point(c) => Aabb::around(*c, DVec3::splat(r)),
            Skeleton::Ellipsoid { center, scale } => Aabb::around(*center, scale.abs() * r),
            Skeleton::Segment(a, b) => Aabb::of_points([*a, *b]).expand(r),
            Skeleton::Ring { center, normal, radius } | Skeleton::Disc { center, normal, radius } => {
                Aabb::around(*center, circle_half_extent(*normal, *radius) + DVec3::splat(r))
            }
        }
    }
}

impl SdfPrim {
    fn eval<T: Num>(&self, p: &P3<T>) -> T {
        match self {
            SdfPrim::Sphere { center, radius } => len2(&sub_c(p, *center)).sqrt() - *radius,
            SdfPrim::Box { center, half, round } => {
                let q = sub_c(p, *center);
                let h = *half - DVec3::splat(*round);
                let d = [q[0].abs() - h.x, q[1].abs() - h.y, q[2].abs() - h.z];
                let z = T::cst(0.0);
                let o = [d[0].max(z), d[1].max(z), d[2].max(z)];
                let outside = len2(&o).sqrt();
                let inside = d[0].max(d[1]).max(d[2]).min(z);
                outside + inside - *round
            }
            SdfPrim::Torus { center, major, minor } => {
                let q = sub_c(p, *center);
                let rho = (q[0] * q[0] + q[2] * q[2]).sqrt() - *major;
                (rho * rho + q[1] * q[1]).sqrt() - *minor
            }
            SdfPrim::Capsule { a, b, radius } => {
                BlobPrim { skeleton: Skeleton::Segment(*a, *b), radius: 0.0, strength: 1.0, falloff: Falloff::Wyvill }
                    .d2(p)
                    .sqrt()
                    - *radius
            }
            SdfPrim::Cylinder { center, radius, half_height } => {
                let q = sub_c(p, *center);
                let z = T::cst(0.0);
                let dr = (q[0] * q[0] + q[2] * q[2]).sqrt() - *radius;
                let dh = q[1].abs() - *half_height;
                let outside = (dr.max(z) * dr.max(z) + dh.max(z) * dh.max(z)).sqrt();
                outside + dr.max(dh).min(z)
            }
            SdfPrim::Plane { normal, offset } => dot_c(p, *normal) - *offset,
        }
    }

    /// Box of the solid.
    pub fn bounds(&self) -> Aabb {
        match self {
            SdfPrim::Sphere { center, radius } => Aabb::around(*center, DVec3::splat(*radius)),
            SdfPrim::Box { center, half, .. } => Aabb::around(*center, half.abs()),
            SdfPrim::Torus { center, major, minor } => {
                Aabb::around(*center, DVec3::new(major + minor, *minor, major + minor))
            }
            SdfPrim::Capsule { a, b, radius } => Aabb::of_points([*a, *b]).expand(*radius),
            SdfPrim::Cylinder { center, radius, half_height } => {
                Aabb::around(*center, DVec3::new(*radius, *half_height, *radius))
            }
            SdfPrim::Plane { .. } => Aabb::ALL,
        }
    }
}

/// A CSG region signature built bottom-up: the hash of the winning branches below a node and
/// `PATH_PRIME^len` of that path, so that a parent puts its own branch in front in O(1) and the
/// result is the hash of the path read from the root down (`h ← h·P + branch` at each node).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PathHash {
    h: u64,
    pw: u64,
}

const PATH_PRIME: u64 = 0x100_0000_01B3;

impl PathHash {
    const EMPTY: PathHash = PathHash { h: 0, pw: 1 };

    /// A primitive's facet (0: smooth, no branch).
    fn leaf(facet: u64) -> PathHash {
        if facet == 0 {
            PathHash::EMPTY
        } else {
            PathHash { h: facet, pw: PATH_PRIME }
        }
    }

    /// This path below branch `b` of its parent.
    fn under(self, b: u64) -> PathHash {
        PathHash { h: b.wrapping_mul(self.pw).wrapping_add(self.h), pw: self.pw.wrapping_mul(PATH_PRIME) }
    }
}

/// [`Acc`] that also keeps the winning child of a sharp operator (union, intersection,
/// difference) and its region signature: the child whose prepared value the operator's max or
/// min picks, the first one in visiting order on a tie.
struct KeyedAcc<T> {
    acc: Acc<T>,
    pick_max: bool,
    best: Option<(usize, f64, PathHash)>,
}

impl<T: Num> KeyedAcc<T> {
    #[inline(always)]
    fn push(&mut self, i: usize, v: T, key: PathHash) {
        let a = &self.acc;
        // The prepared value by the value's own operations (the jet's value part has the same
        // bits), not a whole prepared jet thrown away.
        let u = fold_prep(a.op, a.family == Family::Blob, a.iso, v.val(), i == 0);
        let better = match self.best {
            None => true,
            Some((_, b, _)) => {
                if self.pick_max {
                    u > b
                } else {
                    u < b
                }
            }
        };
        if better {
            self.best = Some((i, u, key));
        }
        self.acc.push(v);
    }
}

impl Node {
    /// [`Node::eval`] with the CSG region signature at `p` ([`Field::region`]) from the same
    /// pass: every sharp operator on the way down folds in which child wins. Smooth operators
    /// and blends end the signature (they have no creases), and their subtrees are evaluated
    /// plainly. The value is the same bits as [`Node::eval`]'s.
    ///
    /// Why one pass: the signature read top-down evaluated every child of an operator to find
    /// the winner and then descended into it, evaluating its children again — on the train
    /// 2.3 value evaluations a key, 8 % of a frame's instructions.
    pub(crate) fn eval_keyed<T: Lanes>(&self, family: Family, iso: f64, p: P3<T>) -> (T, PathHash) {
        self.eval_keyed_c(family, iso, &p, T::is_coords(&p))
    }

    /// [`Node::eval_keyed`] with `coords` known ([`Node::eval_c`]).
    fn eval_keyed_c<T: Lanes>(&self, family: Family, iso: f64, p: &P3<T>, coords: bool) -> (T, PathHash) {
        match self {
            Node::Sdf(prim) => (prim.eval(p), PathHash::leaf(prim.facet(pval(p)))),
            Node::Blob(_) => (self.eval_c(family, iso, p, coords), PathHash::EMPTY),
            Node::Op { op, kids, boxes, bvh } => {
                let blob = family == Family::Blob;
                let pick_max = match op {
                    Op::Union => blob,
                    Op::Intersection | Op::Difference => !blob,
                    _ => return (self.eval_c(family, iso, p, coords), PathHash::EMPTY),
                };
                let mut acc = KeyedAcc { acc: Acc::new(*op, family, iso), pick_max, best: None };
                match bvh {
                    // BVHs are built for BlobTree unions and blends only: no difference here,
                    // so visiting order does not change which child is "first".
                    Some(bvh) => {
                        bvh.query_point_at(pval(p), |k, i| match bvh.blob_at(k) {
                            Some(b) => acc.push(i, b.eval_at(p, coords), PathHash::EMPTY),
                            None => {
                                let (v, key) = kids[i].eval_keyed_c(family, iso, p, coords);
                                acc.push(i, v, key)
                            }
                        });
                    }
                    None => {
                        for (i, (k, b)) in kids.iter().zip(boxes).enumerate() {
                            if blob && !b.contains(pval(p)) {
                                acc.push(i, T::cst(0.0), PathHash::EMPTY);
                            } else {
                                let (v, key) = k.eval_keyed_c(family, iso, p, coords);
                                acc.push(i, v, key);
                            }
                        }
                    }
                }
                let key = acc.best.map_or(PathHash::EMPTY, |(i, _, key)| key.under(i as u64 + 1));
                (acc.acc.finish(), key)
            }
            Node::Warp(w, c) => c.eval_keyed(family, iso, warp_point(*w, p)),
            Node::Transform { inv, inv_t, child, .. } => child.eval_keyed(family, iso, affine_c(p, inv, *inv_t)),
        }
    }
}

/// Frobenius norm of a matrix (an upper bound of its spectral norm).
fn frob(m: &DMat3) -> f64 {
    (m.x_axis.length_squared() + m.y_axis.length_squared() + m.z_axis.length_squared()).sqrt()
}

impl Node {
    /// An upper bound of the gradient norm of this subtree over the box `b` (local coordinates);
    /// infinite where no bound is known (a bend's box that contains the bend centre).
    pub fn lipschitz(&self, family: Family, b: &Aabb) -> f64 {
        self.lipschitz_capped(family, b, f64::INFINITY)
    }

    /// Bounds `(lo, hi)` of the subtree's field over a segment ([`Field::range_on_segment`]):
    /// primitives bound themselves exactly ([`BlobPrim::range_on`]), operators fold their
    /// children's bounds (every operator is non-decreasing in each child, the subtracted
    /// children of a difference non-increasing), transforms map the segment (an affine map
    /// keeps it a segment), and warps and SDF primitives widen their midpoint value by their
    /// Lipschitz bound. With `cap`, a blend over non-negative primitives or a union stops once
    /// its upper bound passes `cap` and returns `hi = ∞` (a partial sum of non-negative terms,
    /// or a partial maximum, is already past it; the partial lower bound is still one).
    pub(crate) fn range_seg(&self, family: Family, iso: f64, seg: &Seg, cap: f64) -> (f64, f64) {
        match self {
            Node::Blob(p) => {
                if p.bounds().overlaps(&seg.bx) {
                    p.range_on(seg)
                } else {
                    (0.0, 0.0)
                }
            }
            Node::Sdf(p) => seg.lipschitz_range(p.eval::<f64>(&seg.mid().to_array()), 1.0),
            Node::Warp(..) => seg
                .lipschitz_range(self.eval::<f64>(family, iso, seg.mid().to_array()), self.lipschitz(family, &seg.bx)),
            Node::Transform { inv, inv_t, child, .. } => {
                child.range_seg(family, iso, &Seg::new(*inv * seg.a + *inv_t, *inv * seg.b + *inv_t), cap)
            }
            Node::Op { op, kids, boxes, bvh } => {
                let blob = family == Family::Blob;
                if let (Some(bvh), true, Op::Blend) = (bvh, blob, op) {
                    if bvh.nonneg() {
                        // The seashell's and the stalagmite's case: a flat sum of primitives.
                        let (mut lo, mut hi) = (0.0, 0.0);
                        let over = std::cell::Cell::new(false);
                        let capped = cap < f64::INFINITY;
                        bvh.query_within(
                            &seg.bx,
                            |b| !over.get() && seg.hits(b),
                            |k, i| {
                                if over.get() {
                                    return;
                                }
                                let (l, h) = match bvh.blob_at(k) {
                                    // Capped, only the upper bound is asked for.
                                    Some(b) if capped => (0.0, b.upper_on(seg)),
                                    Some(b) => b.range_on(seg),
                                    None => kids[i].range_seg(family, iso, seg, f64::INFINITY),
                                };
                                lo += l;
                                hi += h;
                                over.set(hi > cap);
                            },
                        );
                        let lo = if capped { f64::NEG_INFINITY } else { lo };
                        return (lo, if over.get() { f64::INFINITY } else { hi });
                    }
                }
                let (mut lo, mut hi, mut first, mut unbounded) = (None, None, true, false);
                let mut push = |(l, h): (f64, f64)| {
                    let (l, h) = match *op {
                        Op::Ricci(_) if l < 0.0 => {
                            unbounded = true;
                            (l, h)
                        }
                        // Decreasing in the child: the bounds swap.
                        Op::Difference | Op::SmoothDifference(_) if !first => {
                            (fold_prep(*op, blob, iso, h, false), fold_prep(*op, blob, iso, l, false))
                        }
                        _ => (fold_prep(*op, blob, iso, l, first), fold_prep(*op, blob, iso, h, first)),
                    };
                    first = false;
                    lo = Some(lo.map_or(l, |a| fold_join(*op, blob, a, l)));
                    hi = Some(hi.map_or(h, |a| fold_join(*op, blob, a, h)));
                };
                // A union's maximum past the cap stays past it: its children may stop early too.
                let kid_cap = if blob && *op == Op::Union { cap } else { f64::INFINITY };
                match bvh {
                    Some(bvh) if blob => bvh.query_within(
                        &seg.bx,
                        |b| seg.hits(b),
                        |_, i| push(kids[i].range_seg(family, iso, seg, kid_cap)),
                    ),
                    _ => {
                        for (k, kb) in kids.iter().zip(boxes) {
                            // A BlobTree child is exactly 0 outside its support box.
                            push(if blob && !seg.hits(kb) {
                                (0.0, 0.0)
                            } else {
                                k.range_seg(family, iso, seg, kid_cap)
                            });
                        }
                    }
                }
                if unbounded {
                    return (f64::NEG_INFINITY, f64::INFINITY);
                }
                (fold_finish(*op, family, lo), fold_finish(*op, family, hi))
            }
        }
    }

    /// [`Node::lipschitz`] up to `cap` ([`Field::lipschitz_capped`]): every child's slope is
    /// non-negative, so a sum or maximum that passes `cap` part way is already over it, and
    /// infinity is returned.
    pub fn lipschitz_capped(&self, family: Family, b: &Aabb, cap: f64) -> f64 {
        // Outside a BlobTree subtree's bounds its field is 0, so an unbounded query box can be
        // clipped to them; SDFs keep their slope everywhere, and their bound is box-independent
        // except through warps and transforms, which clip below.
        let clipped;
        let b = if !b.is_finite() && family == Family::Blob {
            clipped = b.intersect(&self.bounds());
            &clipped
        } else {
            b
        };
        match self {
            Node::Blob(p) => {
                if !p.bounds().overlaps(b) {
                    return 0.0;
                }
                p.lipschitz_over(b)
            }
            // Every SDF primitive here is an exact or bounded distance: 1-Lipschitz.
            Node::Sdf(_) => 1.0,
            Node::Op { op, kids, boxes, bvh } => {
                let blob = family == Family::Blob;
                // Only the children whose support meets the box count (BlobTree fields vanish
                // outside their supports): found by the BVH when there is one (a blend of 13K
                // primitives costs a handful, not a scan).
                let sum = matches!(
                    op,
                    Op::Blend | Op::Ricci(_) | Op::SmoothUnion(_) | Op::SmoothIntersection(_) | Op::SmoothDifference(_)
                );
                // Sum or maximum in visiting order (the BVH's, else child order: fixed either
                // way), stopping once over `cap` with infinity: a partial sum is below the
                // bound, and must never pass for one, however it is rounded or scaled above.
                let mut acc = 0.0f64;
                let mut add = |l: f64| {
                    acc = if sum { acc + l } else { acc.max(l) };
                    if acc > cap {
                        acc = f64::INFINITY;
                    }
                    acc.is_finite()
                };
                match bvh {
                    Some(bvh) if blob && b.is_finite() => {
                        bvh.query_box_while(b, |i| add(kids[i].lipschitz_capped(family, b, cap)));
                    }
                    _ => {
                        for (k, kb) in kids.iter().zip(boxes) {
                            if (!blob || kb.overlaps(b)) && !add(k.lipschitz_capped(family, b, cap)) {
                                break;
                            }
                        }
                    }
                }
                acc
            }
            Node::Warp(w, c) => {
                if b.is_empty() {
                    return 0.0;
                }
                if !b.is_finite() {
                    return f64::INFINITY;
                }
                let r = b.corners().iter().map(|q| (q.x * q.x + q.y * q.y).sqrt()).fold(0.0, f64::max);
                match *w {
                    Warp::Twist { rate } => {
                        let cb = Aabb::new(DVec3::new(-r, -r, b.min.z), DVec3::new(r, r, b.max.z));
                        let k = 1.0 + rate.abs() * r;
                        c.lipschitz_capped(family, &cb, cap / k) * k
                    }
                    Warp::Taper { rate } => {
                        let s = |z: f64| (1.0 + rate * z).max(0.05);
                        let smin = s(b.min.z).min(s(b.max.z));
                        let rr = r / smin;
                        let cb = Aabb::new(DVec3::new(-rr, -rr, b.min.z), DVec3::new(rr, rr, b.max.z));
                        // Frobenius norm of the Jacobian of (x/s, y/s, z), s = 1 + rate·z.
                        let shear = rate.abs() * r / (smin * smin);
                        let k = (2.0 / (smin * smin) + 1.0 + shear * shear).sqrt();
                        c.lipschitz_capped(family, &cb, cap / k) * k
                    }
                    Warp::Bend { rate } => {
                        if rate.abs() < 1e-12 {
                            return c.lipschitz_capped(family, b, cap);
                        }
                        // The inverse map is polar coordinates about the bend centre: its
                        // Jacobian norm is at most r0/ρ + 1.5, ρ the distance to the centre.
                        let r0 = 1.0 / rate.abs();
                        let cy = r0 * rate.signum();
                        let dx = (b.min.x.max(0.0) - 0.0).max(0.0 - b.max.x).max(0.0);
                        let dy = (b.min.y - cy).max(cy - b.max.y).max(0.0);
                        let rho = (dx * dx + dy * dy).sqrt();
                        if rho <= 0.0 {
                            return f64::INFINITY;
                        }
                        // Over the child's whole box: loose, but cheap to compute per query.
                        let k = r0 / rho + 1.5;
                        c.lipschitz_capped(family, &c.bounds(), cap / k) * k
                    }
                }
            }
            Node::Transform { inv, inv_t, child, .. } => {
                if b.is_empty() {
                    return 0.0;
                }
                let cb =
                    if b.is_finite() { Aabb::of_points(b.corners().map(|q| *inv * q + *inv_t)) } else { Aabb::ALL };
                let k = frob(inv);
                child.lipschitz_capped(family, &cb, cap / k) * k
            }
        }
    }
}

impl SdfPrim {
    /// Which flat or curved facet of a primitive with sharp edges `p` is nearest to (1-based),
    /// 0 for smooth primitives: boxes have 6 faces, capped cylinders a side and two caps.
    fn facet(&self, p: DVec3) -> u64 {
        match self {
            SdfPrim::Box { center, half, round } if *round == 0.0 => {
                let q = p - *center;
                let d = q.abs() - *half;
                let axis = if d.x >= d.y && d.x >= d.z {
                    0
                } else if d.y >= d.z {
                    1
                } else {
                    2
                };
                1 + 2 * axis as u64 + (q[axis] < 0.0) as u64
            }
            SdfPrim::Cylinder { center, radius, half_height } => {
                let q = p - *center;
                let dr = (q.x * q.x + q.z * q.z).sqrt() - radius;
                let dh = q.y.abs() - half_height;
                if dr >= dh {
                    1
                } else if q.y >= 0.0 {
                    2
                } else {
                    3
                }
            }
            _ => 0,
        }
    }
}

fn warp_point<T: Num>(w: Warp, p: &P3<T>) -> P3<T> {
    match w {
        Warp::Twist { rate } => {
            let a = p[2] * (-rate);
            let (s, c) = (a.sin(), a.cos());
            [p[0] * c - p[1] * s, p[0] * s + p[1] * c, p[2]]
        }
        Warp::Taper { rate } => {
            let s = (p[2] * rate + 1.0).max(T::cst(0.05));
            let inv = T::cst(1.0) / s;
            [p[0] * inv, p[1] * inv, p[2]]
        }
        Warp::Bend { rate } => {
            if rate.abs() < 1e-12 {
                return *p;
            }
            let sg = rate.signum();
            let r0 = 1.0 / rate.abs();
            let dx = p[0];
            let dy = -(p[1] * sg) + r0;
            let r = (dx * dx + dy * dy).sqrt();
            let theta = dx.atan2(dy);
            [theta * r0, (-r + r0) * sg, p[2]]
        }
    }
}

/// Forward map of a bend (child space → warped space), for bounds.
fn bend_forward(rate: f64, q: DVec3) -> DVec3 {
    let sg = rate.signum();
    let r0 = 1.0 / rate.abs();
    let theta = q.x / r0;
    let v = q.y * sg;
    let rr = r0 - v;
    DVec3::new(rr * theta.sin(), (r0 - rr * theta.cos()) * sg, q.z)
}

fn warp_bounds(w: Warp, b: &Aabb) -> Aabb {
    if b.is_empty() {
        return *b;
    }
    if !b.is_finite() {
        return Aabb::ALL;
    }
    match w {
        Warp::Twist { .. } => {
            let r = b.corners().iter().map(|c| (c.x * c.x + c.y * c.y).sqrt()).fold(0.0, f64::max);
            Aabb::new(DVec3::new(-r, -r, b.min.z), DVec3::new(r, r, b.max.z))
        }
        Warp::Taper { rate } => {
            let s = |z: f64| (1.0 + rate * z).max(0.05);
            let smax = s(b.min.z).max(s(b.max.z));
            let mx = b.min.x.abs().max(b.max.x.abs()) * smax;
            let my = b.min.y.abs().max(b.max.y.abs()) * smax;
            Aabb::new(DVec3::new(-mx, -my, b.min.z), DVec3::new(mx, my, b.max.z))
        }
        Warp::Bend { rate } => {
            if rate.abs() < 1e-12 {
                return *b;
            }
            let n = 9;
            let mut pts = Vec::with_capacity(6 * n * n);
            let sz = b.size();
            for i in 0..n {
                for j in 0..n {
                    let u = i as f64 / (n - 1) as f64;
                    let v = j as f64 / (n - 1) as f64;
                    for face in 0..6 {
                        let axis = face / 2;
                        let side = (face % 2) as f64;
                        let mut q = DVec3::ZERO;
                        let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
                        q[axis] = b.min[axis] + side * sz[axis];
                        q[a1] = b.min[a1] + u * sz[a1];
                        q[a2] = b.min[a2] + v * sz[a2];
                        pts.push(bend_forward(rate, q));
                    }
                }
            }
            let out = Aabb::of_points(pts);
            out.expand(0.05 * out.diagonal())
        }
    }
}

/// `n` with every union child of a union, and intersection child of an intersection, spliced
/// into its parent (bottom-up, so whole chains of them become one operator), BVHs rebuilt.
///
/// The same field: a max (min) over nested groups is the max (min) over all their members,
/// and a culled group (its box misses the point, so it gives an exact 0) is a group of culled
/// members. Only where two members tie at the extreme may a different one of them be returned,
/// so a jet's derivatives there, and region signatures (paths of child indices), may differ
/// from the nested tree's. Why: the train's root was a union of 15 cars, each a union of a
/// shell and a union of 12 wheel parts, each a union of a ring and a disc — four levels, each
/// testing its children's boxes in turn. As one union with one BVH (and its point grid) a
/// single-threaded orbit frame took 14 % fewer instructions (851 → 717 M) and the first frame
/// 24 % fewer, with the same `nib eval` figures on a 40-frame orbit.
fn flatten_sharp(n: Node, family: Family) -> Node {
    match n {
        Node::Op { op, kids, .. } => {
            let kids = kids.into_iter().map(|k| flatten_sharp(k, family));
            let kids: Vec<Node> = if matches!(op, Op::Union | Op::Intersection) {
                let mut flat = vec![];
                for k in kids {
                    match k {
                        Node::Op { op: o, kids: inner, .. } if o == op => flat.extend(inner),
                        k => flat.push(k),
                    }
                }
                flat
            } else {
                kids.collect()
            };
            Node::op(op, kids, family)
        }
        Node::Warp(w, c) => Node::Warp(w, Box::new(flatten_sharp(*c, family))),
        Node::Transform { fwd, t, inv, inv_t, child } => {
            Node::Transform { fwd, t, inv, inv_t, child: Box::new(flatten_sharp(*child, family)) }
        }
        leaf => leaf,
    }
}

/// A complete model: a tree, its family and iso-value; implements [`Field`].
#[derive(Clone, Debug)]
pub struct Model {
    root: Node,
    family: Family,
    iso: f64,
    bounds: Aabb,
    creases: bool,
    /// Whether ray marching bounds stretches by [`Field::range_on_segment`] ([`Field::has_ranges`]).
    ranges: bool,
    /// Whether the tree has no warp or SDF primitive, whose bounds are Lipschitz-widened
    /// values ([`Field::tight_ranges`]).
    tight: bool,
    /// Whether the region signature can be other than empty: the root, below its warps and
    /// transforms, is a sharp operator or an SDF primitive. Under a blend root (the seashell's,
    /// the stalagmite's) it is always 0, found without evaluating the tree.
    signed: bool,
}

impl Model {
    /// The root's BVH when the model is one blend of primitives of non-negative strength (the
    /// seashell's and the stalagmite's case), which [`Field::ray_list`] serves.
    fn flat_blend(&self) -> Option<&Bvh> {
        match &self.root {
            Node::Op { op: Op::Blend, bvh: Some(bvh), .. } if self.family == Family::Blob && bvh.nonneg() => Some(bvh),
            _ => None,
        }
    }

    /// A model from a tree. BlobTree iso defaults to 0.5, SDF iso to 0.
    ///
    /// A union whose child is a union takes that child's children as its own, and so does an
    /// intersection ([`flatten_sharp`]): the same field, with fewer levels to walk and one BVH
    /// over the lot.
    pub fn new(root: Node, family: Family, iso: Option<f64>) -> Model {
        let root = flatten_sharp(root, family);
        let iso = iso.unwrap_or(match family {
            Family::Blob => 0.5,
            Family::Sdf => 0.0,
        });
        let bounds = root.bounds();
        fn creases(n: &Node) -> bool {
            match n {
                Node::Blob(_) => false,
                // Primitives with sharp edges of their own (see `SdfPrim::facet`).
                Node::Sdf(p) => {
                    matches!(p, SdfPrim::Cylinder { .. }) || matches!(p, SdfPrim::Box { round, .. } if *round == 0.0)
                }
                Node::Op { op, kids, .. } => {
                    matches!(op, Op::Union | Op::Intersection | Op::Difference) || kids.iter().any(creases)
                }
                Node::Warp(_, c) | Node::Transform { child: c, .. } => creases(c),
            }
        }
        let creases = creases(&root);
        // A large blend of non-negative primitives: there the slopes of the dozens of supports
        // a box meets add up and Lipschitz strides hardly beat the fixed step, while the sum of
        // each primitive's greatest value over a stretch stays tight. Smaller and CSG trees
        // march as before (their strides work; on the goblet's rim the resampled stretches
        // cost recall).
        let ranges = family == Family::Blob
            && matches!(&root, Node::Op { op: Op::Blend, bvh: Some(b), .. } if b.nonneg() && b.len() >= RANGE_MIN_KIDS);
        fn tight(n: &Node) -> bool {
            match n {
                Node::Blob(_) => true,
                Node::Sdf(_) | Node::Warp(..) => false,
                Node::Op { kids, .. } => kids.iter().all(tight),
                Node::Transform { child, .. } => tight(child),
            }
        }
        let tight = tight(&root);
        fn signed(n: &Node) -> bool {
            match n {
                Node::Blob(_) => false,
                Node::Sdf(_) => true,
                Node::Op { op, .. } => matches!(op, Op::Union | Op::Intersection | Op::Difference),
                Node::Warp(_, c) | Node::Transform { child: c, .. } => signed(c),
            }
        }
        let signed = signed(&root);
        Model { root, family, iso, bounds, creases, ranges, tight, signed }
    }
    /// The tree.
    pub fn root(&self) -> &Node {
        &self.root
    }
    /// The family.
    pub fn family(&self) -> Family {
        self.family
    }
    /// The CSG region signature at `p` (see [`Field::region`]).
    pub fn region_at(&self, p: DVec3) -> u64 {
        if !self.signed {
            return 0;
        }
        self.root.eval_keyed(self.family, self.iso, p.to_array()).1.h
    }

    /// The region signature read from the root down: at every sharp operator, evaluate every
    /// child (no BVH query for which ones hold the point), then descend into the winner and
    /// evaluate its children again. The reference for [`Model::region_at`] in tests.
    pub fn region_brute_force(&self, p: DVec3) -> u64 {
        fn rec(n: &Node, fam: Family, iso: f64, p: &P3<f64>, h: &mut u64) {
            match n {
                Node::Op { op, kids, .. } => {
                    let blob = fam == Family::Blob;
                    let pick_max = match op {
                        Op::Union => blob,
                        Op::Intersection | Op::Difference => !blob,
                        _ => return,
                    };
                    let mut best: Option<(usize, f64)> = None;
                    for (i, k) in kids.iter().enumerate() {
                        let v = fold_prep(*op, blob, iso, k.eval(fam, iso, *p), i == 0);
                        if best.is_none_or(|(_, b)| if pick_max { v > b } else { v < b }) {
                            best = Some((i, v));
                        }
                    }
                    if let Some((i, _)) = best {
                        *h = h.wrapping_mul(PATH_PRIME).wrapping_add(i as u64 + 1);
                        rec(&kids[i], fam, iso, p, h);
                    }
                }
                Node::Warp(w, c) => rec(c, fam, iso, &warp_point(*w, p), h),
                Node::Transform { inv, inv_t, child, .. } => rec(child, fam, iso, &affine_c(p, inv, *inv_t), h),
                Node::Sdf(prim) => {
                    let r = prim.facet(pval(p));
                    if r != 0 {
                        *h = h.wrapping_mul(PATH_PRIME).wrapping_add(r);
                    }
                }
                Node::Blob(_) => {}
            }
        }
        let mut h = 0;
        rec(&self.root, self.family, self.iso, &p.to_array(), &mut h);
        h
    }

    /// Evaluate the tree without BVHs or box culling: the reference for tests.
    pub fn value_brute_force(&self, p: DVec3) -> f64 {
        fn rec(n: &Node, fam: Family, iso: f64, p: &P3<f64>) -> f64 {
            match n {
                Node::Op { op, kids, .. } => {
                    let mut acc = Acc::new(*op, fam, iso);
                    for k in kids {
                        acc.push(rec(k, fam, iso, p));
                    }
                    acc.finish()
                }
                Node::Warp(w, c) => rec(c, fam, iso, &warp_point(*w, p)),
                Node::Transform { inv, inv_t, child, .. } => rec(child, fam, iso, &affine_c(p, inv, *inv_t)),
                leaf => leaf.eval(fam, iso, *p),
            }
        }
        rec(&self.root, self.family, self.iso, &p.to_array())
    }
}

impl Field for Model {
    fn value(&self, p: DVec3) -> f64 {
        if self.family == Family::Blob && !self.bounds.contains(p) {
            return 0.0;
        }
        self.root.eval(self.family, self.iso, p.to_array())
    }
    fn jet(&self, p: DVec3) -> Jet {
        if self.family == Family::Blob && !self.bounds.contains(p) {
            return Jet::cst(0.0);
        }
        self.root.eval(self.family, self.iso, Jet::point(p))
    }
    fn grad(&self, p: DVec3) -> (f64, DVec3) {
        if self.family == Family::Blob && !self.bounds.contains(p) {
            return (0.0, DVec3::ZERO);
        }
        let j = self.root.eval(self.family, self.iso, Jet1::point(p));
        (j.v, j.grad())
    }
    fn grads(&self, xs: &[f64], ys: &[f64], zs: &[f64], vals: &mut [f64], grads: &mut [DVec3]) {
        debug_assert!(vals.len() == grads.len() && vals.len() <= xs.len());
        let mut pts = [[Jet1::cst(0.0); 3]; LANES];
        let mut tmp = [Jet1::cst(0.0); LANES];
        for (c, (v, g)) in vals.chunks_mut(LANES).zip(grads.chunks_mut(LANES)).enumerate() {
            let (o, n) = (c * LANES, v.len());
            for (l, p) in pts.iter_mut().enumerate().take(n) {
                *p = Jet1::point(DVec3::new(xs[o + l], ys[o + l], zs[o + l]));
            }
            self.root.eval_chunk(self.family, self.iso, &pts[..n], &mut tmp[..n]);
            for l in 0..n {
                v[l] = tmp[l].v;
                g[l] = tmp[l].grad();
            }
        }
    }
    fn bounds(&self) -> Aabb {
        self.bounds
    }
    fn iso(&self) -> f64 {
        self.iso
    }
    fn inside(&self) -> Inside {
        match self.family {
            Family::Blob => Inside::Above,
            Family::Sdf => Inside::Below,
        }
    }
    fn region(&self, p: DVec3) -> u64 {
        self.region_at(p)
    }
    fn jet_region(&self, p: DVec3) -> (Jet, u64) {
        // Outside the box the field is zero, but the region is what the tree says there.
        if !self.signed || (self.family == Family::Blob && !self.bounds.contains(p)) {
            return (self.jet(p), self.region_at(p));
        }
        // The winners are picked by the children's values, which jets compute with the scalar
        // path's operations: the same key as `region_at`.
        let (j, key) = self.root.eval_keyed(self.family, self.iso, Jet::point(p));
        (j, key.h)
    }
    fn grad_region(&self, p: DVec3) -> ((f64, DVec3), u64) {
        if !self.signed || (self.family == Family::Blob && !self.bounds.contains(p)) {
            return (self.grad(p), self.region_at(p));
        }
        let (j, key) = self.root.eval_keyed(self.family, self.iso, Jet1::point(p));
        ((j.v, j.grad()), key.h)
    }
    fn has_regions(&self) -> bool {
        true
    }
    fn has_creases(&self) -> bool {
        self.creases
    }
    fn lipschitz(&self, b: &Aabb) -> f64 {
        self.root.lipschitz(self.family, b)
    }
    fn lipschitz_capped(&self, b: &Aabb, cap: f64) -> f64 {
        self.root.lipschitz_capped(self.family, b, cap)
    }
    fn range_on_segment(&self, a: DVec3, b: DVec3) -> (f64, f64) {
        self.root.range_seg(self.family, self.iso, &Seg::new(a, b), f64::INFINITY)
    }
    fn range_on_segment_capped(&self, a: DVec3, b: DVec3, cap: f64) -> (f64, f64) {
        self.root.range_seg(self.family, self.iso, &Seg::new(a, b), cap)
    }
    fn has_ranges(&self) -> bool {
        self.ranges
    }
    fn tight_ranges(&self) -> bool {
        self.tight
    }
    fn lower_on_segment_capped(&self, a: DVec3, b: DVec3, cap: f64) -> f64 {
        // A flat blend of non-negative primitives: only a primitive whose support holds both
        // ends bounds the sum from below by more than 0 (the others' bound is exactly 0), and
        // every such one is listed in `a`'s grid cell, in the BVH's order. The terms are not
        // negative, so the sum may stop once past `cap`.
        if let (Some(bvh), Node::Op { kids, .. }) = (self.flat_blend(), &self.root) {
            if let Some(cell) = bvh.grid_cell(a) {
                let mut lo = 0.0;
                for &k in cell {
                    let k = k as usize;
                    lo += match bvh.blob_at(k) {
                        Some(p) => p.lower_on(a, b),
                        None => {
                            kids[bvh.order_at(k)].range_seg(self.family, self.iso, &Seg::new(a, b), f64::INFINITY).0
                        }
                    };
                    if lo > cap {
                        break;
                    }
                }
                return lo;
            }
        }
        self.range_on_segment(a, b).0
    }
    fn ray_list(&self, o: DVec3, d: DVec3, t0: f64, t1: f64, list: &mut RayList) -> bool {
        let Some(bvh) = self.flat_blend() else { return false };
        if !(t0 < t1 && t0.is_finite() && t1.is_finite()) {
            return false;
        }
        // Far above the rounding of `o + d·t` and of the slab test, in ray parameter.
        let margin = 1e-9 * (t0.abs() + t1.abs() + o.abs().max_element() / d.abs().max_element().max(1e-300));
        let inv = d.recip();
        let (lo, hi) = (t0 - margin, t1 + margin);
        let ray = ChordRay::new(o, d, bvh.reach(), margin);
        let chord = |c: DVec3, r: f64| match &ray {
            Some(ray) => sphere_chord(ray, c, r),
            None => Some((f64::NEG_INFINITY, f64::INFINITY)),
        };
        if inv.is_finite() {
            // The ray moves along every axis: no slab value can be NaN.
            list_ray(
                bvh,
                list,
                (lo, hi),
                |b| {
                    let (ta, tb) = ((b.min - o) * inv, (b.max - o) * inv);
                    (ta.min(tb).max_element() - margin, ta.max(tb).min_element() + margin)
                },
                chord,
            );
        } else {
            // An axis the ray does not move along gives ±∞ (all of the ray or none of it), or
            // NaN where the ray runs along a face: read as all of it.
            list_ray(
                bvh,
                list,
                (lo, hi),
                |b| {
                    let nan = |v: DVec3, x: f64| DVec3::select(v.is_nan_mask(), DVec3::splat(x), v);
                    let (ta, tb) = (nan((b.min - o) * inv, f64::NEG_INFINITY), nan((b.max - o) * inv, f64::INFINITY));
                    (ta.min(tb).max_element() - margin, ta.max(tb).min_element() + margin)
                },
                chord,
            );
        }
        true
    }
    fn range_along(&self, list: &RayList, ta: f64, tb: f64, cap: f64) -> (f64, f64) {
        let Some(bvh) = self.flat_blend() else {
            return self.range_on_segment_capped(list.at(ta), list.at(tb), cap);
        };
        // [`Node::range_seg`]'s flat-blend sum over the listed children that meet the stretch
        // (a superset of those whose boxes the segment meets: the others bound to 0).
        let seg = Seg::new(list.at(ta), list.at(tb));
        let capped = cap < f64::INFINITY;
        let (mut lo, mut hi) = (0.0, 0.0);
        for j in 0..list.ks.len() {
            if list.tin[j] > tb || list.tout[j] < ta {
                continue;
            }
            let Some(b) = bvh.blob_at(list.ks[j] as usize) else { continue };
            let (l, h) = if capped { (0.0, b.upper_on(&seg)) } else { b.range_on(&seg) };
            lo += l;
            hi += h;
            if hi > cap {
                return (f64::NEG_INFINITY, f64::INFINITY);
            }
        }
        (if capped { f64::NEG_INFINITY } else { lo }, hi)
    }
    fn values_along(&self, list: &RayList, (ta, tb): (f64, f64), xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
        let Some(bvh) = self.flat_blend() else { return self.values(xs, ys, zs, out) };
        let mut pts = [[0.0; 3]; LANES];
        let mut tmp = [0.0; LANES];
        for (c, chunk) in out.chunks_mut(LANES).enumerate() {
            let (o, n) = (c * LANES, chunk.len());
            for (l, p) in pts.iter_mut().enumerate().take(n) {
                *p = [xs[o + l], ys[o + l], zs[o + l]];
            }
            // [`Node::eval_chunk`]'s blend over a superset of the children whose boxes hold a
            // point, in the same ascending order: the others add exact zeros (a primitive is 0
            // outside its support, and its support inside its box), so the bits are the same.
            let mut acc = LaneAcc::new(Op::Blend, self.family, self.iso);
            for j in 0..list.ks.len() {
                if list.tin[j] > tb || list.tout[j] < ta {
                    continue;
                }
                let k = list.ks[j] as usize;
                match bvh.wyvill_at(k) {
                    // Wyvill points and segments (all of the seashell's and the stalagmite's
                    // children) in one lane loop with the support test as a select: the
                    // operations of `BlobPrim::falloff`, so the same bits.
                    Some(w) => {
                        for (v, p) in tmp[..n].iter_mut().zip(&pts[..n]) {
                            let d2 = if w.segment {
                                segment_d2_pre::<f64>(p, w.a, w.ab, w.l2, w.inv_l2)
                            } else {
                                len2(&sub_c(p, w.a))
                            };
                            let f = wyvill_w(d2, w);
                            *v = if d2 >= w.r2 { 0.0 } else { f };
                        }
                    }
                    None => {
                        let Some(b) = bvh.blob_at(k) else { continue };
                        <f64 as Lanes>::blob_lanes(b, &pts[..n], &mut tmp[..n], true);
                    }
                }
                acc.push(&tmp[..n]);
            }
            acc.finish(chunk);
        }
    }
    fn values(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
        let mut pts = [[0.0; 3]; LANES];
        for (c, chunk) in out.chunks_mut(LANES).enumerate() {
            let o = c * LANES;
            for (l, p) in pts.iter_mut().enumerate().take(chunk.len()) {
                *p = [xs[o + l], ys[o + l], zs[o + l]];
            }
            self.root.eval_chunk(self.family, self.iso, &pts[..chunk.len()], chunk);
        }
    }
    fn jets(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [Jet]) {
        let mut pts = [[Jet::cst(0.0); 3]; LANES];
        for (c, chunk) in out.chunks_mut(LANES).enumerate() {
            let o = c * LANES;
            for (l, p) in pts.iter_mut().enumerate().take(chunk.len()) {
                *p = Jet::point(DVec3::new(xs[o + l], ys[o + l], zs[o + l]));
            }
            self.root.eval_chunk(self.family, self.iso, &pts[..chunk.len()], chunk);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Every sample of a ray whose point is kept as inside a Wyvill point's support (its
        /// rounded `|p − c|²` under the rounded `R²`) lies within [`sphere_chord`]'s interval,
        /// with no margin in `t` from the caller: rays passing through, grazing the sphere
        /// within a millionth of its radius on either side, from near and far.
        #[test]
        fn sphere_chords_hold_every_sample_inside_the_support(
            c in (-3.0f64..3.0, -3.0f64..3.0, -3.0f64..3.0),
            r in 0.01f64..1.0,
            dir in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
            side in (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0),
            gap in prop_oneof![-1e-6f64..1e-6, -1e-13f64..1e-13, -0.9f64..0.2],
            back in 0.0f64..20.0,
            scale in prop::sample::select(vec![1.0, 1e-3, 7.5]),
        ) {
            let c = DVec3::new(c.0, c.1, c.2);
            let u = DVec3::new(dir.0, dir.1, dir.2).try_normalize().unwrap_or(DVec3::X);
            let n = DVec3::new(side.0, side.1, side.2).reject_from(u).try_normalize().unwrap_or_else(|| u.any_orthonormal_vector());
            // Closest approach at distance r(1 + gap) from the centre, `back` radii down the ray.
            let closest = c + n * (r * (1.0 + gap));
            let d = u * scale;
            let o = closest - d * (back * r / scale);
            let ray = ChordRay::new(o, d, c.abs().max_element() + r, 0.0).unwrap();
            let chord = sphere_chord(&ray, c, r);
            let t_close = back * r / scale;
            let r2 = r * r;
            // Samples over the true chord and a little past its ends (its half-length in `t`).
            let half = r * (1.0 - (1.0 + gap) * (1.0 + gap)).max(1e-24).sqrt() / scale;
            for k in -400i32..=400 {
                let t = t_close + (k as f64 / 400.0) * 1.2 * half;
                let p = o + d * t;
                if len2(&sub_c(&p.to_array(), c)) < r2 {
                    let (a, b) = chord.expect("a sample inside, but no chord");
                    prop_assert!(a <= t && t <= b, "sample t = {} outside [{}, {}]", t, a, b);
                }
            }
        }
    }
}
