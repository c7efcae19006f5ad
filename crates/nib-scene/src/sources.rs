//! Models that come from files: meshes (`mesh(path, #{...})`, [FT] Ch. 3) and HRBF surfaces
//! fitted to oriented points (`hrbf(path, #{...})`, [VB10] Appendix A).
//!
//! The script only records what to load; files are read and fitted after the script has run,
//! outside its time limit, and every error names the scene file and line of the call as well
//! as the data file's own place (its line and field, from the readers).

use crate::{bool_of, check_keys, err, int, num, positive, string, R};
use nib_field::Field;
use nib_hrbf::{clean, fit_dense, fit_pou, CleanConfig, DenseConfig, OrientedPoints, PouConfig};
use nib_mesh::filter::FilterKind;
use nib_mesh::visibility::VisibilityMethod;
use nib_mesh::{ContourMode, LoadConfig, MeshRenderConfig};
use rhai::{Map, Position};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// `mesh(path, #{...})` as the script sees it.
#[derive(Clone, Debug)]
pub struct SMesh {
    /// The file as written in the scene.
    pub path: String,
    /// The call's place in the scene file.
    pub pos: Position,
    /// Weld tolerance (fraction of the diagonal), if given.
    pub weld: Option<f64>,
    /// Pipeline settings from the options map (styles come from the scene map later).
    pub config: MeshRenderConfig,
}

/// How an HRBF is fitted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FitMethod {
    /// Dense for up to [`DENSE_MAX`] samples, partition of unity above.
    Auto,
    /// The exact dense triharmonic fit.
    Dense,
    /// Partition of unity over an octree of local fits.
    Pou,
}

/// Largest sample count `FitMethod::Auto` fits densely.
pub const DENSE_MAX: usize = 1024;

/// `hrbf(path, #{...})` as the script sees it.
#[derive(Clone, Debug)]
pub struct SHrbf {
    /// The file as written in the scene.
    pub path: String,
    /// The call's place in the scene file.
    pub pos: Position,
    /// Samples to draw when the file is a mesh (points with normals are used as they are).
    pub samples: usize,
    /// Blue-noise instead of uniform sampling of a mesh.
    pub blue_noise: bool,
    /// Fit method.
    pub fit: FitMethod,
    /// Flip normals that disagree with their neighbours (and all when most point inward).
    pub fix_orientation: bool,
    /// Flip every normal (for inward-pointing data).
    pub flip: bool,
    /// Sampling seed.
    pub seed: u64,
}

const MESH_KEYS: &[&str] = &[
    "weld",
    "contour",
    "filter",
    "smooth",
    "chaikin",
    "crease",
    "silhouettes",
    "boundaries",
    "creases",
    "hidden",
    "edges",
];

const HRBF_KEYS: &[&str] = &["samples", "sampling", "fit", "fix_orientation", "flip", "seed"];

/// Parse `mesh(path, opts)`.
pub fn mesh_spec(path: &str, pos: Position, opts: Option<&Map>) -> R<SMesh> {
    let mut m = SMesh { path: path.to_string(), pos, weld: None, config: MeshRenderConfig::default() };
    let Some(o) = opts else { return Ok(m) };
    check_keys(o, "mesh", MESH_KEYS)?;
    let c = &mut m.config;
    for (k, v) in o.iter() {
        let what = format!("mesh.{k}");
        match k.as_str() {
            "weld" => m.weld = Some(num(v, &what)?.max(0.0)),
            "contour" => {
                c.contour = match string(v, &what)?.as_str() {
                    "edges" => ContourMode::Edges,
                    "interpolated" => ContourMode::Interpolated,
                    o => return err(format!("{what}: expected \"edges\" or \"interpolated\", found \"{o}\"")),
                }
            }
            "filter" => {
                c.filter.kind = match string(v, &what)?.as_str() {
                    "none" => FilterKind::None,
                    "chaikin" => FilterKind::Chaikin,
                    "bspline" => FilterKind::BSpline,
                    o => return err(format!("{what}: expected \"none\", \"chaikin\" or \"bspline\", found \"{o}\"")),
                }
            }
            "smooth" => c.filter.smooth_px = positive(v, &what)?,
            "chaikin" => c.filter.chaikin_iterations = int(v, &what, 0, 10)? as usize,
            "crease" => {
                let a = num(v, &what)?;
                if !(0.0..=180.0).contains(&a) {
                    return err(format!("{what}: expected a dihedral angle in degrees in [0, 180], found {a}"));
                }
                c.crease_angle_deg = a;
            }
            "silhouettes" => c.silhouettes = bool_of(v, &what)?,
            "boundaries" => c.boundaries = bool_of(v, &what)?,
            "creases" => c.creases = bool_of(v, &what)?,
            "hidden" => {
                c.visibility.method = match string(v, &what)?.as_str() {
                    "raycast" => VisibilityMethod::Raycast,
                    "zbuffer" => VisibilityMethod::ZBuffer,
                    "off" => VisibilityMethod::Off,
                    o => return err(format!("{what}: expected \"raycast\", \"zbuffer\" or \"off\", found \"{o}\"")),
                }
            }
            "edges" => {
                let Some(e) = v.clone().try_cast::<Map>() else {
                    return err(format!("{what}: expected #{{ concave: …, convex: …, … }}"));
                };
                edge_strokes(&e, &mut c.interior)?;
            }
            _ => {}
        }
    }
    Ok(m)
}

