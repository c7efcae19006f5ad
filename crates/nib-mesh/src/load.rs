//! Loading and repairing triangle meshes (the input side of [FT] §3.1: the edge buffer needs a
//! welded, consistently wound mesh).
//!
//! Formats: OBJ (`tobj`, polygons triangulated as fans), PLY ASCII and binary (`ply-rs-bw`;
//! `vertex` with `x y z` and optional `nx ny nz`, `face` with a `vertex_indices` or
//! `vertex_index` list) and STL ASCII and binary (`stl_io`).
//!
//! Repair, in order, each step counted in the [`LoadReport`]:
//! 1. non-finite coordinates are an error naming file, line (OBJ, ASCII PLY) or vertex, and
//!    field — or, with [`LoadConfig::allow_nonfinite`], their faces are dropped;
//! 2. out-of-range indices are an error with file and line (ASCII formats) or element index;
//! 3. vertices closer than `weld_tolerance × bbox diagonal` are welded (patch seams);
//! 4. zero-area and repeated faces are dropped (a face is the same whatever its winding);
//! 5. winding is made consistent per connected component by a breadth-first walk over
//!    manifold edges; closed components are then turned outward by their signed volume;
//! 6. unreferenced vertices are removed; stored normals are normalised and flipped to agree
//!    with the final winding.
//!
//! Guarantees: no input makes the loader panic (property-tested with random and truncated
//! bytes). Not guaranteed: a consistent winding across non-manifold edges or on non-orientable
//! components (conflicts are counted), or outward orientation of open components.

use crate::topology::Topology;
use glam::DVec3;
use std::collections::{HashMap, VecDeque};
use std::fmt;
use std::hash::{BuildHasherDefault, Hasher};
use std::io::Cursor;
use std::path::Path;

/// A triangle mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<DVec3>,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Optional unit vertex normals (one per position).
    pub normals: Option<Vec<DVec3>>,
}

impl Mesh {
    /// A mesh without stored normals.
    pub fn new(positions: Vec<DVec3>, triangles: Vec<[u32; 3]>) -> Mesh {
        Mesh { positions, triangles, normals: None }
    }

    /// Axis-aligned bounds `(min, max)` of the finite positions (`(0, 0)` when empty).
    pub fn bounds(&self) -> (DVec3, DVec3) {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for p in self.positions.iter().filter(|p| p.is_finite()) {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        if lo.x > hi.x {
            (DVec3::ZERO, DVec3::ZERO)
        } else {
            (lo, hi)
        }
    }

    /// Length of the bounding-box diagonal (the model size that tolerances scale with).
    pub fn diagonal(&self) -> f64 {
        let (lo, hi) = self.bounds();
        (hi - lo).length()
    }

    /// Unnormalised normal of face `f` (twice its area in length).
    #[inline]
    pub fn face_cross(&self, f: usize) -> DVec3 {
        let [a, b, c] = self.triangles[f].map(|i| self.positions[i as usize]);
        (b - a).cross(c - a)
    }

    /// Signed volume enclosed by the triangles (positive for a closed, outward-wound mesh).
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize]);
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    /// Euler characteristic `V − E + F` (vertices counted only if referenced).
    pub fn euler_characteristic(&self) -> i64 {
        let topo = Topology::new(&self.triangles, self.positions.len());
        let mut used = vec![false; self.positions.len()];
        self.triangles.iter().flatten().for_each(|&i| used[i as usize] = true);
        used.iter().filter(|&&u| u).count() as i64 - topo.len() as i64 + self.triangles.len() as i64
    }
}

/// A mesh file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ.
    Obj,
    /// Stanford PLY (ASCII or binary).
    Ply,
    /// STL (ASCII or binary).
    Stl,
}

