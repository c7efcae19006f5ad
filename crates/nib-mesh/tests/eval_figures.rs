//! The drawings against the ray-cast reference (`nib eval`'s figures), with known answers.

use glam::DVec3;
use nib_mesh::{load, render, Mesh, MeshModel, MeshRenderConfig};
use nib_render::camera::Camera;
use nib_render::reference::evaluate;

const BUNNY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/models/bunny-lowres.obj");

/// A camera looking at the mesh's bounding sphere from direction `view`, the sphere filling
/// the 30° field of view.
fn framing(mesh: &Mesh, view: DVec3, size: u32) -> Camera {
    let (lo, hi) = mesh.bounds();
    let c = 0.5 * (lo + hi);
    let r = 0.5 * (hi - lo).length();
    let dist = 1.1 * r / 15f64.to_radians().sin();
    Camera {
        eye: c + view.normalize() * dist,
        target: c,
        up: DVec3::Y,
        projection: nib_render::camera::Projection::Perspective { fov_y_deg: 30.0 },
        width: size,
        height: size,
    }
}

/// The low-res bunny (3,674 triangles, edges ~10 px long at this size) drawn with the
/// defaults: its outline found (recall), no stray ink (precision) and no ink where the mesh
/// hides it, at 1 px. Before the fix the defaults drew interpolated contours, which lie inside
/// the faceted outline, and skipped whole vertex stars in the hidden-line test, which drew
/// silhouette edges through the faces that hide them (2.7 % hidden ink).
#[test]
fn bunny_lowres_defaults_match_the_reference() {
    let (mesh, _) = load(std::path::Path::new(BUNNY)).expect("bunny-lowres.obj from the shared data");
    let cfg = MeshRenderConfig::default();
    let model = MeshModel::new(mesh, &cfg);
    for view in [DVec3::new(0.35, 0.25, 1.0), DVec3::new(-1.0, 0.3, 0.2)] {
        let cam = framing(&model.mesh, view, 600);
        let (d, _) = render(&model, &cam, &cfg);
        let r = nib_mesh::reference::reference(&model, &cam, 2);
        let ev = evaluate(&r, &d, 1.0);
        assert!(r.contours.len() > 1000, "{view}: {} reference points", r.contours.len());
        assert!(ev.recall >= 0.95, "{view}: recall {}", ev.recall);
        assert!(ev.precision >= 0.95, "{view}: precision {}", ev.precision);
        assert!(ev.hidden_ink <= 0.005, "{view}: hidden ink {}", ev.hidden_ink);
    }
}

/// A long, thin quad seen nearly edge-on (the normal at 85° to the view) is one continuous
/// sheet: the reference's contour points lie on its projected border only, not across its
/// width where neighbouring rays' hit points are far apart.
#[test]
fn reference_contours_of_a_grazing_quad_lie_on_its_border() {
    let tilt = 85f64.to_radians();
    // The quad spans x ∈ [-1, 1] and runs from the eye's side to behind the target.
    let (y, z) = (tilt.cos(), tilt.sin());
    let p = vec![DVec3::new(-1.0, -y, -z), DVec3::new(1.0, -y, -z), DVec3::new(1.0, y, z), DVec3::new(-1.0, y, z)];
    let mesh = Mesh::new(p.clone(), vec![[0, 1, 2], [0, 2, 3]]);
    let cfg = MeshRenderConfig::default();
    let model = MeshModel::new(mesh, &cfg);
    let cam = Camera { eye: DVec3::new(0.0, 0.0, 6.0), width: 400, height: 400, ..Camera::default() };
    let r = nib_mesh::reference::reference(&model, &cam, 2);
    let q: Vec<_> = p.iter().map(|&x| cam.project(x).px).collect();
    let dist_to_border = |x: glam::DVec2| {
        (0..4)
            .map(|i| {
                let (a, b) = (q[i], q[(i + 1) % 4]);
                let u = ((x - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
                (x - a.lerp(b, u)).length()
            })
            .fold(f64::INFINITY, f64::min)
    };
    // The projected quad is ~9 px tall: a gap-only rule marks rows across all of it.
    let height = (q[2].y - q[0].y).abs();
    assert!(height > 6.0, "projected height {height}");
    assert!(!r.contours.is_empty());
    let worst = r.contours.iter().map(|&x| dist_to_border(x)).fold(0.0, f64::max);
    assert!(worst <= 0.5, "a reference point {worst} px from the border");
}
