// [F05] Fig. 9: light from above (this file) versus light from below
// (--set lights='[light([0.5, -5, 2])]'): the lighting measure (Eq. 20) moves the hatching.
let body = blend([point([0, -0.2, 0], 1.1), point([0, 0.55, 0], 0.85), segment([0, 0.8, 0], [0, 1.2, 0], 0.3)]);
scene(#{
    model: body,
    camera: camera(#{ eye: [1.2, 0.6, 3.8], target: [0, 0.2, 0], fov: 40, width: 500, height: 600 }),
    lights: [light([0.5, 5, 2])],
    particles: 6000,
    interior: #{ measure: "light", lower: 0.3, upper: 0.9, direction: "cross", length: 10, width: 0.5 },
    seed: 9,
})
