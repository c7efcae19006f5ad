// [VB10] Table 1's elephant: 2,048 samples (partition-of-unity fit), combing-direction hatching.
scene(#{
    model: hrbf("../../../shared/data/models/elephant.obj", #{ samples: 2048 }),
    camera: camera(#{ view: [0.8, 0.2, 1.0], fov: 30, width: 800, height: 800 }),
    lights: [light([-200, 300, 300])],
    technique: "points",
    points: #{ stipple_levels: 2, hatch: "combing", hatch_levels: 5 },
})
