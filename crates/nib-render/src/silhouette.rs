//! Silhouette tracing on the surface ([F05] §5, Eqs. 10–16).
//!
//! The silhouette (contour generator) is the curve where `φ = 0` and `∇φ·V = 0` (Eqs. 10–11).
//! We use the unnormalised form `h(x) = ∇φ(x)·w(x)` with `w = x − eye` (perspective) or the
//! forward axis (orthographic): same zero set, and its gradient is exact from the Hessian,
//! `∇h = Hφ w + ∇φ` (perspective) or `Hφ w`.
//!
//! - Seeds: particles with `|n·V| < κ_threshold` (Eq. 12), and — because the paper concedes
//!   that silhouettes are missed where no particle lands — a fallback that scans camera rays on a
//!   coarse image grid and seeds wherever neighbouring rays go from hit to miss or jump in depth
//!   (an occluding contour lies between them), unless a visible stretch of an already traced
//!   chain passes within half a pixel of the pair ([`fallback_scan`] states the guarantee).
//!   The same scan hands neighbouring hits on different smooth pieces to the feature stage as
//!   crease start pairs ([`fallback_scan_with`]). Once the feature lines are traced, the points
//!   where a piece's `n·V` changes sign along a crease seed the silhouettes that end there
//!   ([`trace_junction_silhouettes`]): a distant wheel's disc rim, a few pixels long between
//!   two creases, that neither particles nor the coarse scan find. Across a part thinner than
//!   [`SilhouetteConfig::thin_px`] each traced contour seeds the one on the far side
//!   ([`thin_part_seeds`]: a distant axle's two contours lie between two scan rays). Not
//!   guaranteed: a silhouette that ends on no traced crease and is smaller than the scan grid
//!   is still missed. Fallback and thin-part seeds count as covered only by a traced chain that
//!   runs through them ([`FALLBACK_COVER`]): a distant wheel's contour a pixel from the car
//!   body's is its own. Between two hits that both face the eye, [`depth_jump`] also looks for a
//!   fold where their normals turn ([`FOLD_TURN`]): across a part a few rays thick, the contour
//!   lies between two such hits (the ray-cast reference shares the test).
//!   Rays are culled by cone marching with the field's Lipschitz bound (a beam quadtree over the
//!   grid), which never turns a hit into a miss. Counts per seeding are reported.
//! - Tracing: a predictor step (Eq. 13, but along the exact curve tangent `∇φ × ∇h`, see
//!   [`Tracer`]'s notes), then a corrector. The
//!   paper's two correctors (Eqs. 14–16) are damped steps along `∇φ` and along `U × ∇φ`; we take
//!   the minimum-norm Newton step on both constraints at once, which is their undamped form and
//!   converges quadratically, so chain points satisfy both equations to ~1e-10 of the model size.
//!   The step is `step_px` pixels in the image at the point's depth (bounded in 3D).
//! - A fine spatial grid of traced points stops re-tracing and detects ends: a chain closes when
//!   it returns to its start heading towards it, ends when it meets another chain on a sheet
//!   facing the same way (the far contour of a thin part is another chain), and stops at an
//!   abrupt normal change (a CSG junction, where feature lines take over). Each seed is traced
//!   both ways, the two walks side by side (the backward one is tested against the forward half
//!   once that is known, so the chain is the same as walking one after the other); a loop
//!   closes within 1.5 steps *at its own depth* (in steps at the model's centre a
//!   near arc ending on a crease closed across its gap). Then chain ends closer than `link_px`
//!   are linked, and chains that ended because the corrector failed are retried from that end
//!   with a quarter of the step.
//! - Every walk has a point cap ([`SilhouetteConfig::max_points`]); hitting it is reported.

use crate::camera::{Camera, CameraFrame};
use crate::feature_lines::{PieceKey, Straddle};
use crate::hidden_stretches::HiddenStretches;
use crate::particles::{segment_distance, CellGrid, CellMap};
use crate::raycast::{beam_clear, first_hit_tol, Beam, BeamClear, MarchConfig};
use glam::{DVec2, DVec3};
use nib_field::Surface;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;

/// The corrector accepts its point once a Newton step is shorter than this fraction of the
/// largest move allowed (about a tracing step). Newton converges quadratically here: along the
/// stalagmite's contours successive steps measured 3e-2, 3e-4, 2e-8 and 7e-15 of the reach, so
/// the point after a step under 1e-3 is exact to ~1e-7 of a step (~1e-7 px), and the jet it
/// keeps (taken before that step, for the next tangent and the facing normal) is off by at most
/// 1e-3 of a step in position. Iterating on to 1e-6 of the reach cost one more Hessian in most
/// corrections: per traced point (seed corrections and failed tries included) 4.1 instead of
/// 3.0 on the seashell's orbit, 4.4 instead of 3.2 on the stalagmite's (to 1e-11 of the
/// model's size, yet one more).
pub const NEWTON_ACCEPT: f64 = 1e-3;

/// The corrector gives up once this many Newton steps leave it still more than 1e-2 of its
/// reach from converging. From a predictor a step off the curve, Newton is in its quadratic
/// regime within two or three steps; one that is not by the sixth is cycling between two
/// points (steps of 1 and 0.5 reach alternating, where a walk's predictor pokes into the next
/// piece across a crease) and ran to its cap of 12 unconverged: on the train a third of the
/// walk's corrector iterations. The walk then halves its step as it did after the cap.
const GIVE_UP_AFTER: usize = 6;

/// A walk's point matches a remembered hidden stretch's point within this many steps
/// ([`crate::hidden_stretches`]). The contour moves over the surface between orbit frames; a
/// point it moved farther from only costs the tracing the memory would have saved.
pub const HIDDEN_MATCH: f64 = 1.5;

/// Silhouette settings.
#[derive(Clone, Copy, Debug)]
pub struct SilhouetteConfig {
    /// Seed test `|n·V| < threshold` for particles ([F05] Eq. 12 uses 0.05; the default is
    /// 0.1). Why wider: a contour loop born on an orbit frame (a fold's lips, a pixel or two
    /// wide) is seeded by a particle in the band or waits for its scan stripe, and at 0.05 no
    /// particle lay in it for up to three frames. A 60-frame 3° stalagmite orbit (every 2nd
    /// frame from the 8th): recall mean 99.54 → 99.65 %, least frame 98.47 → 98.74 %; the
    /// seashell's 40-frame 99.67 → 99.72 %; single views unchanged. The extra seeds cost
    /// little: most find their chain traced at the corrector's first step.
    pub seed_threshold: f64,
    /// Target step along the silhouette, in image pixels.
    pub step_px: f64,
    /// Largest 3D step, as a fraction of the model's diagonal.
    pub max_step_frac: f64,
    /// Newton iterations per corrector.
    pub newton_iters: usize,
    /// Point cap per chain.
    pub max_points: usize,
    /// Chain ends closer than this (pixels, at their depth) are linked.
    pub link_px: f64,
    /// Spacing of the fallback seed grid in pixels (0 disables the fallback).
    pub fallback_px: f64,
    /// Frames of a camera sequence that share one fallback scan: each scans every this-many-th
    /// stripe of the grid, in turn ([`ScanPart`]), and the chains of the frame before seed the
    /// next. The first frame, and any frame whose camera jumped, scans the whole grid; 1 scans
    /// it every frame.
    pub fallback_frames: usize,
    /// The most frames one round of the fallback scan may be dealt over ([`ScanCadence`]): a
    /// round of `fallback_frames` frames whose scans seed no chain is followed by one twice as
    /// long, up to this many frames, and a scan that seeds a chain brings the round back to
    /// `fallback_frames` for four times this many frames. Equal to `fallback_frames` (or less)
    /// keeps the round fixed.
    pub fallback_frames_max: usize,
    /// Frames that share the fallback scan also scan, in full, the bands along the image's
    /// edges that came into view since the frame before ([`entry_border`], [`ScanPart::border`]),
    /// each at most this many pixels wide; 0 scans only the dealt stripes. What comes into
    /// view through an edge of an orbit's image was traced on no earlier frame, and the
    /// stripes find it only when theirs comes by.
    pub fallback_border_px: f64,
    /// Retries with a smaller step for chains whose corrector failed.
    pub retries: usize,
    /// Also trace silhouettes from the points where one ends on a feature line
    /// ([`trace_junction_silhouettes`]; needs feature lines).
    pub junctions: bool,
    /// Parts thinner than this many pixels get the contour on their far side seeded from each
    /// traced one ([`thin_part_seeds`]; 0 disables).
    pub thin_px: f64,
    /// On the frames of a camera sequence, a walk ends once it reaches a contour stretch that
    /// the frames before found hidden at least this many pixels of contour from any visible
    /// point ([`crate::hidden_stretches`]; 24 is a good value); 0, the default, traces every
    /// hidden contour in full. It pays where hidden contours are long and far from visible ink
    /// (the stalagmite's orbit frames: 0.75 of the time), not on the seashell or the train.
    /// Single views always trace in full, and so do frames with surfel hidden lines.
    pub prune_hidden_px: f64,
}

impl Default for SilhouetteConfig {
    fn default() -> Self {
        SilhouetteConfig {
            seed_threshold: 0.1,
            step_px: 2.0,
            max_step_frac: 0.01,
            newton_iters: 12,
            max_points: 200_000,
            link_px: 3.0,
            fallback_px: 4.0,
            fallback_frames: 4,
            fallback_frames_max: 16,
            fallback_border_px: 128.0,
            retries: 2,
            junctions: true,
            thin_px: 4.0,
            prune_hidden_px: 0.0,
        }
    }
}

/// How a chain end came about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// The chain closed on itself.
    Loop,
    /// It met another chain.
    Joined,
    /// It reached an abrupt normal change (CSG junction / feature).
    Junction,
    /// The corrector failed even at the smallest step.
    Stuck,
    /// It left the model's bounds.
    Bounds,
    /// It hit the point cap.
    Cap,
    /// It reached a stretch the frames before found deep in hidden territory
    /// ([`crate::hidden_stretches`]): the contour goes on, hidden.
    Hidden,
}

/// The rest of a walk's chain, which the walk must not run onto: its points by grid cell
/// ([`Tracer::prior`]), and the chain's far end, where a loop closes ([`Tracer::prior_end`]).
struct Prior {
    start: DVec3,
    cells: CellMap<(i64, i64, i64), Vec<DVec3>>,
}

/// What [`Tracer::walk`] found: its points and their normals, how it ended, and the steps it
/// took before its [`Prior`] was known.
struct Walked {
    pts: Vec<DVec3>,
    nrm: Vec<Option<DVec3>>,
    end: End,
    unchecked: Vec<Unchecked>,
}

/// A walk's step `x → y` not tested against its [`Prior`] ([`Tracer::settle`]): the walk had
/// `len` points before `y` (whose normal is `ny`), had `travelled` with the step, and had
/// counted `crease_skips` up to it.
struct Unchecked {
    x: DVec3,
    y: DVec3,
    ny: Option<DVec3>,
    step: f64,
    travelled: f64,
    len: usize,
    crease_skips: usize,
}

/// Which seeding found a chain.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seeding {
    /// A particle near the silhouette.
    Particle,
    /// The image-space fallback.
    Fallback,
    /// A chain of the frame before ([`trace_silhouettes_frame`]).
    Carried,
}

/// A traced silhouette chain in world space.
#[derive(Clone, Debug)]
pub struct Chain {
    /// Points along the chain.
    pub points: Vec<DVec3>,
    /// True when the chain is a closed loop.
    pub closed: bool,
    /// How each end came about (`[start, end]`).
    pub ends: [End; 2],
    /// Which seeding found it.
    pub seeding: Seeding,
}

/// Counts reported per frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct SilhouetteStats {
    /// Particles that passed the seed test.
    pub particle_seeds: usize,
    /// Chains traced from particle seeds.
    pub particle_chains: usize,
    /// Frames of the fallback scan's round this frame belongs to ([`ScanCadence`]; 1 for a
    /// full scan).
    pub scan_round: usize,
    /// Fallback seeds found by the image scan.
    pub fallback_seeds: usize,
    /// Chains traced from fallback seeds (silhouettes the particles missed).
    pub fallback_chains: usize,
    /// Their length in the image, in whole pixels (their stretches in front of the eye).
    pub fallback_px: usize,
    /// Seeds from the chains of the frame before ([`trace_silhouettes_frame`]).
    pub carried_seeds: usize,
    /// Chains traced from them (silhouettes the particles missed, found by an earlier frame).
    pub carried_chains: usize,
    /// Fallback ray pairs that might seed, skipped because a traced chain already explains them.
    pub fallback_covered: usize,
    /// Fallback rays answered "miss" by the beam test without marching.
    pub fallback_culled: usize,
    /// Chain-end links made.
    pub links: usize,
    /// Retries with smaller steps.
    pub retries: usize,
    /// Walks that hit the point cap.
    pub capped: usize,
    /// Seeds whose corrector did not converge.
    pub seed_failures: usize,
    /// Points where a silhouette of one smooth piece ends on a feature line
    /// ([`trace_junction_silhouettes`]).
    pub junction_seeds: usize,
    /// Chains traced from those points (silhouettes the particles and the scan missed).
    pub junction_chains: usize,
    /// Points across a thin part from a traced contour ([`thin_part_seeds`]).
    pub thin_seeds: usize,
    /// Chains traced from those points (the far contour of a part thinner than the scan grid).
    pub thin_chains: usize,
    /// Walks that ended on a stretch remembered hidden ([`End::Hidden`]).
    pub hidden_ends: usize,
    /// Of those, ends found visible after all and walked on in full.
    pub hidden_resumed: usize,
    /// Seeds where a remembered hidden stretch comes near the last frame's visible ink
    /// ([`HiddenStretches::seeds`]).
    pub hidden_boundary_seeds: usize,
    /// Particle, carried and thin-part seeds skipped on a stretch remembered hidden.
    pub hidden_seeds: usize,
    /// Carried chains whose every seed was skipped as hidden, carried on to the next frame as
    /// one seed each ([`kept_hidden`]).
    pub hidden_kept: usize,
    /// Particle and carried seeds counted as covered after the corrector's first step
    /// ([`Tracer::first_step_covered`]).
    pub early_covered: usize,
    /// Walk steps' corrector runs not made because the predicted point lay across a crease
    /// (another piece's region key): the step was halved at once.
    pub crease_skips: usize,
}

impl SilhouetteStats {
    /// Add the counts a walk keeps ([`Tracer::walk`]).
    fn add_walk(&mut self, w: &SilhouetteStats) {
        self.crease_skips += w.crease_skips;
        self.hidden_ends += w.hidden_ends;
        self.capped += w.capped;
    }
}

/// A traced point in the [`Tracer`]'s grid: its chain, its index there, and its position (a
/// copy, so the neighbour tests reject the far points of a cell without reading the chain).
#[derive(Clone, Copy, Debug)]
struct GridPoint {
    chain: u32,
    index: u32,
    p: DVec3,
}

/// Context for tracing in one view.
pub struct Tracer<'a> {
    s: &'a Surface<'a>,
    straddle: &'a Straddle<'a>,
    cam: &'a Camera,
    /// The camera's basis, computed once for the steps.
    frame: CameraFrame,
    cfg: &'a SilhouetteConfig,
    diag: f64,
    tol: f64,
    max_step: f64,
    nominal: f64,
    grid: CellGrid<GridPoint>,
    chains: Vec<Chain>,
    /// Stretches remembered hidden and the frame's number, when walks may end on them.
    hidden: Option<(&'a HiddenStretches, u64)>,
    /// The outward normals at the traced points, from the corrector's jets.
    normals: crate::visibility::KnownNormals,
}

