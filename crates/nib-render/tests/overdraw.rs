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
    // Also open and split in two at a shared point: only ink within half a pixel of the joint.
    let c = circle(158, 1.0);
    let (a, b) = (c[..80].to_vec(), c[79..].iter().chain(&c[..1]).copied().collect());
    let f = fraction(vec![stroke(a, false), stroke(b, false)]);
    let joint = 2.0 * 2.0 * 0.5 / (std::f64::consts::TAU * 50.0);
    assert!(f <= joint * 1.01, "split circle: {f}");
}

#[test]
fn a_circle_drawn_twice_is_all_overdraw() {
    let f = fraction(vec![stroke(circle(157, 1.0), true), stroke(circle(157, 1.0), true)]);
    assert!(f > 0.999, "two strokes: {f}");
    // One closed stroke going round twice.
    let f = fraction(vec![stroke(circle(314, 2.0), true)]);
    assert!(f > 0.999, "one stroke, two turns: {f}");
}
