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
//! they agree to the bit. The kernels are compiled for the baseline target and for AVX2, and,
//! with the crate feature `avx512` (needs Rust 1.89, above the workspace's MSRV), written
//! with AVX-512 intrinsics; the variant is picked at run time. None contracts to FMA, and all
//! do the same operations in the same order, so all give the same bits (tested).
//! Cost is O(N) per point and no far-field expansion is implemented: for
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
            #[cfg(feature = "avx512")]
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
            #[cfg(feature = "avx512")]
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
// (chosen at run time); the optional AVX-512 versions below spell out the same operations.
// No FMA contraction happens in any, so all give the same bits.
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

/// [`value_kernel`] with AVX intrinsics, a block as two 4-lane halves (lanes 0–3 and 4–7
/// keep their own sums, so the same operations in the same order: the same bits). LLVM made
/// 2-wide code of the portable loop; this measured 1.7x faster on the shared box.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn value_avx2(h: &Hrbf, y: DVec3) -> f64 {
    use std::arch::x86_64::*;
    let (yx, yy, yz) = (_mm256_set1_pd(y.x), _mm256_set1_pd(y.y), _mm256_set1_pd(y.z));
    let three = _mm256_set1_pd(3.0);
    let mut acc = [_mm256_setzero_pd(); 2];
    for b in &h.blocks {
        for (half, a) in acc.iter_mut().enumerate() {
            let o = 4 * half;
            // SAFETY: each field of a block is an array of L = 8 f64; `o + 4 <= 8`.
            let ld = |v: &[f64; L]| unsafe { _mm256_loadu_pd(v.as_ptr().add(o)) };
            let dx = _mm256_sub_pd(yx, ld(&b.cx));
            let dy = _mm256_sub_pd(yy, ld(&b.cy));
            let dz = _mm256_sub_pd(yz, ld(&b.cz));
            let r2 = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(dz, dz));
            let r = _mm256_sqrt_pd(r2);
            let k = _mm256_add_pd(
                _mm256_add_pd(_mm256_mul_pd(ld(&b.bx), dx), _mm256_mul_pd(ld(&b.by), dy)),
                _mm256_mul_pd(ld(&b.bz), dz),
            );
            let t = _mm256_mul_pd(r, _mm256_sub_pd(_mm256_mul_pd(ld(&b.al), r2), _mm256_mul_pd(three, k)));
            *a = _mm256_add_pd(*a, t);
        }
    }
    let mut a = [0.0; L];
    // SAFETY: `a` holds 8 f64.
    unsafe {
        _mm256_storeu_pd(a.as_mut_ptr(), acc[0]);
        _mm256_storeu_pd(a.as_mut_ptr().add(4), acc[1]);
    }
    let s = ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]));
    s + h.poly[0] + h.poly[1] * y.x + h.poly[2] * y.y + h.poly[3] * y.z
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn jet_avx2(h: &Hrbf, y: DVec3) -> Jet {
    jet_kernel(h, y)
}

/// [`value_kernel`] written out with AVX-512 intrinsics, one block per register: LLVM turned
/// the portable loop into 2-wide code even with AVX-512 enabled (measured 3 ns per centre;
/// this is the same arithmetic in the same order, so the same bits).
#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
#[target_feature(enable = "avx512f")]
unsafe fn value_avx512(h: &Hrbf, y: DVec3) -> f64 {
    use std::arch::x86_64::*;
    let (yx, yy, yz) = (_mm512_set1_pd(y.x), _mm512_set1_pd(y.y), _mm512_set1_pd(y.z));
    let three = _mm512_set1_pd(3.0);
    let mut acc = _mm512_setzero_pd();
    for b in &h.blocks {
        // SAFETY: each field of a block is an array of L = 8 f64, one unaligned 512-bit load.
        let ld = |a: &[f64; L]| unsafe { _mm512_loadu_pd(a.as_ptr()) };
        let dx = _mm512_sub_pd(yx, ld(&b.cx));
        let dy = _mm512_sub_pd(yy, ld(&b.cy));
        let dz = _mm512_sub_pd(yz, ld(&b.cz));
        let r2 = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)), _mm512_mul_pd(dz, dz));
        let r = _mm512_sqrt_pd(r2);
        let k = _mm512_add_pd(
            _mm512_add_pd(_mm512_mul_pd(ld(&b.bx), dx), _mm512_mul_pd(ld(&b.by), dy)),
            _mm512_mul_pd(ld(&b.bz), dz),
        );
        let t = _mm512_mul_pd(r, _mm512_sub_pd(_mm512_mul_pd(ld(&b.al), r2), _mm512_mul_pd(three, k)));
        acc = _mm512_add_pd(acc, t);
    }
    let mut a = [0.0; L];
    // SAFETY: `a` holds 8 f64.
    unsafe { _mm512_storeu_pd(a.as_mut_ptr(), acc) };
    let s = ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]));
    s + h.poly[0] + h.poly[1] * y.x + h.poly[2] * y.y + h.poly[3] * y.z
}