impl<'a> Tracer<'a> {
    /// A tracer for one view.
    pub fn new(
        s: &'a Surface<'a>,
        straddle: &'a Straddle<'a>,
        cam: &'a Camera,
        cfg: &'a SilhouetteConfig,
    ) -> Tracer<'a> {
        let b = s.bounds();
        let diag = b.diagonal();
        let max_step = cfg.max_step_frac * diag;
        let nominal = (cfg.step_px * cam.world_per_px(b.center())).min(max_step);
        Tracer {
            s,
            straddle,
            cam,
            frame: cam.frame(),
            cfg,
            diag,
            tol: 1e-11 * diag,
            max_step,
            nominal,
            grid: CellGrid::new(2.0 * nominal),
            chains: vec![],
            hidden: None,
            normals: Default::default(),
        }
    }

    /// A remembered hidden stretch's point within [`HIDDEN_MATCH`] steps of `x` on a sheet
    /// facing the way `nrm` does.
    fn remembered_hidden(&self, x: DVec3, step: f64, nrm: DVec3) -> bool {
        self.hidden
            .is_some_and(|(h, frame)| h.near(frame, x, HIDDEN_MATCH * step, |p| self.facing_alike(p, nrm)).is_some())
    }

    fn step_at(&self, x: DVec3) -> f64 {
        self.frame.trace_step(x, self.cfg.step_px).clamp(1e-6 * self.diag, self.max_step)
    }

    /// Newton projection onto `φ = 0, ∇φ·w = 0` (minimum-norm step). `None` if it fails.
    pub fn correct(&self, x: DVec3, max_move: f64) -> Option<DVec3> {
        self.correct_local(x, max_move).map(|(y, _)| y)
    }

    /// [`Tracer::correct`], with the jet of its last iteration: taken where the final step
    /// was shorter than [`NEWTON_ACCEPT`] of the reach (or `1e-11` of the model's size), so it
    /// serves as the jet at the corrected point. The walk takes the next tangent and the facing
    /// normal from it instead of two more evaluations per step.
    fn correct_local(&self, x: DVec3, max_move: f64) -> Option<(DVec3, nib_field::Local)> {
        self.correct_from(x, max_move, None)
    }

    /// [`Tracer::correct_local`], given the jet at `x` where it is known.
    fn correct_from(
        &self,
        x: DVec3,
        max_move: f64,
        first: Option<nib_field::Local>,
    ) -> Option<(DVec3, nib_field::Local)> {
        self.correct_with(x, max_move, first.map(|l| (l, ())), |p| (self.s.local(p), ())).map(|(y, l, ())| (y, l))
    }

    /// [`Tracer::correct_from`] whose jets come with something more of their point, `eval`
    /// giving both (the walk's piece keys: [`Straddle::key_local`]): returned with the jet it
    /// returns, so of the point the last Newton step started from — within [`NEWTON_ACCEPT`]
    /// of the reach of the corrected point.
    #[inline(always)]
    fn correct_with<K>(
        &self,
        mut x: DVec3,
        max_move: f64,
        mut first: Option<(nib_field::Local, K)>,
        eval: impl Fn(DVec3) -> (nib_field::Local, K),
    ) -> Option<(DVec3, nib_field::Local, K)> {
        let start = x;
        for k in 0..self.cfg.newton_iters {
            let (l, key) = first.take().unwrap_or_else(|| eval(x));
            let (mut d, w, c2, j2) = self.newton_step(&l, x)?;
            let j1 = l.grad;
            let dl = d.length();
            if dl > 0.5 * max_move {
                d *= 0.5 * max_move / dl;
            }
            x += d;
            if (x - start).length() > 2.0 * max_move {
                return None;
            }
            if k + 1 >= GIVE_UP_AFTER && dl > 1e-2 * max_move {
                return None;
            }
            if dl < self.tol.max(NEWTON_ACCEPT * max_move) {
                // A vanishing step proves convergence only where the two constraints are
                // independent. On a planar face (a disc's, whose field depends on one
                // coordinate) `Hφ·w ∥ ∇φ`: the step fixes φ and stalls with n·V far from 0
                // (the locomotive's wheel face drew a "silhouette" straight across its hub).
                // There the step leaves the silhouette residual as it was; elsewhere its
                // linear part removes it. So the test is on the residual the step leaves,
                // `c2 + ∇h·d` (up to `dl²`): the residual before the step is `|∇h|·dl`, which
                // across a part thinner than a step (κ·step > 1) exceeds any bound fit for
                // the stall, and rejected good points there.
                let ok = (c2 + j2.dot(d)).abs() <= 1e-6 * j1.length() * w.length();
                return ok.then_some((x, l, key));
            }
        }
        // Accept if the residuals are tiny even without a tiny last step.
        let (l, key) = eval(x);
        let g = l.grad.length();
        let w = self.cam.view_vec(x);
        let ok = l.phi.abs() < 1e-9 * self.diag * g && l.grad.dot(w).abs() < 1e-9 * g * w.length();
        ok.then_some((x, l, key))
    }

    /// Whether the corrector's first step from `x`, shorter than [`EARLY_MOVE`] steps (and
    /// than the reach), lands within [`EARLY_NEAR`] steps of a segment of a chain traced
    /// already, on a sheet facing the same way: a seed that one step takes there would be found
    /// covered after the whole correction. Otherwise the jet at `x`, for the corrector to start
    /// from.
    fn first_step_covered(&self, x: DVec3, reach: f64) -> Result<(), nib_field::Local> {
        let l = self.s.local(x);
        if let (Some(n), Some((d, ..))) = (l.normal(), self.newton_step(&l, x)) {
            let step = self.step_at(x);
            if d.length() < reach.min(EARLY_MOVE * step) && self.near_traced_segment(x + d, EARLY_NEAR * step, step, n)
            {
                return Ok(());
            }
        }
        Err(l)
    }

    /// The corrector's minimum-norm Newton step at `x` (jet `l`) towards `φ = 0, ∇φ·w = 0`,
    /// with `w`, the silhouette residual `∇φ·w` and its gradient; `None` where the two
    /// constraints are dependent.
    fn newton_step(&self, l: &nib_field::Local, x: DVec3) -> Option<(DVec3, DVec3, f64, DVec3)> {
        let w = self.cam.view_vec(x);
        let j1 = l.grad;
        let j2 = l.hess * w + if self.cam.is_perspective() { l.grad } else { DVec3::ZERO };
        let (c1, c2) = (l.phi, l.grad.dot(w));
        let (a11, a12, a22) = (j1.dot(j1), j1.dot(j2), j2.dot(j2));
        let det = a11 * a22 - a12 * a12;
        if !(det > 1e-300 * a11 * a22) || !det.is_finite() {
            return None;
        }
        let l1 = (-c1 * a22 + c2 * a12) / det;
        let l2 = (-c2 * a11 + c1 * a12) / det;
        Some((j1 * l1 + j2 * l2, w, c2, j2))
    }

    /// Direction of the contour generator at `x`: `∇φ × ∇h`. Eq. 13's `∇φ × V` has the same
    /// image direction, but in 3D the curve runs conjugate to V and leaves `∇φ × V` by a wide
    /// angle in hyperbolic regions near cusps, where the paper's predictor stalls.
    fn tangent(&self, l: &nib_field::Local, x: DVec3, n: DVec3) -> DVec3 {
        let w = self.cam.view_vec(x);
        let gh = l.hess * w + if self.cam.is_perspective() { l.grad } else { DVec3::ZERO };
        let t = l.grad.cross(gh);
        if t.length_squared() > 1e-30 * (l.grad.length_squared() * gh.length_squared()) {
            t
        } else {
            n.cross(self.cam.view_dir(x))
        }
    }

    fn key(&self, x: DVec3) -> (i64, i64, i64) {
        crate::cells::key3(x, 2.0 * self.nominal)
    }

    /// Whether a traced point of a chain other than `skip` lies within `r` of `x` on a sheet
    /// facing the same way: its outward normal less than 90° from `nrm`, the normal at `x`.
    ///
    /// Why the facing test: the two contours of a part thinner than a step — the top and bottom
    /// of a distant axle, 1.3 px apart, or a distant wheel's outer and hole contours — are
    /// closer in 3D than the join distance, and without it the second was taken for the first
    /// (its seeds covered, its walk "joined" at once) and never drawn. Along one contour
    /// generator the normal turns continuously, so a chain meeting itself or another stretch of
    /// the same contour still matches; the two sides of a thin part face opposite ways. The
    /// candidate's normal is evaluated only for points within `r` (rare outside joins).
    fn near_other(&self, x: DVec3, r: f64, skip: Option<u32>, nrm: DVec3) -> bool {
        self.any_cell_within(x, r, |v| {
            v.iter().any(|&GridPoint { chain: c, p, .. }| {
                Some(c) != skip && (p - x).length() < r && self.facing_alike(p, nrm)
            })
        })
    }

    /// Whether `visit` holds for a grid cell that can hold a traced point within `r` of `x`
    /// ([`CellGrid::any_within`]).
    fn any_cell_within(&self, x: DVec3, r: f64, visit: impl FnMut(&[GridPoint]) -> bool) -> bool {
        self.grid.any_within(x, r, visit)
    }

    /// Whether a traced segment (two neighbouring points of a chain) passes within `r` of `x`
    /// on a sheet facing the same way as `nrm` ([`Tracer::near_other`]'s facing test, at the
    /// segment's nearer end). Points `step` or less apart are looked up within `r + step`.
    ///
    /// Why segments: a seed corrected onto a traced contour lies on the polyline between two
    /// of its points, up to a pixel from either at the 2 px step, so a test on points alone
    /// needs a reach of a step or more to recognise it — and that reach took the contours of a
    /// distant wheel, 3 px across, for the car body's contour beside them (see
    /// [`FALLBACK_COVER`]).
    fn near_traced_segment(&self, x: DVec3, r: f64, step: f64, nrm: DVec3) -> bool {
        let seg_dist = |a: DVec3, b: DVec3| segment_distance(x, a, b);
        self.any_cell_within(x, r + step, |v| {
            v.iter().any(|&GridPoint { chain: c, index: i, p }| {
                if (p - x).length() > r + step {
                    return false;
                }
                let ch = &self.chains[c as usize];
                let (pts, i) = (&ch.points, i as usize);
                debug_assert_eq!(pts[i], p, "the grid's copy of a chain point is stale");
                let n = pts.len();
                let next = if i + 1 < n { Some(i + 1) } else { (ch.closed && n > 2).then_some(0) };
                let near = (p - x).length() < r
                    || next.is_some_and(|j| (pts[j] - p).length() <= 2.0 * step && seg_dist(p, pts[j]) < r);
                near && self.facing_alike(p, nrm)
            })
        })
    }

    /// Whether the outward normal at `p` is less than 90° from `nrm` (true where either is
    /// unknown).
    fn facing_alike(&self, p: DVec3, nrm: DVec3) -> bool {
        match self.normals.normal(self.s, p) {
            Some(n) => !(n.dot(nrm) < 0.0),
            None => true,
        }
    }

    fn insert(&mut self, c: u32, i: u32) {
        let p = self.chains[c as usize].points[i as usize];
        self.grid.insert(p, GridPoint { chain: c, index: i, p });
    }

    /// Walk from `x` in direction sign `dir` (±1 relative to `∇φ × V`). Returns the points
    /// (excluding `x`), the outward normal at each from its corrector's jet (`None` where it has
    /// none: a crease point), and how the walk ended. `own` is the chain being built (for loops);
    /// `prior` holds the rest of it, which this walk must not run onto ([`Prior`]).
    ///
    /// `prior` may still be empty when the walk starts, and be set while it runs: the backward
    /// walk from a seed runs beside the forward one ([`Tracer::trace_from_within`]). The steps
    /// taken before it was set come back unchecked against it, for [`Tracer::settle`]; the
    /// walk gives up (its result unused) once `cancel` is set. `launch` is called once the walk
    /// has [`BESIDE_AFTER`] points (to start the backward walk beside it).
    #[allow(clippy::too_many_arguments)]
    fn walk(
        &self,
        x0: DVec3,
        dir: f64,
        own: u32,
        scale: f64,
        prior: &OnceLock<Prior>,
        cancel: Option<&AtomicBool>,
        launch: Option<&dyn Fn()>,
        stats: &mut SilhouetteStats,
    ) -> Walked {
        let (mut pts, mut nrm) = (vec![], vec![]);
        let mut unchecked: Vec<Unchecked> = vec![];
        let mut known = prior.get();
        let mut x = x0;
        let mut prev_t: Option<DVec3> = None;
        let bounds = self.s.bounds().expand(0.01 * self.diag);
        let mut travelled = 0.0;
        let (mut check, mut next_check) = ((x0, 0usize), 1usize);
        // This walk's points (by index), by grid cell.
        let mut visited: CellMap<(i64, i64, i64), Vec<(u32, DVec3)>> = CellMap::default();
        // The jet at `x` when the corrector that found it already evaluated it.
        let mut at_x: Option<nib_field::Local> = None;
        // `x`'s piece key for the straddle tests (`y`'s from the step before): one region
        // evaluation a step instead of two, the same answers (on the train 4 % of the frame's CPU
        // samples went to these tests).
        let mut key_x: Option<PieceKey> = None;
        let mut last_step = 0.0;
        // Whether the step before skipped a predicted point across a crease: the walk is
        // coming up to one, and this step's first prediction is likely across it too.
        let mut near_crease = false;
        let walked = |pts, nrm, end, unchecked| Walked { pts, nrm, end, unchecked };
        for _ in 0..self.cfg.max_points {
            if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
                return walked(pts, nrm, End::Cap, unchecked);
            }
            if known.is_none() {
                known = prior.get();
            }
            let l = at_x.take().unwrap_or_else(|| self.s.local(x));
            let n = match l.normal() {
                Some(n) => n,
                None => return walked(pts, nrm, End::Stuck, unchecked),
            };
            let mut t = self.tangent(&l, x, n);
            let tl = t.length();
            if tl < 1e-12 {
                return walked(pts, nrm, End::Stuck, unchecked);
            }
            t /= tl;
            t *= match prev_t {
                Some(p) => {
                    if t.dot(p) < 0.0 {
                        -1.0
                    } else {
                        1.0
                    }
                }
                None => dir,
            };
            let mut s = self.step_at(x) * scale;
            let mut next = None;
            // The contour's turning per unit length, from the last chord's direction (the
            // tangent at its midpoint, to second order) to this point's tangent: the first
            // predictor follows the bend, so it starts the corrector closer. Per traced point,
            // 3.0 Hessians instead of 3.2 on the seashell's wiggly contours; the stalagmite's
            // are unchanged.
            let bend = match prev_t {
                Some(p) if last_step > 0.0 => (t - p) / (0.5 * last_step),
                _ => DVec3::ZERO,
            };
            let kx = *key_x.get_or_insert_with(|| self.straddle.key(x));
            let mut key_y = None;
            let mut skipped = near_crease;
            near_crease = false;
            for h in 0..6 {
                let ahead = if h == 0 { x + t * s + bend * (0.5 * s * s) } else { x + t * s };
                // A predicted point across a crease (on another piece) gets no corrector run:
                // the step is halved at once. On the train, 11 in 12 such runs failed, at five
                // jets each (57 % of the corrector's jets in a steady frame), and its orbit's
                // recall did not drop without them.
                //
                // The key comes with the corrector's first jet, and the corrected point's with
                // its last ([`Tracer::correct_with`]): asked on their own, the two keys a step
                // cost more than its corrector (on the train a key is two thirds of a jet, and
                // a step about two jets). After a skip, in this step or the one before, the next
                // prediction is likelier across the crease too, and its key is asked alone
                // first.
                let first = if skipped {
                    let k = self.straddle.key(ahead);
                    (!self.straddle.keys_straddle(kx, k)).then_some(None)
                } else {
                    let (l, k) = self.straddle.key_local(ahead);
                    (!self.straddle.keys_straddle(kx, k)).then_some(Some((l, k)))
                };
                skipped = first.is_none();
                near_crease |= skipped;
                if let Some(first) = first {
                    if let Some((y, ly, ky)) = self.correct_with(ahead, s, first, |p| self.straddle.key_local(p)) {
                        let chord = y - x;
                        if chord.dot(t) > 0.25 * s && chord.length() < 2.0 * s {
                            next = Some(y);
                            at_x = Some(ly);
                            key_y = Some(ky);
                            break;
                        }
                    }
                } else {
                    stats.crease_skips += 1;
                }
                // A crease within 1/32 of a step ahead (this piece's silhouette ends on it, 0.06
                // px away at the 2 px step): finish here. Halving the step further and then
                // retrying the "stuck" end at a quarter step only failed again, a corrector
                // run of up to 12 Hessians each time: on the train such ends cost four fifths
                // of the corrector's work.
                if h == 0 && self.straddle.keys_straddle(kx, self.straddle.key(x + t * (s / 32.0))) {
                    return walked(pts, nrm, End::Junction, unchecked);
                }
                s *= 0.5;
            }
            let Some(y) = next else { return walked(pts, nrm, End::Stuck, unchecked) };
            // The normal at `y`, from the corrector's jet there.
            let ny = at_x.as_ref().and_then(|l| l.normal());
            if !bounds.contains(y) {
                return walked(pts, nrm, End::Bounds, unchecked);
            }
            // The key of the point the corrector's last jet was taken at.
            let ky = key_y.unwrap_or_else(|| self.straddle.key(y));
            if self.straddle.keys_straddle(kx, ky) {
                // The silhouette of one piece ends at the crease: finish exactly on it so the
                // chain meets the feature line there.
                let (a, b) = self.straddle.tighten(x, y, 1e-6 * self.diag, 40);
                if let Some(c) = self.straddle.crease_point(a, b).filter(|c| (*c - x).length() < 2.0 * s) {
                    pts.push(c);
                    nrm.push(None);
                }
                return walked(pts, nrm, End::Junction, unchecked);
            }
            let step = (y - x).length();
            // A walk that comes back onto an earlier point of its own is cycling (seen on the
            // stalagmite: predictor and corrector revisited the same few points until the point
            // cap). Brent's checkpoints at powers of two catch a cycle of any period p within
            // about 2p steps at O(1) cost per step; a real loop ends at its start first. The
            // test is on the step's segment, not its end: a walk round a loop of hundreds of
            // points passes a checkpoint within a few hundredths of a step, but its points fall
            // anywhere along the step, and one such walk went round a 4,940-point loop of the
            // stalagmite 14 times (0.45 s of one orbit frame) before a point came within a
            // quarter step of one.
            if pts.len() > check.1 + 2 && segment_distance(check.0, x, y) < 0.25 * step {
                return walked(pts, nrm, End::Stuck, unchecked);
            }
            if pts.len() == next_check {
                check = (y, pts.len());
                next_check *= 2;
            }
            travelled += step;
            // Back near the start or onto the rest of its chain ([`Tracer::prior_end`]), or,
            // while that is not known yet, noted for [`Tracer::settle`].
            match known {
                Some(p) => match self.prior_end(p, x, y, step, travelled, scale) {
                    Some(End::Loop) => {
                        pts.push(y);
                        nrm.push(ny);
                        return walked(pts, nrm, End::Loop, unchecked);
                    }
                    Some(e) => return walked(pts, nrm, e, unchecked),
                    None => {}
                },
                None => unchecked.push(Unchecked {
                    x,
                    y,
                    ny,
                    step,
                    travelled,
                    len: pts.len(),
                    crease_skips: stats.crease_skips,
                }),
            }
            // A walk that a near-touch of two contours took off its own loop circles another:
            // Brent's checkpoints need two or three of its periods to see that (the stalagmite's
            // walk above). Its own points, by grid cell, show the first return within a quarter
            // step.
            let cell = visited.entry(self.key(y)).or_default();
            if cell.iter().any(|&(i, p)| i as usize + 8 < pts.len() && segment_distance(p, x, y) < 0.25 * step) {
                return walked(pts, nrm, End::Stuck, unchecked);
            }
            cell.push((pts.len() as u32, y));
            if self.near_other(y, 0.75 * step, Some(own), ny.unwrap_or(DVec3::ZERO)) {
                return walked(pts, nrm, End::Joined, unchecked);
            }
            if self.remembered_hidden(y, step, ny.unwrap_or(DVec3::ZERO)) {
                pts.push(y);
                nrm.push(ny);
                stats.hidden_ends += 1;
                return walked(pts, nrm, End::Hidden, unchecked);
            }
            prev_t = Some((y - x) / step);
            last_step = step;
            pts.push(y);
            nrm.push(ny);
            if pts.len() == BESIDE_AFTER {
                if let Some(f) = launch {
                    f();
                }
            }
            x = y;
            key_x = Some(ky);
        }
        stats.capped += 1;
        walked(pts, nrm, End::Cap, unchecked)
    }

    /// The rest of a chain as a walk's [`Prior`]: `pts` and the chain's far end `start`.
    fn prior(&self, start: DVec3, pts: &[DVec3]) -> Prior {
        let mut cells: CellMap<(i64, i64, i64), Vec<DVec3>> = CellMap::default();
        for &p in pts {
            cells.entry(self.key(p)).or_default().push(p);
        }
        Prior { start, cells }
    }

    /// How the step `x → y` of a walk ends it against the rest of its chain `prior`, if it
    /// does: `Loop` (with `y` kept) back near the chain's far end, after leaving, heading
    /// towards it; `Loop` (with `y`) or `Joined` onto a point of the rest, as that point is
    /// near the far end or not. `travelled` is the walk's length with this step.
    ///
    /// The loop test's reach is in steps at this point's depth: in steps at the model's centre
    /// (`nominal`) it was five times too wide on the train's locomotive, whose hub arcs, ending
    /// on a crease at both ends with an 8 px gap, were closed across it
    /// (tests/closing_chords.rs). Keeping the last point makes the closing chord at most that
    /// reach, not a step more (a loop ends on its contour, not a chord short of it). The rest
    /// of the chain: a backward walk onto the forward one, past where that one stopped, would
    /// trace it again (on the seashell such walks retraced thousands of points).
    fn prior_end(&self, prior: &Prior, x: DVec3, y: DVec3, step: f64, travelled: f64, scale: f64) -> Option<End> {
        let to_start = prior.start - y;
        if travelled > 4.0 * step
            && to_start.length() < 1.5 * step.max(self.step_at(y) * scale)
            && to_start.dot(y - x) > 0.0
        {
            return Some(End::Loop);
        }
        let p = prior.cells.get(&self.key(y))?.iter().find(|&&p| segment_distance(p, x, y) < 0.25 * step)?;
        // Onto the rest of its chain next to where that ends: the loop is closed, a little
        // past the start test's reach.
        Some(if (*p - prior.start).length() < 4.0 * step { End::Loop } else { End::Joined })
    }

    /// A walk's result once its [`Prior`] is known: the first of its unchecked steps that
    /// [`Tracer::prior_end`] ends it at, as the walk would have had it known the prior from
    /// the start (the steps' tests are the same numbers), else the walk as it came. Also
    /// whether it was cut there, and the crease skips counted up to that step.
    fn settle(&self, prior: &Prior, w: Walked, scale: f64) -> (Walked, Option<usize>) {
        for u in &w.unchecked {
            let Some(end) = self.prior_end(prior, u.x, u.y, u.step, u.travelled, scale) else { continue };
            let Walked { mut pts, mut nrm, .. } = w;
            pts.truncate(u.len);
            nrm.truncate(u.len);
            if end == End::Loop {
                pts.push(u.y);
                nrm.push(u.ny);
            }
            let skips = u.crease_skips;
            return (Walked { pts, nrm, end, unchecked: vec![] }, Some(skips));
        }
        (w, None)
    }

    /// Record the normals a walk found at its points.
    fn record(&mut self, pts: &[DVec3], nrm: &[Option<DVec3>]) {
        for (&x, n) in pts.iter().zip(nrm) {
            if let Some(n) = *n {
                self.normals.insert(x, n);
            }
        }
    }

    /// Trace a whole chain from a seed already on the silhouette, whose outward normal is
    /// `seed_normal` where known; `None` if it is already covered by a traced chain within
    /// `reach`.
    fn trace_from_within(
        &mut self,
        seed: DVec3,
        seed_normal: Option<DVec3>,
        reach: Reach,
        seeding: Seeding,
        stats: &mut SilhouetteStats,
    ) -> Option<usize> {
        let seed_normal = seed_normal.or_else(|| self.s.normal(seed));
        let n = seed_normal.unwrap_or(DVec3::ZERO);
        let covered = match reach {
            Reach::Points(k) => self.near_other(seed, k * self.step_at(seed), None, n),
            Reach::Segments(k) => {
                let step = self.step_at(seed);
                self.near_traced_segment(seed, k * step, step, n)
            }
        };
        if covered {
            return None;
        }
        let id = self.chains.len() as u32;
        if let Some(n) = seed_normal {
            self.normals.insert(seed, n);
        }
        self.chains.push(Chain { points: vec![seed], closed: false, ends: [End::Stuck; 2], seeding });
        self.insert(id, 0);
        // Both ways from the seed at once, the backward walk on the other core where it is
        // free, once the forward walk has gone [`BESIDE_AFTER`] steps. The backward walk must
        // not run onto the forward half (but for the points next to the seed, which it leaves
        // from), and closes a loop at its far end: those tests wait for the forward walk's end,
        // and the steps taken before are tested then ([`Tracer::settle`]), so the chain is the
        // one walking forward and then backward gives. A forward walk round a loop makes the
        // backward one unneeded: it is stopped. Why: on the seashell and the stalagmite the
        // walks kept one core busy for half the silhouette stage while the fallback scan beside
        // them was long done.
        let (fwd_prior, bwd_prior, cancel) = (OnceLock::new(), OnceLock::new(), AtomicBool::new(false));
        let _ = fwd_prior.set(Prior { start: seed, cells: CellMap::default() });
        let beside: OnceLock<(Walked, SilhouetteStats)> = OnceLock::new();
        let tracer = &*self;
        let bwd_walk = || {
            let mut st = SilhouetteStats::default();
            let w = tracer.walk(seed, -1.0, id, 1.0, &bwd_prior, Some(&cancel), None, &mut st);
            (w, st)
        };
        let (launched, bwd_done) = (AtomicBool::new(false), AtomicBool::new(false));
        let (fwd, fwd_stats) = rayon::scope(|sc| {
            let launch = || {
                launched.store(true, Ordering::Relaxed);
                sc.spawn(|_| {
                    let _done = crate::SetOnDrop(&bwd_done);
                    let _ = beside.set(bwd_walk());
                })
            };
            let mut st = SilhouetteStats::default();
            let w = tracer.walk(seed, 1.0, id, 1.0, &fwd_prior, None, Some(&launch), &mut st);
            if w.end == End::Loop {
                cancel.store(true, Ordering::Relaxed);
            } else {
                let mut half = vec![seed];
                half.extend_from_slice(&w.pts);
                let _ = bwd_prior.set(tracer.prior(*half.last().unwrap(), &half[NEAR_OWN.min(half.len())..]));
            }
            // Waiting for the backward walk without sleeping ([`crate::join_awake`]).
            if launched.load(Ordering::Relaxed) {
                crate::work_until(&bwd_done);
            }
            (w, st)
        });
        // A forward walk shorter than `BESIDE_AFTER` steps leaves the backward one to be walked
        // now, with the forward half known.
        let bwd = (fwd.end != End::Loop).then(|| beside.into_inner().unwrap_or_else(bwd_walk));
        stats.add_walk(&fwd_stats);
        self.record(&fwd.pts, &fwd.nrm);
        let mut chain = Chain { points: vec![seed], closed: fwd.end == End::Loop, ends: [End::Loop; 2], seeding };
        chain.points.extend(fwd.pts);
        chain.ends[1] = fwd.end;
        if let Some((bwd, bwd_stats)) = bwd {
            let prior = bwd_prior.get().expect("set by the forward walk unless it closed a loop");
            let (bwd, cut) = self.settle(prior, bwd, 1.0);
            match cut {
                Some(skips) => stats.crease_skips += skips,
                None => stats.add_walk(&bwd_stats),
            }
            self.record(&bwd.pts, &bwd.nrm);
            let mut pts: Vec<DVec3> = bwd.pts.into_iter().rev().collect();
            pts.extend(chain.points);
            chain.points = pts;
            chain.ends[0] = bwd.end;
            if bwd.end == End::Loop {
                chain.closed = true;
            }
        }
        self.chains[id as usize] = chain;
        // Only the seed was indexed while walking.
        self.unindex(id, &[seed]);
        self.index(id);
        Some(id as usize)
    }

    /// Remove chain `id`'s entries from the grid, visiting only the cells of `old`, the
    /// points it was indexed at (a pass over the whole grid per chain was a quarter of the
    /// train's silhouette time).
    fn unindex(&mut self, id: u32, old: &[DVec3]) {
        for &p in old {
            self.grid.retain_at(p, |g| g.chain != id);
        }
    }

    fn index(&mut self, id: u32) {
        for i in 0..self.chains[id as usize].points.len() {
            self.insert(id, i as u32);
        }
    }

    /// Extend chain `id` at one end (0 = start, 1 = end) with smaller steps.
    /// Up to `rounds` rounds of [`Tracer::retry_end`] on every stuck, open end of the chains
    /// from `from` on (a retry may leave new stuck ends).
    fn retry_stuck(&mut self, from: usize, rounds: usize, stats: &mut SilhouetteStats) {
        for _ in 0..rounds {
            let stuck = self.open_ends(from, End::Stuck);
            if stuck.is_empty() {
                break;
            }
            for (i, e) in stuck {
                self.retry_end(i, e, stats);
            }
        }
    }
    /// The (chain, end) pairs of the open chains from `from` on whose end came about as `how`.
    fn open_ends(&self, from: usize, how: End) -> Vec<(usize, usize)> {
        (from..self.chains.len())
            .flat_map(|i| (0..2).map(move |e| (i, e)))
            .filter(|&(i, e)| !self.chains[i].closed && self.chains[i].ends[e] == how)
            .collect()
    }

    fn retry_end(&mut self, id: usize, end: usize, stats: &mut SilhouetteStats) {
        if self.extend_end(id, end, 0.25, stats) {
            stats.retries += 1;
        }
    }

    /// Walk on from one end of chain `id` (0 = start, 1 = end) at `scale` times the step;
    /// false if the chain is closed or has fewer than two points (no walk).
    fn extend_end(&mut self, id: usize, end: usize, scale: f64, stats: &mut SilhouetteStats) -> bool {
        let c = &self.chains[id];
        if c.closed || c.points.len() < 2 {
            return false;
        }
        let (x, prev) = if end == 1 {
            (c.points[c.points.len() - 1], c.points[c.points.len() - 2])
        } else {
            (c.points[0], c.points[1])
        };
        let l = self.s.local(x);
        let n = l.normal().unwrap_or(DVec3::Z);
        let t = self.tangent(&l, x, n);
        let dir = if t.dot(x - prev) >= 0.0 { 1.0 } else { -1.0 };
        let start = if end == 1 { c.points[0] } else { *c.points.last().unwrap() };
        // The rest of the chain, but for the points next to the end the walk leaves from.
        let n = c.points.len();
        let prior = if end == 1 { &c.points[..n.saturating_sub(NEAR_OWN)] } else { &c.points[NEAR_OWN.min(n)..] };
        let prior = OnceLock::from(self.prior(start, prior));
        let Walked { pts: more, nrm: more_n, end: e, .. } =
            self.walk(x, dir, id as u32, scale, &prior, None, None, stats);
        self.record(&more, &more_n);
        let c = &mut self.chains[id];
        let old = c.points.len();
        if e == End::Loop {
            c.closed = true;
        }
        if end == 1 {
            c.points.extend(more);
            c.ends[1] = e;
            // Appending keeps the indexed points' places: index only the new ones.
            for i in old..self.chains[id].points.len() {
                self.insert(id as u32, i as u32);
            }
        } else {
            let mut pts: Vec<DVec3> = more.into_iter().rev().collect();
            pts.append(&mut c.points);
            c.points = pts;
            c.ends[0] = e;
            let moved = self.chains[id].points[self.chains[id].points.len() - old..].to_vec();
            self.unindex(id as u32, &moved);
            self.index(id as u32);
        }
        true
    }

    /// Cast a visibility ray from every [`End::Hidden`] end of the chains from `from` on and walk
    /// on, without the remembered stretches, from each that is visible after all (a visibility
    /// change that moved past the margin since the frames before). Records the answers in
    /// `known` for the visibility stage.
    fn resume_visible_hidden_ends(
        &mut self,
        from: usize,
        march: &MarchConfig,
        known: &mut crate::visibility::KnownVisibility,
        stats: &mut SilhouetteStats,
    ) {
        let ends = self.open_ends(from, End::Hidden);
        if ends.is_empty() {
            return;
        }
        let vcfg = crate::visibility::VisibilityConfig::default();
        let (s, cam) = (self.s, self.cam);
        let points: Vec<DVec3> = ends.iter().map(|&(i, e)| end_point(&self.chains[i], e)).collect();
        // An end checked before (the pass after the fallback seeds) keeps its answer.
        let vis: Vec<bool> = points
            .par_iter()
            .map(|&x| {
                known
                    .get(x)
                    .unwrap_or_else(|| crate::visibility::point_visible_known(s, cam, march, &vcfg, x, &self.normals))
            })
            .collect();
        let hidden = self.hidden.take();
        for ((&(i, e), &x), &v) in ends.iter().zip(&points).zip(&vis) {
            known.insert(x, v);
            // A walk from the other end may have closed or joined the chain meanwhile.
            if v && !self.chains[i].closed && self.chains[i].ends[e] == End::Hidden {
                stats.hidden_resumed += 1;
                self.extend_end(i, e, 1.0, stats);
            }
        }
        self.hidden = hidden;
    }

    /// Link open chain ends closer than `link_px` (greedy, closest pairs first).
    fn link(&mut self, stats: &mut SilhouetteStats) {
        self.link_from(0, stats)
    }

    /// [`Tracer::link`] over the pairs with at least one chain from `first` on (chains added
    /// after the others were linked).
    ///
    /// Greedy, closest pairs first: the candidate pairs (ends closer than the link distance)
    /// are found once by a sweep along x and sorted, then taken in order while both ends are
    /// free. Linking never moves an end, so this is the same as picking the closest free pair
    /// round by round, without the rounds' quadratic scans (the train has hundreds of open
    /// chains a frame). Pairs with both chains before `first` were linked before.
    fn link_from(&mut self, first: usize, stats: &mut SilhouetteStats) {
        let open: Vec<usize> =
            (0..self.chains.len()).filter(|&i| !self.chains[i].closed && !self.chains[i].points.is_empty()).collect();
        // End 2·k + e is end e of chain open[k]: its point and link distance.
        let ends: Vec<(DVec3, f64)> = open
            .iter()
            .flat_map(|&a| {
                [0, 1].map(|e| {
                    let p = end_point(&self.chains[a], e);
                    (p, self.cfg.link_px * self.cam.world_per_px(p))
                })
            })
            .collect();
        let reach = ends.iter().map(|e| e.1).filter(|l| l.is_finite()).fold(0.0, f64::max);
        let mut by_x: Vec<usize> = (0..ends.len()).collect();
        by_x.sort_by(|&a, &b| ends[a].0.x.total_cmp(&ends[b].0.x).then(a.cmp(&b)));
        // (distance, first end, second end), the first end of the lower chain (or end 0).
        let mut pairs: Vec<(f64, usize, usize)> = vec![];
        for (i, &u) in by_x.iter().enumerate() {
            for &v in &by_x[i + 1..] {
                if ends[v].0.x - ends[u].0.x > reach {
                    break;
                }
                let (ka, kb) = (u.min(v), u.max(v));
                let (a, b) = (open[ka / 2], open[kb / 2]);
                if (a < first && b < first) || (a == b && self.chains[a].points.len() < 4) {
                    continue;
                }
                let d = (ends[ka].0 - ends[kb].0).length();
                if d < ends[ka].1 {
                    pairs.push((d, ka, kb));
                }
            }
        }
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
        // Union-find over open chains: root, points in the linked run, closed.
        let mut root: Vec<usize> = (0..open.len()).collect();
        fn find(root: &mut [usize], mut k: usize) -> usize {
            while root[k] != k {
                root[k] = root[root[k]];
                k = root[k];
            }
            k
        }
        let mut count: Vec<usize> = open.iter().map(|&a| self.chains[a].points.len()).collect();
        let mut closed = vec![false; open.len()];
        let mut partner: Vec<Option<usize>> = vec![None; ends.len()];
        for (_, ka, kb) in pairs {
            if partner[ka].is_some() || partner[kb].is_some() {
                continue;
            }
            let (ra, rb) = (find(&mut root, ka / 2), find(&mut root, kb / 2));
            if ra == rb {
                // The run's two free ends: it closes, if long enough to be a loop.
                if count[ra] < 4 {
                    continue;
                }
                closed[ra] = true;
            } else {
                let (lo, hi) = (ra.min(rb), ra.max(rb));
                root[hi] = lo;
                count[lo] += count[hi];
            }
            partner[ka] = Some(kb);
            partner[kb] = Some(ka);
            stats.links += 1;
        }
        // Assemble each linked run into its lowest chain, walking from a free end (the lower
        // one) or, for a loop, from end 0 of that chain.
        let mut free: Vec<Option<usize>> = vec![None; open.len()];
        for (e, p) in partner.iter().enumerate() {
            let r = find(&mut root, e / 2);
            if p.is_none() && free[r].is_none() {
                free[r] = Some(e);
            }
        }
        for k in 0..open.len() {
            if find(&mut root, k) != k || (partner[2 * k].is_none() && partner[2 * k + 1].is_none()) {
                continue;
            }
            let r = k;
            let start = if closed[r] {
                2 * k
            } else {
                match free[r] {
                    Some(e) => e,
                    None => continue,
                }
            };
            let mut points = vec![];
            let first_end = self.chains[open[start / 2]].ends[start % 2];
            let mut last_end = first_end;
            let mut at = start;
            for _ in 0..open.len() {
                let c = &mut self.chains[open[at / 2]];
                let mut pts = std::mem::take(&mut c.points);
                if at % 2 == 1 {
                    pts.reverse();
                }
                points.append(&mut pts);
                let exit = at ^ 1;
                last_end = c.ends[exit % 2];
                c.ends = [End::Joined; 2];
                match partner[exit] {
                    Some(next) if next != start => at = next,
                    _ => break,
                }
            }
            let c = &mut self.chains[open[r]];
            c.points = points;
            c.closed = closed[r];
            c.ends = [first_end, last_end];
        }
        self.chains.retain(|c| !c.points.is_empty());
    }
}

