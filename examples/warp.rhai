// Space warps: a bar of ellipsoids twisted about its axis, then bent into an arc.
let beads = [];
for i in 0..9 {
    let z = -1.2 + i * 0.3;
    beads.push(ellipsoid([0.0, 0.0, z], [1.6, 0.55, 1.0], 0.42));
}
let bar = twist(blend(beads), 1.3);
let model = bend(rotate(bar, [0, 1, 0], 90), 0.35);

scene(#{
    model: model,
    camera: camera(#{ eye: [0.3, 1.4, 4.4], target: [0, 0.25, 0], fov: 40, width: 800, height: 600 }),
    seed: 5,
})
