//! nib scene files: a sandboxed [Rhai](https://rhai.rs) script that describes a scene.
//!
//! A scene file is a short program: variables, loops and functions build the model (so a
//! 13,000-primitive stalagmite is a few lines), and its last expression is `scene(#{ ... })`.
//! The full reference is `docs/scene-format.md`. Example:
//!
//! ```text
//! // A peanut: two points blended ([F05] Table 1, 3 nodes).
//! let model = blend([point([-0.45, 0, 0], 1.0), point([0.45, 0, 0], 1.0)]);
//! scene(#{
//!     model: model,
//!     camera: camera(#{ eye: [0, 0.8, 4], target: [0, 0, 0], fov: 35, width: 800, height: 600 }),
//!     seed: 1,
//! })
//! ```
//!
//! Sandbox: the engine has no module loading (`import` is compiled out), no `eval`, and
//! nothing in it can reach files, the network or the clock. Run time is bounded by an
//! operation budget and a wall-clock limit, memory by caps on strings, arrays, maps, call depth
//! and the number of model nodes. Every error names the file, line and column.
#![warn(missing_docs)]

use glam::{DMat3, DQuat, DVec3};
use nib_field::model::{BlobPrim, Falloff, Family, Model, Node, Op, SdfPrim, Skeleton, Warp};
use nib_render::feature_lines::StraddleMode;
use nib_render::interior::{Direction, InteriorConfig, Measure};
use nib_render::particles::Density;
use nib_render::stylize::{Ink, StrokeStyle, WidthMode};
use nib_render::{Camera, HiddenLines, Light, Projection, RenderConfig, Scene};
use rhai::{Array, Dynamic, Engine, EvalAltResult, Map, NativeCallContext, Position};
mod points;
pub mod sources;

use std::cell::Cell;
use std::rc::Rc;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A scene-file error with its place.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{}: {message}", place(*.line, *.column))]
pub struct SceneError {
    /// File name as given.
    pub file: String,
    /// 1-based line (0 when unknown).
    pub line: usize,
    /// 1-based column (0 when unknown).
    pub column: usize,
    /// What went wrong and what was expected.
    pub message: String,
}

/// `:line:column`, or nothing when the place is unknown (e.g. a `--set` value).
fn place(line: usize, column: usize) -> String {
    match (line, column) {
        (0, _) => String::new(),
        (l, 0) => format!(":{l}"),
        (l, c) => format!(":{l}:{c}"),
    }
}

/// Sandbox limits.
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// Script operations (Rhai's step counter).
    pub max_operations: u64,
    /// Wall-clock time for running the script.
    pub max_time: Duration,
    /// Model nodes the script may create.
    pub max_nodes: usize,
    /// Elements in one array.
    pub max_array: usize,
    /// Function call depth.
    pub max_call_depth: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_operations: 200_000_000,
            max_time: Duration::from_secs(20),
            max_nodes: 2_000_000,
            max_array: 2_000_000,
            max_call_depth: 64,
        }
    }
}

/// A model subtree as the script sees it.
#[derive(Clone)]
pub struct SNode {
    node: Rc<Node>,
    family: Family,
}

impl SNode {
    fn take(self) -> Node {
        Rc::try_unwrap(self.node).unwrap_or_else(|rc| (*rc).clone())
    }
}

/// The value of `scene(#{...})`: everything but the file-based models, which are loaded after
/// the script has run.
#[derive(Clone)]
pub struct SceneSpec {
    pending: Rc<Pending>,
}

/// What the scene's model is. (Built once per load: the variants' sizes do not matter.)
#[derive(Clone)]
#[allow(clippy::large_enum_variant)]
enum Subject {
    Tree(Arc<Model>),
    Mesh(sources::SMesh),
    Hrbf(sources::SHrbf),
}

#[derive(Clone)]
struct Pending {
    subject: Subject,
    camera: Camera,
    /// Frame the model from this direction once its bounds are known.
    fit: Option<DVec3>,
    lights: Vec<Light>,
    config: RenderConfig,
    seed: u64,
    nodes: usize,
    technique: Technique,
    points: Option<(nib_points::PointsConfig, points::Seeds)>,
}

/// Which drawing technique renders the scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Technique {
    /// Traced strokes: silhouettes, feature lines, interior marks ([F05]).
    #[default]
    Strokes,
    /// Render points: stippling and hatching with tone ([VB10]).
    Points,
}

/// A scene drawn with the [VB10] point pipeline.
#[derive(Clone, Debug)]
pub struct PointsScene {
    /// The surface, camera, lights and seed (its `config` is unused but for styles).
    pub scene: Scene,
    /// Point pipeline settings.
    pub config: nib_points::PointsConfig,
}

/// A scene whose model is a polygonal mesh ([FT] Ch. 3).
#[derive(Clone)]
pub struct MeshScene {
    /// The preprocessed mesh.
    pub model: Arc<nib_mesh::MeshModel>,
    /// The camera.
    pub camera: Camera,
    /// Mesh pipeline settings (stroke styles from the scene map).
    pub config: nib_mesh::MeshRenderConfig,
    /// Seed.
    pub seed: u64,
    /// Seconds spent loading and preprocessing.
    pub preprocess_seconds: f64,
}

/// Everything a scene file describes, for whichever pipeline draws it. (Built once per load:
/// the variants' sizes do not matter.)
#[derive(Clone)]
#[allow(clippy::large_enum_variant)]
pub enum Document {
    /// An implicit surface drawn with traced strokes.
    Strokes(Scene),
    /// An implicit surface drawn with render points.
    Points(PointsScene),
    /// A mesh.
    Mesh(MeshScene),
}

/// A loaded scene and what loading its data files reported (repairs, dropped samples).
#[derive(Clone)]
pub struct Loaded {
    /// The scene.
    pub document: Document,
    /// One line per warning, each naming its file.
    pub warnings: Vec<String>,
}

/// A camera value made by `camera(#{...})`.
#[derive(Clone)]
pub struct SCamera(Camera, Option<DVec3>);

/// A light value made by `light(...)`.
#[derive(Clone)]
pub struct SLight(Light);

type R<T> = Result<T, Box<EvalAltResult>>;

fn err<T>(msg: impl Into<String>) -> R<T> {
    Err(msg.into().into())
}

fn num(d: &Dynamic, what: &str) -> R<f64> {
    if let Some(f) = d.clone().try_cast::<f64>() {
        if f.is_finite() {
            return Ok(f);
        }
        return err(format!("{what}: expected a finite number, found {f}"));
    }
    if let Some(i) = d.clone().try_cast::<i64>() {
        return Ok(i as f64);
    }
    err(format!("{what}: expected a number, found {}", d.type_name()))
}

fn positive(d: &Dynamic, what: &str) -> R<f64> {
    let v = num(d, what)?;
    if v > 0.0 {
        Ok(v)
    } else {
        err(format!("{what}: expected a positive number, found {v}"))
    }
}

