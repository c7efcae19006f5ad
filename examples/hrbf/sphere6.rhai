// [VB10] Table 1's sphere: an HRBF through the six axis points with outward normals, stippled.
scene(#{
    model: hrbf("sphere6.xyz"),
    camera: camera(#{ view: [0.3, 0.4, 1.0], fov: 30, width: 600, height: 600 }),
    lights: [light([-3, 5, 4])],
    technique: "points",
    points: #{ stipple_levels: 4, seeds: "grid", grid: 8 },
})
