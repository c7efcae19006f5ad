//! The nib pen-and-ink pipeline for implicit surfaces ([F05], [FT] Ch. 4).
//!
//! ```text
//! Field ──► particles (§4) ──► silhouette seeds + fallback ──► trace (§5) ──► link
//!                 ▲ persist across frames          feature lines (§6) ◄───────┤
//!                 └────────────── relax each frame ◄──────────────────────────┤
//!                                                   visibility (§9.2) ◄───────┘
//!                                                        │
//!                                              stylize (§8) ──► Drawing ──► writers
//! ```
//!
//! [`render`] is the whole pipeline for one view; [`Renderer`] keeps the particles between
//! frames of an animation. The pipeline sees the model only through [`nib_field::Field`].
#![warn(missing_docs)]
// `!(x > eps)` is deliberate throughout: unlike `x <= eps` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod camera;
pub mod cells;
pub mod drawing;
pub mod feature_lines;
pub mod hidden_stretches;
pub mod interior;
pub mod overdraw;
pub mod particles;
pub mod raycast;
pub mod reference;
pub mod silhouette;
pub mod stylize;
pub mod surfels;
pub mod visibility;

pub use camera::{Camera, Projection};
pub use drawing::{Drawing, Stroke, StrokeClass};

use glam::{DVec2, DVec3};
use nib_field::{Field, Surface};
use particles::{ParticleConfig, Particles};
use raycast::MarchConfig;
use rayon::prelude::*;
use serde::Serialize;
use silhouette::{SilhouetteConfig, SilhouetteStats};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;
use stylize::{StrokeStyle, WidthMode};
use visibility::VisibilityConfig;

/// A point light ([F05] Eq. 20).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Position.
    pub position: DVec3,
    /// Intensity in `[0, 1]`.
    pub intensity: f64,
}

/// What to draw and how: every knob of the pipeline, with the papers' defaults.
#[derive(Clone, Copy, Debug, Default)]
pub struct RenderConfig {
    /// Particles ([F05] §4).
    pub particles: ParticleConfig,
    /// Silhouette tracing ([F05] §5).
    pub silhouette: SilhouetteConfig,
    /// Feature lines ([F05] §6).
    pub features: feature_lines::FeatureConfig,
    /// Interior marks ([F05] §7).
    pub interior: interior::InteriorConfig,
    /// Which hidden-line method decides what is drawn.
    pub hidden: HiddenLines,
    /// Ray-cast hidden lines ([F05] §9.2).
    pub visibility: VisibilityConfig,
    /// Surfel hidden lines ([F05] §9.1).
    pub surfels: surfels::SurfelConfig,
    /// Also run the other hidden-line method and report how often the two agree
    /// ([`FrameStats::agreement`]); costs the time of both.
    pub compare_hidden: bool,
    /// Silhouette stroke style ([F05] §8).
    pub style: StrokeStyle,
    /// Feature-line stroke style; `None` = the silhouette style.
    pub feature_style: Option<StrokeStyle>,
    /// Ray-marching step; `None` = 1/400 of the model's diagonal.
    pub march_step: Option<f64>,
    /// Outline ink drawn on top of other ink is cut out ([`overdraw`]).
    pub overdraw: overdraw::OverdrawConfig,
}

/// Hidden-line removal method ([F05] §9).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum HiddenLines {
    /// Rays towards the eye (§9.2): exact up to the march step.
    #[default]
    RayCast,
    /// Discs in a z-buffer (§9.1): fast, approximate.
    Surfel,
}

/// Fraction of tested points on which surfel and ray-cast visibility agree, per stroke class.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Agreement {
    /// Silhouette chain vertices.
    pub silhouette: f64,
    /// Feature chain vertices.
    pub feature: f64,
    /// Front-facing particles (the candidates for interior marks).
    pub interior: f64,
    /// Points compared, per class (silhouette, feature, interior).
    pub counts: [usize; 3],
}

/// Everything a scene file describes.
#[derive(Clone)]
pub struct Scene {
    /// The surface.
    pub model: Arc<dyn Field>,
    /// The camera.
    pub camera: Camera,
    /// Point lights.
    pub lights: Vec<Light>,
    /// Pipeline settings.
    pub config: RenderConfig,
    /// Seed of every random choice.
    pub seed: u64,
    /// Number of nodes in the model tree (for reports).
    pub nodes: usize,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene")
            .field("bounds", &self.model.bounds())
            .field("camera", &self.camera)
            .field("lights", &self.lights)
            .field("seed", &self.seed)
            .field("nodes", &self.nodes)
            .finish_non_exhaustive()
    }
}