impl MeshFormat {
    /// The format named by a file extension (case-insensitive).
    pub fn from_path(path: &Path) -> Option<MeshFormat> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "obj" => Some(MeshFormat::Obj),
            "ply" => Some(MeshFormat::Ply),
            "stl" => Some(MeshFormat::Stl),
            _ => None,
        }
    }
}

/// Loader settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadConfig {
    /// Weld vertices closer than this fraction of the bounding-box diagonal (0 = identical
    /// positions only, negative = no welding).
    pub weld_tolerance: f64,
    /// Faces with area below this fraction of the squared diagonal are dropped.
    pub zero_area_tolerance: f64,
    /// Drop faces with non-finite vertices instead of failing.
    pub allow_nonfinite: bool,
    /// Make winding consistent and closed components outward.
    pub orient: bool,
}

impl Default for LoadConfig {
    fn default() -> Self {
        LoadConfig { weld_tolerance: 1e-7, zero_area_tolerance: 1e-14, allow_nonfinite: false, orient: true }
    }
}

/// What loading found and did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadReport {
    /// Vertices in the file.
    pub input_vertices: usize,
    /// Triangles in the file after triangulating polygons.
    pub input_triangles: usize,
    /// Vertices merged into an earlier one by welding.
    pub welded_vertices: usize,
    /// Vertices with a NaN or infinite coordinate (only when allowed).
    pub nonfinite_vertices: usize,
    /// Faces dropped for touching a non-finite vertex.
    pub nonfinite_faces: usize,
    /// Faces with fewer than three distinct vertices or (near) zero area, dropped.
    pub zero_area_faces: usize,
    /// Faces repeating an earlier face (any winding), dropped.
    pub duplicate_faces: usize,
    /// Vertices no face refers to, removed.
    pub unreferenced_vertices: usize,
    /// Edges with one face.
    pub boundary_edges: usize,
    /// Edges with more than two faces.
    pub nonmanifold_edges: usize,
    /// Faces flipped to agree with their neighbours.
    pub flipped_faces: usize,
    /// Manifold edges whose faces still disagree (non-orientable components).
    pub orientation_conflicts: usize,
    /// Connected components (through manifold edges).
    pub components: usize,
    /// Components without boundary or non-manifold edges.
    pub closed_components: usize,
    /// Closed components turned inside out because their signed volume was negative.
    pub inverted_components: usize,
    /// Output vertices.
    pub vertices: usize,
    /// Output edges.
    pub edges: usize,
    /// Output triangles.
    pub triangles: usize,
}

/// Why a mesh could not be loaded. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The extension names no supported format.
    #[error("{path}: unknown mesh format (expected .obj, .ply or .stl)")]
    UnknownFormat {
        /// File.
        path: String,
    },
    /// The file is malformed.
    #[error("{path}{}: {field}: {message}", at(*line))]
    Parse {
        /// File.
        path: String,
        /// 1-based line, where the format has lines.
        line: Option<usize>,
        /// Field or element concerned.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A face refers to a vertex that does not exist.
    #[error("{path}{}: {field} of face {face}: vertex index {index} out of range (the file has {count} vertices)", at(*line))]
    IndexOutOfRange {
        /// File.
        path: String,
        /// 1-based line, where the format has lines.
        line: Option<usize>,
        /// Face (element) index, 0-based.
        face: usize,
        /// Field holding the index.
        field: String,
        /// The index as written (0-based for PLY, 1-based or negative for OBJ).
        index: i64,
        /// Vertex count.
        count: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{path}{}: coordinate {field} of vertex {vertex} is not finite", at(*line))]
    NonFinite {
        /// File.
        path: String,
        /// 1-based line, where the format has lines.
        line: Option<usize>,
        /// Vertex index, 0-based.
        vertex: usize,
        /// `x`, `y` or `z`.
        field: String,
    },
    /// No triangle is left.
    #[error("{path}: no usable triangles")]
    Empty {
        /// File.
        path: String,
    },
}

fn at(line: Option<usize>) -> String {
    line.map(|l| format!(":{l}")).unwrap_or_default()
}

/// Load a mesh file with the default [`LoadConfig`].
pub fn load(path: impl AsRef<Path>) -> Result<(Mesh, LoadReport), MeshError> {
    load_with(path, &LoadConfig::default())
}

/// Load a mesh file (format from the extension).
pub fn load_with(path: impl AsRef<Path>, cfg: &LoadConfig) -> Result<(Mesh, LoadReport), MeshError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let format = MeshFormat::from_path(path).ok_or_else(|| MeshError::UnknownFormat { path: name.clone() })?;
    let bytes = std::fs::read(path).map_err(|source| MeshError::Io { path: name.clone(), source })?;
    parse(&bytes, format, &name, cfg)
}

