//! `nib`: the command-line pen-and-ink renderer. Parses arguments, reads and writes files, and
//! prints; everything else lives in the library crates.

mod bench_suites;
mod frames;

use anyhow::Context;
use clap::{Parser, Subcommand};
use nib_io::{Format, WriteOptions};
use nib_render::{reference, HiddenLines, Renderer, Scene};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

const EXAMPLES: &str = "Examples:
  nib render examples/peanut.rhai -o peanut.svg -o peanut.png
  nib render examples/torus.rhai -o torus.pdf --hidden --stats stats.json
  nib render examples/pear.rhai -o orbit.svg --frames 36
  nib render examples/peanut.rhai -o peanut.json && nib eval examples/peanut.rhai peanut.json";

/// nib — pen-and-ink illustrations of implicit surfaces.
#[derive(Parser)]
#[command(name = "nib", version, about, after_help = EXAMPLES)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Render a scene to SVG, PNG, PDF or JSON (the format follows each output's extension).
    #[command(after_help = "Examples:
  nib render examples/goblet.rhai -o goblet.svg
  nib render examples/goblet.rhai -o goblet.png -o goblet.pdf --seed 3
  nib render examples/torus.rhai -o t.svg --frames 12   # writes t_0000.svg … t_0011.svg")]
    Render {
        /// Scene file (a Rhai script; see docs/scene-format.md).
        scene: PathBuf,
        /// Output file(s): .svg, .png, .pdf or .json. Repeat for several formats.
        #[arg(short, long = "output", required = true)]
        output: Vec<PathBuf>,
        /// Override the scene's random seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Write per-stage wall times and counts as JSON.
        #[arg(long)]
        stats: Option<PathBuf>,
        /// Render N frames orbiting the target (particles persist); files get a _NNNN suffix.
        #[arg(long, default_value_t = 1)]
        frames: usize,
        /// Total orbit angle in degrees for --frames.
        #[arg(long, default_value_t = 360.0)]
        orbit_deg: f64,
        /// Also draw hidden lines, dashed and grey, in their own layer.
        #[arg(long)]
        hidden: bool,
        /// Draw hidden lines as lighter ink ("transparency") in their own layer.
        #[arg(long)]
        ghost: bool,
        /// Write centre-lines (for pen plotters) instead of filled ink outlines.
        #[arg(long)]
        centerline: bool,
        /// Override a field of the scene's `scene(#{...})` map, e.g. `--set ink='"serrated"'`
        /// or `--set particles=8000` (the value is a Rhai expression). Repeatable.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Reproduce the papers' performance tables: steady-state frames per second of the full
    /// per-frame work on an orbiting camera, and particle initialisation time.
    #[command(after_help = "Examples:
  nib bench                       # the [F05] Table 1 models in examples/ and examples/paper/
  nib bench --frames 10 --json    # more frames, machine-readable
  nib bench examples/torus.rhai   # any scenes")]
    Bench {
        /// Scenes to time (default: the [F05] Table 1 models).
        scenes: Vec<PathBuf>,
        /// Frames to time per model, after the first (which creates the particles) and the
        /// warm-up frames (16: one whole round of the fallback scan on a model where it stays
        /// quiet).
        #[arg(long, default_value_t = 16)]
        frames: usize,
        /// Orbit frames run untimed before them, so that the timed ones are in the steady state
        /// of an orbit: particles at rest (the pear's by the 35th frame, the goblet's by the
        /// 70th; the seashell keeps two moving), and the fallback scan's round as long as the
        /// model lets it grow (from the 13th frame where the scan stays quiet).
        #[arg(long, default_value_t = 80)]
        warmup: usize,
        /// Particles per model ([F05] timed 3000).
        #[arg(long, default_value_t = 3000)]
        particles: usize,
        /// Particles for the initialisation row ([FT]: 15,000 on the stalagmite).
        #[arg(long, default_value_t = 15_000)]
        init_particles: usize,
        /// Override the silhouette fallback grid spacing in pixels (0 = particle seeds only).
        #[arg(long)]
        fallback_px: Option<f64>,
        /// Override how many orbit frames share one fallback scan (1 = a full scan every frame).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1000))]
        fallback_frames: Option<u32>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Which table: f05 ([F05] Table 1, the default), hrbf ([VB10] Table 1), mesh ([FT]
        /// Table 3.1), or all.
        #[arg(long, default_value = "f05", value_parser = ["f05", "hrbf", "mesh", "all"])]
        suite: String,
        /// Smaller sizes for a quick look (skips the slowest rows).
        #[arg(long)]
        quick: bool,
    },
    /// Score a drawing's silhouettes against a ray-cast reference of the same scene.
    #[command(after_help = "Example:
  nib render examples/peanut.rhai -o p.json && nib eval examples/peanut.rhai p.json --json")]
    Eval {
        /// Scene file.
        scene: PathBuf,
        /// Drawing exported by `nib render -o FILE.json`.
        drawing: PathBuf,
        /// Print the figures as JSON.
        #[arg(long)]
        json: bool,
        /// Reference supersampling factor (≥ 2 recommended).
        #[arg(long, default_value_t = 2)]
        supersample: u32,
        /// Distance tolerance in pixels.
        #[arg(long, default_value_t = 1.0)]
        tol: f64,
        /// Write a PNG showing missed contours (red), stray ink (blue) and hidden ink (orange).
        #[arg(long)]
        diff: Option<PathBuf>,
    },
}

/// Bad input (exit code 2) versus a failure (exit code 1).
enum Failure {
    Input(String),
    Other(anyhow::Error),
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Other(e)
    }
}

