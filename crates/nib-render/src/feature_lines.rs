//! Feature lines at CSG junctions and abrupt blends: the dual tracking algorithm ([F05] §6,
//! Eqs. 17–19).
//!
//! A *straddling* test `t(a, b)` says whether two surface points lie on different smooth
//! pieces: by tree traversal (the CSG branch that wins differs, [`nib_field::Field::region`]) or
//! as a black box (the angle between the normals exceeds a threshold). Start pairs come from
//! particles that straddle before/after a relaxation step (the paper's seeds), for
//! completeness from neighbouring particles that straddle, and — for visible creases too small
//! for particles (a distant wheel's, a few pixels across) — from neighbouring rays of the
//! silhouette fallback scan that hit different pieces ([`FeatureConfig::image_seeds`]). On
//! the frames of a sequence the lines already traced are kept; one too coarse for the new view
//! is traced again from pairs beside its own points ([`trace_features_seeded`]'s `retrace`).
//!
//! Each pair is tightened by the Shrinkwrap-like bisection of §6.1 (midpoint, project, keep the
//! side it belongs to) until the two points are `δ` from the crease. Tracking then keeps one
//! point on each side:
//! - direction `D = ∇φ(x_left) × ∇φ(x_right)` (Eq. 17), oriented along the walk;
//! - the feature point `x_f` is where the two sides' tangent planes meet nearest the pair's
//!   midpoint (error `O(κδ²)`, ~1e-8 of the model size with the default δ);
//! - both side points are re-placed half a step from `x_f + s·D` along their own surface,
//!   perpendicular to D — this is the straddle corrector W (Eq. 18) together with the racetrack
//!   fix (both points stay in the plane through `x_f` perpendicular to D), projected back onto the
//!   surface as in Eq. 19 — then tightened by bisection to `δ` from the crease;
//! - crossing fix: if a side point lands on the wrong piece, the step is halved and retried.
//!
//! Traced feature points go into a fine grid, with the crease's mean normal, so no crease is
//! traced twice; a point counts as traced only on a crease facing the same way, so two creases
//! closer than a step (the front and back of a disc entering a ring) stay two lines. Chains
//! close into loops or end where the crease ends (a triple junction or a crease that fades
//! out); a walk that circles without closing at its start (caught by Brent's checkpoints) ends
//! as lost instead of running to the point cap. Not guaranteed: creases thinner than the
//! fallback grid that no two particles straddle are still missed.

use crate::camera::Camera;
use crate::silhouette::{Chain, End, Seeding};
use glam::DVec3;
use nib_field::Surface;
use rayon::prelude::*;

/// How straddling is decided.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum StraddleMode {
    /// The CSG branch that wins differs (exact for model trees; falls back to the angle test
    /// for fields that report no regions).
    #[default]
    Tree,
    /// The angle between the normals exceeds [`FeatureConfig::angle_deg`].
    BlackBox,
}

/// Feature-line settings.
#[derive(Clone, Copy, Debug)]
pub struct FeatureConfig {
    /// Trace feature lines at all.
    pub enabled: bool,
    /// Straddle test.
    pub mode: StraddleMode,
    /// Normal angle (degrees) for the black-box test.
    pub angle_deg: f64,
    /// Target step along the line, pixels.
    pub step_px: f64,
    /// Largest 3D step as a fraction of the model diagonal.
    pub max_step_frac: f64,
    /// Distance δ of the side points from the crease, as a fraction of the model diagonal.
    pub side_frac: f64,
    /// Point cap per chain.
    pub max_points: usize,
    /// Also start feature lines from neighbouring rays of the silhouette fallback scan that
    /// hit different smooth pieces ([`crate::silhouette::fallback_scan_with`]): visible
    /// creases too small for particles to straddle (the train's distant wheels) are then
    /// found. Needs the fallback scan (`fallback_px > 0`).
    pub image_seeds: bool,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        FeatureConfig {
            enabled: true,
            mode: StraddleMode::Tree,
            angle_deg: 30.0,
            step_px: 2.0,
            max_step_frac: 0.01,
            side_frac: 2e-4,
            max_points: 200_000,
            image_seeds: true,
        }
    }
}

/// Counts reported per frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct FeatureStats {
    /// Straddling pairs from particle positions before/after the last relaxation step.
    pub step_pairs: usize,
    /// Straddling pairs of neighbouring particles.
    pub neighbour_pairs: usize,
    /// Chains started from before/after pairs.
    pub step_chains: usize,
    /// Chains started from neighbour pairs.
    pub neighbour_chains: usize,
    /// Walks that lost the crease (ended open).
    pub lost: usize,
    /// Walks that hit the point cap.
    pub capped: usize,
    /// Chains carried over from an earlier frame (not traced again).
    pub known: usize,
    /// Straddling pairs of neighbouring fallback-scan rays ([`FeatureConfig::image_seeds`]).
    pub image_pairs: usize,
    /// Chains started from those pairs (visible creases the particles missed).
    pub image_chains: usize,
    /// Neighbour pairs rejected again from the frame before without tightening ([`PairMemo`]).
    pub memo_rejected: usize,
    /// Start pairs beside the points of lines traced again ([`trace_features_seeded`]'s
    /// `retrace`: earlier frames' lines too coarse for this view).
    pub retrace_pairs: usize,
    /// Chains traced from those pairs.
    pub retrace_chains: usize,
}

