// [F05] Fig. 5: the same model and light with two threshold settings of the ε blend (Eq. 22).
// Rendered with the defaults below (lower 0.2, upper 0.6: many marks) and with
// --set interior='#{ lower: 0.5, upper: 0.95, direction: "contour", length: 12 }' (few marks).
let model = blend([point([-0.5, 0, 0], 1.0), point([0.5, 0, 0], 1.0), point([0, 0.55, 0], 0.8)]);
scene(#{
    model: model,
    camera: camera(#{ eye: [0.8, 1.2, 3.4], target: [0, 0.1, 0], fov: 38, width: 600, height: 500 }),
    lights: [light([3, 4, 4])],
    particles: 6000,
    interior: #{ lower: 0.2, upper: 0.6, direction: "contour", length: 12 },
    seed: 5,
})
