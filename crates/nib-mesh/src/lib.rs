//! Pen-and-ink for polygonal meshes ([FT] Ch. 3).
//!
//! ```text
//! file ──load (weld, repair, orient)──► Mesh ──MeshModel::new──► edge buffer, normals, BVH, measures
//!                                                                   │  (once per mesh)
//!   per view: front bits ─► silhouette / boundary / crease edges (§3.1.1) or interpolated contours
//!             ─► chains (§3.1.2) ─► hidden lines (ray cast or z-buffer, bisection)
//!             ─► low-pass filter: Chaikin or cubic B-spline (§3.1.3) ─► stylize (§3.1.4)
//!             + one interior stroke per selected edge from its shape measures (§3.2)
//!             ──► nib_render::Drawing
//! ```
//!
//! [`render`] is the whole per-view pipeline; [`MeshModel::new`] the preprocessing.
//!
//! ```
//! use nib_mesh::{render, subdivide, Mesh, MeshModel, MeshRenderConfig};
//! use glam::DVec3;
//! // A tetrahedron, subdivided once.
//! let p = vec![DVec3::new(1., 1., 1.), DVec3::new(1., -1., -1.), DVec3::new(-1., 1., -1.), DVec3::new(-1., -1., 1.)];
//! let mesh = subdivide(&Mesh::new(p, vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]]));
//! let cfg = MeshRenderConfig::default();
//! let model = MeshModel::new(mesh, &cfg);
//! let (drawing, stats) = render(&model, &nib_render::Camera::default(), &cfg);
//! assert!(stats.chains > 0 && !drawing.strokes.is_empty());
//! ```
#![warn(missing_docs)]
// `!(x > eps)` is deliberate: unlike `x <= eps` it is also true for NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod chain;
pub mod contour;
pub mod edge_buffer;
pub mod filter;
pub mod interior;
pub mod load;
pub mod measures;
pub mod reference;
pub mod topology;
pub mod visibility;

pub use load::{load, load_with, LoadConfig, LoadReport, Mesh, MeshError, MeshFormat};

use chain::{chain_segments, ChainConfig};
use edge_buffer::EdgeBuffer;
use filter::{FilterConfig, FilterKind, Sample};
use glam::{DVec2, DVec3};
use interior::{HatchConfig, InteriorConfig};
use measures::EdgeMeasures;
use nib_field::Curvature;
use nib_render::camera::Camera;
use nib_render::drawing::{Drawing, Stroke, StrokeClass};
use nib_render::overdraw::{remove_overdraw_indexed, OverdrawConfig};
use nib_render::stylize::{self, StrokeStyle, WidthMode};
use rayon::prelude::*;
use std::time::Instant;
use topology::Topology;
use visibility::{Bvh, VisRuns, VisibilityConfig, VisibilityMethod, VisibilityOracle, ZBuffer};

/// How silhouettes are found.
///
/// The default is [`ContourMode::Edges`]: the silhouette edges *are* the outline of the
/// faceted mesh, and the B-spline filter (12 px cut-off) removes their zig-zag while staying
/// within a pixel of that outline (recall and precision ≥ 99 % at 1 px against the ray-cast
/// reference on the low-res bunny, fandisk and skull). Interpolated contours are the contour
/// of the smooth surface the vertex normals describe; on a coarse mesh that curve lies up to
/// several pixels inside the faceted outline and partly behind the facets in front of it, so
/// against the mesh it misses ~8–10 % of the outline (bunny 92 %, skull 90 % recall). Choose
/// it for dense meshes, where the two agree, or when the smooth surface is what is meant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ContourMode {
    /// Silhouette edges of the edge buffer (front face next to back face).
    #[default]
    Edges,
    /// Zero crossings of the interpolated `n·V` on faces; at sharp edges (creases), where
    /// interpolated normals mean nothing, the silhouette edges are used instead.
    Interpolated,
}