/// A point's smooth-piece identity for the straddling test ([`Straddle::key`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PieceKey {
    /// The CSG/blend region (tree traversal).
    Region(u64),
    /// The unit normal (black box).
    Normal(DVec3),
}

/// The surface point on the line `p + t·dir`, `|t| ≤ range`, nearest to `p`: a sign change of
/// `φ` found by sampling outwards from `t = 0`, then refined to `tol` in `t`
/// ([`crate::raycast::refine_sign_change`]). Unlike Newton's method this never ping-pongs
/// between the two pieces of a sharp crease, whose gradients disagree.
pub fn project_along(s: &Surface, p: DVec3, dir: DVec3, range: f64, tol: f64) -> Option<DVec3> {
    let f0 = s.phi(p);
    if f0 == 0.0 {
        return Some(p);
    }
    let n = 16;
    let mut prev = (0.0, f0, 0.0, f0);
    for k in 1..=n {
        let t = range * k as f64 / n as f64;
        let (fp, fm) = (s.phi(p + dir * t), s.phi(p - dir * t));
        for (t0, f0, t1, f1) in [(prev.0, prev.1, t, fp), (-prev.2, prev.3, -t, fm)] {
            if (f0 < 0.0) != (f1 < 0.0) {
                let t = crate::raycast::refine_sign_change(s, p, dir, (t0, f0), (t1, f1), tol);
                return Some(p + dir * t);
            }
        }
        prev = (t, fp, t, fm);
    }
    None
}

/// The straddling function `t(a, b)` of [F05] §6.
#[derive(Clone, Copy)]
pub struct Straddle<'a> {
    s: &'a Surface<'a>,
    tree: bool,
    cos_thr: f64,
}

