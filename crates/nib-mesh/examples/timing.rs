//! Print the time of each preprocessing step and of one view for a Loop-subdivided model:
//! `cargo run --release -p nib-mesh --example timing -- MODEL ROUNDS`.

use glam::DVec3;
use nib_mesh::{edge_buffer::EdgeBuffer, load, measures, render, visibility, MeshModel, MeshRenderConfig};
use nib_render::camera::Camera;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: timing MODEL [ROUNDS]");
        std::process::exit(2);
    };
    let rounds: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let mut mesh = load(path).unwrap().0;
    (0..rounds).for_each(|_| mesh = nib_mesh::loop_subdivide(&mesh));
    println!("{} triangles", mesh.triangles.len());
    let time = |name: &str, f: &mut dyn FnMut()| {
        let t = Instant::now();
        f();
        println!("{name:>24}: {:7.1} ms", 1e3 * t.elapsed().as_secs_f64());
    };
    let mut eb = EdgeBuffer::default();
    time("topology", &mut || drop(nib_mesh::topology::Topology::new(&mesh.triangles, mesh.positions.len())));
    time("edge buffer", &mut || eb = EdgeBuffer::new(&mesh));
    let mut n = vec![];
    time("vertex normals", &mut || n = nib_mesh::contour::vertex_normals(&mesh));
    time("bvh", &mut || drop(visibility::Bvh::new(&mesh)));
    time("edge measures", &mut || drop(measures::EdgeMeasures::new(&mesh, &eb, DVec3::Y, DVec3::NEG_Z)));
    time("vertex curvatures", &mut || drop(measures::vertex_curvatures(&mesh, &n)));
    let cfg = MeshRenderConfig::default();
    let mut m = None;
    time("MeshModel::new", &mut || m = Some(MeshModel::new(mesh.clone(), &cfg)));
    let m = m.unwrap();
    let (lo, hi) = m.mesh.bounds();
    let c = 0.5 * (lo + hi);
    let cam = Camera {
        eye: c + DVec3::new(0.6, 0.35, 1.0).normalize() * 1.7 * m.diagonal,
        target: c,
        width: 1024,
        height: 1024,
        ..Camera::default()
    };
    time("zbuffer", &mut || drop(visibility::ZBuffer::new(&m.mesh, &cam)));
    for (label, f) in [("view", 0), ("view+interior", 1), ("view zbuffer", 2)] {
        let mut c2 = cfg;
        c2.interior.enabled = f == 1;
        if f == 2 {
            c2.visibility.method = visibility::VisibilityMethod::ZBuffer;
        }
        let (_, st) = render(&m, &cam, &c2);
        println!("{label:>24}: {:?}", st.seconds);
    }
}
