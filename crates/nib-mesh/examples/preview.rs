//! Render a mesh file to PNG for a quick look:
//! `cargo run --release -p nib-mesh --example preview -- MODEL OUT.png [edges|interpolated] [zbuffer] [interior]`.

use glam::DVec3;
use nib_mesh::{load, render, ContourMode, MeshModel, MeshRenderConfig};
use nib_render::camera::Camera;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        eprintln!("usage: preview MODEL OUT.png [edges] [zbuffer] [interior]");
        std::process::exit(2);
    }
    let (mut mesh, report) = match load(&args[1]) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    eprintln!("{report:?}");
    let mut cfg = MeshRenderConfig::default();
    for a in &args[3..] {
        match a.as_str() {
            "edges" => cfg.contour = ContourMode::Edges,
            "zbuffer" => cfg.visibility.method = nib_mesh::visibility::VisibilityMethod::ZBuffer,
            "interior" => cfg.interior.enabled = true,
            "hatch" => cfg.hatching.marks.enabled = true,
            a if a.starts_with("sub") => {
                let n: usize = a[3..].parse().unwrap_or(1);
                (0..n).for_each(|_| mesh = nib_mesh::loop_subdivide(&mesh));
            }
            _ => {}
        }
    }
    let model = MeshModel::new(mesh, &cfg);
    let (lo, hi) = model.mesh.bounds();
    let c = 0.5 * (lo + hi);
    let cam = Camera {
        eye: c + DVec3::new(0.6, 0.35, 1.0).normalize() * 1.7 * model.diagonal,
        target: c,
        width: 900,
        height: 900,
        ..Camera::default()
    };
    let (d, st) = render(&model, &cam, &cfg);
    eprintln!("{st:?}");
    let bytes = nib_io::write(&d, nib_io::Format::Png, &nib_io::WriteOptions::default()).unwrap();
    std::fs::write(&args[2], bytes).unwrap();
}
