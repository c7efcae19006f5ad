// Stippling: the peanut with dots where it is dark under a light from above.
let lobe = |x| point([x, 0.0, 0.0], 1.0);
scene(#{
    model: blend([lobe.call(-0.5), lobe.call(0.5)]),
    camera: camera(#{ eye: [0.9, 1.3, 3.2], target: [0, 0, 0], fov: 35, width: 800, height: 600 }),
    lights: [light([0.5, 5, 1])],
    particles: 12000,
    interior: #{ measure: "light", lower: 0.2, upper: 0.95, direction: "stipple", width: 1.6 },
    seed: 1,
})
