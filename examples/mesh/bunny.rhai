// [FT] Ch. 3 on a mesh: the low-resolution Stanford bunny (3,674 triangles) from the shared test
// data. Silhouette edges with B-spline artifact filtering (the zig-zags are the high
// frequencies), ray-cast hidden lines, and per-edge strokes in the concave creases.
// `contour: "interpolated"` traces the smooth surface of the vertex normals instead: fewer
// zig-zags, but on a mesh this coarse it runs up to a few pixels inside the faceted outline.
scene(#{
    model: mesh("../../../shared/data/models/bunny-lowres.obj", #{
        filter: "bspline",
        edges: #{ concave: 6.0, depth: 0.6 },
    }),
    camera: camera(#{ view: [0.35, 0.25, 1.0], fov: 30, width: 800, height: 800 }),
    width: 2.2,
    taper: 12,
})
