//! Sparse bundle adjustment: Levenberg–Marquardt over camera poses, 3-D points and optionally the
//! shared focal length, with the Schur complement on the 3×3 point blocks, analytic Jacobians and
//! a robust loss applied through IRLS weights (no second-order loss correction).
//!
//! The reduced camera system (6 parameters per free camera, plus the focal length) is dense and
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
    DMatrix, DVector, Matrix2x3, Matrix2x6, Matrix3, Matrix6, Matrix6x3, Vector2, Vector3, Vector6,
};

use super::pose::{Intrinsics, Pose};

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

/// Robust loss on the reprojection error norm `r` (pixels) with scale `c = loss_px`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobustLoss {
    /// Plain least squares, `ρ = r²`.
    Squared,
    /// `ρ = r²` for `r ≤ c`, `2cr − c²` beyond.
    Huber,
    /// `ρ = c² ln(1 + r²/c²)`.
    Cauchy,
}

impl RobustLoss {
    /// The loss `ρ(s)` and the IRLS weight `ρ'(s)` of a squared error `s` with scale `c`.
    fn eval(self, s: f64, c: f64) -> (f64, f64) {
        let c2 = c * c;
        match self {
            RobustLoss::Squared => (s, 1.0),
            RobustLoss::Huber if s <= c2 => (s, 1.0),
            RobustLoss::Huber => {
                let r = s.sqrt();
                (2.0 * c * r - c2, c / r)
            }
            RobustLoss::Cauchy => (c2 * (s / c2).ln_1p(), 1.0 / (1.0 + s / c2)),
        }
    }
}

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
    /// Cameras held constant (the gauge); must not be empty.
    pub fixed_cameras: Vec<usize>,
    /// Stop when an accepted step lowers the robust cost by less than this fraction.
    pub function_tolerance: f64,
}

