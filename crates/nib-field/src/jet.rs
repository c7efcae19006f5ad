//! Forward-mode jets: exact value, gradient and Hessian ([`Jet`]), or value and gradient alone
//! ([`Jet1`], bit-identical to the first-order part of [`Jet`]).
//!
//! Every model node is written once, generically over [`Num`]. Evaluated with `f64` it gives the
//! value alone (the ray-marching hot path); evaluated with [`Jet`] it carries the gradient and the
//! Hessian with respect to the three input coordinates through every operation by the chain
//! rule, so derivatives are exact to rounding — no finite differences anywhere in the core.
//! Warps and transforms need no derivative code of their own: they map jets to jets.
//!
//! The arithmetic is `#[inline(always)]`: left to itself the compiler kept `len2` and the jet
//! products as calls taking 80-byte jets through memory in the primitives' inner loop (perf on
//! the stalagmite); inlining changes no floating-point operation, so no bits.

// Index loops over the fixed 3- and 6-element arrays read more clearly than zipped iterators.
#![allow(clippy::needless_range_loop)]

use glam::{DMat3, DVec3};
use std::ops::{Add, Div, Mul, Neg, Sub};

/// The scalar type model nodes are written against: `f64` (value only) or [`Jet`].
///
/// `max`/`min` pick one operand by value, so across a crease the derivative is that of the
/// dominating operand (a one-sided derivative, which is what CSG feature detection wants).
pub trait Num:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
{
    /// A constant (zero derivatives).
    fn cst(c: f64) -> Self;
    /// The value part.
    fn val(self) -> f64;
    /// Apply a scalar function given its value and first two derivatives at `self.val()`.
    fn chain(self, f: f64, df: f64, ddf: f64) -> Self;

    /// Square root; the derivative at 0 is taken as 0 (a subgradient), never infinite.
    fn sqrt(self) -> Self {
        let v = self.val();
        if v <= 0.0 {
            return self.chain(0.0, 0.0, 0.0);
        }
        let s = v.sqrt();
        self.chain(s, 0.5 / s, -0.25 / (s * v))
    }
    /// Sine.
    fn sin(self) -> Self {
        let (s, c) = self.val().sin_cos();
        self.chain(s, c, -s)
    }
    /// Cosine.
    fn cos(self) -> Self {
        let (s, c) = self.val().sin_cos();
        self.chain(c, -s, -c)
    }
    /// Exponential.
    fn exp(self) -> Self {
        let e = self.val().exp();
        self.chain(e, e, e)
    }
    /// `self^k` for `self ≥ 0`; at 0 the derivatives are 0 (for k > 1 they are).
    fn powf(self, k: f64) -> Self {
        let v = self.val();
        if v <= 0.0 {
            return self.chain(0.0, 0.0, 0.0);
        }
        let p = v.powf(k);
        self.chain(p, k * p / v, k * (k - 1.0) * p / (v * v))
    }
    /// Absolute value (derivative sign of the value; +1 at 0).
    fn abs(self) -> Self {
        if self.val() < 0.0 {
            -self
        } else {
            self
        }
    }
    /// The larger operand (ties go to `self`).
    fn max(self, o: Self) -> Self {
        if self.val() >= o.val() {
            self
        } else {
            o
        }
    }
    /// The smaller operand (ties go to `self`).
    fn min(self, o: Self) -> Self {
        if self.val() <= o.val() {
            self
        } else {
            o
        }
    }
    /// Clamp into `[lo, hi]`.
    fn clamp(self, lo: f64, hi: f64) -> Self {
        let v = self.val();
        if v < lo {
            Self::cst(lo)
        } else if v > hi {
            Self::cst(hi)
        } else {
            self
        }
    }
    /// Four-quadrant arctangent of `self / x`.
    fn atan2(self, x: Self) -> Self {
        // atan2(y, x) = atan(y/x) with derivative (x dy − y dx)/(x² + y²); built from the
        // primitives so second derivatives come for free.
        let (y0, x0) = (self.val(), x.val());
        let r2 = x0 * x0 + y0 * y0;
        if r2 == 0.0 {
            return Self::cst(0.0);
        }
        // Write atan2 = θ0 + atan(u) with u = (x0·y − y0·x)/(x0·x + y0·y), exact at the point.
        let num = self * x0 - x * y0;
        let den = self * y0 + x * x0;
        let u = num / den;
        let uv = u.val();
        let t = y0.atan2(x0) + uv.atan();
        let d1 = 1.0 / (1.0 + uv * uv);
        u.chain(t, d1, -2.0 * uv * d1 * d1)
    }
}