fn vec3(d: &Dynamic, what: &str) -> R<DVec3> {
    let Some(a) = d.clone().try_cast::<Array>() else {
        return err(format!("{what}: expected [x, y, z], found {}", d.type_name()));
    };
    if a.len() != 3 {
        return err(format!("{what}: expected [x, y, z] (3 numbers), found {} elements", a.len()));
    }
    Ok(DVec3::new(num(&a[0], what)?, num(&a[1], what)?, num(&a[2], what)?))
}

fn unit(d: &Dynamic, what: &str) -> R<DVec3> {
    let v = vec3(d, what)?;
    let l = v.length();
    if l > 1e-12 {
        Ok(v / l)
    } else {
        err(format!("{what}: expected a non-zero direction"))
    }
}

fn string(d: &Dynamic, what: &str) -> R<String> {
    d.clone()
        .into_immutable_string()
        .map(|s| s.to_string())
        .or_else(|t| err(format!("{what}: expected a string, found {t}")))
}

fn int(d: &Dynamic, what: &str, lo: i64, hi: i64) -> R<i64> {
    let Some(i) = d.clone().try_cast::<i64>() else {
        return err(format!("{what}: expected an integer, found {}", d.type_name()));
    };
    if i < lo || i > hi {
        return err(format!("{what}: expected an integer in {lo}..={hi}, found {i}"));
    }
    Ok(i)
}

fn bool_of(d: &Dynamic, what: &str) -> R<bool> {
    d.as_bool().or_else(|t| err(format!("{what}: expected true or false, found {t}")))
}

/// Checks a map's keys against the allowed ones.
fn check_keys(m: &Map, what: &str, allowed: &[&str]) -> R<()> {
    for k in m.keys() {
        if !allowed.contains(&k.as_str()) {
            return err(format!("{what}: unknown field `{k}` (expected one of: {})", allowed.join(", ")));
        }
    }
    Ok(())
}

fn node_of(d: &Dynamic, what: &str) -> R<SNode> {
    d.clone()
        .try_cast::<SNode>()
        .map_or_else(|| err(format!("{what}: expected a model node, found {}", d.type_name())), Ok)
}

struct Ctx {
    nodes: Cell<usize>,
    max_nodes: usize,
}

impl Ctx {
    fn count(&self, n: usize) -> R<()> {
        let c = self.nodes.get() + n;
        self.nodes.set(c);
        if c > self.max_nodes {
            return err(format!("model too large: more than {} nodes", self.max_nodes));
        }
        Ok(())
    }
}

fn blob(ctx: &Ctx, skeleton: Skeleton, r: &Dynamic, opts: Option<&Map>) -> R<SNode> {
    ctx.count(1)?;
    let radius = positive(r, "radius of influence")?;
    let mut p = BlobPrim { skeleton, radius, strength: 1.0, falloff: Falloff::Wyvill };
    if let Some(m) = opts {
        check_keys(m, "primitive options", &["strength", "falloff"])?;
        if let Some(s) = m.get("strength") {
            p.strength = num(s, "strength")?;
        }
        if let Some(f) = m.get("falloff") {
            p.falloff = match string(f, "falloff")?.as_str() {
                "wyvill" => Falloff::Wyvill,
                "soft" => Falloff::Soft,
                other => return err(format!("falloff: expected \"wyvill\" or \"soft\", found \"{other}\"")),
            };
        }
    }
    Ok(SNode { node: Rc::new(Node::Blob(p)), family: Family::Blob })
}

fn sdf(ctx: &Ctx, p: SdfPrim) -> R<SNode> {
    ctx.count(1)?;
    Ok(SNode { node: Rc::new(Node::Sdf(p)), family: Family::Sdf })
}

fn kids_of(list: &Array, what: &str) -> R<(Vec<Node>, Family)> {
    if list.is_empty() {
        return err(format!("{what}: expected at least one child"));
    }
    let mut fam = None;
    let mut out = Vec::with_capacity(list.len());
    for (i, d) in list.iter().enumerate() {
        let n = node_of(d, &format!("{what} child {i}"))?;
        match fam {
            None => fam = Some(n.family),
            Some(f) if f != n.family => {
                return err(format!(
                    "{what}: cannot combine BlobTree and SDF nodes in one operator (child {i} differs from child 0)"
                ))
            }
            _ => {}
        }
        out.push(n.take());
    }
    Ok((out, fam.unwrap()))
}

fn op(ctx: &Ctx, o: Op, list: &Array, what: &str, only: Option<Family>) -> R<SNode> {
    let (kids, fam) = kids_of(list, what)?;
    if let Some(f) = only {
        if f != fam {
            let want = if f == Family::Blob { "BlobTree" } else { "SDF" };
            return err(format!("{what}: only combines {want} nodes"));
        }
    }
    ctx.count(1)?;
    Ok(SNode { node: Rc::new(Node::op(o, kids, fam)), family: fam })
}

fn transform(ctx: &Ctx, n: SNode, m: DMat3, t: DVec3, what: &str) -> R<SNode> {
    ctx.count(1)?;
    let fam = n.family;
    match Node::transform(m, t, n.take()) {
        Some(node) => Ok(SNode { node: Rc::new(node), family: fam }),
        None => err(format!("{what}: the transform is singular")),
    }
}

fn warp(ctx: &Ctx, n: SNode, w: Warp) -> R<SNode> {
    ctx.count(1)?;
    let fam = n.family;
    Ok(SNode { node: Rc::new(Node::Warp(w, Box::new(n.take()))), family: fam })
}

fn camera(m: &Map) -> R<SCamera> {
    check_keys(m, "camera", &["eye", "view", "target", "up", "fov", "width", "height", "projection", "view_height"])?;
    let mut c = Camera::default();
    let get = |k: &str| m.get(k);
    // `view` instead of `eye`: look along `-view` at the model, framed once its bounds are known.
    let fit = match (get("eye"), get("view")) {
        (Some(v), None) => {
            c.eye = vec3(v, "camera.eye")?;
            None
        }
        (None, Some(v)) => Some(unit(v, "camera.view")?),
        (Some(_), Some(_)) => return err("camera: give either `eye` or `view` (a direction to frame the model from)"),
        (None, None) => return err("camera: missing field `eye` (expected [x, y, z]) or `view` (a direction)"),
    };
    if let Some(v) = get("target") {
        c.target = vec3(v, "camera.target")?;
    }
    if let Some(v) = get("up") {
        c.up = unit(v, "camera.up")?;
    }
    if let Some(v) = get("width") {
        c.width = int(v, "camera.width", 1, 16384)? as u32;
    }
    if let Some(v) = get("height") {
        c.height = int(v, "camera.height", 1, 16384)? as u32;
    }
    let proj = match get("projection") {
        Some(v) => string(v, "camera.projection")?,
        None => "perspective".into(),
    };
    c.projection = match proj.as_str() {
        "perspective" => {
            let fov = match get("fov") {
                Some(v) => num(v, "camera.fov")?,
                None => 35.0,
            };
            if !(fov > 0.0 && fov < 179.0) {
                return err(format!("camera.fov: expected degrees in (0, 179), found {fov}"));
            }
            Projection::Perspective { fov_y_deg: fov }
        }
        "orthographic" => {
            let h = match get("view_height") {
                Some(v) => positive(v, "camera.view_height")?,
                None => return err("camera: orthographic projection needs `view_height` (world units)"),
            };
            Projection::Orthographic { height: h }
        }
        other => {
            return err(format!("camera.projection: expected \"perspective\" or \"orthographic\", found \"{other}\""))
        }
    };
    if fit.is_some() {
        c.eye = c.target + DVec3::Z;
    } else if (c.eye - c.target).length() < 1e-12 {
        return err("camera: `eye` and `target` must differ");
    }
    Ok(SCamera(c, fit))
}

