//! PDF writer: one vector page, 0.75 pt per pixel (96 dpi), filled ink paths with the non-zero
//! rule; hidden parts dashed grey when requested. Written with `pdf-writer`, a small,
//! dependency-light crate (svg2pdf would pull in usvg and a font stack for the same result).

use crate::{classes, mean_width, run_polylines, WriteOptions};
use glam::DVec2;
use nib_render::Drawing;
use pdf_writer::{Content, Finish, Name, Pdf, Rect, Ref, TextStr};

const PT_PER_PX: f64 = 0.75;

fn poly(c: &mut Content, polys: &[Vec<DVec2>], h: f64, close: bool) {
    for p in polys {
        for (i, q) in p.iter().enumerate() {
            let (x, y) = ((q.x * PT_PER_PX) as f32, ((h - q.y) * PT_PER_PX) as f32);
            if i == 0 {
                c.move_to(x, y);
            } else {
                c.line_to(x, y);
            }
        }
        if close {
            c.close_path();
        }
    }
}

/// Encode as PDF bytes.
pub fn to_pdf(d: &Drawing, opts: &WriteOptions) -> Vec<u8> {
    let (w, h) = d.size();
    let (wf, hf) = (w as f64, h as f64);
    let mut pdf = Pdf::new();
    let (catalog, tree, page, content, info) = (Ref::new(1), Ref::new(2), Ref::new(3), Ref::new(4), Ref::new(5));
    pdf.catalog(catalog).pages(tree);
    pdf.pages(tree).kids([page]).count(1);
    let mut pg = pdf.page(page);
    pg.media_box(Rect::new(0.0, 0.0, (wf * PT_PER_PX) as f32, (hf * PT_PER_PX) as f32));
    pg.parent(tree);
    pg.contents(content);
    pg.finish();
    pdf.document_info(info).producer(TextStr("nib")).title(TextStr("nib drawing"));
    let mut c = Content::new();
    if opts.background {
        c.set_fill_rgb(1.0, 1.0, 1.0);
        c.rect(0.0, 0.0, (wf * PT_PER_PX) as f32, (hf * PT_PER_PX) as f32);
        c.fill_nonzero();
    }
    if opts.ghost {
        c.set_fill_rgb(0.7, 0.7, 0.7);
        for st in d.strokes.iter().filter(|st| !st.hidden_fills.is_empty()) {
            poly(&mut c, &st.hidden_fills, hf, true);
            c.fill_nonzero();
        }
    }
    if opts.hidden {
        c.save_state();
        c.set_stroke_rgb(0.55, 0.55, 0.55);
        c.set_line_width((0.6 * PT_PER_PX) as f32);
        c.set_dash_pattern([3.0 * PT_PER_PX as f32, 2.0 * PT_PER_PX as f32], 0.0);
        for st in &d.strokes {
            let p = run_polylines(st, false);
            if !p.is_empty() {
                poly(&mut c, &p, hf, false);
                c.stroke();
            }
        }
        c.restore_state();
    }
    c.set_fill_rgb(0.0, 0.0, 0.0);
    c.set_stroke_rgb(0.0, 0.0, 0.0);
    c.set_line_cap(pdf_writer::types::LineCapStyle::RoundCap);
    c.set_line_join(pdf_writer::types::LineJoinStyle::RoundJoin);
    for cl in classes(d) {
        // Marked content names the class, as the SVG layers do.
        c.begin_marked_content(Name(cl.name().as_bytes()));
        for st in d.of_class(cl) {
            if opts.centerline {
                let p = run_polylines(st, true);
                if !p.is_empty() {
                    c.set_line_width((mean_width(st) * PT_PER_PX) as f32);
                    poly(&mut c, &p, hf, false);
                    c.stroke();
                }
            } else if !st.fills.is_empty() {
                poly(&mut c, &st.fills, hf, true);
                c.fill_nonzero();
            }
        }
        c.end_marked_content();
    }
    pdf.stream(content, &c.finish());
    pdf.finish()
}