fn input<T>(msg: String) -> Result<T, Failure> {
    Err(Failure::Input(msg))
}

fn load_scene(path: &Path) -> Result<Scene, Failure> {
    load_scene_with(path, &[])
}

fn load_scene_with(path: &Path, set: &[String]) -> Result<Scene, Failure> {
    match load_document_with(path, set)?.document {
        nib_scene::Document::Strokes(s) => Ok(s),
        nib_scene::Document::Points(p) => Ok(p.scene),
        nib_scene::Document::Mesh(_) => {
            input(format!("{}: this scene's model is a mesh; this command needs an implicit surface", path.display()))
        }
    }
}

fn load_document_with(path: &Path, set: &[String]) -> Result<nib_scene::Loaded, Failure> {
    let src = match std::fs::read_to_string(path) {
        Ok(s) => s,
        Err(e) => return input(format!("{}: cannot read scene: {e}", path.display())),
    };
    let mut overrides = vec![];
    for kv in set {
        match kv.split_once('=') {
            Some((k, v)) if !k.trim().is_empty() => overrides.push((k.trim().to_string(), v.to_string())),
            _ => return input(format!("--set {kv}: expected KEY=VALUE")),
        }
    }
    nib_scene::load_document(&src, &path.display().to_string(), &nib_scene::Limits::default(), &overrides)
        .map_err(|e| Failure::Input(e.to_string()))
}

/// Write bytes to `path` via a temporary file in the same folder and a rename, so a reader
/// never sees a half-written file.
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().context("output path has no file name")?;
    let tmp = dir.join(format!(".{}.tmp-{}", name.to_string_lossy(), std::process::id()));
    std::fs::write(&tmp, bytes).with_context(|| format!("{}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        anyhow::anyhow!("{}: cannot rename into place: {e}", path.display())
    })
}

fn numbered(path: &Path, frame: usize, frames: usize) -> PathBuf {
    if frames <= 1 {
        return path.to_path_buf();
    }
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let ext = path.extension().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!("{stem}_{frame:04}.{ext}"))
}

#[derive(Serialize)]
struct FrameReport {
    frame: usize,
    #[serde(flatten)]
    stats: serde_json::Value,
    write_seconds: f64,
}