/// Parse mesh bytes of a known format; `name` is used in error messages.
pub fn parse(bytes: &[u8], format: MeshFormat, name: &str, cfg: &LoadConfig) -> Result<(Mesh, LoadReport), MeshError> {
    let raw = match format {
        MeshFormat::Obj => parse_obj(bytes, name)?,
        MeshFormat::Ply => parse_ply(bytes, name)?,
        MeshFormat::Stl => parse_stl(bytes, name)?,
    };
    if !cfg.allow_nonfinite {
        if let Some((v, k)) = first_nonfinite(&raw.positions) {
            let line = raw.vertex_line.and_then(|f| f(bytes, v));
            let field = ["x", "y", "z"][k].to_string();
            return Err(MeshError::NonFinite { path: name.into(), line, vertex: v, field });
        }
    }
    let (mesh, report) = repair(raw.positions, raw.triangles, raw.normals, cfg);
    if mesh.triangles.is_empty() {
        return Err(MeshError::Empty { path: name.into() });
    }
    Ok((mesh, report))
}

/// Finds the 1-based line of a vertex in the file bytes.
type VertexLine = fn(&[u8], usize) -> Option<usize>;

/// What a parser hands to [`repair`].
struct Raw {
    positions: Vec<DVec3>,
    triangles: Vec<[u32; 3]>,
    normals: Option<Vec<DVec3>>,
    /// Finds the 1-based line of a vertex (only called on error).
    vertex_line: Option<VertexLine>,
}

fn first_nonfinite(p: &[DVec3]) -> Option<(usize, usize)> {
    p.iter().enumerate().find_map(|(i, v)| v.to_array().iter().position(|c| !c.is_finite()).map(|k| (i, k)))
}

fn parse_err(name: &str, line: Option<usize>, field: &str, message: impl fmt::Display) -> MeshError {
    MeshError::Parse { path: name.into(), line, field: field.into(), message: message.to_string() }
}

// ---------------------------------------------------------------------------------------------
// OBJ

fn parse_obj(bytes: &[u8], name: &str) -> Result<Raw, MeshError> {
    let opts = tobj::LoadOptions { triangulate: true, ignore_points: true, ignore_lines: true, ..Default::default() };
    let mut cur = Cursor::new(bytes);
    let (models, _) = match tobj::load_obj_buf(&mut cur, &opts, |_| Err(tobj::LoadError::GenericFailure)) {
        Ok(m) => m,
        Err(e) => return Err(obj_error(bytes, name, e)),
    };
    let mut positions = vec![];
    let mut triangles = vec![];
    for m in &models {
        let base = positions.len() as u32;
        let p = &m.mesh.positions;
        positions.extend(p.chunks_exact(3).map(|c| DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64)));
        let n = (positions.len() as u32).saturating_sub(base);
        for t in m.mesh.indices.chunks_exact(3) {
            // tobj re-indexes per model; a bad index here would be its bug, so drop rather than panic.
            if t.iter().all(|&i| i < n) {
                triangles.push([base + t[0], base + t[1], base + t[2]]);
            }
        }
    }
    Ok(Raw { positions, triangles, normals: None, vertex_line: Some(obj_nonfinite_line) })
}

