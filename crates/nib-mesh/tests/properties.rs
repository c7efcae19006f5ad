//! Invariants as property tests, and whole-pipeline checks on the real test meshes.

mod common;

use glam::{DVec2, DVec3};
use nib_mesh::chain::{chain_segments, ChainConfig};
use nib_mesh::visibility::VisibilityMethod;
use nib_mesh::{load, render, ContourMode, MeshModel, MeshRenderConfig};
use nib_render::camera::Camera;
use nib_render::drawing::StrokeClass;
use proptest::prelude::*;
use std::collections::HashSet;
use std::sync::OnceLock;

fn model(name: &str) -> String {
    format!("{}/../../../shared/data/models/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn bunny() -> &'static MeshModel {
    static M: OnceLock<MeshModel> = OnceLock::new();
    M.get_or_init(|| MeshModel::new(load(model("bunny-lowres.obj")).unwrap().0, &MeshRenderConfig::default()))
}

fn orbit_cam(m: &MeshModel, az: f64, el: f64, dist: f64) -> Camera {
    let (lo, hi) = m.mesh.bounds();
    let c = 0.5 * (lo + hi);
    let d = DVec3::new(el.cos() * az.cos(), el.sin(), el.cos() * az.sin());
    Camera { eye: c + d * dist * m.diagonal, target: c, ..Camera::default() }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]
    #[test]
    fn every_silhouette_edge_has_a_front_and_a_back_face(az in 0.0f64..std::f64::consts::TAU, el in -1.4f64..1.4, dist in 0.8f64..4.0) {
        let m = bunny();
        let cam = orbit_cam(m, az, el, dist);
        let mut front = vec![];
        m.edges.front_faces(&cam, &mut front);
        let cls = m.edges.classify(&front, 0.6);
        prop_assert!(!cls.silhouette.is_empty());
        for &e in &cls.silhouette {
            let fs = m.edges.topo.faces(e as usize);
            prop_assert!(fs.iter().any(|&f| front[f as usize]) && fs.iter().any(|&f| !front[f as usize]));
        }
        // The face test agrees with the definition N·(X − E) < 0.
        for f in (0..front.len()).step_by(97) {
            let x = m.edges.face_centroids[f];
            prop_assert_eq!(front[f], m.edges.face_normals[f].dot(x - cam.eye) < 0.0);
        }
        // Creases are never silhouettes.
        let s: HashSet<u32> = cls.silhouette.iter().copied().collect();
        prop_assert!(cls.crease.iter().all(|e| !s.contains(e)));
    }

    #[test]
    fn chaining_uses_each_segment_exactly_once(keep in proptest::collection::vec(any::<bool>(), 2 * 8 * 9), turn in 10.0f64..170.0) {
        // A random subset of the edges of a 9×9 grid graph.
        let id = |i: u32, j: u32| j * 9 + i;
        let mut segs = vec![];
        let mut k = 0;
        for j in 0..9 {
            for i in 0..8 {
                if keep[k] { segs.push([id(i, j), id(i + 1, j)]); }
                if keep[k + 1] { segs.push([id(j, i), id(j, i + 1)]); }
                k += 2;
            }
        }
        let pos = |v: u32| DVec2::new((v % 9) as f64 * 10.0, (v / 9) as f64 * 10.0);
        let (chains, st) = chain_segments(&segs, &pos, &ChainConfig { gap_px: 0.0, max_turn_deg: turn });
        prop_assert_eq!(st.gaps_joined, 0);
        let mut used: Vec<[u32; 2]> = vec![];
        for c in &chains {
            let n = c.nodes.len();
            let links = if c.closed { n } else { n - 1 };
            for i in 0..links {
                let (a, b) = (c.nodes[i], c.nodes[(i + 1) % n]);
                used.push([a.min(b), a.max(b)]);
            }
        }
        let mut want: Vec<[u32; 2]> = segs.iter().map(|s| [s[0].min(s[1]), s[0].max(s[1])]).collect();
        used.sort();
        want.sort();
        prop_assert_eq!(used, want);
    }
}

