//! `nib bench --suite hrbf | mesh`: the rows of [VB10] Table 1 and [FT] Table 3.1 on the shared
//! test models (`../shared/data/models` beside the repository, or `$NIB_DATA`).
//!
//! Every row is timed end to end on this machine with all threads; figures are medians where a
//! row is repeated. The rows print as a Markdown table, or JSON with `--json`.

use glam::DVec3;
use nib_hrbf::{fit_dense, fit_pou, DenseConfig, OrientedPoints, PouConfig};
use nib_mesh::{Mesh, MeshModel, MeshRenderConfig};
use nib_points::{PointSet, PointsConfig, SeedSource};
use nib_render::{Camera, Projection};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One measured row.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// What was timed.
    pub row: String,
    /// The paper's figure, as printed.
    pub paper: String,
    /// The target.
    pub target: String,
    /// The measured figure.
    pub measured: String,
    /// Seconds (or per-view seconds), for machines.
    pub seconds: f64,
    /// Extra numbers (counts, errors, rates).
    pub detail: String,
}

/// Where the shared test models are.
pub fn data_dir() -> PathBuf {
    if let Ok(d) = std::env::var("NIB_DATA") {
        return PathBuf::from(d);
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    for c in [PathBuf::from("../shared/data/models"), root.join("../shared/data/models")] {
        if c.is_dir() {
            return c;
        }
    }
    PathBuf::from("../shared/data/models")
}

fn load_mesh(name: &str) -> Result<Mesh, String> {
    let p = data_dir().join(name);
    nib_mesh::load(&p).map(|(m, _)| m).map_err(|e| e.to_string())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

fn samples(mesh: &Mesh, n: usize) -> Result<OrientedPoints, String> {
    nib_hrbf::input::sample_blue_noise(&mesh.positions, &mesh.triangles, n, 6, 1).map_err(|e| e.to_string())
}

fn framed(lo: DVec3, hi: DVec3, w: u32, h: u32, view: DVec3) -> Camera {
    let c = 0.5 * (lo + hi);
    let r = 0.5 * (hi - lo).length();
    let fov: f64 = 30.0;
    Camera {
        eye: c + view.normalize() * (r / (0.9 * (0.5 * fov.to_radians()).sin())),
        target: c,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: fov },
        width: w,
        height: h,
    }
}

/// [VB10] Table 1 rows: fits, point generation and per-view re-render.
pub fn hrbf_rows(quick: bool, log: &dyn Fn(&str)) -> Result<Vec<Row>, String> {
    let mut rows = vec![];
    let head = load_mesh("max-planck-decimated.obj")?;
    // Fits: the default null-space Cholesky and the paper's LBLᵀ (LAPACK DSYSV's method); the
    // 1,024-sample fits are the median of three.
    use nib_hrbf::fit::DenseSolver;
    for (n, solver, paper, target) in [
        (1024usize, DenseSolver::NullSpaceCholesky, "5 s", "≤ 0.5 s"),
        (1024, DenseSolver::Lblt, "5 s", "≤ 0.5 s"),
        (4096, DenseSolver::NullSpaceCholesky, "283 s", "≤ 40 s"),
        (4096, DenseSolver::Lblt, "283 s", "≤ 40 s"),
    ] {
        if quick && n > 1024 {
            continue;
        }
        log(&format!("dense fit, {n} samples, {solver:?}"));
        let pts = samples(&head, n)?;
        let cfg = DenseConfig { solver, ..DenseConfig::default() };
        let mut runs = vec![];
        for _ in 0..if n <= 1024 { 3 } else { 1 } {
            runs.push(fit_dense(&pts, &cfg).map_err(|e| e.to_string())?.1);
        }
        runs.sort_by(|a, b| a.total_s().total_cmp(&b.total_s()));
        let st = &runs[runs.len() / 2];
        rows.push(Row {
            row: format!("fit, {n} samples, dense exact ({solver:?})"),
            paper: paper.into(),
            target: target.into(),
            measured: format!("{:.2} s", st.total_s()),
            seconds: st.total_s(),
            detail: format!(
                "assemble {:.2} s, factor {:.2} s at {:.1} GFLOP/s (n³/3 of the full system), max |f(xᵢ)|/size {:.1e}",
                st.assemble_s, st.factor_s, st.factor_gflops, st.max_value_residual
            ),
        });
    }
    log("partition-of-unity fit, 4096 samples");
    let pts4k = samples(&head, 4096)?;
    let (head_f, st) = fit_pou(&pts4k, &PouConfig::default()).map_err(|e| e.to_string())?;
    rows.push(Row {
        row: "fit, 4,096 samples, scalable (partition of unity)".into(),
        paper: "–".into(),
        target: "≤ 5 s, error ≤ 1e-6 × size".into(),
        measured: format!("{:.2} s", st.total_s()),
        seconds: st.total_s(),
        detail: format!(
            "max |f(xᵢ)|/size {:.1e}, {} local fits of ≤ {} samples",
            st.max_value_residual, st.fit_leaves, st.max_local
        ),
    });
    if !quick {
        log("partition-of-unity fit, 100,000 samples");
        let arm = load_mesh("armadillo.obj")?;
        let pts = samples(&arm, 100_000)?;
        let (_, st) = fit_pou(&pts, &PouConfig::default()).map_err(|e| e.to_string())?;
        rows.push(Row {
            row: "fit, 100,000 samples, scalable".into(),
            paper: "–".into(),
            target: "≤ 60 s".into(),
            measured: format!("{:.1} s", st.total_s()),
            seconds: st.total_s(),
            detail: format!("max |f(xᵢ)|/size {:.1e}, {} local fits", st.max_value_residual, st.fit_leaves),
        });
    }
    // Point generation on the 4,096-sample head.
    // Seeds are blue-noise samples of the head: 2,032 seeds × 4⁴ stipple children = 520,192
    // points, the paper's count.
    let mut stip = PointsConfig::default();
    let seeds = samples(&head, if quick { 256 } else { 2032 })?;
    stip.seeds.source = SeedSource::Samples(seeds.points);
    stip.refine.stipple_levels = 4;
    log("stipple points on the head");
    let t = Instant::now();
    let set = PointSet::generate(&head_f, &stip).map_err(|e| e.to_string())?;
    let s = t.elapsed().as_secs_f64();
    rows.push(Row {
        row: format!("{}K stipple points (4,096-sample head)", set.points.len() / 1000),
        paper: "520K in 1,789 s".into(),
        target: "≤ 10 s".into(),
        measured: format!("{s:.2} s"),
        seconds: s,
        detail: format!("{} seeds, {} points", set.seeds.points.len(), set.points.len()),
    });
    let mut hatch = PointsConfig::default();
    // 3,375 seeds × 2⁶ direction points (both directions, 5 levels) = 216,000, the paper's count.
    hatch.seeds.source = SeedSource::Samples(samples(&head, if quick { 256 } else { 3375 })?.points);
    hatch.refine.stipple_levels = 0;
    hatch.refine.hatch = Some(nib_points::DirectionField::Principal);
    hatch.refine.hatch_levels = if quick { 3 } else { 5 };
    log("principal-direction hatch points on the head");
    let t = Instant::now();
    let hset = PointSet::generate(&head_f, &hatch).map_err(|e| e.to_string())?;
    let s = t.elapsed().as_secs_f64();
    rows.push(Row {
        row: format!("{}K hatch points, principal directions", hset.points.len() / 1000),
        paper: "216K in 1,747 s".into(),
        target: "≤ 10 s".into(),
        measured: format!("{s:.2} s"),
        seconds: s,
        detail: format!("{} seeds, {} points", hset.seeds.points.len(), hset.points.len()),
    });
    // Per-view re-render of ~700K points at 1024².
    // 2,734 seeds × 256 = 699,904 points.
    let mut big = stip.clone();
    big.seeds.source = SeedSource::Samples(samples(&head, if quick { 256 } else { 2734 })?.points);
    log("per-view re-render");
    let set = PointSet::generate(&head_f, &big).map_err(|e| e.to_string())?;
    let b = nib_field::Field::bounds(&head_f);
    let cam0 = framed(b.min, b.max, 1024, 1024, DVec3::new(0.3, 0.2, 1.0));
    // An interactive re-render keeps its buffers between views.
    let mut out = nib_points::GrayImage::default();
    let (mut bufs, mut img) = (nib_points::shade::ShadeBuffers::default(), nib_points::PointImage::default());
    // Steady state: the first views of the orbit size the reused buffers and are not timed.
    let (warm, timed) = (3, 15);
    let mut times = vec![];
    for f in 0..warm + timed {
        let cam = cam0.orbit((3.0 * f as f64).to_radians());
        let t = Instant::now();
        // As `nib render` draws a view: the pool's other worker kept awake.
        nib_render::awake(|| {
            set.shade_into(&cam, &big.shade, &mut bufs, &mut img);
            nib_points::splat::splat_into(&img, &mut out);
        });
        if f >= warm {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    let (lo, hi) = times.iter().fold((f64::INFINITY, 0f64), |(a, b), &t| (a.min(t), b.max(t)));
    let m = median(times);
    rows.push(Row {
        row: format!("per-view re-render, {}K points, 1024² image", set.points.len() / 1000),
        paper: "9 fps".into(),
        target: "≥ 30 fps".into(),
        measured: format!("{:.0} fps", 1.0 / m.max(1e-9)),
        seconds: m,
        detail: format!(
            "classification + tone + attenuation + splat; PNG encoding excluded; median of {timed} views ({:.0}–{:.0} fps)",
            1.0 / hi.max(1e-9),
            1.0 / lo.max(1e-9)
        ),
    });
    Ok(rows)
}

/// [FT] Table 3.1 rows: preprocessing and per-view time at growing triangle counts, and the
/// error-removal figure.
pub fn mesh_rows(quick: bool, log: &dyn Fn(&str)) -> Result<Vec<Row>, String> {
    let mut rows = vec![];
    let cfg = MeshRenderConfig::default();
    let cases: Vec<(&str, usize, &str)> = vec![
        ("bunny-lowres.obj", 0, "[FT] 4K-face error removal 1 ms"),
        ("dragon-res3.ply", 0, "[FT] 45K-face error removal 60 ms"),
        ("bunny-manifold-3k.obj", 100_000, "[FT] ~110K: 6 s / 1 s"),
        ("hand-closed.obj", 250_000, "[FT] ~270K: 14 s / 2 s"),
        ("elephant.obj", 700_000, "[FT] ~725K: 235 s / 7 s"),
    ];
    for (name, min_tris, paper) in cases {
        if quick && min_tris > 100_000 {
            continue;
        }
        log(&format!("mesh {name} ≥ {min_tris} triangles"));
        let t = Instant::now();
        let mut mesh = load_mesh(name)?;
        let load_s = t.elapsed().as_secs_f64();
        if min_tris > 0 {
            mesh = nib_mesh::subdivide_to(&mesh, min_tris);
        }
        let tris = mesh.triangles.len();
        let t = Instant::now();
        let model = MeshModel::new(mesh, &cfg);
        let pre_s = t.elapsed().as_secs_f64();
        let (lo, hi) = model.mesh.bounds();
        let cam0 = framed(lo, hi, 1024, 1024, DVec3::new(0.4, 0.3, 1.0));
        let mut times = vec![];
        let mut filter = vec![];
        for f in 0..5 {
            let cam = cam0.orbit((4.0 * f as f64).to_radians());
            let t = Instant::now();
            let (_, st) = nib_render::awake(|| nib_mesh::render(&model, &cam, &cfg));
            times.push(t.elapsed().as_secs_f64());
            filter.push(st.seconds.filter);
        }
        let m = median(times);
        let label = if min_tris > 0 { format!("{name} subdivided") } else { name.to_string() };
        rows.push(Row {
            row: format!("{label}, {tris} triangles"),
            paper: paper.into(),
            target: if min_tris >= 700_000 { "≤ 1 s preprocessing, ≤ 50 ms per view".into() } else { "–".into() },
            measured: format!("{:.2} s load, {:.2} s preprocess, {:.1} ms per view", load_s, pre_s, 1e3 * m),
            seconds: m,
            detail: format!("error removal (filter) {:.2} ms per view", 1e3 * median(filter)),
        });
    }
    Ok(rows)
}

/// Print rows as a Markdown table.
pub fn print_rows(out: &mut dyn std::io::Write, title: &str, rows: &[Row]) {
    let _ = writeln!(out, "\n{title}");
    let _ = writeln!(out, "| row | paper | target | measured | detail |");
    let _ = writeln!(out, "| --- | --- | --- | --- | --- |");
    for r in rows {
        let _ = writeln!(out, "| {} | {} | {} | {} | {} |", r.row, r.paper, r.target, r.measured, r.detail);
    }
}