/// Whether `cam` is close enough to `prev` for a frame to reuse the one before: the same image
/// and projection, the view axis turned by at most 10°, the eye's distance to the target
/// changed by at most 25 %. An orbit's steps are; a cut to another view is not.
/// Whether a feature line traced under an earlier camera is still fine enough to draw in
/// this view: each of its segments with an end in the image at most [`REUSE_STEP`] tracing steps
/// long there.
///
/// Why per line, in the image: a crease does not move with the camera, so its line is reused
/// while its points are close enough together where it is seen. The test was once the pixel
/// size at the model's centre within 25 % of the tracing frame's, for all lines at once; on the
/// train's orbit around a point off the centre that dropped all 330 lines every 6–8 frames, and
/// retracing them cost 0.25–0.3 s. And lines traced off the image have coarse steps
/// ([`Camera::trace_step`]) that must not be drawn once the view turns to them; now only such
/// lines are traced again.
fn fits_view(line: &silhouette::Chain, cam: &Camera, step_px: f64) -> bool {
    let frame = cam.frame();
    let (w, h) = (cam.width as f64, cam.height as f64);
    let q: Vec<Option<DVec2>> = line
        .points
        .iter()
        .map(|&x| {
            let p = frame.project(x);
            (p.depth > 0.0 || !cam.is_perspective()).then_some(p.px)
        })
        .collect();
    let inside = |p: DVec2| p.x >= 0.0 && p.x <= w && p.y >= 0.0 && p.y <= h;
    let n = q.len();
    let segs = if line.closed && n > 2 { n } else { n.saturating_sub(1) };
    (0..segs).all(|k| match (q[k], q[(k + 1) % n]) {
        (Some(a), Some(b)) if inside(a) || inside(b) => (b - a).length() <= REUSE_STEP * step_px,
        (Some(a), None) | (None, Some(a)) => !inside(a),
        _ => true,
    })
}

/// Junction side points ([`silhouette::JunctionSides`]) are kept while the pixel size at the
/// model's centre stays within this factor of the one they were placed at: a fifth of a step
/// off the crease then stays between a tenth and two fifths. Why not tighter: at 25 % they
/// were all placed again every fourth frame of the train's orbit (its pixel size moves 6 % a
/// frame), a twentieth of its frame time.
pub const SIDES_RESCALE: f64 = 2.0;

/// Feature lines from earlier frames are reused while their segments in the image stay under
/// this many tracing steps ([`fits_view`]).
pub const REUSE_STEP: f64 = 2.0;

fn coherent(prev: &Camera, cam: &Camera) -> bool {
    let (f0, f1) = (prev.basis().0, cam.basis().0);
    let (d0, d1) = ((prev.eye - prev.target).length(), (cam.eye - cam.target).length());
    prev.width == cam.width
        && prev.height == cam.height
        && prev.projection == cam.projection
        && f0.dot(f1) >= 10f64.to_radians().cos()
        && (d1 / d0 - 1.0).abs() <= 0.25
}

/// Wall times (seconds) and counts of one frame.
#[derive(Clone, Debug, Default, Serialize)]
pub struct FrameStats {
    /// Seconds per stage.
    pub seconds: StageTimes,
    /// Particles on the surface.
    pub particles: usize,
    /// Whether particle initialisation hit its line cap.
    pub particles_capped: bool,
    /// Silhouette chains.
    pub chains: usize,
    /// Chain points (after visibility refinement).
    pub points: usize,
    /// Fraction of silhouette length (in the image) that is visible.
    pub visible_fraction: f64,
    /// Silhouette tracing counts per seeding.
    pub silhouette: SilhouetteStats,
    /// Feature chains.
    pub feature_chains: usize,
    /// Feature-line counts per seeding.
    pub features: feature_lines::FeatureStats,
    /// Interior marks drawn.
    pub interior_marks: usize,
    /// Rays cast for particle visibility (one per grid cell plus disputed cells).
    pub particle_rays: usize,
    /// Surfels drawn (0 with ray-cast visibility).
    pub surfels: usize,
    /// Rays the surfel test asked for stroke points it could not vouch for
    /// ([`surfels::SurfelConfig::verify_rays`]).
    pub surfel_rays: usize,
    /// Surfel/ray-cast agreement, when [`RenderConfig::compare_hidden`] is set.
    pub agreement: Option<Agreement>,
}

/// Seconds per pipeline stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageTimes {
    /// Classifying the grid cells rays walk by (the second frame only).
    pub occupancy: f64,
    /// Particle initialisation or relaxation.
    pub particles: f64,
    /// Silhouette seeding and tracing.
    pub silhouettes: f64,
    /// Feature-line tracing.
    pub features: f64,
    /// Interior-mark selection and placement (with particle visibility).
    pub interior: f64,
    /// Hidden-line removal.
    pub visibility: f64,
    /// Overdraw removal, stroke widths and outlines (with, beside them, the update of the
    /// hidden stretches' memory for the next frame).
    pub stylize: f64,
}

