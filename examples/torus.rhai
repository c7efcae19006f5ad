// A torus seen obliquely: an outer contour and an inner one, partly hidden by the tube.
scene(#{
    model: torus([0, 0, 0], 1.0, 0.35),
    camera: camera(#{ eye: [0, 2.2, 4.2], target: [0, 0, 0], fov: 30, width: 800, height: 600 }),
    seed: 7,
})
