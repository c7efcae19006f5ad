//! Fixtures shared by the train regression tests: a Wyvill blob, the train scene's camera, and
//! a scene around a model.
#![allow(dead_code)] // each test file uses some of them

use glam::DVec3;
use nib_field::model::*;
use nib_render::{Camera, Projection, RenderConfig, Scene};
use std::sync::Arc;

/// A Wyvill blob of strength 1.
pub fn blob(skeleton: Skeleton, radius: f64) -> Node {
    Node::Blob(BlobPrim { skeleton, radius, strength: 1.0, falloff: Falloff::Wyvill })
}

/// The train scene's camera (50° field, 1000×600) from `eye` towards `target`.
pub fn train_camera(eye: DVec3, target: DVec3) -> Camera {
    Camera {
        eye,
        target,
        up: DVec3::Y,
        projection: Projection::Perspective { fov_y_deg: 50.0 },
        width: 1000,
        height: 600,
    }
}

/// The train scene's own camera: eye and target of examples/paper/train.rhai.
pub fn train_view() -> Camera {
    train_camera(DVec3::new(-2.6, 1.9, 4.2), DVec3::new(2.8, 0.3, 0.0))
}

/// A scene of a BlobTree `root`, no lights.
pub fn scene(root: Node, camera: Camera, config: RenderConfig, seed: u64) -> Scene {
    let model = Model::new(root, Family::Blob, None);
    let nodes = model.root().count();
    Scene { model: Arc::new(model), camera, lights: vec![], config, seed, nodes }
}

/// `car(x, long)` of examples/paper/train.rhai.
pub fn car(x: f64, long: f64) -> Node {
    let seg = |a: DVec3, b: DVec3, r: f64| blob(Skeleton::Segment(a, b), r);
    let mut parts = vec![];
    for s in 0..4 {
        let y = 0.15 + s as f64 * 0.09;
        for z in [-0.18, 0.18] {
            parts.push(seg(DVec3::new(x - long, y, z), DVec3::new(x + long, y, z), 0.16));
        }
    }
    let mut cuts = vec![Node::op(Op::Blend, parts, Family::Blob)];
    for w in 0..3 {
        let wx = x - long * 0.6 + w as f64 * long * 0.6;
        for z in [0.3, -0.3] {
            let scale = DVec3::new(0.7, 0.5, 0.6);
            cuts.push(blob(Skeleton::Ellipsoid { center: DVec3::new(wx, 0.42, z), scale }, 0.16));
        }
    }
    let shell = Node::op(Op::Difference, cuts, Family::Blob);
    let mut gear = vec![];
    for wi in 0..4 {
        let wx = x - long * 0.8 + wi as f64 * long * 0.53;
        for side in [-0.24, 0.24] {
            let c = DVec3::new(wx, 0.08, side);
            let ring = blob(Skeleton::Ring { center: c, normal: DVec3::Z, radius: 0.09 }, 0.06);
            let disc = blob(Skeleton::Disc { center: c, normal: DVec3::Z, radius: 0.05 }, 0.05);
            gear.push(Node::op(Op::Union, vec![ring, disc], Family::Blob));
        }
        gear.push(seg(DVec3::new(wx, 0.08, -0.24), DVec3::new(wx, 0.08, 0.24), 0.04));
    }
    Node::op(Op::Union, vec![shell, Node::op(Op::Union, gear, Family::Blob)], Family::Blob)
}