const EDGE_KEYS: &[&str] = &["concave", "convex", "steepness", "aspect", "dihedral", "full_width", "depth", "up"];

/// [FT] §3.2 per-edge strokes: each given measure selects edges; omitted ones do not.
fn edge_strokes(e: &Map, c: &mut nib_mesh::interior::InteriorConfig) -> R<()> {
    check_keys(e, "mesh.edges", EDGE_KEYS)?;
    c.enabled = true;
    c.positive_curvature = None;
    c.negative_curvature = None;
    let range = |v: &rhai::Dynamic, what: &str| -> R<(f64, f64)> {
        match v.clone().try_cast::<rhai::Array>() {
            Some(a) if a.len() == 2 => Ok((num(&a[0], what)?, num(&a[1], what)?)),
            _ => err(format!("{what}: expected [low, high] in degrees")),
        }
    };
    for (k, v) in e.iter() {
        let what = format!("mesh.edges.{k}");
        match k.as_str() {
            "concave" => c.negative_curvature = Some(positive(v, &what)?),
            "convex" => c.positive_curvature = Some(positive(v, &what)?),
            "steepness" => c.steepness_deg = Some(range(v, &what)?),
            "aspect" => c.aspect_deg = Some(range(v, &what)?),
            "dihedral" => c.dihedral_deg = Some(positive(v, &what)?),
            "full_width" => c.curvature_for_full_width = positive(v, &what)?,
            "depth" => c.depth_effect = num(v, &what)?.clamp(0.0, 1.0),
            "up" => c.up = crate::unit(v, &what)?,
            _ => {}
        }
    }
    Ok(())
}

/// Parse `hrbf(path, opts)`.
pub fn hrbf_spec(path: &str, pos: Position, opts: Option<&Map>) -> R<SHrbf> {
    let mut h = SHrbf {
        path: path.to_string(),
        pos,
        samples: 2048,
        blue_noise: true,
        fit: FitMethod::Auto,
        fix_orientation: false,
        flip: false,
        seed: 1,
    };
    let Some(o) = opts else { return Ok(h) };
    check_keys(o, "hrbf", HRBF_KEYS)?;
    for (k, v) in o.iter() {
        let what = format!("hrbf.{k}");
        match k.as_str() {
            "samples" => h.samples = int(v, &what, 4, 10_000_000)? as usize,
            "sampling" => {
                h.blue_noise = match string(v, &what)?.as_str() {
                    "blue_noise" => true,
                    "uniform" => false,
                    o => return err(format!("{what}: expected \"blue_noise\" or \"uniform\", found \"{o}\"")),
                }
            }
            "fit" => {
                h.fit = match string(v, &what)?.as_str() {
                    "auto" => FitMethod::Auto,
                    "dense" => FitMethod::Dense,
                    "pou" => FitMethod::Pou,
                    o => return err(format!("{what}: expected \"auto\", \"dense\" or \"pou\", found \"{o}\"")),
                }
            }
            "fix_orientation" => h.fix_orientation = bool_of(v, &what)?,
            "flip" => h.flip = bool_of(v, &what)?,
            "seed" => h.seed = int(v, &what, 0, i64::MAX)? as u64,
            _ => {}
        }
    }
    Ok(h)
}

/// A data file's path relative to the scene file's folder.
pub fn resolve(scene_file: &str, path: &str) -> PathBuf {
    let p = Path::new(path);
    if p.is_absolute() {
        return p.to_path_buf();
    }
    Path::new(scene_file).parent().map_or_else(|| p.to_path_buf(), |d| d.join(p))
}