/// What to draw and how, with [FT]'s defaults.
#[derive(Clone, Copy, Debug)]
pub struct MeshRenderConfig {
    /// Draw silhouettes (occluding contours).
    pub silhouettes: bool,
    /// Draw boundary edges.
    pub boundaries: bool,
    /// Draw creases.
    pub creases: bool,
    /// Crease threshold on the dihedral angle, degrees.
    pub crease_angle_deg: f64,
    /// Silhouette source.
    pub contour: ContourMode,
    /// Chaining.
    pub chain: ChainConfig,
    /// Artifact filter for silhouettes and boundaries.
    pub filter: FilterConfig,
    /// Artifact filter for creases (sharp by nature: none by default).
    pub crease_filter: FilterConfig,
    /// Hidden lines.
    pub visibility: VisibilityConfig,
    /// Per-edge interior strokes.
    pub interior: InteriorConfig,
    /// Hatching / stippling at vertices along principal directions.
    pub hatching: HatchConfig,
    /// Silhouette style.
    pub silhouette_style: StrokeStyle,
    /// Boundary style; `None` = the silhouette style.
    pub boundary_style: Option<StrokeStyle>,
    /// Crease style; `None` = the silhouette style, thinner.
    pub crease_style: Option<StrokeStyle>,
    /// Overdrawn ink removal (a crease that is also a silhouette, a thin part's two
    /// contours): the same pass as the implicit pipeline's.
    pub overdraw: OverdrawConfig,
}

impl Default for MeshRenderConfig {
    fn default() -> Self {
        MeshRenderConfig {
            silhouettes: true,
            boundaries: true,
            creases: true,
            crease_angle_deg: 35.0,
            contour: ContourMode::Edges,
            chain: ChainConfig::default(),
            filter: FilterConfig::default(),
            crease_filter: FilterConfig { kind: FilterKind::None, ..FilterConfig::default() },
            visibility: VisibilityConfig::default(),
            interior: InteriorConfig::default(),
            hatching: HatchConfig::default(),
            silhouette_style: StrokeStyle::default(),
            boundary_style: None,
            crease_style: None,
            overdraw: OverdrawConfig::default(),
        }
    }
}

/// A preprocessed mesh: everything that does not depend on the view.
#[derive(Clone, Debug)]
pub struct MeshModel {
    /// The mesh.
    pub mesh: Mesh,
    /// Edge buffer.
    pub edges: EdgeBuffer,
    /// Unit vertex normals (stored ones if the mesh has them, else angle-weighted).
    pub vertex_normals: Vec<DVec3>,
    /// BVH for ray-cast visibility.
    pub bvh: Bvh,
    /// Per-edge shape measures.
    pub measures: EdgeMeasures,
    /// Per-vertex principal curvatures and directions, computed on first use (only
    /// hatching needs them): see [`MeshModel::curvatures`].
    curvatures: std::sync::OnceLock<(Vec<Curvature>, usize)>,
    /// Bounding-box diagonal.
    pub diagonal: f64,
    /// Mean edge length.
    pub mean_edge: f64,
}

impl MeshModel {
    /// Preprocess a mesh (edge buffer, normals, BVH and measures, built in parallel).
    pub fn new(mesh: Mesh, cfg: &MeshRenderConfig) -> MeshModel {
        // The edge buffer's topology pass is sequential: overlap it with the BVH build.
        let ((edges, measures), (vertex_normals, bvh)) = rayon::join(
            || {
                let edges = EdgeBuffer::new(&mesh);
                let measures = EdgeMeasures::new(&mesh, &edges, cfg.interior.up, cfg.interior.north);
                (edges, measures)
            },
            || {
                rayon::join(
                    || match &mesh.normals {
                        Some(n) if n.len() == mesh.positions.len() => n.clone(),
                        _ => contour::vertex_normals(&mesh),
                    },
                    || Bvh::new(&mesh),
                )
            },
        );
        let curvatures = std::sync::OnceLock::new();
        let diagonal = mesh.diagonal();
        let mean_edge = edges.mean_edge_length(&mesh);
        MeshModel { mesh, edges, vertex_normals, bvh, measures, curvatures, diagonal, mean_edge }
    }
}

impl MeshModel {
    /// Per-vertex principal curvatures and directions (Rusinkiewicz 2004), and the number of
    /// faces skipped as degenerate; computed once, on the first call.
    pub fn curvatures(&self) -> (&[Curvature], usize) {
        let c = self.curvatures.get_or_init(|| measures::vertex_curvatures(&self.mesh, &self.vertex_normals));
        (&c.0, c.1)
    }
}

/// Wall times of one view, seconds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshStageTimes {
    /// Face test and edge classification (and contour extraction).
    pub classify: f64,
    /// Chaining.
    pub chain: f64,
    /// Hidden lines (with the z-buffer when used).
    pub visibility: f64,
    /// Artifact filtering.
    pub filter: f64,
    /// Interior strokes.
    pub interior: f64,
    /// Widths and outlines.
    pub stylize: f64,
    /// Whole view.
    pub total: f64,
}