impl<'a> Straddle<'a> {
    /// A straddle test on a surface.
    pub fn new(s: &'a Surface<'a>, mode: StraddleMode, angle_deg: f64) -> Straddle<'a> {
        // Tree mode needs a field that reports regions; others get the angle test.
        let tree = mode == StraddleMode::Tree && s.has_regions();
        Straddle { s, tree, cos_thr: angle_deg.to_radians().cos() }
    }

    fn normal(&self, x: DVec3) -> DVec3 {
        self.s.normal(x).unwrap_or(DVec3::ZERO)
    }

    /// True when `a` and `b` lie on different smooth pieces.
    pub fn straddles(&self, a: DVec3, b: DVec3) -> bool {
        if self.tree {
            self.s.region(a) != self.s.region(b)
        } else {
            self.normal(a).dot(self.normal(b)) < self.cos_thr
        }
    }

    /// What [`Straddle::straddles`] compares of a point (its region, or its normal), so that a
    /// point tested against many neighbours is evaluated once.
    pub fn key(&self, p: DVec3) -> PieceKey {
        if self.tree {
            PieceKey::Region(self.s.region(p))
        } else {
            PieceKey::Normal(self.normal(p))
        }
    }

    /// [`Straddle::key`] at `p` with the jet there ([`Surface::local`]), from one evaluation
    /// where the field gives both ([`nib_field::Field::jet_region`]); the same bits as asking
    /// each.
    pub fn key_local(&self, p: DVec3) -> (nib_field::Local, PieceKey) {
        if self.tree {
            let (l, r) = self.s.local_region(p);
            (l, PieceKey::Region(r))
        } else {
            let l = self.s.local(p);
            (l, PieceKey::Normal(nib_field::unit_normal(l.grad).unwrap_or(DVec3::ZERO)))
        }
    }

    /// [`Straddle::key`] at `p` with `φ` and `∇φ` there ([`Surface::grad_local`]), from one
    /// evaluation where the field gives both; the same bits as asking each.
    pub fn key_grad(&self, p: DVec3) -> ((f64, DVec3), PieceKey) {
        if self.tree {
            let (g, r) = self.s.grad_local_region(p);
            (g, PieceKey::Region(r))
        } else {
            let g = self.s.grad_local(p);
            (g, PieceKey::Normal(nib_field::unit_normal(g.1).unwrap_or(DVec3::ZERO)))
        }
    }

    /// [`Straddle::straddles`] from two points' keys (the same answer).
    pub fn keys_straddle(&self, a: PieceKey, b: PieceKey) -> bool {
        match (a, b) {
            (PieceKey::Region(a), PieceKey::Region(b)) => a != b,
            (PieceKey::Normal(a), PieceKey::Normal(b)) => a.dot(b) < self.cos_thr,
            _ => true,
        }
    }

    /// True when `m` is on the same piece as `a` (rather than `b`).
    pub fn on_side_of(&self, m: DVec3, a: DVec3, b: DVec3) -> bool {
        if self.tree {
            let r = self.s.region(m);
            r == self.s.region(a) || r != self.s.region(b)
        } else {
            let n = self.normal(m);
            n.dot(self.normal(a)) >= n.dot(self.normal(b))
        }
    }

    /// [`Straddle::on_side_of`] from the three points' keys (the same answer).
    pub fn side_of_keys(&self, m: PieceKey, a: PieceKey, b: PieceKey) -> bool {
        match (m, a, b) {
            (PieceKey::Region(r), PieceKey::Region(ra), PieceKey::Region(rb)) => r == ra || r != rb,
            (PieceKey::Normal(n), PieceKey::Normal(n0), PieceKey::Normal(n1)) => n.dot(n0) >= n.dot(n1),
            _ => true,
        }
    }

    /// Shrinkwrap-like bisection ([F05] §6.1): tighten a straddling pair `(a, b)` until the
    /// points are closer than `tol`, keeping each on its own piece. Returns the tightened pair.
    ///
    /// Each step moves one point, so the other's normal, and the two start points' keys for the
    /// side test, are kept from step to step instead of evaluated again (the same values: a
    /// pair that does not converge runs all `iters` steps, and on the train most of a frame's
    /// tightened pairs do).
    pub fn tighten(&self, a: DVec3, b: DVec3, tol: f64, iters: usize) -> (DVec3, DVec3) {
        self.tighten_keyed(a, b, (self.key(a), self.key(b)), tol, iters)
    }

    /// [`Straddle::tighten`] given the pair's keys (a caller that has them saves two
    /// evaluations).
    pub fn tighten_keyed(
        &self,
        mut a: DVec3,
        mut b: DVec3,
        (ka, kb): (PieceKey, PieceKey),
        tol: f64,
        iters: usize,
    ) -> (DVec3, DVec3) {
        let diag = self.s.bounds().diagonal();
        let (mut na, mut nb) = (self.normal(a), self.normal(b));
        for _ in 0..iters {
            if (a - b).length() < tol {
                break;
            }
            let l = (a - b).length();
            let n = (na + nb).normalize_or(na);
            // The midpoint onto the surface to a thousandth of the pair's final distance (or to
            // 1e-9 of the search range where that is finer): the bisection only needs it far
            // inside the bracket it halves, and `crease_point` takes the pair's residuals into
            // account. To 1e-9 of the range at every step, these refinements were two fifths
            // of the train's feature-line work.
            let range = 2.0 * l + 1e-9 * diag;
            let Some(m) = project_along(self.s, 0.5 * (a + b), n, range, (1e-3 * tol).max(1e-9 * range)) else {
                break;
            };
            // `on_side_of(m, a0, b0)` from the start points' keys.
            let km = self.key(m);
            let on_a = self.side_of_keys(km, ka, kb);
            let nm = match km {
                PieceKey::Normal(n) => n,
                PieceKey::Region(_) => self.normal(m),
            };
            if on_a {
                (a, na) = (m, nm);
            } else {
                (b, nb) = (m, nm);
            }
        }
        (a, b)
    }

    /// The crease point nearest the pair's midpoint: where the tangent planes at `a` and `b`
    /// meet. `None` when the planes are (nearly) parallel.
    pub fn crease_point(&self, a: DVec3, b: DVec3) -> Option<DVec3> {
        let ((pa, ga), (pb, gb)) = (self.s.grad_local(a), self.s.grad_local(b));
        let m = 0.5 * (a + b);
        let (a11, a12, a22) = (ga.dot(ga), ga.dot(gb), gb.dot(gb));
        let det = a11 * a22 - a12 * a12;
        if !(det > 1e-6 * a11 * a22) {
            return None;
        }
        let r1 = -pa - ga.dot(m - a);
        let r2 = -pb - gb.dot(m - b);
        let l1 = (r1 * a22 - r2 * a12) / det;
        let l2 = (r2 * a11 - r1 * a12) / det;
        Some(m + ga * l1 + gb * l2)
    }
}

struct Tracker<'a> {
    s: &'a Surface<'a>,
    /// The camera's basis, computed once for the steps.
    frame: crate::camera::CameraFrame,
    st: Straddle<'a>,
    cfg: &'a FeatureConfig,
    diag: f64,
    delta: f64,
    /// Traced points with the crease's mean normal there ([`Tracker::bisector`]; zero when
    /// unknown, for lines carried over from earlier frames).
    grid: crate::particles::CellGrid<(DVec3, DVec3)>,
}