const SCENE_KEYS: &[&str] = &[
    "model",
    "camera",
    "lights",
    "seed",
    "iso",
    "particles",
    "density",
    "relax_steps",
    "particle_rest",
    "seed_threshold",
    "step_px",
    "fallback_px",
    "fallback_frames",
    "fallback_frames_max",
    "fallback_border_px",
    "prune_hidden_px",
    "junctions",
    "link_px",
    "width",
    "min_width",
    "width_mode",
    "taper",
    "march_step",
    "interior",
    "ink",
    "feature_ink",
    "period",
    "features",
    "feature_image_seeds",
    "straddle",
    "hidden",
    "surfel_scale",
    "surfel_ribbons",
    "surfel_curved",
    "surfel_verify",
    "overdraw_px",
    "technique",
    "points",
];

fn ink(v: &Dynamic, what: &str) -> R<Ink> {
    Ok(match string(v, what)?.as_str() {
        "filled" => Ink::Filled,
        "serrated" => Ink::Serrated,
        "serrated_random" => Ink::SerratedRandom,
        "serrated_filled" => Ink::SerratedFilled,
        "stippled" => Ink::Stippled,
        "double" => Ink::DoubleLine,
        o => {
            return err(format!(
                "{what}: expected \"filled\", \"serrated\", \"serrated_random\", \"serrated_filled\", \"stippled\" or \"double\", found \"{o}\""
            ))
        }
    })
}

fn interior(m: &Map) -> R<InteriorConfig> {
    check_keys(
        m,
        "scene.interior",
        &["measure", "lower", "upper", "direction", "length", "length_by_curvature", "curved", "width", "enabled"],
    )?;
    let mut c = InteriorConfig { enabled: true, ..InteriorConfig::default() };
    for (k, v) in m.iter() {
        let what = format!("scene.interior.{k}");
        match k.as_str() {
            "measure" => {
                c.measure = match string(v, &what)?.as_str() {
                    "depth" => Measure::Depth,
                    "silhouette" => Measure::Silhouette,
                    "curvature" => Measure::Curvature,
                    "light" => Measure::Light,
                    o => {
                        return err(format!(
                            "{what}: expected \"depth\", \"silhouette\", \"curvature\" or \"light\", found \"{o}\""
                        ))
                    }
                }
            }
            "direction" => {
                c.direction = match string(v, &what)?.as_str() {
                    "contour" => Direction::Contour,
                    "first" => Direction::First,
                    "second" => Direction::Second,
                    "cross" => Direction::Cross,
                    "stipple" => Direction::Stipple,
                    o => {
                        return err(format!(
                        "{what}: expected \"contour\", \"first\", \"second\", \"cross\" or \"stipple\", found \"{o}\""
                    ))
                    }
                }
            }
            "lower" => c.lower = num(v, &what)?,
            "upper" => c.upper = num(v, &what)?,
            "length" => c.length_px = positive(v, &what)?,
            "width" => c.width_px = positive(v, &what)?,
            "curved" => c.curved = v.as_bool().or_else(|_| err(format!("{what}: expected true or false")))?,
            "length_by_curvature" => {
                c.length_by_curvature = v.as_bool().or_else(|_| err(format!("{what}: expected true or false")))?
            }
            "enabled" => c.enabled = v.as_bool().or_else(|_| err(format!("{what}: expected true or false")))?,
            _ => {}
        }
    }
    if c.lower > c.upper {
        return err(format!("scene.interior: `lower` ({}) must not exceed `upper` ({})", c.lower, c.upper));
    }
    Ok(c)
}