#[derive(Serialize)]
struct StatsReport {
    scene: String,
    nodes: usize,
    seed: u64,
    threads: usize,
    frames: Vec<FrameReport>,
}

#[allow(clippy::too_many_arguments)]
fn cmd_render(
    scene_path: &Path,
    outputs: &[PathBuf],
    seed: Option<u64>,
    stats: Option<&Path>,
    frames: usize,
    orbit_deg: f64,
    hidden: bool,
    ghost: bool,
    centerline: bool,
    set: &[String],
) -> Result<(), Failure> {
    let mut formats = vec![];
    for o in outputs {
        let ext = o.extension().and_then(|e| e.to_str()).unwrap_or("");
        match Format::from_extension(ext) {
            Some(f) => formats.push(f),
            None => {
                return input(format!(
                    "{}: unknown output format `.{ext}` (expected .svg, .png, .pdf or .json)",
                    o.display()
                ))
            }
        }
    }
    if frames == 0 {
        return input("--frames: expected at least 1".into());
    }
    // Before any rendering: a missing folder would otherwise fail only at the first write, after
    // the work (and name the temporary file rather than the output).
    for o in outputs.iter().map(PathBuf::as_path).chain(stats) {
        let dir = o.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        if !dir.is_dir() {
            return input(format!("{}: cannot write: folder {} does not exist", o.display(), dir.display()));
        }
    }
    let loaded = load_document_with(scene_path, set)?;
    for w in &loaded.warnings {
        eprintln!("warning: {w}");
    }
    let (mut job, cam0, nodes, scene_seed) =
        frames::Job::new(loaded.document).map_err(|m| Failure::Input(format!("{}: {m}", scene_path.display())))?;
    if let Some(s) = seed {
        job.set_seed(s);
    }
    if hidden || ghost {
        job.trace_hidden_in_full();
    }
    let report_base = (scene_path.display().to_string(), nodes, seed.unwrap_or(scene_seed));
    let opts = WriteOptions { hidden, ghost, centerline, ..WriteOptions::default() };
    let bar = indicatif::ProgressBar::new(frames as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {msg} [{bar:30}] {pos}/{len} frames ({elapsed})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message(scene_path.display().to_string());
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    let mut reports = vec![];
    let wants_png = formats.contains(&Format::Png);
    for f in 0..frames {
        let cam = cam0.orbit((orbit_deg * f as f64 / frames as f64).to_radians());
        let out = job.frame(&cam, wants_png);
        let t = Instant::now();
        for (o, fmt) in outputs.iter().zip(&formats) {
            let bytes = match (&out.raster, fmt) {
                (Some(r), Format::Png) => nib_io::png::gray_png(r.width, r.height, &r.data),
                _ => nib_io::write(&out.drawing, *fmt, &opts),
            }
            .map_err(|e| anyhow::anyhow!("{}: {e}", o.display()))?;
            write_atomic(&numbered(o, f, frames), &bytes)?;
        }
        reports.push(FrameReport { frame: f, stats: out.stats, write_seconds: t.elapsed().as_secs_f64() });
        bar.inc(1);
    }
    bar.finish_and_clear();
    if let Some(p) = stats {
        let r = StatsReport {
            scene: report_base.0,
            nodes: report_base.1,
            seed: report_base.2,
            threads: rayon::current_num_threads(),
            frames: reports,
        };
        let mut bytes = serde_json::to_vec_pretty(&r).context("stats")?;
        bytes.push(b'\n');
        write_atomic(p, &bytes)?;
    }
    Ok(())
}

fn cmd_eval(
    scene_path: &Path,
    drawing: &Path,
    json: bool,
    ss: u32,
    tol: f64,
    diff: Option<&Path>,
) -> Result<(), Failure> {
    let step_div = 4.0;
    let doc = load_document_with(scene_path, &[])?.document;
    let bytes = match std::fs::read(drawing) {
        Ok(b) => b,
        Err(e) => return input(format!("{}: cannot read drawing: {e}", drawing.display())),
    };
    let d = nib_io::json::from_json(&bytes).map_err(|e| Failure::Input(format!("{}: {e}", drawing.display())))?;
    let rf = match &doc {
        nib_scene::Document::Mesh(ms) => nib_mesh::reference::reference(&ms.model, &d.camera.unwrap_or(ms.camera), ss),
        nib_scene::Document::Strokes(scene) | nib_scene::Document::Points(nib_scene::PointsScene { scene, .. }) => {
            let cam = d.camera.unwrap_or(scene.camera);
            let s = nib_field::Surface::new(&*scene.model);
            // Where the field has no Lipschitz bound the reference samples four times finer than
            // the renderer, so thin parts the renderer's rays could step over are still ground
            // truth.
            let mut march = nib_render::raycast::MarchConfig::for_bounds(&s.bounds());
            march.step = scene.config.march_step.unwrap_or(march.step) / step_div;
            let rows = u64::from(cam.height * ss.max(1));
            let bar = indicatif::ProgressBar::new(rows);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} reference rays [{bar:30}] {pos}/{len} rows ({elapsed}, {eta} left)",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            let rf = reference::reference_noting(&s, &cam, &march, ss, &|| bar.inc(1));
            bar.finish_and_clear();
            rf
        }
    };
    let ev = reference::evaluate(&rf, &d, tol);
    if let Some(p) = diff {
        let bytes = nib_io::png::diff_png(&d, &ev.missed, &ev.stray, &ev.hidden)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        write_atomic(p, &bytes)?;
    }
    // A closed pipe (`nib eval … | head`) is not an error worth a panic: ignore write errors.
    let mut out = std::io::stdout().lock();
    if json {
        let _ = writeln!(out, "{}", serde_json::to_string_pretty(&ev).context("report")?);
    } else {
        let _ = writeln!(
            out,
            "silhouette recall    {:7.3} %  ({} reference points)",
            100.0 * ev.recall,
            ev.reference_points
        );
        let _ = writeln!(out, "silhouette precision {:7.3} %  ({:.1} px drawn)", 100.0 * ev.precision, ev.drawn_px);
        let _ =
            writeln!(out, "hidden ink           {:7.3} %  ({:.1} px)", 100.0 * ev.hidden_ink + 0.0, ev.hidden_px + 0.0);
        if ev.feature_px > 0.0 {
            let _ = writeln!(
                out,
                "hidden feature ink   {:7.3} %  ({:.1} of {:.1} px)",
                100.0 * ev.hidden_feature_ink + 0.0,
                ev.hidden_feature_px + 0.0,
                ev.feature_px
            );
        }
        let _ = writeln!(
            out,
            "overdrawn ink        {:7.3} %  ({:.1} px)",
            100.0 * ev.overdraw + 0.0,
            ev.overdrawn_px + 0.0
        );
        if ev.silhouette_dots > 0 {
            let _ = writeln!(
                out,
                "silhouette dots      {:7.3} % recall, {:.3} % precision  ({} dots)",
                100.0 * ev.dot_recall,
                100.0 * ev.dot_precision,
                ev.silhouette_dots
            );
        }
        let _ = writeln!(out, "tolerance            {:7.3} px, reference at {}x", ev.tol_px, ss);
        // The figures measure outline ink: say so where the drawing has none (a stippled
        // `technique: "points"` scene, whose silhouettes are dots, read "recall 0 %" with
        // nothing to explain it).
        if ev.drawn_px == 0.0 && ev.feature_px == 0.0 {
            let held: Vec<String> = nib_render::drawing::StrokeClass::ALL
                .iter()
                .rev()
                .map(|&c| (c, d.strokes.iter().filter(|s| s.class() == c).count()))
                .filter(|&(_, n)| n > 0)
                .map(|(c, n)| format!("{n} {}", c.name()))
                .collect();
            let held = if held.is_empty() { "no strokes".to_string() } else { held.join(", ") + " strokes" };
            let _ = writeln!(
                out,
                "note: no silhouette or feature line is drawn with length ({held}): recall and precision measure outline ink, the silhouette dots line a stippled silhouette"
            );
        }
        if ev.thin_capped_rays > 0 {
            let _ = writeln!(
                out,
                "note: {} reference rays used up their bounds for thin sheets (a sheet thinner than the march step may be missed on them)",
                ev.thin_capped_rays
            );
        }
    }
    Ok(())
}