/// A renderer that keeps its particles between frames (an orbit relaxes them, it does not
/// start over).
pub struct Renderer {
    scene: Scene,
    particles: Option<Particles>,
    /// Feature lines of earlier frames, and the pixel size at the model's centre when their
    /// junction side points were placed: a crease does not move with the camera, so later frames
    /// reuse each line while it is fine enough where it is seen ([`fits_view`]).
    features: Option<(Vec<silhouette::Chain>, f64)>,
    /// Start pairs the last frame rejected ([`feature_lines::PairMemo`]).
    memo: feature_lines::PairMemo,
    /// Side points of the feature lines ([`silhouette::JunctionSides`]).
    sides: silhouette::JunctionSides,
    /// The silhouette chains of the last frame, its camera, and how many frames ran: the next
    /// frame of a sequence seeds from the chains and scans only its share of the fallback grid.
    last: Option<(Vec<silhouette::Chain>, Camera)>,
    frames: usize,
    /// How many frames the fallback scan's round is dealt over ([`silhouette::ScanCadence`]).
    cadence: Option<silhouette::ScanCadence>,
    /// Contour stretches the frames before found deep in hidden territory: the next frame's
    /// walks end on them ([`hidden_stretches`]).
    hidden: hidden_stretches::HiddenStretches,
    /// The model's proven grid cells, classified on the second frame ([`nib_field::occupancy`]):
    /// the later frames' rays walk by them. `Some(None)` where the model gives no grid.
    occupancy: Option<Option<nib_field::Occupancy>>,
}

/// Grid cells rays walk by ([`nib_field::occupancy`]) are this many march steps wide.
///
/// Instructions per goblet orbit frame (callgrind, frames 2–9, one thread): 68.8 M walking by
/// Lipschitz strides, 64.8 M by cells of two steps, 65.7 M of three, 65.8 M of four; the
/// classification took 166 M, 74 M and 45 M (once). The train's: 942.9 M, 916.1 M (two
/// steps), 919.7 M (three).
pub const OCCUPANCY_STEPS: f64 = 3.0;

