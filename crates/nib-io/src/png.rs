//! PNG writer: anti-aliased fills with tiny-skia, encoded by the `png` crate at its fast
//! compression level (tiny-skia's own encoder uses the default level, ~10× slower at 2048²).

use crate::{mean_width, run_polylines, WriteError, WriteOptions};
use glam::DVec2;
use nib_render::Drawing;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Stroke, StrokeDash, Transform};

fn path(polys: &[Vec<DVec2>], close: bool) -> Option<tiny_skia::Path> {
    let mut pb = PathBuilder::new();
    for p in polys {
        for (i, q) in p.iter().enumerate() {
            if i == 0 {
                pb.move_to(q.x as f32, q.y as f32);
            } else {
                pb.line_to(q.x as f32, q.y as f32);
            }
        }
        if close {
            pb.close();
        }
    }
    pb.finish()
}

/// Rasterise to RGBA pixels (premultiplied; opaque because of the white background).
pub fn rasterize(d: &Drawing, opts: &WriteOptions) -> Result<Pixmap, WriteError> {
    let (w, h) = d.size();
    let mut pm = Pixmap::new(w.max(1), h.max(1)).ok_or(WriteError::Png(format!("cannot allocate {w}×{h}")))?;
    pm.fill(Color::WHITE);
    let mut ink = Paint::default();
    ink.set_color_rgba8(0, 0, 0, 255);
    ink.anti_alias = true;
    if opts.ghost {
        let mut light = Paint::default();
        light.set_color_rgba8(180, 180, 180, 255);
        light.anti_alias = true;
        for st in &d.strokes {
            if let Some(p) = path(&st.hidden_fills, true) {
                pm.fill_path(&p, &light, FillRule::Winding, Transform::identity(), None);
            }
        }
    }
    if opts.hidden {
        let mut grey = Paint::default();
        grey.set_color_rgba8(140, 140, 140, 255);
        grey.anti_alias = true;
        let stroke = Stroke { width: 0.6, dash: StrokeDash::new(vec![3.0, 2.0], 0.0), ..Stroke::default() };
        for st in &d.strokes {
            if let Some(p) = path(&run_polylines(st, false), false) {
                pm.stroke_path(&p, &grey, &stroke, Transform::identity(), None);
            }
        }
    }
    for st in &d.strokes {
        if opts.centerline {
            let stroke = Stroke {
                width: mean_width(st) as f32,
                line_cap: tiny_skia::LineCap::Round,
                line_join: tiny_skia::LineJoin::Round,
                ..Stroke::default()
            };
            if let Some(p) = path(&run_polylines(st, true), false) {
                pm.stroke_path(&p, &ink, &stroke, Transform::identity(), None);
            }
        } else if let Some(p) = path(&st.fills, true) {
            pm.fill_path(&p, &ink, FillRule::Winding, Transform::identity(), None);
        }
    }
    Ok(pm)
}

/// A diff image for `nib eval --diff`: the drawing with hidden lines, and marks where it
/// disagrees with the reference — missed contour (red), stray ink (blue), hidden ink (orange).
pub fn diff_png(d: &Drawing, missed: &[DVec2], stray: &[DVec2], hidden: &[DVec2]) -> Result<Vec<u8>, WriteError> {
    let mut pm = rasterize(d, &WriteOptions { hidden: true, ..WriteOptions::default() })?;
    for (pts, (r, g, b)) in [(missed, (230, 30, 30)), (stray, (30, 90, 230)), (hidden, (240, 140, 0))] {
        let mut paint = Paint::default();
        paint.set_color_rgba8(r, g, b, 255);
        paint.anti_alias = true;
        let mut pb = PathBuilder::new();
        for p in pts {
            pb.push_circle(p.x as f32, p.y as f32, 1.2);
        }
        if let Some(path) = pb.finish() {
            pm.fill_path(&path, &paint, FillRule::Winding, Transform::identity(), None);
        }
    }
    encode(&pm)
}

/// Encode as PNG bytes (8-bit RGB).
pub fn to_png(d: &Drawing, opts: &WriteOptions) -> Result<Vec<u8>, WriteError> {
    encode(&rasterize(d, opts)?)
}

fn encode(pm: &Pixmap) -> Result<Vec<u8>, WriteError> {
    let (w, h) = (pm.width(), pm.height());
    let rgb: Vec<u8> = pm.data().chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
    let mut out = Vec::new();
    {
        let mut enc = ::png::Encoder::new(&mut out, w, h);
        enc.set_color(::png::ColorType::Rgb);
        enc.set_depth(::png::BitDepth::Eight);
        enc.set_compression(::png::Compression::Fast);
        let mut wr = enc.write_header().map_err(|e| WriteError::Png(e.to_string()))?;
        wr.write_image_data(&rgb).map_err(|e| WriteError::Png(e.to_string()))?;
    }
    Ok(out)
}

/// Encode an 8-bit grayscale image (row-major, `width · height` bytes) as PNG: the output of a
/// point splatter, for point counts too large to draw as shapes.
pub fn gray_png(width: u32, height: u32, data: &[u8]) -> Result<Vec<u8>, WriteError> {
    if data.len() != width as usize * height as usize {
        return Err(WriteError::Png(format!("gray image of {width}×{height} has {} bytes", data.len())));
    }
    let mut out = Vec::new();
    {
        let mut enc = ::png::Encoder::new(&mut out, width, height);
        enc.set_color(::png::ColorType::Grayscale);
        enc.set_depth(::png::BitDepth::Eight);
        enc.set_compression(::png::Compression::Fast);
        let mut wr = enc.write_header().map_err(|e| WriteError::Png(e.to_string()))?;
        wr.write_image_data(data).map_err(|e| WriteError::Png(e.to_string()))?;
    }
    Ok(out)
}
