// [VB10] Table 1's bunny: 256 blue-noise samples of bunny-lowres with face normals, HRBF-fitted,
// stippled with tone from the light.
scene(#{
    model: hrbf("../../../shared/data/models/bunny-lowres.obj", #{ samples: 256 }),
    camera: camera(#{ view: [0.35, 0.25, 1.0], fov: 30, width: 800, height: 800 }),
    lights: [light([-20, 30, 30])],
    technique: "points",
    points: #{ stipple_levels: 4 },
})
