// The same HRBF torus drawn with the [F05] traced-stroke pipeline: every implicit model works
// with every technique through the Field trait.
scene(#{
    model: hrbf("../../../shared/data/models/torus-864.pwn"),
    camera: camera(#{ view: [1.0, 0.35, 0.5], fov: 30, width: 800, height: 600 }),
    lights: [light([-3, 5, 4])],
    interior: #{ measure: "light", lower: 0.3, upper: 0.9, direction: "first", length: 10, width: 0.5 },
    particles: 5000,
})