impl Tracker<'_> {
    fn step_at(&self, x: DVec3) -> f64 {
        self.frame.trace_step(x, self.cfg.step_px).clamp(1e-6 * self.diag, self.cfg.max_step_frac * self.diag)
    }
    /// Whether a traced point lies within `r` of `x` on a crease facing the same way (mean
    /// normals `nrm` less than 90° apart; a zero normal matches any). The facing test keeps two
    /// creases closer than a step apart — the front and back of a distant wheel's disc entering
    /// its ring, 1.5 px apart — from passing for one line.
    fn near(&self, x: DVec3, r: f64, nrm: DVec3) -> bool {
        self.any_cell_within(x, r, |v| v.iter().any(|(p, n)| (*p - x).length() < r && !(n.dot(nrm) < 0.0)))
    }

    /// Whether `visit` holds for a grid cell that can hold a traced point within `r` of `x`
    /// ([`crate::particles::CellGrid::any_within`]).
    fn any_cell_within(&self, x: DVec3, r: f64, visit: impl FnMut(&[(DVec3, DVec3)]) -> bool) -> bool {
        self.grid.any_within(x, r, visit)
    }
    /// [`Tracker::near`] for the segment `pq` of a start pair: whether a traced point facing
    /// the same way lies within `r` of the segment.
    ///
    /// Why the segment: a known crease the pair straddles crosses it, so its points come within
    /// half a step of it, while a second crease a few pixels off the segment does not. The test
    /// on the pair's midpoint needed a reach of two steps to catch the first case, and with it
    /// took a wheel's disc-to-ring crease, 3 px from the axle's crease at the hub, for that one:
    /// the ring crease was never traced (train orbit frame 1, 98.3 % recall).
    fn near_segment(&self, p: DVec3, q: DVec3, r: f64, nrm: DVec3) -> bool {
        let m = 0.5 * (p + q);
        let reach_len = 0.5 * (q - p).length() + r;
        let dist = |x: DVec3| crate::particles::segment_distance(x, p, q);
        self.any_cell_within(m, reach_len, |v| v.iter().any(|(x, n)| dist(*x) < r && !(n.dot(nrm) < 0.0)))
    }

    fn insert_all(&mut self, pts: &[DVec3], norms: Option<&[DVec3]>) {
        for (i, &p) in pts.iter().enumerate() {
            let n = norms.map_or(DVec3::ZERO, |n| n[i]);
            self.grid.insert(p, (p, n));
        }
    }

    /// The crease's mean normal at a straddling pair: the sum of the two sides' unit normals.
    fn bisector(&self, a: DVec3, b: DVec3) -> DVec3 {
        let n = |x: DVec3| self.s.normal(x).unwrap_or(DVec3::ZERO);
        (n(a) + n(b)).normalize_or_zero()
    }

    /// Re-place a side point: `δ` from `xf` along its own surface, perpendicular to `d`,
    /// on the side of `old`, on the piece `on_piece` accepts.
    ///
    /// The side is first taken from where `old` lies relative to `xf`. That guess is noise when
    /// the crease point lies almost on `old` (the tangent-plane crease point need not be midway
    /// between the pair: on the train's boiler it was 1e-4 from one side point and δ from the
    /// other), and the point then lands under the other piece, inside the solid, and the walk
    /// lost the crease. So when the guessed side is not on the right piece the other side is
    /// tried.
    ///
    /// `n` is the unit normal at `old`; the piece test is [`Straddle::on_side_of`] against the
    /// pair with keys `keys` (`want_a`: on the first's piece), and the point's key is returned
    /// with it, so that a walk step evaluates each point's piece once.
    fn side_point(
        &self,
        (xf, d): (DVec3, DVec3),
        (old, n): (DVec3, DVec3),
        dist: f64,
        want_a: bool,
        (ka, kb): (PieceKey, PieceKey),
    ) -> (DVec3, PieceKey) {
        let mut u = n.cross(d).normalize_or_zero();
        if u.dot(old - xf) < 0.0 {
            u = -u;
        }
        let place = |u: DVec3| {
            let p = xf + u * dist;
            let p = project_along(self.s, p, n, 2.0 * dist, 1e-9 * (2.0 * dist)).unwrap_or(p);
            let k = self.st.key(p);
            (p, k, self.st.side_of_keys(k, ka, kb) == want_a)
        };
        let (p, kp, ok) = place(u);
        if ok {
            return (p, kp);
        }
        let (q, kq, ok) = place(-u);
        if ok {
            (q, kq)
        } else {
            (p, kp)
        }
    }

    /// Walk along the crease from the tightened pair in direction sign `dir`.
    fn walk(
        &self,
        mut a: DVec3,
        mut b: DVec3,
        xf0: DVec3,
        dir: f64,
        start: DVec3,
        stats: &mut FeatureStats,
    ) -> (Vec<DVec3>, Vec<DVec3>, End) {
        let mut pts = vec![];
        let mut norms = vec![];
        let mut xf = xf0;
        let mut prev_d: Option<DVec3> = None;
        let mut travelled = 0.0;
        let bounds = self.s.bounds().expand(0.01 * self.diag);
        let (mut check, mut next_check) = ((xf0, 0usize), 1usize);
        for _ in 0..self.cfg.max_points {
            let (ga, gb) = (self.s.grad_local(a).1, self.s.grad_local(b).1);
            // Each side's normal and piece, once a step (the side points' tests use them).
            // (`Surface::normal`'s arithmetic, so the same bits as evaluating it again.)
            let unit = |g: DVec3| {
                let l = g.length();
                if l > 1e-300 && l.is_finite() {
                    g / l
                } else {
                    DVec3::Z
                }
            };
            let (na, nb) = (unit(ga), unit(gb));
            let keys = (self.st.key(a), self.st.key(b));
            let mut d = ga.cross(gb).normalize_or_zero();
            if d == DVec3::ZERO {
                return (pts, norms, End::Stuck);
            }
            d *= match prev_d {
                Some(p) if d.dot(p) < 0.0 => -1.0,
                Some(_) => 1.0,
                None => dir,
            };
            let mut s = self.step_at(xf);
            let mut next = None;
            for _ in 0..6 {
                // Side points half a step from the predicted crease point (robust against the
                // predictor's error), checked, then tightened to δ for an accurate crease point.
                let target = xf + d * s;
                let wide = (0.5 * s).max(2.0 * self.delta);
                let (a2, ka2) = self.side_point((target, d), (a, na), wide, true, keys);
                let (b2, kb2) = self.side_point((target, d), (b, nb), wide, false, keys);
                if self.st.keys_straddle(ka2, kb2)
                    && self.st.side_of_keys(ka2, keys.0, keys.1)
                    && !self.st.side_of_keys(kb2, keys.0, keys.1)
                {
                    let (a3, b3) = self.st.tighten_keyed(a2, b2, (ka2, kb2), 2.0 * self.delta, 24);
                    if let Some(x2) = self.st.crease_point(a3, b3) {
                        let chord = x2 - xf;
                        if chord.dot(d) > 0.25 * s && chord.length() < 2.0 * s {
                            next = Some((a3, b3, x2));
                            break;
                        }
                    }
                }
                s *= 0.5;
            }
            let Some((a2, b2, x2)) = next else {
                stats.lost += 1;
                return (pts, norms, End::Stuck);
            };
            if !bounds.contains(x2) {
                return (pts, norms, End::Bounds);
            }
            let step = (x2 - xf).length();
            // A walk that comes back onto an earlier point of its own without closing at its
            // start is circling: on the train's wheels a walk hopped between the two creases
            // where a disc enters a ring and ran to the point cap (200K points, a minute). As
            // in the silhouette walk, Brent's checkpoints at powers of two catch a revisit
            // within about one lap at O(1) cost per step.
            if pts.len() > check.1 + 2 && (x2 - check.0).length() < 0.5 * step {
                stats.lost += 1;
                return (pts, norms, End::Stuck);
            }
            if pts.len() == next_check {
                check = (x2, pts.len());
                next_check *= 2;
            }
            travelled += step;
            let to_start = start - x2;
            if travelled > 4.0 * step && to_start.length() < 1.5 * step && to_start.dot(x2 - xf) > 0.0 {
                // Keep the last point unless it nearly is the start: dropping it left a closing
                // chord of up to 2.5 steps, which on a wheel crease 10 steps round cut 40°
                // inside the circle.
                if to_start.length() > 0.5 * step {
                    pts.push(x2);
                    norms.push(self.bisector(a2, b2));
                }
                return (pts, norms, End::Loop);
            }
            let nrm = self.bisector(a2, b2);
            if self.near(x2, 0.75 * step, nrm) {
                return (pts, norms, End::Joined);
            }
            prev_d = Some(d);
            pts.push(x2);
            norms.push(nrm);
            (a, b, xf) = (a2, b2, x2);
        }
        stats.capped += 1;
        (pts, norms, End::Cap)
    }

    fn trace_pair(&mut self, p: DVec3, q: DVec3, seeding: Seeding, stats: &mut FeatureStats) -> Option<Chain> {
        // Quick rejection before tightening, on creases facing the pair's way.
        let pq = self.bisector(p, q);
        if self.near_segment(p, q, 0.75 * self.step_at(p), pq) {
            return None;
        }
        let (a, b) = self.st.tighten(p, q, 2.0 * self.delta, 60);
        if (a - b).length() > 4.0 * self.delta {
            return None;
        }
        let xf = self.st.crease_point(a, b)?;
        let nf = self.bisector(a, b);
        // A re-found known crease puts `xf` within half a step of its polyline; 1.5 steps
        // (3 px) leaves a crease 3 px beside another its own line, where two steps did not
        // (tests/concentric_creases.rs), and one step re-traced a distant car's wheel creases
        // beside their own lines, costing its contours (tests/far_car.rs).
        if self.near(xf, 1.5 * self.step_at(xf), nf) {
            return None;
        }
        let (fwd, nfwd, end_f) = self.walk(a, b, xf, 1.0, xf, stats);
        let mut chain = Chain { points: vec![xf], closed: end_f == End::Loop, ends: [End::Loop; 2], seeding };
        let mut norms = vec![nf];
        chain.points.extend(fwd);
        norms.extend(nfwd);
        chain.ends[1] = end_f;
        if !chain.closed {
            let last = *chain.points.last().unwrap();
            let (bwd, nbwd, end_b) = self.walk(a, b, xf, -1.0, last, stats);
            let mut pts: Vec<DVec3> = bwd.into_iter().rev().collect();
            pts.append(&mut chain.points);
            chain.points = pts;
            let mut ns: Vec<DVec3> = nbwd.into_iter().rev().collect();
            ns.append(&mut norms);
            norms = ns;
            chain.ends[0] = end_b;
            chain.closed = end_b == End::Loop;
        }
        self.insert_all(&chain.points, Some(&norms));
        Some(chain)
    }
}

