//! Known answer for carried seeds ([`nib_render::silhouette::CARRY_COVER`]): a contour that
//! runs 3 px beside another, on a sheet facing the same way, is traced again from the frame
//! before's chain. Under the particle seeds' coverage rule (any traced point within two steps,
//! 4 px) its seeds counted as covered by the other contour, and it was lost from the second
//! frame on (the train's orbit lost an axle this way).

use glam::DVec3;
use nib_field::model::*;
use nib_field::Surface;
use nib_render::feature_lines::{Straddle, StraddleMode};
use nib_render::raycast::MarchConfig;
use nib_render::silhouette::{trace_silhouettes_frame, Chain, End, ScanPart, Seeding, SilhouetteConfig};
use nib_render::{Camera, Projection};
use std::f64::consts::TAU;

/// Iso radius (f = 0.5) of a Wyvill primitive per unit of support radius.
fn iso_per_support() -> f64 {
    (1.0 - 0.5f64.powf(1.0 / 3.0)).sqrt()
}

fn circle(z: f64, rho: f64, n: usize) -> Chain {
    let points = (0..n)
        .map(|i| {
            let a = TAU * i as f64 / n as f64;
            DVec3::new(rho * a.cos(), rho * a.sin(), z)
        })
        .collect();
    Chain { points, closed: true, ends: [End::Loop; 2], seeding: Seeding::Particle }
}

#[test]
fn carried_contour_three_pixels_beside_a_same_facing_one_is_traced_again() {
    let cam = Camera {
        eye: DVec3::new(0.0, 0.0, 7.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 30.0 },
        width: 1920,
        height: 1200,
    };
    // A sphere seen from 7 along its axis: its contour is the circle of radius ρ in the plane
    // z = r²/7.
    let big = 1.2;
    let r = big * iso_per_support();
    let d = cam.eye.z;
    let (z, rho) = (r * r / d, r * (d * d - r * r).sqrt() / d);
    let px = cam.world_per_px(DVec3::new(rho, 0.0, z));
    // A ring around that contour, in its plane, its tube 2 px thick: its inner contour 1 px
    // outside the sphere's (facing the other way), its outer one 3 px outside (facing the same
    // way), both in 3D as in the image.
    let tube = 1.0 * px;
    let ring_r = rho + 2.0 * px;
    let sphere = Node::Blob(BlobPrim {
        skeleton: Skeleton::Point(DVec3::ZERO),
        radius: big,
        strength: 1.0,
        falloff: Falloff::Wyvill,
    });
    let ring = Node::Blob(BlobPrim {
        skeleton: Skeleton::Ring { center: DVec3::new(0.0, 0.0, z), normal: DVec3::Z, radius: ring_r },
        radius: tube / iso_per_support(),
        strength: 1.0,
        falloff: Falloff::Wyvill,
    });
    let m = Model::new(Node::op(Op::Union, vec![sphere, ring], Family::Blob), Family::Blob, None);
    let s = Surface::new(&m);
    let march = MarchConfig::for_bounds(&s.bounds());
    let straddle = Straddle::new(&s, StraddleMode::Tree, 30.0);
    // The frame before's chains: the three contours, a point every 2 px.
    let n = |rho: f64| (TAU * rho / (2.0 * px)) as usize;
    let before = [circle(z, rho, n(rho)), circle(z, ring_r - tube, n(ring_r)), circle(z, ring_r + tube, n(ring_r))];
    // Carried seeds only: no particles, no scan, no thin-part seeds.
    let cfg = SilhouetteConfig { fallback_px: 0.0, thin_px: 0.0, ..SilhouetteConfig::default() };
    let (after, st, _) = trace_silhouettes_frame(&s, &straddle, &cam, &cfg, &march, &[], &before, ScanPart::ALL, false);
    // Each chain by its distance from the axis in the image, in pixels past the sphere's contour.
    let centre = cam.project(DVec3::new(0.0, 0.0, z)).px;
    let edge = cam.project(DVec3::new(rho, 0.0, z)).px.distance(centre);
    let off = |x: DVec3| cam.project(x).px.distance(centre) - edge;
    let outer: Vec<&Chain> = after.iter().filter(|c| c.points.iter().all(|&x| off(x) > 2.5)).collect();
    assert_eq!(
        outer.len(),
        1,
        "the outer contour traced once; chains at {:?} px",
        after.iter().map(|c| off(c.points[0])).collect::<Vec<_>>()
    );
    let c = outer[0];
    assert!(c.closed, "closed");
    let g = |x: DVec3| s.grad_local(x);
    for &x in &c.points {
        let (phi, grad) = g(x);
        assert!(phi.abs() < 1e-6 * r * grad.length(), "on the surface: φ/|∇φ| = {}", phi / grad.length());
        assert!((off(x) - 3.0).abs() < 0.2, "3 px outside the sphere's contour: {}", off(x));
    }
    let len: f64 = (0..c.points.len()).map(|i| (c.points[(i + 1) % c.points.len()] - c.points[i]).length()).sum();
    let want = TAU * (ring_r + tube);
    assert!((len / want - 1.0).abs() < 0.01, "whole: length {len} of {want}");
    // And the sphere's contour and the ring's inner one are there too, each once.
    assert_eq!(after.len(), 3, "three chains at {:?} px", after.iter().map(|c| off(c.points[0])).collect::<Vec<_>>());
    assert_eq!(st.carried_chains, 3);
}