impl Num for f64 {
    #[inline(always)]
    fn cst(c: f64) -> Self {
        c
    }
    #[inline(always)]
    fn val(self) -> f64 {
        self
    }
    #[inline(always)]
    fn chain(self, f: f64, _df: f64, _ddf: f64) -> Self {
        f
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        if self <= 0.0 {
            0.0
        } else {
            f64::sqrt(self)
        }
    }
    #[inline(always)]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline(always)]
    fn powf(self, k: f64) -> Self {
        if self <= 0.0 {
            0.0
        } else {
            f64::powf(self, k)
        }
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        f64::atan2(self, x)
    }
}

/// Value, gradient and Hessian of a scalar function of three variables at one point.
///
/// The Hessian is stored as its six distinct entries `[xx, xy, xz, yy, yz, zz]`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Jet {
    /// The value.
    pub v: f64,
    /// The gradient.
    pub g: [f64; 3],
    /// The symmetric Hessian, `[xx, xy, xz, yy, yz, zz]`.
    pub h: [f64; 6],
}

impl Jet {
    /// The jet of coordinate `axis` (0, 1, 2) at value `x`: gradient `e_axis`, Hessian 0.
    pub fn var(x: f64, axis: usize) -> Jet {
        let mut g = [0.0; 3];
        g[axis] = 1.0;
        Jet { v: x, g, h: [0.0; 6] }
    }
    /// The three coordinate jets of a point.
    pub fn point(p: DVec3) -> [Jet; 3] {
        [Jet::var(p.x, 0), Jet::var(p.y, 1), Jet::var(p.z, 2)]
    }
    /// The gradient as a vector.
    pub fn grad(&self) -> DVec3 {
        DVec3::from_array(self.g)
    }
    /// The Hessian as a matrix.
    pub fn hess(&self) -> DMat3 {
        let h = &self.h;
        DMat3::from_cols(DVec3::new(h[0], h[1], h[2]), DVec3::new(h[1], h[3], h[4]), DVec3::new(h[2], h[4], h[5]))
    }
    /// This jet times a constant, plus a constant: `a·self + b`.
    pub fn affine(self, a: f64, b: f64) -> Jet {
        let mut r = self * a;
        r.v += b;
        r
    }
}

#[inline(always)]
fn outer_sym(a: &[f64; 3], b: &[f64; 3]) -> [f64; 6] {
    // a bᵀ + b aᵀ, the symmetric part that a product rule produces.
    [
        2.0 * a[0] * b[0],
        a[0] * b[1] + a[1] * b[0],
        a[0] * b[2] + a[2] * b[0],
        2.0 * a[1] * b[1],
        a[1] * b[2] + a[2] * b[1],
        2.0 * a[2] * b[2],
    ]
}

impl Add for Jet {
    type Output = Jet;
    #[inline(always)]
    fn add(self, o: Jet) -> Jet {
        let mut r = self;
        r.v += o.v;
        for i in 0..3 {
            r.g[i] += o.g[i];
        }
        for i in 0..6 {
            r.h[i] += o.h[i];
        }
        r
    }
}
impl Sub for Jet {
    type Output = Jet;
    #[inline(always)]
    fn sub(self, o: Jet) -> Jet {
        self + (-o)
    }
}
impl Neg for Jet {
    type Output = Jet;
    #[inline(always)]
    fn neg(self) -> Jet {
        self * -1.0
    }
}
impl Mul for Jet {
    type Output = Jet;
    #[inline(always)]
    fn mul(self, o: Jet) -> Jet {
        let os = outer_sym(&self.g, &o.g);
        let mut r = Jet { v: self.v * o.v, g: [0.0; 3], h: [0.0; 6] };
        for i in 0..3 {
            r.g[i] = self.v * o.g[i] + o.v * self.g[i];
        }
        for i in 0..6 {
            r.h[i] = self.v * o.h[i] + o.v * self.h[i] + os[i];
        }
        r
    }
}
impl Div for Jet {
    type Output = Jet;
    #[inline(always)]
    fn div(self, o: Jet) -> Jet {
        let inv = 1.0 / o.v;
        self * o.chain(inv, -inv * inv, 2.0 * inv * inv * inv)
    }
}
impl Add<f64> for Jet {
    type Output = Jet;
    #[inline(always)]
    fn add(mut self, c: f64) -> Jet {
        self.v += c;
        self
    }
}
impl Sub<f64> for Jet {
    type Output = Jet;
    #[inline(always)]
    fn sub(mut self, c: f64) -> Jet {
        self.v -= c;
        self
    }
}
impl Mul<f64> for Jet {
    type Output = Jet;
    #[inline(always)]
    fn mul(mut self, c: f64) -> Jet {
        self.v *= c;
        for g in &mut self.g {
            *g *= c;
        }
        for h in &mut self.h {
            *h *= c;
        }
        self
    }
}

