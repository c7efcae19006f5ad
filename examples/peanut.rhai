// Peanut — [F05] Table 1, 3 nodes: two point primitives in a summation blend.
// Wyvill falloff (1 - d²/R²)³ with R = 1.1; the iso-surface f = 0.5 joins the two lobes
// with a smooth waist.
let lobe = |x| point([x, 0.0, 0.0], 1.0);
let model = blend([lobe.call(-0.5), lobe.call(0.5)]);

scene(#{
    model: model,
    camera: camera(#{ eye: [0.9, 1.3, 3.2], target: [0, 0, 0], up: [0, 1, 0], fov: 35, width: 800, height: 600 }),
    lights: [light([3, 4, 5])],
    seed: 1,
    particles: 3000,
})
