// Goblet — [F05] Table 1, 7 nodes: a blended foot and stem, united with a cup hollowed out
// by CSG difference. The rim is a CSG junction (a feature line).
let foot = disc([0, -1.0, 0], [0, 1, 0], 0.55, 0.22);
let stem = segment([0, -1.0, 0], [0, 0.05, 0], 0.22);
let base = blend([foot, stem]);
let cup_outer = ellipsoid([0, 0.55, 0], [1.0, 1.15, 1.0], 0.75);
let cup_inner = ellipsoid([0, 0.75, 0], [1.0, 1.15, 1.0], 0.68);
let cup = difference(cup_outer, cup_inner);

scene(#{
    model: union(base, cup),
    camera: camera(#{ eye: [0.4, 2.0, 4.2], target: [0, 0.0, 0], fov: 36, width: 600, height: 800 }),
    lights: [light([3, 5, 4])],
    seed: 3,
})