/// [`jet_kernel`] written out with AVX-512 intrinsics (same operations in the same order, so
/// the same bits): the portable loop kept values in memory between stages.
#[cfg(all(target_arch = "x86_64", feature = "avx512"))]
#[target_feature(enable = "avx512f")]
unsafe fn jet_avx512(h: &Hrbf, y: DVec3) -> Jet {
    use std::arch::x86_64::*;
    let add = |a, b| _mm512_add_pd(a, b);
    let sub = |a, b| _mm512_sub_pd(a, b);
    let mul = |a, b| _mm512_mul_pd(a, b);
    let (yx, yy, yz) = (_mm512_set1_pd(y.x), _mm512_set1_pd(y.y), _mm512_set1_pd(y.z));
    let (zero, one, three, m3) = (_mm512_setzero_pd(), _mm512_set1_pd(1.0), _mm512_set1_pd(3.0), _mm512_set1_pd(-3.0));
    let mut acc = [zero; 10];
    for b in &h.blocks {
        // SAFETY: each field of a block is an array of L = 8 f64, one unaligned 512-bit load.
        let ld = |a: &[f64; L]| unsafe { _mm512_loadu_pd(a.as_ptr()) };
        let (dx, dy, dz) = (sub(yx, ld(&b.cx)), sub(yy, ld(&b.cy)), sub(yz, ld(&b.cz)));
        let (ux, uy, uz, a) = (ld(&b.bx), ld(&b.by), ld(&b.bz), ld(&b.al));
        let r2 = add(add(mul(dx, dx), mul(dy, dy)), mul(dz, dz));
        let r = _mm512_sqrt_pd(r2);
        let k = add(add(mul(ux, dx), mul(uy, dy)), mul(uz, dz));
        // 1/r, and 0 at a centre.
        let ir = _mm512_maskz_div_pd(_mm512_cmp_pd_mask::<_CMP_GT_OQ>(r, zero), one, r);
        let c0 = mul(three, sub(mul(a, r), mul(k, ir)));
        let c1 = mul(mul(three, ir), add(a, mul(mul(k, ir), ir)));
        let c2 = mul(m3, ir);
        let r3 = mul(three, r);
        acc[0] = add(acc[0], mul(r, sub(mul(a, r2), mul(three, k))));
        acc[1] = add(acc[1], sub(mul(c0, dx), mul(r3, ux)));
        acc[2] = add(acc[2], sub(mul(c0, dy), mul(r3, uy)));
        acc[3] = add(acc[3], sub(mul(c0, dz), mul(r3, uz)));
        let two = |ui, dj, uj, di| add(mul(ui, dj), mul(uj, di));
        acc[4] = add(acc[4], add(add(c0, mul(mul(c1, dx), dx)), mul(c2, two(ux, dx, ux, dx))));
        acc[5] = add(acc[5], add(mul(mul(c1, dx), dy), mul(c2, two(ux, dy, uy, dx))));
        acc[6] = add(acc[6], add(mul(mul(c1, dx), dz), mul(c2, two(ux, dz, uz, dx))));
        acc[7] = add(acc[7], add(add(c0, mul(mul(c1, dy), dy)), mul(c2, two(uy, dy, uy, dy))));
        acc[8] = add(acc[8], add(mul(mul(c1, dy), dz), mul(c2, two(uy, dz, uz, dy))));
        acc[9] = add(acc[9], add(add(c0, mul(mul(c1, dz), dz)), mul(c2, two(uz, dz, uz, dz))));
    }
    let sum = |v: __m512d| {
        let mut a = [0.0; L];
        // SAFETY: `a` holds 8 f64.
        unsafe { _mm512_storeu_pd(a.as_mut_ptr(), v) };
        ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]))
    };
    let p = &h.poly;
    Jet {
        v: sum(acc[0]) + p[0] + p[1] * y.x + p[2] * y.y + p[3] * y.z,
        g: [sum(acc[1]) + p[1], sum(acc[2]) + p[2], sum(acc[3]) + p[3]],
        h: [sum(acc[4]), sum(acc[5]), sum(acc[6]), sum(acc[7]), sum(acc[8]), sum(acc[9])],
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn random_hrbf(n: usize, seed: u64) -> Hrbf {
        let mut rng = fastrand::Rng::with_seed(seed);
        let mut u = || 2.0 * rng.f64() - 1.0;
        let ys: Vec<DVec3> = (0..n).map(|_| DVec3::new(u(), u(), u())).collect();
        let coef: Vec<f64> = (0..4 * n).map(|_| u()).collect();
        let poly = [u(), u(), u(), u()];
        Hrbf::from_parts(DVec3::new(0.3, -0.2, 0.1), 1.7, &ys, &coef, poly, Aabb::around(DVec3::ZERO, DVec3::ONE))
    }

    #[test]
    fn every_kernel_variant_gives_the_same_bits() {
        // Baseline, AVX2 and AVX-512 builds of the kernels do the same arithmetic in the same
        // order (no FMA): batch, single and any CPU agree exactly, including at a centre.
        for n in [1, 7, 8, 61] {
            let h = random_hrbf(n, n as u64);
            let mut rng = fastrand::Rng::with_seed(2);
            let mut pts: Vec<DVec3> =
                (0..200).map(|_| DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5) * 3.0).collect();
            let b = &h.blocks[0];
            pts.push(DVec3::new(b.cx[0], b.cy[0], b.cz[0]));
            for y in pts {
                let (v, j) = (value_kernel(&h, y), jet_kernel(&h, y));
                assert_eq!(h.value_n(y).to_bits(), v.to_bits());
                assert_eq!(h.jet_n(y), j);
                #[cfg(target_arch = "x86_64")]
                {
                    if std::arch::is_x86_feature_detected!("avx2") {
                        // SAFETY: AVX2 is available (checked just above).
                        unsafe {
                            assert_eq!(value_avx2(&h, y).to_bits(), v.to_bits());
                            assert_eq!(jet_avx2(&h, y), j);
                        }
                    }
                    #[cfg(feature = "avx512")]
                    if std::arch::is_x86_feature_detected!("avx512f") {
                        // SAFETY: AVX-512F is available (checked just above).
                        unsafe {
                            assert_eq!(value_avx512(&h, y).to_bits(), v.to_bits());
                            assert_eq!(jet_avx512(&h, y), j);
                        }
                    }
                }
            }
        }
    }
}
