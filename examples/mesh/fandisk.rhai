// A CAD part with sharp creases ([FT] §3.1: creases as their own class, by dihedral angle).
scene(#{
    model: mesh("../../../shared/data/models/fandisk.obj", #{ crease: 40, filter: "chaikin" }),
    camera: camera(#{ view: [0.8, 0.5, 1.0], fov: 30, width: 800, height: 800 }),
    width: 2.0,
})
