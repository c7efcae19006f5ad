//! Writers for nib drawings: SVG with one Inkscape layer per stroke class, anti-aliased PNG,
//! vector PDF, and a JSON stroke export (schema in `docs/json-schema.md`).
//!
//! Writers turn a [`Drawing`] into bytes; they never touch the file system (the CLI writes the
//! bytes to a temporary file and renames it, so nothing half-written is left on disk).
#![warn(missing_docs)]

pub mod json;
pub mod pdf;
pub mod png;
pub mod svg;

use glam::DVec2;
use nib_render::{Drawing, Stroke, StrokeClass};

/// Output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// SVG 1.1 with Inkscape layers.
    Svg,
    /// PNG raster.
    Png,
    /// PDF 1.7 vector page.
    Pdf,
    /// JSON strokes.
    Json,
}

impl Format {
    /// The format for a file extension (case-insensitive).
    pub fn from_extension(ext: &str) -> Option<Format> {
        match ext.to_ascii_lowercase().as_str() {
            "svg" => Some(Format::Svg),
            "png" => Some(Format::Png),
            "pdf" => Some(Format::Pdf),
            "json" => Some(Format::Json),
            _ => None,
        }
    }
}

/// Options shared by the writers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WriteOptions {
    /// Also draw hidden parts, dashed and grey, in their own layer (for inspection).
    pub hidden: bool,
    /// Draw strokes as centre-lines of their mean width instead of filled outlines (pen
    /// plotters, vpype).
    pub centerline: bool,
    /// Paint a white background (PNG always has one).
    pub background: bool,
    /// Draw hidden parts as light grey ink in their own layer ("ghost", [FT] Ch. 4
    /// transparency) instead of leaving them out.
    pub ghost: bool,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions { hidden: false, centerline: false, background: true, ghost: false }
    }
}

/// Errors from writers.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The drawing has no camera, so no image size.
    #[error("the drawing has no camera (no image size)")]
    NoCamera,
    /// PNG encoding failed.
    #[error("PNG encoding failed: {0}")]
    Png(String),
    /// JSON encoding failed.
    #[error("JSON encoding failed: {0}")]
    Json(#[from] serde_json::Error),
}

/// Encode a drawing in a format.
pub fn write(d: &Drawing, format: Format, opts: &WriteOptions) -> Result<Vec<u8>, WriteError> {
    if d.camera.is_none() {
        return Err(WriteError::NoCamera);
    }
    match format {
        Format::Svg => Ok(svg::to_svg(d, opts).into_bytes()),
        Format::Png => png::to_png(d, opts),
        Format::Pdf => Ok(pdf::to_pdf(d, opts)),
        Format::Json => json::to_json(d),
    }
}

/// Polylines (image space) of a stroke's runs with the given visibility.
pub fn run_polylines(s: &Stroke, visible: bool) -> Vec<Vec<DVec2>> {
    s.runs(visible)
        .into_iter()
        .map(|r| s.run_indices(r).into_iter().map(|i| s.points[i]).collect::<Vec<_>>())
        .filter(|p| p.len() >= 2)
        .collect()
}

/// Mean width of a stroke (for centre-line output).
pub fn mean_width(s: &Stroke) -> f64 {
    if s.width.is_empty() {
        1.0
    } else {
        s.width.iter().sum::<f64>() / s.width.len() as f64
    }
}

/// Classes present in a drawing, bottom to top.
pub fn classes(d: &Drawing) -> Vec<StrokeClass> {
    StrokeClass::ALL.iter().copied().filter(|c| d.of_class(*c).next().is_some()).collect()
}