fn scene(m: &Map) -> R<SceneSpec> {
    check_keys(m, "scene", SCENE_KEYS)?;
    let model = match m.get("model") {
        Some(d) => {
            if let Some(x) = d.clone().try_cast::<sources::SMesh>() {
                Err(Subject::Mesh(x))
            } else if let Some(x) = d.clone().try_cast::<sources::SHrbf>() {
                Err(Subject::Hrbf(x))
            } else {
                Ok(node_of(d, "scene.model")?)
            }
        }
        None => return err("scene: missing field `model` (expected a model node, mesh(...) or hrbf(...))"),
    };
    let camera = match m.get("camera") {
        Some(d) => d.clone().try_cast::<SCamera>().map_or_else(
            || err(format!("scene.camera: expected camera(#{{...}}), found {}", d.type_name())),
            |c| Ok((c.0, c.1)),
        )?,
        None => return err("scene: missing field `camera` (expected camera(#{...}))"),
    };
    let mut lights = vec![];
    if let Some(d) = m.get("lights") {
        let Some(a) = d.clone().try_cast::<Array>() else {
            return err("scene.lights: expected an array of light(...)");
        };
        for (i, l) in a.iter().enumerate() {
            match l.clone().try_cast::<SLight>() {
                Some(l) => lights.push(l.0),
                None => return err(format!("scene.lights[{i}]: expected light(...), found {}", l.type_name())),
            }
        }
    }
    let mut cfg = RenderConfig::default();
    let mut seed = 1u64;
    let mut iso = None;
    for (k, v) in m.iter() {
        let what = format!("scene.{k}");
        match k.as_str() {
            "seed" => seed = int(v, &what, 0, i64::MAX)? as u64,
            "iso" => iso = Some(num(v, &what)?),
            "particles" => cfg.particles.count = int(v, &what, 1, 10_000_000)? as usize,
            "relax_steps" => cfg.particles.init_steps = int(v, &what, 0, 10_000)? as usize,
            "particle_rest" => {
                let f = num(v, &what)?;
                if f.is_nan() || !(0.0..1.0).contains(&f) {
                    return err(format!(
                        "{what}: expected 0 (particles never rest) to below 1 (of the repulsion radius), found {f}"
                    ));
                }
                cfg.particles.still = f;
            }
            "density" => {
                cfg.particles.density = match string(v, &what)?.as_str() {
                    "uniform" => Density::Uniform,
                    "curvature" => Density::Curvature,
                    "depth" => Density::Depth,
                    o => {
                        return err(format!("{what}: expected \"uniform\", \"curvature\" or \"depth\", found \"{o}\""))
                    }
                }
            }
            "seed_threshold" => cfg.silhouette.seed_threshold = positive(v, &what)?,
            "step_px" => cfg.silhouette.step_px = positive(v, &what)?,
            "fallback_px" => {
                let f = num(v, &what)?;
                if f < 0.0 {
                    return err(format!("{what}: expected ≥ 0 (0 disables the fallback), found {f}"));
                }
                cfg.silhouette.fallback_px = f;
            }
            "fallback_frames" => cfg.silhouette.fallback_frames = int(v, &what, 1, 1_000)? as usize,
            "fallback_frames_max" => cfg.silhouette.fallback_frames_max = int(v, &what, 1, 1_000)? as usize,
            "fallback_border_px" => {
                let f = num(v, &what)?;
                if f.is_nan() || f < 0.0 {
                    return err(format!("{what}: expected ≥ 0 (0 scans only the dealt stripes), found {f}"));
                }
                cfg.silhouette.fallback_border_px = f;
            }
            "prune_hidden_px" => {
                let f = num(v, &what)?;
                if f.is_nan() || f < 0.0 {
                    return err(format!("{what}: expected ≥ 0 (0 traces every hidden contour), found {f}"));
                }
                cfg.silhouette.prune_hidden_px = f;
            }
            "junctions" => {
                cfg.silhouette.junctions = v.as_bool().or_else(|_| err(format!("{what}: expected true or false")))?
            }
            "link_px" => cfg.silhouette.link_px = positive(v, &what)?,
            "width" => cfg.style.width_px = positive(v, &what)?,
            "min_width" => cfg.style.min_width_px = positive(v, &what)?,
            "taper" => cfg.style.taper_px = num(v, &what)?.max(0.0),
            "width_mode" => {
                cfg.style.mode = match string(v, &what)?.as_str() {
                    "constant" => WidthMode::Constant,
                    "depth" => WidthMode::Depth,
                    "curvature" => WidthMode::Curvature,
                    o => {
                        return err(format!("{what}: expected \"constant\", \"depth\" or \"curvature\", found \"{o}\""))
                    }
                }
            }
            "march_step" => cfg.march_step = Some(positive(v, &what)?),
            "ink" => cfg.style.ink = ink(v, &what)?,
            "period" => cfg.style.period_px = positive(v, &what)?,
            "features" => {
                cfg.features.enabled = v.as_bool().or_else(|_| err(format!("{what}: expected true or false")))?
            }
            "feature_image_seeds" => {
                cfg.features.image_seeds = v.as_bool().or_else(|_| err(format!("{what}: expected true or false")))?
            }
            "straddle" => {
                cfg.features.mode = match string(v, &what)?.as_str() {
                    "tree" => StraddleMode::Tree,
                    "angle" => StraddleMode::BlackBox,
                    o => return err(format!("{what}: expected \"tree\" or \"angle\", found \"{o}\"")),
                }
            }
            "hidden" => {
                cfg.hidden = match string(v, &what)?.as_str() {
                    "raycast" => HiddenLines::RayCast,
                    "surfel" => HiddenLines::Surfel,
                    o => return err(format!("{what}: expected \"raycast\" or \"surfel\", found \"{o}\"")),
                }
            }
            "surfel_scale" => cfg.surfels.radius_scale = positive(v, &what)?,
            "surfel_ribbons" => cfg.surfels.contour_ribbons = bool_of(v, &what)?,
            "surfel_curved" => cfg.surfels.curved = bool_of(v, &what)?,
            "surfel_verify" => cfg.surfels.verify_rays = bool_of(v, &what)?,
            "overdraw_px" => {
                let px = num(v, &what)?;
                if px < 0.0 {
                    return err(format!("{what}: expected 0 (off) or a positive number of pixels, found {px}"));
                }
                cfg.overdraw.within_px = px;
            }
            "interior" => {
                let Some(im) = v.clone().try_cast::<Map>() else {
                    return err(format!("{what}: expected #{{ measure: …, direction: …, … }}"));
                };
                cfg.interior = interior(&im)?;
            }
            _ => {}
        }
    }
    if let Some(v) = m.get("feature_ink") {
        cfg.feature_style = Some(StrokeStyle { ink: ink(v, "scene.feature_ink")?, ..cfg.style });
    }
    let technique = match m.get("technique") {
        None => Technique::Strokes,
        Some(v) => match string(v, "scene.technique")?.as_str() {
            "strokes" => Technique::Strokes,
            "points" => Technique::Points,
            o => return err(format!("scene.technique: expected \"strokes\" or \"points\", found \"{o}\"")),
        },
    };
    let points = match m.get("points") {
        None => None,
        Some(v) => match v.clone().try_cast::<Map>() {
            Some(pm) => Some(points::points_config(&pm, seed)?),
            None => return err("scene.points: expected #{ stipple_levels: …, hatch: …, … }"),
        },
    };
    let (subject, nodes) = match model {
        Ok(tree) => {
            let nodes = tree.node.count();
            let family = tree.family;
            let model = Model::new(tree.take(), family, iso);
            let b = nib_field::Field::bounds(&model);
            if b.is_empty() {
                return err("scene.model: the model is empty (its bounds contain no point)");
            }
            if !b.is_finite() {
                return err(
                    "scene.model: the model is unbounded (e.g. a bare plane); intersect it with a bounded shape",
                );
            }
            (Subject::Tree(Arc::new(model)), nodes)
        }
        Err(Subject::Mesh(mesh)) if technique == Technique::Points => {
            return err(format!(
                "scene.technique: \"points\" needs an implicit surface; to stipple the mesh `{}`, fit it: hrbf(\"{}\")",
                mesh.path, mesh.path
            ))
        }
        Err(other) => (other, 1),
    };
    Ok(SceneSpec {
        pending: Rc::new(Pending {
            subject,
            camera: camera.0,
            fit: camera.1,
            lights,
            config: cfg,
            seed,
            nodes,
            technique,
            points,
        }),
    })
}