#[test]
fn real_meshes_render_without_trouble() {
    for name in ["dragon-res4.ply", "teapot-lowres.obj", "hand-lowres.obj", "fandisk.obj"] {
        let (mesh, _) = load(model(name)).unwrap();
        let mut cfg = MeshRenderConfig::default();
        cfg.interior.enabled = true;
        cfg.hatching.marks.enabled = true;
        let m = MeshModel::new(mesh, &cfg);
        for method in [VisibilityMethod::Raycast, VisibilityMethod::ZBuffer] {
            cfg.visibility.method = method;
            let (d, st) = render(&m, &orbit_cam(&m, 0.7, 0.4, 1.6), &cfg);
            assert!(st.chains > 0 && !d.strokes.is_empty(), "{name}");
            assert!(st.visible_fraction > 0.3 && st.visible_fraction < 1.0, "{name} {method:?}: {st:?}");
            for s in &d.strokes {
                assert_eq!(s.points.len(), s.visible.len());
                assert_eq!(s.points.len(), s.width.len());
                assert!(s.points.iter().all(|p| p.is_finite()), "{name}");
            }
        }
    }
}

#[test]
fn zbuffer_agrees_with_ray_casting() {
    let m = bunny();
    let mut agree = 0.0;
    let mut total = 0.0;
    for k in 0..4 {
        let cam = orbit_cam(m, 1.3 * k as f64, 0.3, 1.5);
        let mut cfg = MeshRenderConfig { contour: ContourMode::Interpolated, ..MeshRenderConfig::default() };
        let (a, _) = render(m, &cam, &cfg);
        cfg.visibility.method = VisibilityMethod::ZBuffer;
        let (b, _) = render(m, &cam, &cfg);
        // Compare the visible ink length of the silhouettes.
        let len = |d: &nib_render::Drawing, v| d.of_class(StrokeClass::Silhouette).map(|s| s.length_px(v)).sum::<f64>();
        agree += (len(&a, true) - len(&b, true)).abs();
        total += len(&a, true) + len(&a, false);
    }
    assert!(agree / total < 0.05, "{}", agree / total);
}

#[test]
fn same_output_with_any_thread_count() {
    let m = bunny();
    let cam = orbit_cam(m, 0.4, 0.2, 1.4);
    let mut cfg = MeshRenderConfig::default();
    cfg.interior.enabled = true;
    cfg.hatching.marks.enabled = true;
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| render(m, &cam, &cfg).0);
    let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap().install(|| render(m, &cam, &cfg).0);
    assert_eq!(one, three);
}

#[test]
fn drawings_score_well_against_the_ray_cast_reference() {
    use nib_render::reference::evaluate;
    for name in ["bunny-lowres.obj", "torus.obj", "fandisk.obj"] {
        let (mesh, _) = load(model(name)).unwrap();
        let m = MeshModel::new(mesh, &MeshRenderConfig::default());
        let cam = Camera { width: 400, height: 400, ..orbit_cam(&m, 0.9, 0.5, 1.6) };
        let r = nib_mesh::reference::reference(&m, &cam, 2);
        for method in [VisibilityMethod::Raycast, VisibilityMethod::ZBuffer] {
            let mut cfg = MeshRenderConfig::default();
            cfg.visibility.method = method;
            let (d, _) = render(&m, &cam, &cfg);
            let e = evaluate(&r, &d, 1.5);
            eprintln!(
                "{name} {method:?}: recall {:.3} precision {:.3} hidden {:.4}",
                e.recall, e.precision, e.hidden_ink
            );
            assert!(e.recall > 0.85 && e.precision > 0.8 && e.hidden_ink < 0.03, "{name} {method:?}: {e:?}");
        }
    }
}