/// A line traced again ([`trace_features_seeded`]'s `retrace`) gets a start pair at every this
/// many of its points: its first pair finds it all unless the walk from there is lost, and the
/// others cost a grid lookup each once it is traced.
pub const RETRACE_STRIDE: usize = 8;

/// How far beside a line traced again its start pairs are placed, in pixels: well inside the
/// pieces' sides on a wheel's creases 3 px apart, and tightened to δ before the walk.
pub const RETRACE_SIDE_PX: f64 = 0.5;

/// Two surface points beside point `i` of the crease `line`, `r` off it on either side, one on
/// each smooth piece: the start pair of a walk along that crease, or the side points of
/// [`crate::silhouette::junction_seeds`]. `None` where they do not straddle.
///
/// They go out across the line (normal × the line's direction) and back onto the surface along
/// the normal of the piece the normal was taken on: a point off the other piece meets that
/// piece within `r / tan(dihedral)` (3.5 r on a wheel's 74° valley), so the search reaches 8 r.
pub fn side_pair(s: &Surface, st: &Straddle, line: &Chain, i: usize, r: f64) -> Option<(DVec3, DVec3)> {
    let (pts, n) = (&line.points, line.points.len());
    if n < 2 || i >= n {
        return None;
    }
    let (ip, inx) = match (line.closed, i) {
        (true, _) => ((i + n - 1) % n, (i + 1) % n),
        (false, 0) => (0, 1),
        (false, _) if i == n - 1 => (n - 2, n - 1),
        _ => (i - 1, i + 1),
    };
    let x = pts[i];
    let d = (pts[inx] - pts[ip]).normalize_or_zero();
    let nrm = s.normal(x)?;
    let u = nrm.cross(d).normalize_or_zero();
    if u == DVec3::ZERO {
        return None;
    }
    let place = |sg: f64| surface_near(s, x + u * (sg * r), nrm, 8.0 * r);
    let (a, b) = (place(1.0)?, place(-1.0)?);
    st.straddles(a, b).then_some((a, b))
}

