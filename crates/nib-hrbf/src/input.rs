//! Oriented point sets: reading them, and making them from triangle meshes ([VB10] §7: "points
//! `{xⱼ}` and normals `{nⱼ}` … are the input").
//!
//! Parsers work on bytes already read (the CLI owns file access); [`read_oriented`] is a
//! convenience that reads a file and picks the parser by extension. Every parse error names the
//! file, the 1-based line and the field; no input panics. Non-finite *coordinates* are parse
//! errors; zero or non-finite *normals* are accepted here and dropped by [`crate::clean`] with a
//! warning, so a few bad normals do not reject a whole scan.
//!
//! Mesh sampling ([`sample_uniform`], [`sample_blue_noise`]) takes normals from the faces, so
//! the mesh must be wound consistently outward (counter-clockwise seen from outside).

use crate::grid::Grid;
use crate::HrbfError;
use glam::DVec3;
use std::path::Path;

/// Points with one normal each (outward, not necessarily unit length until cleaned).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OrientedPoints {
    /// Sample positions.
    pub points: Vec<DVec3>,
    /// Normals, `normals[i]` at `points[i]`.
    pub normals: Vec<DVec3>,
}

impl OrientedPoints {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.points.len()
    }
    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    /// Reverses every normal (e.g. for `horse.ply`, whose normals point inward).
    pub fn flip_normals(&mut self) {
        for n in &mut self.normals {
            *n = -*n;
        }
    }
    /// Bounding box of the points.
    pub fn bounds(&self) -> nib_field::Aabb {
        nib_field::Aabb::of_points(self.points.iter().copied())
    }
    /// A subset: the samples at `idx`, in that order.
    pub fn select(&self, idx: &[usize]) -> OrientedPoints {
        OrientedPoints {
            points: idx.iter().map(|&i| self.points[i]).collect(),
            normals: idx.iter().map(|&i| self.normals[i]).collect(),
        }
    }
    /// Checks that both arrays have the same length.
    pub fn check_lengths(&self) -> Result<(), HrbfError> {
        if self.points.len() != self.normals.len() {
            return Err(HrbfError::Invalid(format!("{} points but {} normals", self.points.len(), self.normals.len())));
        }
        Ok(())
    }
}

fn perr(path: &str, line: usize, field: &str, msg: impl Into<String>) -> HrbfError {
    HrbfError::Parse { path: path.to_string(), line, field: field.to_string(), msg: msg.into() }
}

/// Parses one whitespace-separated line of exactly `names.len()` numbers.
fn parse_numbers<const K: usize>(
    line: &str,
    lineno: usize,
    path: &str,
    names: [&str; K],
    finite: bool,
) -> Result<[f64; K], HrbfError> {
    let mut out = [0.0; K];
    let mut toks = line.split_whitespace();
    for (k, name) in names.iter().enumerate() {
        let t = toks.next().ok_or_else(|| perr(path, lineno, name, format!("missing (expected {K} numbers)")))?;
        let v: f64 = t.parse().map_err(|_| perr(path, lineno, name, format!("not a number: {t:?}")))?;
        if finite && !v.is_finite() {
            return Err(perr(path, lineno, name, format!("not finite: {t:?}")));
        }
        out[k] = v;
    }
    if let Some(t) = toks.next() {
        return Err(perr(path, lineno, "line", format!("unexpected extra value {t:?} (expected {K} numbers)")));
    }
    Ok(out)
}

/// Non-blank, non-comment lines with their 1-based numbers.
fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

