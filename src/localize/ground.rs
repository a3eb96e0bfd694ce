//! The ground plane: RANSAC over the reconstruction's points with an inlier threshold relative
//! to the scene's spread, refined by least squares, oriented towards the cameras.

use crate::reconstruct::Point;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `normal · x + d = 0`, `normal` unit and pointing up (to the side the cameras are on).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub normal: Vector3<f64>,
    pub d: f64,
}

impl Plane {
    /// Signed height of `x` above the plane.
    pub fn height(&self, x: &Vector3<f64>) -> f64 {
        self.normal.dot(x) + self.d
    }
}

#[derive(Debug, Clone, Copy)]
pub struct GroundFit {
    pub plane: Plane,
    /// Share of the points within `threshold` of the plane.
    pub inlier_share: f64,
    pub threshold: f64,
}

/// Planes must hold at least this share of the points to be called the ground (flyovers that
/// see many facades hold 12–15 %).
pub const MIN_INLIER_SHARE: f64 = 0.10;

/// The points within `radius` (along the plane) of some camera's nadir.
pub fn near(points: &[Point], cameras: &[Vector3<f64>], plane: &Plane, radius: f64) -> Vec<Point> {
    let on_plane = |x: &Vector3<f64>| x - plane.normal * plane.height(x);
    let nadirs: Vec<Vector3<f64>> = cameras.iter().map(on_plane).collect();
    points
        .iter()
        .filter(|p| {
            let g = on_plane(&p.xyz);
            nadirs.iter().any(|n| (g - n).norm() <= radius)
        })
        .copied()
        .collect()
}

/// Fits the ground plane to `points` (local units) seen from camera centres `cameras`.
pub fn fit(
    points: &[Vector3<f64>],
    cameras: &[Vector3<f64>],
    seed: u64,
) -> Result<GroundFit, String> {
    if points.len() < 100 {
        return Err(format!(
            "ground plane: {} points (needs ≥ 100)",
            points.len()
        ));
    }
    let centroid = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut spread: Vec<f64> = points.iter().map(|p| (p - centroid).norm()).collect();
    let spread = crate::metrics::median(&mut spread);
    let threshold = 0.005 * spread;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sample: Vec<&Vector3<f64>> = points.iter().step_by(points.len() / 20_000 + 1).collect();
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..400 {
        let [a, b, c] = [0; 3].map(|_| sample[rng.random_range(0..sample.len())]);
        let n = (b - a).cross(&(c - a));
        if n.norm() < 1e-12 * spread * spread {
            continue;
        }
        let Some(plane) = oriented(n.normalize(), a, cameras) else {
            continue;
        };
        let count = sample
            .iter()
            .filter(|p| plane.height(p).abs() < threshold)
            .count();
        if best.is_none_or(|b| count > b.0) {
            best = Some((count, plane));
        }
    }
    let (_, plane) = best.ok_or("ground plane: the points are degenerate (all on a line)")?;
    let inliers: Vec<&Vector3<f64>> = points
        .iter()
        .filter(|p| plane.height(p).abs() < 2.0 * threshold)
        .collect();
    let plane = least_squares(&inliers)
        .and_then(|(n, c)| oriented(n, &c, cameras))
        .unwrap_or(plane);
    let share = points
        .iter()
        .filter(|p| plane.height(p).abs() < threshold)
        .count() as f64
        / points.len() as f64;
    if share < MIN_INLIER_SHARE {
        return Err(format!(
            "no plausible ground plane: the best plane holds {:.0} % of the points (needs {:.0} %)",
            100.0 * share,
            100.0 * MIN_INLIER_SHARE
        ));
    }
    Ok(GroundFit {
        plane,
        inlier_share: share,
        threshold,
    })
}

/// The plane through `p` with normal `±n` that has every camera above it; `None` when the
/// cameras are on both sides.
fn oriented(n: Vector3<f64>, p: &Vector3<f64>, cameras: &[Vector3<f64>]) -> Option<Plane> {
    let plane = Plane {
        normal: n,
        d: -n.dot(p),
    };
    let above = cameras.iter().filter(|c| plane.height(c) > 0.0).count();
    if above == cameras.len() {
        Some(plane)
    } else if above == 0 {
        Some(Plane {
            normal: -n,
            d: -plane.d,
        })
    } else {
        None
    }
}

/// Normal and centroid of the total-least-squares plane through `pts`.
fn least_squares(pts: &[&Vector3<f64>]) -> Option<(Vector3<f64>, Vector3<f64>)> {
    if pts.len() < 3 {
        return None;
    }
    let c = pts.iter().copied().sum::<Vector3<f64>>() / pts.len() as f64;
    let cov = pts
        .iter()
        .fold(Matrix3::zeros(), |m, p| m + (*p - c) * (*p - c).transpose());
    let eig = cov.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    Some((eig.eigenvectors.column(k).into_owned(), c))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn near_keeps_the_points_within_the_radius_of_a_nadir_along_the_plane() {
        let plane = Plane {
            normal: Vector3::z(),
            d: 0.0,
        };
        let at = |x: f64, y: f64, z: f64| Point {
            xyz: Vector3::new(x, y, z),
            rgb: [0; 3],
            confidence: 1.0,
            frame: 0,
        };
        // Cameras 10 up at x = 0 and x = 20; heights do not count, only the distance along the
        // plane.
        let cams = [Vector3::new(0.0, 0.0, 10.0), Vector3::new(20.0, 0.0, 10.0)];
        let pts = [
            at(0.0, 24.0, 0.0),
            at(30.0, 0.0, 50.0),
            at(-26.0, 0.0, 0.0),
            at(10.0, 30.0, 0.0),
        ];
        let kept: Vec<[f64; 2]> = near(&pts, &cams, &plane, 25.0)
            .iter()
            .map(|p| [p.xyz.x, p.xyz.y])
            .collect();
        assert_eq!(kept, vec![[0.0, 24.0], [30.0, 0.0]]);
    }
}
