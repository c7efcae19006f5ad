//! Readers, mesh sampling and cleaning.
#![allow(clippy::needless_range_loop)]
mod common;
use common::*;
use nib_field::glam::DVec3;
use nib_hrbf::input::*;
use nib_hrbf::{clean, CleanConfig, HrbfError};
use proptest::prelude::*;

#[test]
fn reads_torus_pwn() {
    let pts = read_oriented(std::path::Path::new(&model("torus-864.pwn"))).unwrap();
    assert_eq!(pts.len(), 864);
    for n in &pts.normals {
        assert!((n.length() - 1.0).abs() < 1e-3);
    }
    let (c, rep) = clean(&pts, &CleanConfig::default()).unwrap();
    assert_eq!(c.len(), 864);
    assert_eq!(rep.disagreeing, 0, "SOURCES.md: no neighbouring pair disagrees");
    assert!(rep.warnings().is_empty(), "{:?}", rep.warnings());
}

#[test]
fn reads_igea_pwn() {
    let pts = read_oriented(std::path::Path::new(&model("igea-13k.pwn"))).unwrap();
    assert_eq!(pts.len(), 13387);
    let (_, rep) = clean(&pts, &CleanConfig::default()).unwrap();
    // SOURCES.md: no point disagrees with most of its 8 nearest neighbours; 0.3 % of pairs do.
    assert_eq!(rep.disagreeing, 0);
    assert!(rep.negative_pair_fraction < 0.01);
}

#[test]
fn reads_binary_ply_with_inward_normals_and_fixes_them() {
    let pts = read_oriented(std::path::Path::new(&model("horse.ply"))).unwrap();
    assert_eq!(pts.len(), 48485);
    let (_, rep) = clean(&pts, &CleanConfig::default()).unwrap();
    assert!(rep.outward_fraction < 0.35, "horse normals point inward: {}", rep.outward_fraction);
    assert!(!rep.warnings().is_empty());
    let (fixed, rep) = clean(&pts, &CleanConfig { fix_orientation: true, ..Default::default() }).unwrap();
    assert!(rep.flipped_all);
    let c = fixed.points.iter().copied().sum::<DVec3>() / fixed.len() as f64;
    let out = fixed.points.iter().zip(&fixed.normals).filter(|(p, n)| (**p - c).dot(**n) > 0.0).count();
    assert!(out as f64 > 0.65 * fixed.len() as f64);
    for n in &fixed.normals {
        assert!((n.length() - 1.0).abs() < 1e-12, "normalised");
    }
}

#[test]
fn reads_ascii_ply_and_reports_missing_normals() {
    let ply = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n\
               property float nx\nproperty float ny\nproperty float nz\nend_header\n0 0 0 0 0 1\n1 2 3 1 0 0\n";
    let p = parse_ply(ply.as_bytes(), "a.ply").unwrap();
    assert_eq!(p.points[1], DVec3::new(1.0, 2.0, 3.0));
    assert_eq!(p.normals[1], DVec3::X);
    let bare = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n";
    match parse_ply(bare.as_bytes(), "b.ply") {
        Err(HrbfError::Parse { path, field, .. }) => assert_eq!((path.as_str(), field.as_str()), ("b.ply", "nx")),
        r => panic!("expected a parse error, got {r:?}"),
    }
}

#[test]
fn pwn_and_xyz_errors_name_file_line_and_field() {
    let e = parse_pwn("2\n0 0 0\n1 x 0\n0 0 1\n0 0 1\n", "t.pwn").unwrap_err();
    assert_eq!(
        e,
        HrbfError::Parse { path: "t.pwn".into(), line: 3, field: "y".into(), msg: "not a number: \"x\"".into() }
    );
    let e = parse_pwn("3\n0 0 0\n1 1 0\n", "t.pwn").unwrap_err();
    assert!(matches!(e, HrbfError::Parse { line: 4, ref field, .. } if field == "x"), "{e}");
    let e = parse_xyz("0 0 0 0 0 1\n1 1 1 0 0\n", "t.xyz").unwrap_err();
    assert!(matches!(e, HrbfError::Parse { line: 2, ref field, .. } if field == "nz"), "{e}");
    let e = parse_xyz("0 0 inf 0 0 1\n", "t.xyz").unwrap_err();
    assert!(matches!(e, HrbfError::Parse { line: 1, ref field, .. } if field == "z"), "{e}");
    let p = parse_xyz("# comment\n\n0 0 0 0 0 1\n1 0 0 1 0 0\n", "t.xyz").unwrap();
    assert_eq!(p.len(), 2);
    assert!(parse_pwn("99999999999\n", "t.pwn").is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300), ext in 0usize..3) {
        let path = ["r.pwn", "r.xyz", "r.ply"][ext];
        let _ = parse_oriented(&bytes, path);
    }

    #[test]
    fn random_numeric_text_never_panics(s in "[0-9 .e\\-\nnaif#]{0,200}") {
        let _ = parse_pwn(&s, "r.pwn");
        let _ = parse_xyz(&s, "r.xyz");
    }

    #[test]
    fn truncated_pwn_is_an_error_with_a_line(cut in 1usize..51000) {
        let text = std::fs::read_to_string(model("torus-864.pwn")).unwrap();
        let cut = cut.min(text.len() - 1);
        let mut c = cut;
        while !text.is_char_boundary(c) { c -= 1; }
        match parse_pwn(&text[..c], "torus.pwn") {
            Err(HrbfError::Parse { line, .. }) => prop_assert!(line >= 1),
            Err(e) => prop_assert!(false, "unexpected error {e}"),
            // Cutting inside the last number may still leave a valid (shorter) last value.
            Ok(p) => prop_assert_eq!(p.len(), 864),
        }
    }
}

