//! SVG 1.1 writer: one Inkscape layer (`inkscape:groupmode="layer"`) per stroke class, plus a
//! `hidden` layer when hidden parts are requested. Coordinates are pixels (the `viewBox`).

use crate::{classes, mean_width, run_polylines, WriteOptions};
use glam::DVec2;
use nib_render::Drawing;
use std::fmt::Write;

fn num(out: &mut String, v: f64) {
    // Two decimals are 1/100 px: far below what a pen or screen resolves, and compact.
    let r = (v * 100.0).round() / 100.0;
    let _ = write!(out, "{}", if r == 0.0 { 0.0 } else { r });
}

fn path_data(out: &mut String, polys: &[Vec<DVec2>], close: bool) {
    for p in polys {
        for (i, q) in p.iter().enumerate() {
            out.push(if i == 0 { 'M' } else { 'L' });
            num(out, q.x);
            out.push(',');
            num(out, q.y);
        }
        if close {
            out.push('Z');
        }
    }
}

/// Encode as SVG text.
pub fn to_svg(d: &Drawing, opts: &WriteOptions) -> String {
    let (w, h) = d.size();
    let mut s = String::with_capacity(1 << 16);
    let _ = writeln!(s, r##"<?xml version="1.0" encoding="UTF-8" standalone="no"?>"##);
    let _ = writeln!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape" version="1.1" width="{w}" height="{h}" viewBox="0 0 {w} {h}">"##
    );
    let _ = writeln!(s, "<title>nib drawing</title>");
    if opts.background {
        let _ = writeln!(s, r##"<rect id="background" x="0" y="0" width="{w}" height="{h}" fill="#ffffff"/>"##);
    }
    if opts.ghost {
        let _ = writeln!(
            s,
            r##"<g inkscape:groupmode="layer" inkscape:label="ghost" id="layer-ghost" fill="#b4b4b4" fill-rule="nonzero" stroke="none">"##
        );
        for st in d.strokes.iter().filter(|st| !st.hidden_fills.is_empty()) {
            s.push_str(r#"<path d=""#);
            path_data(&mut s, &st.hidden_fills, true);
            s.push_str("\"/>\n");
        }
        s.push_str("</g>\n");
    }
    if opts.hidden {
        let _ = writeln!(
            s,
            r##"<g inkscape:groupmode="layer" inkscape:label="hidden" id="layer-hidden" fill="none" stroke="#8c8c8c" stroke-width="0.6" stroke-dasharray="3,2">"##
        );
        for st in &d.strokes {
            let polys = run_polylines(st, false);
            if polys.is_empty() {
                continue;
            }
            s.push_str(r#"<path d=""#);
            path_data(&mut s, &polys, false);
            s.push_str("\"/>\n");
        }
        s.push_str("</g>\n");
    }
    for c in classes(d) {
        let name = c.name();
        if opts.centerline {
            let _ = writeln!(
                s,
                r##"<g inkscape:groupmode="layer" inkscape:label="{name}" id="layer-{name}" fill="none" stroke="#000000" stroke-linecap="round" stroke-linejoin="round">"##
            );
        } else {
            let _ = writeln!(
                s,
                r##"<g inkscape:groupmode="layer" inkscape:label="{name}" id="layer-{name}" fill="#000000" fill-rule="nonzero" stroke="none">"##
            );
        }
        for st in d.of_class(c) {
            if opts.centerline {
                let polys = run_polylines(st, true);
                if polys.is_empty() {
                    continue;
                }
                s.push_str(r#"<path stroke-width=""#);
                num(&mut s, mean_width(st));
                s.push_str(r#"" d=""#);
                path_data(&mut s, &polys, false);
                s.push_str("\"/>\n");
            } else if !st.fills.is_empty() {
                s.push_str(r#"<path d=""#);
                path_data(&mut s, &st.fills, true);
                s.push_str("\"/>\n");
            }
        }
        s.push_str("</g>\n");
    }
    s.push_str("</svg>\n");
    s
}
