// [VB10] Table 1's David, played by Max Planck: 4,096 samples (partition-of-unity fit),
// ~520K stipple points from a 13-cell grid of seeds, principal-direction hatching.
scene(#{
    model: hrbf("../../../shared/data/models/max-planck-decimated.obj", #{ samples: 4096 }),
    camera: camera(#{ view: [0.35, 0.1, -1.0], up: [0, 1, 0], fov: 30, width: 1024, height: 1024 }),
    lights: [light([-300, 300, -500])],
    technique: "points",
    points: #{ seeds: "grid", grid: 13, stipple_levels: 4, lambda: 1.0 },
})
