//! Known answers for the two walks from a seed running side by side
//! ([`nib_render::silhouette`]: the backward walk runs on another core while the forward one
//! goes, and is tested against the forward half once that is known): the chain is the same
//! with one thread as with several, and it is the contour.
//!
//! The sphere's contour is longer than the walk cap, so the forward walk stops at the cap and
//! the backward walk closes the loop at the forward one's end. Beside it, the backward walk
//! passes that end before it is known and walks on; the steps it took are tested once it is,
//! and the chain is cut where the loop closes, as walking one after the other closes it.

mod common;

use glam::DVec3;
use nib_field::model::*;
use nib_field::Surface;
use nib_render::feature_lines::{Straddle, StraddleMode};
use nib_render::raycast::MarchConfig;
use nib_render::silhouette::{trace_silhouettes_frame, Chain, End, ScanPart, SilhouetteConfig, SilhouetteStats};
use nib_render::{Camera, Projection};

/// Iso radius (f = 0.5) of a Wyvill primitive per unit of support radius.
fn iso_per_support() -> f64 {
    (1.0 - 0.5f64.powf(1.0 / 3.0)).sqrt()
}

/// A Wyvill point blob ([`common::blob`]).
fn blob(centre: DVec3, radius: f64) -> Node {
    common::blob(Skeleton::Point(centre), radius)
}

fn camera() -> Camera {
    Camera {
        eye: DVec3::new(0.0, 0.0, 7.0),
        target: DVec3::ZERO,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 30.0 },
        width: 1200,
        height: 900,
    }
}

/// The chains traced from `seeds` on `m` in a pool of `threads`, and the counts.
fn trace(m: &Model, seeds: &[DVec3], cfg: &SilhouetteConfig, threads: usize) -> (Vec<Chain>, SilhouetteStats) {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let s = Surface::new(m);
        let march = MarchConfig::for_bounds(&s.bounds());
        let straddle = Straddle::new(&s, StraddleMode::Tree, 30.0);
        let (chains, st, _) =
            trace_silhouettes_frame(&s, &straddle, &camera(), cfg, &march, seeds, &[], ScanPart::ALL, false);
        (chains, st)
    })
}

fn same(a: &[Chain], b: &[Chain]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.points == y.points && x.closed == y.closed && x.ends == y.ends)
}

#[test]
fn a_loop_longer_than_the_cap_closes_where_the_walks_meet_with_any_number_of_threads() {
    let cam = camera();
    let big = 1.2;
    let r = big * iso_per_support();
    let d = cam.eye.z;
    // Seen from 7 along its axis, the sphere's contour is the circle of radius ρ in z = r²/7.
    let (z, rho) = (r * r / d, r * (d * d - r * r).sqrt() / d);
    let m = Model::new(blob(DVec3::ZERO, big), Family::Blob, None);
    // About 480 steps of 2 px round the contour: the forward walk stops at 300.
    let cfg = SilhouetteConfig { fallback_px: 0.0, thin_px: 0.0, max_points: 300, ..SilhouetteConfig::default() };
    let seeds = [DVec3::new(rho, 0.0, z)];
    let (one, st) = trace(&m, &seeds, &cfg, 1);
    assert_eq!(one.len(), 1, "{} chains", one.len());
    let c = &one[0];
    assert!(c.closed && c.ends == [End::Loop, End::Cap], "ends {:?}, closed {}", c.ends, c.closed);
    assert!(c.points.len() > 400 && c.points.len() < 560, "{} points", c.points.len());
    assert_eq!(st.capped, 1, "only the forward walk reached the cap");
    for x in &c.points {
        let off = (DVec3::new(x.x, x.y, 0.0).length() - rho).abs().max((x.z - z).abs());
        assert!(off < 1e-6 * r, "{x} is {off} off the contour");
    }
    // Every step round the circle, none retraced: the angles go once round.
    let turn: f64 = c
        .points
        .windows(2)
        .map(|w| {
            (w[1].y.atan2(w[1].x) - w[0].y.atan2(w[0].x) + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI
        })
        .sum();
    assert!((turn.abs() - std::f64::consts::TAU).abs() < 0.05, "turned {turn}");
    for threads in [2, 4] {
        for _ in 0..8 {
            let (more, more_st) = trace(&m, &seeds, &cfg, threads);
            assert!(same(&one, &more), "{threads} threads: a different chain");
            assert_eq!(st, more_st, "{threads} threads");
        }
    }
}

#[test]
fn open_contours_ending_on_a_crease_are_the_same_with_any_number_of_threads() {
    // Two spheres in a CSG union: each one's contour runs from the crease where they meet
    // round to the crease again, walked both ways from a seed opposite it.
    let (big, gap) = (1.0, 0.9);
    let r = big * iso_per_support();
    let m = Model::new(
        Node::op(
            Op::Union,
            vec![blob(DVec3::new(-0.5 * gap, 0.0, 0.0), big), blob(DVec3::new(0.5 * gap, 0.0, 0.0), big)],
            Family::Blob,
        ),
        Family::Blob,
        None,
    );
    let cam = camera();
    let d = cam.eye.z;
    let (z, rho) = (r * r / d, r * (d * d - r * r).sqrt() / d);
    // The contour of the sphere centred at `c` on the x axis, seen from the eye on z, passes
    // near `c ± rho` at the plane of its circle; seeds on the far sides.
    let seeds = [DVec3::new(-0.5 * gap - rho, 0.0, z), DVec3::new(0.5 * gap + rho, 0.0, z)];
    let cfg = SilhouetteConfig { fallback_px: 0.0, thin_px: 0.0, ..SilhouetteConfig::default() };
    let (one, st) = trace(&m, &seeds, &cfg, 1);
    // The two halves, each walked both ways to the crease, are linked there into the outline.
    assert_eq!(one.len(), 1, "{} chains", one.len());
    assert!(one[0].ends == [End::Junction, End::Junction], "ends {:?}", one[0].ends);
    assert!(one[0].points.len() > 400, "{} points", one[0].points.len());
    for threads in [2, 4] {
        for _ in 0..8 {
            let (more, more_st) = trace(&m, &seeds, &cfg, threads);
            assert!(same(&one, &more), "{threads} threads: a different chain");
            assert_eq!(st, more_st, "{threads} threads");
        }
    }
}
