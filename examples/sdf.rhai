// Signed distance fields: a rounded slab and a sphere in a smooth union, and a tilted ring
// (torus) floating around the sphere.
let slab = rounded_box([0, -0.45, 0], [0.85, 0.2, 0.6], 0.08);
let ball = sphere([0, 0.18, 0], 0.45);
let body = smooth_union([slab, ball], 0.2);
let ring = rotate(translate(torus([0, 0, 0], 0.66, 0.07), [0, 0.18, 0]), [1, 0, 0], 18);
let model = union(body, ring);

scene(#{
    model: model,
    camera: camera(#{ eye: [1.6, 1.5, 3.1], target: [0, -0.05, 0], fov: 38, width: 800, height: 600 }),
    seed: 6,
})