impl Renderer {
    /// A renderer for a scene.
    pub fn new(scene: Scene) -> Renderer {
        Renderer {
            scene,
            particles: None,
            features: None,
            memo: Default::default(),
            sides: Default::default(),
            last: None,
            frames: 0,
            cadence: None,
            hidden: Default::default(),
            occupancy: None,
        }
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The proven grid cells the frames' rays walk by, once a second frame has classified them
    /// (`None` before, and for models that get none: [`OCCUPANCY_STEPS`]).
    pub fn occupancy(&self) -> Option<&nib_field::Occupancy> {
        self.occupancy.as_ref().and_then(Option::as_ref)
    }

    /// The particles, once the first frame has created them.
    pub fn particles(&self) -> Option<&Particles> {
        self.particles.as_ref()
    }

    /// Draw one view. A caller that draws one view at a time may run this within [`awake`].
    pub fn frame(&mut self, cam: &Camera) -> (Drawing, FrameStats) {
        let sc = &self.scene;
        let cfg = &sc.config;
        let s = Surface::new(&*sc.model);
        let mut march = MarchConfig::for_bounds(&s.bounds());
        if let Some(step) = cfg.march_step {
            march.step = step;
        }
        let mut st = FrameStats::default();
        let t = Instant::now();
        // From the second frame of a sequence on: the goblet's classification took as many
        // instructions as a fifth of its first frame and saves 4.5 % of each later one, so a
        // single view walks without it. Blends marched by ranges keep their walk: on the
        // seashell the grid's 1.26 M cells took 6.6 G instructions to classify and its rays
        // 2.5 % more a frame than the range walk's.
        if self.occupancy.is_none() && self.frames > 0 {
            self.occupancy =
                Some(if s.has_ranges() { None } else { nib_field::Occupancy::build(&s, OCCUPANCY_STEPS * march.step) });
        }
        let s = s.with_occupancy(self.occupancy.as_ref().and_then(Option::as_ref));
        st.seconds.occupancy = t.elapsed().as_secs_f64();

        let t = Instant::now();
        match &mut self.particles {
            None => self.particles = Some(Particles::init(&s, cam, &cfg.particles, &march, sc.seed)),
            Some(p) => (0..cfg.particles.steps_per_frame).for_each(|_| p.relax(&s, cam, &cfg.particles)),
        }
        // Normals for the silhouette seeds, curvatures for the surfels: taken again only where
        // a particle moved.
        let want_surfels = cfg.hidden == HiddenLines::Surfel || cfg.compare_hidden;
        if let Some(p) = &mut self.particles {
            p.measure(&s, want_surfels);
        }
        let parts = self.particles.as_ref().unwrap();
        st.seconds.particles = t.elapsed().as_secs_f64();

        let t = Instant::now();
        let straddle = feature_lines::Straddle::new(&s, cfg.features.mode, cfg.features.angle_deg);
        // The fallback scan also collects start pairs of visible creases for the feature stage.
        let want_pairs = cfg.features.enabled && cfg.features.image_seeds && s.has_creases();
        // A frame close to the one before (an orbit's next step) shares the fallback scan.
        let frame_no = self.frames as u64;
        let follows = self.last.as_ref().is_some_and(|(_, prev)| coherent(prev, cam));
        let (carried, part) = match (self.last.take(), self.cadence) {
            (Some((c, prev)), Some(cadence)) if cfg.silhouette.fallback_frames > 1 && follows => {
                // The stripes dealt to this frame, and in full what came into view since the
                // frame before.
                let border = silhouette::entry_border(
                    &prev,
                    cam,
                    &s.bounds(),
                    cfg.silhouette.fallback_px,
                    cfg.silhouette.fallback_border_px,
                );
                (c, silhouette::ScanPart { border, ..cadence.part(self.frames) })
            }
            _ => {
                self.cadence = Some(silhouette::ScanCadence::new(&cfg.silhouette));
                (vec![], silhouette::ScanPart::ALL)
            }
        };
        if !follows {
            self.hidden = Default::default();
        }
        let prev = (!parts.prev.is_empty()).then_some(&parts.prev[..]);
        // Reuse each line of earlier frames while its segments in the image stay under two
        // steps: each later frame only traces creases no earlier frame found, or found coarser.
        let scale = cam.world_per_px(s.bounds().center());
        // Lines too coarse for this view are traced again from their own points.
        let (known, retrace, at) = match self.features.take() {
            Some((lines, at)) => {
                let keep: Vec<bool> = lines.iter().map(|c| fits_view(c, cam, cfg.features.step_px)).collect();
                let (mut known, mut retrace) = (vec![], vec![]);
                for (c, &k) in lines.into_iter().zip(&keep) {
                    if k {
                        known.push(c);
                    } else {
                        retrace.push(c);
                    }
                }
                // Rejections near the lines dropped may have stood against them.
                let step = cfg.features.step_px;
                let dropped: Vec<DVec3> = retrace.iter().flat_map(|c| c.points.iter().copied()).collect();
                self.memo.forget_near(&dropped, |x| 2.0 * cam.trace_step(x, step).min(s.bounds().diagonal()));
                self.sides.retain(&keep);
                // Side points lie a pixel count off the crease: placed afresh when the pixel
                // size has moved by more than [`SIDES_RESCALE`].
                let rescaled = (scale / at).max(at / scale) > SIDES_RESCALE;
                if rescaled {
                    self.sides = silhouette::JunctionSides::default();
                }
                (known, retrace, if rescaled { scale } else { at })
            }
            None => (vec![], vec![], scale),
        };
        // The feature lines are traced from the scan's crease pairs while the silhouettes of
        // the particles' seeds are (`trace_silhouettes_beside`): neither depends on the other.
        let memo = &mut self.memo;
        let hidden = follows.then_some((&self.hidden, frame_no));
        let (chains, sil, (features, fst, t_features, discs), known, kept) = silhouette::trace_silhouettes_beside(
            &s,
            &straddle,
            cam,
            &cfg.silhouette,
            &march,
            (&parts.pos, Some(parts.normals())),
            &carried,
            part,
            want_pairs,
            hidden,
            |crease_pairs| {
                let t = Instant::now();
                let (features, fst) = feature_lines::trace_features_seeded(
                    &s,
                    cam,
                    &cfg.features,
                    &parts.pos,
                    prev,
                    parts.radius,
                    &known,
                    &retrace,
                    crease_pairs,
                    Some(memo),
                );
                let t_features = t.elapsed().as_secs_f64();
                // The surfels depend on the feature lines alone (they are trimmed there), not on
                // the silhouettes: drawn here they fill this core's wait for the walks, which
                // were still running on the goblet and the seashell when the lines were done.
                let t = Instant::now();
                let discs = want_surfels.then(|| {
                    let fpts: Vec<DVec3> = features.iter().flat_map(|c| c.points.iter().copied()).collect();
                    let discs =
                        surfels::surfels_with(cam, &cfg.surfels, &parts.pos, parts.curvatures(), parts.radius, &fpts);
                    surfels::ZBuffer::draw(cam, &discs)
                });
                (features, fst, t_features, discs.map(|d| (d, t.elapsed().as_secs_f64())))
            },
        );
        // The two stages overlap: the silhouettes' time is the wall time of both, the feature
        // lines' their own (plus the junction silhouettes below), so the stages' times add up
        // to more than the frame where there are feature lines.
        st.seconds.silhouettes = t.elapsed().as_secs_f64();

        let t = Instant::now();
        self.features = Some((features.clone(), at));
        // Silhouettes that end on the feature lines just traced and that no seed found (a
        // distant wheel's disc rim, hiding the crease where the disc enters the ring).
        let mut sil = sil;
        let chains = if cfg.features.enabled && cfg.silhouette.junctions {
            silhouette::trace_junction_silhouettes(
                &s,
                &straddle,
                cam,
                &cfg.silhouette,
                chains,
                &features,
                &mut sil,
                Some(&mut self.sides),
            )
        } else {
            chains
        };
        st.seconds.features = t_features + t.elapsed().as_secs_f64();
        // Carried chains skipped whole as hidden go on as one seed each: no walk traced them.
        let mut carry = chains.clone();
        carry.extend(kept.into_iter().map(|x| silhouette::Chain {
            points: vec![x],
            closed: false,
            ends: [silhouette::End::Hidden; 2],
            seeding: silhouette::Seeding::Carried,
        }));
        self.last = Some((carry, *cam));
        self.frames += 1;
        if let (true, Some(cadence)) = (part.of > 1, &mut self.cadence) {
            cadence.after(&cfg.silhouette, sil.fallback_chains, sil.fallback_px);
        }

        // The contour ribbons join the discs (drawn beside the walks, above) once the
        // silhouettes are known.
        let t = Instant::now();
        // The outward normal at every contour point, for the surfels: the contour ribbons reach
        // inwards along it, and the buffer's test of a contour point asks only the pixels
        // outside its outline. In parallel over all points (one or two long contours kept one
        // core).
        let chain_normals: Vec<Vec<Option<DVec3>>> = if want_surfels {
            let all: Vec<DVec3> = chains.iter().flat_map(|c| c.points.iter().copied()).collect();
            // Those the tracer found are taken as they are.
            let mut normals = all.par_iter().map(|&x| known.normals.normal(&s, x)).collect::<Vec<_>>().into_iter();
            chains.iter().map(|c| normals.by_ref().take(c.points.len()).collect()).collect()
        } else {
            vec![]
        };
        // The discs' own time counts as the visibility stage's, as the feature lines' does
        // as theirs, though both ran within the silhouettes' wall time.
        let t_discs = discs.as_ref().map_or(0.0, |d| d.1);
        let zbuf = discs.map(|(mut zb, _)| {
            if cfg.surfels.contour_ribbons {
                // The band a sunken disc leaves is at most its sagitta (≤ a quarter of its
                // radius, which `surfels` keeps under `0.5/κ`) plus the offset, and one pixel for
                // the 3×3 test; capped so that a ribbon stays inside all but the thinnest parts.
                let base = cfg.surfels.radius_scale * parts.radius;
                let sc = &cfg.surfels;
                let frame = cam.frame();
                let width = |x: DVec3| {
                    let wpp = frame.world_per_px(x);
                    ((0.25 * base / wpp + sc.offset_px + 1.0).min(6.0)) * wpp
                };
                let with: Vec<surfels::RibbonChain> = chains
                    .iter()
                    .zip(&chain_normals)
                    .map(|(c, normals)| surfels::RibbonChain { points: &c.points, normals, closed: c.closed })
                    .collect();
                zb.add_contour_ribbons(cam, &width, &with);
            }
            zb
        });
        st.surfels = zbuf.as_ref().map_or(0, |z| z.surfels);
        let t_surfels = t.elapsed().as_secs_f64() + t_discs;

        let t = Instant::now();
        let (dnear, dfar) = depth_range(&s, cam);
        let mut agreement = cfg.compare_hidden.then(Agreement::default);
        let marks = if cfg.interior.enabled {
            let front: Vec<bool> = parts
                .pos
                .par_iter()
                .zip(parts.normals())
                .map(|(&x, n)| n.is_some_and(|n| n.dot(cam.view_dir(x)) < 0.0))
                .collect();
            let ray = || {
                visibility::particle_visibility(
                    &s,
                    cam,
                    &march,
                    &cfg.visibility,
                    &parts.pos,
                    &front,
                    2.0 * parts.radius,
                )
            };
            let surf = || surfels::particle_visibility(zbuf.as_ref().unwrap(), cam, &cfg.surfels, &parts.pos, &front);
            let vis = match cfg.hidden {
                HiddenLines::RayCast => {
                    let (vis, rays) = ray();
                    st.particle_rays = rays;
                    if let Some(a) = &mut agreement {
                        (a.interior, a.counts[2]) = agree(&vis, &surf(), &front);
                    }
                    vis
                }
                HiddenLines::Surfel => {
                    let vis = surf();
                    if let Some(a) = &mut agreement {
                        (a.interior, a.counts[2]) = agree(&vis, &ray().0, &front);
                    }
                    vis
                }
            };
            interior::interior_marks(&s, cam, &sc.lights, &cfg.interior, &parts.pos, &vis, dnear, dfar)
        } else {
            vec![]
        };
        st.interior_marks = marks.len();
        st.seconds.interior = t.elapsed().as_secs_f64();

        let t = Instant::now();
        // The scan's coverage test cast rays from some of these chain points already, with the
        // default settings: their answers are reused when the scene's are the same.
        let none = visibility::KnownVisibility::default();
        let known = if cfg.visibility == visibility::VisibilityConfig::default() { &known } else { &none };
        // Chains in parallel as well as the points within each: hundreds of short chains (the
        // train's wheels) each gave the cores a few rays at a time.
        let kinds = chain_normals.iter().map(|n| surfels::ChainKind::Contour(n));
        let classed: Vec<(StrokeClass, &silhouette::Chain, surfels::ChainKind)> = chains
            .iter()
            .zip(kinds.chain(std::iter::repeat(surfels::ChainKind::Crease)))
            .map(|(c, k)| (StrokeClass::Silhouette, c, k))
            .chain(features.iter().map(|c| (StrokeClass::Feature, c, surfels::ChainKind::Crease)))
            .collect();
        // The rays the surfel test asks where it cannot vouch for a point (a chain point's
        // answer may be known from the scan); a chord's midpoint is projected onto the surface
        // first, as the ray-cast bisection does.
        let diag = s.bounds().diagonal();
        let rays = std::sync::atomic::AtomicUsize::new(0);
        let ray = |x: DVec3, on_surface: bool| {
            if let Some(v) = known.get(x).filter(|_| on_surface) {
                return v;
            }
            rays.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let x = if on_surface { x } else { s.project(x, 1e-12 * diag, 8, 2.0 * cam.world_per_px(x)).0 };
            visibility::point_visible_known(&s, cam, &march, &cfg.visibility, x, &known.normals)
        };
        let verify = cfg.surfels.verify_rays.then_some(&ray as surfels::Verify);
        // The camera frame once, for every stroke point's projection.
        let view = cam.frame();
        let strokes: Vec<Stroke> = classed
            .par_iter()
            .map(|&(class, c, kind)| {
                let (pts, vis) = match &zbuf {
                    Some(zb) if cfg.hidden == HiddenLines::Surfel => {
                        surfels::chain_visibility(zb, cam, &cfg.surfels, &c.points, c.closed, kind, verify)
                    }
                    _ => {
                        visibility::chain_visibility_known(&s, cam, &march, &cfg.visibility, &c.points, c.closed, known)
                    }
                };
                Stroke {
                    class: Some(class),
                    points: pts.iter().map(|&x| view.project(x).px).collect(),
                    points3: pts,
                    width: vec![],
                    visible: vis,
                    closed: c.closed,
                    fills: vec![],
                    hidden_fills: vec![],
                }
            })
            .collect();
        st.surfel_rays = rays.into_inner();
        if let (Some(a), Some(zb)) = (&mut agreement, &zbuf) {
            for k in 0..2 {
                // The surfel answers as the drawing takes them (each class its pixels).
                let of = |class| classed.iter().filter(move |c| c.0 == class);
                let class = if k == 0 { StrokeClass::Silhouette } else { StrokeClass::Feature };
                let pts: Vec<DVec3> = of(class).flat_map(|c| c.1.points.iter().copied()).collect();
                let r: Vec<bool> =
                    pts.par_iter().map(|&x| visibility::point_visible(&s, cam, &march, &cfg.visibility, x)).collect();
                let z: Vec<bool> = of(class)
                    .flat_map(|&(_, c, kind)| surfels::vertex_visibility(zb, cam, &cfg.surfels, &c.points, kind))
                    .collect();
                let (f, n) = agree(&r, &z, &vec![true; pts.len()]);
                if k == 0 {
                    a.silhouette = f;
                } else {
                    a.feature = f;
                }
                a.counts[k] = n;
            }
        }
        st.agreement = agreement;
        st.seconds.visibility = t.elapsed().as_secs_f64() + t_surfels;

        let t = Instant::now();
        // What the memory of hidden stretches keeps of this frame (its silhouettes' points and
        // their visibility, and the visible ink), copied: it is updated on one core while the
        // other removes overdraw and stylizes, which consume the strokes and do not read it.
        // Run after them, the update held the stalagmite's frames on one core for 1.7 ms;
        // beside them it saved less (visibility and stylization together 7.6 → 7.4 ms, medians
        // of three 60-frame orbits), since stylization's own parallel loop then had one core.
        // Its ink tests, now in parallel and stopping at the first ink point near, and its
        // cells emptied in place, took the stalagmite's stylization stage from 3.25 to 2.25 ms
        // (medians of alternating 40-frame orbits).
        //
        // With either hidden-line test. Fed the surfel buffer's answers, the memory first cost
        // more than it saved (392 M instructions a stalagmite orbit frame without it, 460 M
        // with it): chains skipped whole were dropped and found again by the fallback scan,
        // late and long, each find holding the scan at a quarter of the image a frame for 64
        // frames. Since such chains are carried on (`silhouette::kept_hidden`), the 120-frame
        // surfel orbit scans a sixteenth a frame on 95 frames instead of a quarter on 99, and
        // its steady frames take 294 M against 335 M without the memory (callgrind, one
        // thread, frames 90–110).
        let seen_now = (cfg.silhouette.prune_hidden_px > 0.0).then(|| {
            // Visible ink: a hidden point near it may come into view as the ink's outline moves.
            let ink: Vec<DVec2> = strokes
                .iter()
                .flat_map(|st| st.points.iter().zip(&st.visible).filter(|(_, &v)| v).map(|(&q, _)| q))
                .collect();
            let sil: Vec<(Vec<DVec3>, Vec<DVec2>, Vec<bool>)> = strokes
                .iter()
                .take(chains.len())
                .map(|st| (st.points3.clone(), st.points.clone(), st.visible.clone()))
                .collect();
            (sil, ink)
        });
        let hidden = &mut self.hidden;
        let remember = || {
            let Some((sil, ink)) = seen_now else { return };
            let seen: Vec<hidden_stretches::SeenChain> = sil
                .iter()
                .zip(&chains)
                .map(|((points3, points, visible), c)| hidden_stretches::SeenChain {
                    points3,
                    points,
                    visible,
                    closed: c.closed,
                    hidden_ends: c.ends.map(|e| e == silhouette::End::Hidden),
                })
                .collect();
            // Old points where this frame saw the contour visible are out of date; where it saw
            // it hidden they still hold (dropping those too, each frame's walks ended a little
            // further on, where the margin left no new points, and every other frame traced all).
            let seen_visible: Vec<DVec3> = seen
                .iter()
                .flat_map(|c| c.points3.iter().zip(c.visible).filter(|(_, &v)| v).map(|(&x, _)| x))
                .collect();
            let cell = 2.0 * cfg.silhouette.step_px * scale;
            let margin = cfg.silhouette.prune_hidden_px;
            hidden.update(frame_no, cell, &seen_visible, &seen, margin, &ink, &|x| view.project(x).px);
        };
        let stylized = || {
            let mut strokes = overdraw::remove_overdraw(strokes, &cfg.overdraw, Some((cam.width, cam.height)));
            // Each stroke on its own, in parallel (on the small models a frame's few outlines
            // had one core for a fifth of the frame).
            strokes.par_iter_mut().for_each(|stroke| {
                let style = match stroke.class() {
                    StrokeClass::Feature => cfg.feature_style.as_ref().unwrap_or(&cfg.style),
                    _ => &cfg.style,
                };
                let weight = width_weights(&s, cam, stroke, style, dnear, dfar);
                stylize::set_widths(stroke, style, &weight);
                stylize::outline(stroke, style);
            });
            strokes
        };
        let (mut strokes, ()) = join_awake(stylized, remember);
        let mark_style = StrokeStyle {
            width_px: cfg.interior.width_px,
            min_width_px: cfg.interior.width_px,
            mode: WidthMode::Constant,
            taper_px: 0.3 * cfg.interior.length_px,
            smooth: 0,
            ink: stylize::Ink::Filled,
            ..cfg.style
        };
        let mut interior_strokes: Vec<Stroke> = marks
            .par_iter()
            .map(|m| {
                let n = m.points.len();
                let mut st = Stroke {
                    class: Some(if n == 1 { StrokeClass::Stipple } else { StrokeClass::Interior }),
                    points: m.points.iter().map(|&x| cam.project(x).px).collect(),
                    points3: m.points.clone(),
                    width: vec![cfg.interior.width_px; n],
                    visible: vec![true; n],
                    closed: false,
                    fills: vec![],
                    hidden_fills: vec![],
                };
                if n == 1 {
                    st.fills.push(stylize::dot(st.points[0], 0.5 * cfg.interior.width_px));
                } else {
                    stylize::set_widths(&mut st, &mark_style, &vec![1.0; n]);
                    stylize::outline(&mut st, &mark_style);
                }
                st
            })
            .collect();
        // Marks under the outlines: draw them first.
        interior_strokes.append(&mut strokes);
        let strokes = interior_strokes;
        st.seconds.stylize = t.elapsed().as_secs_f64();

        st.particles = parts.pos.len();
        st.particles_capped = parts.init_capped;
        st.chains = chains.len();
        st.feature_chains = features.len();
        st.features = fst;
        st.points = strokes.iter().map(|s| s.points.len()).sum();
        let (vis, hid): (f64, f64) = strokes
            .iter()
            .filter(|s| s.class() == StrokeClass::Silhouette)
            .fold((0.0, 0.0), |(a, b), s| (a + s.length_px(true), b + s.length_px(false)));
        st.visible_fraction = if vis + hid > 0.0 { vis / (vis + hid) } else { 0.0 };
        st.silhouette = sil;
        (Drawing { camera: Some(*cam), strokes }, st)
    }
}

/// Fraction of the `wanted` points on which two visibility answers agree (1 when none is
/// wanted), and how many were compared.
fn agree(a: &[bool], b: &[bool], wanted: &[bool]) -> (f64, usize) {
    let n = wanted.iter().filter(|&&w| w).count();
    let same = (0..a.len()).filter(|&i| wanted[i] && a[i] == b[i]).count();
    (if n > 0 { same as f64 / n as f64 } else { 1.0 }, n)
}

/// Depth range of the model's bounding sphere as seen from the camera.
fn depth_range(s: &Surface, cam: &Camera) -> (f64, f64) {
    let b = s.bounds();
    let c = cam.project(b.center()).depth;
    let r = 0.5 * b.diagonal();
    ((c - r).max(1e-9), c + r)
}

/// Per-vertex width parameter in `[0, 1]` for the style's width rule.
fn width_weights(s: &Surface, cam: &Camera, stroke: &Stroke, style: &StrokeStyle, dnear: f64, dfar: f64) -> Vec<f64> {
    match style.mode {
        WidthMode::Constant => vec![1.0; stroke.points3.len()],
        WidthMode::Depth => {
            let frame = cam.frame();
            stroke
                .points3
                .iter()
                .map(|&x| 1.0 - (frame.project(x).depth - dnear) / (dfar - dnear).max(1e-300))
                .collect()
        }
        WidthMode::Curvature => {
            let size = s.bounds().diagonal();
            stroke
                .points3
                .iter()
                .map(|&x| {
                    // Radial curvature: normal curvature along the view direction's tangent
                    // part. Broad (flat) forms get the full width.
                    let k = s
                        .curvature(x)
                        .map(|c| {
                            let v = cam.view_dir(x);
                            let t = v - c.normal * v.dot(c.normal);
                            c.normal_curvature(t.normalize_or(c.d1)).abs()
                        })
                        .unwrap_or(0.0);
                    1.0 / (1.0 + 0.1 * k * size)
                })
                .collect()
        }
    }
}

/// Draw one view of a scene with fresh particles.
pub fn render(scene: &Scene) -> (Drawing, FrameStats) {
    Renderer::new(scene.clone()).frame(&scene.camera)
}

/// Run `f` while another of the pool's workers looks for work without going to sleep.
///
/// A frame has a dozen or more parallel regions with serial work between them, longer than
/// rayon's idle workers spin before they sleep; so each region woke a sleeping worker, a
/// futex call that sends an inter-processor interrupt. On this project's 2-core virtual
/// machine those wake-ups took 13 % of the goblet bench's samples even with every region
/// started on a worker. Here one other worker runs a job that steals work
/// ([`rayon::yield_now`]) and spins until `f` returns, so a region's jobs are taken without a
/// wake-up. It holds its core for the frame's length, no longer, and nothing is computed
/// differently (which thread runs a job never changes a result).
///
/// One spinner only: it is the oldest job on this worker's deque, so the first thief takes it
/// before any of `f`'s jobs, at the top of its stack. A second spinner could be taken by a
/// thread waiting inside one of `f`'s jobs, and would never return to it. On more than two
/// cores the others still sleep between regions.
///
/// For a caller that runs nothing else on the pool meanwhile (the CLI draws one view at a
/// time). Two frames drawn at once, each within `awake`, can hold each other's spinner under
/// their own jobs and wait on each other for as long as the frames take.
pub fn awake<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_num_threads() < 2 {
        return f();
    }
    let done = AtomicBool::new(false);
    rayon::scope(|sc| {
        let (here, done) = (rayon::current_thread_index(), &done);
        sc.spawn(move |_| {
            // Taken back by the thread running `f` (nobody stole it): it must not spin there,
            // above `f` on its own stack.
            if rayon::current_thread_index() != here {
                work_until(done);
            }
        });
        let _done = SetOnDrop(done);
        f()
    })
}

