// Igea from 13,387 oriented points (igea-13k.pwn): a partition-of-unity fit of the raw scan
// samples, drawn with traced silhouettes and curvature hatching ([F05] on an HRBF), seen from
// behind. (About 25 s: ray marching an HRBF has no Lipschitz bound, so rays take fixed steps.)
scene(#{
    model: hrbf("../../../shared/data/models/igea-13k.pwn"),
    camera: camera(#{ view: [0.3, 0.1, 1.0], fov: 30, width: 800, height: 800 }),
    lights: [light([-2, 3, 3])],
    interior: #{ measure: "light", lower: 0.35, upper: 0.9, direction: "first", length: 9, width: 0.45 },
    particles: 6000,
})