fn end_point(c: &Chain, e: usize) -> DVec3 {
    if e == 0 {
        c.points[0]
    } else {
        *c.points.last().unwrap()
    }
}

/// Seeds from the image-space fallback: points on the surface next to hit/miss and depth
/// transitions between neighbouring rays of a grid with spacing `px` (every transition pair;
/// see [`fallback_scan`] for the scan that skips pairs already explained by traced chains).
pub fn fallback_seeds(s: &Surface, cam: &Camera, march: &MarchConfig, px: f64) -> Vec<DVec3> {
    fallback_scan(s, cam, march, px, &[]).seeds
}

/// What a [`fallback_scan`] found.
#[derive(Clone, Debug, Default)]
pub struct FallbackScan {
    /// Seeds on the surface next to transitions no traced chain explains, in grid order.
    pub seeds: Vec<DVec3>,
    /// Neighbouring ray pairs that might seed (a hit beside a miss, or two hits the quick depth
    /// test does not clear) skipped because a traced chain passes within [`COVER_PX`] of the
    /// segment between them.
    pub covered: usize,
    /// Grid rays answered "miss" by the beam test without marching.
    pub culled_rays: usize,
    /// Neighbouring hits on one sheet (no depth jump) that lie on different smooth pieces:
    /// start pairs for feature lines at visible creases, in grid order (only from
    /// [`fallback_scan_with`] given a straddle test).
    pub crease_pairs: Vec<(DVec3, DVec3)>,
    /// The visibility of the chain points the coverage test cast a ray from
    /// ([`crate::visibility::point_visible`] with the default settings), for the visibility
    /// stage to reuse.
    pub visible: crate::visibility::KnownVisibility,
}

