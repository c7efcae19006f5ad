// [F05] Fig. 6: the five direction styles of interior marks on one model. The gallery script
// renders it five times with --set interior='#{ direction: "...", ... }':
// contour, first, second, cross (both) and stipple (none).
let body = blend([
    point([0.0, -0.3, 0.0], 1.1),
    ellipsoid([0.0, 0.35, 0.0], [0.9, 1.3, 0.9], 0.8),
    ring([0.0, -0.2, 0.0], [0, 1, 0], 0.55, 0.45),
]);
scene(#{
    model: body,
    camera: camera(#{ eye: [1.8, 1.4, 3.6], target: [0, 0, 0], fov: 40, width: 600, height: 600 }),
    lights: [light([3, 4, 2])],
    particles: 5000,
    interior: #{ measure: "light", lower: 0.25, upper: 0.85, direction: "first", length: 12 },
    seed: 6,
})