fn is_mesh_file(p: &Path) -> bool {
    let ext = p.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    match ext.as_str() {
        "obj" | "stl" => true,
        // A PLY is a point set when it has normals and no faces; read it as a mesh otherwise.
        "ply" => std::fs::read(p).is_ok_and(|b| ply_has_faces(&b)),
        _ => false,
    }
}

fn ply_has_faces(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(4096)];
    let text = String::from_utf8_lossy(head);
    let header = text.split("end_header").next().unwrap_or("");
    header.lines().any(|l| {
        let w: Vec<&str> = l.split_whitespace().collect();
        w.len() >= 3 && w[0] == "element" && w[1] == "face" && w[2].parse::<u64>().is_ok_and(|n| n > 0)
    })
}

/// The oriented samples of an `hrbf(...)` source: read from a point file, or drawn from a mesh.
pub fn hrbf_samples(h: &SHrbf, file: &Path, warnings: &mut Vec<String>) -> Result<OrientedPoints, String> {
    let mut pts = if is_mesh_file(file) {
        let (mesh, rep) = nib_mesh::load(file).map_err(|e| e.to_string())?;
        warnings.extend(mesh_warnings(&rep).into_iter().map(|w| format!("{}: {w}", file.display())));
        let pts = if h.blue_noise {
            nib_hrbf::input::sample_blue_noise(&mesh.positions, &mesh.triangles, h.samples, 6, h.seed)
        } else {
            nib_hrbf::input::sample_uniform(&mesh.positions, &mesh.triangles, h.samples, h.seed)
        };
        pts.map_err(|e| format!("{}: {e}", file.display()))?
    } else {
        nib_hrbf::input::read_oriented(file).map_err(|e| e.to_string())?
    };
    if h.flip {
        pts.flip_normals();
    }
    let cfg = CleanConfig { fix_orientation: h.fix_orientation, ..CleanConfig::default() };
    let (pts, rep) = clean(&pts, &cfg).map_err(|e| format!("{}: {e}", file.display()))?;
    warnings.extend(rep.warnings().into_iter().map(|w| format!("{}: {w}", file.display())));
    Ok(pts)
}

/// Fit the HRBF of an `hrbf(...)` source.
pub fn fit_hrbf(h: &SHrbf, pts: &OrientedPoints) -> Result<Arc<dyn Field>, String> {
    let dense = match h.fit {
        FitMethod::Dense => true,
        FitMethod::Pou => false,
        FitMethod::Auto => pts.len() <= DENSE_MAX,
    };
    if dense {
        let (f, _) = fit_dense(pts, &DenseConfig::default()).map_err(|e| format!("{}: {e}", h.path))?;
        Ok(Arc::new(f))
    } else {
        let (f, _) = fit_pou(pts, &PouConfig { seed: h.seed, ..PouConfig::default() })
            .map_err(|e| format!("{}: {e}", h.path))?;
        Ok(Arc::new(f))
    }
}

/// Load the mesh of a `mesh(...)` source.
pub fn load_mesh(m: &SMesh, file: &Path, warnings: &mut Vec<String>) -> Result<nib_mesh::Mesh, String> {
    let mut cfg = LoadConfig::default();
    if let Some(w) = m.weld {
        cfg.weld_tolerance = w;
    }
    let (mesh, rep) = nib_mesh::load_with(file, &cfg).map_err(|e| e.to_string())?;
    warnings.extend(mesh_warnings(&rep).into_iter().map(|w| format!("{}: {w}", file.display())));
    Ok(mesh)
}

/// What loading repaired or found in a mesh, one line each (nothing for a clean mesh).
pub fn mesh_warnings(r: &nib_mesh::LoadReport) -> Vec<String> {
    let mut w = vec![];
    let mut say = |n: usize, what: &str| {
        if n > 0 {
            w.push(format!("{n} {what}"));
        }
    };
    say(r.welded_vertices, "duplicate vertices welded");
    say(r.nonfinite_vertices, "vertices with non-finite coordinates");
    say(r.nonfinite_faces, "faces on non-finite vertices dropped");
    say(r.zero_area_faces, "zero-area faces dropped");
    say(r.duplicate_faces, "duplicated faces dropped");
    say(r.unreferenced_vertices, "unreferenced vertices");
    say(r.boundary_edges, "boundary edges (holes or open borders)");
    say(r.nonmanifold_edges, "non-manifold edges");
    say(r.flipped_faces, "faces flipped to make the winding consistent");
    say(r.orientation_conflicts, "edges where the winding could not be made consistent");
    say(r.inverted_components, "closed components turned outward");
    w
}
