//! Radial kernels and their derivatives.
//!
//! - The triharmonic `ψ(x) = |x|³` of [VB10] Appendix A: `∇ψ = 3|x| x`,
//!   `Hψ = 3(|x| I + x xᵀ/|x|)`, `Hψ(0) = 0`.
//! - The Wendland function `φ(r) = (1 − r/ρ)⁴₊ (4r/ρ + 1)` ([VB10] §7, Wendland 1995): C² and
//!   positive definite in R³, zero beyond `ρ`. Used as the PoU weight and as the compact kernel
//!   of [`crate::wendland`].
//!
//! Everything here is closed form; where a derivative has a removable `1/r` factor it is
//! written so that it stays finite (and is set to its limit or to 0) at `r = 0`.

use glam::{DMat3, DVec3};

/// The 4×4 Hermite block `[ψ, −∇ψᵀ; ∇ψ, −Hψ](d)` of the interpolation matrix for the pair
/// `d = xᵢ − xⱼ`, row-major (row 0 is the value condition, rows 1–3 the gradient).
#[inline]
pub fn triharmonic_block(d: DVec3) -> [[f64; 4]; 4] {
    let r2 = d.length_squared();
    let r = r2.sqrt();
    let ir = if r2 > 0.0 { 1.0 / r } else { 0.0 };
    let g = 3.0 * r * d;
    let dd = [d.x, d.y, d.z];
    let mut b = [[0.0; 4]; 4];
    b[0][0] = r2 * r;
    for k in 0..3 {
        b[0][k + 1] = -g[k];
        b[k + 1][0] = g[k];
        for l in 0..3 {
            let h = 3.0 * ir * dd[k] * dd[l] + if k == l { 3.0 * r } else { 0.0 };
            b[k + 1][l + 1] = -h;
        }
    }
    b
}

/// Wendland weight `φ(|x|)` with support `rho`, its gradient and Hessian at offset `x`.
/// Zero (all three) for `|x| ≥ rho`.
#[inline]
pub fn wendland_jet(x: DVec3, rho: f64) -> (f64, DVec3, DMat3) {
    let r2 = x.length_squared();
    let ir2 = 1.0 / (rho * rho);
    if r2 >= rho * rho {
        return (0.0, DVec3::ZERO, DMat3::ZERO);
    }
    let r = r2.sqrt();
    let t = r / rho;
    let s = 1.0 - t;
    let s2 = s * s;
    let v = s2 * s2 * (4.0 * t + 1.0);
    // φ'(r)/r = −20 (1−t)³ / ρ², smooth at 0.
    let a = -20.0 * s2 * s * ir2;
    // (φ'' − φ'/r)/r² = 60 (1−t)² / (ρ³ r); times x xᵀ it is bounded, so use x xᵀ/r.
    let b = if r > 0.0 { 60.0 * s2 * ir2 / (rho * r) } else { 0.0 };
    let h = DMat3::from_diagonal(DVec3::splat(a)) + b * outer(x, x);
    (v, a * x, h)
}

/// `φ`, `∇φ`, `Hφ` and the contraction `Σₘ βₘ ∂ₘ Hφ` (needed for the Hessian of the
/// `−⟨β, ∇φ⟩` term) of the Wendland function at offset `x`.
#[inline]
pub fn wendland_jet3(x: DVec3, rho: f64, beta: DVec3) -> (f64, DVec3, DMat3, DMat3) {
    let (v, g, h) = wendland_jet(x, rho);
    let r2 = x.length_squared();
    if r2 >= rho * rho || r2 == 0.0 {
        return (v, g, h, DMat3::ZERO);
    }
    let r = r2.sqrt();
    let t = r / rho;
    let s = 1.0 - t;
    let r3 = rho * rho * rho;
    // Hφ = A(r) I + B(r) x xᵀ with A = −20 s³/ρ², B = 60 s²/(ρ³ r).
    // ∂ₘ: A'/r = B; B'/r = −60/ρ³ · s (2/(ρ r²) + s/r³).
    let b = 60.0 * s * s / (r3 * r);
    let bp_r = -60.0 / r3 * s * (2.0 / (rho * r2) + s / (r2 * r));
    let bx = beta.dot(x);
    let t3 =
        DMat3::from_diagonal(DVec3::splat(b * bx)) + (bp_r * bx) * outer(x, x) + b * (outer(beta, x) + outer(x, beta));
    (v, g, h, t3)
}

/// `a bᵀ`.
#[inline]
pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triharmonic_blocks_make_a_symmetric_matrix() {
        // Block (i, j) at d must be the transpose of block (j, i) at −d.
        let d = DVec3::new(0.3, -0.7, 0.2);
        let (a, b) = (triharmonic_block(d), triharmonic_block(-d));
        for r in 0..4 {
            for c in 0..4 {
                assert!((a[r][c] - b[c][r]).abs() < 1e-15);
            }
        }
        assert_eq!(triharmonic_block(DVec3::ZERO), [[0.0; 4]; 4]);
    }

    #[test]
    fn wendland_derivatives_match_finite_differences() {
        let rho = 1.7;
        let beta = DVec3::new(0.4, -1.1, 0.6);
        let h = 1e-6;
        for x in [DVec3::new(0.3, 0.2, -0.5), DVec3::new(-1.0, 0.6, 0.4), DVec3::new(0.01, 0.0, 0.02)] {
            let (v, g, hm, t3) = wendland_jet3(x, rho, beta);
            assert!(v > 0.0 && v < 1.0);
            for a in 0..3 {
                let e = DVec3::AXES[a] * h;
                let fd = (wendland_jet(x + e, rho).0 - wendland_jet(x - e, rho).0) / (2.0 * h);
                assert!((fd - g[a]).abs() < 1e-7, "grad");
                let fdg = (wendland_jet(x + e, rho).1 - wendland_jet(x - e, rho).1) / (2.0 * h);
                assert!((fdg - hm.col(a)).length() < 1e-6, "hess");
            }
            // Σₘ βₘ ∂ₘ H: the directional derivative of H along β.
            let fdt = (wendland_jet(x + beta * h, rho).2 - wendland_jet(x - beta * h, rho).2) * (0.5 / h);
            for c in 0..3 {
                assert!((fdt.col(c) - t3.col(c)).length() < 1e-5, "third derivative");
            }
        }
        assert_eq!(wendland_jet(DVec3::new(rho, 0.0, 0.0), rho).0, 0.0);
    }
}
