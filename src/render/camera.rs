//! The preview camera: the spec's convention (`scene-format.md`, "Camera") and the
//! default framing of a scene without a `<Camera>`.
//!
//! Entry points: [`Camera`] ([`Camera::forward`], [`Camera::view_proj`],
//! [`Camera::pixel`]), [`Camera::from_scene`] (the scene's camera, command-line overrides,
//! else [`Camera::framing`]).
//!
//! Convention: right-handed, `+y` up; `forward = (-sin h cos v, sin v, -cos h cos v)` for
//! `h = HorizontalAngle`, `v = VerticalAngle` (degrees); no roll; a pinhole projection
//! with the vertical field of view `FieldOfView` and the image's aspect ratio; pixel
//! `(0, 0)` is the top-left corner and NDC `(x, y)` lands at
//! `((x + 1) / 2 * width, (1 - y) / 2 * height)`. Depth is reversed (1 at the near plane,
//! 0 at infinity), so the far plane never clips.

use crate::scene::SceneDesc;
use glam::{DMat4, DVec3, DVec4};

/// The largest |pitch| (degrees): looking straight up or down has no defined "right".
pub const MAX_PITCH: f64 = 89.0;

/// A camera: where it is, where it looks, how wide.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Position (length).
    pub eye: DVec3,
    /// `HorizontalAngle` (degrees): positive turns left (counter-clockwise seen from above).
    pub yaw: f64,
    /// `VerticalAngle` (degrees): negative looks down. Clamped to ±[`MAX_PITCH`] when used.
    pub pitch: f64,
    /// Vertical field of view (degrees), in (0, 180).
    pub fov: f64,
    /// Distance of the near plane (length), > 0.
    pub near: f64,
}

/// Command-line overrides of the scene's camera (`--eye`, `--yaw`, `--pitch`, `--fov`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CameraOverrides {
    pub eye: Option<[f64; 3]>,
    /// Degrees.
    pub yaw: Option<f64>,
    /// Degrees.
    pub pitch: Option<f64>,
    /// Degrees.
    pub fov: Option<f64>,
}

/// A point on the command line: `X,Y,Z` (three finite numbers, length).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointArg(pub [f64; 3]);

/// `X,Y,Z` as the command line writes vectors, or `"X Y Z"` (quoted, one argument) as
/// scene files do: commas, spaces or both between the three numbers.
impl std::str::FromStr for PointArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        const RULE: &str =
            "expected three finite numbers X,Y,Z (or \"X Y Z\" in quotes, as in a scene file)";
        let v: Vec<f64> = s
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|t| !t.is_empty())
            .map(|t| t.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("`{s}`: {RULE}"))?;
        match v[..] {
            [x, y, z] if v.iter().all(|a| a.is_finite()) => Ok(PointArg([x, y, z])),
            _ => Err(format!("`{s}`: {RULE}")),
        }
    }
}

impl Camera {
    fn angles(&self) -> (f64, f64) {
        (
            self.yaw.to_radians(),
            self.pitch.clamp(-MAX_PITCH, MAX_PITCH).to_radians(),
        )
    }

    /// Unit view direction.
    pub fn forward(&self) -> DVec3 {
        let (h, v) = self.angles();
        DVec3::new(-h.sin() * v.cos(), v.sin(), -h.cos() * v.cos())
    }

    /// Unit right vector (horizontal).
    pub fn right(&self) -> DVec3 {
        let (h, _) = self.angles();
        DVec3::new(h.cos(), 0.0, -h.sin())
    }

    /// Unit up vector of the image (perpendicular to forward and right).
    pub fn up(&self) -> DVec3 {
        self.right().cross(self.forward())
    }

    /// World to view transform.
    pub fn view(&self) -> DMat4 {
        let (f, r, u) = (self.forward(), self.right(), self.up());
        DMat4::from_cols(
            DVec4::new(r.x, u.x, -f.x, 0.0),
            DVec4::new(r.y, u.y, -f.y, 0.0),
            DVec4::new(r.z, u.z, -f.z, 0.0),
            DVec4::new(-r.dot(self.eye), -u.dot(self.eye), f.dot(self.eye), 1.0),
        )
    }

    /// View to clip transform for an image of aspect `width / height` (reversed,
    /// infinite depth).
    pub fn projection(&self, aspect: f64) -> DMat4 {
        let f = 1.0 / (self.fov.to_radians() / 2.0).tan();
        DMat4::from_cols(
            DVec4::new(f / aspect, 0.0, 0.0, 0.0),
            DVec4::new(0.0, f, 0.0, 0.0),
            DVec4::new(0.0, 0.0, 0.0, -1.0),
            DVec4::new(0.0, 0.0, self.near, 0.0),
        )
    }

    /// World to clip.
    pub fn view_proj(&self, aspect: f64) -> DMat4 {
        self.projection(aspect) * self.view()
    }

    /// Normalised device coordinates of `p`, or `None` when it is not in front of the
    /// near plane.
    pub fn ndc(&self, p: DVec3, aspect: f64) -> Option<DVec3> {
        let c = self.view_proj(aspect) * DVec4::new(p.x, p.y, p.z, 1.0);
        if c.w <= self.near {
            return None;
        }
        Some(c.truncate() / c.w)
    }

    /// Pixel coordinates (x right, y down, from the top-left corner) of `p` in a
    /// `width × height` image, by the spec's formula; `None` behind the camera.
    pub fn pixel(&self, p: DVec3, width: u32, height: u32) -> Option<[f64; 2]> {
        let ndc = self.ndc(p, width as f64 / height as f64)?;
        Some([
            (ndc.x + 1.0) / 2.0 * width as f64,
            (1.0 - ndc.y) / 2.0 * height as f64,
        ])
    }