/// Counts and times of one view.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshFrameStats {
    /// Seconds per stage.
    pub seconds: MeshStageTimes,
    /// Front-facing faces.
    pub front_faces: usize,
    /// Silhouette edges (edge mode) or contour segments (interpolated mode).
    pub silhouette_segments: usize,
    /// Boundary edges.
    pub boundary_edges: usize,
    /// Crease edges drawn (some face in front).
    pub crease_edges: usize,
    /// Chains of all classes.
    pub chains: usize,
    /// Of which closed.
    pub closed_chains: usize,
    /// Gaps bridged when chaining.
    pub gaps_joined: usize,
    /// Visibility queries (rays or z-buffer look-ups).
    pub visibility_queries: usize,
    /// Interior (per-edge) strokes drawn.
    pub interior_strokes: usize,
    /// Hatching marks and stipple dots drawn.
    pub hatch_marks: usize,
    /// Stroke vertices.
    pub points: usize,
    /// Visible fraction of the silhouette-class ink length.
    pub visible_fraction: f64,
}

/// A chain before visibility and filtering.
struct RawLine {
    class: StrokeClass,
    style: usize,
    samples: Vec<Sample>,
    /// Vertex ids whose triangles may not hide segment `i` (an edge's two ends: the faces it
    /// borders; a contour segment's four: their stars).
    skip: Vec<[u32; 4]>,
    closed: bool,
}

/// Draw one view of a preprocessed mesh.
pub fn render(model: &MeshModel, cam: &Camera, cfg: &MeshRenderConfig) -> (Drawing, MeshFrameStats) {
    let t_all = Instant::now();
    let mut st = MeshFrameStats::default();
    let t = Instant::now();
    let (lines, front) = extract_lines(model, cam, cfg, &mut st);
    st.seconds.chain = t.elapsed().as_secs_f64() - st.seconds.classify;

    let t = Instant::now();
    let zbuf = (cfg.visibility.method == VisibilityMethod::ZBuffer).then(|| ZBuffer::new(&model.mesh, cam));
    let oracle = VisibilityOracle {
        cam,
        bvh: &model.bvh,
        zbuf: zbuf.as_ref(),
        cfg: &cfg.visibility,
        offset: cfg.visibility.offset_edges * model.mean_edge,
    };
    let runs: Vec<(VisRuns, usize)> = lines
        .par_iter()
        .map(|l| visibility::chain_visibility(&l.samples, l.closed, &|i| l.skip[i.min(l.skip.len() - 1)], &oracle))
        .collect();
    st.visibility_queries = runs.iter().map(|r| r.1).sum();
    st.seconds.visibility = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let strokes: Vec<Stroke> = lines
        .par_iter()
        .zip(&runs)
        .map(|(l, (r, _))| {
            let fc = if l.class == StrokeClass::Feature { &cfg.crease_filter } else { &cfg.filter };
            let f = filter::filter(&l.samples, l.closed, fc);
            make_stroke(l.class, &f, l.closed, r)
        })
        .collect();
    st.seconds.filter = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let (dnear, dfar) = depth_range(model, cam);
    let mut marks = if cfg.hatching.marks.enabled {
        hatch_strokes(model, cam, &cfg.hatching, &oracle, dnear, dfar)
    } else {
        vec![]
    };
    st.hatch_marks = marks.len();
    if cfg.interior.enabled {
        marks.extend(interior_strokes(model, cam, cfg, &front, &oracle, dnear, dfar));
    }
    st.interior_strokes = marks.len() - st.hatch_marks;
    st.seconds.interior = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let crease_style = cfg
        .crease_style
        .unwrap_or(StrokeStyle { width_px: 0.7 * cfg.silhouette_style.width_px, ..cfg.silhouette_style });
    let styles = [cfg.silhouette_style, cfg.boundary_style.unwrap_or(cfg.silhouette_style), crease_style];
    // Cut overdrawn ink first (it splits strokes), carrying each piece's line for its style.
    let (mut strokes, from): (Vec<Stroke>, Vec<usize>) =
        remove_overdraw_indexed(strokes, &cfg.overdraw, Some((cam.width, cam.height))).into_iter().unzip();
    strokes.par_iter_mut().zip(&from).for_each(|(s, &li)| {
        let style = &styles[lines[li].style];
        let w: Vec<f64> = match style.mode {
            WidthMode::Constant => vec![1.0; s.points3.len()],
            // Curvature mode falls back to depth on meshes (no smooth radial curvature here).
            _ => s.points3.iter().map(|&x| 1.0 - (cam.project(x).depth - dnear) / (dfar - dnear).max(1e-300)).collect(),
        };
        stylize::set_widths(s, style, &w);
        stylize::outline(s, style);
    });
    // Interior marks under the outlines: draw them first.
    marks.append(&mut strokes);
    let strokes = marks;
    st.seconds.stylize = t.elapsed().as_secs_f64();

    st.points = strokes.iter().map(|s| s.points.len()).sum();
    let (vis, hid) = strokes
        .iter()
        .filter(|s| s.class() == StrokeClass::Silhouette)
        .fold((0.0, 0.0), |(a, b), s| (a + s.length_px(true), b + s.length_px(false)));
    st.visible_fraction = if vis + hid > 0.0 { vis / (vis + hid) } else { 0.0 };
    st.seconds.total = t_all.elapsed().as_secs_f64();
    (Drawing { camera: Some(*cam), strokes }, st)
}

