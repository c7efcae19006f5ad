// Seashell — [F05] Table 1: ≈1,497 nodes. A murex-like shell: a conical logarithmic spiral of
// 1,100 growing point primitives, with 396 spikes (segments) along it, in one blend.
let n = 1100;
let spikes = 396;
let kids = [];
let spiral = |u| {
    let a = 18.0 * u;                       // three turns
    let g = (1.4 * u).exp() - 0.85;         // growth
    let r = 0.55 * g;
    [r * a.cos(), 1.2 - 2.2 * u + 0.25 * g, r * a.sin()]
};
for i in 0..n {
    let u = i / n.to_float();
    let g = (1.4 * u).exp() - 0.85;
    let p = spiral.call(u);
    let q = spiral.call((i + 1) / n.to_float());
    let ds = ((q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 + (q[2] - p[2]) ** 2).sqrt();
    let big_r = 0.3 * g + 0.05;
    // Overlapping points along a curve sum to ≈ 0.914·R/ds·strength on the axis: scale the
    // strength so the tube's field peaks near 1.1 and the surface is a tube, not a blob.
    kids.push(point(p, big_r, #{ strength: 1.1 * ds / (0.914 * big_r) }));
}
for k in 0..spikes {
    let u = (k + 0.5) / spikes.to_float();
    let a = 18.0 * u;
    let g = (1.4 * u).exp() - 0.85;
    let r = 0.55 * g;
    let c = [r * a.cos(), 1.2 - 2.2 * u + 0.25 * g, r * a.sin()];
    let out = 0.32 * g + 0.1;
    let tip = [c[0] + out * a.cos(), c[1] + 0.35 * out * (7.0 * a).sin(), c[2] + out * a.sin()];
    kids.push(segment(c, tip, 0.05 + 0.04 * g, #{ strength: 1.2 }));
}
let model = blend(kids);
scene(#{
    model: model,
    camera: camera(#{ eye: [4.0, 4.5, 9.0], target: [0, 0.2, 0], fov: 32, width: 800, height: 800 }),
    lights: [light([3, 5, 4])],
    seed: 14,
    // Orbit frames end their walks on hidden contour stretches far from visible ink
    // (docs/scene-format.md): 0.6 of its traced contour is hidden.
    prune_hidden_px: 24,
})
