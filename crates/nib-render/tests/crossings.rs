//! Known answer for `raycast::crossings` (particle initialisation's lines): a line through a
//! sphere crosses it where it enters and where it leaves, each found within the tolerance
//! asked, by the Illinois refinement in both directions of the sign change.

use glam::DVec3;
use nib_field::model::*;
use nib_field::Surface;
use nib_render::raycast::{crossings, MarchConfig};

#[test]
fn a_line_crosses_a_sphere_where_it_enters_and_leaves() {
    for (family, node) in [
        (Family::Sdf, Node::Sdf(SdfPrim::Sphere { center: DVec3::ZERO, radius: 1.0 })),
        // A BlobTree point primitive's iso-surface is a sphere too (radius R·√(1 − 0.5^⅓)).
        (
            Family::Blob,
            Node::Blob(BlobPrim {
                skeleton: Skeleton::Point(DVec3::ZERO),
                radius: 2.0,
                strength: 1.0,
                falloff: Falloff::Wyvill,
            }),
        ),
    ] {
        let m = Model::new(node, family, None);
        let s = Surface::new(&m);
        let radius = if family == Family::Sdf { 1.0 } else { 2.0 * (1.0 - 0.5f64.cbrt()).sqrt() };
        let march = MarchConfig::for_bounds(&s.bounds());
        let (o, d) = (DVec3::new(-3.0, 0.3, 0.1), DVec3::X);
        let half = (radius * radius - 0.1).sqrt();
        for tol in [1e-3, 1e-9] {
            let t = crossings(&s, &march, o, d, 0.0, 6.0, tol * march.step);
            assert_eq!(t.len(), 2, "{family:?}: crossings {t:?}");
            for (got, want) in t.iter().zip([3.0 - half, 3.0 + half]) {
                assert!((got - want).abs() <= tol * march.step, "{family:?} tol {tol}: {got} vs {want}");
            }
        }
    }
}
