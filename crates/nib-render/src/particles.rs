//! Particles on the surface: Witkin–Heckbert style sampling ([F05] §4, Eqs. 2–8).
//!
//! Initialisation casts random isotropic lines through the model's bounding sphere and keeps
//! every surface crossing. By Cauchy–Crofton those crossings are uniformly distributed over the
//! surface, and their mean count per line gives the area estimate `A = (crossings / lines / 2)
//! · 4πR²`, from which the repulsion radius is set: `r = 2·sqrt(A / (π n))`.
//!
//! Each relaxation step moves particle i by `κ_adhere F_i + κ_repel r R'_i` (Eq. 8) with
//! - attraction `F_i` the robust Newton step `−φ ∇φ/|∇φ|²` (the DIGEST's reading of Eqs. 2 and
//!   14: it moves onto the surface whatever the field's scale or orientation);
//! - repulsion `R_i = Σ_j δ_i (r − d_ij)(x_i − x_j)/(r d_ij)` over neighbours within r (Eq. 3),
//!   projected onto the tangent plane (Eq. 7). The paper's κ_repel = 0.5 is in model units; here
//!   it multiplies r so that the defaults work at every model scale. All particles step at
//!   once, and at that gain the mode in which neighbours step against each other grows
//!   instead of dying out (on the pear every particle still moved 0.11 r a frame, median,
//!   after 60 frames), and a particle on a crease, whose tangent plane flips as it crosses,
//!   goes back and forth for good. So each particle's gain halves whenever its repulsion turns
//!   back on its last step, and grows back by a quarter while its steps keep their direction.
//! - a step shorter than `still·r` (0.02 r) is not taken ([`ParticleConfig::still`]): a
//!   particle at rest keeps its position bit for bit, so what was measured there stays valid,
//!   and a particle none of whose neighbours moved is not even computed (its step would be the
//!   one it did not take). The pear's 3000 particles are at rest by the 35th orbit frame,
//!   the goblet's (creases included) by the 70th; the seashell keeps two moving. Orbit frames
//!   at rest keep their hatching still. The initialisation's steps are the paper's: every
//!   step taken at the full gain, so a single view is what it was before particles rested.
//! - density `δ_i`: uniform 1, curvature `1 − |γ_i|/γ_max` (Eq. 4) or depth `|x_i − e|/maxDepth`
//!   (Eq. 6), clamped to [0.05, 1].
//!
//! Neighbours come from a uniform grid of cell size r. A step is a pure function of the
//! previous positions, computed in parallel and written in index order: deterministic.

use crate::camera::Camera;
use crate::cells::{floor3, key3};
use crate::raycast::{crossings, MarchConfig};
use glam::DVec3;
use nib_field::Surface;
use rayon::prelude::*;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// How particle density varies over the surface.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Density {
    /// Uniform (δ = 1).
    #[default]
    Uniform,
    /// Denser where the mean curvature is large ([F05] Eq. 4).
    Curvature,
    /// Denser near the eye ([F05] Eq. 6).
    Depth,
}

/// Particle system settings.
#[derive(Clone, Copy, Debug)]
pub struct ParticleConfig {
    /// Number of particles.
    pub count: usize,
    /// Attraction gain κ_adhere ([F05]: 0.85).
    pub adhere: f64,
    /// Repulsion gain κ_repel, in units of the repulsion radius ([F05]: 0.5).
    pub repel: f64,
    /// Density mode.
    pub density: Density,
    /// Relaxation steps run when the particles are created.
    pub init_steps: usize,
    /// Relaxation steps run each frame.
    pub steps_per_frame: usize,
    /// Steps shorter than this many repulsion radii are not taken: particles come to rest
    /// (0 keeps every particle moving).
    pub still: f64,
    /// Cap on random lines cast during initialisation, as a multiple of `count`.
    pub max_lines_per_particle: usize,
}

impl Default for ParticleConfig {
    fn default() -> Self {
        ParticleConfig {
            count: 3000,
            adhere: 0.85,
            repel: 0.5,
            density: Density::Uniform,
            init_steps: 10,
            steps_per_frame: 1,
            still: 0.02,
            max_lines_per_particle: 50,
        }
    }
}

/// Particles that persist across frames.
#[derive(Clone, Debug, Default)]
pub struct Particles {
    /// Positions.
    pub pos: Vec<DVec3>,
    /// Repulsion radius r.
    pub radius: f64,
    /// Estimated surface area.
    pub area: f64,
    /// Lines cast during initialisation.
    pub lines_cast: usize,
    /// True when initialisation hit its line cap before reaching `count`.
    pub init_capped: bool,
    /// Positions before the last relaxation step (for feature-line start pairs, [F05] §6).
    pub prev: Vec<DVec3>,
    /// For each particle, the point its last projection left it at and the gradient that
    /// projection's last Newton iteration took ([`Particles::relax`] starts from it).
    last_grad: Vec<Option<(DVec3, DVec3)>>,
    /// Whether each particle moved in the last step (empty: not known, all count as moved).
    pub moved: Vec<bool>,
    /// Each particle's share of the repulsion gain (empty: all 1), halved whenever its step
    /// turns back on the one before ([`Particles::relax`]).
    gain: Vec<f64>,
    /// What [`Particles::measure`] took at each particle, and where.
    measures: Measures,
}

