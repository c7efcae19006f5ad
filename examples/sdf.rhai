// Signed distance fields: a rounded box, a sphere and a torus in a smooth union.
let b = rounded_box([0, -0.25, 0], [0.7, 0.35, 0.5], 0.12);
let s = sphere([0.15, 0.35, 0.05], 0.42);
let t = torus([0, -0.25, 0], 0.95, 0.14);
let model = smooth_union([b, s, t], 0.18);

scene(#{
    model: model,
    camera: camera(#{ eye: [1.7, 1.6, 3.0], target: [0, 0, 0], fov: 38, width: 800, height: 600 }),
    seed: 6,
})