/// tobj drops unreferenced vertices, so a vertex index does not name a line: find the first
/// `v` line with a non-finite coordinate instead.
fn obj_nonfinite_line(bytes: &[u8], _v: usize) -> Option<usize> {
    let text = String::from_utf8_lossy(bytes);
    text.lines().enumerate().find_map(|(i, l)| {
        let mut it = l.split_whitespace();
        (it.next() == Some("v") && it.take(3).any(|t| t.parse::<f64>().is_ok_and(|x| !x.is_finite()))).then_some(i + 1)
    })
}

/// tobj reports no line; find the offending line ourselves.
fn obj_error(bytes: &[u8], name: &str, e: tobj::LoadError) -> MeshError {
    let text = String::from_utf8_lossy(bytes);
    let mut nv: i64 = 0;
    for (i, l) in text.lines().enumerate() {
        let line = Some(i + 1);
        let mut it = l.split_whitespace();
        match it.next() {
            Some("v") => {
                nv += 1;
                let toks: Vec<&str> = it.collect();
                if matches!(e, tobj::LoadError::PositionParseError)
                    && (toks.len() < 3 || toks.iter().take(3).any(|t| t.parse::<f32>().is_err()))
                {
                    return parse_err(name, line, "v", "expected three numbers");
                }
            }
            Some("f") => {
                for (k, tok) in it.enumerate() {
                    let first = tok.split('/').next().unwrap_or("");
                    let Ok(idx) = first.parse::<i64>() else {
                        return parse_err(name, line, "f", format!("cannot read vertex {} ({tok:?})", k + 1));
                    };
                    let resolved = if idx < 0 { nv + idx } else { idx - 1 };
                    if resolved < 0 || resolved >= nv {
                        let face = text.lines().take(i).filter(|l| l.trim_start().starts_with("f ")).count();
                        return MeshError::IndexOutOfRange {
                            path: name.into(),
                            line,
                            face,
                            field: format!("f vertex {}", k + 1),
                            index: idx,
                            count: nv as usize,
                        };
                    }
                }
            }
            _ => {}
        }
    }
    parse_err(name, None, "obj", e)
}

// ---------------------------------------------------------------------------------------------
// PLY

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{DefaultElement, Encoding, PropertyAccess, PropertyAccessResult, PropertyType, ScalarType};

#[derive(Default)]
struct PlyVertex {
    p: [f64; 3],
    n: [f64; 3],
}

impl PlyVertex {
    fn set(&mut self, name: &str, v: f64) -> PropertyAccessResult {
        match name {
            "x" => self.p[0] = v,
            "y" => self.p[1] = v,
            "z" => self.p[2] = v,
            "nx" => self.n[0] = v,
            "ny" => self.n[1] = v,
            "nz" => self.n[2] = v,
            _ => return PropertyAccessResult::Ignored,
        }
        PropertyAccessResult::Set
    }
}

impl PropertyAccess for PlyVertex {
    fn new() -> Self {
        Self::default()
    }
    fn set_char(&mut self, n: &str, v: i8) -> PropertyAccessResult {
        self.set(n, v as f64)
    }
    fn set_uchar(&mut self, n: &str, v: u8) -> PropertyAccessResult {
        self.set(n, v as f64)
    }
    fn set_short(&mut self, n: &str, v: i16) -> PropertyAccessResult {
        self.set(n, v as f64)
    }
    fn set_ushort(&mut self, n: &str, v: u16) -> PropertyAccessResult {
        self.set(n, v as f64)
    }
    fn set_int(&mut self, n: &str, v: i32) -> PropertyAccessResult {
        self.set(n, v as f64)
    }
    fn set_uint(&mut self, n: &str, v: u32) -> PropertyAccessResult {
        self.set(n, v as f64)
    }
    fn set_float(&mut self, n: &str, v: f32) -> PropertyAccessResult {
        self.set(n, v as f64)
    }
    fn set_double(&mut self, n: &str, v: f64) -> PropertyAccessResult {
        self.set(n, v)
    }
}