/// Per-particle measures kept while the particles stay where they were taken: a particle at
/// rest ([`ParticleConfig::still`]) is not measured again. Each entry holds the position it was
/// taken at, so a stale one is found by comparing bits, whatever moved the particle.
#[derive(Clone, Debug, Default)]
struct Measures {
    normal_at: Vec<DVec3>,
    normals: Vec<Option<DVec3>>,
    curvature_at: Vec<DVec3>,
    curvatures: Vec<Option<nib_field::curvature::Curvature>>,
}

/// Refresh `vals` (taken at `at`) for the positions `pos` where they were taken elsewhere, in
/// parallel, with `f`.
fn refresh<T: Send + Copy>(pos: &[DVec3], at: &mut Vec<DVec3>, vals: &mut Vec<T>, f: impl Fn(DVec3) -> T + Sync) {
    if at.len() != pos.len() {
        *vals = pos.par_iter().map(|&x| f(x)).collect();
        *at = pos.to_vec();
        return;
    }
    let stale: Vec<usize> = (0..pos.len()).filter(|&i| at[i] != pos[i]).collect();
    let fresh: Vec<T> = stale.par_iter().map(|&i| f(pos[i])).collect();
    for (&i, v) in stale.iter().zip(fresh) {
        vals[i] = v;
        at[i] = pos[i];
    }
}

/// Which of the `n` points of `grid` lie within `radius` of where a point that moved was or
/// now is (`moves`: index, old and new position), and the movers themselves: the points whose
/// neighbourhood changed. Relaxation computes only these, and the feature lines pair only
/// these again.
pub fn near_moves(
    grid: &Grid,
    n: usize,
    radius: f64,
    moves: impl IntoIterator<Item = (usize, DVec3, DVec3)>,
) -> Vec<bool> {
    let r2 = radius * radius * (1.0 + 1e-9);
    let mut out = vec![false; n];
    for (j, old, new) in moves {
        out[j] = true;
        for c in [old, new] {
            grid.for_neighbour_points(c, |i, y| {
                if y.distance_squared(c) < r2 {
                    out[i] = true;
                }
            });
        }
    }
    out
}