/// Sets its flag when dropped: also when the code holding it panics, so that whoever works
/// until the flag ([`work_until`]) stops.
pub(crate) struct SetOnDrop<'a>(pub(crate) &'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// Run the pool's pending jobs, or spin, until `done` is set: a wait that never puts this
/// worker to sleep, so that nobody has to wake it ([`awake`]).
pub(crate) fn work_until(done: &AtomicBool) {
    while !done.load(Ordering::Acquire) {
        if rayon::yield_now() != Some(rayon::Yield::Executed) {
            std::hint::spin_loop();
        }
    }
}

/// [`rayon::join`], except that the caller, once `a` is done, waits for `b` by running pending
/// jobs or spinning ([`work_until`]) instead of going to sleep: the frame's long joins (the
/// walks beside the scan, a seed's forward walk beside its backward one) often end with one
/// side waiting for the other, and a sleeping worker is woken by a futex call, an
/// inter-processor interrupt on a virtual machine. If `b` was not stolen, the caller runs it
/// itself, as `join` does. A panic in either reaches the caller.
pub(crate) fn join_awake<RA: Send, RB: Send>(a: impl FnOnce() -> RA + Send, b: impl FnOnce() -> RB + Send) -> (RA, RB) {
    let done = AtomicBool::new(false);
    let mut rb = None;
    let ra = rayon::scope(|sc| {
        let (done, slot) = (&done, &mut rb);
        sc.spawn(move |_| {
            let _done = SetOnDrop(done);
            *slot = Some(b());
        });
        let ra = a();
        work_until(done);
        ra
    });
    (ra, rb.expect("the scope ran b to its end"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `join_awake` gives both answers, with nested joins inside either side, in pools of any
    /// size; a panic on either side reaches the caller (without the drop guard a panic in `b`
    /// would leave the caller waiting for ever).
    #[test]
    fn join_awake_answers_and_hands_on_panics() {
        fn fib(n: u64) -> u64 {
            if n < 2 {
                return n;
            }
            let (a, b) = join_awake(|| fib(n - 1), || fib(n - 2));
            a + b
        }
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            assert_eq!(pool.install(|| fib(18)), 2584, "{threads} threads");
            assert_eq!(pool.install(|| awake(|| fib(16))), 987, "{threads} threads, awake");
            for side in [0, 1] {
                let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    pool.install(|| {
                        join_awake(
                            || {
                                assert!(side != 0, "a failed");
                                fib(10)
                            },
                            || {
                                assert!(side != 1, "b failed");
                                fib(10)
                            },
                        )
                    })
                }));
                assert!(caught.is_err(), "{threads} threads: side {side}'s panic was lost");
            }
            assert_eq!(pool.install(|| fib(12)), 144, "{threads} threads: the pool after the panics");
        }
    }

    #[test]
    fn an_orbit_step_is_coherent_and_a_cut_is_not() {
        let c = Camera { eye: DVec3::new(0.5, 1.0, 4.0), ..Camera::default() };
        assert!(coherent(&c, &c));
        assert!(coherent(&c, &c.orbit(3f64.to_radians())));
        assert!(coherent(&c, &c.orbit(-9f64.to_radians())));
        assert!(!coherent(&c, &c.orbit(15f64.to_radians())), "turned too far");
        assert!(!coherent(&c, &Camera { eye: c.eye * 2.0, ..c }), "zoomed out twice as far");
        assert!(!coherent(&c, &Camera { width: 400, ..c }), "another image size");
        assert!(!coherent(&c, &Camera { projection: Projection::Orthographic { height: 3.0 }, ..c }));
    }
}