fn tetra_mesh() -> (Vec<DVec3>, Vec<[u32; 3]>) {
    // A unit cube as 12 outward-wound triangles.
    let v: Vec<DVec3> =
        (0..8).map(|i| DVec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64)).collect();
    let f = vec![
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    (v, f)
}

#[test]
fn uniform_sampling_lies_on_the_mesh_with_outward_normals_and_is_seeded() {
    let (v, f) = tetra_mesh();
    let a = sample_uniform(&v, &f, 3000, 5).unwrap();
    let b = sample_uniform(&v, &f, 3000, 5).unwrap();
    assert_eq!(a, b);
    let mut per_face = [0usize; 6];
    for (p, n) in a.points.iter().zip(&a.normals) {
        // On the cube's surface, with the normal of the face it lies on, pointing outward.
        let c = *p - DVec3::splat(0.5);
        assert!((c.abs().max_element() - 0.5).abs() < 1e-12);
        assert!(n.dot(c) > 0.0 && (n.length() - 1.0).abs() < 1e-12);
        let axis = n.abs().max_position();
        per_face[2 * axis + (n[axis] > 0.0) as usize] += 1;
    }
    // Equal areas: each face gets about 500 (binomial sd ≈ 20).
    for c in per_face {
        assert!((c as i64 - 500).abs() < 100, "{per_face:?}");
    }
}

#[test]
fn blue_noise_sampling_is_better_spread_than_uniform() {
    let (v, f) = read_obj(&model("bunny-lowres.obj"));
    let n = 600;
    let u = sample_uniform(&v, &f, n, 2).unwrap();
    let b = sample_blue_noise(&v, &f, n, 6, 2).unwrap();
    assert_eq!(b.len(), n);
    let min_nn = |p: &OrientedPoints| {
        let mut ds: Vec<f64> = (0..p.len())
            .map(|i| {
                (0..p.len())
                    .filter(|&j| j != i)
                    .map(|j| p.points[i].distance(p.points[j]))
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        ds.sort_by(f64::total_cmp);
        ds[p.len() / 20] // 5th percentile of nearest-neighbour distance
    };
    assert!(min_nn(&b) > 2.0 * min_nn(&u), "blue {} uniform {}", min_nn(&b), min_nn(&u));
}

#[test]
fn bad_meshes_are_errors() {
    let v = vec![DVec3::ZERO, DVec3::X, DVec3::Y];
    assert!(matches!(sample_uniform(&v, &[[0, 1, 7]], 10, 1), Err(HrbfError::Mesh { face: 0, .. })));
    assert!(matches!(sample_uniform(&v, &[[0, 1, 1]], 10, 1), Err(HrbfError::Mesh { .. })));
    let nan = vec![DVec3::ZERO, DVec3::X, DVec3::new(f64::NAN, 0.0, 0.0)];
    assert!(sample_uniform(&nan, &[[0, 1, 2]], 10, 1).is_err());
}

#[test]
fn clean_merges_duplicates_drops_bad_normals_and_detects_flips() {
    let mut pts = fibonacci_sphere(300, 1.0, DVec3::ZERO);
    // Three exact duplicates and one near-duplicate (1e-9 of the size).
    for i in [3, 50, 51] {
        pts.points.push(pts.points[i]);
        pts.normals.push(pts.normals[i]);
    }
    pts.points.push(pts.points[7] + DVec3::splat(1e-9));
    pts.normals.push(pts.normals[7]);
    // A NaN normal, a zero normal, a NaN position.
    pts.points.push(DVec3::new(0.0, 0.0, 2.0));
    pts.normals.push(DVec3::new(f64::NAN, 0.0, 1.0));
    pts.points.push(DVec3::new(0.0, 0.0, 2.5));
    pts.normals.push(DVec3::ZERO);
    pts.points.push(DVec3::new(f64::NAN, 0.0, 1.0));
    pts.normals.push(DVec3::Z);
    // Flip five normals.
    for i in [10, 100, 150, 200, 250] {
        pts.normals[i] = -pts.normals[i];
    }
    let (c, rep) = clean(&pts, &CleanConfig::default()).unwrap();
    assert_eq!(rep.merged, 4);
    assert_eq!(rep.bad_normals, 2);
    assert_eq!(rep.bad_points, 1);
    assert_eq!(c.len(), 300);
    assert_eq!(rep.disagreeing, 5);
    assert_eq!(rep.flipped, 0);
    assert_eq!(rep.warnings().len(), 4);
    let (fixed, rep) = clean(&pts, &CleanConfig { fix_orientation: true, ..Default::default() }).unwrap();
    assert_eq!(rep.flipped, 5);
    for (p, n) in fixed.points.iter().zip(&fixed.normals) {
        assert!(p.normalize().dot(*n) > 0.99);
    }
    // Fewer than four points is an error.
    let few =
        OrientedPoints { points: vec![DVec3::X, DVec3::Y, DVec3::Z], normals: vec![DVec3::X, DVec3::Y, DVec3::Z] };
    assert_eq!(clean(&few, &CleanConfig::default()).unwrap_err(), HrbfError::TooFewPoints { got: 3, need: 4 });
    // Mismatched arrays are an error, not a panic.
    let bad = OrientedPoints { points: vec![DVec3::X; 5], normals: vec![DVec3::X; 4] };
    assert!(matches!(clean(&bad, &CleanConfig::default()), Err(HrbfError::Invalid(_))));
}