#[derive(Default)]
struct PlyFace {
    idx: Vec<i64>,
}

impl PlyFace {
    fn set<T: Copy + Into<i64>>(&mut self, name: &str, v: &[T]) -> PropertyAccessResult {
        if name == "vertex_indices" || name == "vertex_index" {
            self.idx = v.iter().map(|&x| x.into()).collect();
            PropertyAccessResult::Set
        } else {
            PropertyAccessResult::Ignored
        }
    }
}

impl PropertyAccess for PlyFace {
    fn new() -> Self {
        Self::default()
    }
    fn set_list_char(&mut self, n: &str, v: Vec<i8>) -> PropertyAccessResult {
        self.set(n, &v)
    }
    fn set_list_uchar(&mut self, n: &str, v: Vec<u8>) -> PropertyAccessResult {
        self.set(n, &v)
    }
    fn set_list_short(&mut self, n: &str, v: Vec<i16>) -> PropertyAccessResult {
        self.set(n, &v)
    }
    fn set_list_ushort(&mut self, n: &str, v: Vec<u16>) -> PropertyAccessResult {
        self.set(n, &v)
    }
    fn set_list_int(&mut self, n: &str, v: Vec<i32>) -> PropertyAccessResult {
        self.set(n, &v)
    }
    fn set_list_uint(&mut self, n: &str, v: Vec<u32>) -> PropertyAccessResult {
        self.set(n, &v)
    }
}

