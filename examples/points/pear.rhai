// The [VB10] point pipeline on a BlobTree model (the pear of [F05]): any implicit model works
// with any technique. Stippling with light tone and hidden-line attenuation, plus a local style
// sphere that hatches the neck.
let body = blend([point([0, -0.35, 0], 1.6), point([0, 0.55, 0], 1.05), segment([0, 0.6, 0], [0.05, 1.3, 0], 0.5)]);
scene(#{
    model: body,
    camera: camera(#{ view: [0.2, 0.1, 1.0], fov: 30, width: 600, height: 800 }),
    lights: [light([-4, 5, 5])],
    technique: "points",
    points: #{
        stipple_levels: 4, hatch: "principal", hatch_levels: 4, style: "stippling",
        spheres: [#{ center: [0, 0.9, 0], radius: 0.6, style: "both", decay: "exponential" }],
    },
})
