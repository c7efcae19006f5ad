//! Known answer for two creases a few pixels apart: the wheels of the [F05] Table 1 train's 14
//! cars (BlobTree rings unioned with discs that enter their tubes, on axles), ~20 px across, in
//! the view of the train's 6-frame orbit at frame 1 (60°), with the train's particle density.
//! A start pair on one crease of a wheel was taken for another crease a few pixels from it (the
//! pair's midpoint lay within the two-step reach of that line), so the wheel's inner circle was
//! never traced: the whole train scored 98.3 % recall in that frame.

mod common;

use common::car;
use glam::{DVec2, DVec3};
use nib_field::model::*;
use nib_render::raycast::MarchConfig;
use nib_render::{reference, RenderConfig, Renderer};

#[test]
fn regression_a_wheel_crease_beside_another_crease_is_traced() {
    let camera =
        common::train_camera(DVec3::new(3.7373066958946413, 1.9, 6.7765371804359695), DVec3::new(2.8, 0.3, 0.0));
    let mut config = RenderConfig::default();
    config.particles.count = 2800;
    let cars = (0..14).map(|c| car(0.8 + c as f64 * 1.25, 0.55)).collect();
    let sc = common::scene(Node::op(Op::Union, cars, Family::Blob), camera, config, 14);
    let (cam, model) = (sc.camera, sc.model.clone());
    let (d, st) = Renderer::new(sc).frame(&cam);
    let s = nib_field::Surface::new(&*model);
    let r = reference::reference(&s, &cam, &MarchConfig::for_bounds(&s.bounds()), 2);
    let e = reference::evaluate(&r, &d, 1.0);
    let all = 1.0 - e.missed.len() as f64 / r.contours.len() as f64;
    // Every front wheel of every car that is in the image.
    let mut worst = (1.0, DVec2::ZERO);
    for c in 0..14 {
        let x = 0.8 + c as f64 * 1.25;
        for wi in 0..4 {
            let wx = x - 0.55 * 0.8 + wi as f64 * 0.55 * 0.53;
            let centre = cam.project(DVec3::new(wx, 0.08, 0.24)).px;
            let near = |p: &&DVec2| (**p - centre).length() < 12.0;
            let refs = r.contours.iter().filter(near).count();
            if refs < 100 {
                continue;
            }
            let missed = e.missed.iter().filter(near).count();
            let recall = 1.0 - missed as f64 / refs as f64;
            if recall < worst.0 {
                worst = (recall, centre);
            }
        }
    }
    // Before the segment test the worst wheel scored 66 % (its inner circle missed) and the
    // scene 98.3 %; now 95 % and 99.1 %.
    assert!(worst.0 >= 0.9, "a wheel at {} has {:.1} % recall; {:?}", worst.1, 100.0 * worst.0, st.features);
    assert!(all >= 0.99, "recall {:.2} %", 100.0 * all);
}