#[derive(Serialize)]
struct BenchRow {
    model: String,
    nodes: usize,
    particles: usize,
    frames: usize,
    warmup: usize,
    median_frame_ms: f64,
    fps_raycast: f64,
    median_frame_ms_surfel: f64,
    fps_surfel: f64,
    agreement: nib_render::Agreement,
    median_stage_ms: std::collections::BTreeMap<String, f64>,
    /// The same for the surfel frames.
    median_stage_ms_surfel: std::collections::BTreeMap<String, f64>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        0.0
    } else {
        v[v.len() / 2]
    }
}

/// The frames `nib bench` runs per model: `warmup` untimed orbit frames after the first, then
/// `frames` timed ones, 3° apart.
#[derive(Clone, Copy, Debug)]
struct Orbit {
    frames: usize,
    warmup: usize,
}

/// Median seconds per frame (and per stage, ms) of the timed frames of `orbit`; the first
/// frame (which creates the particles) and the warm-up frames are not timed.
fn time_orbit(scene: &Scene, hidden: HiddenLines, orbit: Orbit) -> (f64, std::collections::BTreeMap<String, f64>) {
    let mut scene = scene.clone();
    scene.config.hidden = hidden;
    let cam0 = scene.camera;
    let mut r = Renderer::new(scene);
    // As `nib render` draws them (`Job::frame`): the pool's other worker kept awake.
    let mut frame = |cam: &nib_render::Camera| nib_render::awake(|| r.frame(cam));
    frame(&cam0);
    let at = |f: usize| cam0.orbit((3.0 * f as f64).to_radians());
    for f in 1..=orbit.warmup {
        frame(&at(f));
    }
    let mut times = vec![];
    let mut stages: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for f in orbit.warmup + 1..=orbit.warmup + orbit.frames.max(1) {
        let cam = at(f);
        let t = Instant::now();
        let (_, st) = frame(&cam);
        let wall = t.elapsed().as_secs_f64();
        times.push(wall);
        let sec = &st.seconds;
        let staged = sec.particles + sec.silhouettes + sec.features + sec.interior + sec.visibility + sec.stylize;
        for (k, v) in [
            // What the stages' timers leave out (the frame's bookkeeping and assembly).
            ("other", wall - staged),
            ("particles", sec.particles),
            ("silhouettes", sec.silhouettes),
            ("features", sec.features),
            ("interior", sec.interior),
            ("visibility", sec.visibility),
            ("stylize", sec.stylize),
        ] {
            stages.entry(k.to_string()).or_default().push(v * 1e3);
        }
    }
    (median(times), stages.into_iter().map(|(k, v)| (k, median(v))).collect())
}

