//! Pinhole (perspective) and orthographic cameras.
//!
//! Image coordinates are pixels with the origin at the top-left corner and y pointing down;
//! pixel (i, j) covers `[i, i+1) × [j, j+1)`, so its centre is `(i + 0.5, j + 0.5)`.
//! The view vector of [F05] Eq. 9 is [`Camera::view_dir`]: from the eye towards the point
//! (perspective) or the constant forward axis (orthographic).

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// Projection kind.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "kind")]
pub enum Projection {
    /// Perspective with a vertical field of view in degrees.
    Perspective {
        /// Vertical field of view, degrees.
        fov_y_deg: f64,
    },
    /// Orthographic with the visible height in world units.
    Orthographic {
        /// Height of the view in world units.
        height: f64,
    },
}

/// A camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Eye position (for orthographic: a point on the view axis behind the scene).
    pub eye: DVec3,
    /// Looked-at point.
    pub target: DVec3,
    /// Up hint.
    pub up: DVec3,
    /// Projection.
    pub projection: Projection,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

/// A projected point: image position and depth along the view axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projected {
    /// Image position, pixels.
    pub px: DVec2,
    /// Distance in front of the eye along the forward axis (world units).
    pub depth: f64,
}

impl Default for Camera {
    fn default() -> Camera {
        Camera {
            eye: DVec3::new(0.0, 0.0, 5.0),
            target: DVec3::ZERO,
            up: DVec3::Y,
            projection: Projection::Perspective { fov_y_deg: 35.0 },
            width: 800,
            height: 600,
        }
    }
}

impl Camera {
    /// Unit forward, right and (true) up axes.
    pub fn basis(&self) -> (DVec3, DVec3, DVec3) {
        let f = (self.target - self.eye).normalize_or(DVec3::NEG_Z);
        let mut r = f.cross(self.up);
        if r.length_squared() < 1e-20 {
            r = f.cross(if f.x.abs() < 0.9 { DVec3::X } else { DVec3::Y });
        }
        let r = r.normalize();
        let u = r.cross(f);
        (f, r, u)
    }

    /// True for a perspective camera.
    pub fn is_perspective(&self) -> bool {
        matches!(self.projection, Projection::Perspective { .. })
    }

    /// World units per pixel on the image plane at unit depth (perspective) or everywhere
    /// (orthographic).
    fn scale(&self) -> f64 {
        match self.projection {
            Projection::Perspective { fov_y_deg } => 2.0 * (0.5 * fov_y_deg.to_radians()).tan() / self.height as f64,
            Projection::Orthographic { height } => height / self.height as f64,
        }
    }

    /// World size of one pixel at a point.
    pub fn world_per_px(&self, x: DVec3) -> f64 {
        self.frame().world_per_px(x)
    }

    /// The world length of a curve-tracing step of `px` pixels at `x`: `px` pixels at `x`'s
    /// depth inside the image and up to [`OFF_IMAGE_MARGIN_PX`] outside it, then growing in
    /// proportion to the distance from the image ([`OFF_IMAGE_GROWTH`]); infinite behind the
    /// eye (callers clamp it to their largest step).
    ///
    /// Why: pixel-sized steps are what a drawing needs where it is seen, but a contour of a
    /// part next to the eye runs over hundreds of thousands of pixels off the image (and one
    /// behind the eye over steps of 1e-6 of the model): on the train's orbit, three frames
    /// with the eye beside the last cars traced 0.7–1.3 million silhouette points in 3–6 s
    /// instead of ~20,000 in 0.1 s. A step that grows with the distance never reaches back
    /// into the image from beyond the margin (a point `d` px out steps at most
    /// `px·(1 + (d − 16)/8) < d` px for `px = 2`), so what is drawn is traced as before.
    pub fn trace_step(&self, x: DVec3, px: f64) -> f64 {
        self.frame().trace_step(x, px)
    }