/// The surface point on `p + t·dir`, `|t| ≤ range`, nearest to `p`: like
/// [`crate::feature_lines::project_along`] but with 8 samples a side, refined to a thousandth
/// of `range`, since a side point only has to be on the right piece, a fraction of a pixel off
/// the crease (this runs at every feature-line point of every view). The refinement is
/// [`crate::raycast::refine_sign_change`]'s regula falsi, a handful of values where halving
/// the bracket to that width took 11: on the train's orbit, placing side points had been about
/// 5 % of the sampled time.
pub(crate) fn surface_near(s: &Surface, p: DVec3, dir: DVec3, range: f64) -> Option<DVec3> {
    let f0 = s.phi(p);
    if f0 == 0.0 {
        return Some(p);
    }
    let mut prev = (0.0, f0, f0);
    for k in 1..=8 {
        let t = range * k as f64 / 8.0;
        let (fp, fm) = (s.phi(p + dir * t), s.phi(p - dir * t));
        for (t0, f0, t1, f1) in [(prev.0, prev.1, t, fp), (-prev.0, prev.2, -t, fm)] {
            if (f0 < 0.0) != (f1 < 0.0) {
                let t = crate::raycast::refine_sign_change(s, p, dir, (t0, f0), (t1, f1), 1e-3 * range);
                return Some(p + dir * t);
            }
        }
        prev = (t, fp, fm);
    }
    None
}

/// Neighbour pairs of particles (by index) that a frame tightened and rejected, with the
/// positions they had then, for [`trace_features_seeded`] on the next frame of a sequence. Only
/// valid with the same known lines (cleared whenever they are); lookups only, so its hashing
/// order never shows.
#[derive(Clone, Debug, Default)]
pub struct PairMemo {
    rejected: std::collections::HashMap<(u32, u32), (DVec3, DVec3)>,
    /// The particles' pieces and neighbour pairs of the frame before ([`NeighbourPairs`]).
    pairs: NeighbourPairs,
}

/// Each particle's piece and its nearest straddling neighbour of higher index, with the
/// positions they were found at. Both depend on nothing but the particles' positions (the
/// straddle test and the radius are the scene's), so on the next frame only the particles that
/// moved, and those within the radius of where a mover was or is, are looked at again: at rest
/// ([`crate::particles::ParticleConfig::still`]) the goblet's 3000 particles cost a millisecond
/// a frame to pair afresh, most of its feature stage.
#[derive(Clone, Debug, Default)]
struct NeighbourPairs {
    at: Vec<DVec3>,
    keys: Vec<PieceKey>,
    best: Vec<Option<u32>>,
}

impl NeighbourPairs {
    /// Bring the keys and pairs up to date for `particles`, then list the pairs.
    fn update(&mut self, st: &Straddle, particles: &[DVec3], radius: f64) -> Vec<(usize, usize)> {
        let n = particles.len();
        let grid = || crate::particles::Grid::new(particles, radius);
        let best_of = |grid: &crate::particles::Grid, keys: &[PieceKey], i: usize| {
            let x = particles[i];
            let mut best: Option<(usize, f64)> = None;
            grid.for_neighbours(x, |j| {
                if j > i {
                    let d = (particles[j] - x).length();
                    if d < radius && best.is_none_or(|(_, bd)| d < bd) && st.keys_straddle(keys[i], keys[j]) {
                        best = Some((j, d));
                    }
                }
            });
            best.map(|(j, _)| j as u32)
        };
        if self.at.len() != n {
            self.keys = particles.par_iter().map(|&x| st.key(x)).collect();
            let g = grid();
            self.best = (0..n).into_par_iter().map(|i| best_of(&g, &self.keys, i)).collect();
            self.at = particles.to_vec();
        } else {
            let moved: Vec<usize> = (0..n).filter(|&i| self.at[i] != particles[i]).collect();
            if !moved.is_empty() {
                let fresh: Vec<PieceKey> = moved.par_iter().map(|&i| st.key(particles[i])).collect();
                for (&i, k) in moved.iter().zip(fresh) {
                    self.keys[i] = k;
                }
                let g = grid();
                let look =
                    crate::particles::near_moves(&g, n, radius, moved.iter().map(|&j| (j, self.at[j], particles[j])));
                let again: Vec<usize> = (0..n).filter(|&i| look[i]).collect();
                let found: Vec<Option<u32>> = again.par_iter().map(|&i| best_of(&g, &self.keys, i)).collect();
                for (&i, b) in again.iter().zip(found) {
                    self.best[i] = b;
                }
                for &i in &moved {
                    self.at[i] = particles[i];
                }
            }
        }
        self.best.iter().enumerate().filter_map(|(i, b)| b.map(|j| (i, j as usize))).collect()
    }
}