fn build_engine(limits: &Limits, ctx: Rc<Ctx>, overrides: Rc<Vec<(String, Dynamic)>>) -> Engine {
    let mut e = Engine::new();
    e.set_max_operations(limits.max_operations);
    e.set_max_call_levels(limits.max_call_depth);
    e.set_max_expr_depths(128, 128);
    e.set_max_string_size(1 << 20);
    e.set_max_array_size(limits.max_array);
    e.set_max_map_size(10_000);
    e.disable_symbol("eval");
    e.on_print(|_| {});
    e.on_debug(|_, _, _| {});
    let start = Instant::now();
    let max_time = limits.max_time;
    // The clock is read every 4096 operations: read on every one, it was a tenth of loading
    // the stalagmite's 13,344 primitives.
    e.on_progress(move |ops| (ops % 4096 == 0 && start.elapsed() > max_time).then(|| Dynamic::from("time limit")));
    e.register_type_with_name::<SNode>("Node");
    e.register_type_with_name::<SCamera>("Camera");
    e.register_type_with_name::<SLight>("Light");
    e.register_type_with_name::<SceneSpec>("Scene");

    macro_rules! reg {
        ($name:expr, |$ctx:ident $(, $a:ident : $t:ty)*| $body:expr) => {{
            let c = ctx.clone();
            e.register_fn($name, move |$($a: $t),*| -> R<SNode> { let $ctx = &*c; $body });
        }};
    }
    // BlobTree primitives.
    reg!("point", |c, p: Dynamic, r: Dynamic| blob(c, Skeleton::Point(vec3(&p, "point centre")?), &r, None));
    reg!("point", |c, p: Dynamic, r: Dynamic, o: Map| blob(
        c,
        Skeleton::Point(vec3(&p, "point centre")?),
        &r,
        Some(&o)
    ));
    reg!("ellipsoid", |c, p: Dynamic, s: Dynamic, r: Dynamic| {
        let scale = vec3(&s, "ellipsoid scale")?;
        if scale.min_element() <= 0.0 {
            return err("ellipsoid scale: expected three positive numbers");
        }
        blob(c, Skeleton::Ellipsoid { center: vec3(&p, "ellipsoid centre")?, scale }, &r, None)
    });
    reg!("segment", |c, a: Dynamic, b: Dynamic, r: Dynamic| {
        blob(c, Skeleton::Segment(vec3(&a, "segment start")?, vec3(&b, "segment end")?), &r, None)
    });
    reg!("segment", |c, a: Dynamic, b: Dynamic, r: Dynamic, o: Map| {
        blob(c, Skeleton::Segment(vec3(&a, "segment start")?, vec3(&b, "segment end")?), &r, Some(&o))
    });
    reg!("ring", |c, p: Dynamic, n: Dynamic, rad: Dynamic, r: Dynamic| {
        let s = Skeleton::Ring {
            center: vec3(&p, "ring centre")?,
            normal: unit(&n, "ring normal")?,
            radius: positive(&rad, "ring radius")?,
        };
        blob(c, s, &r, None)
    });
    reg!("disc", |c, p: Dynamic, n: Dynamic, rad: Dynamic, r: Dynamic| {
        let s = Skeleton::Disc {
            center: vec3(&p, "disc centre")?,
            normal: unit(&n, "disc normal")?,
            radius: positive(&rad, "disc radius")?,
        };
        blob(c, s, &r, None)
    });
    // SDF primitives.
    reg!("sphere", |c, p: Dynamic, r: Dynamic| sdf(
        c,
        SdfPrim::Sphere { center: vec3(&p, "sphere centre")?, radius: positive(&r, "sphere radius")? }
    ));
    reg!("box", |c, p: Dynamic, h: Dynamic| {
        let half = vec3(&h, "box half extents")?;
        if half.min_element() <= 0.0 {
            return err("box half extents: expected three positive numbers");
        }
        sdf(c, SdfPrim::Box { center: vec3(&p, "box centre")?, half, round: 0.0 })
    });
    reg!("rounded_box", |c, p: Dynamic, h: Dynamic, r: Dynamic| {
        let half = vec3(&h, "rounded_box half extents")?;
        let round = positive(&r, "rounded_box radius")?;
        if half.min_element() < round {
            return err("rounded_box: the rounding radius must not exceed a half extent");
        }
        sdf(c, SdfPrim::Box { center: vec3(&p, "rounded_box centre")?, half, round })
    });
    reg!("torus", |c, p: Dynamic, big: Dynamic, small: Dynamic| {
        sdf(
            c,
            SdfPrim::Torus {
                center: vec3(&p, "torus centre")?,
                major: positive(&big, "torus major radius")?,
                minor: positive(&small, "torus minor radius")?,
            },
        )
    });
    reg!("capsule", |c, a: Dynamic, b: Dynamic, r: Dynamic| {
        sdf(
            c,
            SdfPrim::Capsule {
                a: vec3(&a, "capsule start")?,
                b: vec3(&b, "capsule end")?,
                radius: positive(&r, "capsule radius")?,
            },
        )
    });
    reg!("cylinder", |c, p: Dynamic, r: Dynamic, h: Dynamic| {
        sdf(
            c,
            SdfPrim::Cylinder {
                center: vec3(&p, "cylinder centre")?,
                radius: positive(&r, "cylinder radius")?,
                half_height: positive(&h, "cylinder half height")?,
            },
        )
    });
    reg!("plane", |c, n: Dynamic, o: Dynamic| sdf(
        c,
        SdfPrim::Plane { normal: unit(&n, "plane normal")?, offset: num(&o, "plane offset")? }
    ));
    // Operators, over an array of children or two children.
    reg!("blend", |c, l: Array| op(c, Op::Blend, &l, "blend", Some(Family::Blob)));
    reg!("ricci", |c, l: Array, k: Dynamic| op(
        c,
        Op::Ricci(positive(&k, "ricci exponent")?),
        &l,
        "ricci",
        Some(Family::Blob)
    ));
    for (name, o) in [("union", Op::Union), ("intersection", Op::Intersection), ("difference", Op::Difference)] {
        let c1 = ctx.clone();
        e.register_fn(name, move |l: Array| -> R<SNode> { op(&c1, o, &l, name, None) });
        let c2 = ctx.clone();
        e.register_fn(name, move |a: Dynamic, b: Dynamic| -> R<SNode> { op(&c2, o, &vec![a, b], name, None) });
    }
    for (name, k) in [("smooth_union", 0), ("smooth_intersection", 1), ("smooth_difference", 2)] {
        let c1 = ctx.clone();
        let mk = move |r: f64| match k {
            0 => Op::SmoothUnion(r),
            1 => Op::SmoothIntersection(r),
            _ => Op::SmoothDifference(r),
        };
        e.register_fn(name, move |l: Array, r: Dynamic| -> R<SNode> {
            op(&c1, mk(positive(&r, "blend radius")?), &l, name, Some(Family::Sdf))
        });
    }
    // Warps and transforms.
    reg!("twist", |c, n: SNode, rate: Dynamic| warp(c, n, Warp::Twist { rate: num(&rate, "twist rate")? }));
    reg!("taper", |c, n: SNode, rate: Dynamic| warp(c, n, Warp::Taper { rate: num(&rate, "taper rate")? }));
    reg!("bend", |c, n: SNode, rate: Dynamic| warp(c, n, Warp::Bend { rate: num(&rate, "bend rate")? }));
    reg!("translate", |c, n: SNode, t: Dynamic| transform(
        c,
        n,
        DMat3::IDENTITY,
        vec3(&t, "translate offset")?,
        "translate"
    ));
    reg!("rotate", |c, n: SNode, axis: Dynamic, deg: Dynamic| {
        let q = DQuat::from_axis_angle(unit(&axis, "rotate axis")?, num(&deg, "rotate angle")?.to_radians());
        transform(c, n, DMat3::from_quat(q), DVec3::ZERO, "rotate")
    });
    reg!("scale", |c, n: SNode, s: Dynamic| {
        let v = if s.is_array() { vec3(&s, "scale factors")? } else { DVec3::splat(num(&s, "scale factor")?) };
        transform(c, n, DMat3::from_diagonal(v), DVec3::ZERO, "scale")
    });
    // Scene pieces.
    e.register_fn("camera", |m: Map| camera(&m));
    e.register_fn("light", |p: Dynamic| -> R<SLight> {
        Ok(SLight(Light { position: vec3(&p, "light position")?, intensity: 1.0 }))
    });
    e.register_fn("light", |p: Dynamic, i: Dynamic| -> R<SLight> {
        Ok(SLight(Light { position: vec3(&p, "light position")?, intensity: num(&i, "light intensity")? }))
    });
    let over = overrides.clone();
    e.register_fn("scene", move |mut m: Map| {
        for (k, v) in over.iter() {
            m.insert(k.as_str().into(), v.clone());
        }
        scene(&m)
    });
    e.register_fn("nodes", |n: SNode| n.node.count() as i64);
    // File-based models: recorded now, loaded after the script has run.
    e.register_fn("mesh", |c: NativeCallContext, p: &str| sources::mesh_spec(p, c.call_position(), None));
    e.register_fn("mesh", |c: NativeCallContext, p: &str, o: Map| sources::mesh_spec(p, c.call_position(), Some(&o)));
    e.register_fn("hrbf", |c: NativeCallContext, p: &str| sources::hrbf_spec(p, c.call_position(), None));
    e.register_fn("hrbf", |c: NativeCallContext, p: &str, o: Map| sources::hrbf_spec(p, c.call_position(), Some(&o)));
    e
}

