// The medical model: a skull (10,312 triangles) with its contours and valley strokes, serrated.
scene(#{
    model: mesh("../../../shared/data/models/skull-lowres.obj", #{
        edges: #{ concave: 4.0, depth: 0.8 },
    }),
    camera: camera(#{ view: [0.6, 0.1, 1.0], up: [0, 1, 0], fov: 30, width: 800, height: 800 }),
    width: 2.0,
    ink: "serrated_filled",
})
