//! One loop for every technique: a [`Job`] turns a loaded scene into frames, whatever pipeline
//! draws it (traced strokes on implicit surfaces, render points, or a mesh).

use nib_points::{GrayImage, PointSet, PointsConfig};
use nib_render::{Camera, Drawing, Renderer};
use nib_scene::{Document, MeshScene};
use serde_json::{json, Value};
use std::time::Instant;

/// A scene ready to draw frames.
pub enum Job {
    /// [F05] strokes; particles persist between frames (boxed: the renderer's state is by far
    /// the largest variant).
    Strokes(Box<Renderer>),
    /// [VB10] points, generated once per model.
    Points {
        /// The render points.
        set: Box<PointSet>,
        /// Their settings.
        config: PointsConfig,
        /// Seconds to generate them.
        generate_seconds: f64,
    },
    /// [FT] meshes.
    Mesh(MeshScene),
}

/// One frame.
pub struct FrameOut {
    /// What the vector writers draw.
    pub drawing: Drawing,
    /// Per-frame counts and times for `--stats`.
    pub stats: Value,
    /// A splatted image for PNG output of point scenes (drawn as shapes otherwise).
    pub raster: Option<GrayImage>,
}

impl Job {
    /// Prepare a loaded scene: the camera it starts from, its node count and seed for reports.
    pub fn new(doc: Document) -> Result<(Job, Camera, usize, u64), String> {
        Ok(match doc {
            Document::Strokes(scene) => {
                let (cam, nodes, seed) = (scene.camera, scene.nodes, scene.seed);
                (Job::Strokes(Box::new(Renderer::new(scene))), cam, nodes, seed)
            }
            Document::Points(ps) => {
                let t = Instant::now();
                let set = PointSet::generate(&*ps.scene.model, &ps.config).map_err(|e| e.to_string())?;
                let job =
                    Job::Points { set: Box::new(set), config: ps.config, generate_seconds: t.elapsed().as_secs_f64() };
                (job, ps.scene.camera, ps.scene.nodes, ps.scene.seed)
            }
            Document::Mesh(ms) => {
                let (cam, seed, n) = (ms.camera, ms.seed, ms.model.mesh.triangles.len());
                (Job::Mesh(ms), cam, n, seed)
            }
        })
    }

    /// Set the seed of every random choice (before the first frame).
    pub fn set_seed(&mut self, seed: u64) {
        if let Job::Strokes(r) = self {
            let mut sc = r.scene().clone();
            sc.seed = seed;
            **r = Renderer::new(sc);
        }
    }

    /// Trace every hidden contour in full on every frame (for drawings that show hidden lines):
    /// a scene's `prune_hidden_px` ends orbit frames' walks in hidden territory.
    pub fn trace_hidden_in_full(&mut self) {
        if let Job::Strokes(r) = self {
            if r.scene().config.silhouette.prune_hidden_px > 0.0 {
                let mut sc = r.scene().clone();
                sc.config.silhouette.prune_hidden_px = 0.0;
                **r = Renderer::new(sc);
            }
        }
    }

    /// Draw one view, with the pool's other worker kept awake for it ([`nib_render::awake`]:
    /// the CLI draws one view at a time).
    pub fn frame(&mut self, cam: &Camera, raster: bool) -> FrameOut {
        nib_render::awake(|| self.frame_in_pool(cam, raster))
    }

    fn frame_in_pool(&mut self, cam: &Camera, raster: bool) -> FrameOut {
        match self {
            Job::Strokes(r) => {
                let (drawing, st) = r.frame(cam);
                FrameOut { drawing, stats: serde_json::to_value(st).unwrap_or(Value::Null), raster: None }
            }
            Job::Points { set, config, generate_seconds } => {
                let t = Instant::now();
                let img = set.shade(cam, &config.shade);
                let shade_s = t.elapsed().as_secs_f64();
                let t = Instant::now();
                let raster = raster.then(|| nib_points::splat::splat(&img));
                let splat_s = t.elapsed().as_secs_f64();
                let drawing = img.to_drawing(cam, Some(&set.input));
                let s = set.stats(Some(&img));
                let stats = json!({
                    "technique": "points",
                    "seconds": { "generate": *generate_seconds, "shade": shade_s, "splat": splat_s },
                    "seeds": s.seeds, "seed_failures": s.seed_failures, "points": s.points,
                    "stipple": s.stipple, "hatch": s.hatch, "refine_failures": s.refine_failures, "rho0": s.rho0,
                    "front": s.view.front, "back": s.view.back, "silhouette": s.view.silhouette,
                    "inked": s.view.inked, "offscreen": s.view.offscreen,
                });
                *generate_seconds = 0.0;
                FrameOut { drawing, stats, raster }
            }
            Job::Mesh(ms) => {
                let (drawing, st) = nib_mesh::render(&ms.model, cam, &ms.config);
                let stats = json!({
                    "technique": "mesh",
                    "preprocess_seconds": ms.preprocess_seconds,
                    "seconds": {
                        "classify": st.seconds.classify, "chain": st.seconds.chain,
                        "visibility": st.seconds.visibility, "filter": st.seconds.filter,
                        "interior": st.seconds.interior, "stylize": st.seconds.stylize, "total": st.seconds.total,
                    },
                    "front_faces": st.front_faces, "silhouette_segments": st.silhouette_segments,
                    "boundary_edges": st.boundary_edges, "crease_edges": st.crease_edges, "chains": st.chains,
                    "closed_chains": st.closed_chains, "gaps_joined": st.gaps_joined,
                    "visibility_queries": st.visibility_queries, "interior_strokes": st.interior_strokes,
                    "points": st.points, "visible_fraction": st.visible_fraction,
                });
                FrameOut { drawing, stats, raster: None }
            }
        }
    }
}