    /// The view vector `V` at `x` ([F05] Eq. 9): unit, from the eye towards `x`.
    #[inline]
    pub fn view_dir(&self, x: DVec3) -> DVec3 {
        match self.projection {
            Projection::Perspective { .. } => (x - self.eye).normalize_or(DVec3::NEG_Z),
            Projection::Orthographic { .. } => self.basis().0,
        }
    }

    /// The unnormalised view vector used by the silhouette equation `∇φ·w = 0`: `x − eye`
    /// (perspective) or the forward axis (orthographic). Its derivative is `I` or `0`.
    #[inline]
    pub fn view_vec(&self, x: DVec3) -> DVec3 {
        match self.projection {
            Projection::Perspective { .. } => x - self.eye,
            Projection::Orthographic { .. } => self.basis().0,
        }
    }

    /// Project a world point.
    pub fn project(&self, x: DVec3) -> Projected {
        self.frame().project(x)
    }

    /// The camera ray through image position `px`: origin and unit direction.
    pub fn ray(&self, px: DVec2) -> (DVec3, DVec3) {
        self.frame().ray(px)
    }

    /// The camera's axes and pixel scale, computed once, for loops that project or cast many
    /// points (the basis costs a normalisation and two cross products per call).
    pub fn frame(&self) -> CameraFrame {
        let (f, r, u) = self.basis();
        CameraFrame {
            eye: self.eye,
            f,
            r,
            u,
            scale: self.scale(),
            half: DVec2::new(0.5 * self.width as f64, 0.5 * self.height as f64),
            perspective: self.is_perspective(),
        }
    }

    /// The point from which `x` is seen and the unit direction from `x` towards it: the eye
    /// (perspective) or straight back along the axis (orthographic).
    pub fn towards_eye(&self, x: DVec3) -> (DVec3, f64) {
        match self.projection {
            Projection::Perspective { .. } => {
                let d = self.eye - x;
                let l = d.length();
                (d / l.max(1e-300), l)
            }
            Projection::Orthographic { .. } => (-self.basis().0, f64::INFINITY),
        }
    }

    /// This camera rotated by `angle_rad` about the up axis through the target (an orbit).
    pub fn orbit(&self, angle_rad: f64) -> Camera {
        let axis = self.up.normalize_or(DVec3::Y);
        let q = glam::DQuat::from_axis_angle(axis, angle_rad);
        Camera { eye: self.target + q * (self.eye - self.target), ..*self }
    }
}

/// A [`Camera`] with its basis and pixel scale precomputed ([`Camera::frame`]). Its methods
/// give the same bits as the camera's own: they are the camera's implementation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraFrame {
    eye: DVec3,
    f: DVec3,
    r: DVec3,
    u: DVec3,
    scale: f64,
    half: DVec2,
    perspective: bool,
}

impl CameraFrame {
    /// Project a world point (as [`Camera::project`]).
    #[inline]
    pub fn project(&self, x: DVec3) -> Projected {
        let d = x - self.eye;
        let depth = d.dot(self.f);
        let s = self.scale;
        let (sx, sy) = if self.perspective {
            let z = depth.max(1e-12);
            (d.dot(self.r) / (z * s), d.dot(self.u) / (z * s))
        } else {
            (d.dot(self.r) / s, d.dot(self.u) / s)
        };
        Projected { px: DVec2::new(self.half.x + sx, self.half.y - sy), depth }
    }

    /// A world vector in camera coordinates `(right, up, forward)` (a direction: no eye).
    #[inline]
    pub fn to_view(&self, v: DVec3) -> DVec3 {
        DVec3::new(v.dot(self.r), v.dot(self.u), v.dot(self.f))
    }

    /// Project a point given in camera coordinates relative to the eye (`to_view(x − eye)`):
    /// what [`CameraFrame::project`] gives for `x`, up to rounding. Lets a caller that projects
    /// many points of one small frame (a disc's rim) transform its axes once.
    #[inline]
    pub fn project_view(&self, c: DVec3) -> Projected {
        let s = self.scale;
        let (sx, sy) = if self.perspective {
            let z = c.z.max(1e-12);
            (c.x / (z * s), c.y / (z * s))
        } else {
            (c.x / s, c.y / s)
        };
        Projected { px: DVec2::new(self.half.x + sx, self.half.y - sy), depth: c.z }
    }

