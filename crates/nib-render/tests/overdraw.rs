//! Known answers for `nib eval`'s overdrawn ink: a circle drawn once has none, drawn twice (as
//! two strokes, or as one stroke going round twice) all of it, and strokes meeting end to end
//! only the joint.

use glam::{DVec2, DVec3};
use nib_render::drawing::{Drawing, Stroke, StrokeClass};
use nib_render::reference::overdraw;

fn stroke(points: Vec<DVec2>, closed: bool) -> Stroke {
    let n = points.len();
    Stroke {
        class: Some(StrokeClass::Silhouette),
        points3: points.iter().map(|p| DVec3::new(p.x, p.y, 0.0)).collect(),
        points,
        width: vec![],
        visible: vec![true; n],
        closed,
        fills: vec![],
        hidden_fills: vec![],
    }
}

/// `n` points on the circle of radius 50 px around (100, 100), `turns` times round.
fn circle(n: usize, turns: f64) -> Vec<DVec2> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * turns * i as f64 / n as f64;
            DVec2::new(100.0 + 50.0 * a.cos(), 100.0 + 50.0 * a.sin())
        })
        .collect()
}

fn fraction(strokes: Vec<Stroke>) -> f64 {
    let (over, total) = overdraw(&Drawing { camera: None, strokes });
    assert!(total > 0.0);
    over / total
}

#[test]
fn a_circle_drawn_once_has_no_overdraw() {
    assert_eq!(fraction(vec![stroke(circle(157, 1.0), true)]), 0.0);
    // Also open and split in two at a shared point: the joints are too short to count.
    let c = circle(158, 1.0);
    let (a, b) = (c[..80].to_vec(), c[79..].iter().chain(&c[..1]).copied().collect());
    assert_eq!(fraction(vec![stroke(a, false), stroke(b, false)]), 0.0);
}

#[test]
fn a_circle_drawn_twice_is_all_overdraw() {
    let f = fraction(vec![stroke(circle(157, 1.0), true), stroke(circle(157, 1.0), true)]);
    assert!(f > 0.999, "two strokes: {f}");
    // One closed stroke going round twice.
    let f = fraction(vec![stroke(circle(314, 2.0), true)]);
    assert!(f > 0.999, "one stroke, two turns: {f}");
}

/// Strokes that cross, or end on one another, are not drawn twice.
#[test]
fn crossings_and_junctions_are_not_overdraw() {
    let line = |a: DVec2, b: DVec2| stroke((0..=40).map(|i| a.lerp(b, i as f64 / 40.0)).collect(), false);
    let c = DVec2::new(100.0, 100.0);
    let strokes = vec![
        line(c - DVec2::new(50.0, 0.0), c + DVec2::new(50.0, 0.0)),
        line(c - DVec2::new(0.0, 50.0), c + DVec2::new(0.0, 50.0)),
        line(c + DVec2::new(20.0, 0.0), c + DVec2::new(20.0, 40.0)),
    ];
    assert_eq!(fraction(strokes), 0.0);
}

/// Overdraw removal keeps one copy of ink drawn twice and leaves crossings whole.
#[test]
fn removal_keeps_one_copy() {
    use nib_render::overdraw::{remove_overdraw, OverdrawConfig};
    let cfg = OverdrawConfig::default();
    let twice = vec![stroke(circle(157, 1.0), true), stroke(circle(157, 1.0), true)];
    let kept = remove_overdraw(twice, &cfg, None);
    let (over, total) = overdraw(&Drawing { camera: None, strokes: kept.clone() });
    assert_eq!(over, 0.0);
    let circumference = std::f64::consts::TAU * 50.0;
    assert!((total - circumference).abs() < 0.01 * circumference, "kept {total} px of a {circumference} px circle");
    // A stroke going round twice keeps one turn, with a short overlap at most where it is cut.
    let kept = remove_overdraw(vec![stroke(circle(314, 2.0), true)], &cfg, None);
    let (over, total) = overdraw(&Drawing { camera: None, strokes: kept });
    assert_eq!(over, 0.0);
    assert!(total < 1.05 * circumference && total > 0.99 * circumference, "kept {total} px");
    // Crossing lines stay whole.
    let line = |a: DVec2, b: DVec2| stroke((0..=40).map(|i| a.lerp(b, i as f64 / 40.0)).collect(), false);
    let cross = vec![
        line(DVec2::new(0.0, 50.0), DVec2::new(100.0, 50.0)),
        line(DVec2::new(50.0, 0.0), DVec2::new(50.0, 100.0)),
    ];
    let kept = remove_overdraw(cross.clone(), &cfg, None);
    assert_eq!(kept.len(), 2);
    assert_eq!(kept[0].points, cross[0].points);
    assert_eq!(kept[1].points, cross[1].points);
}

