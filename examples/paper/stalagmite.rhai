// Stalagmite — [F05] Table 1: 13,344 blended primitives (13,345 nodes with the blend).
// 139 rings of 96 small point primitives on a knobbly, tapering column; every point sees only
// the ~25 primitives near it, which the blend's BVH finds.
let levels = 139;
let per = 96;
let kids = [];
for k in 0..levels {
    let v = k / (levels - 1).to_float();
    let y = -1.5 + 3.0 * v;
    let r0 = 0.42 * (1.0 - 0.75 * v) + 0.04;
    for j in 0..per {
        let a = 6.283185307 * j / per.to_float() + 0.37 * k;
        let knob = 1.0 + 0.16 * (5.0 * a + 4.0 * y).sin() + 0.06 * (13.0 * a - 9.0 * y).sin();
        let r = r0 * knob;
        kids.push(point([r * a.cos(), y, r * a.sin()], 0.075, #{ strength: 0.11 }));
    }
}
scene(#{
    model: blend(kids),
    camera: camera(#{ eye: [0.6, 0.9, 6.5], target: [0, 0, 0], fov: 35, width: 600, height: 800 }),
    lights: [light([3, 4, 5])],
    seed: 13,
    // Orbit frames end their walks on hidden contour stretches far from visible ink
    // (docs/scene-format.md): its fold contours are long and mostly hidden.
    prune_hidden_px: 24,
})
