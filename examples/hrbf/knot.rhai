// [VB10] Table 1's knot: 1,440 blue-noise samples of the torus knot, principal-direction hatching.
scene(#{
    model: hrbf("../../../shared/data/models/torus-knot.obj", #{ samples: 1440 }),
    camera: camera(#{ view: [0.2, 0.3, 1.0], fov: 30, width: 800, height: 800 }),
    lights: [light([-200, 300, 300])],
    technique: "points",
    points: #{ stipple_levels: 3, hatch: "principal", hatch_levels: 4 },
})