fn scalar_size(t: &ScalarType) -> usize {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

fn parse_ply(bytes: &[u8], name: &str) -> Result<Raw, MeshError> {
    let mut reader = Reader::new(Cursor::new(bytes));
    let header =
        Parser::<PlyVertex>::new().read_header(&mut reader).map_err(|e| parse_err(name, e.line(), "header", e))?;
    let header_bytes = reader.get_ref().position() as usize;
    let remaining = bytes.len().saturating_sub(header_bytes);
    // Refuse counts the file cannot hold before any reader sizes a buffer from them.
    let mut need = 0usize;
    for (el_name, el) in &header.elements {
        let min = match header.encoding {
            Encoding::Ascii => 1,
            _ => el
                .properties
                .values()
                .map(|p| match &p.data_type {
                    PropertyType::Scalar(s) => scalar_size(s),
                    PropertyType::List(c, _) => scalar_size(c),
                })
                .sum::<usize>()
                .max(1),
        };
        need = need.saturating_add(el.count.saturating_mul(min));
        if need > remaining {
            return Err(parse_err(
                name,
                None,
                el_name,
                format!("header declares {} elements but the file ends after {remaining} bytes", el.count),
            ));
        }
    }
    let Some(vdef) = header.elements.get("vertex") else {
        return Err(parse_err(name, None, "vertex", "no vertex element"));
    };
    for f in ["x", "y", "z"] {
        if !vdef.properties.contains_key(f) {
            return Err(parse_err(name, None, f, "vertex element lacks this property"));
        }
    }
    let has_normals = ["nx", "ny", "nz"].iter().all(|f| vdef.properties.contains_key(*f));
    let ascii = matches!(header.encoding, Encoding::Ascii);
    let header_lines = bytes[..header_bytes.min(bytes.len())].iter().filter(|&&b| b == b'\n').count();
    let mut first_line = header_lines + 1;
    let mut verts: Vec<PlyVertex> = vec![];
    let mut faces: Vec<(Vec<i64>, usize)> = vec![];
    let mut face_field = String::from("vertex_indices");
    for (el_name, el) in &header.elements {
        let line_of = |e: Option<usize>| if ascii { e } else { None };
        match el_name.as_str() {
            "vertex" => {
                verts = Parser::<PlyVertex>::new()
                    .read_payload_for_element(&mut reader, el, &header)
                    .map_err(|e| parse_err(name, line_of(e.line()), "vertex", e))?;
            }
            "face" => {
                if let Some(k) = el.properties.keys().find(|k| *k == "vertex_indices" || *k == "vertex_index") {
                    face_field = k.clone();
                } else {
                    return Err(parse_err(name, None, "face", "no vertex_indices list"));
                }
                let fs = Parser::<PlyFace>::new()
                    .read_payload_for_element(&mut reader, el, &header)
                    .map_err(|e| parse_err(name, line_of(e.line()), "face", e))?;
                faces = fs.into_iter().enumerate().map(|(i, f)| (f.idx, first_line + i)).collect();
            }
            _ => {
                Parser::<DefaultElement>::new()
                    .read_payload_for_element(&mut reader, el, &header)
                    .map_err(|e| parse_err(name, line_of(e.line()), el_name, e))?;
            }
        }
        first_line += el.count;
    }
    let nv = verts.len();
    let mut triangles = Vec::with_capacity(faces.len());
    for (i, (idx, line)) in faces.iter().enumerate() {
        if let Some(&bad) = idx.iter().find(|&&k| k < 0 || k >= nv as i64) {
            return Err(MeshError::IndexOutOfRange {
                path: name.into(),
                line: ascii.then_some(*line),
                face: i,
                field: face_field.clone(),
                index: bad,
                count: nv,
            });
        }
        for k in 2..idx.len() {
            triangles.push([idx[0] as u32, idx[k - 1] as u32, idx[k] as u32]);
        }
    }
    let positions = verts.iter().map(|v| DVec3::from_array(v.p)).collect();
    let normals = has_normals.then(|| verts.iter().map(|v| DVec3::from_array(v.n)).collect());
    Ok(Raw { positions, triangles, normals, vertex_line: ascii.then_some(ply_vertex_line as VertexLine) })
}

/// Line of vertex `v` in an ASCII PLY whose vertex element comes first (the common layout).
fn ply_vertex_line(bytes: &[u8], v: usize) -> Option<usize> {
    let end = bytes.windows(10).position(|w| w == b"end_header")?;
    let header_lines = bytes[..end].iter().filter(|&&b| b == b'\n').count() + 1;
    Some(header_lines + 1 + v)
}

// ---------------------------------------------------------------------------------------------
// STL

fn parse_stl(bytes: &[u8], name: &str) -> Result<Raw, MeshError> {
    let mut cur = Cursor::new(bytes);
    let m = stl_io::read_stl(&mut cur).map_err(|e| parse_err(name, None, "stl", e))?;
    let nv = m.vertices.len();
    let positions = m.vertices.iter().map(|v| DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)).collect();
    let triangles =
        m.faces.iter().filter(|f| f.vertices.iter().all(|&i| i < nv)).map(|f| f.vertices.map(|i| i as u32)).collect();
    Ok(Raw { positions, triangles, normals: None, vertex_line: None })
}

// ---------------------------------------------------------------------------------------------
// Repair

/// FxHash: welding hashes millions of integer keys; SipHash's DoS resistance buys nothing here.
#[derive(Default)]
struct Fx(u64);
impl Hasher for Fx {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(5) ^ i).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_i64(&mut self, i: i64) {
        self.write_u64(i as u64)
    }
    fn write_u32(&mut self, i: u32) {
        self.write_u64(i as u64)
    }
}
type FxMap<K, V> = HashMap<K, V, BuildHasherDefault<Fx>>;