impl Num for Jet {
    #[inline(always)]
    fn cst(c: f64) -> Self {
        Jet { v: c, g: [0.0; 3], h: [0.0; 6] }
    }
    #[inline(always)]
    fn val(self) -> f64 {
        self.v
    }
    #[inline(always)]
    fn chain(self, f: f64, df: f64, ddf: f64) -> Self {
        let gg = outer_sym(&self.g, &self.g);
        let mut r = Jet { v: f, g: [0.0; 3], h: [0.0; 6] };
        for i in 0..3 {
            r.g[i] = df * self.g[i];
        }
        for i in 0..6 {
            r.h[i] = df * self.h[i] + 0.5 * ddf * gg[i];
        }
        r
    }
}

/// Value and gradient of a scalar function of three variables at one point: the first-order
/// part of a [`Jet`], for callers that need no Hessian (Newton projection, normals, depth tests).
///
/// Every operation does the value and gradient arithmetic of the matching [`Jet`] operation, in
/// the same order, and nothing else (the Hessian never feeds back into value or gradient), so a
/// model evaluated with `Jet1` gives exactly the bits of `Jet::v` and `Jet::g` — only faster.
/// Rust never contracts `a * b + c` into a fused multiply-add, so no rounding differs.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Jet1 {
    /// The value.
    pub v: f64,
    /// The gradient.
    pub g: [f64; 3],
}

impl Jet1 {
    /// The jet of coordinate `axis` (0, 1, 2) at value `x`: gradient `e_axis`.
    pub fn var(x: f64, axis: usize) -> Jet1 {
        let mut g = [0.0; 3];
        g[axis] = 1.0;
        Jet1 { v: x, g }
    }
    /// The three coordinate jets of a point.
    pub fn point(p: DVec3) -> [Jet1; 3] {
        [Jet1::var(p.x, 0), Jet1::var(p.y, 1), Jet1::var(p.z, 2)]
    }
    /// The gradient as a vector.
    pub fn grad(&self) -> DVec3 {
        DVec3::from_array(self.g)
    }
}

impl From<Jet> for Jet1 {
    /// The first-order part of a second-order jet.
    fn from(j: Jet) -> Jet1 {
        Jet1 { v: j.v, g: j.g }
    }
}

// The operations below mirror those of `Jet` line by line (same operands, same order) with the
// Hessian terms dropped: that is what makes the results bit-identical.
impl Add for Jet1 {
    type Output = Jet1;
    #[inline(always)]
    fn add(self, o: Jet1) -> Jet1 {
        let mut r = self;
        r.v += o.v;
        for i in 0..3 {
            r.g[i] += o.g[i];
        }
        r
    }
}
impl Sub for Jet1 {
    type Output = Jet1;
    #[inline(always)]
    fn sub(self, o: Jet1) -> Jet1 {
        self + (-o)
    }
}
impl Neg for Jet1 {
    type Output = Jet1;
    #[inline(always)]
    fn neg(self) -> Jet1 {
        self * -1.0
    }
}
impl Mul for Jet1 {
    type Output = Jet1;
    #[inline(always)]
    fn mul(self, o: Jet1) -> Jet1 {
        let mut r = Jet1 { v: self.v * o.v, g: [0.0; 3] };
        for i in 0..3 {
            r.g[i] = self.v * o.g[i] + o.v * self.g[i];
        }
        r
    }
}
impl Div for Jet1 {
    type Output = Jet1;
    #[inline(always)]
    fn div(self, o: Jet1) -> Jet1 {
        let inv = 1.0 / o.v;
        self * o.chain(inv, -inv * inv, 0.0)
    }
}
impl Add<f64> for Jet1 {
    type Output = Jet1;
    #[inline(always)]
    fn add(mut self, c: f64) -> Jet1 {
        self.v += c;
        self
    }
}
impl Sub<f64> for Jet1 {
    type Output = Jet1;
    #[inline(always)]
    fn sub(mut self, c: f64) -> Jet1 {
        self.v -= c;
        self
    }
}
impl Mul<f64> for Jet1 {
    type Output = Jet1;
    #[inline(always)]
    fn mul(mut self, c: f64) -> Jet1 {
        self.v *= c;
        for g in &mut self.g {
            *g *= c;
        }
        self
    }
}

