//! Loader tests on the real, messy test meshes and on malformed input.

use nib_mesh::load::{parse, LoadConfig, MeshError, MeshFormat};
use nib_mesh::{load, Mesh};
use proptest::prelude::*;

fn model(name: &str) -> String {
    format!("{}/../../../shared/data/models/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn genus(m: &Mesh) -> i64 {
    (2 - m.euler_characteristic()) / 2
}

#[test]
fn bunny_lowres_is_closed_genus_zero_and_outward() {
    let (m, r) = load(model("bunny-lowres.obj")).unwrap();
    assert_eq!(r.boundary_edges, 0);
    assert_eq!(r.nonmanifold_edges, 0);
    assert_eq!(m.euler_characteristic(), 2);
    assert_eq!(r.vertices, 1839);
    assert_eq!(r.triangles, 3674);
    assert!(m.signed_volume() > 0.0);
}

#[test]
fn torus_has_genus_one() {
    let (m, r) = load(model("torus.obj")).unwrap();
    assert_eq!(r.boundary_edges, 0);
    assert_eq!(genus(&m), 1);
    assert!(m.signed_volume() > 0.0);
}

#[test]
fn horse_is_turned_outward() {
    let (m, r) = load(model("horse.ply")).unwrap();
    assert_eq!(r.vertices, 48485);
    assert_eq!(r.triangles, 96966);
    assert_eq!(r.inverted_components, 1);
    assert!(m.signed_volume() > 0.0);
    // Stored normals are flipped to agree with the (outward) winding and normalised.
    let n = m.normals.as_ref().unwrap();
    let area = nib_mesh::contour::vertex_normals(&m);
    let agree = n.iter().zip(&area).filter(|(a, b)| a.dot(**b) > 0.0).count();
    assert!(agree as f64 > 0.99 * n.len() as f64, "{agree}");
    assert!(n.iter().all(|v| (v.length() - 1.0).abs() < 1e-9));
}

#[test]
fn dragon_duplicates_and_nonmanifold_edges_are_found() {
    let (m, r) = load(model("dragon-res4.ply")).unwrap();
    assert_eq!(r.input_triangles, 11102);
    assert_eq!(r.duplicate_faces, 502);
    assert!(r.nonmanifold_edges > 0, "{r:?}");
    assert_eq!(m.triangles.len(), 11102 - 502 - r.zero_area_faces);
}

#[test]
fn teapot_seams_are_welded() {
    let (_, r) = load(model("teapot-lowres.obj")).unwrap();
    assert!(r.welded_vertices > 0);
    // Before welding the 32 patches are separate; welded, the body is one piece with holes.
    assert!(r.components < 32, "{r:?}");
    assert!(r.boundary_edges > 0 && r.boundary_edges < 528, "{r:?}");
    let cfg = LoadConfig { weld_tolerance: -1.0, ..LoadConfig::default() };
    let (_, r0) = nib_mesh::load_with(model("teapot-lowres.obj"), &cfg).unwrap();
    assert!(r0.boundary_edges > r.boundary_edges);
}

#[test]
fn inconsistent_winding_is_repaired() {
    // A tetrahedron with two faces flipped.
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 4 3\nf 1 3 4\n";
    let (m, r) = parse(obj, MeshFormat::Obj, "tet.obj", &LoadConfig::default()).unwrap();
    assert_eq!(r.orientation_conflicts, 0);
    assert!(r.flipped_faces > 0 || r.inverted_components > 0);
    assert!((m.signed_volume() - 1.0 / 6.0).abs() < 1e-12);
}

#[test]
fn nan_coordinate_names_line_and_field() {
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n";
    match parse(obj, MeshFormat::Obj, "bad.obj", &LoadConfig::default()) {
        Err(MeshError::NonFinite { line, field, .. }) => {
            assert_eq!(line, Some(3));
            assert_eq!(field, "y");
        }
        other => panic!("{other:?}"),
    }
    let ply = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 inf\n0 1 0\n3 0 1 2\n";
    // The PLY reader itself rejects `inf` in ASCII; either way the error names line 11.
    let e = parse(ply, MeshFormat::Ply, "bad.ply", &LoadConfig::default()).unwrap_err();
    assert!(
        matches!(e, MeshError::NonFinite { line: Some(11), .. } | MeshError::Parse { line: Some(11), .. }),
        "{e:?}"
    );
    assert!(e.to_string().starts_with("bad.ply:11:"), "{e}");
    // Binary PLY: NaN is representable, reported by vertex index and field.
    let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    for v in [[0f32, 0., 0.], [1., 0., 0.], [0., f32::NAN, 0.]] {
        bin.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    }
    bin.push(3);
    bin.extend([0i32, 1, 2].iter().flat_map(|x| x.to_le_bytes()));
    match parse(&bin, MeshFormat::Ply, "bin.ply", &LoadConfig::default()) {
        Err(MeshError::NonFinite { line, vertex, field, .. }) => {
            assert_eq!((line, vertex, field.as_str()), (None, 2, "y"))
        }
        other => panic!("{other:?}"),
    }
    let cfg = LoadConfig { allow_nonfinite: true, ..LoadConfig::default() };
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 nan 0\nf 1 2 3\nf 1 2 4\n";
    let (m, r) = parse(obj, MeshFormat::Obj, "bad.obj", &cfg).unwrap();
    assert_eq!((m.triangles.len(), r.nonfinite_faces), (1, 1));
}

#[test]
fn out_of_range_index_names_line() {
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\n# c\nf 1 2 3\nf 1 2 7\n";
    match parse(obj, MeshFormat::Obj, "bad.obj", &LoadConfig::default()) {
        Err(MeshError::IndexOutOfRange { line, index, face, .. }) => assert_eq!((line, index, face), (Some(6), 7, 1)),
        other => panic!("{other:?}"),
    }
    let ply = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 5\n";
    match parse(ply, MeshFormat::Ply, "bad.ply", &LoadConfig::default()) {
        Err(MeshError::IndexOutOfRange { line, index, face, .. }) => assert_eq!((line, index, face), (Some(14), 5, 1)),
        other => panic!("{other:?}"),
    }
}

#[test]
fn zero_area_and_duplicate_faces_are_dropped() {
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 3 2 1\nf 1 2 4\nf 1 1 2\n";
    let (m, r) = parse(obj, MeshFormat::Obj, "x.obj", &LoadConfig::default()).unwrap();
    assert_eq!(m.triangles.len(), 1);
    assert_eq!((r.duplicate_faces, r.zero_area_faces), (1, 2));
    assert_eq!(r.unreferenced_vertices, 1);
}

#[test]
fn stl_ascii_and_binary_agree() {
    let ascii = b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nfacet normal 0 0 1\nouter loop\nvertex 1 0 0\nvertex 1 1 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid t\n";
    let (a, _) = parse(ascii, MeshFormat::Stl, "a.stl", &LoadConfig::default()).unwrap();
    let mut bin = vec![0u8; 80];
    bin.extend(2u32.to_le_bytes());
    for tri in [[[0f32, 0., 0.], [1., 0., 0.], [0., 1., 0.]], [[1., 0., 0.], [1., 1., 0.], [0., 1., 0.]]] {
        bin.extend([0f32, 0., 1.].iter().flat_map(|x| x.to_le_bytes()));
        bin.extend(tri.iter().flatten().flat_map(|x| x.to_le_bytes()));
        bin.extend([0u8, 0]);
    }
    let (b, rb) = parse(&bin, MeshFormat::Stl, "b.stl", &LoadConfig::default()).unwrap();
    assert_eq!(a, b);
    assert_eq!((rb.vertices, rb.triangles, rb.boundary_edges), (4, 2, 4));
}

fn samples() -> Vec<(Vec<u8>, MeshFormat)> {
    let tet_obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n".to_vec();
    let ply = std::fs::read(model("dragon-res4.ply")).unwrap()[..4000].to_vec();
    let horse = std::fs::read(model("horse.ply")).unwrap()[..3000].to_vec();
    let mut stl = vec![0u8; 80];
    stl.extend(1u32.to_le_bytes());
    stl.extend([0u8; 50]);
    vec![(tet_obj, MeshFormat::Obj), (ply, MeshFormat::Ply), (horse, MeshFormat::Ply), (stl, MeshFormat::Stl)]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400), fmt in 0usize..3) {
        let f = [MeshFormat::Obj, MeshFormat::Ply, MeshFormat::Stl][fmt];
        let _ = parse(&bytes, f, "random", &LoadConfig::default());
    }

    #[test]
    fn truncated_and_mutated_files_never_panic(which in 0usize..4, cut in 0.0f64..1.0, pos in 0.0f64..1.0, byte in any::<u8>()) {
        let s = samples();
        let (bytes, f) = &s[which];
        let mut b = bytes[..(cut * bytes.len() as f64) as usize].to_vec();
        let _ = parse(&b, *f, "cut", &LoadConfig::default());
        if !b.is_empty() {
            let i = (pos * b.len() as f64) as usize % b.len();
            b[i] = byte;
            let _ = parse(&b, *f, "mutated", &LoadConfig::default());
        }
    }
}