fn located(file: &str, pos: Position, message: String) -> SceneError {
    SceneError { file: file.to_string(), line: pos.line().unwrap_or(0), column: pos.position().unwrap_or(0), message }
}

/// The innermost message and the outermost known position of a Rhai error.
fn unwrap_error(e: &EvalAltResult) -> (Position, String) {
    match e {
        EvalAltResult::ErrorInFunctionCall(name, _, inner, pos) => {
            let (ipos, msg) = unwrap_error(inner);
            // A native function's own error has no position: use the call's.
            let p = if ipos.is_none() { *pos } else { ipos };
            if name.starts_with("anon$") || ipos.is_none() {
                (p, msg)
            } else {
                (p, format!("{msg} (in function `{name}`)"))
            }
        }
        EvalAltResult::ErrorRuntime(d, pos) => (*pos, d.to_string()),
        EvalAltResult::ErrorTooManyOperations(pos) => (*pos, "the script ran too long (operation limit)".into()),
        EvalAltResult::ErrorTerminated(_, pos) => (*pos, "the script ran too long (time limit)".into()),
        other => (other.position(), other.to_string()),
    }
}

/// Load a scene from source text; `file` names it in errors.
pub fn load_str(src: &str, file: &str, limits: &Limits) -> Result<Scene, SceneError> {
    load_with(src, file, limits, &[])
}

/// Load a scene, replacing fields of its `scene(#{...})` map by `overrides` (`key=value`
/// pairs whose values are Rhai expressions, e.g. `("ink", "\"serrated\"")`); errors in an
/// override name it as `--set key`. The scene must describe an implicit surface (for meshes and
/// every technique, use [`load_document`]).
pub fn load_with(src: &str, file: &str, limits: &Limits, overrides: &[(String, String)]) -> Result<Scene, SceneError> {
    match load_document(src, file, limits, overrides)?.document {
        Document::Strokes(s) => Ok(s),
        Document::Points(p) => Ok(p.scene),
        Document::Mesh(_) => Err(SceneError {
            file: file.into(),
            line: 0,
            column: 0,
            message: "this scene's model is a mesh; this command needs an implicit surface".into(),
        }),
    }
}

/// Load a scene of any kind: run the script, then read and fit the files it names.
pub fn load_document(
    src: &str,
    file: &str,
    limits: &Limits,
    overrides: &[(String, String)],
) -> Result<Loaded, SceneError> {
    let ctx = Rc::new(Ctx { nodes: Cell::new(0), max_nodes: limits.max_nodes });
    let mut parsed = vec![];
    {
        let plain = build_engine(limits, ctx.clone(), Rc::new(vec![]));
        for (k, v) in overrides {
            let what = format!("--set {k}");
            if !SCENE_KEYS.contains(&k.as_str()) {
                return Err(SceneError {
                    file: what,
                    line: 0,
                    column: 0,
                    message: format!("unknown scene field `{k}` (expected one of: {})", SCENE_KEYS.join(", ")),
                });
            }
            let val = plain.eval_expression::<Dynamic>(v).map_err(|e| {
                let (pos, msg) = unwrap_error(&e);
                SceneError {
                    file: what.clone(),
                    line: pos.line().unwrap_or(1),
                    column: pos.position().unwrap_or(0),
                    message: msg,
                }
            })?;
            parsed.push((k.clone(), val));
        }
    }
    let set_keys: Vec<String> = parsed.iter().map(|(k, _)| k.clone()).collect();
    let engine = build_engine(limits, ctx, Rc::new(parsed));
    // A bad value given with --set is reported against --set, not the scene file's line.
    let blame_set = |mut e: SceneError| {
        if let Some(k) = set_keys.iter().find(|k| e.message.starts_with(&format!("scene.{k}:"))) {
            e.file = format!("--set {k}");
            (e.line, e.column) = (0, 0);
        }
        e
    };
    load_spec(&engine, src, file).map_err(blame_set)
}

/// Run the script and build the document from its `scene(#{...})` value.
fn load_spec(engine: &Engine, src: &str, file: &str) -> Result<Loaded, SceneError> {
    let ast = engine.compile(src).map_err(|e| located(file, e.1, e.0.to_string()))?;
    let v = engine.eval_ast::<Dynamic>(&ast).map_err(|e| {
        let (pos, msg) = unwrap_error(&e);
        located(file, pos, msg)
    })?;
    let Some(spec) = v.clone().try_cast::<SceneSpec>() else {
        let lines = src.lines().count().max(1);
        return Err(SceneError {
            file: file.into(),
            line: lines,
            column: 1,
            message: format!("the scene file must end with scene(#{{ ... }}); its last value is {}", v.type_name()),
        });
    };
    let p = Rc::try_unwrap(spec.pending).unwrap_or_else(|rc| (*rc).clone());
    finish(p, file)
}

/// The camera looking along `-view` at the centre of `b`, far enough that its bounding sphere
/// fills 90 % of the image's smaller side (the target and projection are replaced).
fn framed(mut c: Camera, view: Option<DVec3>, b: &nib_field::Aabb) -> Camera {
    let Some(v) = view else { return c };
    let r = 0.5 * b.diagonal();
    let aspect = c.width as f64 / c.height as f64;
    c.target = b.center();
    match c.projection {
        Projection::Perspective { fov_y_deg } => {
            let half = 0.5 * fov_y_deg.to_radians();
            let half = if aspect < 1.0 { (half.tan() * aspect).atan() } else { half };
            c.eye = c.target + v * (r / (0.9 * half.sin()));
        }
        Projection::Orthographic { .. } => {
            c.eye = c.target + v * (3.0 * r);
            c.projection = Projection::Orthographic { height: 2.0 * r / 0.9 / aspect.min(1.0) };
        }
    }
    c
}

