// CSG on BlobTree primitives: the union (max) of a blended body and a ring, with a capsule-
// shaped hole cut by difference. Unions and differences meet in creases (feature lines).
let body = blend([point([-0.4, 0, 0], 1.0), point([0.4, 0, 0], 1.0)]);
let handle = ring([0.0, 0.55, 0.0], [0, 0, 1], 0.45, 0.3);
let hole = segment([-0.35, -0.05, -2.0], [-0.35, -0.05, 2.0], 0.35);
let model = difference(union(body, handle), hole);

scene(#{
    model: model,
    camera: camera(#{ eye: [1.2, 1.0, 3.6], target: [0, 0.15, 0], fov: 40, width: 800, height: 600 }),
    seed: 4,
})
