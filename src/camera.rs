//! Cameras in uavloc's local world frame (x east, y north, z up, metres) with OpenCV camera axes
//! (x right, y down, z forward), and the one lens model ([`Radial`]). Pose angles follow
//! SCENE_FORMAT.md: heading of the optical axis on the ground (0 = north, clockwise), pitch below
//! the horizon, roll about the axis.

use serde::{Deserialize, Serialize};

pub type Vec3 = [f64; 3];

pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Radial lens distortion, the model of OpenCV's `k1, k2` (no tangential terms) and COLMAP's
/// `RADIAL` camera: a ray through normalised image coordinates `p = (x/z, y/z)` is imaged at
/// `p · (1 + k1 r² + k2 r⁴)`, `r = |p|`, then scaled by the focal length in pixels. Barrel
/// distortion (wide lenses) has `k1 < 0`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Radial {
    pub k1: f64,
    #[serde(default)]
    pub k2: f64,
}

impl Radial {
    /// No distortion: the pinhole camera.
    pub const NONE: Radial = Radial { k1: 0.0, k2: 0.0 };

    pub fn is_none(&self) -> bool {
        *self == Radial::NONE
    }

    /// The factor `1 + k1 r² + k2 r⁴` at squared radius `r2`.
    pub fn factor(&self, r2: f64) -> f64 {
        1.0 + r2 * (self.k1 + self.k2 * r2)
    }

    /// The imaged radius's derivative by the ray's radius, `1 + 3 k1 r² + 5 k2 r⁴`, at squared
    /// radius `r2`: where it reaches 0 the model folds.
    fn slope(&self, r2: f64) -> f64 {
        1.0 + r2 * (3.0 * self.k1 + 5.0 * self.k2 * r2)
    }

    /// Where the ray through normalised coordinates `(x, y)` is imaged (normalised).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let d = self.factor(x * x + y * y);
        (x * d, y * d)
    }

    /// The ray's normalised coordinates of an imaged point `(xd, yd)`: Newton's method on the
    /// radius, exact to 1e-12 inside the radius where the model folds (see [`Radial::check`]).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let rd = xd.hypot(yd);
        if self.is_none() || rd == 0.0 {
            return (xd, yd);
        }
        let mut r = rd;
        for _ in 0..30 {
            let r2 = r * r;
            let g = r * self.factor(r2) - rd;
            let dg = self.slope(r2);
            if dg <= 0.0 {
                break;
            }
            let step = g / dg;
            r -= step;
            if step.abs() < 1e-12 {
                break;
            }
        }
        (xd * r / rd, yd * r / rd)
    }

    /// An error naming the model when it is not finite, or when the imaged radius stops growing
    /// before normalised radius `r_max` (the image corner), where distinct rays would meet.
    pub fn check(&self, r_max: f64) -> Result<(), String> {
        if !(self.k1.is_finite() && self.k2.is_finite()) {
            return Err(format!("k1 = {}, k2 = {} are not finite", self.k1, self.k2));
        }
        let folds = (1..=256)
            .map(|i| r_max * f64::from(i) / 256.0)
            .find(|r| self.slope(r * r) <= 0.0);
        match folds {
            Some(r) => Err(format!(
                "k1 = {}, k2 = {} fold the image at normalised radius {r:.3}, inside its corner at {r_max:.3}",
                self.k1, self.k2
            )),
            None => Ok(()),
        }
    }
}

/// A camera: pinhole intrinsics, its lens's distortion and its camera-to-world pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub radial: Radial,
    /// Camera centre in the world.
    pub center: Vec3,
    /// World directions of the camera's x (right), y (down) and z (forward) axes.
    pub right: Vec3,
    pub down: Vec3,
    pub forward: Vec3,
}

impl Camera {
    /// A camera of horizontal field of view `hfov_deg`, principal point at the image centre.
    pub fn new(
        width: u32,
        height: u32,
        hfov_deg: f64,
        center: Vec3,
        heading_deg: f64,
        pitch_deg: f64,
        roll_deg: f64,
    ) -> Camera {
        let f = f64::from(width) / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        let (h, p, r) = (
            heading_deg.to_radians(),
            pitch_deg.to_radians(),
            roll_deg.to_radians(),
        );
        let forward = [h.sin() * p.cos(), h.cos() * p.cos(), -p.sin()];
        let right0 = [h.cos(), -h.sin(), 0.0];
        let down0 = cross(forward, right0);
        let right = [0, 1, 2].map(|k| right0[k] * r.cos() + down0[k] * r.sin());
        let down = [0, 1, 2].map(|k| down0[k] * r.cos() - right0[k] * r.sin());
        Camera {
            width,
            height,
            fx: f,
            fy: f,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
            radial: Radial::NONE,
            center,
            right,
            down,
            forward,
        }
    }

