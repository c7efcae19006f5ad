//! The fitted triharmonic HRBF ([VB10] Appendix A) as a [`Field`].
//!
//! `f(x) = s · g((x − c)/s)`, `g(y) = Σⱼ αⱼ |y − yⱼ|³ − ⟨βⱼ, 3|y − yⱼ|(y − yⱼ)⟩ + b + ⟨a, y⟩`,
//! where the fit works in normalised coordinates `y` (centre `c`, scale `s`) for conditioning;
//! the factor `s` keeps `∇f = ∇g`, so `∇f(xᵢ) = nᵢ` in world units and `f` has the units of
//! distance near the surface. Negative inside ([`Inside::Below`]), iso-value 0.
//!
//! Evaluation is exact: value, gradient and Hessian come from the closed-form derivatives
//! of the kernel. With `d = y − yⱼ`, `r = |d|`, `k = ⟨βⱼ, d⟩`:
//! `∇ = c₀ d − 3r βⱼ` and `H = c₀ I + c₁ d dᵀ − (3/r)(βⱼ dᵀ + d βⱼᵀ)` with
//! `c₀ = 3(αⱼ r − k/r)`, `c₁ = (3/r)(αⱼ + k/r²)`; every `1/r` term is set to 0 at a centre,
//! where the Hessian of `|x|³` is 0 and the β-term's Hessian has no limit (it is bounded).
//!
//! The centres are stored as structure-of-arrays padded to a multiple of 8 with zero
//! coefficients, and each point sums over the centres in 8 independent lanes, a loop the
//! compiler vectorises. The single-point calls and the batch calls run the same code, so
//! they agree to the bit. The kernels are compiled for the baseline target and for AVX2,
//! picked at run time. Cost is O(N) per point and no far-field expansion is implemented: for
//! large N use [`crate::pou`], where a point only sees the few local fits whose balls hold it.

use glam::DVec3;
use nib_field::{Aabb, Field, Inside, Jet};

const L: usize = 8;

/// `L` centres with their coefficients, structure-of-arrays inside the block so that the
/// lane loops below index fixed-size arrays (no bounds checks, so they vectorise).
#[derive(Clone, Debug, Default)]
pub(crate) struct Block {
    cx: [f64; L],
    cy: [f64; L],
    cz: [f64; L],
    al: [f64; L],
    bx: [f64; L],
    by: [f64; L],
    bz: [f64; L],
}

/// A triharmonic HRBF with a degree-1 polynomial, fitted by [`crate::fit::fit_dense`].
#[derive(Clone, Debug)]
pub struct Hrbf {
    pub(crate) centre: DVec3,
    pub(crate) scale: f64,
    pub(crate) inv_scale: f64,
    pub(crate) n: usize,
    /// Centres and coefficients in blocks of `L` (the last block padded with zeros).
    pub(crate) blocks: Vec<Block>,
    /// `[b, a.x, a.y, a.z]` in normalised coordinates.
    pub(crate) poly: [f64; 4],
    pub(crate) bounds: Aabb,
}

impl Hrbf {
    /// Builds from normalised centres and coefficients `[α, βx, βy, βz]` per centre.
    pub(crate) fn from_parts(
        centre: DVec3,
        scale: f64,
        ys: &[DVec3],
        coef: &[f64],
        poly: [f64; 4],
        bounds: Aabb,
    ) -> Hrbf {
        let n = ys.len();
        let mut blocks = vec![Block::default(); n.div_ceil(L)];
        for (j, y) in ys.iter().enumerate() {
            let (b, l) = (&mut blocks[j / L], j % L);
            b.cx[l] = y.x;
            b.cy[l] = y.y;
            b.cz[l] = y.z;
            b.al[l] = coef[4 * j];
            b.bx[l] = coef[4 * j + 1];
            b.by[l] = coef[4 * j + 2];
            b.bz[l] = coef[4 * j + 3];
        }
        Hrbf { centre, scale, inv_scale: 1.0 / scale, n, blocks, poly, bounds }
    }

    /// Number of centres (samples).
    pub fn len(&self) -> usize {
        self.n
    }
    /// True when there are no centres (never, for a fitted surface).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
    /// The centres in world coordinates.
    pub fn centres(&self) -> Vec<DVec3> {
        (0..self.n)
            .map(|j| {
                let (b, l) = (&self.blocks[j / L], j % L);
                self.centre + self.scale * DVec3::new(b.cx[l], b.cy[l], b.cz[l])
            })
            .collect()
    }
    /// The coefficients `(αⱼ, βⱼ)` in normalised coordinates and the polynomial `[b, a]`.
    pub fn coefficients(&self) -> (Vec<(f64, DVec3)>, [f64; 4]) {
        let c = (0..self.n)
            .map(|j| {
                let (b, l) = (&self.blocks[j / L], j % L);
                (b.al[l], DVec3::new(b.bx[l], b.by[l], b.bz[l]))
            })
            .collect();
        (c, self.poly)
    }

