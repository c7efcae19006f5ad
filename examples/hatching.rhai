// Hatching ([F05] §7): the pear of pear.rhai with curved marks along the first principal
// direction, placed where the light from the upper right leaves the surface dark.
let body   = point([0.0, -0.35, 0.0], 1.05);
let belly  = ellipsoid([0.05, -0.15, 0.0], [1.0, 0.8, 1.0], 0.95);
let waist  = point([0.0, 0.35, 0.0], 0.75);
let neck   = segment([0.0, 0.3, 0.0], [0.02, 0.75, 0.0], 0.5);
let top    = point([0.02, 0.8, 0.0], 0.45);
let stem   = segment([0.02, 0.85, 0.0], [0.12, 1.25, 0.02], 0.12, #{ strength: 1.4 });
let dimple = point([0.0, -0.95, 0.0], 0.35, #{ strength: -0.6 });

scene(#{
    model: blend([body, belly, waist, neck, top, stem, dimple]),
    camera: camera(#{ eye: [1.6, 1.0, 3.8], target: [0, 0.15, 0], fov: 38, width: 600, height: 800 }),
    lights: [light([3, 4, 3])],
    particles: 6000,
    interior: #{ measure: "light", lower: 0.35, upper: 0.9, direction: "first", length: 14, curved: true, width: 0.6 },
    seed: 2,
})