/// Weld, drop bad faces, orient: see the module docs. Usable on generated meshes too.
pub fn repair(
    positions: Vec<DVec3>,
    triangles: Vec<[u32; 3]>,
    normals: Option<Vec<DVec3>>,
    cfg: &LoadConfig,
) -> (Mesh, LoadReport) {
    let mut rep =
        LoadReport { input_vertices: positions.len(), input_triangles: triangles.len(), ..Default::default() };
    let nv = positions.len();
    let finite: Vec<bool> = positions.iter().map(|p| p.is_finite()).collect();
    rep.nonfinite_vertices = finite.iter().filter(|&&f| !f).count();
    let tmp = Mesh::new(positions, vec![]);
    let diag = tmp.diagonal();
    let positions = tmp.positions;

    // 1. Weld: cells of 8 tolerances; only points within a tolerance of a cell face look
    // into the neighbour cell, so most vertices cost one lookup.
    let tol = cfg.weld_tolerance.max(0.0) * diag;
    let mut remap: Vec<u32> = (0..nv as u32).collect();
    {
        let cell = if tol > 0.0 { 8.0 * tol } else { 1.0 };
        let mut head: FxMap<[i64; 3], u32> = FxMap::default();
        head.reserve(nv);
        let mut next = vec![u32::MAX; nv];
        for i in 0..nv {
            if !finite[i] || cfg.weld_tolerance < 0.0 {
                continue;
            }
            let p = positions[i];
            let q = p / cell;
            let base = q.floor();
            let key = [base.x as i64, base.y as i64, base.z as i64];
            let mut found = None;
            {
                let fr = q - base;
                let rng = |f: f64| -> (i64, i64) {
                    let lo = if f < 0.125 { -1 } else { 0 };
                    let hi = if f > 0.875 { 1 } else { 0 };
                    (lo, hi)
                };
                let (rx, ry, rz) = (rng(fr.x), rng(fr.y), rng(fr.z));
                'search: for dx in rx.0..=rx.1 {
                    for dy in ry.0..=ry.1 {
                        for dz in rz.0..=rz.1 {
                            let k = [key[0] + dx, key[1] + dy, key[2] + dz];
                            let mut j = head.get(&k).copied().unwrap_or(u32::MAX);
                            while j != u32::MAX {
                                let d = (positions[j as usize] - p).length();
                                if d <= tol {
                                    found = Some(j);
                                    break 'search;
                                }
                                j = next[j as usize];
                            }
                        }
                    }
                }
            }
            match found {
                Some(j) => {
                    remap[i] = j;
                    rep.welded_vertices += 1;
                }
                None => {
                    let h = head.entry(key).or_insert(u32::MAX);
                    next[i] = *h;
                    *h = i as u32;
                }
            }
        }
    }

    // 2. Faces: non-finite, degenerate, duplicate.
    let area_tol = cfg.zero_area_tolerance.max(0.0) * diag * diag;
    let mut seen: FxMap<[u32; 3], ()> = FxMap::default();
    seen.reserve(triangles.len());
    let mut tris = Vec::with_capacity(triangles.len());
    for t in &triangles {
        if t.iter().any(|&i| !finite[i as usize]) {
            rep.nonfinite_faces += 1;
            continue;
        }
        let t = t.map(|i| remap[i as usize]);
        let [a, b, c] = t.map(|i| positions[i as usize]);
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] || 0.5 * (b - a).cross(c - a).length() <= area_tol {
            rep.zero_area_faces += 1;
            continue;
        }
        let mut key = t;
        key.sort_unstable();
        if seen.insert(key, ()).is_some() {
            rep.duplicate_faces += 1;
            continue;
        }
        tris.push(t);
    }
    drop(seen);

    // 3. Compact: keep referenced representatives only.
    let mut new_index = vec![u32::MAX; nv];
    let mut out_pos = vec![];
    let mut out_nrm = vec![];
    for t in tris.iter_mut() {
        for i in t.iter_mut() {
            let old = *i as usize;
            if new_index[old] == u32::MAX {
                new_index[old] = out_pos.len() as u32;
                out_pos.push(positions[old]);
                if let Some(n) = &normals {
                    out_nrm.push(n.get(old).copied().unwrap_or(DVec3::ZERO));
                }
            }
            *i = new_index[old];
        }
    }
    let representatives = (0..nv).filter(|&i| finite[i] && remap[i] == i as u32).count();
    rep.unreferenced_vertices = representatives - out_pos.len();
    let mut mesh = Mesh::new(out_pos, tris);

    // 4. Orientation.
    let topo = Topology::new(&mesh.triangles, mesh.positions.len());
    rep.boundary_edges = topo.boundary_count();
    rep.nonmanifold_edges = topo.nonmanifold_count();
    if cfg.orient {
        orient(&mut mesh, &topo, &mut rep);
    }
    if normals.is_some() {
        let area = crate::contour::vertex_normals(&mesh);
        for (n, a) in out_nrm.iter_mut().zip(&area) {
            let u = n.normalize_or_zero();
            *n = if u == DVec3::ZERO {
                *a
            } else if u.dot(*a) < 0.0 {
                -u
            } else {
                u
            };
        }
        mesh.normals = Some(out_nrm);
    }
    rep.vertices = mesh.positions.len();
    rep.edges = topo.len();
    rep.triangles = mesh.triangles.len();
    (mesh, rep)
}