/// Parses `.pwn`: the point count N, then N lines `x y z`, then N lines `nx ny nz`.
pub fn parse_pwn(text: &str, path: &str) -> Result<OrientedPoints, HrbfError> {
    let mut lines = content_lines(text);
    let (l0, first) = lines.next().ok_or_else(|| perr(path, 1, "point count", "empty file"))?;
    let n: usize = first.parse().map_err(|_| perr(path, l0, "point count", format!("not a count: {first:?}")))?;
    // Each record needs at least 6 bytes ("0 0 0\n"), so a larger count cannot be right; this
    // also keeps a corrupt header from allocating without bound.
    if n > text.len() / 6 + 1 {
        return Err(perr(path, l0, "point count", format!("{n} points cannot fit in {} bytes", text.len())));
    }
    let mut pts = OrientedPoints { points: Vec::with_capacity(n), normals: Vec::with_capacity(n) };
    let mut last = l0;
    for k in 0..2 * n {
        let Some((ln, l)) = lines.next() else {
            let what = if k < n { "x" } else { "nx" };
            let msg = if k < n {
                format!("unexpected end of file after {k} of {n} points")
            } else {
                format!("unexpected end of file after {} of {n} normals", k - n)
            };
            return Err(perr(path, last + 1, what, msg));
        };
        last = ln;
        if k < n {
            let [x, y, z] = parse_numbers(l, ln, path, ["x", "y", "z"], true)?;
            pts.points.push(DVec3::new(x, y, z));
        } else {
            let [x, y, z] = parse_numbers(l, ln, path, ["nx", "ny", "nz"], false)?;
            pts.normals.push(DVec3::new(x, y, z));
        }
    }
    if let Some((ln, l)) = lines.next() {
        return Err(perr(path, ln, "line", format!("trailing data after {n} points and normals: {l:?}")));
    }
    Ok(pts)
}

/// Parses XYZ text: one sample per line, `x y z nx ny nz` (blank lines and `#` comments skipped).
pub fn parse_xyz(text: &str, path: &str) -> Result<OrientedPoints, HrbfError> {
    let mut pts = OrientedPoints::default();
    for (ln, l) in content_lines(text) {
        let [x, y, z, nx, ny, nz] = parse_numbers(l, ln, path, ["x", "y", "z", "nx", "ny", "nz"], false)?;
        for (v, name) in [(x, "x"), (y, "y"), (z, "z")] {
            if !v.is_finite() {
                return Err(perr(path, ln, name, format!("not finite: {v}")));
            }
        }
        pts.points.push(DVec3::new(x, y, z));
        pts.normals.push(DVec3::new(nx, ny, nz));
    }
    Ok(pts)
}

fn prop_f64(p: &ply_rs_bw::ply::Property) -> Option<f64> {
    use ply_rs_bw::ply::Property as P;
    Some(match *p {
        P::Char(v) => v as f64,
        P::UChar(v) => v as f64,
        P::Short(v) => v as f64,
        P::UShort(v) => v as f64,
        P::Int(v) => v as f64,
        P::UInt(v) => v as f64,
        P::Float(v) => v as f64,
        P::Double(v) => v,
        _ => return None,
    })
}

/// Parses a PLY file (ASCII or binary) whose `vertex` element has `x y z nx ny nz`.
///
/// Binary errors cannot name a text line; they report line 0 and the vertex index.
pub fn parse_ply(bytes: &[u8], path: &str) -> Result<OrientedPoints, HrbfError> {
    use ply_rs_bw::{parser::Parser, ply::DefaultElement};
    let mut src = bytes;
    let ply = Parser::<DefaultElement>::new().read_ply(&mut src).map_err(|e| perr(path, 0, "ply", e.to_string()))?;
    let verts = ply.payload.get("vertex").ok_or_else(|| perr(path, 0, "vertex", "no vertex element"))?;
    let mut pts = OrientedPoints { points: Vec::with_capacity(verts.len()), normals: Vec::with_capacity(verts.len()) };
    for (i, v) in verts.iter().enumerate() {
        let get = |name: &str| -> Result<f64, HrbfError> {
            let p = v.get(name).ok_or_else(|| {
                let what = if name.starts_with('n') { " (an oriented point set needs normals)" } else { "" };
                perr(path, 0, name, format!("vertex {i}: no {name} property{what}"))
            })?;
            prop_f64(p).ok_or_else(|| perr(path, 0, name, format!("vertex {i}: {name} is a list, not a number")))
        };
        let p = DVec3::new(get("x")?, get("y")?, get("z")?);
        let n = DVec3::new(get("nx")?, get("ny")?, get("nz")?);
        if !p.is_finite() {
            return Err(perr(path, 0, "x", format!("vertex {i}: position not finite: {p}")));
        }
        pts.points.push(p);
        pts.normals.push(n);
    }
    Ok(pts)
}

