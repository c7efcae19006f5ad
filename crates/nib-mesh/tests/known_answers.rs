//! Known-answer tests ([FT] Ch. 3 pipeline on analytic shapes).

mod common;

use common::{cube, cylinder, icosphere, merge, plane};
use glam::DVec3;
use nib_mesh::edge_buffer::EdgeBuffer;
use nib_mesh::filter::FilterKind;
use nib_mesh::measures::EdgeMeasures;
use nib_mesh::visibility::VisibilityMethod;
use nib_mesh::{render, ContourMode, MeshModel, MeshRenderConfig};
use nib_render::camera::{Camera, Projection};
use nib_render::drawing::StrokeClass;

fn cam_persp() -> Camera {
    Camera {
        eye: DVec3::new(0.0, 0.0, 5.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        width: 800,
        height: 600,
        ..Camera::default()
    }
}

/// Image radius of a sphere of radius `r` at the target: the circle where the tangent cone
/// from the eye meets the image plane (perspective), or `r` in pixels (orthographic).
fn analytic_radius_px(cam: &Camera, r: f64) -> f64 {
    let d = (cam.eye - cam.target).length();
    match cam.projection {
        Projection::Perspective { fov_y_deg } => {
            (r / d).asin().tan() * cam.height as f64 / (2.0 * (0.5 * fov_y_deg.to_radians()).tan())
        }
        Projection::Orthographic { height } => r * cam.height as f64 / height,
    }
}

#[test]
fn sphere_silhouette_is_the_analytic_circle_after_filtering() {
    let model = MeshModel::new(icosphere(5, 1.0, DVec3::ZERO), &MeshRenderConfig::default());
    let cams = [
        cam_persp(),
        Camera { projection: Projection::Orthographic { height: 3.0 }, ..cam_persp() },
        Camera { eye: DVec3::new(2.0, 3.0, 3.5), ..cam_persp() },
    ];
    for cam in cams {
        let r_px = analytic_radius_px(&cam, 1.0);
        let c = glam::DVec2::new(400.0, 300.0);
        for mode in [ContourMode::Edges, ContourMode::Interpolated] {
            for kind in [FilterKind::BSpline, FilterKind::Chaikin] {
                let mut cfg = MeshRenderConfig { contour: mode, ..MeshRenderConfig::default() };
                cfg.filter.kind = kind;
                let (d, st) = render(&model, &cam, &cfg);
                let sil: Vec<_> = d.of_class(StrokeClass::Silhouette).collect();
                assert_eq!(sil.len(), 1, "{mode:?} {kind:?}: {st:?}");
                assert!(sil[0].closed);
                assert!(sil[0].visible.iter().all(|&v| v), "{mode:?} {kind:?}");
                let err = sil[0].points.iter().map(|p| ((*p - c).length() - r_px).abs()).fold(0.0, f64::max);
                assert!(err < 0.5, "{mode:?} {kind:?} {:?}: {err} px off a {r_px} px circle", cam.projection);
                // And it goes all the way round.
                let len = sil[0].length_px(true);
                assert!((len - std::f64::consts::TAU * r_px).abs() < 3.0, "{len}");
            }
        }
    }
}

#[test]
fn interpolated_contours_zigzag_less_than_edges() {
    // A convex polyhedron's silhouette edges form a convex polygon; zig-zags appear on
    // saddle-shaped parts, such as the inside of a torus seen at a slant.
    let (mesh, _) =
        nib_mesh::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/models/torus.obj")).unwrap();
    let model = MeshModel::new(mesh, &MeshRenderConfig::default());
    let cam = Camera { eye: DVec3::new(0.5, 3.0, 3.0), ..cam_persp() };
    // Zig-zags show as turning back and forth: total absolute turning of a convex closed
    // curve is 2π, every zig-zag adds to it.
    let turning = |mode| {
        let mut cfg = MeshRenderConfig { contour: mode, ..MeshRenderConfig::default() };
        cfg.filter.kind = FilterKind::None;
        let (d, _) = render(&model, &cam, &cfg);
        let mut total = 0.0;
        for s in d.of_class(StrokeClass::Silhouette) {
            let mut p = s.points.clone();
            p.dedup_by(|a, b| (*a - *b).length() < 1e-9);
            let n = p.len();
            let turns = if s.closed { n } else { n.saturating_sub(2) };
            total += (0..turns)
                .map(|i| {
                    let (a, b, c) = (p[i], p[(i + 1) % n], p[(i + 2) % n]);
                    (b - a).angle_to(c - b).abs()
                })
                .sum::<f64>();
        }
        total / std::f64::consts::TAU
    };
    let (e, i) = (turning(ContourMode::Edges), turning(ContourMode::Interpolated));
    eprintln!("turning / 2π: interpolated {i} vs edges {e}");
    assert!(e > 1.5 * i, "turning / 2π: interpolated {i} vs edges {e}");
}

#[test]
fn cube_creases_are_its_twelve_edges() {
    let m = cube();
    let eb = EdgeBuffer::new(&m);
    assert_eq!(eb.topo.len(), 18); // 12 sides + 6 diagonals
    let creases = eb.creases(35f64.to_radians());
    assert_eq!(creases.len(), 12);
    for e in &creases {
        let [a, b] = eb.topo.edges[*e as usize];
        let d = m.positions[a as usize] - m.positions[b as usize];
        // A cube edge changes exactly one coordinate; a diagonal changes two.
        assert_eq!(d.to_array().iter().filter(|c| c.abs() > 1e-12).count(), 1);
        assert!((eb.dihedral[*e as usize] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
    // Diagonals are flat.
    let flat = (0..18).filter(|e| eb.dihedral[*e].abs() < 1e-12).count();
    assert_eq!(flat, 6);
    // Seen from a corner: 9 creases have a front face; 6 silhouette edges and no crease among them.
    let model = MeshModel::new(m, &MeshRenderConfig::default());
    let cam = Camera { eye: DVec3::new(4.0, 5.0, 6.0), ..cam_persp() };
    let mut front = vec![];
    model.edges.front_faces(&cam, &mut front);
    let cls = model.edges.classify(&front, 35f64.to_radians());
    assert_eq!(cls.silhouette.len(), 6);
    assert_eq!(cls.crease.len(), 3);
    let cfg = MeshRenderConfig { contour: ContourMode::Interpolated, ..MeshRenderConfig::default() };
    let (d, st) = render(&model, &cam, &cfg);
    assert_eq!(st.crease_edges, 3);
    // Interpolated normals mean nothing at sharp edges: no contour there; the outline is the
    // six silhouette edges, one closed hexagon.
    assert_eq!(st.silhouette_segments, 0);
    let outline: Vec<_> = d.of_class(StrokeClass::Silhouette).collect();
    assert_eq!(outline.len(), 1);
    assert!(outline[0].closed);
    assert!(d.of_class(StrokeClass::Feature).all(|s| s.visible.iter().all(|&v| v)));
}

#[test]
fn cylinder_edge_measures() {
    let (n, r) = (24u32, 0.5);
    for inward in [false, true] {
        let m = cylinder(n, 6, r, 2.0, inward);
        let eb = EdgeBuffer::new(&m);
        let me = EdgeMeasures::new(&m, &eb, DVec3::Y, DVec3::NEG_Z);
        let beta = std::f64::consts::TAU / n as f64;
        let (mut around, mut along) = (0, 0);
        for e in 0..eb.topo.len() {
            if eb.topo.faces(e).len() != 2 {
                continue;
            }
            let [a, b] = eb.topo.edges[e];
            let d = m.positions[b as usize] - m.positions[a as usize];
            let vertical = d.x.abs() < 1e-12 && d.z.abs() < 1e-12;
            let sign = if inward { -1.0 } else { 1.0 };
            if vertical {
                // Ruling edges: the angle between neighbouring sides is 2π/n; H ≈ 1/(2r).
                around += 1;
                assert!((me.dihedral[e] - sign * beta).abs() < 1e-9, "{}", me.dihedral[e]);
                let h_exact = sign * beta / (2.0 * 2.0 * r * (beta / 2.0).sin());
                assert!((me.mean_curvature[e] - h_exact).abs() < 1e-9 * h_exact.abs());
                assert!((me.mean_curvature[e] - sign / (2.0 * r)).abs() < 0.01 / r);
            } else {
                along += 1;
                assert!(me.dihedral[e].abs() < 1e-9, "{}", me.dihedral[e]);
                assert!(me.mean_curvature[e].abs() < 1e-9);
            }
            assert!((me.steepness_deg[e] - 90.0).abs() < 1e-9, "{}", me.steepness_deg[e]);
        }
        assert_eq!(around, (n * 6) as usize);
        assert!(along > 0);
    }
    // Aspect: the outward normal at angle a (x = cos a, z = −sin a) faces compass direction
    // 90° − a measured clockwise from north (−Z) towards east (+X).
    let m = cylinder(n, 1, r, 1.0, false);
    let eb = EdgeBuffer::new(&m);
    let me = EdgeMeasures::new(&m, &eb, DVec3::Y, DVec3::NEG_Z);
    for e in 0..eb.topo.len() {
        if eb.topo.faces(e).len() == 2 && me.dihedral[e].abs() > 1e-6 {
            let nrm = me.normal[e];
            let expect = nrm.x.atan2(-nrm.z).to_degrees().rem_euclid(360.0);
            assert!((me.aspect_deg[e] - expect).abs() < 1e-9);
            let a = (-nrm.z).atan2(nrm.x).to_degrees();
            assert!(
                ((me.aspect_deg[e] - (90.0 - a)).rem_euclid(360.0))
                    .min((90.0 - a - me.aspect_deg[e]).rem_euclid(360.0))
                    < 1e-6
            );
        }
    }
}

#[test]
fn sphere_in_front_of_a_plane_hides_its_boundary() {
    // A small plane fully behind the sphere and a large one whose boundary is outside it.
    let sphere = icosphere(3, 1.0, DVec3::ZERO);
    for (half, hidden) in [(0.6, true), (3.0, false)] {
        let m = merge(&sphere, &plane(half, -2.0, 8));
        for method in [VisibilityMethod::Raycast, VisibilityMethod::ZBuffer] {
            let mut cfg = MeshRenderConfig::default();
            cfg.visibility.method = method;
            let model = MeshModel::new(m.clone(), &cfg);
            let (d, _) = render(&model, &cam_persp(), &cfg);
            // The plane's boundary: strokes whose 3D points lie at z = -2.
            let b: Vec<_> = d.strokes.iter().filter(|s| s.points3.iter().all(|p| (p.z + 2.0).abs() < 1e-6)).collect();
            assert!(!b.is_empty());
            for s in &b {
                let vis = s.visible.iter().filter(|&&v| v).count();
                if hidden {
                    assert_eq!(vis, 0, "{method:?}");
                } else {
                    assert_eq!(vis, s.visible.len(), "{method:?}");
                }
            }
            // The sphere's own silhouette stays visible in both cases.
            let sil = d.strokes.iter().find(|s| s.points3.iter().all(|p| (p.length() - 1.0).abs() < 0.05)).unwrap();
            assert!(sil.visible.iter().all(|&v| v), "{method:?}");
        }
    }
    // A plane crossing behind the sphere: its boundary disappears exactly where the sphere covers it.
    let m = merge(&sphere, &plane(0.9, -2.0, 8));
    let cfg = MeshRenderConfig::default();
    let model = MeshModel::new(m, &cfg);
    let cam = Camera { eye: DVec3::new(0.0, 0.0, 5.0), target: DVec3::new(0.0, 0.0, 0.0), ..cam_persp() };
    let (d, _) = render(&model, &cam, &cfg);
    let r_px = analytic_radius_px(&cam, 1.0);
    let c = glam::DVec2::new(400.0, 300.0);
    let b: Vec<_> = d.strokes.iter().filter(|s| s.points3.iter().all(|p| (p.z + 2.0).abs() < 1e-6)).collect();
    let mut hidden_pts = 0;
    for s in b {
        for (p, v) in s.points.iter().zip(&s.visible) {
            let r = (*p - c).length();
            // Well inside the disk: hidden; well outside: visible (the silhouette is polygonal).
            if r < r_px - 2.0 {
                assert!(!v);
                hidden_pts += 1;
            } else if r > r_px + 2.0 {
                assert!(*v);
            }
        }
    }
    assert!(hidden_pts > 0);
}

#[test]
fn vertex_principal_curvatures_on_sphere_and_cylinder() {
    use nib_mesh::measures::vertex_curvatures;
    let s = icosphere(4, 2.0, DVec3::ZERO);
    let n = nib_mesh::contour::vertex_normals(&s);
    let (c, skipped) = vertex_curvatures(&s, &n);
    assert_eq!(skipped, 0);
    for k in &c {
        assert!((k.k1 - 0.5).abs() < 0.01 && (k.k2 - 0.5).abs() < 0.01, "{} {}", k.k1, k.k2);
    }
    let r = 0.5;
    let cyl = cylinder(64, 8, r, 2.0, false);
    let n = nib_mesh::contour::vertex_normals(&cyl);
    let (c, _) = vertex_curvatures(&cyl, &n);
    for (v, k) in c.iter().enumerate() {
        let ring = v / 64;
        if ring == 0 || ring == 8 {
            continue; // boundary rings: one-sided estimates
        }
        assert!((k.k1 - 1.0 / r).abs() < 0.02 / r, "k1 {}", k.k1);
        assert!(k.k2.abs() < 0.02 / r, "k2 {}", k.k2);
        // d1 goes around (horizontal), d2 along the axis.
        assert!(k.d1.y.abs() < 1e-3 && k.d2.y.abs() > 1.0 - 1e-3, "{:?} {:?}", k.d1, k.d2);
    }
}

#[test]
fn hatching_follows_principal_directions_on_a_cylinder() {
    use nib_render::interior::{Direction, Measure};
    let r = 0.5;
    let mut cfg = MeshRenderConfig::default();
    cfg.hatching.marks.enabled = true;
    cfg.hatching.marks.measure = Measure::Depth;
    cfg.hatching.marks.lower = 0.0;
    cfg.hatching.marks.upper = 0.0;
    let model = MeshModel::new(cylinder(96, 24, r, 2.0, false), &cfg);
    let cam = Camera { eye: DVec3::new(0.0, 1.0, 4.0), target: DVec3::new(0.0, 1.0, 0.0), ..cam_persp() };
    for dir in [Direction::First, Direction::Second] {
        cfg.hatching.marks.direction = dir;
        let (d, st) = render(&model, &cam, &cfg);
        assert!(st.hatch_marks > 50, "{st:?}");
        for s in d.of_class(StrokeClass::Interior) {
            let (a, b) = (s.points3[0], *s.points3.last().unwrap());
            let chord = b - a;
            match dir {
                // Around: horizontal, and the curved mark hugs the surface.
                Direction::First => {
                    assert!(chord.y.abs() < 1e-3 * chord.length(), "{chord:?}");
                    for p in &s.points3 {
                        let rad = (p.x * p.x + p.z * p.z).sqrt();
                        assert!((rad - r).abs() < 2e-3 * r, "{rad}");
                    }
                }
                // Along the axis: vertical.
                _ => assert!(chord.y.abs() > (1.0 - 1e-3) * chord.length(), "{chord:?}"),
            }
            // Only the front half is marked.
            assert!(a.z + b.z > 0.0);
        }
    }
}

/// A mesh whose shell is stored twice (as exported models sometimes are): every line is found
/// twice, both copies visible. Overdraw removal inks each once: the visible ink is the single
/// cube's, and nothing drawn twice is left.
#[test]
fn a_doubled_shell_is_inked_once() {
    use nib_render::overdraw::OverdrawConfig;
    use nib_render::reference::overdraw;
    let cam = Camera { eye: DVec3::new(4.0, 5.0, 6.0), ..cam_persp() };
    let ink = |d: &nib_render::drawing::Drawing| d.strokes.iter().map(|s| s.length_px(true)).sum::<f64>();
    let single = MeshModel::new(cube(), &MeshRenderConfig::default());
    let (d1, _) = render(&single, &cam, &MeshRenderConfig::default());
    let once = ink(&d1);
    // Seen from a corner: the 9 edges of the three faces turned to the eye.
    let v = |i: usize| cam.project(single.mesh.positions[i]).px;
    // Cube vertex i has coordinates ±1 by bits 0, 1, 2; an edge joins vertices differing in
    // one bit and is seen when a face on x = 1, y = 1 or z = 1 holds it (a bit both ends set).
    let nine: f64 = (0..8usize)
        .flat_map(|a| (0..8usize).map(move |b| (a, b)))
        .filter(|&(a, b)| a < b && (a ^ b).count_ones() == 1 && (a & b) != 0)
        .map(|(a, b)| (v(a) - v(b)).length())
        .sum();
    assert!((once - nine).abs() < 0.01 * nine, "single cube {once:.1} px, its 9 seen edges {nine:.1} px");
    let doubled = MeshModel::new(merge(&cube(), &cube()), &MeshRenderConfig::default());
    let off = MeshRenderConfig {
        overdraw: OverdrawConfig { within_px: 0.0, ..OverdrawConfig::default() },
        ..MeshRenderConfig::default()
    };
    let (d_off, _) = render(&doubled, &cam, &off);
    let (over_off, total_off) = overdraw(&d_off);
    assert!(over_off > 0.98 * total_off, "without removal all is drawn twice: {over_off:.1} of {total_off:.1} px");
    assert!((ink(&d_off) - 2.0 * once).abs() < 0.02 * once);
    let (d_on, _) = render(&doubled, &cam, &MeshRenderConfig::default());
    let (over_on, total_on) = overdraw(&d_on);
    assert!(over_on < 0.01 * total_on, "after removal: {over_on:.1} of {total_on:.1} px");
    assert!((ink(&d_on) - once).abs() < 0.02 * once, "after removal {:.1} px, once {once:.1} px", ink(&d_on));
}
