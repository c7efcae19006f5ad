//! `points: #{ ... }`: the settings of the [VB10] point pipeline (seeds, refinement, shading,
//! local style spheres and seed edits), used when `technique: "points"`.

use crate::{bool_of, check_keys, err, int, num, positive, string, vec3, R};
use glam::DVec2;
use nib_points::{
    Decay, DepthRange, DirectionField, LocalStyle, PointsConfig, Rho0, SeedEdit, SeedSource, Style, ZoomScaling,
};
use rhai::{Array, Dynamic, Map};

const POINTS_KEYS: &[&str] = &[
    "seeds",
    "grid",
    "jitter",
    "stipple_levels",
    "hatch",
    "hatch_levels",
    "rho",
    "delta",
    "lambda",
    "light",
    "light_exponent",
    "depth",
    "zoom",
    "style",
    "spheres",
    "edits",
    "dot",
    "silhouette_dot",
    "enhance",
    "halo",
];

/// Where the seeds come from, before the model's samples are known.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Seeds {
    /// The samples of an HRBF, or the grid for other models.
    #[default]
    Auto,
    /// The jittered grid.
    Grid,
    /// The HRBF's samples (an error for other models).
    Samples,
}

fn style(v: &Dynamic, what: &str) -> R<Style> {
    Ok(match string(v, what)?.as_str() {
        "silhouettes" => Style::Silhouettes,
        "stippling" => Style::Stippling,
        "first" => Style::FirstDirection,
        "second" => Style::SecondDirection,
        "both" => Style::BothDirections,
        "all" => Style::All,
        o => {
            return err(format!(
                "{what}: expected \"silhouettes\", \"stippling\", \"first\", \"second\", \"both\" or \"all\", found \"{o}\""
            ))
        }
    })
}

fn pair(v: &Dynamic, what: &str) -> R<DVec2> {
    match v.clone().try_cast::<Array>() {
        Some(a) if a.len() == 2 => Ok(DVec2::new(num(&a[0], what)?, num(&a[1], what)?)),
        _ => err(format!("{what}: expected [x, y] in pixels")),
    }
}

fn maps(v: &Dynamic, what: &str) -> R<Vec<Map>> {
    let Some(a) = v.clone().try_cast::<Array>() else { return err(format!("{what}: expected an array of #{{...}}")) };
    a.iter()
        .enumerate()
        .map(|(i, d)| d.clone().try_cast::<Map>().map_or_else(|| err(format!("{what}[{i}]: expected #{{...}}")), Ok))
        .collect()
}

