//! [`nib_render::awake`] keeps a second worker looking for work while a frame runs: it must
//! return its closure's answer (nested parallel work included) in pools of any size and from
//! outside any pool, hand a panic on instead of spinning for ever, and draw the same frames.

mod common;

use glam::DVec3;
use nib_field::model::*;
use nib_render::{awake, HiddenLines, RenderConfig, Renderer};
use rayon::prelude::*;

/// A sum over nested parallel regions (a join inside a parallel map), as a frame nests them.
fn nested_sum(n: u64) -> u64 {
    (0..n)
        .into_par_iter()
        .map(|i| {
            let (a, b) = rayon::join(|| i * i % 7, || (0..i % 50).into_par_iter().map(|j| j ^ i).sum::<u64>());
            a + b
        })
        .sum()
}

fn serial_sum(n: u64) -> u64 {
    (0..n).map(|i| i * i % 7 + (0..i % 50).map(|j| j ^ i).sum::<u64>()).sum()
}

#[test]
fn the_closures_answer_in_pools_of_any_size_and_outside_them() {
    let want = serial_sum(20_000);
    for threads in [1, 2, 3, 4] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        // One call after another, as frames follow each other: each ends its spinner.
        for _ in 0..20 {
            assert_eq!(pool.install(|| awake(|| nested_sum(20_000))), want, "{threads} threads");
        }
        // Nested: an `awake` within one runs the closure as it is.
        assert_eq!(pool.install(|| awake(|| awake(|| nested_sum(2_000)))), serial_sum(2_000));
    }
    // From a thread outside any pool (the global one runs it).
    assert_eq!(awake(|| nested_sum(20_000)), want);
}

#[test]
fn a_panic_in_the_closure_reaches_the_caller() {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        pool.install(|| {
            awake(|| {
                let _ = nested_sum(1_000);
                panic!("a frame failed");
            })
        })
    }));
    let msg = caught.expect_err("the panic was lost");
    assert_eq!(msg.downcast_ref::<&str>(), Some(&"a frame failed"));
    // The pool is free again: the spinner ended with the panic.
    assert_eq!(pool.install(|| awake(|| nested_sum(1_000))), serial_sum(1_000));
}

#[test]
fn frames_drawn_within_it_are_the_frames_drawn_without() {
    // Two spheres in a CSG union seen on a short orbit, with both hidden-line tests.
    let blob = |x: f64| common::blob(Skeleton::Point(DVec3::new(x, 0.0, 0.0)), 1.0);
    let root = Node::op(Op::Union, vec![blob(-0.45), blob(0.45)], Family::Blob);
    let cam0 = common::train_camera(DVec3::new(0.5, 1.0, 5.0), DVec3::ZERO);
    for hidden in [HiddenLines::RayCast, HiddenLines::Surfel] {
        let config = RenderConfig { hidden, ..RenderConfig::default() };
        let sc = common::scene(root.clone(), cam0, config, 3);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let (mut plain, mut kept) = (Renderer::new(sc.clone()), Renderer::new(sc));
        for f in 0..4 {
            let cam = cam0.orbit((3.0 * f as f64).to_radians());
            let (a, _) = pool.install(|| plain.frame(&cam));
            let (b, _) = pool.install(|| awake(|| kept.frame(&cam)));
            assert!(!a.strokes.is_empty(), "frame {f}: nothing drawn");
            assert_eq!(a, b, "frame {f}, {hidden:?}");
        }
    }
}