    /// The world direction (not normalised) through pixel coordinates (u, v); pixel (i, j)'s
    /// centre is (i + 0.5, j + 0.5).
    pub fn ray(&self, u: f64, v: f64) -> Vec3 {
        let (a, b) = self
            .radial
            .undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        [0, 1, 2].map(|k| self.forward[k] + a * self.right[k] + b * self.down[k])
    }

    /// Pixel coordinates and depth of a world point, `None` behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(f64, f64, f64)> {
        let d = sub(p, self.center);
        let z = dot(d, self.forward);
        (z > 1e-9).then(|| {
            let (a, b) = self
                .radial
                .distort(dot(d, self.right) / z, dot(d, self.down) / z);
            (self.cx + self.fx * a, self.cy + self.fy * b, z)
        })
    }

    /// Heading (0 = north, clockwise) and pitch below the horizon of the optical axis, degrees.
    pub fn heading_pitch(&self) -> (f64, f64) {
        let f = self.forward;
        (
            crate::geo::heading_deg(f[0], f[1]),
            (-f[2]).atan2(f[0].hypot(f[1])).to_degrees(),
        )
    }

    /// The 3×3 intrinsic matrix, row-major (the pinhole part; see `radial`).
    pub fn k(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_follow_the_conventions() {
        // Heading east, straight down: forward is -z, right is south (heading + 90°), and the
        // image's top looks ahead (east), so its down axis points west.
        let c = Camera::new(640, 480, 60.0, [0.0, 0.0, 100.0], 90.0, 90.0, 0.0);
        let near = |a: Vec3, b: Vec3| (0..3).all(|k| (a[k] - b[k]).abs() < 1e-12);
        assert!(near(c.forward, [0.0, 0.0, -1.0]));
        assert!(near(c.right, [0.0, -1.0, 0.0]));
        assert!(near(c.down, [-1.0, 0.0, 0.0]));
        let (u, v, z) = c.project([0.0, 0.0, 0.0]).unwrap();
        assert!((u - 320.0).abs() < 1e-9 && (v - 240.0).abs() < 1e-9 && (z - 100.0).abs() < 1e-9);
        let c = Camera::new(640, 480, 60.0, [0.0; 3], 30.0, 45.0, 0.0);
        let (h, p) = c.heading_pitch();
        assert!((h - 30.0).abs() < 1e-9 && (p - 45.0).abs() < 1e-9);
        // hfov: the image's right edge is 30° off the axis.
        let r = c.ray(640.0, 240.0);
        let cos = dot(r, c.forward) / dot(r, r).sqrt();
        assert!((cos.acos().to_degrees() - 30.0).abs() < 1e-9);
    }

    #[test]
    fn a_lens_undistorts_what_it_distorts_and_a_folding_one_is_named() {
        let lens = Radial { k1: -0.2, k2: 0.04 };
        for (x, y) in [(0.0, 0.0), (0.3, -0.1), (-0.55, 0.41), (0.01, 0.7)] {
            let (xd, yd) = lens.distort(x, y);
            let (xu, yu) = lens.undistort(xd, yd);
            assert!(
                (xu - x).abs() < 1e-12 && (yu - y).abs() < 1e-12,
                "({x}, {y})"
            );
        }
        // Barrel: the corner of a 60° 4:3 frame (r = 0.72) comes 9 % nearer the centre.
        let (xd, _) = lens.distort(0.72, 0.0);
        assert!((xd / 0.72 - lens.factor(0.72 * 0.72)).abs() < 1e-15 && xd < 0.66);
        assert!(lens.check(0.72).is_ok() && Radial::NONE.check(10.0).is_ok());
        let err = Radial { k1: -0.5, k2: 0.0 }.check(1.0).unwrap_err();
        assert!(err.contains("k1 = -0.5") && err.contains("fold"), "{err}");
        assert!(
            Radial {
                k1: f64::NAN,
                k2: 0.0
            }
            .check(1.0)
            .is_err()
        );
        // A camera through the lens projects a point to the pixel whose ray passes through it.
        let cam = Camera {
            radial: lens,
            ..Camera::new(640, 480, 60.0, [0.0; 3], 30.0, 45.0, 0.0)
        };
        let (u, v, z) = cam.project([40.0, 70.0, -80.0]).unwrap();
        let r = cam.ray(u, v);
        let t = z / dot(r, cam.forward);
        let p = [0, 1, 2].map(|k| cam.center[k] + t * r[k]);
        assert!(
            (0..3).all(|k| (p[k] - [40.0, 70.0, -80.0][k]).abs() < 1e-9),
            "{p:?}"
        );
    }
}