impl Num for Jet1 {
    #[inline(always)]
    fn cst(c: f64) -> Self {
        Jet1 { v: c, g: [0.0; 3] }
    }
    #[inline(always)]
    fn val(self) -> f64 {
        self.v
    }
    #[inline(always)]
    fn chain(self, f: f64, df: f64, _ddf: f64) -> Self {
        let mut r = Jet1 { v: f, g: [0.0; 3] };
        for i in 0..3 {
            r.g[i] = df * self.g[i];
        }
        r
    }
}

/// A point whose coordinates are [`Num`]s.
pub type P3<T> = [T; 3];

/// Dot product of a [`P3`] with a constant vector.
#[inline(always)]
pub fn dot_c<T: Num>(p: &P3<T>, d: DVec3) -> T {
    p[0] * d.x + p[1] * d.y + p[2] * d.z
}

/// Squared length of a [`P3`].
#[inline(always)]
pub fn len2<T: Num>(p: &P3<T>) -> T {
    p[0] * p[0] + p[1] * p[1] + p[2] * p[2]
}

/// `p − c` for a constant point `c`.
#[inline(always)]
pub fn sub_c<T: Num>(p: &P3<T>, c: DVec3) -> P3<T> {
    [p[0] - c.x, p[1] - c.y, p[2] - c.z]
}

/// `M p + t` for a constant matrix and offset.
#[inline(always)]
pub fn affine_c<T: Num>(p: &P3<T>, m: &DMat3, t: DVec3) -> P3<T> {
    let r = |row: DVec3, off: f64| p[0] * row.x + p[1] * row.y + p[2] * row.z + off;
    let mt = m.transpose();
    [r(mt.x_axis, t.x), r(mt.y_axis, t.y), r(mt.z_axis, t.z)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd_check(f: impl Fn(P3<Jet>) -> Jet, g: impl Fn(DVec3) -> f64, p: DVec3) {
        let j = f(Jet::point(p));
        assert!((j.v - g(p)).abs() < 1e-12);
        let h = 1e-5;
        for a in 0..3 {
            let mut e = DVec3::ZERO;
            e[a] = h;
            let d = (g(p + e) - g(p - e)) / (2.0 * h);
            assert!((d - j.g[a]).abs() < 1e-6 * (1.0 + d.abs()), "grad {a}: {d} vs {}", j.g[a]);
        }
    }

    #[test]
    fn atan2_matches_std_and_derivative() {
        let f = |p: P3<Jet>| p[1].atan2(p[0]);
        let g = |p: DVec3| p.y.atan2(p.x);
        for p in [DVec3::new(1.0, 2.0, 0.0), DVec3::new(-1.0, 0.5, 0.0), DVec3::new(-1.0, -0.5, 3.0)] {
            fd_check(f, g, p);
        }
    }

    #[test]
    fn product_and_quotient_hessian() {
        // f = x y / (1 + z²): Hessian entry xy = 1/(1+z²).
        let p = DVec3::new(0.3, -0.7, 0.5);
        let j = {
            let [x, y, z] = Jet::point(p);
            x * y / (z * z + 1.0)
        };
        assert!((j.h[1] - 1.0 / 1.25).abs() < 1e-14);
        assert!(j.h[0].abs() < 1e-14 && j.h[3].abs() < 1e-14);
    }
}