/// Parses by extension: `.pwn`, `.ply`, anything else as XYZ text (`.xyz`, `.txt`, `.npts`).
pub fn parse_oriented(bytes: &[u8], path: &str) -> Result<OrientedPoints, HrbfError> {
    let ext = Path::new(path).extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext == "ply" {
        return parse_ply(bytes, path);
    }
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()].iter().filter(|&&b| b == b'\n').count() + 1;
        perr(path, line, "text", "not valid UTF-8")
    })?;
    if ext == "pwn" {
        parse_pwn(text, path)
    } else {
        parse_xyz(text, path)
    }
}

/// Reads a file and parses it with [`parse_oriented`] (a convenience for tools and tests).
pub fn read_oriented(path: &Path) -> Result<OrientedPoints, HrbfError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| HrbfError::Io { path: name.clone(), msg: e.to_string() })?;
    parse_oriented(&bytes, &name)
}

/// Areas (prefix sums) and unit normals of the faces, validating indices and coordinates.
struct MeshAreas {
    cum: Vec<f64>,
    normals: Vec<DVec3>,
    total: f64,
}

fn mesh_areas(verts: &[DVec3], faces: &[[u32; 3]]) -> Result<MeshAreas, HrbfError> {
    let mut cum = Vec::with_capacity(faces.len());
    let mut normals = Vec::with_capacity(faces.len());
    let mut total = 0.0;
    for (fi, f) in faces.iter().enumerate() {
        for &v in f {
            if v as usize >= verts.len() {
                return Err(HrbfError::Mesh {
                    face: fi,
                    msg: format!("vertex index {v} out of range ({} vertices)", verts.len()),
                });
            }
        }
        let [a, b, c] = f.map(|v| verts[v as usize]);
        if !(a.is_finite() && b.is_finite() && c.is_finite()) {
            return Err(HrbfError::Mesh { face: fi, msg: "vertex coordinates not finite".into() });
        }
        let cr = (b - a).cross(c - a);
        let area = 0.5 * cr.length();
        // Degenerate faces get zero area and so are never picked.
        total += if area > 0.0 { area } else { 0.0 };
        cum.push(total);
        normals.push(if area > 0.0 { cr / (2.0 * area) } else { DVec3::ZERO });
    }
    if !(total > 0.0) {
        return Err(HrbfError::Mesh { face: 0, msg: "the mesh has no face with positive area".into() });
    }
    Ok(MeshAreas { cum, normals, total })
}

fn draw(m: &MeshAreas, verts: &[DVec3], faces: &[[u32; 3]], rng: &mut fastrand::Rng) -> (DVec3, DVec3) {
    let u = rng.f64() * m.total;
    let fi = m.cum.partition_point(|&c| c <= u).min(faces.len() - 1);
    let [a, b, c] = faces[fi].map(|v| verts[v as usize]);
    let r1 = rng.f64().sqrt();
    let r2 = rng.f64();
    (a * (1.0 - r1) + b * (r1 * (1.0 - r2)) + c * (r1 * r2), m.normals[fi])
}

/// `n` points uniformly distributed by area over a triangle mesh (seeded), normals from the
/// faces (`(b − a) × (c − a)`, so outward for counter-clockwise winding).
pub fn sample_uniform(verts: &[DVec3], faces: &[[u32; 3]], n: usize, seed: u64) -> Result<OrientedPoints, HrbfError> {
    let m = mesh_areas(verts, faces)?;
    let mut rng = fastrand::Rng::with_seed(seed);
    let mut pts = OrientedPoints { points: Vec::with_capacity(n), normals: Vec::with_capacity(n) };
    for _ in 0..n {
        let (p, nn) = draw(&m, verts, faces, &mut rng);
        pts.points.push(p);
        pts.normals.push(nn);
    }
    Ok(pts)
}

/// An indexed binary max-heap over candidate weights (ties: smaller index first), so that a
/// weight can decrease in place; a lazy `BinaryHeap` would hold millions of stale entries.
struct WeightHeap {
    heap: Vec<u32>,
    pos: Vec<u32>,
}