impl Default for BundleOptions {
    /// 50 iterations, Cauchy loss at 2 px, focal fixed, camera 0 fixed, tolerance 1e-6.
    fn default() -> Self {
        BundleOptions {
            max_iterations: 50,
            loss_px: 2.0,
            loss: RobustLoss::Cauchy,
            refine_focal: false,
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

/// Refines `poses`, `points` and (with `refine_focal`) `intr.f` in place to minimise the robust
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
        f: intr.f,
    };
    let mut active = Active::new(&state, obs, &layout);
    if active.count == 0 {
        return Err(BundleError::Underconstrained);
    }
    let problem = Problem {
        obs,
        layout: &layout,
        intr: *intr,
        loss: opts.loss,
        scale: opts.loss_px,
    };
    let initial_rmse_px = rmse(&residuals_px(poses, points, intr, obs));
    let mut normal = Normal::new(&layout, points.len());
    problem.linearize(&state, &active, &mut normal);
    let mut candidate = state.clone();
    let mut lambda = INITIAL_LAMBDA;
    let mut nu = 2.0;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < opts.max_iterations {
        if normal.cost <= 0.0 {
            converged = true;
            break;
        }
        iterations += 1;
        let step = problem.solve(&normal, &active, lambda);
        let Some(step) = step.filter(|s| s.predicted.is_finite()) else {
            (lambda, nu) = (lambda * nu, nu * 2.0);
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
            lambda *= (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0);
            nu = 2.0;
            active = Active::new(&state, obs, &layout);
            problem.linearize(&state, &active, &mut normal);
            if relative < opts.function_tolerance {
                converged = true;
                break;
            }
        } else {
            (lambda, nu) = (lambda * nu, nu * 2.0);
            if lambda > MAX_LAMBDA {
                converged = true;
                break;
            }
        }
    }
    poses.copy_from_slice(&state.poses);
    points.copy_from_slice(&state.points);
    intr.f = state.f;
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
    if !(intr.f > 0.0 && intr.f.is_finite() && intr.cx.is_finite() && intr.cy.is_finite()) {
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

/// The current estimate.
#[derive(Clone)]
struct State {
    poses: Vec<Pose>,
    points: Vec<Vector3<f64>>,
    f: f64,
}

/// Static structure of the problem: parameter slots and observations grouped by point.
struct Layout {
    /// Per camera: index of its 6-parameter block in the reduced system, `None` when fixed.
    slot: Vec<Option<usize>>,
    /// Number of free cameras.
    n_free: usize,
    /// Index of the focal parameter in the reduced system.
    focal: Option<usize>,
    /// Size of the reduced (camera) system.
    dim: usize,
    /// CSR over points into `order`.
    point_start: Vec<usize>,
    /// Observation indices grouped by point, each group sorted by (camera, index).
    order: Vec<usize>,
    /// CSR over points into `entry_slot`: one entry per (point, free camera) pair.
    entry_start: Vec<usize>,
    /// Free-camera slot of each entry, increasing within a point.
    entry_slot: Vec<usize>,
    /// Per observation: its entry, `None` for a fixed camera.
    obs_entry: Vec<Option<usize>>,
    /// Scale gauge: the slot of the constrained camera and the reference centre.
    scale_gauge: Option<(usize, Vector3<f64>)>,
}

impl Layout {
    fn new(poses: &[Pose], n_points: usize, obs: &[Observation], opts: &BundleOptions) -> Layout {
        let mut slot = vec![Some(0); poses.len()];
        for &c in &opts.fixed_cameras {
            slot[c] = None;
        }
        let mut n_free = 0;
        for s in slot.iter_mut().flatten() {
            *s = n_free;
            n_free += 1;
        }
        let focal = opts.refine_focal.then_some(6 * n_free);
        let dim = 6 * n_free + usize::from(opts.refine_focal);
        let mut order: Vec<usize> = (0..obs.len()).collect();
        order.sort_unstable_by_key(|&i| (obs[i].point, obs[i].camera, i));
        let mut point_start = vec![0; n_points + 1];
        for o in obs {
            point_start[o.point + 1] += 1;
        }
        for p in 0..n_points {
            point_start[p + 1] += point_start[p];
        }
        let mut entry_start = vec![0; n_points + 1];
        let mut entry_slot = Vec::new();
        let mut obs_entry = vec![None; obs.len()];
        for p in 0..n_points {
            for &i in &order[point_start[p]..point_start[p + 1]] {
                let Some(s) = slot[obs[i].camera] else {
                    continue;
                };
                if entry_slot.len() == entry_start[p] || entry_slot.last() != Some(&s) {
                    entry_slot.push(s);
                }
                obs_entry[i] = Some(entry_slot.len() - 1);
            }
            entry_start[p + 1] = entry_slot.len();
        }
        let scale_gauge = scale_gauge(poses, &slot, &opts.fixed_cameras);
        Layout {
            slot,
            n_free,
            focal,
            dim,
            point_start,
            order,
            entry_start,
            entry_slot,
            obs_entry,
            scale_gauge,
        }
    }

    fn point_obs(&self, p: usize) -> &[usize] {
        &self.order[self.point_start[p]..self.point_start[p + 1]]
    }
}

/// When the fixed cameras share one centre, the slot of the free camera farthest from it and
/// that centre; `None` when the fixed cameras already fix the scale or all centres coincide.
fn scale_gauge(
    poses: &[Pose],
    slot: &[Option<usize>],
    fixed: &[usize],
) -> Option<(usize, Vector3<f64>)> {
    let c0 = poses[*fixed.first()?].center();
    let spread = |c: usize| (poses[c].center() - c0).norm();
    let fixed_spread = fixed.iter().map(|&c| spread(c)).fold(0.0, f64::max);
    let mut best: Option<(usize, f64)> = None;
    for (c, s) in slot.iter().enumerate() {
        if let Some(s) = s {
            let d = spread(c);
            if best.is_none_or(|(_, bd)| d > bd) {
                best = Some((*s, d));
            }
        }
    }
    let (s, d) = best?;
    (d > 0.0 && fixed_spread <= SCALE_GAUGE_SPREAD * d).then_some((s, c0))
}

/// Which observations enter the cost this iteration.
struct Active {
    /// Per observation: in front of its camera and its point is active.
    used: Vec<bool>,
    /// Per point: seen in front of at least two distinct cameras.
    point: Vec<bool>,
    count: usize,
}

impl Active {
    fn new(st: &State, obs: &[Observation], l: &Layout) -> Active {
        let front: Vec<bool> = obs
            .iter()
            .map(|o| st.poses[o.camera].apply(&st.points[o.point]).z > MIN_DEPTH)
            .collect();
        let mut used = vec![false; obs.len()];
        let mut point = vec![false; st.points.len()];
        let mut count = 0;
        for (p, flag) in point.iter_mut().enumerate() {
            let group = l.point_obs(p);
            let mut cams = group.iter().filter(|&&i| front[i]).map(|&i| obs[i].camera);
            let first = cams.next();
            *flag = first.is_some_and(|c0| cams.any(|c| c != c0));
            if *flag {
                for &i in group.iter().filter(|&&i| front[i]) {
                    used[i] = true;
                    count += 1;
                }
            }
        }
        Active { used, point, count }
    }
}

/// Gauss–Newton normal equations (IRLS-weighted) at one estimate, split into camera, focal and
/// point blocks. Camera parameters are `[dw, dt]` (see `Pose::retract`).
struct Normal {
    u: Vec<Matrix6<f64>>,
    gc: Vec<Vector6<f64>>,
    /// Camera–focal coupling per free camera.
    ucf: Vec<Vector6<f64>>,
    uff: f64,
    gf: f64,
    v: Vec<Matrix3<f64>>,
    gp: Vec<Vector3<f64>>,
    /// Camera–point coupling per entry.
    w: Vec<Matrix6x3<f64>>,
    /// Focal–point coupling per point.
    wf: Vec<Vector3<f64>>,
    /// Basis change of the scale-gauge camera (last column zero), when there is one.
    gauge_basis: Option<(usize, Matrix6<f64>)>,
    /// Robust cost `½ Σ ρ` at this estimate.
    cost: f64,
}

impl Normal {
    /// Zeroed buffers for `l` and `n_points` points.
    fn new(l: &Layout, n_points: usize) -> Normal {
        Normal {
            u: vec![Matrix6::zeros(); l.n_free],
            gc: vec![Vector6::zeros(); l.n_free],
            ucf: vec![Vector6::zeros(); l.n_free],
            uff: 0.0,
            gf: 0.0,
            v: vec![Matrix3::zeros(); n_points],
            gp: vec![Vector3::zeros(); n_points],
            w: vec![Matrix6x3::zeros(); l.entry_slot.len()],
            wf: vec![Vector3::zeros(); n_points],
            gauge_basis: None,
            cost: 0.0,
        }
    }
}

/// A Levenberg–Marquardt step.
struct Step {
    /// Camera and focal update in the reduced-system coordinates.
    dc: DVector<f64>,
    dp: Vec<Vector3<f64>>,
    /// Cost decrease predicted by the linear model.
    predicted: f64,
}

/// Borrowed, read-only problem data.
struct Problem<'a> {
    obs: &'a [Observation],
    layout: &'a Layout,
    intr: Intrinsics,
    loss: RobustLoss,
    scale: f64,
}

impl Problem<'_> {
    /// Robust cost of the active observations; infinite if any of them is behind its camera or
    /// the focal length is not positive.
    fn cost(&self, st: &State, act: &Active) -> f64 {
        if st.f.is_nan() || st.f <= 0.0 {
            return f64::INFINITY;
        }
        let mut cost = 0.0;
        for o in self
            .layout
            .order
            .iter()
            .filter(|&&i| act.used[i])
            .map(|&i| &self.obs[i])
        {
            let xc = st.poses[o.camera].apply(&st.points[o.point]);
            if xc.z <= MIN_DEPTH {
                return f64::INFINITY;
            }
            let r = self.pixel(st.f, &xc) - o.uv;
            cost += 0.5 * self.loss.eval(r.norm_squared(), self.scale).0;
        }
        cost
    }

    fn pixel(&self, f: f64, xc: &Vector3<f64>) -> Vector2<f64> {
        Vector2::new(
            self.intr.cx + f * xc.x / xc.z,
            self.intr.cy + f * xc.y / xc.z,
        )
    }

    /// Fills `n` (allocated by [`Normal::new`]) with the normal equations at `st`.
    fn linearize(&self, st: &State, act: &Active, n: &mut Normal) {
        let l = self.layout;
        n.u.fill(Matrix6::zeros());
        n.gc.fill(Vector6::zeros());
        n.ucf.fill(Vector6::zeros());
        (n.uff, n.gf, n.cost) = (0.0, 0.0, 0.0);
        n.gauge_basis = l
            .scale_gauge
            .and_then(|(s, c0)| gauge_basis(st, l, s, &c0).map(|q| (s, q)));
        // Point by point, observations in (camera, index) order: the sums do not depend on
        // the order of `obs`. Blocks of inactive points are left stale and never read.
        for p in (0..st.points.len()).filter(|&p| act.point[p]) {
            (n.v[p], n.gp[p], n.wf[p]) = (Matrix3::zeros(), Vector3::zeros(), Vector3::zeros());
            n.w[l.entry_start[p]..l.entry_start[p + 1]].fill(Matrix6x3::zeros());
            for &i in l.point_obs(p).iter().filter(|&&i| act.used[i]) {
                self.add_observation(st, i, n);
            }
        }
    }

    /// Adds observation `i` to the normal equations `n`.
    fn add_observation(&self, st: &State, i: usize, n: &mut Normal) {
        let l = self.layout;
        let o = &self.obs[i];
        let pose = &st.poses[o.camera];
        let rx = pose.r * st.points[o.point];
        let xc = rx + pose.t;
        let (iz, f) = (1.0 / xc.z, st.f);
        let proj = Vector2::new(xc.x * iz, xc.y * iz);
        let r = self.pixel(f, &xc) - o.uv;
        let (rho, w) = self.loss.eval(r.norm_squared(), self.scale);
        n.cost += 0.5 * rho;
        let a = Matrix2x3::new(f * iz, 0.0, -f * proj.x * iz, 0.0, f * iz, -f * proj.y * iz);
        let jp = a * pose.r;
        let jpw = jp.transpose() * w;
        n.v[o.point] += jpw * jp;
        n.gp[o.point] += jpw * r;
        if self.layout.focal.is_some() {
            n.uff += w * proj.norm_squared();
            n.gf += w * proj.dot(&r);
            n.wf[o.point] += jpw * proj;
        }
        let (Some(s), Some(e)) = (l.slot[o.camera], l.obs_entry[i]) else {
            return;
        };
        let mut jc = Matrix2x6::zeros();
        jc.fixed_view_mut::<2, 3>(0, 0)
            .copy_from(&(-a * rx.cross_matrix()));
        jc.fixed_view_mut::<2, 3>(0, 3).copy_from(&a);
        if let Some((gs, q)) = &n.gauge_basis
            && *gs == s
        {
            jc *= q;
        }
        let jcw = jc.transpose() * w;
        n.u[s] += jcw * jc;
        n.gc[s] += jcw * r;
        n.w[e] += jcw * jp;
        if self.layout.focal.is_some() {
            n.ucf[s] += jcw * proj;
        }
    }

    /// Solves the damped normal equations by eliminating the points (Schur complement).
    /// `None` when the reduced system cannot be solved.
    fn solve(&self, n: &Normal, act: &Active, lambda: f64) -> Option<Step> {
        let l = self.layout;
        let mut s = DMatrix::<f64>::zeros(l.dim, l.dim);
        let mut b = DVector::<f64>::zeros(l.dim);
        for c in 0..l.n_free {
            let mut u = n.u[c];
            for k in 0..6 {
                u[(k, k)] += lambda * damping(n.u[c][(k, k)]);
            }
            s.fixed_view_mut::<6, 6>(6 * c, 6 * c).copy_from(&u);
            b.fixed_rows_mut::<6>(6 * c).copy_from(&(-n.gc[c]));
            if let Some(fi) = l.focal {
                s.fixed_view_mut::<6, 1>(6 * c, fi).copy_from(&n.ucf[c]);
            }
        }
        if let Some(fi) = l.focal {
            s[(fi, fi)] = n.uff + lambda * damping(n.uff);
            b[fi] = -n.gf;
        }
        let vinv = self.eliminate_points(n, act, lambda, &mut s, &mut b);
        for i in 0..l.dim {
            for j in i + 1..l.dim {
                s[(j, i)] = s[(i, j)];
            }
        }
        let dc = if l.dim == 0 {
            b.clone()
        } else {
            match s.clone().cholesky() {
                Some(ch) => ch.solve(&b),
                None => s.clone().lu().solve(&b)?,
            }
        };
        if !dc.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut predicted = 0.0;
        for c in 0..l.n_free {
            let d = dc.fixed_rows::<6>(6 * c);
            for k in 0..6 {
                let dk = lambda * damping(n.u[c][(k, k)]);
                predicted += d[k] * (dk * d[k] - n.gc[c][k]);
            }
        }
        let df = l.focal.map_or(0.0, |fi| dc[fi]);
        if l.focal.is_some() {
            predicted += df * (lambda * damping(n.uff) * df - n.gf);
        }
        let mut dp = vec![Vector3::zeros(); n.v.len()];
        for (p, vi) in vinv.iter().enumerate() {
            let Some(vi) = vi else { continue };
            let mut rhs = -n.gp[p] - n.wf[p] * df;
            for e in l.entry_start[p]..l.entry_start[p + 1] {
                rhs -= n.w[e].transpose() * dc.fixed_rows::<6>(6 * l.entry_slot[e]);
            }
            let d = vi * rhs;
            for k in 0..3 {
                predicted += d[k] * (lambda * damping(n.v[p][(k, k)]) * d[k] - n.gp[p][k]);
            }
            dp[p] = d;
        }
        Some(Step {
            dc,
            dp,
            predicted: 0.5 * predicted,
        })
    }

    /// Subtracts every active point's contribution from the upper triangle of the reduced
    /// system; returns the damped inverse point blocks (`None`: point held fixed this step).
    fn eliminate_points(
        &self,
        n: &Normal,
        act: &Active,
        lambda: f64,
        s: &mut DMatrix<f64>,
        b: &mut DVector<f64>,
    ) -> Vec<Option<Matrix3<f64>>> {
        let l = self.layout;
        let mut vinv = vec![None; n.v.len()];
        for p in (0..n.v.len()).filter(|&p| act.point[p]) {
            let mut v = n.v[p];
            for k in 0..3 {
                v[(k, k)] += lambda * damping(n.v[p][(k, k)]);
            }
            let Some(vi) = v.cholesky().map(|c| c.inverse()) else {
                continue;
            };
            vinv[p] = Some(vi);
            let entries = l.entry_start[p]..l.entry_start[p + 1];
            let vf = vi * n.wf[p];
            for e in entries.clone() {
                let t = n.w[e] * vi;
                let ce = 6 * l.entry_slot[e];
                let mut bv = b.fixed_rows_mut::<6>(ce);
                bv += t * n.gp[p];
                for e2 in e..entries.end {
                    let c2 = 6 * l.entry_slot[e2];
                    let mut blk = s.fixed_view_mut::<6, 6>(ce, c2);
                    blk -= t * n.w[e2].transpose();
                }
                if let Some(fi) = l.focal {
                    let mut col = s.fixed_view_mut::<6, 1>(ce, fi);
                    col -= n.w[e] * vf;
                }
            }
            if let Some(fi) = l.focal {
                s[(fi, fi)] -= n.wf[p].dot(&vf);
                b[fi] += vf.dot(&n.gp[p]);
            }
        }
        vinv
    }

    /// Writes the estimate `st` moved by `step` into `out`.
    fn apply(&self, st: &State, n: &Normal, step: &Step, out: &mut State) {
        let l = self.layout;
        out.poses.copy_from_slice(&st.poses);
        out.points.copy_from_slice(&st.points);
        out.f = st.f;
        for (pose, s) in out.poses.iter_mut().zip(&l.slot) {
            let Some(s) = *s else { continue };
            let mut d: Vector6<f64> = step.dc.fixed_rows::<6>(6 * s).into_owned();
            if let Some((gs, q)) = &n.gauge_basis
                && *gs == s
            {
                d = q * d;
            }
            *pose = pose.retract(
                &d.fixed_rows::<3>(0).into_owned(),
                &d.fixed_rows::<3>(3).into_owned(),
            );
        }
        for (x, d) in out.points.iter_mut().zip(&step.dp) {
            *x += d;
        }
        if let Some(fi) = l.focal {
            out.f += step.dc[fi];
        }
    }
}

/// Marquardt scaling of a diagonal entry.
fn damping(d: f64) -> f64 {
    d.clamp(MIN_DIAG, MAX_DIAG)
}

/// Orthonormal basis (columns 0..5, column 5 zeroed) of the camera updates `[dw, dt]` that keep
/// the distance between the camera in `slot` and `c0` constant to first order.
fn gauge_basis(st: &State, l: &Layout, slot: usize, c0: &Vector3<f64>) -> Option<Matrix6<f64>> {
    let cam = l.slot.iter().position(|s| *s == Some(slot))?;
    let pose = &st.poses[cam];
    // d|c − c0|² ∝ a·(dt + t × dw) with a = r (c − c0).
    let a = pose.r * (pose.center() - c0);
    let mut n = Vector6::zeros();
    n.fixed_rows_mut::<3>(0).copy_from(&a.cross(&pose.t));
    n.fixed_rows_mut::<3>(3).copy_from(&a);
    let norm = n.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return None;
    }
    n /= norm;
    // Householder reflection taking e5 to ±n: its other columns span n⊥.
    let mut v = if n[5] <= 0.0 { -n } else { n };
    v[5] += 1.0;
    let mut q = Matrix6::identity() - v * v.transpose() * (2.0 / v.norm_squared());
    q.column_mut(5).fill(0.0);
    Some(q)
}