    /// The image bounding box `(lo, hi)` and the least depth of the circle
    /// `c + a·cos θ + b·sin θ`, given in camera coordinates relative to the eye (as for
    /// [`CameraFrame::project_view`]); `None` unless all of it lies in front of the eye.
    ///
    /// Exact, in closed form: under perspective `λ` is a value of
    /// `(p + q·cos θ + r·sin θ) / (u + v·cos θ + w·sin θ)` (an image coordinate over depth)
    /// exactly when `|p − λu| ≤ |(q − λv, r − λw)|`, so the range's ends are the roots of
    /// `(u² − v² − w²)·λ² − 2(pu − qv − rw)·λ + p² − q² − r² = 0`, whose leading coefficient is
    /// positive when the circle lies in front of the eye. Why: bounding a surfel by sixteen
    /// projected corners of a prism around it was most of the cost of binning the surfels, and
    /// the prism's box is wider than the disc's.
    pub fn circle_bounds(&self, c: DVec3, a: DVec3, b: DVec3) -> Option<(DVec2, DVec2, f64)> {
        let (u, v, w) = (c.z, a.z, b.z);
        let zmin = u - (v * v + w * w).sqrt();
        if !(zmin > 0.0) {
            return None;
        }
        let range = |p: f64, q: f64, r: f64| {
            if self.perspective {
                let qa = u * u - v * v - w * w;
                let qb = p * u - q * v - r * w;
                let qc = p * p - q * q - r * r;
                let d = (qb * qb - qa * qc).max(0.0).sqrt();
                ((qb - d) / qa, (qb + d) / qa)
            } else {
                let e = (q * q + r * r).sqrt();
                (p - e, p + e)
            }
        };
        let s = self.scale;
        let ((x0, x1), (y0, y1)) = (range(c.x, a.x, b.x), range(c.y, a.y, b.y));
        Some((
            DVec2::new(self.half.x + x0 / s, self.half.y - y1 / s),
            DVec2::new(self.half.x + x1 / s, self.half.y - y0 / s),
            zmin,
        ))
    }

    /// The eye.
    #[inline]
    pub fn eye(&self) -> DVec3 {
        self.eye
    }

    /// The camera ray through image position `px` (as [`Camera::ray`]).
    #[inline]
    pub fn ray(&self, px: DVec2) -> (DVec3, DVec3) {
        let sx = (px.x - self.half.x) * self.scale;
        let sy = (self.half.y - px.y) * self.scale;
        if self.perspective {
            (self.eye, (self.f + self.r * sx + self.u * sy).normalize())
        } else {
            (self.eye + self.r * sx + self.u * sy, self.f)
        }
    }

    /// World size of one pixel at a point (as [`Camera::world_per_px`]).
    #[inline]
    pub fn world_per_px(&self, x: DVec3) -> f64 {
        if self.perspective {
            self.scale * (x - self.eye).dot(self.f).max(1e-9)
        } else {
            self.scale
        }
    }

    /// The world length of a tracing step of `px` pixels at `x` (as [`Camera::trace_step`]).
    #[inline]
    pub fn trace_step(&self, x: DVec3, px: f64) -> f64 {
        let p = self.project(x);
        if self.perspective && !(p.depth > 0.0) {
            return f64::INFINITY;
        }
        let out = (-p.px.x).max(p.px.x - 2.0 * self.half.x).max(-p.px.y).max(p.px.y - 2.0 * self.half.y);
        let grow = 1.0 + (out - OFF_IMAGE_MARGIN_PX).max(0.0) * OFF_IMAGE_GROWTH;
        px * grow * self.world_per_px(x)
    }
}

/// Tracing steps keep their pixel length up to this many pixels outside the image ...
pub const OFF_IMAGE_MARGIN_PX: f64 = 16.0;

