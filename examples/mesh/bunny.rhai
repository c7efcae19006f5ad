// [FT] Ch. 3 on a mesh: the low-resolution Stanford bunny (3,674 triangles) from the shared test
// data. Interpolated contours (far fewer zig-zags than raw silhouette edges), B-spline artifact
// filtering, ray-cast hidden lines, and per-edge strokes in the concave creases.
scene(#{
    model: mesh("../../../shared/data/models/bunny-lowres.obj", #{
        contour: "interpolated",
        filter: "bspline",
        edges: #{ concave: 6.0, depth: 0.6 },
    }),
    camera: camera(#{ view: [0.35, 0.25, 1.0], fov: 30, width: 800, height: 800 }),
    width: 2.2,
    taper: 12,
})
