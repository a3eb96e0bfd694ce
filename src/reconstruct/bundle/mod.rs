//! Sparse bundle adjustment: Levenberg–Marquardt over camera poses, 3-D points and optionally the
//! shared focal length and radial distortion (`k1`, `k2`), with the Schur complement on the 3×3
//! point blocks, analytic Jacobians and a robust loss applied through IRLS weights (no
//! second-order loss correction).
//!
//! The reduced camera system (6 parameters per free camera, plus the intrinsics) is dense and
//! solved by Cholesky, falling back to LU and then to more damping. Damping is Marquardt's
//! (scaled by the clamped diagonal of JᵀJ) with Nielsen's update of λ.
//!
//! Gauge: the cameras in [`BundleOptions::fixed_cameras`] are held constant. When their centres
//! all coincide (e.g. a single fixed camera), the remaining scale freedom is removed by a linear
//! constraint, re-linearised every iteration, that keeps the distance from the first fixed camera
//! to the free camera farthest from it (at the start) constant to first order per step; the
//! second-order drift is small (≈5e-4 relative from a start 2 % off).

use std::fmt;

use nalgebra::{
    DMatrix, DVector, Matrix2, Matrix2x3, Matrix2x6, Matrix3, Matrix6, Matrix6x3, Vector2, Vector3,
    Vector6,
};

use super::pose::{Intrinsics, Pose};

mod problem;
#[cfg(test)]
mod tests;

use problem::*;

/// Points closer to the image plane than this (camera z, world units) count as behind the camera.
const MIN_DEPTH: f64 = 1e-9;
/// Initial Levenberg–Marquardt damping (relative to the diagonal of JᵀJ).
const INITIAL_LAMBDA: f64 = 1e-4;
/// Damping beyond which no descent step exists numerically: the solver stops.
const MAX_LAMBDA: f64 = 1e16;
/// Clamp of the Marquardt scaling diagonal.
const MIN_DIAG: f64 = 1e-6;
const MAX_DIAG: f64 = 1e32;
/// Smallest gain ratio at which a step is accepted.
const MIN_GAIN: f64 = 1e-3;
/// Relative spread of the fixed camera centres below which they do not fix the scale.
const SCALE_GAUGE_SPREAD: f64 = 1e-6;

/// One measured pixel `uv` of point `point` in camera `camera` (indices into the slices given to
/// [`bundle_adjust`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Index into `poses`.
    pub camera: usize,
    /// Index into `points`.
    pub point: usize,
    /// Measured pixel (pixel centres at half-integers).
    pub uv: Vector2<f64>,
}

use crate::robust::Damping;
pub use crate::robust::RobustLoss;

/// Solver settings.
#[derive(Debug, Clone, PartialEq)]
pub struct BundleOptions {
    /// Maximum number of Levenberg–Marquardt iterations (accepted and rejected steps).
    pub max_iterations: usize,
    /// Scale of the robust loss, pixels.
    pub loss_px: f64,
    /// Which robust loss to use.
    pub loss: RobustLoss,
    /// Also refine the shared focal length (the principal point stays fixed).
    pub refine_focal: bool,
    /// Also refine the shared radial distortion `k1`, `k2`.
    pub refine_distortion: bool,
    /// Cameras held constant (the gauge); must not be empty.
    pub fixed_cameras: Vec<usize>,
    /// Stop when an accepted step lowers the robust cost by less than this fraction.
    pub function_tolerance: f64,
}

impl Default for BundleOptions {
    /// 50 iterations, Cauchy loss at 2 px, intrinsics fixed, camera 0 fixed, tolerance 1e-6.
    fn default() -> Self {
        BundleOptions {
            max_iterations: 50,
            loss_px: 2.0,
            loss: RobustLoss::Cauchy,
            refine_focal: false,
            refine_distortion: false,
            fixed_cameras: vec![0],
            function_tolerance: 1e-6,
        }
    }
}

/// Outcome of [`bundle_adjust`]. RMSEs are over all observations in front of their camera,
/// outliers included, in pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct BundleReport {
    /// Iterations run (accepted and rejected steps).
    pub iterations: usize,
    /// Reprojection RMSE before the adjustment, pixels.
    pub initial_rmse_px: f64,
    /// Reprojection RMSE after the adjustment, pixels.
    pub final_rmse_px: f64,
    /// Observations in the final cost (in front of the camera, point seen by two cameras).
    pub observations_used: usize,
    /// True when the cost stopped decreasing before `max_iterations`.
    pub converged: bool,
}