impl WeightHeap {
    fn above(w: &[f64], a: u32, b: u32) -> bool {
        let (wa, wb) = (w[a as usize], w[b as usize]);
        wa > wb || (wa == wb && a < b)
    }
    fn new(w: &[f64]) -> WeightHeap {
        let m = w.len();
        let mut h = WeightHeap { heap: (0..m as u32).collect(), pos: (0..m as u32).collect() };
        for i in (0..m / 2).rev() {
            h.down(w, i);
        }
        h
    }
    fn swap(&mut self, i: usize, j: usize) {
        self.heap.swap(i, j);
        self.pos[self.heap[i] as usize] = i as u32;
        self.pos[self.heap[j] as usize] = j as u32;
    }
    fn down(&mut self, w: &[f64], mut i: usize) {
        loop {
            let (l, r) = (2 * i + 1, 2 * i + 2);
            let mut top = i;
            if l < self.heap.len() && Self::above(w, self.heap[l], self.heap[top]) {
                top = l;
            }
            if r < self.heap.len() && Self::above(w, self.heap[r], self.heap[top]) {
                top = r;
            }
            if top == i {
                return;
            }
            self.swap(i, top);
            i = top;
        }
    }
    fn pop(&mut self, w: &[f64]) -> Option<usize> {
        let last = self.heap.len().checked_sub(1)?;
        self.swap(0, last);
        let top = self.heap.pop()?;
        self.pos[top as usize] = u32::MAX;
        if !self.heap.is_empty() {
            self.down(w, 0);
        }
        Some(top as usize)
    }
    /// Restores the order after `w[i]` decreased.
    fn decreased(&mut self, w: &[f64], i: usize) {
        let p = self.pos[i];
        if p != u32::MAX {
            self.down(w, p as usize);
        }
    }
}

/// `n` blue-noise points on a triangle mesh: `oversample · n` uniform candidates reduced to `n`
/// by weighted sample elimination (Yuksel 2015: repeatedly remove the candidate with the most
/// close neighbours, weight `(1 − d / 2r_max)⁸` within `2r_max`, `r_max = √(A / (2√3 n))`).
/// Distances are Euclidean, not geodesic, which only matters across thin parts.
pub fn sample_blue_noise(
    verts: &[DVec3],
    faces: &[[u32; 3]],
    n: usize,
    oversample: usize,
    seed: u64,
) -> Result<OrientedPoints, HrbfError> {
    let cand = sample_uniform(verts, faces, n * oversample.max(1), seed)?;
    let m = cand.len();
    if n == 0 || m <= n {
        return Ok(cand);
    }
    let area = mesh_areas(verts, faces)?.total;
    let r2 = 2.0 * (area / (2.0 * 3f64.sqrt() * n as f64)).sqrt();
    let grid = Grid::new(&cand.points, r2, 4 * m);
    // Neighbour lists with weights, CSR.
    let mut nb_start = vec![0usize; m + 1];
    let mut nb: Vec<(u32, f64)> = Vec::new();
    let mut tmp = Vec::new();
    let mut weight = vec![0.0; m];
    for i in 0..m {
        grid.within(&cand.points, cand.points[i], r2, &mut tmp);
        for &j in &tmp {
            if j != i {
                let d = cand.points[i].distance(cand.points[j]);
                let w = (1.0 - d / r2).powi(8);
                nb.push((j as u32, w));
                weight[i] += w;
            }
        }
        nb_start[i + 1] = nb.len();
    }
    let mut alive = vec![true; m];
    let mut heap = WeightHeap::new(&weight);
    let mut left = m;
    while left > n {
        let Some(i) = heap.pop(&weight) else { break };
        alive[i] = false;
        left -= 1;
        for &(j, wij) in &nb[nb_start[i]..nb_start[i + 1]] {
            let j = j as usize;
            if alive[j] {
                weight[j] -= wij;
                heap.decreased(&weight, j);
            }
        }
    }
    let keep: Vec<usize> = (0..m).filter(|&i| alive[i]).collect();
    Ok(cand.select(&keep))
}