/// Strokes with long straight segments (a mesh's edges: two vertices 100 px apart) are judged
/// along their length, not only at their vertices: a line drawn twice keeps one copy, and a
/// hairpin that turns back along itself keeps the outward leg and the few pixels at the fold
/// (where the two legs are one pass of the pen), cutting the return leg beyond them.
#[test]
fn long_segments_are_judged_along_their_length() {
    use nib_render::overdraw::{remove_overdraw, OverdrawConfig};
    let cfg = OverdrawConfig::default();
    let (a, b) = (DVec2::new(10.0, 20.0), DVec2::new(110.0, 20.0));
    let kept = remove_overdraw(vec![stroke(vec![a, b], false), stroke(vec![a, b], false)], &cfg, None);
    assert_eq!(kept.len(), 1, "one copy of the line: {kept:?}");
    assert_eq!(kept[0].points, vec![a, b]);
    // Out and back, each leg one segment; closed, so the closing segment is the return leg.
    let kept = remove_overdraw(vec![stroke(vec![a, b], true)], &cfg, None);
    let (over, total) = overdraw(&Drawing { camera: None, strokes: kept.clone() });
    assert_eq!(over, 0.0, "{kept:?}");
    assert!(total > 100.0 && total < 100.0 + 2.0 * cfg.min_run_px.max(2.0 * cfg.within_px), "kept {total} px");
    // A cut end in a segment's middle is a new vertex on it.
    for s in &kept {
        for p in &s.points {
            assert!((p.y - 20.0).abs() < 1e-12 && p.x >= 10.0 - 1e-12 && p.x <= 110.0 + 1e-12, "{p}");
        }
    }
}

/// A contour point next to the eye's plane projects a trillion pixels off the image. Overdraw
/// removal and `nib eval`'s sampling clip such segments to the image first, so they finish at
/// once (they took 24 GB and never finished on the train seen from its tail) and measure only
/// the part in the image.
#[test]
fn segments_reaching_far_off_the_image_are_clipped() {
    use nib_render::camera::Camera;
    use nib_render::overdraw::{remove_overdraw, OverdrawConfig};
    let (a, far) = (DVec2::new(100.0, 100.0), DVec2::new(1e12, 5e11));
    let twice = vec![stroke(vec![a, far], false), stroke(vec![a, far], false)];
    let kept = remove_overdraw(twice.clone(), &OverdrawConfig::default(), Some((200, 200)));
    // The segment leaves the image, so it is not judged: both copies stay whole.
    assert_eq!(kept.len(), 2);
    assert_eq!(remove_overdraw(twice.clone(), &OverdrawConfig::default(), None).len(), 2);
    let cam = Camera { width: 200, height: 200, ..Camera::default() };
    let (over, total) = overdraw(&Drawing { camera: Some(cam), strokes: twice });
    // In the image each copy runs from (100, 100) to where it leaves at x = 200: 111.8 px.
    let inside = (100.0f64 * 100.0 + 50.0 * 50.0).sqrt();
    assert!((total - 2.0 * inside).abs() < 0.5, "{total} px in the image, expected {}", 2.0 * inside);
    assert!(over > 0.99 * total, "both copies are drawn twice in the image: {over} of {total}");
}

/// A drawing large enough to be judged on both cores (hundreds of circles, each drawn twice,
/// offset by a fraction of a pixel, over 4,096 points) comes out the same with one thread and
/// with two, and keeps one copy of each circle.
#[test]
fn removal_on_both_cores_is_the_answer_on_one() {
    use nib_render::overdraw::{remove_overdraw, OverdrawConfig};
    let mut strokes = vec![];
    for i in 0..300 {
        let c = DVec2::new(30.0 * (i % 20) as f64, 30.0 * (i / 20) as f64);
        let ring = |dx: f64| {
            (0..24).map(move |k| {
                let a = std::f64::consts::TAU * k as f64 / 24.0;
                c + DVec2::new(10.0 * a.cos() + dx, 10.0 * a.sin())
            })
        };
        strokes.push(stroke(ring(0.0).collect(), true));
        strokes.push(stroke(ring(0.2).collect(), true));
    }
    let cfg = OverdrawConfig::default();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| remove_overdraw(strokes.clone(), &cfg, None))
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one.len(), two.len());
    for (a, b) in one.iter().zip(&two) {
        assert_eq!((&a.points, &a.visible, a.closed), (&b.points, &b.visible, b.closed));
    }
    let (over, total) = overdraw(&Drawing { camera: None, strokes: two.clone() });
    assert_eq!(over, 0.0, "one copy of each circle is left");
    let one_copy = 300.0 * 24.0 * 2.0 * 10.0 * (std::f64::consts::PI / 24.0).sin();
    assert!((total - one_copy).abs() < 0.02 * one_copy, "{total} px kept, one copy of each is {one_copy}");
}