/// §3.1 steps 1–2: classify edges (or extract contours) and chain them.
fn extract_lines(
    model: &MeshModel,
    cam: &Camera,
    cfg: &MeshRenderConfig,
    st: &mut MeshFrameStats,
) -> (Vec<RawLine>, Vec<bool>) {
    let t = Instant::now();
    let eb = &model.edges;
    let mesh = &model.mesh;
    let mut front = vec![];
    eb.front_faces(cam, &mut front);
    st.front_faces = front.iter().filter(|&&f| f).count();
    let crease = cfg.crease_angle_deg.to_radians();
    let classes = if cfg.contour == ContourMode::Interpolated && cfg.silhouettes {
        eb.classify_features(&front, crease)
    } else {
        eb.classify(&front, crease)
    };
    let contour = (cfg.silhouettes && cfg.contour == ContourMode::Interpolated).then(|| {
        let sharp = eb.sharp_faces(crease);
        contour::contour(mesh, &model.vertex_normals, &eb.topo.face_edges, Some(&sharp), cam)
    });
    st.silhouette_segments = match &contour {
        Some(c) => c.segments.len(),
        None => classes.silhouette.len(),
    };
    st.boundary_edges = classes.boundary.len();
    st.crease_edges = classes.crease.len();
    st.seconds.classify = t.elapsed().as_secs_f64();

    let mut lines = vec![];
    if let Some(c) = &contour {
        let node = |e: u32| contour::crossing(mesh, &c.g, eb.topo.edges[e as usize]);
        let npx = |e: u32| cam.project(node(e)).px;
        let (chains, cs) = chain_segments(&c.segments, &npx, &cfg.chain);
        add_stats(st, &cs);
        for ch in chains {
            let p3: Vec<DVec3> = ch.nodes.iter().map(|&e| node(e)).collect();
            let n = ch.nodes.len();
            let segs = if ch.closed { n } else { n.saturating_sub(1) }.max(1);
            let skip = (0..segs)
                .map(|i| {
                    let [a, b] = eb.topo.edges[ch.nodes[i % n] as usize];
                    let [c2, d] = eb.topo.edges[ch.nodes[(i + 1) % n] as usize];
                    [a, b, c2, d]
                })
                .collect();
            lines.push(RawLine {
                class: StrokeClass::Silhouette,
                style: 0,
                samples: samples(&p3, cam),
                skip,
                closed: ch.closed,
            });
        }
    }
    let vpx = |v: u32| cam.project(mesh.positions[v as usize]).px;
    let mut edge_lines = |edges: &[u32], class: StrokeClass, style: usize, st: &mut MeshFrameStats| {
        let segs: Vec<[u32; 2]> = edges.iter().map(|&e| eb.topo.edges[e as usize]).collect();
        let (chains, cs) = chain_segments(&segs, &vpx, &cfg.chain);
        add_stats(st, &cs);
        for c in chains {
            let p3: Vec<DVec3> = c.nodes.iter().map(|&v| mesh.positions[v as usize]).collect();
            let n = c.nodes.len();
            let segs = if c.closed { n } else { n.saturating_sub(1) }.max(1);
            let skip = (0..segs).map(|i| [c.nodes[i % n], c.nodes[(i + 1) % n], u32::MAX, u32::MAX]).collect();
            lines.push(RawLine { class, style, samples: samples(&p3, cam), skip, closed: c.closed });
        }
    };
    // With interpolated contours `classes.silhouette` holds only the sharp (crease) outlines.
    if cfg.silhouettes {
        edge_lines(&classes.silhouette, StrokeClass::Silhouette, 0, st);
    }
    if cfg.boundaries {
        edge_lines(&classes.boundary, StrokeClass::Silhouette, 1, st);
    }
    if cfg.creases {
        edge_lines(&classes.crease, StrokeClass::Feature, 2, st);
    }
    (lines, front)
}

