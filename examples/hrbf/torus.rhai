// [VB10] Table 1's torus: an HRBF fitted to 864 oriented points (torus-864.pwn, dense exact fit),
// drawn with the [VB10] point pipeline: stippling, principal-direction hatching, hidden-line
// attenuation and light tone.
scene(#{
    model: hrbf("../../../shared/data/models/torus-864.pwn"),
    camera: camera(#{ view: [1.0, 0.35, 0.5], fov: 30, width: 800, height: 600 }),
    lights: [light([-3, 5, 4])],
    technique: "points",
    points: #{ stipple_levels: 3, hatch: "principal", hatch_levels: 4, lambda: 1.0 },
})
