//! Rigid camera poses (world to camera, OpenCV axes: x right, y down, z forward) and pinhole
//! intrinsics with square pixels.

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

/// World-to-camera transform: `x_cam = r · x_world + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl Pose {
    pub fn identity() -> Pose {
        Pose {
            r: Matrix3::identity(),
            t: Vector3::zeros(),
        }
    }

    /// The pose with rotation `r` whose camera centre is `c`.
    pub fn from_center(r: Matrix3<f64>, c: Vector3<f64>) -> Pose {
        Pose { r, t: -(r * c) }
    }

    /// The camera-to-world pose of a camera whose x, y, z axes point along `right`, `down` and
    /// `forward` (world directions) from `center`.
    pub fn camera_to_world(axes: [Vector3<f64>; 3], center: Vector3<f64>) -> Pose {
        Pose {
            r: Matrix3::from_columns(&axes),
            t: center,
        }
    }

    /// A world point in camera coordinates.
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.r * x + self.t
    }

    /// The camera centre in the world.
    pub fn center(&self) -> Vector3<f64> {
        -(self.r.transpose() * self.t)
    }

    /// Camera to world.
    pub fn inverse(&self) -> Pose {
        let rt = self.r.transpose();
        Pose {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// `self ∘ other`: apply `other` first, then `self`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }

    /// A small update: `r ← exp(dw) · r`, `t ← t + dt`.
    pub fn retract(&self, dw: &Vector3<f64>, dt: &Vector3<f64>) -> Pose {
        Pose {
            r: exp_so3(dw) * self.r,
            t: self.t + dt,
        }
    }
}

/// Pinhole intrinsics in pixels: focal length `f` (fx = fy) and principal point. Pixel (i, j)
/// covers [i, i+1) × [j, j+1), so its centre is (i + 0.5, j + 0.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub f: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Horizontal field of view `hfov_deg` over `width` pixels, principal point at the centre.
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64) -> Intrinsics {
        Intrinsics {
            f: f64::from(width) / 2.0 / (hfov_deg.to_radians() / 2.0).tan(),
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
        }
    }

    /// Pixel of a point in camera coordinates; `None` at or behind the camera.
    pub fn project(&self, xc: &Vector3<f64>) -> Option<Vector2<f64>> {
        (xc.z > 1e-9).then(|| {
            Vector2::new(
                self.cx + self.f * xc.x / xc.z,
                self.cy + self.f * xc.y / xc.z,
            )
        })
    }

    /// Normalised image coordinates `((u − cx)/f, (v − cy)/f)`.
    pub fn normalize(&self, uv: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new((uv.x - self.cx) / self.f, (uv.y - self.cy) / self.f)
    }

    /// The 3×3 matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.f, 0.0, self.cx, 0.0, self.f, self.cy, 0.0, 0.0, 1.0)
    }
}

/// Rotation matrix of the rotation vector `w` (axis × angle, radians).
pub fn exp_so3(w: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*w).into_inner()
}

/// Angle in degrees of the rotation that takes `a` to `b`.
pub fn rotation_angle_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = ((a.transpose() * b).trace() - 1.0) / 2.0;
    c.clamp(-1.0, 1.0).acos().to_degrees()
}