/// A traced chain whose image passes within this many pixels of the segment between two
/// neighbouring fallback rays explains a transition there. Half the `nib eval` tolerance: at
/// 1 px the stalagmite lost 1 % of its reference contour (99.5 % → 98.4 % recall), at 0.5 px none.
pub const COVER_PX: f64 = 0.5;

/// Rays per side of a leaf tile of the beam quadtree.
const LEAF: usize = 2;
/// Rays per side of a top tile (LEAF·2^levels).
const TOP: usize = 16;

/// Per leaf tile: every ray in it misses, or rays may start at this axial depth of its beam.
#[derive(Clone, Copy, Debug)]
enum Leaf {
    Empty,
    From(Beam, f64),
}

/// Rays per row and per column of the fallback grid of spacing `px`.
fn grid_size(cam: &Camera, px: f64) -> (usize, usize) {
    (((cam.width as f64 / px).ceil() as usize).max(2), ((cam.height as f64 / px).ceil() as usize).max(2))
}

/// The fallback ray grid with its beam quadtree ([`crate::raycast::beam_clear`]): top tiles of
/// `TOP²` rays are split into four while their beam is not proven empty, down to leaves of
/// `LEAF²` rays; each leaf keeps the depth up to which its beam is clear. A ray through a leaf's
/// cell rectangle (grid rays and the bisection rays between them alike) either misses outright
/// or starts marching at that depth. The cells tile the image, so every point between two
/// neighbouring rays lies in one of their leaves.
struct ScanGrid {
    px: f64,
    /// The camera's basis, computed once for all rays.
    frame: CameraFrame,
    /// Bracket width at which a hit is accepted.
    tol: f64,
    nx: usize,
    ny: usize,
    lx: usize,
    leaves: Vec<Leaf>,
}

impl ScanGrid {
    /// The grid of one view, its quadtree descended in the top tiles that hold a ray `rays`
    /// casts (the other rays are never cast: their leaves stay empty).
    fn new(s: &Surface, cam: &Camera, march: &MarchConfig, px: f64, rays: &PartRays) -> ScanGrid {
        let (nx, ny) = grid_size(cam, px);
        let (lx, ly) = (nx.div_ceil(LEAF), ny.div_ceil(LEAF));
        let (tx, ty) = (nx.div_ceil(TOP), ny.div_ceil(TOP));
        // Top tiles in parallel, each a pure function of its rectangle; leaves written by index.
        let found: Vec<Vec<(usize, Leaf)>> = (0..tx * ty)
            .into_par_iter()
            .with_max_len(1)
            .map(|k| {
                let mut out = vec![];
                let (i0, j0) = ((k % tx) * TOP, (k / tx) * TOP);
                if !rays.any_cast((i0, (i0 + TOP).min(nx)), (j0, (j0 + TOP).min(ny))) {
                    return out;
                }
                descend(s, cam, march.step, px, (nx, ny), (i0, j0), TOP, 0.0, lx, rays, &mut out);
                out
            })
            .collect();
        let mut leaves = vec![Leaf::Empty; lx * ly];
        for (i, l) in found.into_iter().flatten() {
            leaves[i] = l;
        }
        ScanGrid { px, frame: cam.frame(), tol: march.step / 1024.0, nx, ny, lx, leaves }
    }

    fn pos(&self, i: usize, j: usize) -> DVec2 {
        DVec2::new((i as f64 + 0.5) * self.px, (j as f64 + 0.5) * self.px)
    }

    /// The first hit of the camera ray through image point `p`, as (ray parameter, point).
    fn cast(&self, s: &Surface, march: &MarchConfig, p: DVec2) -> Option<(f64, DVec3)> {
        let (o, d) = self.frame.ray(p);
        let cell = LEAF as f64 * self.px;
        let (li, lj) = (crate::cells::floor(p.x / cell), crate::cells::floor(p.y / cell));
        let mut t0 = 0.0;
        if li >= 0.0 && lj >= 0.0 && (li as usize) < self.lx && (lj as usize) < self.leaves.len() / self.lx {
            match self.leaves[li as usize + lj as usize * self.lx] {
                Leaf::Empty => return None,
                Leaf::From(beam, u) => t0 = beam.ray_t(d, u),
            }
        }
        first_hit_tol(s, march, o, d, t0, f64::INFINITY, self.tol).map(|t| (t, o + d * t))
    }
}

/// One quadtree node: the tile of `size²` rays at ray `(i0, j0)`, whose beam is clear up to
/// axial depth `from` of its parent's beam (0 at the top).
#[allow(clippy::too_many_arguments)]
fn descend(
    s: &Surface,
    cam: &Camera,
    min_room: f64,
    px: f64,
    (nx, ny): (usize, usize),
    (i0, j0): (usize, usize),
    size: usize,
    from: f64,
    lx: usize,
    rays: &PartRays,
    out: &mut Vec<(usize, Leaf)>,
) {
    let (i1, j1) = ((i0 + size).min(nx), (j0 + size).min(ny));
    if i0 >= i1 || j0 >= j1 {
        return;
    }
    let beam = Beam::of_rect_in(
        &cam.frame(),
        cam.is_perspective(),
        DVec2::new(i0 as f64, j0 as f64) * px,
        DVec2::new(i1 as f64, j1 as f64) * px,
    );
    // A point of this beam at its own axial depth w is at most w/cos α from the apex, so at
    // parent depth ≤ w·√(1+k²): the parent's clear depth `from` is `from/√(1+k²)` here.
    let from = from / (1.0 + beam.k * beam.k).sqrt();
    let clear = beam_clear(s, &beam, from, min_room);
    let leaves = |f: &mut dyn FnMut(usize)| {
        for lj in (j0 / LEAF)..j1.div_ceil(LEAF) {
            for li in (i0 / LEAF)..i1.div_ceil(LEAF) {
                f(li + lj * lx);
            }
        }
    };
    match clear {
        BeamClear::Empty => leaves(&mut |i| out.push((i, Leaf::Empty))),
        BeamClear::Until(u) if size <= LEAF => leaves(&mut |i| out.push((i, Leaf::From(beam, u)))),
        BeamClear::Until(u) => {
            let h = size / 2;
            for (di, dj) in [(0, 0), (h, 0), (0, h), (h, h)] {
                // Quadrants without a ray to cast are left empty (their rays are never cast).
                let (qi, qj) = ((i0 + di, (i0 + di + h).min(i1)), (j0 + dj, (j0 + dj + h).min(j1)));
                if rays.any_cast(qi, qj) {
                    descend(s, cam, min_room, px, (nx, ny), (i0 + di, j0 + dj), h, u, lx, rays, out);
                }
            }
        }
    }
}

/// Which neighbouring-ray pairs of the fallback grid have the image of a visible stretch of a
/// traced chain within [`COVER_PX`] of the segment between them: `h[i + j·nx]` for rays
/// `(i, j)–(i+1, j)`, `v[i + j·nx]` for `(i, j)–(i, j+1)`.
///
/// Only visible stretches count: a hidden contour crosses visible ones in the image (where it
/// passes behind them) without explaining the transition there.
struct Coverage {
    nx: usize,
    h: Vec<bool>,
    v: Vec<bool>,
}

impl Coverage {
    #[allow(clippy::too_many_arguments)]
    fn new(
        s: &Surface,
        cam: &Camera,
        march: &MarchConfig,
        nx: usize,
        ny: usize,
        px: f64,
        chains: &[Chain],
        normals: &crate::visibility::KnownNormals,
        cast: &(dyn Fn(usize, usize) -> bool + Sync),
        need: &Coverage,
        known: &mut crate::visibility::KnownVisibility,
    ) -> Coverage {
        let mut c = Coverage { nx, h: vec![false; nx * ny], v: vec![false; nx * ny] };
        let vcfg = crate::visibility::VisibilityConfig::default();
        // The points the visibility stage tests are tested (every `vcfg.every`-th, and each
        // chain's last); one between two tested points takes both their answers. So every ray
        // cast here is one that stage reuses instead of casting ([`FallbackScan::visible`]).
        // Testing every other point, as before, cast twice the rays for the same seeds (the
        // orbit recall of the seashell, train and stalagmite unchanged): a point between two
        // tested ones that disagree counts as hidden, so a pair it would cover is bisected and
        // its seed then found covered by the chain, at the cost of a few rays.
        let k = vcfg.every.max(1);
        let tested = every_kth_point(chains, k);
        // Every chain point projected once, in parallel, chain after chain: they were projected
        // twice on one core, after the walks (on the train some 20,000 points a frame).
        let view = cam.frame();
        let projected: Vec<DVec2> = chains
            .iter()
            .flat_map(|c| &c.points)
            .collect::<Vec<_>>()
            .par_iter()
            .map(|&&x| view.project(x).px)
            .collect();
        // Only points within two grid rays of a ray being cast can cover one of its pairs
        // (neighbouring tested points are about one ray apart); the others count as hidden,
        // which leaves the pairs far from them unaffected and saves their visibility rays.
        let near_rows = |x: DVec3| {
            let q = view.project(x).px / px - DVec2::splat(0.5);
            if !q.is_finite() {
                return true;
            }
            let (i, j) = (q.x.round() as i64, q.y.round() as i64);
            let (ci, cj) = ((i - 2).max(0), (j - 2).max(0));
            (cj..=(j + 2).min(ny as i64 - 1))
                .any(|r| (ci..=(i + 2).min(nx as i64 - 1)).any(|c| cast(c as usize, r as usize)))
        };
        // Only tested points that a segment near a pair in `need` depends on get a ray; the
        // others count as hidden, which changes only pairs outside `need`.
        let mut wanted = vec![false; tested.len()];
        let (mut first, mut at) = (0, 0);
        for ch in chains {
            let n = ch.points.len();
            let m = kth_count(n, k);
            let q = &projected[at..at + n];
            at += n;
            // The tested points whose answers point `i`'s visibility is made of.
            let deps = |i: usize| if i % k == 0 { (i / k, i / k) } else { (i / k, i / k + 1) };
            let mut want = |i: usize| {
                let (d0, d1) = deps(i);
                wanted[first + d0] = true;
                wanted[first + d1.min(m - 1)] = true;
            };
            let segs = if ch.closed && n > 2 { n } else { n.saturating_sub(1) };
            for k in 0..segs {
                let (a, b) = (q[k], q[(k + 1) % n]);
                if a.is_finite() && b.is_finite() && need.near(nx, ny, px, a, b) {
                    want(k);
                    want((k + 1) % n);
                }
            }
            if n == 1 && q[0].is_finite() && need.near(nx, ny, px, q[0], q[0]) {
                want(0);
            }
            first += m;
        }
        let rays: Vec<Option<bool>> = tested
            .par_iter()
            .zip(&wanted)
            .map(|(&x, &w)| {
                (w && near_rows(x)).then(|| crate::visibility::point_visible_known(s, cam, march, &vcfg, x, normals))
            })
            .collect();
        for (&x, r) in tested.iter().zip(&rays) {
            if let Some(v) = *r {
                known.insert(x, v);
            }
        }
        let tv: Vec<bool> = rays.iter().map(|r| r.unwrap_or(false)).collect();
        let (mut first, mut at) = (0, 0);
        for ch in chains {
            let n = ch.points.len();
            let m = kth_count(n, k);
            let t = &tv[first..first + m];
            first += m;
            let vis: Vec<bool> = (0..n).map(|i| if i % k == 0 { t[i / k] } else { t[i / k] && t[i / k + 1] }).collect();
            let q = &projected[at..at + n];
            at += n;
            let segs = if ch.closed && n > 2 { n } else { n.saturating_sub(1) };
            for k in 0..segs {
                let (a, b) = (q[k], q[(k + 1) % n]);
                if !(a.is_finite() && b.is_finite() && vis[k] && vis[(k + 1) % n]) {
                    continue;
                }
                mark(&mut c.h, nx, nx, ny, px, a, b);
                // Vertical pairs are horizontal ones of the transposed grid.
                let tr = |p: DVec2| DVec2::new(p.y, p.x);
                mark_t(&mut c.v, nx, ny, nx, px, tr(a), tr(b));
            }
            if n == 1 && vis[0] {
                mark(&mut c.h, nx, nx, ny, px, q[0], q[0]);
                mark_t(&mut c.v, nx, ny, nx, px, DVec2::new(q[0].y, q[0].x), DVec2::new(q[0].y, q[0].x));
            }
        }
        c
    }

    /// Whether any pair marked here lies within [`COVER_PX`] of the image segment `a–b` (the
    /// pairs [`mark`] would mark for it).
    fn near(&self, nx: usize, ny: usize, px: f64, a: DVec2, b: DVec2) -> bool {
        let tr = |p: DVec2| DVec2::new(p.y, p.x);
        let mut hit = false;
        pairs_near(nx, ny, px, a, b, |i, j| hit |= self.h[i + j * nx]);
        pairs_near(ny, nx, px, tr(a), tr(b), |i, j| hit |= self.v[j + i * nx]);
        hit
    }

    /// Whether the pair of rays `a`, `b` (`b = a + 1` or `a + nx`) is covered.
    fn covered(&self, a: usize, b: usize) -> bool {
        if b == a + 1 {
            self.h[a]
        } else {
            debug_assert_eq!(b, a + self.nx);
            self.v[a]
        }
    }
}

/// Mark the pairs along grid rows (rays `(i, j)–(i+1, j)`, index `i + j·stride`) that come
/// within [`COVER_PX`] of the image segment `a–b`; `cols × rows` rays.
fn mark(out: &mut [bool], stride: usize, cols: usize, rows: usize, px: f64, a: DVec2, b: DVec2) {
    mark_gen(out, |i, j| i + j * stride, cols, rows, px, a, b)
}

