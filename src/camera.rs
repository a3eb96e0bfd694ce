//! Pinhole cameras in uavloc's local world frame (x east, y north, z up, metres) with OpenCV
//! camera axes (x right, y down, z forward). Pose angles follow SCENE_FORMAT.md: heading of the
//! optical axis on the ground (0 = north, clockwise), pitch below the horizon, roll about the axis.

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

/// A pinhole camera: intrinsics and camera-to-world pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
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
            center,
            right,
            down,
            forward,
        }
    }

    /// The world direction (not normalised) through pixel coordinates (u, v); pixel (i, j)'s
    /// centre is (i + 0.5, j + 0.5).
    pub fn ray(&self, u: f64, v: f64) -> Vec3 {
        let (a, b) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        [0, 1, 2].map(|k| self.forward[k] + a * self.right[k] + b * self.down[k])
    }

    /// Pixel coordinates and depth of a world point, `None` behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(f64, f64, f64)> {
        let d = sub(p, self.center);
        let z = dot(d, self.forward);
        (z > 1e-9).then(|| {
            (
                self.cx + self.fx * dot(d, self.right) / z,
                self.cy + self.fy * dot(d, self.down) / z,
                z,
            )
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

    /// The 3×3 intrinsic matrix, row-major.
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
}