fn add_stats(st: &mut MeshFrameStats, cs: &chain::ChainStats) {
    st.chains += cs.chains;
    st.closed_chains += cs.closed;
    st.gaps_joined += cs.gaps_joined;
}

/// Raw chain samples: projected points with their image arc length.
fn samples(p3: &[DVec3], cam: &Camera) -> Vec<Sample> {
    let mut s = 0.0;
    let mut last: Option<DVec2> = None;
    p3.iter()
        .map(|&p| {
            let px = cam.project(p).px;
            if let Some(l) = last {
                s += (px - l).length();
            }
            last = Some(px);
            Sample { px, p3: p, s }
        })
        .collect()
}

/// A stroke from filtered samples, with a vertex pair inserted at each visibility change.
fn make_stroke(class: StrokeClass, f: &[Sample], closed: bool, runs: &VisRuns) -> Stroke {
    let mut points = Vec::with_capacity(f.len() + 4);
    let mut points3 = Vec::with_capacity(f.len() + 4);
    let mut visible = Vec::with_capacity(f.len() + 4);
    let n = f.len();
    let segs = if closed { n } else { n.saturating_sub(1) };
    let mut push = |p: &Sample, v: bool| {
        points.push(p.px);
        points3.push(p.p3);
        visible.push(v);
    };
    for i in 0..n {
        let a = f[i];
        let va = runs.at(a.s);
        push(&a, va);
        if i < segs {
            let b = if i + 1 < n { f[i + 1] } else { Sample { s: f[0].s + runs.period, ..f[0] } };
            let vb = runs.at(b.s);
            if va != vb && (b.s - a.s).abs() > 0.0 {
                // The toggle between a and b (first one found in s order).
                let (lo, hi) = if a.s < b.s { (a.s, b.s) } else { (b.s, a.s) };
                let per = if runs.period.is_finite() { runs.period } else { 0.0 };
                let shift = if per > 0.0 { (lo / per).floor() * per } else { 0.0 };
                let t = runs
                    .toggles
                    .iter()
                    .flat_map(|&t| [t + shift, t + shift + per])
                    .find(|&t| t > lo && t <= hi)
                    .unwrap_or(0.5 * (lo + hi));
                let u = ((t - a.s) / (b.s - a.s)).clamp(0.0, 1.0);
                let m = a * (1.0 - u) + b * u;
                push(&m, va);
                push(&m, vb);
            }
        }
    }
    Stroke { class: Some(class), points, points3, width: vec![], visible, closed, fills: vec![], hidden_fills: vec![] }
}

/// Depth range of the model's bounding sphere seen from the camera.
fn depth_range(model: &MeshModel, cam: &Camera) -> (f64, f64) {
    let (lo, hi) = model.mesh.bounds();
    let c = cam.project(0.5 * (lo + hi)).depth;
    let r = 0.5 * model.diagonal;
    ((c - r).max(1e-9), c + r)
}

