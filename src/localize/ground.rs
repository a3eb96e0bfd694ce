//! The ground plane: RANSAC over the reconstruction's points with an inlier threshold relative
//! to the scene's spread, refined by least squares, oriented towards the cameras.

use crate::reconstruct::Point;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `normal · x + d = 0`, `normal` unit and pointing up (to the side the cameras are on).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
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

/// Least share of the largest eigenvalue of the cameras' x axes' scatter that a direction needs
/// to count as spanned by them (an orbit spans two directions at 0.5 each; a straight flyover
/// one, the others under 0.01).
const LEVEL_SPAN: f64 = 0.05;
/// Angles (°) between the fitted plane and the level vertical: under `MIN_TILT_DEG` the ground is
/// taken as flat and the plane kept (the standard suite's differ by 0.04–0.35°, the appearance
/// suite's by 0.04–0.80°, each accurate to a few tenths; 57 m of relief tilts the plane 11°),
/// over `MAX_TILT_DEG` the cameras are taken to roll and the plane is kept too.
const MIN_TILT_DEG: f64 = 2.0;
const MAX_TILT_DEG: f64 = 25.0;

/// The ground plane levelled by the cameras: a UAV's gimbal keeps the horizon level, so every
/// camera's x axis (`rights`) is horizontal, and the vertical is what they are all
/// perpendicular to. The fitted normal, which tilts with the terrain (a hillside, a valley's
/// flank), is replaced by its part outside the directions the x axes span: the vertical itself
/// when they turn (an orbit, a curve), the normal less its component along them when they are
/// parallel (a straight flyover). The plane keeps the median height of the fit's inliers among
/// `points`. Where the two agree within [`MIN_TILT_DEG`] (flat ground) the fitted plane is
/// returned as it is.
pub fn level(fit: &GroundFit, rights: &[Vector3<f64>], points: &[Vector3<f64>]) -> Plane {
    let plane = &fit.plane;
    let mut up = Vector3::zeros();
    for e in unspanned(rights) {
        up += e * e.dot(&plane.normal);
    }
    let tilt = up
        .normalize()
        .dot(&plane.normal)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    let inliers = points
        .iter()
        .filter(|x| plane.height(x).abs() < fit.threshold);
    if !(up.norm() > 1e-6 && (MIN_TILT_DEG..=MAX_TILT_DEG).contains(&tilt))
        || inliers.clone().next().is_none()
    {
        return *plane;
    }
    let normal = up.normalize();
    let mut heights: Vec<f64> = inliers.map(|x| normal.dot(x)).collect();
    Plane {
        normal,
        d: -crate::metrics::median(&mut heights),
    }
}

/// The directions the cameras' x axes `rights` do not span (unit vectors): the vertical for an
/// orbit, the vertical and the track for a straight flyover.
fn unspanned(rights: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let scatter = rights
        .iter()
        .fold(Matrix3::zeros(), |m, r| m + r * r.transpose());
    let eig = scatter.symmetric_eigen();
    let largest = eig.eigenvalues.max();
    (0..3)
        .filter(|&k| eig.eigenvalues[k] < LEVEL_SPAN * largest)
        .map(|k| eig.eigenvectors.column(k).into_owned())
        .collect()
}

/// Whether the cameras' x axes are all parallel (a straight flyover): then the horizon levels
/// the ground only across the track, and a slope along it stays in the plane ([`level`]).
pub fn straight(rights: &[Vector3<f64>]) -> bool {
    unspanned(rights).len() == 2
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
    fn level_takes_the_vertical_from_level_cameras_and_keeps_a_rolled_clip_s_plane() {
        // A plane fitted to a hillside, tilted 12° about the x axis.
        let t = 12f64.to_radians();
        let tilted = Plane {
            normal: Vector3::new(0.0, -t.sin(), t.cos()),
            d: 0.0,
        };
        // Every point counts as the fit's inlier.
        let fit = |plane: Plane| GroundFit {
            plane,
            inlier_share: 1.0,
            threshold: f64::INFINITY,
        };
        let ground: Vec<Vector3<f64>> = (0..50)
            .map(|i| Vector3::new(f64::from(i), 0.0, 3.0 + f64::from(i % 5)))
            .collect();
        let angle = |p: &Plane, v: Vector3<f64>| p.normal.angle(&v).to_degrees();
        // An orbit: the x axes turn all round the horizon.
        let orbit: Vec<Vector3<f64>> = (0..16)
            .map(|k| f64::from(k) * std::f64::consts::TAU / 16.0)
            .map(|a| Vector3::new(a.cos(), a.sin(), 0.0))
            .collect();
        let p = level(&fit(tilted), &orbit, &ground);
        assert!(angle(&p, Vector3::z()) < 1e-9, "{p:?}");
        assert!((p.d + 5.0).abs() < 1e-9, "median height 5: {p:?}");
        // A straight flyover heading north: x axes all east; the tilt about x is not seen.
        let east = vec![Vector3::x(); 16];
        let p = level(&fit(tilted), &east, &ground);
        assert!((angle(&p, tilted.normal)) < 1e-9, "{p:?}");
        // Heading east: x axes all south, the tilt about x is along them and removed.
        let south = vec![-Vector3::y(); 16];
        assert!(angle(&level(&fit(tilted), &south, &ground), Vector3::z()) < 1e-9);
        // Flat ground, fitted 1° off the level: the fit is kept.
        let f = 1f64.to_radians();
        let flat = Plane {
            normal: Vector3::new(0.0, -f.sin(), f.cos()),
            d: 0.0,
        };
        assert_eq!(level(&fit(flat), &orbit, &ground), flat);
        // Heading north, rolled 40°: the horizon they give is not believed.
        let r = 40f64.to_radians();
        let rolled = vec![Vector3::new(r.cos(), 0.0, r.sin()); 16];
        assert_eq!(level(&fit(tilted), &rolled, &ground), tilted);
        assert!(straight(&east) && straight(&rolled) && !straight(&orbit));
    }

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
