//! Rigid camera poses (world to camera, OpenCV axes: x right, y down, z forward) and intrinsics
//! with square pixels and radial distortion.

pub use crate::camera::Radial;
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

/// World-to-camera transform: `x_cam = r · x_world + t`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// Intrinsics in pixels: focal length `f` (fx = fy), principal point and the lens's radial
/// distortion. Pixel (i, j) covers [i, i+1) × [j, j+1), so its centre is (i + 0.5, j + 0.5).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    pub f: f64,
    pub cx: f64,
    pub cy: f64,
    pub radial: Radial,
}

impl Intrinsics {
    /// A pinhole camera.
    pub fn pinhole(f: f64, cx: f64, cy: f64) -> Intrinsics {
        Intrinsics {
            f,
            cx,
            cy,
            radial: Radial::NONE,
        }
    }

    /// Horizontal field of view `hfov_deg` over `width` pixels, principal point at the centre,
    /// no distortion.
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64) -> Intrinsics {
        Intrinsics::pinhole(
            f64::from(width) / 2.0 / (hfov_deg.to_radians() / 2.0).tan(),
            f64::from(width) / 2.0,
            f64::from(height) / 2.0,
        )
    }

    /// The same camera without its distortion (what an undistorted image has).
    pub fn without_distortion(&self) -> Intrinsics {
        Intrinsics::pinhole(self.f, self.cx, self.cy)
    }

    /// Pixel of a point in camera coordinates; `None` at or behind the camera.
    pub fn project(&self, xc: &Vector3<f64>) -> Option<Vector2<f64>> {
        (xc.z > 1e-9).then(|| self.pixel(xc))
    }

    /// Pixel of a point in camera coordinates that the caller knows is in front of the camera.
    pub fn pixel(&self, xc: &Vector3<f64>) -> Vector2<f64> {
        let (x, y) = self.radial.distort(xc.x / xc.z, xc.y / xc.z);
        Vector2::new(self.cx + self.f * x, self.cy + self.f * y)
    }

    /// Normalised coordinates of the ray imaged at pixel `uv` (distortion removed).
    pub fn normalize(&self, uv: &Vector2<f64>) -> Vector2<f64> {
        let (x, y) = self
            .radial
            .undistort((uv.x - self.cx) / self.f, (uv.y - self.cy) / self.f);
        Vector2::new(x, y)
    }

    /// The normalised radius of the image corner farthest from the principal point.
    pub fn corner_radius(&self, width: u32, height: u32) -> f64 {
        let dx = self.cx.max(f64::from(width) - self.cx);
        let dy = self.cy.max(f64::from(height) - self.cy);
        dx.hypot(dy) / self.f
    }

    /// The 3×3 matrix K of the pinhole part.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.f, 0.0, self.cx, 0.0, self.f, self.cy, 0.0, 0.0, 1.0)
    }
}

impl std::fmt::Display for Intrinsics {
    /// "focal 554.3 px, lens k1 −0.1500 k2 0.0300" (or "…, no lens distortion").
    fn fmt(&self, out: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(out, "focal {:.1} px, ", self.f)?;
        match self.radial {
            r if r.is_none() => write!(out, "no lens distortion"),
            r => write!(out, "lens k1 {:.4} k2 {:.4}", r.k1, r.k2),
        }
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
