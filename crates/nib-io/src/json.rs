//! JSON stroke export: every stroke with class, 2D and 3D points, per-vertex width and
//! visibility, plus the camera, so other tools (Python, vpype, a browser) can re-project or
//! restyle it. The schema is documented in `docs/json-schema.md`; `format` and `version` let
//! readers check what they got.

use crate::WriteError;
use nib_render::Drawing;
use serde::Serialize;

/// Format name written into every file.
pub const FORMAT: &str = "nib-drawing";
/// Schema version.
pub const VERSION: u32 = 1;

#[derive(Serialize)]
struct Doc<'a> {
    format: &'static str,
    version: u32,
    width: u32,
    height: u32,
    #[serde(flatten)]
    drawing: &'a Drawing,
}

/// Encode as pretty-printed JSON.
pub fn to_json(d: &Drawing) -> Result<Vec<u8>, WriteError> {
    let (width, height) = d.size();
    let doc = Doc { format: FORMAT, version: VERSION, width, height, drawing: d };
    let mut v = serde_json::to_vec(&doc)?;
    v.push(b'\n');
    Ok(v)
}

/// Decode a JSON drawing (for `nib eval`). Checks the format name and version.
pub fn from_json(bytes: &[u8]) -> Result<Drawing, String> {
    let v: serde_json::Value =
        serde_json::from_slice(bytes).map_err(|e| format!("line {}, column {}: {e}", e.line(), e.column()))?;
    match v.get("format").and_then(|f| f.as_str()) {
        Some(FORMAT) => {}
        other => return Err(format!("field `format`: expected \"{FORMAT}\", found {other:?}")),
    }
    match v.get("version").and_then(|f| f.as_u64()) {
        Some(1) => {}
        other => return Err(format!("field `version`: expected 1, found {other:?}")),
    }
    serde_json::from_value(v).map_err(|e| format!("{e}"))
}