/// Each particle's nearest straddling neighbour of higher index within `radius`, as pairs of
/// indices in increasing order of the first ([`trace_features_seeded`]'s neighbour pairs).
pub fn neighbour_pairs(st: &Straddle, particles: &[DVec3], radius: f64) -> Vec<(usize, usize)> {
    NeighbourPairs::default().update(st, particles, radius)
}

impl PairMemo {
    /// [`neighbour_pairs`], from those of the frame before where the particles stayed.
    pub fn neighbour_pairs(&mut self, st: &Straddle, particles: &[DVec3], radius: f64) -> Vec<(usize, usize)> {
        self.pairs.update(st, particles, radius)
    }

    /// Forget the rejections of pairs that came within `r(x)` of a point `x` of `pts` (the
    /// points of lines no longer known): such a pair may have been rejected for lying on one of
    /// them, and must be tested again to find its crease. The others stand.
    pub fn forget_near(&mut self, pts: &[DVec3], r: impl Fn(DVec3) -> f64) {
        if pts.is_empty() || self.rejected.is_empty() {
            return;
        }
        let rs: Vec<f64> = pts.iter().map(|&x| r(x)).collect();
        let half = self.rejected.values().map(|(p, q)| 0.5 * p.distance(*q)).fold(0.0, f64::max);
        // Cells at least as wide as any reach plus half a pair, so a pair's midpoint sees every
        // point that reaches its segment in the 27 cells around its own.
        let h = rs.iter().copied().fold(0.0, f64::max) + half;
        if !(h > 0.0 && h.is_finite()) {
            self.rejected.clear();
            return;
        }
        let key = |x: DVec3| crate::cells::key3(x, h);
        let mut grid: crate::particles::CellMap<(i64, i64, i64), Vec<usize>> = Default::default();
        for (i, &x) in pts.iter().enumerate() {
            grid.entry(key(x)).or_default().push(i);
        }
        let seg_dist = crate::particles::segment_distance;
        self.rejected.retain(|_, &mut (p, q)| {
            let (kx, ky, kz) = key(0.5 * (p + q));
            !(-1..=1).any(|dx| {
                (-1..=1).any(|dy| {
                    (-1..=1).any(|dz| {
                        grid.get(&(kx + dx, ky + dy, kz + dz))
                            .is_some_and(|v| v.iter().any(|&i| seg_dist(pts[i], p, q) < rs[i]))
                    })
                })
            })
        });
    }

    /// How far (in tracing steps) both particles of a rejected pair may have moved since it
    /// was tested for the rejection to stand: one step (2 px by default). Relaxation moves
    /// most particles between a quarter step and a step per frame: on the train's orbit a
    /// quarter step let 330 of its 1,140 neighbour pairs stand, one step 800, and its feature
    /// stage took 83 ms a frame instead of 120 with every orbit frame's recall as before. The
    /// positions kept are those of the test, so a pair drifting away is tested again.
    pub const REACH: f64 = 1.0;
}

/// Trace all feature lines. `prev` holds the particle positions before the last relaxation
/// step (same indices as `particles`), if there was one.
pub fn trace_features(
    s: &Surface,
    cam: &Camera,
    cfg: &FeatureConfig,
    particles: &[DVec3],
    prev: Option<&[DVec3]>,
    radius: f64,
) -> (Vec<Chain>, FeatureStats) {
    trace_features_with(s, cam, cfg, particles, prev, radius, &[])
}

/// [`trace_features`] given feature lines already traced (on an earlier frame: a crease of the
/// model does not depend on the view). They are kept, first, and mark the fine grid, so a start
/// pair on one of them is rejected before any tracing; only lines not yet known are traced.
pub fn trace_features_with(
    s: &Surface,
    cam: &Camera,
    cfg: &FeatureConfig,
    particles: &[DVec3],
    prev: Option<&[DVec3]>,
    radius: f64,
    known: &[Chain],
) -> (Vec<Chain>, FeatureStats) {
    trace_features_seeded(s, cam, cfg, particles, prev, radius, known, &[], &[], None)
}

