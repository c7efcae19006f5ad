//! Curvature of an implicit surface from its exact Hessian.
//!
//! The shape operator is the tangent-projected Hessian `S = P Hφ P / |∇φ|`, `P = I − n nᵀ`
//! ([VB10] §5 after Kindlmann et al. 2003; [F05] Eq. 5 for the mean curvature). With the
//! outward orientation of [`Surface`], curvatures are positive where the surface bends away
//! from its outward normal: a sphere of radius r has `κ1 = κ2 = 1/r`.
//!
//! Umbilics (`κ1 = κ2`) have no principal directions; they are reported with
//! [`Curvature::umbilic`] and an arbitrary (but deterministic) tangent frame instead of NaN.

use crate::field::{Local, Surface};
use glam::DVec3;

/// Curvature at one surface point.
#[derive(Clone, Copy, Debug)]
pub struct Curvature {
    /// Outward unit normal.
    pub normal: DVec3,
    /// Larger principal curvature.
    pub k1: f64,
    /// Smaller principal curvature.
    pub k2: f64,
    /// Unit direction of `k1` (tangent).
    pub d1: DVec3,
    /// Unit direction of `k2` (tangent, `normal × d1`).
    pub d2: DVec3,
    /// True when `|κ1 − κ2|` is below the tolerance: `d1`, `d2` are then arbitrary.
    pub umbilic: bool,
}

impl Curvature {
    /// Mean curvature `(κ1 + κ2)/2`.
    pub fn mean(&self) -> f64 {
        0.5 * (self.k1 + self.k2)
    }
    /// Gaussian curvature `κ1 κ2`.
    pub fn gaussian(&self) -> f64 {
        self.k1 * self.k2
    }
    /// Normal curvature in the tangent direction `t` (Euler's formula).
    pub fn normal_curvature(&self, t: DVec3) -> f64 {
        let c = t.dot(self.d1);
        let s = t.dot(self.d2);
        let n2 = (c * c + s * s).max(1e-300);
        (self.k1 * c * c + self.k2 * s * s) / n2
    }
}

/// A deterministic orthonormal tangent basis for unit `n` (Duff et al. 2017).
pub fn tangent_basis(n: DVec3) -> (DVec3, DVec3) {
    let s = 1f64.copysign(n.z);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    let t1 = DVec3::new(1.0 + s * n.x * n.x * a, s * b, -s * n.x);
    let t2 = DVec3::new(b, s + n.y * n.y * a, -n.y);
    (t1, t2)
}

/// Relative tolerance under which two principal curvatures count as equal.
pub const UMBILIC_TOL: f64 = 1e-7;

/// Curvature from a local jet. `None` where the gradient vanishes or is not finite.
pub fn curvature_of(l: &Local) -> Option<Curvature> {
    let gl = l.grad.length();
    if !(gl > 1e-300) || !gl.is_finite() || !l.hess.is_finite() {
        return None;
    }
    let n = l.grad / gl;
    let (t1, t2) = tangent_basis(n);
    let h = l.hess;
    let a = t1.dot(h * t1) / gl;
    let b = t1.dot(h * t2) / gl;
    let c = t2.dot(h * t2) / gl;
    let m = 0.5 * (a + c);
    let half = 0.5 * (a - c);
    let disc = (half * half + b * b).sqrt();
    let k1 = m + disc;
    let k2 = m - disc;
    let scale = a.abs() + b.abs() + c.abs();
    let umbilic = disc <= UMBILIC_TOL * scale || scale == 0.0;
    let d1 = if umbilic {
        t1
    } else if half >= 0.0 {
        // Eigenvector of [[a, b], [b, c]] for k1, the better-conditioned of the two forms.
        (t1 * (half + disc) + t2 * b).normalize()
    } else {
        (t1 * b + t2 * (disc - half)).normalize()
    };
    let d2 = n.cross(d1);
    Some(Curvature { normal: n, k1, k2, d1, d2, umbilic })
}

impl Surface<'_> {
    /// Curvature at `p` (assumed on or near the surface).
    pub fn curvature(&self, p: DVec3) -> Option<Curvature> {
        curvature_of(&self.local(p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tangent_basis_is_orthonormal() {
        for n in [DVec3::X, DVec3::Y, DVec3::Z, -DVec3::Z, DVec3::new(1.0, 2.0, -3.0).normalize()] {
            let (a, b) = tangent_basis(n);
            assert!(a.dot(n).abs() < 1e-15 && b.dot(n).abs() < 1e-15 && a.dot(b).abs() < 1e-15);
            assert!((a.length() - 1.0).abs() < 1e-15 && (b.length() - 1.0).abs() < 1e-15);
        }
    }
}