fn cmd_bench(
    scenes: &[PathBuf],
    orbit: Orbit,
    particles: usize,
    init_particles: usize,
    fallback_px: Option<f64>,
    fallback_frames: Option<u32>,
    json: bool,
) -> Result<(), Failure> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let defaults: Vec<PathBuf> = [
        "examples/peanut.rhai",
        "examples/pear.rhai",
        "examples/goblet.rhai",
        "examples/paper/train.rhai",
        "examples/paper/seashell.rhai",
        "examples/paper/stalagmite.rhai",
    ]
    .iter()
    .map(|p| if Path::new(p).exists() { PathBuf::from(p) } else { root.join(p) })
    .collect();
    let list = if scenes.is_empty() { &defaults } else { scenes };
    let mut rows = vec![];
    for path in list {
        let mut scene = load_scene(path)?;
        scene.config.particles.count = particles;
        if let Some(f) = fallback_px {
            scene.config.silhouette.fallback_px = f.max(0.0);
        }
        if let Some(k) = fallback_frames {
            scene.config.silhouette.fallback_frames = k as usize;
        }
        let nodes = scene.nodes;
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let (m_ray, stages) = time_orbit(&scene, HiddenLines::RayCast, orbit);
        let (m_surf, stages_surfel) = time_orbit(&scene, HiddenLines::Surfel, orbit);
        // One extra frame with both methods for their agreement.
        let mut both = scene.clone();
        both.config.compare_hidden = true;
        let agreement = nib_render::render(&both).1.agreement.unwrap_or_default();
        if !json {
            eprintln!("timed {name}: {:.1} ms per frame ray-cast, {:.1} ms surfel", m_ray * 1e3, m_surf * 1e3);
        }
        let fps = |m: f64| if m > 0.0 { 1.0 / m } else { 0.0 };
        rows.push(BenchRow {
            model: name,
            nodes,
            particles,
            frames: orbit.frames.max(1),
            warmup: orbit.warmup,
            median_frame_ms: m_ray * 1e3,
            fps_raycast: fps(m_ray),
            median_frame_ms_surfel: m_surf * 1e3,
            fps_surfel: fps(m_surf),
            agreement,
            median_stage_ms: stages,
            median_stage_ms_surfel: stages_surfel,
        });
    }
    // Initialisation row: particles on the stalagmite (or the last scene given).
    let init_path = list.iter().find(|p| p.to_string_lossy().contains("stalagmite")).unwrap_or(list.last().unwrap());
    let mut scene = load_scene(init_path)?;
    scene.config.particles.count = init_particles;
    let s = nib_field::Surface::new(&*scene.model);
    let march = nib_render::raycast::MarchConfig::for_bounds(&s.bounds());
    // The median of three runs: one initialisation is under a second and the machine is shared.
    let mut runs = vec![];
    let mut p = nib_render::particles::Particles::default();
    for _ in 0..3 {
        let t = Instant::now();
        p = nib_render::particles::Particles::init(&s, &scene.camera, &scene.config.particles, &march, scene.seed);
        runs.push(t.elapsed().as_secs_f64());
    }
    runs.sort_by(f64::total_cmp);
    let init_s = runs[1];
    let mut out = std::io::stdout().lock();
    if json {
        let v = serde_json::json!({
            "threads": rayon::current_num_threads(),
            "rows": rows,
            "init": { "model": init_path.display().to_string(), "particles": p.pos.len(), "seconds": init_s },
        });
        let _ = writeln!(out, "{}", serde_json::to_string_pretty(&v).context("bench")?);
    } else {
        let _ = writeln!(
            out,
            "[F05] Table 1 on this machine ({} threads), {particles} particles, median of {} orbiting frames after {} \
             untimed",
            rayon::current_num_threads(),
            orbit.frames.max(1),
            orbit.warmup
        );
        let _ = writeln!(out, "| model | nodes | ms/frame | fps ray-cast | fps surfel | agree sil/feat/int % | particles | silhouettes | features | interior | visibility | stylize |");
        let _ = writeln!(out, "| --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |");
        let pct = |f: f64, n: usize| if n > 0 { format!("{:.1}", 100.0 * f) } else { "–".to_string() };
        for r in &rows {
            let st = |k: &str| r.median_stage_ms.get(k).copied().unwrap_or(0.0);
            let _ = writeln!(
                out,
                "| {} | {} | {:.1} | {:.2} | {:.2} | {}/{}/{} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
                r.model,
                r.nodes,
                r.median_frame_ms,
                r.fps_raycast,
                r.fps_surfel,
                pct(r.agreement.silhouette, r.agreement.counts[0]),
                pct(r.agreement.feature, r.agreement.counts[1]),
                pct(r.agreement.interior, r.agreement.counts[2]),
                st("particles"),
                st("silhouettes"),
                st("features"),
                st("interior"),
                st("visibility"),
                st("stylize")
            );
        }
        let _ = writeln!(
            out,
            "\nStage columns: ms, ray-cast frames. Feature lines are traced beside the silhouettes, on the \
             other core: `silhouettes` is the wall time of both, `features` their own time."
        );
        let _ = writeln!(
            out,
            "\ninitialisation: {} particles on {} in {:.2} s (median of 3)",
            p.pos.len(),
            init_path.display(),
            init_s
        );
    }
    Ok(())
}