/// Does face `t` traverse `a → b` (true) or `b → a` (false)?
fn traverses(t: &[u32; 3], a: u32, b: u32) -> bool {
    (0..3).any(|k| t[k] == a && t[(k + 1) % 3] == b)
}

fn orient(mesh: &mut Mesh, topo: &Topology, rep: &mut LoadReport) {
    let nf = mesh.triangles.len();
    let mut comp = vec![u32::MAX; nf];
    let mut flip = vec![false; nf];
    let mut queue = VecDeque::new();
    let mut comps: Vec<(Vec<u32>, bool)> = vec![];
    for seed in 0..nf {
        if comp[seed] != u32::MAX {
            continue;
        }
        let c = comps.len() as u32;
        comp[seed] = c;
        queue.push_back(seed as u32);
        let mut members = vec![];
        let mut closed = true;
        while let Some(f) = queue.pop_front() {
            members.push(f);
            let tf = mesh.triangles[f as usize];
            for k in 0..3 {
                let e = topo.face_edges[f as usize][k] as usize;
                let faces = topo.faces(e);
                if faces.len() != 2 {
                    closed = false;
                    continue;
                }
                let g = if faces[0] == f { faces[1] } else { faces[0] };
                let (a, b) = (tf[k], tf[(k + 1) % 3]);
                // As stored, f runs a→b if not flipped; g must run b→a for consistency.
                let f_ab = !flip[f as usize];
                let g_ab_stored = traverses(&mesh.triangles[g as usize], a, b);
                let want_g_flip = g_ab_stored == f_ab;
                if comp[g as usize] == u32::MAX {
                    comp[g as usize] = c;
                    flip[g as usize] = want_g_flip;
                    queue.push_back(g);
                } else if flip[g as usize] != want_g_flip && f < g {
                    rep.orientation_conflicts += 1;
                }
            }
        }
        comps.push((members, closed));
    }
    for (t, &fl) in mesh.triangles.iter_mut().zip(&flip) {
        if fl {
            t.swap(1, 2);
        }
    }
    rep.flipped_faces = flip.iter().filter(|&&x| x).count();
    rep.components = comps.len();
    for (members, closed) in &comps {
        if !closed {
            continue;
        }
        rep.closed_components += 1;
        let vol: f64 = members
            .iter()
            .map(|&f| {
                let [a, b, c] = mesh.triangles[f as usize].map(|i| mesh.positions[i as usize]);
                a.dot(b.cross(c))
            })
            .sum();
        if vol < 0.0 {
            rep.inverted_components += 1;
            for &f in members {
                mesh.triangles[f as usize].swap(1, 2);
            }
        }
    }
}