/// Parse `points: #{...}`; the scene's seed drives every random choice.
pub fn points_config(m: &Map, seed: u64) -> R<(PointsConfig, Seeds)> {
    check_keys(m, "scene.points", POINTS_KEYS)?;
    let mut c = PointsConfig::default();
    c.seeds.seed = seed;
    c.refine.seed = seed;
    let mut seeds = Seeds::Auto;
    for (k, v) in m.iter() {
        let what = format!("scene.points.{k}");
        match k.as_str() {
            "seeds" => {
                seeds = match string(v, &what)?.as_str() {
                    "auto" => Seeds::Auto,
                    "grid" => Seeds::Grid,
                    "samples" => Seeds::Samples,
                    o => return err(format!("{what}: expected \"auto\", \"grid\" or \"samples\", found \"{o}\"")),
                }
            }
            "grid" => c.seeds.resolution = int(v, &what, 1, 512)? as usize,
            "jitter" => c.seeds.jitter = num(v, &what)?.clamp(0.0, 0.5),
            "stipple_levels" => c.refine.stipple_levels = int(v, &what, 0, 8)? as usize,
            "hatch" => {
                c.refine.hatch = match string(v, &what)?.as_str() {
                    "none" => None,
                    "principal" => Some(DirectionField::Principal),
                    "combing" => Some(DirectionField::Combing),
                    o => return err(format!("{what}: expected \"none\", \"principal\" or \"combing\", found \"{o}\"")),
                }
            }
            "hatch_levels" => c.refine.hatch_levels = int(v, &what, 0, 12)? as usize,
            "rho" => c.refine.rho0 = Rho0::User(positive(v, &what)?),
            "delta" => c.shade.delta = num(v, &what)?.clamp(0.0, 1.0),
            "lambda" => c.shade.hla_lambda = num(v, &what)?.max(0.0),
            "light" => {
                c.shade.light = if v.is_unit() || v.as_bool() == Ok(false) { None } else { Some(vec3(v, &what)?) }
            }
            "light_exponent" => c.shade.light_exponent = num(v, &what)?.max(0.0),
            "depth" => c.shade.depth = bool_of(v, &what)?.then_some(DepthRange { near: None, far: None }),
            "zoom" => c.shade.zoom = Some(ZoomScaling { reference_world_per_px: positive(v, &what)?, rate: 1.0 }),
            "style" => c.shade.style = style(v, &what)?,
            "dot" => c.shade.point_radius_px = positive(v, &what)?,
            "silhouette_dot" => c.shade.silhouette_radius_px = positive(v, &what)?,
            "enhance" => c.shade.silhouette_enhance = bool_of(v, &what)?,
            "halo" => c.shade.halo_scale = num(v, &what)?.max(0.0),
            "spheres" => {
                for (i, s) in maps(v, &what)?.iter().enumerate() {
                    let w = format!("{what}[{i}]");
                    check_keys(s, &w, &["center", "radius", "style", "decay"])?;
                    let get = |k: &str| s.get(k).ok_or(()).or_else(|_| err(format!("{w}: missing field `{k}`")));
                    let decay = match s.get("decay") {
                        None => Decay::Quadratic,
                        Some(d) => match string(d, &format!("{w}.decay"))?.as_str() {
                            "quadratic" => Decay::Quadratic,
                            "exponential" => Decay::Exponential,
                            o => {
                                return err(format!(
                                    "{w}.decay: expected \"quadratic\" or \"exponential\", found \"{o}\""
                                ))
                            }
                        },
                    };
                    c.shade.spheres.push(LocalStyle {
                        center: vec3(get("center")?, &format!("{w}.center"))?,
                        radius: positive(get("radius")?, &format!("{w}.radius"))?,
                        style: style(get("style")?, &format!("{w}.style"))?,
                        decay,
                    });
                }
            }
            "edits" => {
                for (i, e) in maps(v, &what)?.iter().enumerate() {
                    let w = format!("{what}[{i}]");
                    check_keys(e, &w, &["delete_rect", "delete_sphere", "radius", "add_at", "halve"])?;
                    let halve = e.get("halve").map(|h| bool_of(h, &format!("{w}.halve"))).transpose()?.unwrap_or(false);
                    let edit = if let Some(r) = e.get("delete_rect") {
                        match r.clone().try_cast::<Array>() {
                            Some(a) if a.len() == 4 => {
                                let n = |j: usize| num(&a[j], &format!("{w}.delete_rect"));
                                SeedEdit::DeleteRect {
                                    min_px: DVec2::new(n(0)?, n(1)?),
                                    max_px: DVec2::new(n(2)?, n(3)?),
                                    halve,
                                }
                            }
                            _ => return err(format!("{w}.delete_rect: expected [x0, y0, x1, y1] in pixels")),
                        }
                    } else if let Some(c) = e.get("delete_sphere") {
                        let Some(r) = e.get("radius") else { return err(format!("{w}: delete_sphere needs `radius`")) };
                        SeedEdit::DeleteSphere {
                            center: vec3(c, &format!("{w}.delete_sphere"))?,
                            radius: positive(r, &format!("{w}.radius"))?,
                            halve,
                        }
                    } else if let Some(a) = e.get("add_at") {
                        let Some(list) = a.clone().try_cast::<Array>() else {
                            return err(format!("{w}.add_at: expected [[x, y], ...] in pixels"));
                        };
                        let px = list.iter().map(|p| pair(p, &format!("{w}.add_at"))).collect::<R<Vec<_>>>()?;
                        SeedEdit::AddAt { px }
                    } else {
                        return err(format!("{w}: expected one of delete_rect, delete_sphere, add_at"));
                    };
                    c.seeds.edits.push(edit);
                }
            }
            _ => {}
        }
    }
    c.seeds.source = SeedSource::Grid;
    Ok((c, seeds))
}
