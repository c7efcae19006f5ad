// [VB10] Table 1's hand: 2,062 samples of the closed hand, stippling and combing hatching.
scene(#{
    model: hrbf("../../../shared/data/models/hand-closed.obj", #{ samples: 2062 }),
    camera: camera(#{ view: [0.2, 0.2, 1.0], fov: 30, width: 800, height: 800 }),
    lights: [light([-2, 3, 3])],
    technique: "points",
    points: #{ stipple_levels: 3, hatch: "combing", hatch_levels: 4 },
})