/// [`mark`] on the transposed grid (`a`, `b` given transposed): marks `(j, i)` pairs of the
/// original, index `j + i·stride`.
fn mark_t(out: &mut [bool], stride: usize, cols: usize, rows: usize, px: f64, a: DVec2, b: DVec2) {
    mark_gen(out, |i, j| j + i * stride, cols, rows, px, a, b)
}

fn mark_gen(
    out: &mut [bool],
    idx: impl Fn(usize, usize) -> usize,
    cols: usize,
    rows: usize,
    px: f64,
    a: DVec2,
    b: DVec2,
) {
    pairs_near(cols, rows, px, a, b, |i, j| out[idx(i, j)] = true)
}

/// Calls `visit(i, j)` for the pairs along grid rows (rays `(i, j)–(i+1, j)`) that come within
/// [`COVER_PX`] of the image segment `a–b`; `cols × rows` rays.
fn pairs_near(cols: usize, rows: usize, px: f64, a: DVec2, b: DVec2, mut visit: impl FnMut(usize, usize)) {
    let tol = COVER_PX;
    let (ylo, yhi) = (a.y.min(b.y) - tol, a.y.max(b.y) + tol);
    // Rows j whose line y_j = (j + ½)·px lies in [ylo, yhi].
    let j_lo = ((ylo / px - 0.5).ceil()).max(0.0);
    let j_hi = ((yhi / px - 0.5).floor()).min(rows as f64 - 1.0);
    if !(j_lo <= j_hi) {
        return;
    }
    for j in j_lo as usize..=j_hi as usize {
        let y = (j as f64 + 0.5) * px;
        // Part of the segment within tol of the row line, as an x-range.
        let dy = b.y - a.y;
        let (t0, t1) = if dy.abs() < 1e-12 {
            (0.0, 1.0)
        } else {
            let (u, w) = ((y - tol - a.y) / dy, (y + tol - a.y) / dy);
            (u.min(w).max(0.0), u.max(w).min(1.0))
        };
        if t0 > t1 {
            continue;
        }
        let (xa, xb) = (a.x + t0 * (b.x - a.x), a.x + t1 * (b.x - a.x));
        let (xlo, xhi) = (xa.min(xb) - tol, xa.max(xb) + tol);
        // Pair i spans x ∈ [(i + ½)px, (i + 1½)px].
        let i_lo = ((xlo / px - 1.5).ceil()).max(0.0);
        let i_hi = ((xhi / px - 0.5).floor()).min(cols as f64 - 2.0);
        if !(i_lo <= i_hi) {
            continue;
        }
        for i in i_lo as usize..=i_hi as usize {
            visit(i, j);
        }
    }
}

/// The fallback scan ([F05] §5 concedes particles miss silhouettes): camera rays on a grid of
/// spacing `px`; wherever neighbouring rays go from hit to miss or jump in depth
/// ([`depth_jump`]) an occluding contour lies between them, and a seed is placed there by
/// bisection — unless a visible stretch of a chain in `traced` already passes within
/// [`COVER_PX`] of the segment between the two rays (it then explains the transition; this
/// skips the bisections and depth tests along every silhouette the particles found). Chain
/// visibility is tested at every other point with [`crate::visibility::point_visible`].
///
/// Guarantee: every neighbouring pair of grid rays that differ (hit/miss or a depth jump) either
/// has a visible traced stretch within [`COVER_PX`] of the segment between them or yields a
/// seed. What is not guaranteed: a transition next to a *different* visible traced contour
/// within [`COVER_PX`] is taken as explained; contours whose image fits between grid rays are
/// not seen at all (as before).
///
/// Rays are culled by a beam quadtree ([`ScanGrid`]): a tile whose cone is proven empty by the
/// Lipschitz bound misses without marching, the others start marching at the depth up to which
/// their beam is clear. That changes no hit into a miss; hit points differ from a march from the
/// eye only within the bisection tolerance.
pub fn fallback_scan(s: &Surface, cam: &Camera, march: &MarchConfig, px: f64, traced: &[Chain]) -> FallbackScan {
    fallback_scan_with(s, cam, march, px, traced, None)
}

/// [`fallback_scan`] that, given a straddle test, also collects the start pairs of visible
/// creases ([`FallbackScan::crease_pairs`]): neighbouring hits with no depth jump between them
/// that lie on different smooth pieces. Particles seed feature lines only where two of them
/// straddle a crease, which the small creases of a distant model (the train's wheels, a few
/// pixels across, where a disc enters a ring) rarely get; the scan's rays already land on every
/// visible piece wider than the grid spacing. Costs one piece key per hit.
pub fn fallback_scan_with(
    s: &Surface,
    cam: &Camera,
    march: &MarchConfig,
    px: f64,
    traced: &[Chain],
    straddle: Option<&Straddle>,
) -> FallbackScan {
    fallback_scan_part(s, cam, march, px, traced, straddle, ScanPart::ALL)
}

/// Which rows of the fallback grid a scan covers: the grid's rows are cut into stripes of
/// [`STRIPE`] rows, and a part scans the stripes `k` with `k mod of = index` — the transitions
/// between neighbouring rays of those stripes' rows, and between their last row and the next
/// stripe's first. The parts `0..of` of one view together scan exactly what [`ScanPart::ALL`]
/// does, pair for pair, with the same seeds; with [`ScanPart::border`] every part also
/// scans the pairs of the border bands, so those are scanned by each part.
///
/// Why: an orbit's frames can share the scan ([`SilhouetteConfig::fallback_frames`]). The scan
/// is the largest cost of a frame, yet what it adds to the particle seeds and the chains carried
/// from the frame before is only a silhouette none of them found; scanning each stripe every
/// `of`-th frame finds such a silhouette within `of` frames, and the carried chains keep it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScanPart {
    /// Which part, `0..of`.
    pub index: usize,
    /// Into how many parts the stripes are dealt (1: the whole grid).
    pub of: usize,
    /// With `of > 1`, the part also scans the bands of these widths along the image's edges
    /// in full ([`entry_border`]): every part then scans those bands' pairs, and the parts
    /// together scan the whole grid (each pair outside the bands in exactly one part).
    pub border: Border,
}

/// Widths in pixels of bands along the image's edges (left, right, top, bottom).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Border {
    /// Along the left edge.
    pub left: f64,
    /// Along the right edge.
    pub right: f64,
    /// Along the top edge.
    pub top: f64,
    /// Along the bottom edge.
    pub bottom: f64,
}

impl Border {
    /// No bands.
    pub const NONE: Border = Border { left: 0.0, right: 0.0, top: 0.0, bottom: 0.0 };
}

/// The bands along `cam`'s image edges that hold what `prev`'s image did not, for points at
/// depths of `bounds` (the model's box): each band's width is how far into this image the
/// frame before's edge lies at those depths, plus two grid steps `px`, capped at `cap` pixels
/// (0 where nothing came in at that edge, to a millionth of a pixel).
///
/// Why: what an orbit brings into view through an edge was traced on no earlier frame — the
/// fallback scan covers only the image, and no carried chain reaches there — and a scan dealt
/// over a round of frames found it only once its stripe came by. On the train's 97-frame 3°
/// orbit the far cars' wheels entering from the left were missing for three frames (frames
/// 88–90 scored 98.5, 98.3 and 98.4 % recall; a single view from frame 88's camera 99.5 %).
/// Scanned in full where it came in, it is found on the frame it appears and carried on.
///
/// The frame before's edge is sampled at nine points along each edge and at the box's
/// nearest and farthest depths (a rotation moves the image the same at every depth, a move
/// of the eye most at the nearest): a band takes the largest width. An edge that the image of
/// the box did not cross in the frame before gets no band: nothing of the model lay beyond it.
pub fn entry_border(prev: &Camera, cam: &Camera, bounds: &nib_field::Aabb, px: f64, cap: f64) -> Border {
    if !(cap > 0.0) || bounds.is_empty() || !bounds.is_finite() {
        return Border::NONE;
    }
    let depths: Vec<f64> = bounds.corners().iter().map(|&c| cam.project(c).depth).collect();
    let (d0, d1) = depths.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &d| (lo.min(d), hi.max(d)));
    let near = d0.max(1e-6 * d1.max(1e-300));
    if !(d1 > 0.0) {
        return Border::NONE;
    }
    let (w, h) = (prev.width as f64, prev.height as f64);
    // The point of `prev`'s ray through image point `q` at depth `d` along its view axis, in
    // this image.
    let seen = |q: DVec2, d: f64| -> Option<DVec2> {
        let (o, dir) = prev.ray(q);
        let along = prev.project(o + dir).depth - prev.project(o).depth;
        if !(along > 0.0) {
            return None;
        }
        let p = cam.project(o + dir * ((d - prev.project(o).depth) / along));
        (p.depth > 0.0 && p.px.is_finite()).then_some(p.px)
    };
    let mut b = Border::NONE;
    for k in 0..=8 {
        let f = k as f64 / 8.0;
        for d in [near, d1] {
            if let Some(p) = seen(DVec2::new(0.0, f * h), d) {
                b.left = b.left.max(p.x);
            }
            if let Some(p) = seen(DVec2::new(w, f * h), d) {
                b.right = b.right.max(cam.width as f64 - p.x);
            }
            if let Some(p) = seen(DVec2::new(f * w, 0.0), d) {
                b.top = b.top.max(p.y);
            }
            if let Some(p) = seen(DVec2::new(f * w, h), d) {
                b.bottom = b.bottom.max(cam.height as f64 - p.y);
            }
        }
    }
    // A millionth of a pixel is rounding (a camera that did not move).
    let band = |x: f64| if x > 1e-6 { (x + 2.0 * px).min(cap) } else { 0.0 };
    // Nothing of the model lay beyond an edge of the frame before's image where the image of
    // its box did not reach past it (corners behind the eye: it may have): no band there.
    // Why: the peanut's, pear's and goblet's whole model stays in view, and their bands (rays
    // that hit the model in the image's sides every frame) were most of their scan's cost.
    let corners = bounds.corners().map(|c| prev.project(c));
    let all_front = corners.iter().all(|c| c.depth > 0.0 && c.px.is_finite());
    let past = |out: &dyn Fn(DVec2) -> bool| !all_front || corners.iter().any(|c| out(c.px));
    Border {
        left: if past(&|q| q.x < 0.0) { band(b.left) } else { 0.0 },
        right: if past(&|q| q.x > w) { band(b.right) } else { 0.0 },
        top: if past(&|q| q.y < 0.0) { band(b.top) } else { 0.0 },
        bottom: if past(&|q| q.y > h) { band(b.bottom) } else { 0.0 },
    }
}

impl ScanPart {
    /// The whole grid.
    pub const ALL: ScanPart = ScanPart { index: 0, of: 1, border: Border::NONE };

    /// Whether grid row `j` lies in a stripe of this part.
    pub fn has_row(&self, j: usize) -> bool {
        self.of <= 1 || (j / STRIPE) % self.of == self.index % self.of
    }
}

/// Which rays of the fallback grid a [`ScanPart`] casts and compares: its stripes' rows, and
/// (for a shared scan) the bands of [`ScanPart::border`] in full.
#[derive(Clone, Copy, Debug)]
struct PartRays {
    part: ScanPart,
    nx: usize,
    ny: usize,
    /// Band widths in rays: columns at the left and right, rows at the top and bottom.
    left: usize,
    right: usize,
    top: usize,
    bottom: usize,
}

impl PartRays {
    fn new(part: ScanPart, (nx, ny): (usize, usize), px: f64) -> PartRays {
        let rays = |w: f64, n: usize| if part.of > 1 && w > 0.0 { ((w / px).ceil() as usize).min(n) } else { 0 };
        let b = part.border;
        let (left, right, top, bottom) = (rays(b.left, nx), rays(b.right, nx), rays(b.top, ny), rays(b.bottom, ny));
        PartRays { part, nx, ny, left, right, top, bottom }
    }

    /// Whether column `i` lies in a side band.
    fn in_band(&self, i: usize) -> bool {
        i < self.left || i + self.right >= self.nx
    }

    /// Whether row `j` is the part's: in one of its stripes or a top or bottom band.
    fn row_in(&self, j: usize) -> bool {
        self.part.has_row(j) || j < self.top || j + self.bottom >= self.ny
    }

    /// Whether row `j` is cast whole: the part's row, or the row after one (for the vertical
    /// pairs across its lower edge).
    fn full_row(&self, j: usize) -> bool {
        self.row_in(j) || (j > 0 && self.row_in(j - 1))
    }

    /// Whether ray `(i, j)` is cast.
    fn cast(&self, i: usize, j: usize) -> bool {
        self.full_row(j) || self.in_band(i)
    }

    /// The columns of a row, in order: all of them for a `whole` row, else the side bands'
    /// (the loops over a part's rays need not visit the other columns of the grid's rows).
    fn columns(&self, whole: bool) -> impl Iterator<Item = usize> {
        let (nx, all) = (self.nx, whole || self.left + self.right >= self.nx);
        let (left, right) = if all { (nx, 0) } else { (self.left, self.right) };
        (0..left).chain(nx - right..nx)
    }

    /// Whether any ray of the rectangle `[i0, i1) × [j0, j1)` is cast.
    fn any_cast(&self, (i0, i1): (usize, usize), (j0, j1): (usize, usize)) -> bool {
        if i0 >= i1 || j0 >= j1 {
            return false;
        }
        i0 < self.left || (self.right > 0 && i1 + self.right > self.nx) || (j0..j1).any(|j| self.full_row(j))
    }
}

/// How many frames of a camera sequence one round of the fallback scan is dealt over, from
/// how much the rounds before found ([`SilhouetteConfig::fallback_frames_max`]).
///
/// Why: on most orbit frames the scan seeds nothing (the particles' and the carried seeds
/// find every contour of the peanut, pear and goblet), yet it was half of their frame. A round
/// whose scans all came back empty doubles the next one; a scan that seeds a chain shows the
/// other seeds missing contours and brings the round back to its base, and there it stays for
/// [`ScanCadence::SETTLE`] rounds of the cap: a model whose scans find contours now and then
/// (the train, the seashell) keeps its base round, since a longer one would find them later (a
/// 24-frame train orbit lost 1.5 % recall on two frames when the round grew four frames after
/// a find). A frame scans the stripes `k ≡ frame (mod round)`, so across a change from a round
/// of `a` frames to one of `b` no stripe goes unscanned for more than `a + b` frames
/// ([`ScanCadence::part`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScanCadence {
    /// Frames of the current round.
    pub round: usize,
    /// Frames since the round began or the scan last seeded a chain.
    quiet: usize,
    /// Frames since the scan last seeded a chain; `None` if no scan of the sequence has.
    since_find: Option<usize>,
}

impl ScanCadence {
    /// After a scan seeds a chain the round stays at its base for this many times
    /// `fallback_frames_max` frames.
    pub const SETTLE: usize = 4;

    /// Finds shorter than this many fallback grid cells in all count as small ([`ScanCadence::after`]).
    pub const SMALL_FIND: f64 = 8.0;

    /// The first round of a sequence: `cfg.fallback_frames` frames.
    pub fn new(cfg: &SilhouetteConfig) -> ScanCadence {
        ScanCadence { round: cfg.fallback_frames.max(1), quiet: 0, since_find: None }
    }

    /// The part of the grid frame `frame` of the sequence scans (its stripes; the caller adds
    /// the bands that came into view, [`entry_border`]).
    pub fn part(&self, frame: usize) -> ScanPart {
        ScanPart { index: frame % self.round, of: self.round, border: Border::NONE }
    }

    /// After a frame whose scan seeded `chains` new chains, `px` pixels long in all.
    ///
    /// A find shorter than [`ScanCadence::SMALL_FIND`] fallback cells in all is a small one: it
    /// shortens a longer round to twice the base and does not hold the round at the base.
    /// Why: the seashell's and the stalagmite's scans found a contour or two every few frames,
    /// nearly all under 25 px (many a single point), and each held their rounds at the base
    /// of four frames, where the scan was a quarter of the seashell's instructions. Over
    /// 96-frame orbits (every 8th frame evaluated) the seashell's recall stayed at 99.66 %
    /// (least frame 99.13 %), the stalagmite's went from 99.42 % (98.73) to 99.39 % (98.93),
    /// and the train's, whose finds include wheels and rims tens of pixels long, stayed at
    /// 99.49 % (99.10). A base of eight for every find kept the first two but dropped the
    /// train to 99.06 % (98.04); small finds that set the round to eight (longer, as well as
    /// shorter) dropped it to 99.31 % (98.04): a one-pixel find there came a frame before a
    /// wheel's contour.
    ///
    /// A find under a pixel in all is no find. On the seashell's orbit about a third of its
    /// finds were chains of one point (a seed whose walks both joined a traced contour at once:
    /// the contour was traced, but the scan's coverage test had not counted it there) and each
    /// had brought a round of sixteen back to eight. Ignored, the 120-frame 3° orbit scanned at
    /// sixteen on 51 frames instead of 22 (total CPU −2 %, medians of four alternating
    /// renders), and of the twelve frames evaluated (every 8th of 96) eleven were the same bits
    /// and all scored the same recall (99.66 %, least 99.13 %); the stalagmite's and the
    /// train's orbits kept theirs (99.39 % / 98.93 %; 99.47 % / 99.10 %).
    pub fn after(&mut self, cfg: &SilhouetteConfig, chains: usize, px: usize) {
        let base = cfg.fallback_frames.max(1);
        if chains > 0 && px > 0 {
            if (px as f64) < Self::SMALL_FIND * cfg.fallback_px {
                // A small find shortens a longer round to twice the base, and is not a find
                // for the base's settling.
                self.round = self.round.min((2 * base).min(cfg.fallback_frames_max.max(base)));
                self.quiet = 0;
                self.since_find = self.since_find.map(|s| s + 1);
            } else {
                *self = ScanCadence { round: base, quiet: 0, since_find: Some(0) };
            }
            return;
        }
        self.quiet += 1;
        self.since_find = self.since_find.map(|s| s + 1);
        let settled = self.since_find.is_none_or(|s| s >= Self::SETTLE * cfg.fallback_frames_max);
        if settled && self.quiet >= self.round && self.round < cfg.fallback_frames_max {
            self.round = (2 * self.round).min(cfg.fallback_frames_max);
            self.quiet = 0;
        }
    }
}