/// Why [`bundle_adjust`] refused its input.
#[derive(Debug, Clone, PartialEq)]
pub enum BundleError {
    /// The observation slice is empty.
    NoObservations,
    /// `fixed_cameras` is empty, leaving the gauge free.
    NoFixedCamera,
    /// A fixed camera index is not below the number of poses.
    FixedCameraOutOfRange(usize),
    /// Observation `i` names a camera or point that does not exist.
    ObservationOutOfRange(usize),
    /// Observation `i` has a non-finite pixel.
    NonFiniteObservation(usize),
    /// Pose `i` is non-finite or its matrix is not a rotation.
    InvalidPose(usize),
    /// Point `i` is non-finite.
    NonFinitePoint(usize),
    /// Non-finite intrinsics or a focal length that is not positive.
    InvalidIntrinsics,
    /// An option is out of range (which one).
    InvalidOptions(&'static str),
    /// No point is seen in front of two different cameras.
    Underconstrained,
}

impl fmt::Display for BundleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BundleError::NoObservations => write!(f, "bundle adjustment needs observations"),
            BundleError::NoFixedCamera => write!(f, "bundle adjustment needs a fixed camera"),
            BundleError::FixedCameraOutOfRange(i) => write!(f, "fixed camera {i} does not exist"),
            BundleError::ObservationOutOfRange(i) => {
                write!(f, "observation {i} refers to a missing camera or point")
            }
            BundleError::NonFiniteObservation(i) => write!(f, "observation {i} is not finite"),
            BundleError::InvalidPose(i) => write!(f, "pose {i} is not a finite rotation"),
            BundleError::NonFinitePoint(i) => write!(f, "point {i} is not finite"),
            BundleError::InvalidIntrinsics => write!(f, "intrinsics are not finite and positive"),
            BundleError::InvalidOptions(what) => write!(f, "invalid bundle option: {what}"),
            BundleError::Underconstrained => {
                write!(f, "no point is seen in front of two cameras")
            }
        }
    }
}

impl std::error::Error for BundleError {}

/// Reprojection error in pixels of every observation, in order; `f64::INFINITY` when the point
/// is at or behind the camera or an index is out of range.
pub fn residuals_px(
    poses: &[Pose],
    points: &[Vector3<f64>],
    intr: &Intrinsics,
    obs: &[Observation],
) -> Vec<f64> {
    obs.iter()
        .map(|o| {
            let (Some(pose), Some(x)) = (poses.get(o.camera), points.get(o.point)) else {
                return f64::INFINITY;
            };
            let xc = pose.apply(x);
            if xc.z <= MIN_DEPTH {
                return f64::INFINITY;
            }
            intr.project(&xc)
                .map_or(f64::INFINITY, |uv| (uv - o.uv).norm())
        })
        .collect()
}