fn cmd_bench_suites(suite: &str, quick: bool, json: bool) -> Result<(), Failure> {
    let log = |m: &str| {
        if !json {
            eprintln!("timing {m}");
        }
    };
    let mut out = std::io::stdout().lock();
    let mut all = serde_json::Map::new();
    if suite == "hrbf" || suite == "all" {
        let rows = bench_suites::hrbf_rows(quick, &log).map_err(|m| Failure::Input(format!("bench hrbf: {m}")))?;
        if json {
            all.insert("hrbf".into(), serde_json::to_value(&rows).context("bench")?);
        } else {
            bench_suites::print_rows(&mut out, "[VB10] Table 1 on this machine", &rows);
        }
    }
    if suite == "mesh" || suite == "all" {
        let rows = bench_suites::mesh_rows(quick, &log).map_err(|m| Failure::Input(format!("bench mesh: {m}")))?;
        if json {
            all.insert("mesh".into(), serde_json::to_value(&rows).context("bench")?);
        } else {
            bench_suites::print_rows(&mut out, "[FT] Table 3.1 on this machine", &rows);
        }
    }
    if json {
        let _ = writeln!(out, "{}", serde_json::to_string_pretty(&all).context("bench")?);
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    // The whole command runs on one of rayon's workers, not on the main thread: called from
    // outside the pool, each parallel region is handed to the pool and the caller sleeps until
    // a worker wakes it, two futex wake-ups a region. The goblet's frames have about twenty
    // regions in 3 ms, and those wake-ups were a sixth of its bench's samples. Workers get the
    // main thread's 8 MiB of stack, as the scene script and the model tree recurse.
    if let Err(e) = rayon::ThreadPoolBuilder::new().stack_size(8 << 20).build_global() {
        eprintln!("error: could not start the worker threads: {e}");
        return ExitCode::from(1);
    }
    let r = rayon::scope(|_| run(&cli));
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(m)) => {
            eprintln!("error: {m}");
            ExitCode::from(2)
        }
        Err(Failure::Other(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// The command line's command.
fn run(cli: &Cli) -> Result<(), Failure> {
    match &cli.cmd {
        Cmd::Render { scene, output, seed, stats, frames, orbit_deg, hidden, ghost, centerline, set } => {
            cmd_render(scene, output, *seed, stats.as_deref(), *frames, *orbit_deg, *hidden, *ghost, *centerline, set)
        }
        Cmd::Bench {
            scenes,
            frames,
            warmup,
            particles,
            init_particles,
            fallback_px,
            fallback_frames,
            json,
            suite,
            quick,
        } => {
            let mut r = Ok(());
            if suite == "f05" || suite == "all" {
                let orbit = Orbit { frames: *frames, warmup: *warmup };
                r = cmd_bench(scenes, orbit, *particles, *init_particles, *fallback_px, *fallback_frames, *json);
            }
            if r.is_ok() && (suite == "hrbf" || suite == "mesh" || suite == "all") {
                r = cmd_bench_suites(suite, *quick, *json);
            }
            r
        }
        Cmd::Eval { scene, drawing, json, supersample, tol, diff } => {
            cmd_eval(scene, drawing, *json, *supersample, *tol, diff.as_deref())
        }
    }
}