/// Rows per stripe of a [`ScanPart`]: one top tile of the beam quadtree, so a part descends
/// only the tiles of its own stripes (and of the row after each).
pub const STRIPE: usize = TOP;

/// [`fallback_scan_with`] over one [`ScanPart`] of the grid.
pub fn fallback_scan_part(
    s: &Surface,
    cam: &Camera,
    march: &MarchConfig,
    px: f64,
    traced: &[Chain],
    straddle: Option<&Straddle>,
    part: ScanPart,
) -> FallbackScan {
    ScanRays::cast(s, cam, march, px, straddle, part).seeds(s, cam, traced, &Default::default())
}

/// The rays of one fallback scan ([`fallback_scan_part`] in two halves): cast and compared with
/// each other before any chain is traced — the hits and the crease start pairs do not depend on
/// the chains — then tested against the traced chains for seeds ([`ScanRays::seeds`]). So a
/// frame casts the scan, and traces the feature lines from its crease pairs, while it traces
/// the particles' silhouettes.
pub struct ScanRays {
    /// `None` where the fallback is off (`px ≤ 0`).
    grid: Option<ScanGrid>,
    march: MarchConfig,
    part: ScanPart,
    hits: RowHits,
    /// Neighbouring ray pairs with at least one hit, in grid order.
    pairs: Vec<(usize, usize)>,
    /// By pair, whether it may seed: a hit beside a miss, or two hits the quick test does not
    /// clear ([`no_jump_quick`]). Only they need the coverage test.
    may_seed: Vec<bool>,
    culled_rays: usize,
    crease_pairs: Vec<(DVec3, DVec3)>,
}

impl ScanRays {
    /// Cast the rays of `part` of the grid of spacing `px`; with a straddle test, also collect
    /// the crease start pairs ([`FallbackScan::crease_pairs`]).
    pub fn cast(
        s: &Surface,
        cam: &Camera,
        march: &MarchConfig,
        px: f64,
        straddle: Option<&Straddle>,
        part: ScanPart,
    ) -> ScanRays {
        // Seeds are corrected onto the contour afterwards, so hits need only a fraction of the
        // march step (step/1024, some 30 times finer than what the quick depth test of
        // [`depth_jump_quick`] resolves), not the reference's precision; at most 40 refinements.
        let march = MarchConfig { bisect: 40, ..*march };
        let mut rays = ScanRays {
            grid: None,
            march,
            part,
            hits: RowHits::default(),
            pairs: vec![],
            may_seed: vec![],
            culled_rays: 0,
            crease_pairs: vec![],
        };
        if !(px > 0.0) {
            return rays;
        }
        // Rays cast: the part's rows whole, the first row after each of its stripes (for the
        // vertical pairs across the stripe's lower edge), and the border bands of a shared scan.
        let (nx, ny) = grid_size(cam, px);
        let pr = PartRays::new(part, (nx, ny), px);
        let grid = ScanGrid::new(s, cam, &march, px, &pr);
        // Each hit keeps |∇φ| and n·V at its point for the quick no of [`depth_jump_quick`].
        let mut hits = RowHits::new(&pr, ny);
        let order = hits.order(&pr, ny);
        hits.hits = order
            .into_par_iter()
            .with_max_len(crate::raycast::PAR_RAYS)
            .map(|(i, j)| {
                grid.cast(s, &march, grid.pos(i, j)).map(|(t, x)| {
                    // With a straddle test, the crease pairs' key comes from the same descent.
                    let ((_, grad), key) = match straddle {
                        Some(st) => {
                            let (g, k) = st.key_grad(x);
                            (g, Some(k))
                        }
                        None => (s.grad_local(x), None),
                    };
                    let g = grad.length();
                    let n = (g > 1e-300 && g.is_finite()).then(|| grad / g);
                    let ndv = n.map_or(0.0, |n| n.dot(cam.view_dir(x)));
                    Hit { t, x, g, ndv, n, key }
                })
            })
            .collect();
        // The pairs of each ray of the part (its rows whole, the side bands of the others) with
        // its right and lower neighbours, where both are cast (a band's inner edge has no right
        // neighbour cast outside the part's rows).
        let mut pairs = vec![];
        for j in 0..ny {
            for i in pr.columns(pr.row_in(j)) {
                let a = i + j * nx;
                if i + 1 < nx && pr.cast(i + 1, j) && (hits.get(a).is_some() || hits.get(a + 1).is_some()) {
                    pairs.push((a, a + 1));
                }
                if j + 1 < ny && (hits.get(a).is_some() || hits.get(a + nx).is_some()) {
                    pairs.push((a, a + nx));
                }
            }
        }
        if let Some(st) = straddle {
            let key = |k: usize| hits.get(k).and_then(|h| h.key);
            rays.crease_pairs = pairs
                .par_iter()
                .filter_map(|&(a, b)| match (hits.get(a), hits.get(b), key(a), key(b)) {
                    (Some(ha), Some(hb), Some(ka), Some(kb))
                        if st.keys_straddle(ka, kb) && !depth_jump_quick(s, cam, ha, hb) =>
                    {
                        Some((ha.x, hb.x))
                    }
                    _ => None,
                })
                .collect();
        }
        // Leaves are LEAF² rays except at the grid's right and bottom edges; count exactly.
        if grid.leaves.iter().any(|l| matches!(l, Leaf::Empty)) {
            rays.culled_rays = (0..ny)
                .map(|j| {
                    pr.columns(pr.full_row(j))
                        .filter(|&i| matches!(grid.leaves[i / LEAF + (j / LEAF) * grid.lx], Leaf::Empty))
                        .count()
                })
                .sum();
        }
        // Which pairs may seed depends on the hits alone: found here, beside the walks, and
        // not after them (on the train 1.6 ms a frame on both cores after the join).
        rays.may_seed = pairs
            .par_iter()
            .map(|&(a, b)| match (hits.get(a), hits.get(b)) {
                (Some(ha), Some(hb)) => !no_jump_quick(s, ha, hb),
                _ => true,
            })
            .collect();
        rays.hits = hits;
        rays.pairs = pairs;
        rays.grid = Some(grid);
        rays
    }

    /// The crease start pairs found by [`ScanRays::cast`].
    pub fn crease_pairs(&self) -> &[(DVec3, DVec3)] {
        &self.crease_pairs
    }

    /// The scan's seeds against the chains `traced` (the guarantee of [`fallback_scan`]).
    /// `normals` holds the outward normals at the traced points where known, for the
    /// visibility rays from them.
    pub fn seeds(
        &self,
        s: &Surface,
        cam: &Camera,
        traced: &[Chain],
        normals: &crate::visibility::KnownNormals,
    ) -> FallbackScan {
        let Some(grid) = &self.grid else { return FallbackScan::default() };
        let (march, part, hits) = (&self.march, self.part, &self.hits);
        let (nx, ny) = (grid.nx, grid.ny);
        let pr = PartRays::new(part, (nx, ny), grid.px);
        let cast_at = |i: usize, j: usize| pr.cast(i, j);
        let cast = |p: DVec2| grid.cast(s, march, p);
        // Only pairs that may seed need the coverage test, and only chain points near them a
        // visibility ray (most chain points are hidden, behind sheets whose neighbouring hits
        // clear at once).
        let may_seed = &self.may_seed;
        let mut need = Coverage { nx, h: vec![false; nx * ny], v: vec![false; nx * ny] };
        for (&(a, b), _) in self.pairs.iter().zip(may_seed).filter(|(_, &m)| m) {
            if b == a + 1 {
                need.h[a] = true;
            } else {
                need.v[a] = true;
            }
        }
        let mut visible = crate::visibility::KnownVisibility::default();
        let cover = Coverage::new(s, cam, march, nx, ny, grid.px, traced, normals, &cast_at, &need, &mut visible);
        let seeds: Vec<Option<Option<DVec3>>> = self
            .pairs
            .par_iter()
            .zip(may_seed)
            .map(|(&(a, b), &may)| {
                if !may {
                    return Some(None);
                }
                if cover.covered(a, b) {
                    return None;
                }
                let (pa, pb) = (grid.pos(a % nx, a / nx), grid.pos(b % nx, b / nx));
                let th = |h: &Hit| (h.t, h.x);
                Some(match (hits.get(a), hits.get(b)) {
                    (Some(ha), None) => Some(bisect_transition(pa, pb, th(ha), None, &cast)),
                    (None, Some(hb)) => Some(bisect_transition(pb, pa, th(hb), None, &cast)),
                    // The quick no has been taken: the full test.
                    (Some(ha), Some(hb)) if depth_jump_at(s, cam, ha.x, hb.x, || (ha.n, hb.n)) => {
                        if ha.t < hb.t {
                            Some(bisect_transition(pa, pb, th(ha), Some(th(hb)), &cast))
                        } else {
                            Some(bisect_transition(pb, pa, th(hb), Some(th(ha)), &cast))
                        }
                    }
                    _ => None,
                })
            })
            .collect();
        let covered = seeds.iter().filter(|s| s.is_none()).count();
        FallbackScan {
            seeds: seeds.into_iter().flatten().flatten().collect(),
            covered,
            culled_rays: self.culled_rays,
            crease_pairs: self.crease_pairs.clone(),
            visible,
        }
    }
}

/// The hits of the rows a [`ScanPart`] casts, stored for those rows only: a part of a long
/// round casts a sixteenth of the grid, and a grid-sized buffer (30,000 hits of 88 bytes on the
/// pear's 600 × 800 view) cost 0.3 ms a frame to fill and as much to walk — as long as the
/// part's own rays where they missed the model.
#[derive(Default)]
struct RowHits {
    nx: usize,
    /// Band columns at the left and right kept for rows cast only there ([`PartRays`]).
    left: usize,
    right: usize,
    /// Where each grid row starts in `hits`, `u32::MAX` for rows not cast.
    start: Vec<u32>,
    /// Whether each row is kept whole (else only its border bands, left then right).
    full: Vec<bool>,
    hits: Vec<Option<Hit>>,
}

impl RowHits {
    /// An empty store for the rays `rays` casts on a grid of `ny` rows.
    fn new(rays: &PartRays, ny: usize) -> RowHits {
        let (nx, left, right) = (rays.nx, rays.left, rays.right);
        // Bands that meet cast every ray of every row.
        let whole = left + right >= nx;
        let (mut start, mut full, mut at) = (vec![u32::MAX; ny], vec![false; ny], 0usize);
        for j in 0..ny {
            if rays.full_row(j) || whole {
                (start[j], full[j]) = (at as u32, true);
                at += nx;
            } else if left + right > 0 {
                start[j] = at as u32;
                at += left + right;
            }
        }
        RowHits { nx, left, right, start, full, hits: vec![] }
    }

    /// The rays kept, in storage order (`hits` is filled in this order).
    fn order(&self, rays: &PartRays, ny: usize) -> Vec<(usize, usize)> {
        (0..ny)
            .filter(|&j| self.start[j] != u32::MAX)
            .flat_map(|j| rays.columns(self.full[j]).map(move |i| (i, j)))
            .collect()
    }

    /// Where the hit of grid cell `k` (`i + j·nx`) is kept, if its ray was cast.
    fn slot(&self, k: usize) -> Option<usize> {
        let (i, j) = (k % self.nx, k / self.nx);
        let start = *self.start.get(j)?;
        if start == u32::MAX {
            return None;
        }
        let start = start as usize;
        if self.full[j] || i < self.left {
            Some(start + i)
        } else if i + self.right >= self.nx {
            Some(start + self.left + (i + self.right - self.nx))
        } else {
            None
        }
    }

    /// The hit of grid cell `k`; `None` for a miss or a ray not cast.
    fn get(&self, k: usize) -> Option<&Hit> {
        self.slot(k).and_then(|i| self.hits[i].as_ref())
    }
}

/// A fallback ray's hit: ray parameter, point, `|∇φ|`, `n·V` and the outward normal there (the
/// bits of `Surface::normal`, so [`depth_jump`]'s fold test need not evaluate it again).
#[derive(Clone, Copy, Debug)]
struct Hit {
    t: f64,
    x: DVec3,
    g: f64,
    ndv: f64,
    n: Option<DVec3>,
    /// The straddle test's key at `x`, where the scan has one.
    key: Option<crate::feature_lines::PieceKey>,
}

/// [`depth_jump`] with a quick no for the bulk of neighbouring hits on one smooth front-facing
/// sheet, which costs three values instead of three to five jets: when both hits face the eye
/// (`|n·V| ≥ 0.3`, so the fold test does not apply) and the chord's three points have
/// `|φ| ≤ 0.01·|b − a|·min(|∇φ(a)|, |∇φ(b)|)`, the gap test `|φ|/|∇φ| > 0.1·|b − a|` cannot pass
/// unless `|∇φ|` drops tenfold between the two hits, a few pixels apart. Otherwise the full test.
fn depth_jump_quick(s: &Surface, cam: &Camera, a: &Hit, b: &Hit) -> bool {
    !no_jump_quick(s, a, b) && depth_jump_at(s, cam, a.x, b.x, || (a.n, b.n))
}

/// The quick no of [`depth_jump_quick`]: true where two hits certainly have no contour between
/// them (the same point, or one smooth front-facing sheet by the three-value test).
fn no_jump_quick(s: &Surface, a: &Hit, b: &Hit) -> bool {
    let l = (b.x - a.x).length();
    if l == 0.0 {
        return true;
    }
    if a.ndv.abs() >= 0.3 && b.ndv.abs() >= 0.3 {
        let lim = 0.01 * l * a.g.min(b.g);
        if [0.25, 0.5, 0.75].iter().all(|&u| s.phi(a.x.lerp(b.x, u)).abs() <= lim) {
            return true;
        }
    }
    false
}

/// True when an occluding contour lies between two neighbouring rays' hit points `a`, `b`
/// (on different sheets of the surface, or on one sheet folding over a contour).
///
/// Two tests: the chord between the hits leaves the surface by more than a smooth sheet would
/// (`|φ|/|∇φ| > 0.1·|b − a|` at a quarter, half or three quarters); or — for the shallow folds
/// near the end of a visible contour, where the depth gap vanishes — the chord's points, projected
/// onto the surface, reach a back-facing part (`n·V > 0`) between two front-facing hits. The
/// second test runs only where folds can be: where one hit is nearly grazing (`|n·V| < 0.3`), or
/// where the normals of the two hits differ by more than [`FOLD_TURN`] (a part only a few rays
/// across folds between two hits that both face the eye).
pub fn depth_jump(s: &Surface, cam: &Camera, a: DVec3, b: DVec3) -> bool {
    depth_jump_at(s, cam, a, b, || (s.normal(a), s.normal(b)))
}

/// [`depth_jump`] given the normals at `a` and `b` (asked for only when the gap test fails).
fn depth_jump_at(
    s: &Surface,
    cam: &Camera,
    a: DVec3,
    b: DVec3,
    normals: impl FnOnce() -> (Option<DVec3>, Option<DVec3>),
) -> bool {
    let l = (b - a).length();
    if l == 0.0 {
        return false;
    }
    let gap = [0.25, 0.5, 0.75].iter().any(|&u| {
        let (phi, grad) = s.grad_local(a.lerp(b, u));
        let g = grad.length().max(1e-300);
        (phi / g).abs() > 0.1 * l
    });
    if gap {
        return true;
    }
    let ndv = |x: DVec3| s.normal(x).map_or(0.0, |n| n.dot(cam.view_dir(x)));
    let (na, nb) = normals();
    let nv = |n: Option<DVec3>, x: DVec3| n.map_or(0.0, |n| n.dot(cam.view_dir(x)));
    // Folds can be where the normal turns between the hits, not only next to a grazing hit:
    // across a part a few rays thick (a distant wheel's tube) both hits face the eye
    // (|n·V| ≈ 0.4–0.6) on either side of its contour, and the chord, running close to the
    // tube, is not far enough off the surface for the gap test (the train's 2× reference
    // lost those contours while a 4× one kept them).
    let turned = matches!((na, nb), (Some(p), Some(q)) if p.dot(q) < FOLD_TURN);
    if nv(na, a).abs() >= 0.3 && nv(nb, b).abs() >= 0.3 && !turned {
        return false;
    }
    (1..6).any(|k| {
        let (p, ok) = s.project(a.lerp(b, k as f64 / 6.0), 1e-9 * l, 6, l);
        ok && ndv(p) > 0.0
    })
}

/// [`depth_jump`] looks for a fold between two front-facing hits whose normals are more than
/// this cosine apart (about 37°): between neighbouring rays on one smooth sheet the normal turns
/// by a few degrees.
pub const FOLD_TURN: f64 = 0.8;