#[cfg(test)]
mod tests {
    use super::super::pose::{exp_so3, rotation_angle_deg};
    use super::*;
    use nalgebra::{Matrix3, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const ORBIT_RADIUS: f64 = 10.0;
    /// Largest distance between two camera centres of the orbit.
    const EXTENT: f64 = 2.0 * ORBIT_RADIUS;

    struct Scene {
        poses: Vec<Pose>,
        points: Vec<Vector3<f64>>,
        intr: Intrinsics,
        obs: Vec<Observation>,
        outlier: Vec<bool>,
    }

    fn gauss(rng: &mut ChaCha8Rng) -> f64 {
        let u: f64 = rng.random::<f64>().max(1e-300);
        let v: f64 = rng.random();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        Vector3::new(gauss(rng), gauss(rng), gauss(rng)).normalize()
    }

    /// World-to-camera rotation of a camera at `c` looking at the origin, world z up.
    fn look_at(c: &Vector3<f64>) -> Matrix3<f64> {
        let z = (-c).normalize();
        let x = z.cross(&Vector3::z()).normalize();
        let y = z.cross(&x);
        Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()])
    }

    /// `n_cams` cameras on a circle around `n_points` points in a cube of half-width 3; each
    /// point seen by `per_point` random cameras (all when `None`), noise `sigma` px per
    /// coordinate, a fraction `outliers` of the observations moved 20 px.
    fn scene(
        n_cams: usize,
        n_points: usize,
        per_point: Option<usize>,
        sigma: f64,
        outliers: f64,
        seed: u64,
    ) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let intr = Intrinsics {
            f: 800.0,
            cx: 640.0,
            cy: 480.0,
        };
        let poses: Vec<Pose> = (0..n_cams)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n_cams as f64;
                let c = Vector3::new(ORBIT_RADIUS * a.cos(), ORBIT_RADIUS * a.sin(), 3.0);
                Pose::from_center(look_at(&c), c)
            })
            .collect();
        let points: Vec<Vector3<f64>> = (0..n_points)
            .map(|_| Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0)))
            .collect();
        let mut obs = Vec::new();
        let mut outlier = Vec::new();
        for (p, x) in points.iter().enumerate() {
            let mut cams: Vec<usize> = (0..n_cams).collect();
            if let Some(k) = per_point {
                for i in 0..k {
                    let j = rng.random_range(i..n_cams);
                    cams.swap(i, j);
                }
                cams.truncate(k);
            }
            for c in cams {
                let mut uv = intr.project(&poses[c].apply(x)).expect("in front");
                uv += Vector2::new(gauss(&mut rng), gauss(&mut rng)) * sigma;
                let bad = rng.random::<f64>() < outliers;
                if bad {
                    let a = rng.random_range(0.0..std::f64::consts::TAU);
                    uv += Vector2::new(a.cos(), a.sin()) * 20.0;
                }
                obs.push(Observation {
                    camera: c,
                    point: p,
                    uv,
                });
                outlier.push(bad);
            }
        }
        Scene {
            poses,
            points,
            intr,
            obs,
            outlier,
        }
    }

    /// Rotates every camera but the first by 1° and moves its centre and every point by 2 % of
    /// the scene extent.
    fn perturb(s: &Scene, seed: u64) -> (Vec<Pose>, Vec<Vector3<f64>>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut poses = s.poses.clone();
        for p in poses.iter_mut().skip(1) {
            let r = exp_so3(&(unit(&mut rng) * 1f64.to_radians())) * p.r;
            *p = Pose::from_center(r, p.center() + unit(&mut rng) * 0.02 * EXTENT);
        }
        let points = s
            .points
            .iter()
            .map(|x| x + unit(&mut rng) * 0.02 * EXTENT)
            .collect();
        (poses, points)
    }

    /// Similarity (scale, rotation, translation) taking `src` onto `dst` in least squares.
    fn umeyama(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> (f64, Matrix3<f64>, Vector3<f64>) {
        let n = src.len() as f64;
        let ms = src.iter().sum::<Vector3<f64>>() / n;
        let md = dst.iter().sum::<Vector3<f64>>() / n;
        let mut cov = Matrix3::zeros();
        let mut var = 0.0;
        for (s, d) in src.iter().zip(dst) {
            cov += (d - md) * (s - ms).transpose();
            var += (s - ms).norm_squared();
        }
        let svd = cov.svd(true, true);
        let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v"));
        let mut sign = Matrix3::identity();
        if (u * vt).determinant() < 0.0 {
            sign[(2, 2)] = -1.0;
        }
        let r = u * sign * vt;
        let scale = (Matrix3::from_diagonal(&svd.singular_values) * sign).trace() / var;
        (scale, r, md - scale * r * ms)
    }

    /// Largest camera-centre error (after similarity alignment) and rotation error in degrees.
    fn pose_errors(est: &[Pose], truth: &[Pose]) -> (f64, f64) {
        let ce: Vec<_> = est.iter().map(Pose::center).collect();
        let ct: Vec<_> = truth.iter().map(Pose::center).collect();
        let (s, r, t) = umeyama(&ce, &ct);
        let centre = ce
            .iter()
            .zip(&ct)
            .map(|(e, g)| (s * r * e + t - g).norm())
            .fold(0.0, f64::max);
        let rot = est
            .iter()
            .zip(truth)
            .map(|(e, g)| rotation_angle_deg(&(e.r * r.transpose()), &g.r))
            .fold(0.0, f64::max);
        (centre, rot)
    }

    fn inlier_rmse(s: &Scene, poses: &[Pose], points: &[Vector3<f64>], intr: &Intrinsics) -> f64 {
        let r = residuals_px(poses, points, intr, &s.obs);
        let inl: Vec<f64> = r
            .iter()
            .zip(&s.outlier)
            .filter(|(_, o)| !**o)
            .map(|(r, _)| *r)
            .collect();
        (inl.iter().map(|x| x * x).sum::<f64>() / inl.len() as f64).sqrt()
    }

    #[test]
    fn recovers_orbit_with_noise_and_outliers() {
        let s = scene(16, 2000, Some(12), 0.5, 0.05, 1);
        let (mut poses, mut points) = perturb(&s, 2);
        let mut intr = s.intr;
        let rep = bundle_adjust(
            &mut poses,
            &mut points,
            &mut intr,
            &s.obs,
            &BundleOptions::default(),
        )
        .expect("ok");
        let rmse = inlier_rmse(&s, &poses, &points, &intr);
        let (centre, rot) = pose_errors(&poses, &s.poses);
        eprintln!(
            "{rep:?} inlier rmse {rmse:.4} px, centre {:.5} of extent, rot {rot:.4} deg",
            centre / EXTENT
        );
        let floor = inlier_rmse(&s, &s.poses, &s.points, &s.intr);
        assert!(rep.converged && rep.initial_rmse_px > 10.0);
        assert!(
            rmse < 0.7 && rmse < floor,
            "inlier rmse {rmse}, at the truth {floor}"
        );
        assert!(centre < 0.005 * EXTENT, "centre error {centre}");
        assert!(rot < 0.1, "rotation error {rot}");
    }

    #[test]
    fn refines_focal() {
        let s = scene(16, 2000, Some(12), 0.5, 0.05, 3);
        let (mut poses, mut points) = perturb(&s, 4);
        let mut intr = Intrinsics {
            f: s.intr.f * 1.1,
            ..s.intr
        };
        let opts = BundleOptions {
            refine_focal: true,
            ..BundleOptions::default()
        };
        let rep = bundle_adjust(&mut poses, &mut points, &mut intr, &s.obs, &opts).expect("ok");
        let (centre, rot) = pose_errors(&poses, &s.poses);
        let rmse = inlier_rmse(&s, &poses, &points, &intr);
        eprintln!(
            "{rep:?} f {:.3} rmse {rmse:.4} centre {:.5} rot {rot:.4}",
            intr.f,
            centre / EXTENT
        );
        assert!((intr.f / s.intr.f - 1.0).abs() < 0.01, "focal {}", intr.f);
        assert!(rmse < 0.7 && centre < 0.005 * EXTENT && rot < 0.1);
    }

    #[test]
    fn huber_and_two_fixed_cameras() {
        let s = scene(16, 2000, Some(12), 0.5, 0.05, 5);
        let (mut poses, mut points) = perturb(&s, 6);
        poses[8] = s.poses[8];
        let mut intr = s.intr;
        let opts = BundleOptions {
            loss: RobustLoss::Huber,
            fixed_cameras: vec![0, 8],
            ..BundleOptions::default()
        };
        let rep = bundle_adjust(&mut poses, &mut points, &mut intr, &s.obs, &opts).expect("ok");
        let (centre, rot) = pose_errors(&poses, &s.poses);
        let rmse = inlier_rmse(&s, &poses, &points, &intr);
        eprintln!(
            "huber {rep:?} rmse {rmse:.4} centre {:.5} rot {rot:.4}",
            centre / EXTENT
        );
        assert_eq!((poses[0], poses[8]), (s.poses[0], s.poses[8]));
        assert!(rmse < 0.75 && centre < 0.01 * EXTENT && rot < 0.2);
    }

    #[test]
    fn single_fixed_camera_keeps_scale() {
        let s = scene(16, 500, None, 0.5, 0.0, 7);
        let (mut poses, mut points) = perturb(&s, 8);
        let dist = |p: &[Pose], i: usize| (p[i].center() - p[0].center()).norm();
        let far = (1..16)
            .max_by(|&a, &b| dist(&poses, a).total_cmp(&dist(&poses, b)))
            .expect("cameras");
        let before = dist(&poses, far);
        let mut intr = s.intr;
        let opts = BundleOptions {
            loss: RobustLoss::Squared,
            ..BundleOptions::default()
        };
        let rep = bundle_adjust(&mut poses, &mut points, &mut intr, &s.obs, &opts).expect("ok");
        let drift = dist(&poses, far) / before - 1.0;
        eprintln!("scale {rep:?} drift {drift:.2e}");
        assert!(rep.converged);
        assert_eq!(poses[0], s.poses[0]);
        assert!(drift.abs() < 1e-3);
    }

    #[test]
    fn independent_of_observation_order() {
        let s = scene(16, 300, Some(6), 0.5, 0.05, 9);
        let (poses0, points0) = perturb(&s, 10);
        let opts = BundleOptions {
            refine_focal: true,
            ..BundleOptions::default()
        };
        let run = |obs: &[Observation]| {
            let (mut poses, mut points, mut intr) = (poses0.clone(), points0.clone(), s.intr);
            bundle_adjust(&mut poses, &mut points, &mut intr, obs, &opts).expect("ok");
            (poses, points, intr)
        };
        let (pa, xa, ia) = run(&s.obs);
        let mut shuffled = s.obs.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for i in (1..shuffled.len()).rev() {
            shuffled.swap(i, rng.random_range(0..=i));
        }
        let (pb, xb, ib) = run(&shuffled);
        assert!((ia.f - ib.f).abs() < 1e-6);
        for (a, b) in pa.iter().zip(&pb) {
            assert!((a.r - b.r).norm() < 1e-8 && (a.t - b.t).norm() < 1e-7);
        }
        assert!(xa.iter().zip(&xb).all(|(a, b)| (a - b).norm() < 1e-7));
    }

    #[test]
    fn skips_points_behind_or_seen_once() {
        let mut s = scene(8, 200, None, 0.0, 0.0, 12);
        // A point behind camera 0 but in front of cameras 3 and 5, and a point seen only once.
        let behind = s.poses[0].center() * 1.5;
        let single = Vector3::new(0.5, 0.5, 0.5);
        s.points.extend([behind, single]);
        for (c, p) in [(0, 200), (3, 200), (5, 200), (2, 201)] {
            let xc = s.poses[c].apply(&s.points[p]);
            let uv = if xc.z > 0.0 {
                s.intr.project(&xc).expect("front")
            } else {
                Vector2::new(100.0, 100.0)
            };
            s.obs.push(Observation {
                camera: c,
                point: p,
                uv,
            });
        }
        let (mut poses, mut points) = perturb(&s, 13);
        points[201] = single + Vector3::new(0.1, 0.0, 0.0);
        let moved_single = points[201];
        let mut intr = s.intr;
        let rep = bundle_adjust(
            &mut poses,
            &mut points,
            &mut intr,
            &s.obs,
            &BundleOptions::default(),
        )
        .expect("ok");
        let r = residuals_px(&poses, &points, &intr, &s.obs);
        assert_eq!(rep.observations_used, s.obs.len() - 2);
        assert_eq!(points[201], moved_single);
        assert!(r[r.len() - 4].is_infinite() && r[r.len() - 1] > 1.0);
        let max = r[..r.len() - 1]
            .iter()
            .filter(|v| v.is_finite())
            .fold(0.0, |a: f64, v| a.max(*v));
        assert!(max < 1e-3, "largest residual {max}");
    }

    #[test]
    fn degenerate_input_is_an_error() {
        let s = scene(4, 20, None, 0.0, 0.0, 14);
        let opts = BundleOptions::default();
        let run = |poses: &[Pose],
                   points: &[Vector3<f64>],
                   intr: Intrinsics,
                   obs: &[Observation],
                   opts: &BundleOptions| {
            let (mut poses, mut points, mut i) = (poses.to_vec(), points.to_vec(), intr);
            bundle_adjust(&mut poses, &mut points, &mut i, obs, opts)
        };
        let (p, x, k, o) = (&s.poses, &s.points, s.intr, &s.obs);
        assert_eq!(run(p, x, k, &[], &opts), Err(BundleError::NoObservations));
        let mut bad = o.clone();
        bad[3].camera = 4;
        assert_eq!(
            run(p, x, k, &bad, &opts),
            Err(BundleError::ObservationOutOfRange(3))
        );
        bad[3] = Observation { point: 20, ..o[3] };
        assert_eq!(
            run(p, x, k, &bad, &opts),
            Err(BundleError::ObservationOutOfRange(3))
        );
        bad[3] = Observation {
            uv: Vector2::new(f64::NAN, 0.0),
            ..o[3]
        };
        assert_eq!(
            run(p, x, k, &bad, &opts),
            Err(BundleError::NonFiniteObservation(3))
        );
        let mut xn = x.clone();
        xn[5].y = f64::INFINITY;
        assert_eq!(
            run(p, &xn, k, o, &opts),
            Err(BundleError::NonFinitePoint(5))
        );
        let mut pn = p.clone();
        pn[2].r[(0, 0)] = 2.0;
        assert_eq!(run(&pn, x, k, o, &opts), Err(BundleError::InvalidPose(2)));
        assert_eq!(
            run(p, x, Intrinsics { f: 0.0, ..k }, o, &opts),
            Err(BundleError::InvalidIntrinsics)
        );
        let no_fix = BundleOptions {
            fixed_cameras: vec![],
            ..BundleOptions::default()
        };
        assert_eq!(run(p, x, k, o, &no_fix), Err(BundleError::NoFixedCamera));
        let far_fix = BundleOptions {
            fixed_cameras: vec![0, 9],
            ..BundleOptions::default()
        };
        assert_eq!(
            run(p, x, k, o, &far_fix),
            Err(BundleError::FixedCameraOutOfRange(9))
        );
        let nan_loss = BundleOptions {
            loss_px: f64::NAN,
            ..BundleOptions::default()
        };
        assert!(matches!(
            run(p, x, k, o, &nan_loss),
            Err(BundleError::InvalidOptions(_))
        ));
        let one_cam: Vec<_> = o.iter().filter(|ob| ob.camera == 1).copied().collect();
        assert_eq!(
            run(p, x, k, &one_cam, &opts),
            Err(BundleError::Underconstrained)
        );
        let flipped: Vec<Pose> = p.iter().map(|q| Pose { r: q.r, t: -q.t }).collect();
        assert_eq!(
            run(&flipped, x, k, o, &opts),
            Err(BundleError::Underconstrained)
        );
        let same = vec![Vector3::new(0.0, 0.0, 0.0); 20];
        let mut coincident = p.clone();
        coincident.iter_mut().for_each(|q| *q = p[0]);
        assert!(run(&coincident, &same, k, o, &opts).is_ok());
    }

    #[test]
    #[ignore = "timing; run with --ignored --nocapture in release"]
    fn timing() {
        for (cams, pts, per_point) in [(16, 5000, 8), (100, 20000, 5)] {
            let s = scene(cams, pts, Some(per_point), 0.5, 0.05, 15);
            let (mut poses, mut points) = perturb(&s, 16);
            let mut intr = s.intr;
            let opts = BundleOptions {
                max_iterations: 20,
                function_tolerance: 0.0,
                ..BundleOptions::default()
            };
            let t0 = std::time::Instant::now();
            let rep = bundle_adjust(&mut poses, &mut points, &mut intr, &s.obs, &opts).expect("ok");
            let secs = t0.elapsed().as_secs_f64();
            eprintln!(
                "{cams} cameras, {pts} points, {} obs: {rep:?} in {secs:.3} s",
                s.obs.len()
            );
        }
    }
}