/// §3.2: one stroke per selected, front-facing, visible edge.
fn interior_strokes(
    model: &MeshModel,
    cam: &Camera,
    cfg: &MeshRenderConfig,
    front: &[bool],
    oracle: &VisibilityOracle,
    dnear: f64,
    dfar: f64,
) -> Vec<Stroke> {
    let eb = &model.edges;
    let ic = &cfg.interior;
    let ne = eb.topo.len();
    let style = ic.style;
    (0..ne.div_ceil(edge_buffer::CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut out = vec![];
            for e in c * edge_buffer::CHUNK..((c + 1) * edge_buffer::CHUNK).min(ne) {
                if !ic.selects(&model.measures, e, model.diagonal)
                    || !eb.topo.faces(e).iter().any(|&f| front[f as usize])
                {
                    continue;
                }
                let [a, b] = eb.topo.edges[e];
                let (pa, pb) = (model.mesh.positions[a as usize], model.mesh.positions[b as usize]);
                let mid = 0.5 * (pa + pb);
                if !oracle.visible(mid, &[a, b]) {
                    continue;
                }
                let depth_t = (cam.project(mid).depth - dnear) / (dfar - dnear).max(1e-300);
                let w = ic.weight(&model.measures, e, model.diagonal, depth_t);
                let mut s = Stroke {
                    class: Some(StrokeClass::Interior),
                    points: vec![cam.project(pa).px, cam.project(pb).px],
                    points3: vec![pa, pb],
                    width: vec![],
                    visible: vec![true, true],
                    closed: false,
                    fills: vec![],
                    hidden_fills: vec![],
                };
                stylize::set_widths(&mut s, &style, &[w, w]);
                stylize::outline(&mut s, &style);
                out.push(s);
            }
            out
        })
        .collect::<Vec<_>>()
        .concat()
}

/// Hatching marks and stipple dots at every `stride`-th front-facing, visible vertex.
fn hatch_strokes(
    model: &MeshModel,
    cam: &Camera,
    hc: &HatchConfig,
    oracle: &VisibilityOracle,
    dnear: f64,
    dfar: f64,
) -> Vec<Stroke> {
    use nib_render::interior::{selected, Direction, Measure};
    let mc = &hc.marks;
    let nv = model.mesh.positions.len();
    let stride = nv.div_ceil(hc.max_marks.max(1)).max(1);
    let n = nv.div_ceil(stride);
    let size = model.diagonal;
    let curv = model.curvatures().0;
    let mark_style = StrokeStyle {
        width_px: mc.width_px,
        min_width_px: mc.width_px,
        mode: WidthMode::Constant,
        taper_px: 0.3 * mc.length_px,
        smooth: 0,
        ink: stylize::Ink::Filled,
        ..StrokeStyle::default()
    };
    (0..n)
        .into_par_iter()
        .with_min_len(256)
        .flat_map_iter(|i| {
            let v = i * stride;
            let x = model.mesh.positions[v];
            let c = &curv[v];
            let view = cam.view_dir(x);
            let ndv = c.normal.dot(view);
            let mut out: Vec<Stroke> = vec![];
            if ndv >= 0.0 {
                return out.into_iter();
            }
            let m = match mc.measure {
                Measure::Depth => 1.0 - (cam.project(x).depth - dnear) / (dfar - dnear).max(1e-300),
                Measure::Silhouette => 1.0 - ndv.abs(),
                Measure::Curvature => {
                    let g = c.mean().abs();
                    g / (g + 1.0 / size)
                }
                Measure::Light => {
                    let l = hc.light_dir.map(|d| d.normalize_or_zero()).unwrap_or(-view);
                    1.0 - c.normal.dot(l).max(0.0)
                }
            }
            .clamp(0.0, 1.0);
            if !selected(m, i, n, mc.lower, mc.upper) || !oracle.visible(x, &[v as u32]) {
                return out.into_iter();
            }
            let dirs: Vec<DVec3> = match mc.direction {
                Direction::Contour => vec![c.normal.cross(view).normalize_or(c.d1)],
                Direction::First => vec![c.d1],
                Direction::Second => vec![c.d2],
                Direction::Cross => vec![c.d1, c.d2],
                Direction::Stipple => vec![],
            };
            if dirs.is_empty() {
                let px = cam.project(x).px;
                out.push(Stroke {
                    class: Some(StrokeClass::Stipple),
                    points: vec![px],
                    points3: vec![x],
                    width: vec![mc.width_px],
                    visible: vec![true],
                    closed: false,
                    fills: vec![stylize::dot(px, 0.5 * mc.width_px)],
                    hidden_fills: vec![],
                });
            }
            for t in dirs {
                let kn = c.normal_curvature(t);
                let mut h = 0.5 * mc.length_px * cam.world_per_px(x);
                if mc.length_by_curvature {
                    h /= 1.0 + kn.abs() * h;
                }
                let pts: Vec<DVec3> = if mc.curved {
                    (0..=6)
                        .map(|j| {
                            let s = -h + 2.0 * h * j as f64 / 6.0;
                            x + t * s - c.normal * (0.5 * kn * s * s)
                        })
                        .collect()
                } else {
                    vec![x - t * h, x + t * h]
                };
                let k = pts.len();
                let mut s = Stroke {
                    class: Some(StrokeClass::Interior),
                    points: pts.iter().map(|&p| cam.project(p).px).collect(),
                    points3: pts,
                    width: vec![],
                    visible: vec![true; k],
                    closed: false,
                    fills: vec![],
                    hidden_fills: vec![],
                };
                stylize::set_widths(&mut s, &mark_style, &vec![1.0; k]);
                stylize::outline(&mut s, &mark_style);
                out.push(s);
            }
            out.into_iter()
        })
        .collect()
}