/// Bisect on the image segment from `near_px` (hits the near sheet at `near`) towards
/// `far_px` for the last ray still on the near sheet; return its hit point.
fn bisect_transition(
    near_px: DVec2,
    far_px: DVec2,
    near: (f64, DVec3),
    far: Option<(f64, DVec3)>,
    cast: &impl Fn(DVec2) -> Option<(f64, DVec3)>,
) -> DVec3 {
    let (mut a, mut b) = (near_px, far_px);
    let mut best = near.1;
    let mut best_t = near.0;
    // Five halvings place the seed within 1/32 of the grid spacing: well inside the reach of
    // the corrector, at a third of the rays twelve would cost.
    for _ in 0..5 {
        let m = 0.5 * (a + b);
        let hit = cast(m);
        let on_near = match (hit, far) {
            (None, _) => false,
            (Some((t, _)), Some((tf, _))) => (t - best_t).abs() < (t - tf).abs(),
            (Some(_), None) => true,
        };
        match hit {
            Some((t, p)) if on_near => {
                best = p;
                best_t = t;
                a = m;
            }
            _ => b = m,
        }
    }
    best
}

/// Trace all silhouettes of one view.
pub fn trace_silhouettes(
    s: &Surface,
    straddle: &Straddle,
    cam: &Camera,
    cfg: &SilhouetteConfig,
    march: &MarchConfig,
    particles: &[DVec3],
) -> (Vec<Chain>, SilhouetteStats) {
    let (chains, stats, _) = trace_silhouettes_with(s, straddle, cam, cfg, march, particles, false);
    (chains, stats)
}

/// [`trace_silhouettes`], also returning the fallback scan's start pairs of visible creases
/// when `crease_pairs` is set ([`fallback_scan_with`]; empty otherwise).
pub fn trace_silhouettes_with(
    s: &Surface,
    straddle: &Straddle,
    cam: &Camera,
    cfg: &SilhouetteConfig,
    march: &MarchConfig,
    particles: &[DVec3],
    crease_pairs: bool,
) -> (Vec<Chain>, SilhouetteStats, Vec<(DVec3, DVec3)>) {
    trace_silhouettes_frame(s, straddle, cam, cfg, march, particles, &[], ScanPart::ALL, crease_pairs)
}

/// Chain points carried into the next frame as seeds: every this many points of each chain
/// (and its last point). One seed that corrects onto the new silhouette traces the whole chain
/// and the others are then skipped as covered, but dense seeds keep the short contours of a
/// detailed model (the train's orbit frames: 97.4 % recall with every other point, 95.8 % with
/// every 24th, against 97.5 % scanning every frame in full).
pub const CARRY_STRIDE: usize = 2;

/// Particle and carried seeds are corrected and traced this many at a time ([`trace_seeds`]
/// with `early`), so that each batch's first corrector steps see the chains the batches before
/// traced.
///
/// Why: a frame's carried seeds (1,300–1,400 on the stalagmite's orbit) are nearly all covered
/// by the chains their first few start, and their full corrections — four to five jets each,
/// run before any of them was traced — were 6 ms of the frame on the core that walks. One
/// corrector step from a seed then a look-up ([`Tracer::first_step_covered`]) answers for
/// about two thirds of them, at a jet and a normal each; batches of 32 keep both cores busy
/// in each batch. Among the particle seeds, whose first batch finds no chain yet, it answers
/// for a quarter (the pear's single view: 25 of 115). Batching the particle seeds left every
/// drawing the same bits (single views of all example scenes, 24-frame orbits of the six [F05]
/// Table 1 models); batching the carried ones left the orbits of all but the train the same
/// bits, and the train's orbit frames the same mean recall (98.82 %, every 4th of 96).
const EARLY_CHUNK: usize = 32;

/// [`Tracer::first_step_covered`]: the first corrector step must be shorter than this many
/// tracing steps, and land within [`EARLY_NEAR`] steps of a traced segment. Stricter than the
/// coverage test after the whole correction (two steps from the corrected point), since the
/// rest of the correction may move the point on.
const EARLY_MOVE: f64 = 1.0;
/// See [`EARLY_MOVE`].
const EARLY_NEAR: f64 = 0.5;

/// A fallback or thin-part seed counts as covered by a traced chain whose polyline passes
/// within this many steps of it (on a sheet facing the same way). A corrected seed lies on a
/// contour, so a chain through it runs within the chords' sagitta of it (a quarter pixel on a
/// contour 4 px across at the 2 px step): a quarter step (half a pixel) allows for that. A
/// fallback seed was placed where no visible chain passed within [`COVER_PX`] of its ray pair;
/// the particle seeds' reach of two steps (any traced point within 4 px) skipped the contours of
/// the train's last cars' wheels, 3 px across, for the car body's contour beside them (train
/// recall 98.7 → 99.6 % against the same reference; tests/far_car.rs).
pub const FALLBACK_COVER: f64 = 0.25;

/// A carried seed ([`trace_silhouettes_frame`]) counts as covered by a traced chain whose
/// polyline passes within this many steps of it, on a sheet facing the same way.
///
/// Why not the particle seeds' reach (any traced point within two steps, 4 px): on the
/// train's orbit it lost, from the second frame that saw them on, contours that run a few
/// pixels beside another facing the same way, and short silhouettes between two creases next
/// to the end of a longer one (frame 47: recall 97.3 %, now 99.4 %; tests/carried_beside.rs).
/// Why not [`FALLBACK_COVER`]'s quarter step: on the same orbit, with the seeds then taken
/// chain by chain, it started 60 % more chains a frame for 0.3–0.8 % more recall at twice the
/// silhouette time. At three quarters, with the seeds dealt round ([`round_robin`]), the
/// train's orbit (every 8th of 96 frames at 3°) has mean recall 99.28 % (was 98.68) and least
/// 98.52 % (was 97.32), for 9 % more instructions a frame (1,060 M against 974 M, callgrind,
/// frames 60–63); at half a step 99.30 % for 16 %. The seashell's and the stalagmite's orbits
/// are unchanged (99.59 and 99.34 %, least 98.91 and 98.45 %).
pub const CARRY_COVER: f64 = 0.75;

/// Chains of at least this many points are carried with a seed every `3 × CARRY_STRIDE` points:
/// on a large model the corrections of the carried seeds would otherwise cost half as much as
/// tracing the chains.
pub const CARRY_LONG: usize = 64;

/// [`trace_silhouettes_with`] for one frame of a sequence: `carried` are the silhouette chains
/// of the frame before (traced under a nearby camera), whose points seed this frame after the
/// particles' — a silhouette found once, by whichever seeding, is kept while it moves — and
/// `part` is the share of the fallback grid this frame scans ([`ScanPart`]).
#[allow(clippy::too_many_arguments)]
pub fn trace_silhouettes_frame(
    s: &Surface,
    straddle: &Straddle,
    cam: &Camera,
    cfg: &SilhouetteConfig,
    march: &MarchConfig,
    particles: &[DVec3],
    carried: &[Chain],
    part: ScanPart,
    crease_pairs: bool,
) -> (Vec<Chain>, SilhouetteStats, Vec<(DVec3, DVec3)>) {
    let (chains, stats, pairs, _, _) = trace_silhouettes_beside(
        s,
        straddle,
        cam,
        cfg,
        march,
        (particles, None),
        carried,
        part,
        crease_pairs,
        None,
        |p| p.to_vec(),
    );
    (chains, stats, pairs)
}

/// [`trace_silhouettes_frame`] that runs `beside` on the fallback scan's crease start pairs
/// (empty unless `crease_pairs`) while the particles' and the carried seeds are traced, and
/// returns its result, the visibility of the chain points the scan's coverage test cast
/// rays from ([`FallbackScan::visible`]), and the seeds of carried chains skipped whole as
/// hidden, for the next frame to carry ([`kept_hidden`]).
///
/// Why: the chains are traced one after the other (each seed is tested against the chains
/// before it), so during tracing one core is mostly idle. The scan's rays and the crease pairs
/// they give do not depend on the chains (only the test of the scan's transitions against the
/// traced chains does), and the feature lines traced from the pairs do not depend on the
/// silhouettes: both run on the other core meanwhile. Each half is a pure function of its
/// inputs, so the output is the same as running them one after the other.
#[allow(clippy::too_many_arguments)]
pub fn trace_silhouettes_beside<R: Send>(
    s: &Surface,
    straddle: &Straddle,
    cam: &Camera,
    cfg: &SilhouetteConfig,
    march: &MarchConfig,
    (particles, normals): (&[DVec3], Option<&[Option<DVec3>]>),
    carried: &[Chain],
    part: ScanPart,
    crease_pairs: bool,
    hidden: Option<(&HiddenStretches, u64)>,
    beside: impl FnOnce(&[(DVec3, DVec3)]) -> R + Send,
) -> (Vec<Chain>, SilhouetteStats, R, crate::visibility::KnownVisibility, Vec<DVec3>) {
    let (near, through) = (Reach::Points(2.0), Reach::Segments(FALLBACK_COVER));
    let hidden = hidden.filter(|(h, _)| cfg.prune_hidden_px > 0.0 && !h.is_empty());
    let ((mut tr, mut stats, (ends_known, kept)), (rays, r)) = crate::join_awake(
        || {
            let mut stats = SilhouetteStats::default();
            let mut tr = Tracer::new(s, straddle, cam, cfg);
            tr.hidden = hidden;
            // Particle seeds (Eq. 12), corrected onto the silhouette in parallel, traced in order.
            // The test in parallel (a normal per particle, in order): run on this core alone
            // it held up the tracing that follows.
            // Normals the particles' measures hold are taken as they are (the same bits).
            let normal = |i: usize| match normals {
                Some(n) if n.len() == particles.len() => n[i],
                _ => s.normal(particles[i]),
            };
            let cands: Vec<DVec3> = (0..particles.len())
                .into_par_iter()
                .filter(|&i| normal(i).is_some_and(|n| n.dot(cam.view_dir(particles[i])).abs() < cfg.seed_threshold))
                .map(|i| particles[i])
                .collect();
            stats.particle_seeds = cands.len();
            let seeds: Vec<_> = cands.iter().map(|&x| (x, 4.0 * tr.step_at(x), near)).collect();
            stats.particle_chains = trace_seeds(&mut tr, &seeds, Seeding::Particle, true, true, &mut stats);
            // The frame before's chains: a seed every CARRY_STRIDE points, each corrected within
            // three tracing steps (a wider reach lets seeds of a small contour jump onto a
            // neighbouring one), dealt round the chains. They count as covered by a traced
            // segment within CARRY_COVER steps.
            let per_chain: Vec<Vec<DVec3>> = carried
                .iter()
                .map(|c| {
                    let n = c.points.len();
                    let stride = if n < CARRY_LONG { CARRY_STRIDE } else { 3 * CARRY_STRIDE };
                    (0..n).filter(|&i| i % stride == 0 || i + 1 == n).map(|i| c.points[i]).collect()
                })
                .collect();
            let dealt: Vec<(usize, DVec3)> = round_robin(&per_chain).collect();
            let seeds: Vec<_> =
                dealt.iter().map(|&(_, x)| (x, 3.0 * tr.step_at(x), Reach::Segments(CARRY_COVER))).collect();
            stats.carried_seeds = seeds.len();
            let mut fates = vec![];
            let note = hidden.is_some().then_some(&mut fates);
            stats.carried_chains =
                trace_seeds_noting(&mut tr, &seeds, Seeding::Carried, (true, note), true, &mut stats);
            let kept = kept_hidden(carried.len(), &dealt, &fates);
            stats.hidden_kept = kept.len();
            // Where a remembered stretch comes near the ink, past the points the walks end on.
            if let Some((h, _)) = hidden {
                let seeds: Vec<_> = h.seeds().iter().map(|&x| (x, 3.0 * tr.step_at(x), near)).collect();
                stats.hidden_boundary_seeds = seeds.len();
                stats.carried_chains += trace_seeds(&mut tr, &seeds, Seeding::Carried, false, false, &mut stats);
            }
            // Before the fallback scan's coverage test, which then sees the chains walked on.
            let mut known = crate::visibility::KnownVisibility::default();
            tr.resume_visible_hidden_ends(0, march, &mut known, &mut stats);
            (tr, stats, (known, kept))
        },
        || {
            let rays = ScanRays::cast(s, cam, march, cfg.fallback_px, crease_pairs.then_some(straddle), part);
            let r = beside(rays.crease_pairs());
            (rays, r)
        },
    );
    // Fallback seeds: only those not already covered start new chains.
    let scan = rays.seeds(s, cam, &tr.chains, &tr.normals);
    let mut visible = scan.visible;
    visible.merge(ends_known);
    let fb = scan.seeds;
    stats.scan_round = part.of;
    stats.fallback_seeds = fb.len();
    stats.fallback_covered = scan.covered;
    stats.fallback_culled = scan.culled_rays;
    let seeds: Vec<_> = fb.iter().map(|&x| (x, 2.0 * cfg.fallback_px * cam.world_per_px(x), through)).collect();
    let before = tr.chains.len();
    stats.fallback_chains = trace_seeds(&mut tr, &seeds, Seeding::Fallback, false, false, &mut stats);
    let frame = cam.frame();
    stats.fallback_px = tr.chains[before..]
        .iter()
        .flat_map(|c| c.points.windows(2))
        .map(|w| (frame.project(w[0]), frame.project(w[1])))
        .filter(|(a, b)| a.depth > 0.0 && b.depth > 0.0)
        .map(|(a, b)| a.px.distance(b.px))
        .sum::<f64>() as usize;
    if cfg.thin_px > 0.0 {
        let thin = thin_part_seeds(s, cam, &tr.chains, cfg.thin_px, &tr.normals);
        stats.thin_seeds = thin.len();
        let seeds: Vec<_> = thin.iter().map(|&x| (x, tr.step_at(x), through)).collect();
        stats.thin_chains = trace_seeds(&mut tr, &seeds, Seeding::Fallback, true, false, &mut stats);
    }
    tr.retry_stuck(0, cfg.retries, &mut stats);
    tr.resume_visible_hidden_ends(0, march, &mut visible, &mut stats);
    tr.link(&mut stats);
    // The visibility stage casts its rays from the same normals.
    visible.normals = std::mem::take(&mut tr.normals);
    (tr.chains, stats, r, visible, kept)
}

/// The carried chains none of whose seeds was traced or found on a chain, and some of whose
/// seeds the corrector took onto a stretch remembered hidden, each as the point the first of
/// those was taken to. [`trace_silhouettes_beside`] returns them for the next frame to carry,
/// as one-point chains.
///
/// Why: no walk traces such a chain, so the next frame would carry nothing of it, and once its
/// stretch came into view only a particle or the fallback scan could find it again — on the
/// stalagmite's orbit a contour below the top's rim, skipped whole on one frame, was missing
/// (25 px of it, 1 % of the frame's recall) five frames later. Carried on as one seed, it is
/// taken to the contour again each frame and traced as soon as its memory no longer holds.
/// `dealt`: each seed's chain and point ([`round_robin`]); `fates`: what became of each seed
/// (empty when nothing is remembered).
fn kept_hidden(chains: usize, dealt: &[(usize, DVec3)], fates: &[Fate]) -> Vec<DVec3> {
    let mut first: Vec<Option<DVec3>> = vec![None; chains];
    let mut on_chain = vec![false; chains];
    for (&(c, _), f) in dealt.iter().zip(fates) {
        match f {
            Fate::Hidden(x) => {
                first[c].get_or_insert(*x);
            }
            Fate::OnChain => on_chain[c] = true,
            Fate::Failed => {}
        }
    }
    first.iter().zip(&on_chain).filter(|(_, &t)| !t).filter_map(|(f, _)| *f).collect()
}

/// Seeds corrected onto the silhouette in parallel (each within its reach), then traced in
/// order, each counting as covered by the chains within its `Reach`; returns how many started a
/// new chain.
///
/// With `skip_hidden`, a seed on a stretch remembered hidden and clear of the ink
/// ([`crate::hidden_stretches`]) is skipped: a walk from it would end at once. (A visibility
/// ray per such seed, to trace those visible after all, kept the stalagmite's orbit recall at
/// 99.45 % instead of 99.39 %, but its 200–460 rays a frame took most of the time saved.) The
/// fallback scan's seeds are never skipped: the scan saw them visible.
///
/// With `early`, seeds go in batches of [`EARLY_CHUNK`], each first asked
/// [`Tracer::first_step_covered`] against the chains traced so far: a seed it answers for is
/// counted covered without its full correction ([`SilhouetteStats::early_covered`]).
fn trace_seeds(
    tr: &mut Tracer,
    seeds: &[(DVec3, f64, Reach)],
    how: Seeding,
    skip_hidden: bool,
    early: bool,
    stats: &mut SilhouetteStats,
) -> usize {
    trace_seeds_noting(tr, seeds, how, (skip_hidden, None), early, stats)
}

/// What became of a seed, as [`trace_seeds_noting`] notes it.
#[derive(Clone, Copy, Debug)]
enum Fate {
    /// Skipped as hidden, where the corrector took it.
    Hidden(DVec3),
    /// The corrector failed.
    Failed,
    /// On a chain: traced from it, or found covered by one.
    OnChain,
}