/// ... and beyond it grow by this fraction of a step per pixel further out ([`Camera::trace_step`]).
pub const OFF_IMAGE_GROWTH: f64 = 0.125;

#[cfg(test)]
mod tests {
    use super::*;

    /// Perspective, orthographic, and perspective from off the axes.
    fn cameras() -> [Camera; 3] {
        [
            Camera::default(),
            Camera { projection: Projection::Orthographic { height: 3.0 }, ..Camera::default() },
            Camera { eye: DVec3::new(3.0, 2.0, -4.0), target: DVec3::new(0.1, 0.2, 0.3), ..Camera::default() },
        ]
    }

    #[test]
    fn projecting_camera_coordinates_is_projecting_the_point() {
        for cam in cameras() {
            let f = cam.frame();
            for x in [DVec3::new(0.3, -0.2, 0.1), DVec3::new(-1.0, 0.5, 2.0), DVec3::new(0.0, 1.5, -0.7)] {
                let (a, b) = (f.project(x), f.project_view(f.to_view(x - f.eye())));
                assert!((a.px - b.px).length() < 1e-9 && (a.depth - b.depth).abs() < 1e-12, "{a:?} vs {b:?}");
            }
        }
    }

    /// The box and least depth of a circle are those of its densely sampled rim: no sample
    /// outside, and the samples reach each side to within the sampling's chord error; a
    /// circle reaching behind the eye has none.
    #[test]
    fn circle_bounds_are_the_rims_extremes() {
        let mut rng = fastrand::Rng::with_seed(11);
        for cam in cameras() {
            let f = cam.frame();
            let mut seen = [0; 2];
            for k in 0..200 {
                let mut centre = DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5) * 3.0;
                let n = DVec3::new(rng.f64() - 0.5, rng.f64() - 0.5, rng.f64() - 0.5).normalize();
                let (t1, t2) = nib_field::curvature::tangent_basis(n);
                let mut r = 0.02 + 2.0 * rng.f64();
                if k % 10 == 0 {
                    // Around the eye, mostly across its plane.
                    (centre, r) = (f.eye() + (centre * 0.1), 1.0);
                }
                let (c, a, b) = (f.to_view(centre - f.eye()), f.to_view(t1 * r), f.to_view(t2 * r));
                let rim: Vec<Projected> = (0..20_000)
                    .map(|k| {
                        let th = std::f64::consts::TAU * k as f64 / 20_000.0;
                        f.project_view(c + a * th.cos() + b * th.sin())
                    })
                    .collect();
                let behind = rim.iter().any(|q| !(q.depth > 1e-6));
                let Some((lo, hi, zmin)) = f.circle_bounds(c, a, b) else {
                    assert!(behind, "a circle in front of the eye has bounds");
                    seen[1] += 1;
                    continue;
                };
                seen[0] += 1;
                assert!(!behind, "a circle reaching behind the eye has bounds");
                let (mut slo, mut shi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
                let mut sz = f64::INFINITY;
                for q in &rim {
                    (slo, shi, sz) = (slo.min(q.px), shi.max(q.px), sz.min(q.depth));
                }
                // The chord error of 20,000 samples, relative to the box's size.
                let tol = 1e-7 * (shi - slo).max_element().max(1.0);
                assert!((slo - lo).min_element() > -tol && (hi - shi).min_element() > -tol, "{lo} {hi} vs {slo} {shi}");
                assert!((slo - lo).max_element() < tol && (hi - shi).max_element() < tol, "{lo} {hi} vs {slo} {shi}");
                assert!(zmin <= sz + 1e-12 && sz - zmin < 1e-7 * r, "{zmin} vs {sz}");
            }
            assert!(seen[0] > 150 && seen[1] > 5, "bounded and not: {seen:?}");
        }
    }

    #[test]
    fn project_inverts_ray() {
        for cam in cameras() {
            let px = DVec2::new(123.25, 456.5);
            let (o, d) = cam.ray(px);
            let x = o + d * 4.0;
            let p = cam.project(x);
            assert!((p.px - px).length() < 1e-9, "{:?}", p.px);
        }
    }
}