    /// Radius in pixels of the silhouette of a sphere of `radius` centred on the view
    /// axis at distance `distance` (exact: the tangent cone's half-angle).
    pub fn sphere_radius_px(&self, radius: f64, distance: f64, height: u32) -> f64 {
        let tan = radius / (distance * distance - radius * radius).sqrt();
        tan / (self.fov.to_radians() / 2.0).tan() * height as f64 / 2.0
    }

    /// A camera that frames the box `[min, max]` from the front (+z side, looking along
    /// -z, a little from above), whole in an image of `aspect`.
    pub fn framing(min: DVec3, max: DVec3, aspect: f64) -> Camera {
        let fov: f64 = 45.0;
        let centre = (min + max) / 2.0;
        let radius = ((max - min).length() / 2.0).max(1e-3);
        let half_v = (fov / 2.0).to_radians();
        let half_h = (half_v.tan() * aspect).atan();
        let distance = radius / half_v.min(half_h).sin();
        let mut cam = Camera {
            eye: DVec3::ZERO,
            yaw: 0.0,
            pitch: -15.0,
            fov,
            near: (radius * 1e-3).max(1e-4),
        };
        cam.eye = centre - cam.forward() * distance;
        cam
    }

    /// The camera of a preview: the scene's `<Camera>` (its `FieldOfView`, default 45),
    /// each given override replacing its attribute, else [`Camera::framing`] of the
    /// container (or of `bounds`, the particles' box, without one). `near` is chosen
    /// from the scene's size.
    pub fn from_scene(
        scene: &SceneDesc,
        bounds: (DVec3, DVec3),
        aspect: f64,
        o: &CameraOverrides,
    ) -> Camera {
        let (min, max) = match &scene.environment {
            Some(e) => (DVec3::from(e.min()), DVec3::from(e.max())),
            None => bounds,
        };
        let mut cam = match &scene.camera {
            Some(c) => Camera {
                eye: DVec3::from(c.eye),
                yaw: c.horizontal_angle,
                pitch: c.vertical_angle,
                fov: c.field_of_view,
                near: 1.0,
            },
            None => Camera::framing(min, max, aspect),
        };
        if let Some(e) = o.eye {
            cam.eye = DVec3::from(e);
        }
        if let Some(y) = o.yaw {
            cam.yaw = y;
        }
        if let Some(p) = o.pitch {
            cam.pitch = p;
        }
        if let Some(f) = o.fov {
            cam.fov = f;
        }
        cam.near = ((max - min).length() * 1e-3).max(1e-4);
        cam
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Commas as on the command line, spaces as in a scene file, or both; anything but
    /// three finite numbers is refused with the rule.
    #[test]
    fn points_take_commas_or_spaces() {
        for s in ["0,8,30", "0 8 30", " 0, 8,  30 ", "0,8 30"] {
            let p: PointArg = s.parse().unwrap_or_else(|e| panic!("{s}: {e}"));
            assert_eq!(p.0, [0.0, 8.0, 30.0], "{s}");
        }
        for s in ["0,8", "0 8 30 1", "0,,x", "0 8 inf", "", "0,8,NaN"] {
            let e = s.parse::<PointArg>().map(|p| p.0).unwrap_err();
            assert!(e.contains("three finite numbers"), "{s}: {e}");
        }
    }

    fn cam(yaw: f64, pitch: f64) -> Camera {
        Camera {
            eye: DVec3::new(1.0, 2.0, 3.0),
            yaw,
            pitch,
            fov: 45.0,
            near: 0.01,
        }
    }

    #[test]
    fn forward_follows_the_spec() {
        let f = cam(0.0, 0.0).forward();
        assert!((f - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12);
        // Positive yaw turns left: looking along -x.
        let f = cam(90.0, 0.0).forward();
        assert!((f - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12);
        // Negative pitch looks down.
        assert!(cam(0.0, -30.0).forward().y < 0.0);
    }

    #[test]
    fn the_view_axis_lands_at_the_image_centre_and_up_is_up() {
        for (y, p) in [(0.0, 0.0), (37.0, -20.0), (-120.0, 45.0)] {
            let c = cam(y, p);
            let px = c.pixel(c.eye + c.forward() * 10.0, 640, 480).unwrap();
            assert!((px[0] - 320.0).abs() < 1e-9 && (px[1] - 240.0).abs() < 1e-9);
            let above = c
                .pixel(c.eye + c.forward() * 10.0 + c.up(), 640, 480)
                .unwrap();
            assert!(above[1] < 240.0, "up goes up the image");
            let right = c
                .pixel(c.eye + c.forward() * 10.0 + c.right(), 640, 480)
                .unwrap();
            assert!(right[0] > 320.0, "right goes right");
        }
        let c = cam(0.0, 0.0);
        assert!(c.pixel(c.eye - c.forward(), 640, 480).is_none());
    }

    #[test]
    fn framing_contains_the_box() {
        let (min, max) = (DVec3::new(-12.0, 0.0, -6.0), DVec3::new(12.0, 20.0, 6.0));
        let c = Camera::framing(min, max, 16.0 / 9.0);
        for i in 0..8 {
            let p = DVec3::new(
                if i & 1 == 0 { min.x } else { max.x },
                if i & 2 == 0 { min.y } else { max.y },
                if i & 4 == 0 { min.z } else { max.z },
            );
            let px = c.pixel(p, 1280, 720).unwrap();
            assert!((0.0..=1280.0).contains(&px[0]) && (0.0..=720.0).contains(&px[1]));
        }
    }
}