/// Refines `poses`, `points` and (with `refine_focal`, `refine_distortion`) `intr.f` and
/// `intr.radial` in place to minimise the robust
/// reprojection error of `obs`. Observations behind their camera and points seen by fewer than
/// two cameras are left out of an iteration (such points are not moved). The inputs are only
/// modified when the result is `Ok`.
pub fn bundle_adjust(
    poses: &mut [Pose],
    points: &mut [Vector3<f64>],
    intr: &mut Intrinsics,
    obs: &[Observation],
    opts: &BundleOptions,
) -> Result<BundleReport, BundleError> {
    validate(poses, points, intr, obs, opts)?;
    let layout = Layout::new(poses, points.len(), obs, opts);
    let mut state = State {
        poses: poses.to_vec(),
        points: points.to_vec(),
        intr: *intr,
    };
    let mut active = Active::new(&state, obs, &layout);
    if active.count == 0 {
        return Err(BundleError::Underconstrained);
    }
    let problem = Problem {
        obs,
        layout: &layout,
        loss: opts.loss,
        scale: opts.loss_px,
    };
    let initial_rmse_px = rmse(&residuals_px(poses, points, intr, obs));
    let mut normal = Normal::new(&layout, points.len());
    problem.linearize(&state, &active, &mut normal);
    let mut candidate = state.clone();
    let mut damping = Damping::nielsen(INITIAL_LAMBDA);
    let mut iterations = 0;
    let mut converged = false;
    while iterations < opts.max_iterations {
        if normal.cost <= 0.0 {
            converged = true;
            break;
        }
        iterations += 1;
        let step = problem.solve(&normal, &active, damping.lambda);
        let Some(step) = step.filter(|s| s.predicted.is_finite()) else {
            damping.refused();
            continue;
        };
        if step.predicted <= 0.0 {
            converged = true;
            break;
        }
        problem.apply(&state, &normal, &step, &mut candidate);
        let cost = problem.cost(&candidate, &active);
        let gain = (normal.cost - cost) / step.predicted;
        if cost.is_finite() && gain > MIN_GAIN {
            let relative = (normal.cost - cost) / normal.cost;
            std::mem::swap(&mut state, &mut candidate);
            damping.taken(gain);
            active = Active::new(&state, obs, &layout);
            problem.linearize(&state, &active, &mut normal);
            if relative < opts.function_tolerance {
                converged = true;
                break;
            }
        } else {
            damping.refused();
            if damping.lambda > MAX_LAMBDA {
                converged = true;
                break;
            }
        }
    }
    poses.copy_from_slice(&state.poses);
    points.copy_from_slice(&state.points);
    *intr = state.intr;
    Ok(BundleReport {
        iterations,
        initial_rmse_px,
        final_rmse_px: rmse(&residuals_px(poses, points, intr, obs)),
        observations_used: active.count,
        converged,
    })
}

/// Root mean square of the finite values (0 when there are none).
fn rmse(r: &[f64]) -> f64 {
    let (sum, n) = r
        .iter()
        .filter(|x| x.is_finite())
        .fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

fn validate(
    poses: &[Pose],
    points: &[Vector3<f64>],
    intr: &Intrinsics,
    obs: &[Observation],
    opts: &BundleOptions,
) -> Result<(), BundleError> {
    if obs.is_empty() {
        return Err(BundleError::NoObservations);
    }
    let finite = [intr.cx, intr.cy, intr.radial.k1, intr.radial.k2];
    if !(intr.f > 0.0 && intr.f.is_finite() && finite.iter().all(|v| v.is_finite())) {
        return Err(BundleError::InvalidIntrinsics);
    }
    if !(opts.loss_px > 0.0 && opts.loss_px.is_finite()) {
        return Err(BundleError::InvalidOptions(
            "loss_px must be finite and positive",
        ));
    }
    if !(opts.function_tolerance >= 0.0 && opts.function_tolerance.is_finite()) {
        return Err(BundleError::InvalidOptions(
            "function_tolerance must be finite and >= 0",
        ));
    }
    if opts.fixed_cameras.is_empty() {
        return Err(BundleError::NoFixedCamera);
    }
    if let Some(&c) = opts.fixed_cameras.iter().find(|&&c| c >= poses.len()) {
        return Err(BundleError::FixedCameraOutOfRange(c));
    }
    if let Some(i) = poses.iter().position(|p| !is_rotation_pose(p)) {
        return Err(BundleError::InvalidPose(i));
    }
    if let Some(i) = points.iter().position(|x| !x.iter().all(|v| v.is_finite())) {
        return Err(BundleError::NonFinitePoint(i));
    }
    for (i, o) in obs.iter().enumerate() {
        if o.camera >= poses.len() || o.point >= points.len() {
            return Err(BundleError::ObservationOutOfRange(i));
        }
        if !(o.uv.x.is_finite() && o.uv.y.is_finite()) {
            return Err(BundleError::NonFiniteObservation(i));
        }
    }
    Ok(())
}

/// Finite translation and a proper rotation matrix (orthonormal to 1e-6, determinant +1).
fn is_rotation_pose(p: &Pose) -> bool {
    p.t.iter().chain(p.r.iter()).all(|v| v.is_finite())
        && (p.r.transpose() * p.r - Matrix3::identity()).norm() < 1e-6
        && p.r.determinant() > 0.0
}
