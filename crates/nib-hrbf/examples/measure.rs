//! One-off measurements (not run in CI): `cargo run --release -p nib-hrbf --example measure -- <what> <n>`
//! where `what` is `dense` (null-space Cholesky), `lblt`, `pou` or `compare` (PoU against dense); samples are drawn (blue noise) from armadillo.obj.
use nib_field::{glam::DVec3, Field};
use nib_hrbf::{input::sample_blue_noise, *};

fn load(name: &str) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let path = format!("{}/../../../shared/data/models/{name}", env!("CARGO_MANIFEST_DIR"));
    let (models, _) = tobj::load_obj(&path, &tobj::LoadOptions { triangulate: true, ..Default::default() }).unwrap();
    let mut v = Vec::new();
    let mut f = Vec::new();
    for m in models {
        let base = v.len() as u32;
        let p = &m.mesh.positions;
        for k in 0..p.len() / 3 {
            v.push(DVec3::new(p[3 * k] as f64, p[3 * k + 1] as f64, p[3 * k + 2] as f64));
        }
        for t in m.mesh.indices.chunks(3) {
            f.push([base + t[0], base + t[1], base + t[2]]);
        }
    }
    (v, f)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let what = args.get(1).map(String::as_str).unwrap_or("dense");
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1024);
    let model = args.get(3).map(String::as_str).unwrap_or("armadillo.obj");
    let (v, f) = load(model);
    let t = std::time::Instant::now();
    let raw = sample_blue_noise(&v, &f, n, 6, 1).unwrap();
    let (pts, rep) = clean(&raw, &CleanConfig::default()).unwrap();
    println!("{model}: sampled {} in {:.2}s; clean: {:?}", pts.len(), t.elapsed().as_secs_f64(), rep.warnings());
    let size = pts.bounds().diagonal();
    match what {
        "dense" | "lblt" => {
            let solver = if what == "lblt" { DenseSolver::Lblt } else { DenseSolver::NullSpaceCholesky };
            let (_h, st) = fit_dense(&pts, &DenseConfig { solver, ..Default::default() }).unwrap();
            println!(
                "{what} N={} total {:.2}s: assemble {:.3}s factor {:.2}s ({:.1} GFLOP/s) solve {:.3}s check {:.3}s; residual value {:.2e} normal {:.2e}",
                st.samples, st.total_s(), st.assemble_s, st.factor_s, st.factor_gflops, st.solve_s, st.check_s,
                st.max_value_residual, st.max_normal_residual
            );
        }
        "pou" | "compare" => {
            let (p, st) = fit_pou(&pts, &PouConfig::default()).unwrap();
            println!("pou {st:?}\n  total {:.2}s", st.total_s());
            if what == "compare" {
                let (d, dst) = fit_dense(&pts, &DenseConfig::default()).unwrap();
                println!("dense total {:.2}s factor {:.1} GFLOP/s", dst.total_s(), dst.factor_gflops);
                // Field difference near the surface: offsets of ±0.5% of the size along normals,
                // at midpoints between neighbouring samples.
                let mut worst: f64 = 0.0;
                let mut worst_n: f64 = 0.0;
                let mut rng = fastrand::Rng::with_seed(9);
                for _ in 0..4000 {
                    let i = rng.usize(..pts.len());
                    let j = rng.usize(..pts.len());
                    let _ = j;
                    let off = (rng.f64() - 0.5) * 0.01 * size;
                    let q = pts.points[i]
                        + pts.normals[i] * off
                        + 0.002 * size * DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5);
                    let (a, b) = (p.jet(q), d.jet(q));
                    worst = worst.max((a.v - b.v).abs());
                    worst_n = worst_n.max((a.grad().normalize() - b.grad().normalize()).length());
                }
                println!(
                    "near-surface |f_pou - f_dense| max {:.3e} x size, normal diff max {:.3e}",
                    worst / size,
                    worst_n
                );
            }
        }
        _ => eprintln!("what: dense | lblt | pou | compare"),
    }
}
