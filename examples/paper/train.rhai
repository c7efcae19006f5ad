// Train — [F05] Table 1: 723 nodes, CSG-heavy: a locomotive and 14 cars, each a blended body
// with windows cut by difference, wheels as unions of rings and discs.
fn car(x, long) {
    let h = 0.28;
    let parts = [];
    for s in 0..4 {
        let y = 0.15 + s * 0.09;
        parts.push(segment([x - long, y, -0.18], [x + long, y, -0.18], 0.16));
        parts.push(segment([x - long, y, 0.18], [x + long, y, 0.18], 0.16));
    }
    let body = blend(parts);
    let cuts = [body];
    for w in 0..3 {
        let wx = x - long * 0.6 + w * long * 0.6;
        cuts.push(ellipsoid([wx, 0.42, 0.3], [0.7, 0.5, 0.6], 0.16));
        cuts.push(ellipsoid([wx, 0.42, -0.3], [0.7, 0.5, 0.6], 0.16));
    }
    let shell = difference(cuts);
    let gear = [];
    for wi in 0..4 {
        let wx = x - long * 0.8 + wi * long * 0.53;
        for side in [-0.24, 0.24] {
            gear.push(union(ring([wx, 0.08, side], [0, 0, 1], 0.09, 0.06), disc([wx, 0.08, side], [0, 0, 1], 0.05, 0.05)));
        }
        gear.push(segment([wx, 0.08, -0.24], [wx, 0.08, 0.24], 0.04));
    }
    union([shell, union(gear)])
}
let cars = [];
// Locomotive: boiler, cab and chimney.
let boiler = segment([-0.9, 0.4, 0], [-0.2, 0.4, 0], 0.42);
let cab = ellipsoid([0.0, 0.5, 0], [0.8, 1.3, 1.0], 0.42);
let chimney = segment([-0.75, 0.5, 0], [-0.75, 0.95, 0], 0.16);
// Steam dome, sand dome and headlamp blended onto the boiler; buffers at the front.
let dome = segment([-0.55, 0.55, 0], [-0.55, 0.64, 0], 0.16);
let sand = ellipsoid([-0.32, 0.58, 0], [1.0, 0.7, 1.0], 0.18);
let lamp = union(disc([-1.0, 0.62, 0], [1, 0, 0], 0.06, 0.04), point([-1.02, 0.62, 0], 0.08));
let buffers = segment([-1.1, 0.2, -0.22], [-1.1, 0.2, 0.22], 0.05);
// Two large driving wheels a side with hubs, their axles, and a coupling rod a side.
let drivers = [];
for wx in [-0.75, -0.4] {
    for side in [-0.3, 0.3] {
        drivers.push(union(ring([wx, 0.16, side], [0, 0, 1], 0.15, 0.08), disc([wx, 0.16, side], [0, 0, 1], 0.12, 0.05)));
        drivers.push(point([wx, 0.16, side * 1.12], 0.07));
    }
    drivers.push(segment([wx, 0.16, -0.3], [wx, 0.16, 0.3], 0.04));
}
for side in [-0.36, 0.36] {
    drivers.push(segment([-0.75, 0.2, side], [-0.4, 0.2, side], 0.05));
}
let loco = union([blend([boiler, cab, dome, sand]), chimney, lamp, buffers, union(drivers), car(-0.45, 0.5)]);
cars.push(loco);
for c in 0..14 {
    cars.push(car(0.8 + c * 1.25, 0.55));
}
let model = union(cars);
scene(#{
    model: model,
    camera: camera(#{ eye: [-2.6, 1.9, 4.2], target: [2.8, 0.3, 0], fov: 50, width: 1000, height: 600 }),
    lights: [light([0, 8, 6])],
    seed: 15,
    // The far cars' wheels are a few pixels across: a 2 px completeness scan finds contours the
    // default 4 px grid steps over (nib eval: 98.5 % recall against 97.5 %). It costs the orbit
    // frames little time: the scan runs on the other core beside the silhouette walks, which are the
    // frame's longest path (2026-12-25, medians of 32 bench frames: at 4 px the scan took 5 ms
    // instead of 23, and the silhouette stage 50 ms against 55, within the runs' spread).
    fallback_px: 2,
})