/// A seeded random generator (all randomness in nib flows from the scene's seed).
pub fn rng(seed: u64, stream: u64) -> fastrand::Rng {
    fastrand::Rng::with_seed(seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

fn random_unit(r: &mut fastrand::Rng) -> DVec3 {
    let z = 2.0 * r.f64() - 1.0;
    let phi = std::f64::consts::TAU * r.f64();
    let s = (1.0 - z * z).max(0.0).sqrt();
    DVec3::new(s * phi.cos(), s * phi.sin(), z)
}

impl Particles {
    /// Scatter `cfg.count` particles on the surface from random lines, then relax them.
    pub fn init(s: &Surface, cam: &Camera, cfg: &ParticleConfig, march: &MarchConfig, seed: u64) -> Particles {
        let b = s.bounds();
        let c = b.center();
        let big_r = 0.5 * b.diagonal() * 1.001;
        let mut pos = vec![];
        let mut lines = 0usize;
        let mut hits = 0usize;
        let cap = cfg.count.max(1) * cfg.max_lines_per_particle;
        // Lines are generated from the seed in fixed batches and marched in parallel; the
        // crossings are gathered in line order, so the result does not depend on threads.
        let mut r = rng(seed, 1);
        let batch = 256;
        // Relaxation moves the crossings onto the surface anyway (Newton steps converging to
        // 1e-12 r); a billionth of the march step keeps them there without it (init_steps 0).
        let tol = march.step * 1e-9;
        while pos.len() < cfg.count && lines < cap {
            let ls: Vec<(DVec3, DVec3)> = (0..batch)
                .map(|_| {
                    let d = random_unit(&mut r);
                    let (t1, t2) = nib_field::curvature::tangent_basis(d);
                    // Uniform point on the disc of radius R perpendicular to d.
                    let rad = big_r * r.f64().sqrt();
                    let a = std::f64::consts::TAU * r.f64();
                    (c + (t1 * a.cos() + t2 * a.sin()) * rad - d * big_r, d)
                })
                .collect();
            let found: Vec<Vec<DVec3>> = ls
                .par_iter()
                .map(|&(o, d)| {
                    crossings(s, march, o, d, 0.0, 2.0 * big_r, tol).into_iter().map(|t| o + d * t).collect()
                })
                .collect();
            for f in found {
                lines += 1;
                hits += f.len();
                for p in f {
                    if pos.len() < cfg.count {
                        pos.push(p);
                    }
                }
            }
        }
        let area =
            if lines > 0 { hits as f64 / lines as f64 / 2.0 * 4.0 * std::f64::consts::PI * big_r * big_r } else { 0.0 };
        let n = pos.len().max(1) as f64;
        let radius = 2.0 * (area / (std::f64::consts::PI * n)).sqrt();
        let mut p = Particles {
            pos,
            radius,
            area,
            lines_cast: lines,
            init_capped: lines >= cap,
            prev: vec![],
            last_grad: vec![],
            moved: vec![],
            gain: vec![],
            measures: Measures::default(),
        };
        // The intermediate steps take one gradient per particle instead of three: the particle
        // moves in the tangent plane of the gradient found by the previous step's projection,
        // which is then a single Newton iteration (its linear model puts the particle on the
        // surface, so the attraction term has nothing to add). The last step is a frame's full
        // step (fresh gradient, attraction, two Newton iterations): it leaves every particle on
        // the surface as a frame's step does.
        let mut normals: Vec<Option<DVec3>> = vec![];
        for k in 0..cfg.init_steps {
            if k + 1 == cfg.init_steps {
                p.relax_with(s, cam, cfg, None, None);
            } else {
                normals = p.relax_with(s, cam, cfg, Some(&normals), None);
            }
        }
        p
    }

    /// Take the measures of the particles that moved since they were last taken: the outward
    /// normal (`Surface::normal`) always, the curvature (`Surface::curvature`) when
    /// `curvature` is set. The same bits as taking them afresh.
    pub fn measure(&mut self, s: &Surface, curvature: bool) {
        let m = &mut self.measures;
        refresh(&self.pos, &mut m.normal_at, &mut m.normals, |x| s.normal(x));
        if curvature {
            refresh(&self.pos, &mut m.curvature_at, &mut m.curvatures, |x| s.curvature(x));
        }
    }

    /// The outward normal at each particle, as of the last [`Particles::measure`] (empty
    /// before the first).
    pub fn normals(&self) -> &[Option<DVec3>] {
        &self.measures.normals
    }

    /// The curvature at each particle, as of the last [`Particles::measure`] that took it
    /// (empty before the first).
    pub fn curvatures(&self) -> &[Option<nib_field::curvature::Curvature>] {
        &self.measures.curvatures
    }

    /// One relaxation step ([F05] Eq. 8).
    pub fn relax(&mut self, s: &Surface, cam: &Camera, cfg: &ParticleConfig) {
        self.relax_with(s, cam, cfg, None, Some(true));
    }

    /// [`Particles::relax`] computing every particle, also those it skips (the reference that
    /// skipping is checked against: the same bits).
    pub fn relax_every(&mut self, s: &Surface, cam: &Camera, cfg: &ParticleConfig) {
        self.relax_with(s, cam, cfg, None, Some(false));
    }

    /// The gradient at particle `i` with φ = 0, where the last relaxation step's projection
    /// left the particle where it still is and its last Newton step was under `1e-4·r`: the
    /// gradient was taken that close to the particle, which lies on the surface to within
    /// Newton's quadratic residual of that step. A frame's step then needs two gradients per
    /// particle (the projection's) instead of three.
    fn known_grad(&self, i: usize) -> Option<DVec3> {
        self.last_grad.get(i).copied().flatten().filter(|&(x, _)| x == self.pos[i]).map(|(_, g)| g)
    }

    /// Which particles a frame's step must compute: those within r of where a particle that
    /// moved in the last step was or now is (and the movers). Every other particle sees the
    /// same neighbours as at the step that left it where it is, which did not move it, so its
    /// step would again be too short to take. All of them where that is not known, or where
    /// the density depends on more than the neighbours (the camera, the largest curvature).
    fn to_compute(&self, grid: &Grid, density: Density) -> Vec<bool> {
        let n = self.pos.len();
        if density != Density::Uniform || self.moved.len() != n || self.prev.len() != n {
            return vec![true; n];
        }
        let movers: Vec<usize> = (0..n).filter(|&j| self.moved[j]).collect();
        if 4 * movers.len() > n {
            return vec![true; n];
        }
        near_moves(grid, n, self.radius, movers.iter().map(|&j| (j, self.prev[j], self.pos[j])))
    }

    /// A relaxation step. Without `cheap`, [`Particles::relax`]. With it, the initialisation's
    /// cheap step: particle `i` takes `cheap[i]` (when there is one) as its gradient, with φ = 0,
    /// and is projected by one Newton iteration, whose gradient is returned for the next step.
    fn relax_with(
        &mut self,
        s: &Surface,
        cam: &Camera,
        cfg: &ParticleConfig,
        cheap: Option<&[Option<DVec3>]>,
        rest: Option<bool>,
    ) -> Vec<Option<DVec3>> {
        // A frame's step (`rest` set; skipping the particles at rest with `Some(true)`) takes
        // no step under `still·r` and adapts the gains; the initialisation's steps take every
        // step at the full gain, so a single view is drawn from the particles it always was.
        let skip = rest == Some(true);
        let resting = cheap.is_none() && rest.is_some();
        let r = self.radius;
        if self.pos.is_empty() || !(r > 0.0) {
            return vec![];
        }
        // At rest: nothing moved last step, so nothing would move now.
        let n = self.pos.len();
        let at_rest = self.moved.len() == n && !self.moved.contains(&true);
        if skip && cheap.is_none() && cfg.density == Density::Uniform && at_rest {
            self.prev.clone_from(&self.pos);
            return vec![]; // (only the cheap steps' gradients are used)
        }
        let grid = Grid::new(&self.pos, r);
        let r2 = r * r * (1.0 + 1e-9);
        let deltas = self.density_factors(s, cam, cfg.density);
        let compute =
            if cheap.is_some() || !skip { vec![true; self.pos.len()] } else { self.to_compute(&grid, cfg.density) };
        let old = &self.pos;
        // The step each particle took last (zero where it did not move or it is not known).
        let last = |i: usize| match (self.moved.get(i), self.prev.get(i)) {
            (Some(true), Some(&p)) if self.prev.len() == n => old[i] - p,
            _ => DVec3::ZERO,
        };
        let gain0 = |i: usize| self.gain.get(i).copied().unwrap_or(1.0);
        // (position, gradient for the next step, moved, gain); a particle that stays keeps its
        // gradient entry.
        let new: Vec<(DVec3, Option<DVec3>, bool, f64)> = (0..old.len())
            .into_par_iter()
            .map(|i| {
                let x = old[i];
                let mut gain = gain0(i);
                let stay = |gain: f64| (x, self.known_grad(i), false, gain);
                if !compute[i] {
                    return stay(gain);
                }
                let known = match cheap {
                    Some(c) => c.get(i).copied().flatten(),
                    None => self.known_grad(i),
                };
                let (phi, grad) = match known {
                    Some(g) => (0.0, g),
                    None => s.grad_local(x),
                };
                let g2 = grad.length_squared();
                if !(g2 > 1e-300) || !g2.is_finite() {
                    return (x, None, false, gain);
                }
                let attract = -phi / g2 * grad;
                let mut rep = DVec3::ZERO;
                grid.for_neighbour_points(x, |j, y| {
                    let d = x - y;
                    // Most candidates of the 27 cells lie beyond r: reject them on the square,
                    // with a margin so that the exact test below decides every borderline case.
                    let d2 = d.length_squared();
                    if j == i || !(d2 < r2) {
                        return;
                    }
                    let dl = d2.sqrt();
                    if dl < r && dl > 1e-12 * r {
                        rep += d * ((r - dl) / (r * dl));
                    }
                });
                rep *= deltas[i];
                let n = grad / g2.sqrt();
                let rep_t = rep - n * rep.dot(n);
                // A particle whose repulsion turns it back on its last step is stepping past
                // its place (a particle on a crease, whose tangent plane flips as it crosses,
                // went back and forth for good): its gain halves, and grows back by a quarter
                // while its steps keep their direction. Only a particle that moved changes
                // its gain, so one at rest still takes, computed or not, the step it did not
                // take.
                if resting {
                    let back = rep_t.dot(last(i));
                    if back < 0.0 {
                        gain = (0.5 * gain).max(1.0 / 64.0);
                    } else if back > 0.0 {
                        gain = (1.25 * gain).min(1.0);
                    }
                }
                let mut step = cfg.adhere * attract + gain * cfg.repel * r * rep_t;
                // Never jump further than the radius in one step.
                let sl = step.length();
                if sl > r {
                    step *= r / sl;
                }
                if resting && sl < cfg.still * r {
                    return stay(gain);
                }
                let y = x + step;
                if cheap.is_some() {
                    // Newton iterations of at most r each, one unless the step was long (a
                    // particle far off the surface, where the linear model is poor); the last
                    // one's gradient serves the next step.
                    let mut y = y;
                    for _ in 0..3 {
                        let (phi, grad) = s.grad_local(y);
                        let g2 = grad.length_squared();
                        if !(g2 > 1e-300) || !g2.is_finite() {
                            return (y, None, true, gain);
                        }
                        let mut d = -phi / g2 * grad;
                        let dl = d.length();
                        if dl > r {
                            d *= r / dl;
                        }
                        y += d;
                        if dl < 0.01 * r {
                            return (y, Some(grad), true, gain);
                        }
                    }
                    return (y, None, true, gain);
                }
                // Attraction is damped (κ_adhere < 1) as in the paper; two exact Newton steps
                // afterwards keep every particle on the surface between frames, which the
                // silhouette seeds and interior measures rely on.
                // Relaxation keeps the point whether or not the steps converged; the last
                // step's gradient serves the next frame where that step was short.
                let (y, done, last) = s.newton_last(y, 1e-12 * r, 2, r);
                (y, last.filter(|&(dl, _)| done != Some(false) && dl < 1e-4 * r).map(|(_, g)| g), true, gain)
            })
            .collect();
        let mut pos = Vec::with_capacity(new.len());
        let mut grads = Vec::with_capacity(new.len());
        let mut moved = Vec::with_capacity(new.len());
        let mut gains = Vec::with_capacity(new.len());
        for (x, g, m, k) in new {
            pos.push(x);
            grads.push(g);
            moved.push(m);
            gains.push(k);
        }
        self.gain = gains;
        self.last_grad =
            if cheap.is_some() { vec![] } else { pos.iter().zip(&grads).map(|(&x, g)| g.map(|g| (x, g))).collect() };
        self.moved = moved;
        self.prev = std::mem::replace(&mut self.pos, pos);
        grads
    }

    fn density_factors(&self, s: &Surface, cam: &Camera, mode: Density) -> Vec<f64> {
        match mode {
            Density::Uniform => vec![1.0; self.pos.len()],
            Density::Curvature => {
                let g: Vec<f64> =
                    self.pos.par_iter().map(|&x| s.curvature(x).map(|c| c.mean().abs()).unwrap_or(0.0)).collect();
                let gmax = g.iter().cloned().fold(0.0, f64::max);
                g.iter().map(|&gi| if gmax > 0.0 { (1.0 - gi / gmax).clamp(0.05, 1.0) } else { 1.0 }).collect()
            }
            Density::Depth => {
                let d: Vec<f64> = self.pos.iter().map(|&x| (x - cam.eye).length()).collect();
                let dmax = d.iter().cloned().fold(0.0, f64::max);
                d.iter().map(|&di| if dmax > 0.0 { (di / dmax).clamp(0.05, 1.0) } else { 1.0 }).collect()
            }
        }
    }
}

/// A hasher for integer grid-cell keys (an FxHash-style rotate, xor and multiply per word).
/// std's default SipHash resists crafted keys, which cell indices of our own points are not, and
/// costs several times more; neighbour lookups (27 per particle per step) are hot. Written here
/// rather than pulled in as a crate because it is these few lines. Deterministic: no random state.
#[derive(Clone, Copy, Debug, Default)]
pub struct CellHasher(u64);

impl CellHasher {
    #[inline]
    fn add(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

impl Hasher for CellHasher {
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.add(b as u64);
        }
    }
    #[inline]
    fn write_i64(&mut self, v: i64) {
        self.add(v as u64);
    }
    #[inline]
    fn write_u64(&mut self, v: u64) {
        self.add(v);
    }
}

/// A hash map keyed by grid cells, with [`CellHasher`].
pub type CellMap<K, V> = HashMap<K, V, BuildHasherDefault<CellHasher>>;

/// Lookups in a curve tracer's grid visit the cells up to this many cells around a point; a
/// longer reach looks through every cell ([`any_cell_within`]).
pub const NEAR_CELLS: i64 = 4;

/// Distance from `p` to the segment `[a, b]` (the traced-point and start-pair tests of the
/// silhouette and feature tracers).
pub fn segment_distance(p: DVec3, a: DVec3, b: DVec3) -> f64 {
    let ab = b - a;
    let l2 = ab.length_squared();
    let t = if l2 > 0.0 { ((p - a).dot(ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
    (a + ab * t - p).length()
}

/// Whether `visit` returns true for one of the cells of `grid` (cells `cell` wide, keyed by
/// `floor(x / cell)`) that can hold an entry within `r` of `x`, visited in order of their key
/// (`x`, then `y`, then `z`), stopping at the first: the cells the box `x ± r` overlaps, or,
/// for a reach of more than [`NEAR_CELLS`] cells, every cell (in the map's order).
///
/// Why all of them: tracing steps grow far outside the image ([`crate::Camera::trace_step`]), so a
/// coverage or join radius there can span hundreds of cells; cut to four, the lookup missed a
/// chain's own points and a contour behind the eye was traced twice.
///
/// Why the box and not the `2·reach + 1` cells a side around `x`'s cell: a join or coverage
/// radius is under a cell, so the box overlaps at most two cells a side, 8 lookups instead of
/// 27 — on the train the tracers' neighbour tests were a sixth of the frame. The cells skipped
/// hold no entry within `r`, so every answer (and the first entry a caller stops at) is the
/// same as over all 27.
pub fn any_cell_within<V>(
    grid: &CellMap<(i64, i64, i64), V>,
    x: DVec3,
    cell: f64,
    r: f64,
    mut visit: impl FnMut(&V) -> bool,
) -> bool {
    let reach = (r / cell).ceil().max(1.0);
    if !(reach <= NEAR_CELLS as f64) {
        return grid.values().any(visit);
    }
    let reach = reach as i64;
    // The box's cells, widened a little against rounding in `x ± r` (an entry at distance just
    // under `r` along one axis must not fall outside), and never past the cells around `x`'s.
    let k = floor3(x / cell);
    let grow = 1.001 * r + 1e-12 * x.abs().max_element();
    let (lo, hi) = (floor3((x - grow) / cell), floor3((x + grow) / cell));
    let range = |k: f64, lo: f64, hi: f64| {
        let k = k as i64;
        (lo as i64).max(k - reach)..=(hi as i64).min(k + reach)
    };
    for dx in range(k.x, lo.x, hi.x) {
        for dy in range(k.y, lo.y, hi.y) {
            for dz in range(k.z, lo.z, hi.z) {
                if grid.get(&(dx, dy, dz)).is_some_and(&mut visit) {
                    return true;
                }
            }
        }
    }
    false
}

/// Points (entries `V` at positions) by grid cell at two sizes: cells `cell` wide, and coarse
/// cells [`COARSE`] times wider, for the curve tracers' neighbour tests.
///
/// Why two: a tracer's join and coverage radii are a step or two, under one fine cell, but
/// steps grow far outside the image ([`crate::Camera::trace_step`]), and there a radius spans
/// more than [`NEAR_CELLS`] fine cells. Those tests looked through every traced point: on the
/// train's orbit 2,000 such tests a frame read 5.5 million points, four fifths of all the
/// neighbour tests' reads and a tenth of the frame. The coarse cells answer them from a few
/// cells; only a radius of more than [`NEAR_CELLS`] coarse cells looks through all of them.
///
/// The entries of a cell are a chain of blocks of slots in one shared vector (in the order
/// they were added), not a vector per cell: the tracers' grids fill some ten thousand cells a
/// frame on the train, mostly with one or two points each (the feature tracer's holds every
/// known line again each frame), and their allocations and frees were about 3 % of its orbit
/// frames' CPU samples. With blocks: the train's feature stage 10.7 → 7.1 ms a frame (60-frame
/// orbits, three alternating runs), 40-frame orbit renders −6 % wall (train, seashell) and
/// −5 % (stalagmite), medians of four to six alternating runs, for 0.25 % more instructions.
#[derive(Clone, Debug)]
pub struct CellGrid<V> {
    cell: f64,
    fine: CellMap<(i64, i64, i64), Cell>,
    coarse: CellMap<(i64, i64, i64), Cell>,
    blocks: Vec<Block>,
    /// The blocks' slots; a block's slots past its length hold copies of its first entry.
    slots: Vec<V>,
}

/// A [`CellGrid`] cell's entries: its first and last block.
#[derive(Clone, Copy, Debug)]
struct Cell {
    first: u32,
    last: u32,
}

/// A run of slots of a [`CellGrid`], the first `len` of its `cap` in use, and the next block of
/// its cell ([`NO_BLOCK`] for none).
#[derive(Clone, Copy, Debug)]
struct Block {
    start: u32,
    len: u32,
    cap: u32,
    next: u32,
}

const NO_BLOCK: u32 = u32::MAX;

/// Slots per block of a fine cell (a contour crosses a fine cell in a point or two) and of a
/// coarse one (eight fine cells wide).
const FINE_BLOCK: u32 = 2;
const COARSE_BLOCK: u32 = 8;

/// Coarse cells of a [`CellGrid`] are this many fine cells wide.
pub const COARSE: f64 = 8.0;

impl<V: Copy> CellGrid<V> {
    /// An empty grid of cells `cell` wide.
    pub fn new(cell: f64) -> Self {
        CellGrid { cell, fine: CellMap::default(), coarse: CellMap::default(), blocks: vec![], slots: vec![] }
    }

    fn key(cell: f64, x: DVec3) -> (i64, i64, i64) {
        key3(x, cell)
    }

    /// Add `v`, at `x`.
    pub fn insert(&mut self, x: DVec3, v: V) {
        let (fine, coarse) = (Self::key(self.cell, x), Self::key(COARSE * self.cell, x));
        Self::push(&mut self.fine, &mut self.blocks, &mut self.slots, fine, v, FINE_BLOCK);
        Self::push(&mut self.coarse, &mut self.blocks, &mut self.slots, coarse, v, COARSE_BLOCK);
    }

    fn push(
        map: &mut CellMap<(i64, i64, i64), Cell>,
        blocks: &mut Vec<Block>,
        slots: &mut Vec<V>,
        key: (i64, i64, i64),
        v: V,
        cap: u32,
    ) {
        let mut fresh = |blocks: &mut Vec<Block>| {
            let start = slots.len() as u32;
            slots.extend(std::iter::repeat_n(v, cap as usize));
            blocks.push(Block { start, len: 1, cap, next: NO_BLOCK });
            (blocks.len() - 1) as u32
        };
        match map.entry(key) {
            std::collections::hash_map::Entry::Occupied(mut e) => {
                let c = e.get_mut();
                let last = &mut blocks[c.last as usize];
                if last.len < last.cap {
                    slots[(last.start + last.len) as usize] = v;
                    last.len += 1;
                } else {
                    let b = fresh(blocks);
                    blocks[c.last as usize].next = b;
                    c.last = b;
                }
            }
            std::collections::hash_map::Entry::Vacant(e) => {
                let b = fresh(blocks);
                e.insert(Cell { first: b, last: b });
            }
        }
    }

    /// A cell's entries, block by block, in the order they were added.
    fn runs(&self, c: &Cell) -> impl Iterator<Item = &[V]> {
        let mut b = c.first;
        std::iter::from_fn(move || {
            let bl = self.blocks.get(b as usize)?;
            b = bl.next;
            Some(&self.slots[bl.start as usize..(bl.start + bl.len) as usize])
        })
    }

    /// Keep only the entries that `keep` accepts among those in the cells of `x`.
    pub fn retain_at(&mut self, x: DVec3, mut keep: impl FnMut(&V) -> bool) {
        let fine = self.fine.get(&Self::key(self.cell, x)).copied();
        let coarse = self.coarse.get(&Self::key(COARSE * self.cell, x)).copied();
        for c in [fine, coarse].into_iter().flatten() {
            // The kept entries, in order, written back from the cell's first slot on.
            let kept: Vec<V> = self.runs(&c).flatten().copied().filter(&mut keep).collect();
            let mut kept = kept.into_iter();
            let mut b = c.first;
            while let Some(bl) = self.blocks.get_mut(b as usize) {
                bl.len = 0;
                while bl.len < bl.cap {
                    let Some(v) = kept.next() else { break };
                    self.slots[(bl.start + bl.len) as usize] = v;
                    bl.len += 1;
                }
                b = bl.next;
            }
        }
    }

    /// Whether `visit` returns true for the entries of one cell that can hold an entry within
    /// `r` of `x` ([`any_cell_within`] on the finest level where `r` spans at most
    /// [`NEAR_CELLS`] cells), given a run of them at a time, in the order they were added.
    /// Every entry within `r` is in one of the cells visited, so for a `visit` that tests each
    /// entry the answer is the same on either level.
    pub fn any_within(&self, x: DVec3, r: f64, mut visit: impl FnMut(&[V]) -> bool) -> bool {
        let mut cell = |c: &Cell| self.runs(c).any(&mut visit);
        if (r / self.cell).ceil() <= NEAR_CELLS as f64 {
            any_cell_within(&self.fine, x, self.cell, r, &mut cell)
        } else {
            any_cell_within(&self.coarse, x, COARSE * self.cell, r, &mut cell)
        }
    }

    /// The entries of fine cell `key`, in the order they were added (for tests).
    #[cfg(test)]
    fn fine_cell(&self, key: (i64, i64, i64)) -> Option<Vec<V>> {
        self.fine.get(&key).map(|c| self.runs(c).flatten().copied().collect())
    }
}

/// A uniform spatial grid over points: cell size `h`, neighbours in the 27 surrounding cells.
///
/// The points are sorted by cell `(x, y, z)` (then index), so the three cells `z − 1 ..= z + 1`
/// of one `(x, y)` column are one contiguous run: a query makes 9 column look-ups instead of
/// 27 cell look-ups and reads each run in order. Relaxation queries every particle every frame.
pub struct Grid {
    h: f64,
    /// Point indices, sorted by cell, then index.
    idx: Vec<u32>,
    /// The points in that order (queries read them sequentially).
    pts: Vec<DVec3>,
    /// The `z` cell of each entry of `idx`.
    zs: Vec<i64>,
    /// Each `(x, y)` column's range in `idx`.
    cols: Columns,
}

/// Where a column's run starts and ends: a dense table over the columns' bounding rectangle
/// when that is small (points on a surface fill few columns per row of the table: a look-up is
/// one index), else a hash map.
enum Columns {
    Dense { x0: i64, y0: i64, w: i64, h: i64, runs: Vec<(u32, u32)> },
    Sparse(CellMap<(i64, i64), (u32, u32)>),
}

impl Columns {
    #[inline]
    fn get(&self, x: i64, y: i64) -> Option<(u32, u32)> {
        match self {
            Columns::Dense { x0, y0, w, h, runs } => {
                let (i, j) = (x.wrapping_sub(*x0), y.wrapping_sub(*y0));
                if !(0..*w).contains(&i) || !(0..*h).contains(&j) {
                    return None;
                }
                let r = runs[(i + j * w) as usize];
                (r.1 > r.0).then_some(r)
            }
            Columns::Sparse(m) => m.get(&(x, y)).copied(),
        }
    }
}

impl Grid {
    /// Bucket `pts` into cells of size `h` (each cell lists indices in increasing order).
    pub fn new(pts: &[DVec3], h: f64) -> Grid {
        let mut keyed: Vec<((i64, i64, i64), u32)> =
            pts.iter().enumerate().map(|(i, &p)| (Self::key_of(p, h), i as u32)).collect();
        // Keys are unique (the index is part of them), so the unstable sort is deterministic.
        keyed.par_sort_unstable();
        let mut runs: Vec<((i64, i64), (u32, u32))> = vec![];
        let mut start = 0;
        for k in 1..=keyed.len() {
            let col = |k: usize| (keyed[k].0 .0, keyed[k].0 .1);
            if k == keyed.len() || col(k) != col(start) {
                runs.push((col(start), (start as u32, k as u32)));
                start = k;
            }
        }
        let (mut lo, mut hi) = ((i64::MAX, i64::MAX), (i64::MIN, i64::MIN));
        for &((x, y), _) in &runs {
            (lo, hi) = ((lo.0.min(x), lo.1.min(y)), (hi.0.max(x), hi.1.max(y)));
        }
        // The table's size in i128 (keys of far-off points saturate to the i64 range).
        let cells = (hi.0 as i128 - lo.0 as i128 + 1) * (hi.1 as i128 - lo.1 as i128 + 1);
        let cols = if !runs.is_empty() && cells <= 8 * runs.len() as i128 + 4096 {
            let (w, h) = (hi.0 - lo.0 + 1, hi.1 - lo.1 + 1);
            let mut table = vec![(0u32, 0u32); (w * h) as usize];
            for ((x, y), r) in runs {
                table[((x - lo.0) + (y - lo.1) * w) as usize] = r;
            }
            Columns::Dense { x0: lo.0, y0: lo.1, w, h, runs: table }
        } else {
            Columns::Sparse(runs.into_iter().collect())
        };
        Grid {
            h,
            idx: keyed.iter().map(|e| e.1).collect(),
            pts: keyed.iter().map(|e| pts[e.1 as usize]).collect(),
            zs: keyed.iter().map(|e| e.0 .2).collect(),
            cols,
        }
    }
    fn key_of(p: DVec3, h: f64) -> (i64, i64, i64) {
        key3(p, h)
    }
    /// Calls `f(j)` for every point in the 3×3×3 cells around `p`, in a fixed order: by `x`,
    /// then `y`, then `z` cell, and increasing index within a cell.
    pub fn for_neighbours(&self, p: DVec3, mut f: impl FnMut(usize)) {
        self.for_neighbour_points(p, |j, _| f(j));
    }

    /// [`Grid::for_neighbours`], also passing each point.
    pub fn for_neighbour_points(&self, p: DVec3, mut f: impl FnMut(usize, DVec3)) {
        let (x, y, z) = Self::key_of(p, self.h);
        for dx in -1..=1 {
            for dy in -1..=1 {
                let Some((a, b)) = self.cols.get(x.saturating_add(dx), y.saturating_add(dy)) else { continue };
                let (a, b) = (a as usize, b as usize);
                let from = a + self.zs[a..b].partition_point(|&zk| zk < z.saturating_sub(1));
                for k in from..b {
                    if self.zs[k] > z.saturating_add(1) {
                        break;
                    }
                    f(self.idx[k] as usize, self.pts[k]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A cell of a [`CellGrid`] keeps its entries in the order they were added across its
    /// blocks, and after removals, on both levels.
    #[test]
    fn cell_grid_cells_keep_their_order() {
        let mut grid = CellGrid::new(1.0);
        let x = DVec3::splat(0.5);
        for i in 0..37u32 {
            grid.insert(x, i);
        }
        assert_eq!(grid.fine_cell(key3(x, 1.0)), Some((0..37).collect()));
        grid.retain_at(x, |&i| i % 3 != 0);
        let kept: Vec<u32> = (0..37).filter(|i| i % 3 != 0).collect();
        assert_eq!(grid.fine_cell(key3(x, 1.0)), Some(kept.clone()));
        let mut coarse = vec![];
        grid.any_within(x, 40.0, |run| {
            coarse.extend_from_slice(run);
            false
        });
        assert_eq!(coarse, kept);
        grid.insert(x, 99);
        assert_eq!(grid.fine_cell(key3(x, 1.0)).unwrap().last(), Some(&99));
    }

    proptest! {
        /// A [`CellGrid`] finds exactly the entries a look through every point finds: within a
        /// radius under a cell (the box of fine cells), of several cells (the coarse level) and
        /// of more than [`NEAR_CELLS`] coarse cells (every cell), around points inside and far
        /// outside the cloud, after some entries were removed; and [`any_cell_within`] stops at
        /// the first entry, in key order, that the full 27-cell walk stops at.
        #[test]
        fn cell_grid_finds_what_a_full_search_finds(
            pts in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 1..120),
            queries in prop::collection::vec(((-3.0f64..3.0, -3.0f64..3.0, -3.0f64..3.0), 0.0f64..4.0), 1..40),
            cell in 0.01f64..0.3,
            drop_every in 2usize..7,
        ) {
            let pts: Vec<DVec3> = pts.iter().map(|&(x, y, z)| DVec3::new(x, y, z)).collect();
            let mut grid = CellGrid::new(cell);
            for (i, &p) in pts.iter().enumerate() {
                grid.insert(p, (i, p));
            }
            for (i, &p) in pts.iter().enumerate().filter(|(i, _)| i % drop_every == 0) {
                grid.retain_at(p, |&(j, _)| j != i);
            }
            let kept = |i: usize| i % drop_every != 0;
            for &((x, y, z), r) in &queries {
                let q = DVec3::new(x, y, z);
                // Radii from a hundredth of a cell to far beyond the cloud.
                let r = r * r * r / 16.0 + 0.01 * cell;
                let mut found = vec![];
                grid.any_within(q, r, |v| {
                    found.extend(v.iter().filter(|(_, p)| (*p - q).length() < r).map(|&(i, _)| i));
                    false
                });
                found.sort();
                let want: Vec<usize> = (0..pts.len()).filter(|&i| kept(i) && (pts[i] - q).length() < r).collect();
                prop_assert_eq!(&found, &want, "query {:?} r {}", q, r);

                // The first entry within `r` by cell key, as the walk over the 27 cells around
                // `q`'s gives it (for a reach of one cell).
                if r < cell {
                    let k = key3(q, cell);
                    let mut first_full = None;
                    'full: for dx in -1..=1 {
                        for dy in -1..=1 {
                            for dz in -1..=1 {
                                if let Some(v) = grid.fine_cell((k.0 + dx, k.1 + dy, k.2 + dz)) {
                                    if let Some(&(i, _)) = v.iter().find(|(_, p)| (*p - q).length() < r) {
                                        first_full = Some(i);
                                        break 'full;
                                    }
                                }
                            }
                        }
                    }
                    let mut first = None;
                    any_cell_within(&grid.fine, q, cell, r, |c| {
                        first = grid.runs(c).flatten().find(|(_, p)| (*p - q).length() < r).map(|&(i, _)| i);
                        first.is_some()
                    });
                    prop_assert_eq!(first, first_full);
                }
            }
        }
    }
}