/// [`trace_seeds`] that also notes each seed's [`Fate`] into `fates`, when given.
fn trace_seeds_noting(
    tr: &mut Tracer,
    seeds: &[(DVec3, f64, Reach)],
    how: Seeding,
    (skip_hidden, mut fates): (bool, Option<&mut Vec<Fate>>),
    early: bool,
    stats: &mut SilhouetteStats,
) -> usize {
    enum Seed {
        /// On the silhouette, with the outward normal from the corrector's jet.
        Ready(DVec3, Option<DVec3>),
        Hidden(DVec3),
        Failed,
        Covered,
    }
    let mut chains = 0;
    let chunk = if early { EARLY_CHUNK } else { seeds.len().max(1) };
    for part in seeds.chunks(chunk) {
        let corrected: Vec<Seed> = part
            .par_iter()
            .map(|&(x, reach, _)| {
                let first = if early {
                    match tr.first_step_covered(x, reach) {
                        Ok(()) => return Seed::Covered,
                        Err(l) => Some(l),
                    }
                } else {
                    None
                };
                let Some((x, l)) = tr.correct_from(x, reach, first) else { return Seed::Failed };
                let n = l.normal();
                let skip = skip_hidden
                    && tr.hidden.is_some()
                    && tr.remembered_hidden(x, tr.step_at(x), n.unwrap_or(DVec3::ZERO));
                if skip {
                    Seed::Hidden(x)
                } else {
                    Seed::Ready(x, n)
                }
            })
            .collect();
        for (c, &(_, _, cover)) in corrected.into_iter().zip(part) {
            if let Some(f) = fates.as_deref_mut() {
                f.push(match c {
                    Seed::Hidden(x) => Fate::Hidden(x),
                    Seed::Failed => Fate::Failed,
                    Seed::Ready(..) | Seed::Covered => Fate::OnChain,
                });
            }
            match c {
                Seed::Ready(x, n) => chains += tr.trace_from_within(x, n, cover, how, stats).is_some() as usize,
                Seed::Hidden(_) => stats.hidden_seeds += 1,
                Seed::Failed => stats.seed_failures += 1,
                Seed::Covered => stats.early_covered += 1,
            }
        }
    }
    chains
}

/// The seeds of each chain, dealt round: every chain's first, then every chain's second, and
/// so on (chains in order), each with its chain's index.
///
/// Why: seeds are corrected [`EARLY_CHUNK`] at a time before any of them is traced, and a
/// chain carried from the frame before gives a seed every few points. Taken chain by chain, a
/// batch held the seeds of one or two chains: the first traced the chain and the rest had
/// been corrected in full for nothing (on the train's orbit about 1,500 of 2,500 carried seeds
/// a frame, four to five jets each). Dealt round, a batch holds the first seeds of 32 chains,
/// and the later rounds find their chains traced at the first corrector step
/// ([`Tracer::first_step_covered`]).
fn round_robin(per_chain: &[Vec<DVec3>]) -> impl Iterator<Item = (usize, DVec3)> + '_ {
    let rounds = per_chain.iter().map(Vec::len).max().unwrap_or(0);
    (0..rounds).flat_map(move |k| per_chain.iter().enumerate().filter_map(move |(i, c)| Some((i, *c.get(k)?))))
}

/// Seeds for the contour on the far side of thin parts: from every other point `x` of each
/// chain, the first point where the line `x − t·n` (`n` the outward normal, `t` up to `thin_px`
/// pixels at `x`'s depth) leaves the solid again, where the normal there faces away from `n`.
/// In chain order (deterministic); parallel over chains.
///
/// Why: across a part thinner than the fallback grid — a distant axle 1.3 px thick, the tube
/// of a distant wheel's ring — both contours lie between two grid rays, so the scan seeds at
/// most one of them, and particles rarely land there. At a contour point `n ⊥ V`, and across a
/// tube the far side's normal is `−n`, again perpendicular to V: the exit point lies on (or,
/// for a part that is not a tube, near) the far contour, and the corrector takes it there.
/// Chains that are already traced reject the seed ([`Tracer`]'s facing-aware coverage), so a
/// thick part's far side, beyond `thin_px`, costs only the march.
///
/// `normals` holds the outward normals at the chain points where known.
pub fn thin_part_seeds(
    s: &Surface,
    cam: &Camera,
    chains: &[Chain],
    thin_px: f64,
    normals: &crate::visibility::KnownNormals,
) -> Vec<DVec3> {
    const SAMPLES: usize = 16;
    // Every other point of each chain (and its last), in chain order; in parallel over points,
    // not chains, since one long chain held most of the points (the seashell's) and kept one core.
    let at = every_kth_point(chains, 2);
    let frame = cam.frame();
    // A proof that the line stays inside from the second sample on (no seed, as the samples
    // would find; the first sample decides on its own) costs less than the samples where the
    // field bounds its values over a segment well. Large blends bound them from the primitives
    // holding both ends: on the seashell it answered for all but a dozen of the 3,300 points
    // a frame (with the full range bound it was 6 % of the frame). Other trees of primitives
    // and operators, SDFs included, answer 80–97 % of the points through the tree's range
    // (the stage 5.5 → 4.3 ms a frame on the train's orbit, 0.34 → 0.17 ms on the goblet's);
    // a warp's or an HRBF's bounds answer none and only add their cost. So the first
    // `PROBE` points try it, and the rest only where it answered a quarter of them. The seeds
    // are the same either way (the proof never changes an answer).
    const PROBE: usize = 32;
    // The seed from `x`, or `Err` where the proof answered.
    let seed_at = |x: DVec3, try_proof: bool| -> Result<Option<DVec3>, ()> {
        let Some(n) = normals.normal(s, x) else { return Ok(None) };
        let range = thin_px * frame.world_per_px(x);
        let t = |k: usize| range * k as f64 / SAMPLES as f64;
        if try_proof && s.inside_segment(x - n * t(2), x - n * t(SAMPLES)) {
            return Err(());
        }
        // The samples in one batch (the field's values, bit for bit; on a thick part all
        // sixteen are inside, so taking them one by one saved nothing).
        let (mut xs, mut ys, mut zs, mut phi) = ([0.0; SAMPLES], [0.0; SAMPLES], [0.0; SAMPLES], [0.0; SAMPLES]);
        for k in 0..SAMPLES {
            let p = x - n * t(k + 1);
            (xs[k], ys[k], zs[k]) = (p.x, p.y, p.z);
        }
        s.phis(&xs, &ys, &zs, &mut phi);
        // Skip a sign change within the first sample (a point just off the surface): the
        // line never entered the solid.
        let Some(k) = phi.iter().position(|&v| v >= 0.0).filter(|&k| k > 0) else { return Ok(None) };
        // The exit to a thousandth of a sample's length (the corrector takes the seed on from
        // there), from the two samples' values: Illinois steps, a handful of values where
        // twenty halvings took 21 (a third of this search's time on the train's orbit).
        let tol = 1e-3 * (t(k + 1) - t(k));
        let y = x - n * crate::raycast::refine_sign_change(s, x, -n, (t(k), phi[k - 1]), (t(k + 1), phi[k]), tol);
        Ok(s.normal(y).is_some_and(|m| m.dot(n) < 0.0).then_some(y))
    };
    let probe = at.len().min(PROBE);
    let mut found: Vec<Result<Option<DVec3>, ()>> = at[..probe].par_iter().map(|&x| seed_at(x, true)).collect();
    let proved = found.iter().filter(|r| r.is_err()).count();
    let try_proof = s.has_ranges() || 4 * proved >= probe;
    found.par_extend(at[probe..].par_iter().map(|&x| seed_at(x, try_proof)));
    found.into_iter().filter_map(|r| r.ok().flatten()).collect()
}

/// Every `k`-th point of each chain, and its last, in chain order: `kth_count(n, k)` points
/// of a chain of `n`.
fn every_kth_point(chains: &[Chain], k: usize) -> Vec<DVec3> {
    chains
        .iter()
        .flat_map(|c| {
            let n = c.points.len();
            (0..n).filter(move |&i| i % k == 0 || i + 1 == n).map(|i| c.points[i])
        })
        .collect()
}

/// How many points of a chain of `n` [`every_kth_point`] takes.
fn kth_count(n: usize, k: usize) -> usize {
    if n == 0 {
        0
    } else {
        n.div_ceil(k) + usize::from((n - 1) % k != 0)
    }
}

/// How near a traced chain must pass for a seed to count as covered.
#[derive(Clone, Copy, Debug)]
enum Reach {
    /// A traced point within this many steps.
    Points(f64),
    /// A traced segment within this many steps ([`Tracer::near_traced_segment`]).
    Segments(f64),
}

/// A crease point's two side points, one on each piece, with whether each faces the eye.
type Sides = [(DVec3, bool); 2];

/// A feature-line point's two side points with their outward gradients: `None` where they
/// could not be placed (or do not straddle).
type SidePoints = Option<[(DVec3, DVec3); 2]>;

/// Side points of feature-line points ([`junction_seeds`]) kept across the frames of a
/// sequence: placing them is most of the cost (two projections a point), and they do not
/// depend on the view, only their distance off the crease does (a fifth of a step, a pixel
/// count times the world size of a pixel), which the owner keeps within a factor of two
/// (`SIDES_RESCALE`: clearing them when the pixel size at the model's centre moves further).
/// Per chain of the feature lines in order, per point, filled as asked (`None`: not placed
/// yet). Only valid with the same feature lines in the same order: a chain whose point count
/// differs is placed afresh, and the owner drops a line's entry with the line
/// ([`JunctionSides::retain`]).
#[derive(Clone, Debug, Default)]
pub struct JunctionSides {
    chains: Vec<Vec<Option<SidePoints>>>,
}

impl JunctionSides {
    /// Keep the side points of the feature lines `keep` marks (by position), as the lines
    /// themselves are filtered, so the rest stay matched to their lines.
    pub fn retain(&mut self, keep: &[bool]) {
        let mut k = keep.iter();
        self.chains.retain(|_| k.next().copied().unwrap_or(false));
    }
}

/// The points where a silhouette of one smooth piece ends on a feature line: along each chain
/// of `features`, a side point is placed on each piece, `side` steps (pixels × `step_px`) off
/// the crease, and wherever a side's `n·V` changes sign between neighbouring chain points the
/// silhouette of that piece crosses into the crease there. Each such crossing gives the side
/// points' midpoint, on the piece, to be corrected onto the silhouette. In chain order
/// (deterministic); parallel over chains. With `cache`, side points placed on earlier frames
/// are reused ([`JunctionSides`]); each frame only takes the sign of `n·V` at them.
///
/// Why: where the silhouette of a small piece runs between two creases — the rim of a distant
/// wheel's disc, which hides the junction where the disc enters the ring — it is a few pixels
/// long and no particle or fallback ray lands near it, but the crease it ends on is traced.
pub fn junction_seeds(
    s: &Surface,
    straddle: &Straddle,
    cam: &Camera,
    features: &[Chain],
    side: f64,
    cache: Option<&mut JunctionSides>,
) -> Vec<DVec3> {
    let mut local = JunctionSides::default();
    let cache = cache.unwrap_or(&mut local);
    cache.chains.resize(features.len(), vec![]);
    for (c, placed) in features.iter().zip(cache.chains.iter_mut()) {
        if placed.len() != c.points.len() {
            *placed = vec![None; c.points.len()];
        }
    }
    let per_chain: Vec<Vec<DVec3>> = features
        .par_iter()
        .zip(cache.chains.par_iter_mut())
        .map(|(c, placed)| {
            let n = c.points.len();
            if n < 2 {
                return vec![];
            }
            // Side points (left, right of the chain's direction) with their gradients.
            let place_at = |i: usize| -> SidePoints {
                let r = side * cam.world_per_px(c.points[i]);
                let (a, b) = crate::feature_lines::side_pair(s, straddle, c, i, r)?;
                Some([(a, s.grad_local(a).1), (b, s.grad_local(b).1)])
            };
            // Side points with the sign of n·V there, placed once per sequence.
            let mut side_at = |i: usize| -> Option<Sides> {
                let sp = *placed[i].get_or_insert_with(|| place_at(i));
                let facing = |(p, g): (DVec3, DVec3)| (p, g.dot(cam.view_vec(p)) < 0.0);
                sp.map(|[a, b]| [facing(a), facing(b)])
            };
            // On long chains sides every other point, and both between two whose signs differ
            // (a silhouette crossing in and out within two steps is missed): halves the cost, as
            // crossings are rare. Short chains — a distant wheel's crease, a dozen points, with
            // crossings two points apart — get every point.
            let mut sides: Vec<Option<Option<Sides>>> = vec![None; n];
            let stride = if n > 48 { 2 } else { 1 };
            let mut coarse: Vec<usize> = (0..n).step_by(stride).collect();
            if !c.closed && coarse.last() != Some(&(n - 1)) {
                coarse.push(n - 1);
            }
            for &i in &coarse {
                sides[i] = Some(side_at(i));
            }
            let segs = if c.closed { n } else { n - 1 };
            for w in 0..coarse.len() {
                let (i, j) = (coarse[w], coarse.get(w + 1).copied().unwrap_or(n));
                if j == n && !c.closed {
                    break;
                }
                let (p, q) = (sides[i].flatten(), sides[j % n].flatten());
                let same = matches!((p, q), (Some(p), Some(q)) if p[0].1 == q[0].1 && p[1].1 == q[1].1);
                if !same {
                    for (m, sd) in sides.iter_mut().enumerate().take(j).skip(i + 1) {
                        *sd = Some(side_at(m));
                    }
                }
            }
            let mut out = vec![];
            for i in 0..segs {
                let (Some(Some(p)), Some(Some(q))) = (sides[i], sides[(i + 1) % n]) else { continue };
                for k in 0..2 {
                    if p[k].1 != q[k].1 && !straddle.straddles(p[k].0, q[k].0) {
                        out.push(0.5 * (p[k].0 + q[k].0));
                    }
                }
            }
            out
        })
        .collect();
    per_chain.into_iter().flatten().collect()
}

/// Trace the silhouettes that end on feature lines ([`junction_seeds`]) and add them to
/// `chains`, the silhouettes already traced in this view. A seed counts as covered only by a
/// traced point within half a step (a pixel): the usual two steps would let a distant wheel's
/// outer contour, two pixels away in the image, cover the rim silhouette inside it. New chains
/// are retried and linked like the others ([`SilhouetteConfig::retries`], `link_px`). Returns
/// the chains with the counts added to `stats`.
#[allow(clippy::too_many_arguments)]
pub fn trace_junction_silhouettes(
    s: &Surface,
    straddle: &Straddle,
    cam: &Camera,
    cfg: &SilhouetteConfig,
    chains: Vec<Chain>,
    features: &[Chain],
    stats: &mut SilhouetteStats,
    cache: Option<&mut JunctionSides>,
) -> Vec<Chain> {
    // A fifth of a step off the crease: far enough for the straddle test, near enough that the
    // side points see the same sign of n·V as the crease itself.
    let seeds = junction_seeds(s, straddle, cam, features, 0.2 * cfg.step_px, cache);
    stats.junction_seeds = seeds.len();
    if seeds.is_empty() {
        return chains;
    }
    let mut tr = Tracer::new(s, straddle, cam, cfg);
    let old = chains.len();
    tr.chains = chains;
    for id in 0..old {
        for i in 0..tr.chains[id].points.len() {
            tr.insert(id as u32, i as u32);
        }
    }
    let corrected: Vec<Option<DVec3>> = seeds
        .par_iter()
        .map(|&x| {
            // The corrector must stay on the seed's piece: one that slides across the crease
            // lands on the other piece's silhouette, or nowhere near this junction.
            tr.correct(x, tr.step_at(x)).filter(|&y| !straddle.straddles(y, x))
        })
        .collect();
    for c in corrected {
        match c {
            Some(x) => {
                stats.junction_chains +=
                    tr.trace_from_within(x, None, Reach::Points(0.5), Seeding::Fallback, stats).is_some() as usize
            }
            None => stats.seed_failures += 1,
        }
    }
    tr.retry_stuck(old, cfg.retries, stats);
    if tr.chains.len() > old {
        tr.link_from(old, stats);
    }
    tr.chains
}

/// Points of its own chain next to where a walk leaves from that it may pass close to.
const NEAR_OWN: usize = 4;

/// A seed's backward walk starts beside its forward walk once that has this many points
/// ([`Tracer::trace_from_within`]). Why not at once: a walk of a few points ends before the
/// other core has picked the backward one up, and waiting for that was slower than walking it
/// after (the peanut's and the pear's frames); a walk this long gives the other core time.
const BESIDE_AFTER: usize = 48;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_chains_skipped_whole_as_hidden_are_kept() {
        let p = |k: f64| DVec3::new(k, 0.0, 0.0);
        // Chain 0: all its seeds hidden -> kept at its first hidden seed's point (dealt first).
        // Chain 1: one seed traced -> not kept. Chain 2: hidden and failed -> kept.
        // Chain 3: failed only -> nothing to keep.
        let dealt = [(0, p(0.0)), (1, p(1.0)), (2, p(2.0)), (3, p(3.0)), (0, p(4.0)), (1, p(5.0)), (2, p(6.0))];
        let fates = [
            Fate::Hidden(p(10.0)),
            Fate::Hidden(p(11.0)),
            Fate::Failed,
            Fate::Failed,
            Fate::Hidden(p(14.0)),
            Fate::OnChain,
            Fate::Hidden(p(16.0)),
        ];
        assert_eq!(kept_hidden(4, &dealt, &fates), vec![p(10.0), p(16.0)]);
        // Nothing remembered, nothing noted: nothing kept.
        assert!(kept_hidden(4, &dealt, &[]).is_empty());
    }
}