/// 4-to-1 midpoint subdivision (each triangle split at its edge midpoints): 4× the faces with
/// the same shape, for building benchmark meshes of [FT] Table 3.1 sizes.
pub fn subdivide(mesh: &Mesh) -> Mesh {
    let topo = Topology::new(&mesh.triangles, mesh.positions.len());
    let nv = mesh.positions.len() as u32;
    let mut positions = mesh.positions.clone();
    positions.extend(topo.edges.iter().map(|&[a, b]| 0.5 * (mesh.positions[a as usize] + mesh.positions[b as usize])));
    let mut triangles = Vec::with_capacity(4 * mesh.triangles.len());
    for (t, fe) in mesh.triangles.iter().zip(&topo.face_edges) {
        // m[k] is the midpoint of corner k → k+1.
        let m = fe.map(|e| nv + e);
        triangles.push([t[0], m[0], m[2]]);
        triangles.push([t[1], m[1], m[0]]);
        triangles.push([t[2], m[2], m[1]]);
        triangles.push([m[0], m[1], m[2]]);
    }
    Mesh::new(positions, triangles)
}

/// Loop subdivision (Loop 1987): 4× the faces, and a smoother surface — benchmark meshes
/// whose silhouettes behave like those of a fine scan. Boundary and non-manifold edges get
/// their midpoint; vertices on them keep their position.
pub fn loop_subdivide(mesh: &Mesh) -> Mesh {
    let topo = Topology::new(&mesh.triangles, mesh.positions.len());
    let p = &mesh.positions;
    let nv = p.len();
    // Vertex rule over manifold interior vertices.
    let mut sum = vec![DVec3::ZERO; nv];
    let mut deg = vec![0u32; nv];
    let mut fixed = vec![false; nv];
    for (e, &[a, b]) in topo.edges.iter().enumerate() {
        let (a, b) = (a as usize, b as usize);
        sum[a] += p[b];
        sum[b] += p[a];
        deg[a] += 1;
        deg[b] += 1;
        if topo.faces(e).len() != 2 {
            fixed[a] = true;
            fixed[b] = true;
        }
    }
    let mut positions: Vec<DVec3> = (0..nv)
        .map(|v| {
            let n = deg[v] as f64;
            if fixed[v] || deg[v] < 3 {
                return p[v];
            }
            let beta = if deg[v] == 3 { 3.0 / 16.0 } else { 3.0 / (8.0 * n) };
            p[v] * (1.0 - n * beta) + sum[v] * beta
        })
        .collect();
    // Edge rule: 3/8 of the ends, 1/8 of the two far vertices.
    positions.extend(topo.edges.iter().enumerate().map(|(e, &[a, b])| {
        let fs = topo.faces(e);
        let mid = 0.5 * (p[a as usize] + p[b as usize]);
        if fs.len() != 2 {
            return mid;
        }
        let far = |f: u32| {
            let t = mesh.triangles[f as usize];
            p[t.iter().copied().find(|&i| i != a && i != b).unwrap_or(a) as usize]
        };
        0.75 * mid + 0.125 * (far(fs[0]) + far(fs[1]))
    }));
    let mut m = subdivide(mesh);
    m.positions = positions;
    m
}

/// Subdivide (Loop) until the mesh has at least `min_triangles` triangles (at most 8 rounds).
pub fn subdivide_to(mesh: &Mesh, min_triangles: usize) -> Mesh {
    let mut m = mesh.clone();
    for _ in 0..8 {
        if m.triangles.len() >= min_triangles || m.triangles.is_empty() {
            break;
        }
        m = loop_subdivide(&m);
    }
    m
}
