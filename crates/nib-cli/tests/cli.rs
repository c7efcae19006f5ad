//! End-to-end tests of the `nib` binary: outputs are valid, deterministic, and bad input gets
//! a located error with exit code 2 and no file written.

use std::path::{Path, PathBuf};
use std::process::Command;

fn nib() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nib"))
}

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples").join(format!("{name}.rhai"))
}

/// A scratch folder, removed when the test passes and kept (for a look) when it fails.
struct TmpDir(PathBuf);

impl std::ops::Deref for TmpDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TmpDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TmpDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn tmpdir(tag: &str) -> TmpDir {
    let d = std::env::temp_dir().join(format!("nib-cli-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TmpDir(d)
}

fn render(scene: &Path, outs: &[&Path], extra: &[&str]) -> std::process::Output {
    let mut c = nib();
    c.arg("render").arg(scene);
    for o in outs {
        c.arg("-o").arg(o);
    }
    c.args(extra).output().unwrap()
}

const EXAMPLES: &[&str] = &["peanut", "pear", "goblet", "csg", "warp", "sdf", "torus", "hatching", "stipple"];

#[test]
fn every_example_writes_valid_svg_png_pdf_json() {
    let d = tmpdir("formats");
    for e in EXAMPLES {
        let (svg, png, pdf, json) = (
            d.join(format!("{e}.svg")),
            d.join(format!("{e}.png")),
            d.join(format!("{e}.pdf")),
            d.join(format!("{e}.json")),
        );
        let out = render(&example(e), &[&svg, &png, &pdf, &json], &[]);
        assert!(out.status.success(), "{e}: {}", String::from_utf8_lossy(&out.stderr));
        let s = std::fs::read_to_string(&svg).unwrap();
        assert!(s.starts_with("<?xml") && s.trim_end().ends_with("</svg>"), "{e}: svg framing");
        assert!(
            s.contains(r#"inkscape:groupmode="layer""#) && s.contains(r#"inkscape:label="silhouette""#),
            "{e}: layers"
        );
        assert_eq!(s.matches("<g ").count(), s.matches("</g>").count(), "{e}: balanced groups");
        assert!(s.contains("<path d=\"M"), "{e}: has ink");
        let bytes = std::fs::read(&png).unwrap();
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let reader = dec.read_info().unwrap();
        let info = reader.info();
        assert!(info.width > 0 && info.height > 0);
        let p = std::fs::read(&pdf).unwrap();
        assert!(p.starts_with(b"%PDF-") && p.windows(5).any(|w| w == b"%%EOF"), "{e}: pdf framing");
        let j = std::fs::read(&json).unwrap();
        let drawing = nib_io::json::from_json(&j).unwrap();
        assert!(!drawing.strokes.is_empty(), "{e}: strokes");
        for st in &drawing.strokes {
            let n = st.points.len();
            assert!(st.points3.len() == n && st.width.len() == n && st.visible.len() == n, "{e}: per-vertex arrays");
        }
        // No temporary files left behind.
        let leftovers: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .filter_map(|x| x.ok())
            .filter(|x| x.file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty());
    }
}

#[test]
fn same_seed_gives_byte_identical_svg_with_any_thread_count() {
    let d = tmpdir("determinism");
    let (a, b, c) = (d.join("a.svg"), d.join("b.svg"), d.join("c.svg"));
    assert!(render(&example("torus"), &[&a], &["--seed", "11"]).status.success());
    assert!(render(&example("torus"), &[&b], &["--seed", "11"]).status.success());
    let one = nib()
        .env("RAYON_NUM_THREADS", "1")
        .arg("render")
        .arg(example("torus"))
        .arg("-o")
        .arg(&c)
        .args(["--seed", "11"])
        .output()
        .unwrap();
    assert!(one.status.success());
    let (a, b, c) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap(), std::fs::read(c).unwrap());
    assert!(a == b, "same seed, same bytes");
    assert!(a == c, "one thread or many, same bytes");
}

#[test]
fn malformed_scenes_give_located_errors_and_exit_2() {
    let d = tmpdir("errors");
    let cases = [
        ("let m = point([0, 0], 1.0);\n", ":1:9:", "expected [x, y, z]"),
        (
            "let m = point([0,0,0], 1.0);\nscene(#{ model: m, camera: camera(#{ eye: [0,0,4] }), partcles: 5 })\n",
            ":2:1:",
            "unknown field `partcles`",
        ),
        ("let m = point([0,0,0], 1.0)\nscene(#{ model: m })\n", ":2:1:", ""),
        (
            "let m = point([0,0,0], 1.0);\nscene(#{ model: m, camera: camera(#{ target: [0,0,0] }) })\n",
            ":2:",
            "missing field `eye`",
        ),
    ];
    for (i, (src, place, what)) in cases.iter().enumerate() {
        let f = d.join(format!("bad{i}.rhai"));
        std::fs::write(&f, src).unwrap();
        let out_file = d.join(format!("bad{i}.svg"));
        let out = render(&f, &[&out_file], &[]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {i}: {err}");
        assert!(err.contains(&format!("bad{i}.rhai{place}")), "case {i}: {err}");
        assert!(err.contains(what), "case {i}: {err}");
        assert!(!out_file.exists(), "case {i}: nothing written");
    }
    let out = render(&example("peanut"), &[&d.join("x.bmp")], &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("x.bmp"));
    let out = render(&d.join("missing.rhai"), &[&d.join("x.svg")], &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.rhai"));
    // An output in a folder that does not exist is refused before rendering, naming the output.
    let out = render(&example("peanut"), &[&d.join("x.svg"), &d.join("no-such/x.png")], &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("no-such/x.png") && err.contains("does not exist"), "{err}");
    assert!(!d.join("x.svg").exists(), "nothing written");
    let out = nib().args(["render"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "usage error");
}

#[test]
fn frames_and_stats() {
    let d = tmpdir("frames");
    let svg = d.join("o.svg");
    let stats = d.join("s.json");
    let out = render(
        &example("peanut"),
        &[&svg],
        &["--frames", "3", "--stats", stats.to_str().unwrap(), "--hidden", "--ghost"],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in 0..3 {
        let s = std::fs::read_to_string(d.join(format!("o_{f:04}.svg"))).unwrap();
        assert!(s.contains(r#"inkscape:label="hidden""#) && s.contains(r#"inkscape:label="ghost""#));
    }
    // The torus's inner contour is partly hidden: the ghost layer then holds ink.
    let t = d.join("t.svg");
    assert!(render(&example("torus"), &[&t], &["--ghost"]).status.success());
    let s = std::fs::read_to_string(&t).unwrap();
    let ghost = &s[s.find("layer-ghost").unwrap()..];
    assert!(ghost[..ghost.find("</g>").unwrap()].contains("<path d=\"M"), "ghost ink drawn");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    let frames = v["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    for k in ["particles", "silhouettes", "visibility", "stylize"] {
        assert!(frames[0]["seconds"][k].as_f64().unwrap() >= 0.0);
    }
    assert!(frames[0]["write_seconds"].as_f64().is_some());
    assert_eq!(frames[1]["particles"], frames[0]["particles"], "particles persist");
    assert!(frames[0]["chains"].as_u64().unwrap() >= 1);
}

/// The quality targets of the foundation issue on every example, via `nib eval`.
#[test]
fn eval_meets_targets_on_every_example() {
    let d = tmpdir("eval");
    for e in EXAMPLES {
        let j = d.join(format!("{e}.json"));
        assert!(render(&example(e), &[&j], &[]).status.success());
        let out = nib().arg("eval").arg(example(e)).arg(&j).arg("--json").output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let (r, p, h) =
            (v["recall"].as_f64().unwrap(), v["precision"].as_f64().unwrap(), v["hidden_ink"].as_f64().unwrap());
        assert!(r >= 0.99 && p >= 0.99 && h <= 0.005, "{e}: recall {r} precision {p} hidden {h}");
    }
}

/// A points drawing stipples its silhouettes: `nib eval` scores the dots, says why the outline
/// figures read 0, and prints no negative zero.
#[test]
fn eval_scores_a_stippled_silhouette_by_its_dots() {
    let d = tmpdir("evaldots");
    let j = d.join("pear.json");
    assert!(render(&example("points/pear"), &[&j], &[]).status.success());
    let out = nib().arg("eval").arg(example("points/pear")).arg(&j).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(text.contains("silhouette dots") && text.contains("note: no silhouette or feature line"), "{text}");
    assert!(!text.contains("-0.0"), "{text}");
    let out = nib().arg("eval").arg(example("points/pear")).arg(&j).arg("--json").output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["silhouette_dots"].as_u64().unwrap() > 1000, "{v}");
    let (r, p) = (v["dot_recall"].as_f64().unwrap(), v["dot_precision"].as_f64().unwrap());
    assert!(r > 0.8 && p > 0.95, "dot recall {r} precision {p}");
}

#[test]
fn set_overrides_scene_fields_and_rejects_unknown_ones() {
    let d = tmpdir("set");
    let (a, b) = (d.join("a.svg"), d.join("b.svg"));
    assert!(render(&example("peanut"), &[&a], &[]).status.success());
    let out = render(&example("peanut"), &[&b], &["--set", "ink=\"stippled\"", "--set", "width=3"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (sa, sb) = (std::fs::read_to_string(&a).unwrap(), std::fs::read_to_string(&b).unwrap());
    assert!(sb.matches('Z').count() > 10 * sa.matches('Z').count(), "stippled ink is many dots");
    let out = render(&example("peanut"), &[&d.join("c.svg")], &["--set", "partcles=3"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(err.contains("error: --set partcles: unknown scene field `partcles`"), "{err}");
    let out = render(&example("peanut"), &[&d.join("c.svg")], &["--set", "ink=\"crayon\""]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(err.contains("--set ink") && err.contains("crayon"), "{err}");
    // A value of the wrong type is blamed on --set, not on the scene file's line.
    let out = render(&example("peanut"), &[&d.join("c.svg")], &["--set", "particles=\"many\""]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(err.contains("error: --set particles: scene.particles: expected an integer"), "{err}");
    assert!(!d.join("c.svg").exists(), "nothing written on bad input");
}

/// The shared test models must sit beside the repository (`../shared/data/models`).
fn data(name: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/models").join(name);
    assert!(p.exists(), "test data missing: {} (the shared models live beside the repository)", p.display());
    p
}

fn write_scene(d: &Path, name: &str, src: &str) -> PathBuf {
    let p = d.join(name);
    std::fs::write(&p, src).unwrap();
    p
}

/// Meshes, HRBF point sets and the point technique go through `nib render` like any scene,
/// deterministically, with every writer.
#[test]
fn mesh_hrbf_and_point_scenes_render_deterministically() {
    let d = tmpdir("kinds");
    let bunny = data("bunny-lowres.obj");
    let torus = data("torus-864.pwn");
    let scenes = [
        (
            "mesh",
            format!(
                "scene(#{{ model: mesh({bunny:?}, #{{ edges: #{{ concave: 6.0 }} }}), camera: camera(#{{ view: [0.3, 0.2, 1], width: 300, height: 300 }}) }})"
            ),
        ),
        (
            "hrbf-points",
            format!(
                "scene(#{{ model: hrbf({torus:?}), camera: camera(#{{ view: [1, 0.3, 0.5], width: 300, height: 300 }}), technique: \"points\", points: #{{ stipple_levels: 2, hatch: \"principal\", hatch_levels: 2 }} }})"
            ),
        ),
        (
            "blob-points",
            "scene(#{ model: blend([point([-0.4, 0, 0], 1.0), point([0.4, 0, 0], 1.0)]), camera: camera(#{ view: [0, 0, 1], width: 300, height: 300 }), technique: \"points\", points: #{ stipple_levels: 3 } })".to_string(),
        ),
    ];
    for (name, src) in &scenes {
        let sc = write_scene(&d, &format!("{name}.rhai"), src);
        let outs: Vec<PathBuf> = ["svg", "png", "pdf", "json"].iter().map(|e| d.join(format!("{name}.{e}"))).collect();
        let refs: Vec<&Path> = outs.iter().map(|p| p.as_path()).collect();
        let out = render(&sc, &refs, &[]);
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        let svg = std::fs::read_to_string(&outs[0]).unwrap();
        assert!(svg.contains("<path d=\"M"), "{name}: has ink");
        let again = d.join(format!("{name}-2.svg"));
        let out = render(&sc, &[&again], &[]);
        assert!(out.status.success());
        assert_eq!(svg, std::fs::read_to_string(&again).unwrap(), "{name}: same input, same bytes");
        let png = std::fs::read(&outs[1]).unwrap();
        let info = png::Decoder::new(std::io::Cursor::new(png)).read_info().unwrap().info().clone();
        assert_eq!((info.width, info.height), (300, 300), "{name}");
    }
}

/// A missing or malformed data file is an input error naming the scene line and the data file.
#[test]
fn bad_data_files_give_located_errors_and_exit_2() {
    let d = tmpdir("baddata");
    let bad_obj = d.join("bad.obj");
    std::fs::write(&bad_obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n").unwrap();
    let bad_pwn = d.join("bad.pwn");
    std::fs::write(&bad_pwn, "3\n0 0 0\n1 0 x\n0 1 0\n0 0 1\n0 0 1\n0 0 1\n").unwrap();
    for (src, want) in [
        ("\n\nscene(#{ model: mesh(\"nope.obj\"), camera: camera(#{ view: [0, 0, 1] }) })", ":3:"),
        ("scene(#{ model: mesh(\"bad.obj\"), camera: camera(#{ view: [0, 0, 1] }) })", "bad.obj"),
        ("\nscene(#{ model: hrbf(\"bad.pwn\"), camera: camera(#{ view: [0, 0, 1] }) })", "bad.pwn:3"),
    ] {
        let sc = write_scene(&d, "s.rhai", src);
        let out_png = d.join("out.png");
        let out = render(&sc, &[&out_png], &[]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{src}: {err}");
        assert!(err.contains(want), "{src}: error {err:?} should contain {want:?}");
        assert!(!out_png.exists(), "nothing written on bad input");
    }
}