    /// `g(y)` in normalised coordinates.
    #[inline]
    pub(crate) fn value_n(&self, y: DVec3) -> f64 {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F (checked just above).
                return unsafe { value_avx512(self, y) };
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                return unsafe { value_avx2(self, y) };
            }
        }
        value_kernel(self, y)
    }

    /// `g`, `∇g`, `Hg` in normalised coordinates (Hessian as `[xx, xy, xz, yy, yz, zz]`).
    #[inline]
    pub(crate) fn jet_n(&self, y: DVec3) -> Jet {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F (checked just above).
                return unsafe { jet_avx512(self, y) };
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                return unsafe { jet_avx2(self, y) };
            }
        }
        jet_kernel(self, y)
    }
    /// Normalised coordinates of a world point.
    #[inline]
    pub(crate) fn to_local(&self, p: DVec3) -> DVec3 {
        (p - self.centre) * self.inv_scale
    }

    /// World jet from a normalised one: `f = s g`, `∇f = ∇g`, `Hf = Hg / s`.
    #[inline]
    pub(crate) fn world_jet(&self, j: Jet) -> Jet {
        Jet { v: j.v * self.scale, g: j.g, h: j.h.map(|h| h * self.inv_scale) }
    }
}

// The kernels are written once and compiled twice: for the baseline target and with AVX2
// (chosen at run time). No FMA contraction happens in either, so both give the same bits.
#[inline(always)]
fn value_kernel(h: &Hrbf, y: DVec3) -> f64 {
    let mut acc = [0.0; L];
    for b in &h.blocks {
        for l in 0..L {
            let dx = y.x - b.cx[l];
            let dy = y.y - b.cy[l];
            let dz = y.z - b.cz[l];
            let r2 = dx * dx + dy * dy + dz * dz;
            let r = r2.sqrt();
            let k = b.bx[l] * dx + b.by[l] * dy + b.bz[l] * dz;
            acc[l] += r * (b.al[l] * r2 - 3.0 * k);
        }
    }
    let s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    s + h.poly[0] + h.poly[1] * y.x + h.poly[2] * y.y + h.poly[3] * y.z
}

#[inline(always)]
fn jet_kernel(h: &Hrbf, y: DVec3) -> Jet {
    // Ten accumulators of L lanes: value, gradient (3), Hessian (6). Every accumulator is its
    // own named array and each stage a lane loop over fixed arrays with no indirection: with
    // arrays of arrays (or arrays of references) LLVM left most of the body scalar.
    let mut av = [0.0; L];
    let (mut gx, mut gy, mut gz) = ([0.0; L], [0.0; L], [0.0; L]);
    let (mut hxx, mut hxy, mut hxz, mut hyy, mut hyz, mut hzz) =
        ([0.0; L], [0.0; L], [0.0; L], [0.0; L], [0.0; L], [0.0; L]);
    for b in &h.blocks {
        for l in 0..L {
            let dx = y.x - b.cx[l];
            let dy = y.y - b.cy[l];
            let dz = y.z - b.cz[l];
            let r2 = dx * dx + dy * dy + dz * dz;
            let r = r2.sqrt();
            let (ux, uy, uz) = (b.bx[l], b.by[l], b.bz[l]);
            let k = ux * dx + uy * dy + uz * dz;
            // 1/r, and 0 at a centre.
            let ir = if r > 0.0 { 1.0 / r } else { 0.0 };
            let a = b.al[l];
            let c0 = 3.0 * (a * r - k * ir);
            let c1 = 3.0 * ir * (a + k * ir * ir);
            let c2 = -3.0 * ir;
            let r3 = 3.0 * r;
            av[l] += r * (a * r2 - 3.0 * k);
            gx[l] += c0 * dx - r3 * ux;
            gy[l] += c0 * dy - r3 * uy;
            gz[l] += c0 * dz - r3 * uz;
            hxx[l] += c0 + c1 * dx * dx + c2 * (ux * dx + ux * dx);
            hxy[l] += c1 * dx * dy + c2 * (ux * dy + uy * dx);
            hxz[l] += c1 * dx * dz + c2 * (ux * dz + uz * dx);
            hyy[l] += c0 + c1 * dy * dy + c2 * (uy * dy + uy * dy);
            hyz[l] += c1 * dy * dz + c2 * (uy * dz + uz * dy);
            hzz[l] += c0 + c1 * dz * dz + c2 * (uz * dz + uz * dz);
        }
    }
    let sum = |a: &[f64; L]| ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]));
    let p = &h.poly;
    Jet {
        v: sum(&av) + p[0] + p[1] * y.x + p[2] * y.y + p[3] * y.z,
        g: [sum(&gx) + p[1], sum(&gy) + p[2], sum(&gz) + p[3]],
        h: [sum(&hxx), sum(&hxy), sum(&hxz), sum(&hyy), sum(&hyz), sum(&hzz)],
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn value_avx2(h: &Hrbf, y: DVec3) -> f64 {
    value_kernel(h, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn jet_avx2(h: &Hrbf, y: DVec3) -> Jet {
    jet_kernel(h, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn value_avx512(h: &Hrbf, y: DVec3) -> f64 {
    value_kernel(h, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn jet_avx512(h: &Hrbf, y: DVec3) -> Jet {
    jet_kernel(h, y)
}

impl Field for Hrbf {
    fn value(&self, p: DVec3) -> f64 {
        self.scale * self.value_n(self.to_local(p))
    }
    fn jet(&self, p: DVec3) -> Jet {
        self.world_jet(self.jet_n(self.to_local(p)))
    }
    fn bounds(&self) -> Aabb {
        self.bounds
    }
    fn iso(&self) -> f64 {
        0.0
    }
    fn inside(&self) -> Inside {
        Inside::Below
    }
    fn has_creases(&self) -> bool {
        // A sum of C² kernels: smooth everywhere.
        false
    }
    fn values(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.value(DVec3::new(xs[i], ys[i], zs[i]));
        }
    }
    fn jets(&self, xs: &[f64], ys: &[f64], zs: &[f64], out: &mut [Jet]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.jet(DVec3::new(xs[i], ys[i], zs[i]));
        }
    }
}
