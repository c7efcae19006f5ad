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