/// The box of the solid itself, from a 32³ sampling of the field's (often generous) bounds: the
/// cells with a corner inside, grown by a cell. Falls back to the bounds when nothing is inside.
fn tight_bounds(f: &dyn nib_field::Field) -> nib_field::Aabb {
    let b = f.bounds();
    if !b.is_finite() || b.is_empty() {
        return b;
    }
    let n = 33usize;
    let s = nib_field::Surface::new(f);
    let h = b.size() / (n - 1) as f64;
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    let (mut xs, mut ys, mut zs, mut out) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = b.min + h * DVec3::new(i as f64, j as f64, k as f64);
                (xs[i], ys[i], zs[i]) = (p.x, p.y, p.z);
            }
            s.phis(&xs, &ys, &zs, &mut out);
            for i in 0..n {
                if out[i] < 0.0 {
                    let p = DVec3::new(xs[i], ys[i], zs[i]);
                    lo = lo.min(p);
                    hi = hi.max(p);
                }
            }
        }
    }
    if lo.x > hi.x {
        return b;
    }
    nib_field::Aabb::new(lo - h, hi + h).intersect(&b)
}

/// Read and fit the scene's data files and assemble the document.
fn finish(p: Pending, file: &str) -> Result<Loaded, SceneError> {
    let mut warnings = vec![];
    let at = |pos: Position, message: String| located(file, pos, message);
    let mut samples = None;
    let model: Arc<dyn nib_field::Field> = match p.subject {
        Subject::Tree(m) => m,
        Subject::Hrbf(h) => {
            let path = sources::resolve(file, &h.path);
            let pts = sources::hrbf_samples(&h, &path, &mut warnings).map_err(|m| at(h.pos, m))?;
            let f = sources::fit_hrbf(&h, &pts).map_err(|m| at(h.pos, m))?;
            samples = Some(pts.points);
            f
        }
        Subject::Mesh(m) => {
            let t = Instant::now();
            let path = sources::resolve(file, &m.path);
            let mesh = sources::load_mesh(&m, &path, &mut warnings).map_err(|msg| at(m.pos, msg))?;
            let mut config = m.config;
            config.silhouette_style = p.config.style;
            config.overdraw = p.config.overdraw;
            if let Some(fs) = p.config.feature_style {
                config.crease_style = Some(fs);
            }
            let model = Arc::new(nib_mesh::MeshModel::new(mesh, &config));
            let (lo, hi) = model.mesh.bounds();
            let camera = framed(p.camera, p.fit, &nib_field::Aabb::new(lo, hi));
            let document = Document::Mesh(MeshScene {
                model,
                camera,
                config,
                seed: p.seed,
                preprocess_seconds: t.elapsed().as_secs_f64(),
            });
            return Ok(Loaded { document, warnings });
        }
    };
    let camera = if p.fit.is_some() { framed(p.camera, p.fit, &tight_bounds(&*model)) } else { p.camera };
    let scene = Scene { model, camera, lights: p.lights, config: p.config, seed: p.seed, nodes: p.nodes };
    let document = match p.technique {
        Technique::Strokes => Document::Strokes(scene),
        Technique::Points => {
            let (mut config, seeds) = p.points.unwrap_or_else(|| {
                let mut c = nib_points::PointsConfig::default();
                c.seeds.seed = scene.seed;
                c.refine.seed = scene.seed;
                (c, points::Seeds::Auto)
            });
            config.seeds.camera = Some(scene.camera);
            match (seeds, samples) {
                (points::Seeds::Grid, _) => {}
                (points::Seeds::Auto | points::Seeds::Samples, Some(s)) => {
                    config.seeds.source = nib_points::SeedSource::Samples(s)
                }
                (points::Seeds::Samples, None) => {
                    return Err(SceneError {
                        file: file.into(),
                        line: 0,
                        column: 0,
                        message: "scene.points.seeds: \"samples\" needs an hrbf(...) model (others have no samples)"
                            .into(),
                    })
                }
                (points::Seeds::Auto, None) => {}
            }
            if let Some(l) = scene.lights.first() {
                if config.shade.light.is_some() {
                    config.shade.light = Some(l.position - scene.model.bounds().center());
                }
            }
            Document::Points(PointsScene { scene, config })
        }
    };
    Ok(Loaded { document, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(src: &str) -> Result<Scene, SceneError> {
        load_str(src, "t.rhai", &Limits::default())
    }

    const CAM: &str = "camera(#{ eye: [0, 0, 4], width: 64, height: 48 })";

    #[test]
    fn peanut_loads_with_three_nodes() {
        let s = load(&format!("let m = blend([point([-0.4,0,0], 1), point([0.4,0,0], 1.0)]);\nscene(#{{ model: m, camera: {CAM}, seed: 5 }})")).unwrap();
        assert_eq!(s.nodes, 3);
        assert_eq!(s.seed, 5);
        assert_eq!(s.camera.width, 64);
    }

    #[test]
    fn feature_options_reach_the_renderer_config() {
        let src = |extra: &str| format!("let m = point([0,0,0], 1);\nscene(#{{ model: m, camera: {CAM}{extra} }})");
        let cfg = |s: Scene| s.config.features;
        assert!(cfg(load(&src("")).unwrap()).image_seeds);
        let off = cfg(load(&src(", feature_image_seeds: false, straddle: \"angle\"")).unwrap());
        assert!(!off.image_seeds);
        assert_eq!(off.mode, StraddleMode::BlackBox);
        let e = load(&src(", feature_image_seeds: 3")).unwrap_err();
        assert!(e.message.contains("feature_image_seeds: expected true or false"), "{e}");
    }

    #[test]
    fn silhouette_options_reach_the_renderer_config() {
        let src = |extra: &str| format!("let m = point([0,0,0], 1);\nscene(#{{ model: m, camera: {CAM}{extra} }})");
        let d = load(&src("")).unwrap().config.silhouette;
        assert_eq!(d.fallback_frames, 4);
        assert!(d.junctions);
        let s = load(&src(", fallback_frames: 1, junctions: false")).unwrap().config.silhouette;
        assert_eq!(s.fallback_frames, 1);
        let p = load(&src("")).unwrap().config.particles;
        assert_eq!((p.still, p.repel), (0.02, 0.5));
        assert_eq!(load(&src(", particle_rest: 0")).unwrap().config.particles.still, 0.0);
        let e = load(&src(", particle_rest: 1.5")).unwrap_err();
        assert!(e.message.contains("scene.particle_rest"), "{e}");
        assert_eq!(d.fallback_frames_max, 16);
        let m = load(&src(", fallback_frames_max: 4")).unwrap().config.silhouette;
        assert_eq!(m.fallback_frames_max, 4);
        assert_eq!(d.fallback_border_px, 128.0);
        assert_eq!(load(&src(", fallback_border_px: 0")).unwrap().config.silhouette.fallback_border_px, 0.0);
        let e = load(&src(", fallback_border_px: -1")).unwrap_err();
        assert!(e.message.contains("scene.fallback_border_px"), "{e}");
        let e = load(&src(", fallback_frames_max: 0")).unwrap_err();
        assert!(e.message.contains("scene.fallback_frames_max"), "{e}");
        assert_eq!(d.prune_hidden_px, 0.0);
        let p = load(&src(", prune_hidden_px: 24")).unwrap().config.silhouette;
        assert_eq!(p.prune_hidden_px, 24.0);
        let e = load(&src(", prune_hidden_px: -1")).unwrap_err();
        assert!(e.message.contains("scene.prune_hidden_px"), "{e}");
        assert!(!s.junctions);
        let e = load(&src(", fallback_frames: 0")).unwrap_err();
        assert!(e.message.contains("scene.fallback_frames"), "{e}");
        let e = load(&src(", junctions: 2")).unwrap_err();
        assert!(e.message.contains("junctions: expected true or false"), "{e}");
    }

    #[test]
    fn surfel_and_overdraw_options_reach_the_renderer_config() {
        let src = |extra: &str| format!("let m = point([0,0,0], 1);\nscene(#{{ model: m, camera: {CAM}{extra} }})");
        let d = load(&src("")).unwrap().config;
        assert!(d.surfels.contour_ribbons && d.surfels.curved && !d.surfels.verify_rays);
        assert_eq!(d.overdraw.within_px, 0.75);
        let s = load(&src(", surfel_ribbons: false, surfel_curved: false, surfel_verify: true, overdraw_px: 0"))
            .unwrap()
            .config;
        assert!(!s.surfels.contour_ribbons && !s.surfels.curved && s.surfels.verify_rays);
        assert_eq!(s.overdraw.within_px, 0.0);
        let e = load(&src(", overdraw_px: -1")).unwrap_err();
        assert!(e.message.contains("scene.overdraw_px: expected 0 (off) or a positive number"), "{e}");
        let e = load(&src(", surfel_ribbons: 1")).unwrap_err();
        assert!(e.message.contains("surfel_ribbons: expected true or false"), "{e}");
    }

    #[test]
    fn loops_build_big_models() {
        let src = format!(
            "let kids = [];\nfor i in 0..5000 {{ let a = i * 0.01; kids.push(point([a.sin(), a * 0.1, a.cos()], 0.3)); }}\nscene(#{{ model: blend(kids), camera: {CAM} }})"
        );
        assert_eq!(load(&src).unwrap().nodes, 5001);
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = load(&format!("let m = point([0,0,0], 1);\nscene(#{{ model: m, camera: {CAM}, partcles: 10 }})"))
            .unwrap_err();
        assert_eq!((e.file.as_str(), e.line), ("t.rhai", 2));
        assert!(e.column >= 1);
        assert!(e.message.contains("unknown field `partcles`"), "{}", e.message);
        let e = load("let m = point([0,0], 1);").unwrap_err();
        assert_eq!(e.line, 1);
        assert_eq!(e.column, 9, "{e}");
        assert!(e.message.contains("expected [x, y, z]"), "{}", e.message);
        let e = load("let m = ;").unwrap_err();
        assert_eq!((e.line, e.column), (1, 9), "{e}");
        let e = load("let m = point([0,0,0], 1);\nm").unwrap_err();
        assert!(e.message.contains("must end with scene"), "{e}");
        let e = load(&format!("scene(#{{ model: union(point([0,0,0],1), sphere([0,0,0],1)), camera: {CAM} }})"))
            .unwrap_err();
        assert!(e.message.contains("cannot combine BlobTree and SDF"), "{e}");
    }

    #[test]
    fn sandbox_bounds_run_time_and_has_no_eval() {
        let limits = Limits { max_operations: 100_000, ..Limits::default() };
        let e = load_str("let x = 0; loop { x += 1; }", "t.rhai", &limits).unwrap_err();
        assert!(e.message.contains("too long"), "{e}");
        // The clock is read every few thousand operations; an endless loop still meets it.
        let limits = Limits { max_time: Duration::from_millis(50), ..Limits::default() };
        let e = load_str("let x = 0; loop { x += 1; }", "t.rhai", &limits).unwrap_err();
        assert!(e.message.contains("time limit"), "{e}");
        let e = load("eval(\"1\")").unwrap_err();
        assert_eq!(e.line, 1, "{e}");
        let e = load("import \"x\" as y;").unwrap_err();
        assert_eq!(e.line, 1, "{e}");
        let limits = Limits { max_nodes: 10, ..Limits::default() };
        let e = load_str("let k = []; for i in 0..20 { k.push(point([0,0,0], 1)); }", "t.rhai", &limits).unwrap_err();
        assert!(e.message.contains("too large"), "{e}");
    }
}

#[cfg(test)]
mod example_tests {
    use super::*;

    /// Every scene shipped in examples/ (and its subfolders) loads — the mesh and HRBF ones
    /// read the shared test models beside the repository — with the technique it names.
    #[test]
    fn every_shipped_scene_loads() {
        let root = format!("{}/../../examples", env!("CARGO_MANIFEST_DIR"));
        let mut kinds = [0usize; 3];
        for sub in ["", "/paper", "/figures", "/mesh", "/hrbf", "/points"] {
            let dir = format!("{root}{sub}");
            for e in std::fs::read_dir(&dir).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "rhai") {
                    let src = std::fs::read_to_string(&p).unwrap();
                    let doc = load_document(&src, &p.display().to_string(), &Limits::default(), &[])
                        .unwrap_or_else(|e| panic!("{e}"))
                        .document;
                    let k = match doc {
                        Document::Strokes(_) => 0,
                        Document::Points(_) => 1,
                        Document::Mesh(_) => 2,
                    };
                    assert_eq!(k == 2, sub == "/mesh", "{}: a mesh scene is in examples/mesh", p.display());
                    kinds[k] += 1;
                }
            }
        }
        assert!(kinds[0] >= 16 && kinds[1] >= 4 && kinds[2] >= 3, "scenes per kind: {kinds:?}");
    }

    /// The [F05] Table 1 models have the paper's node counts (the large ones approximately).
    #[test]
    fn paper_models_have_the_papers_node_counts() {
        for (name, nodes) in [
            ("peanut", 3),
            ("pear", 8),
            ("goblet", 7),
            ("paper/train", 723),
            ("paper/seashell", 1497),
            ("paper/stalagmite", 13345),
        ] {
            let path = format!("{}/../../examples/{name}.rhai", env!("CARGO_MANIFEST_DIR"));
            let src = std::fs::read_to_string(&path).unwrap();
            let s = load_str(&src, &path, &Limits::default()).unwrap();
            assert_eq!(s.nodes, nodes, "{name}");
        }
    }
}