/// [`trace_features_with`] with further start pairs, traced after the particles' ones: the
/// fallback scan's straddling neighbour rays ([`crate::silhouette::fallback_scan_with`]), two
/// surface points on different pieces a few pixels apart. Each is tightened and traced like a
/// particle pair, and skipped when a traced line already passes there.
///
/// `retrace` holds lines of earlier frames that are not kept (too coarse for this view, see
/// `fits_view` in the renderer): they are traced again, first, from pairs beside every
/// [`RETRACE_STRIDE`]-th of their own points ([`side_pair`], [`RETRACE_SIDE_PX`] off the line).
/// Why: left to the particles and the scan, a small crease — the loop where a distant wheel's
/// disc enters its ring, a dozen pixels across — that no two particles straddle vanished from
/// the train's orbit for the three frames until the scan's stripe came by (frame recall
/// 98.0–98.8 %), although the frame before had its every point.
#[allow(clippy::too_many_arguments)]
pub fn trace_features_seeded(
    s: &Surface,
    cam: &Camera,
    cfg: &FeatureConfig,
    particles: &[DVec3],
    prev: Option<&[DVec3]>,
    radius: f64,
    known: &[Chain],
    retrace: &[Chain],
    image_pairs: &[(DVec3, DVec3)],
    memo: Option<&mut PairMemo>,
) -> (Vec<Chain>, FeatureStats) {
    let mut stats = FeatureStats::default();
    if !cfg.enabled || particles.is_empty() {
        return (vec![], stats);
    }
    if cfg.mode == StraddleMode::Tree && s.has_regions() && !s.has_creases() {
        return (vec![], stats); // a smooth model (e.g. a pure blend) has no feature lines
    }
    let st = Straddle::new(s, cfg.mode, cfg.angle_deg);
    let diag = s.bounds().diagonal();
    let nominal = (cfg.step_px * cam.world_per_px(s.bounds().center())).min(cfg.max_step_frac * diag);
    let mut tr = Tracker {
        s,
        frame: cam.frame(),
        st,
        cfg,
        diag,
        delta: cfg.side_frac * diag,
        grid: crate::particles::CellGrid::new(2.0 * nominal),
    };
    for c in known {
        tr.insert_all(&c.points, None);
    }
    // Each particle's piece and nearest straddling neighbour: kept from the frame before for the
    // particles that stayed, where there is a memo.
    let mut fresh = NeighbourPairs::default();
    let mut memo = memo;
    let pairs = match memo.as_deref_mut() {
        Some(m) => &mut m.pairs,
        None => &mut fresh,
    };
    let neighbour_pairs = pairs.update(&st, particles, radius);
    let keys = &pairs.keys;
    // Before/after pairs (the paper's seeds).
    let step_pairs: Vec<(DVec3, DVec3)> = match prev {
        Some(prev) if prev.len() == particles.len() => (0..particles.len())
            .into_par_iter()
            .filter(|&i| (prev[i] - particles[i]).length() > 0.0 && st.keys_straddle(st.key(prev[i]), keys[i]))
            .map(|i| (prev[i], particles[i]))
            .collect(),
        _ => vec![],
    };
    stats.step_pairs = step_pairs.len();
    // Neighbour pairs (completeness): each particle with its nearest straddling neighbour.
    stats.neighbour_pairs = neighbour_pairs.len();
    let mut chains = known.to_vec();
    stats.known = known.len();
    let retrace_pairs: Vec<(DVec3, DVec3)> = retrace
        .par_iter()
        .flat_map_iter(|c| {
            let side = |i: usize| side_pair(s, &tr.st, c, i, RETRACE_SIDE_PX * tr.frame.world_per_px(c.points[i]));
            (0..c.points.len()).step_by(RETRACE_STRIDE).filter_map(side).collect::<Vec<_>>()
        })
        .collect();
    stats.retrace_pairs = retrace_pairs.len();
    for (p, q) in retrace_pairs {
        if let Some(c) = tr.trace_pair(p, q, Seeding::Carried, &mut stats) {
            stats.retrace_chains += 1;
            chains.push(c);
        }
    }
    for (p, q) in step_pairs {
        if let Some(c) = tr.trace_pair(p, q, Seeding::Particle, &mut stats) {
            stats.step_chains += 1;
            chains.push(c);
        }
    }
    // A pair rejected on an earlier frame whose particles have since moved less than
    // `PairMemo::REACH` of a step each is rejected again without tightening: what it would
    // find is the crease it found there, or none.
    let reach = PairMemo::REACH * nominal;
    let old = memo.as_ref().map(|m| &m.rejected);
    let mut rejected = std::collections::HashMap::new();
    for (i, j) in neighbour_pairs {
        let (p, q) = (particles[i], particles[j]);
        let key = (i as u32, j as u32);
        if let Some(&(p0, q0)) = old.and_then(|m| m.get(&key)) {
            if p.distance(p0) <= reach && q.distance(q0) <= reach {
                stats.memo_rejected += 1;
                rejected.insert(key, (p0, q0));
                continue;
            }
        }
        match tr.trace_pair(p, q, Seeding::Fallback, &mut stats) {
            Some(c) => {
                stats.neighbour_chains += 1;
                chains.push(c);
            }
            None => {
                rejected.insert(key, (p, q));
            }
        }
    }
    if let Some(m) = memo {
        m.rejected = rejected;
    }
    stats.image_pairs = image_pairs.len();
    for &(p, q) in image_pairs {
        if let Some(c) = tr.trace_pair(p, q, Seeding::Fallback, &mut stats) {
            stats.image_chains += 1;
            chains.push(c);
        }
    }
    (chains, stats)
}
