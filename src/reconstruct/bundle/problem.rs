//! The normal equations of one bundle problem: parameter layout, gauge, Jacobians, damped steps.

use super::*;

/// The current estimate.
#[derive(Clone)]
pub(super) struct State {
    pub(super) poses: Vec<Pose>,
    pub(super) points: Vec<Vector3<f64>>,
    pub(super) intr: Intrinsics,
}

/// Static structure of the problem: parameter slots and observations grouped by point.
pub(super) struct Layout {
    /// Per camera: index of its 6-parameter block in the reduced system, `None` when fixed.
    pub(super) slot: Vec<Option<usize>>,
    /// Number of free cameras.
    pub(super) n_free: usize,
    /// Index in the reduced system of each intrinsic parameter `[f, k1, k2]` that is refined.
    pub(super) intr_slot: [Option<usize>; 3],
    /// Size of the reduced (camera) system.
    pub(super) dim: usize,
    /// CSR over points into `order`.
    pub(super) point_start: Vec<usize>,
    /// Observation indices grouped by point, each group sorted by (camera, index).
    pub(super) order: Vec<usize>,
    /// CSR over points into `entry_slot`: one entry per (point, free camera) pair.
    pub(super) entry_start: Vec<usize>,
    /// Free-camera slot of each entry, increasing within a point.
    pub(super) entry_slot: Vec<usize>,
    /// Per observation: its entry, `None` for a fixed camera.
    pub(super) obs_entry: Vec<Option<usize>>,
    /// Scale gauge: the slot of the constrained camera and the reference centre.
    pub(super) scale_gauge: Option<(usize, Vector3<f64>)>,
}

impl Layout {
    pub(super) fn new(
        poses: &[Pose],
        n_points: usize,
        obs: &[Observation],
        opts: &BundleOptions,
    ) -> Layout {
        let mut slot = vec![Some(0); poses.len()];
        for &c in &opts.fixed_cameras {
            slot[c] = None;
        }
        let mut n_free = 0;
        for s in slot.iter_mut().flatten() {
            *s = n_free;
            n_free += 1;
        }
        let refined = [
            opts.refine_focal,
            opts.refine_distortion,
            opts.refine_distortion,
        ];
        let mut intr_slot = [None; 3];
        let mut dim = 6 * n_free;
        for (slot, _) in intr_slot.iter_mut().zip(refined).filter(|x| x.1) {
            *slot = Some(dim);
            dim += 1;
        }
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
            intr_slot,
            dim,
            point_start,
            order,
            entry_start,
            entry_slot,
            obs_entry,
            scale_gauge,
        }
    }

    pub(super) fn point_obs(&self, p: usize) -> &[usize] {
        &self.order[self.point_start[p]..self.point_start[p + 1]]
    }

    /// (parameter in `[f, k1, k2]`, index in the reduced system) of each refined intrinsic.
    pub(super) fn intr_params(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..3).filter_map(|q| self.intr_slot[q].map(|i| (q, i)))
    }

    fn refines_intrinsics(&self) -> bool {
        self.intr_slot.iter().any(Option::is_some)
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
pub(super) struct Active {
    /// Per observation: in front of its camera and its point is active.
    pub(super) used: Vec<bool>,
    /// Per point: seen in front of at least two distinct cameras.
    pub(super) point: Vec<bool>,
    pub(super) count: usize,
}

impl Active {
    pub(super) fn new(st: &State, obs: &[Observation], l: &Layout) -> Active {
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

/// Gauss–Newton normal equations (IRLS-weighted) at one estimate, split into camera, intrinsic
/// and point blocks. Camera parameters are `[dw, dt]` (see `Pose::retract`), intrinsic ones
/// `[f, k1, k2]` (columns of parameters not refined are zero).
pub(super) struct Normal {
    pub(super) u: Vec<Matrix6<f64>>,
    pub(super) gc: Vec<Vector6<f64>>,
    /// Camera–intrinsic coupling per free camera.
    pub(super) ucf: Vec<Matrix6x3<f64>>,
    pub(super) uff: Matrix3<f64>,
    pub(super) gf: Vector3<f64>,
    pub(super) v: Vec<Matrix3<f64>>,
    pub(super) gp: Vec<Vector3<f64>>,
    /// Camera–point coupling per entry.
    pub(super) w: Vec<Matrix6x3<f64>>,
    /// Point–intrinsic coupling per point.
    pub(super) wf: Vec<Matrix3<f64>>,
    /// Basis change of the scale-gauge camera (last column zero), when there is one.
    pub(super) gauge_basis: Option<(usize, Matrix6<f64>)>,
    /// Robust cost `½ Σ ρ` at this estimate.
    pub(super) cost: f64,
}

impl Normal {
    /// Zeroed buffers for `l` and `n_points` points.
    pub(super) fn new(l: &Layout, n_points: usize) -> Normal {
        Normal {
            u: vec![Matrix6::zeros(); l.n_free],
            gc: vec![Vector6::zeros(); l.n_free],
            ucf: vec![Matrix6x3::zeros(); l.n_free],
            uff: Matrix3::zeros(),
            gf: Vector3::zeros(),
            v: vec![Matrix3::zeros(); n_points],
            gp: vec![Vector3::zeros(); n_points],
            w: vec![Matrix6x3::zeros(); l.entry_slot.len()],
            wf: vec![Matrix3::zeros(); n_points],
            gauge_basis: None,
            cost: 0.0,
        }
    }
}

/// A Levenberg–Marquardt step.
pub(super) struct Step {
    /// Camera and intrinsic update in the reduced-system coordinates.
    pub(super) dc: DVector<f64>,
    pub(super) dp: Vec<Vector3<f64>>,
    /// Cost decrease predicted by the linear model.
    pub(super) predicted: f64,
}

/// Borrowed, read-only problem data.
pub(super) struct Problem<'a> {
    pub(super) obs: &'a [Observation],
    pub(super) layout: &'a Layout,
    pub(super) loss: RobustLoss,
    pub(super) scale: f64,
}

impl Problem<'_> {
    /// Robust cost of the active observations; infinite if any of them is behind its camera or
    /// the focal length is not positive.
    pub(super) fn cost(&self, st: &State, act: &Active) -> f64 {
        if st.intr.f.is_nan() || st.intr.f <= 0.0 {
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
            let r = st.intr.pixel(&xc) - o.uv;
            cost += self.loss.loss(r.norm_squared(), self.scale);
        }
        cost
    }

    /// Fills `n` (allocated by [`Normal::new`]) with the normal equations at `st`.
    pub(super) fn linearize(&self, st: &State, act: &Active, n: &mut Normal) {
        let l = self.layout;
        n.u.fill(Matrix6::zeros());
        n.gc.fill(Vector6::zeros());
        n.ucf.fill(Matrix6x3::zeros());
        (n.uff, n.gf, n.cost) = (Matrix3::zeros(), Vector3::zeros(), 0.0);
        n.gauge_basis = l
            .scale_gauge
            .and_then(|(s, c0)| gauge_basis(st, l, s, &c0).map(|q| (s, q)));
        // Point by point, observations in (camera, index) order: the sums do not depend on
        // the order of `obs`. Blocks of inactive points are left stale and never read.
        for p in (0..st.points.len()).filter(|&p| act.point[p]) {
            (n.v[p], n.gp[p], n.wf[p]) = (Matrix3::zeros(), Vector3::zeros(), Matrix3::zeros());
            n.w[l.entry_start[p]..l.entry_start[p + 1]].fill(Matrix6x3::zeros());
            for &i in l.point_obs(p).iter().filter(|&&i| act.used[i]) {
                self.add_observation(st, i, n);
            }
        }
    }

    /// Adds observation `i` to the normal equations `n`.
    pub(super) fn add_observation(&self, st: &State, i: usize, n: &mut Normal) {
        let l = self.layout;
        let o = &self.obs[i];
        let pose = &st.poses[o.camera];
        let rx = pose.r * st.points[o.point];
        let xc = rx + pose.t;
        let r = st.intr.pixel(&xc) - o.uv;
        let s = r.norm_squared();
        let w = self.loss.weight(s, self.scale);
        n.cost += self.loss.loss(s, self.scale);
        let (a, ji) = jacobians(&st.intr, &xc, &l.intr_slot);
        let jp = a * pose.r;
        let jpw = jp.transpose() * w;
        n.v[o.point] += jpw * jp;
        n.gp[o.point] += jpw * r;
        let intrinsics = l.refines_intrinsics();
        if intrinsics {
            n.uff += ji.transpose() * ji * w;
            n.gf += ji.transpose() * r * w;
            n.wf[o.point] += jpw * ji;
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
        if intrinsics {
            n.ucf[s] += jcw * ji;
        }
    }

    /// Solves the damped normal equations by eliminating the points (Schur complement).
    /// `None` when the reduced system cannot be solved.
    pub(super) fn solve(&self, n: &Normal, act: &Active, lambda: f64) -> Option<Step> {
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
            for (q, fi) in l.intr_params() {
                s.fixed_view_mut::<6, 1>(6 * c, fi)
                    .copy_from(&n.ucf[c].column(q));
            }
        }
        for (q, fi) in l.intr_params() {
            for (q2, fi2) in l.intr_params() {
                s[(fi, fi2)] = n.uff[(q, q2)];
            }
            s[(fi, fi)] += lambda * damping(n.uff[(q, q)]);
            b[fi] = -n.gf[q];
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
        let mut df = Vector3::zeros();
        for (q, fi) in l.intr_params() {
            df[q] = dc[fi];
            predicted += df[q] * (lambda * damping(n.uff[(q, q)]) * df[q] - n.gf[q]);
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
    pub(super) fn eliminate_points(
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
                for (q, fi) in l.intr_params() {
                    let mut col = s.fixed_view_mut::<6, 1>(ce, fi);
                    col -= n.w[e] * vf.column(q);
                }
            }
            let (wvw, wvg) = (n.wf[p].transpose() * vf, vf.transpose() * n.gp[p]);
            for (q, fi) in l.intr_params() {
                for (q2, fi2) in l.intr_params() {
                    s[(fi, fi2)] -= wvw[(q, q2)];
                }
                b[fi] += wvg[q];
            }
        }
        vinv
    }

    /// Writes the estimate `st` moved by `step` into `out`.
    pub(super) fn apply(&self, st: &State, n: &Normal, step: &Step, out: &mut State) {
        let l = self.layout;
        out.poses.copy_from_slice(&st.poses);
        out.points.copy_from_slice(&st.points);
        out.intr = st.intr;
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
        for (q, fi) in l.intr_params() {
            let d = step.dc[fi];
            match q {
                0 => out.intr.f += d,
                1 => out.intr.radial.k1 += d,
                _ => out.intr.radial.k2 += d,
            }
        }
    }
}

/// The pixel's Jacobians at camera point `xc`: by `xc`, and by the intrinsics `[f, k1, k2]`
/// (zero columns for those not in `refined`). With `p = xc/z` and `d = 1 + k1 r² + k2 r⁴` the
/// pixel is `c + f d p`, so `∂/∂p = f (d I + 2 (k1 + 2 k2 r²) p pᵀ)`.
fn jacobians(
    intr: &Intrinsics,
    xc: &Vector3<f64>,
    refined: &[Option<usize>; 3],
) -> (Matrix2x3<f64>, Matrix2x3<f64>) {
    let iz = 1.0 / xc.z;
    let p = Vector2::new(xc.x * iz, xc.y * iz);
    let (f, k) = (intr.f, intr.radial);
    let r2 = p.norm_squared();
    let d = k.factor(r2);
    let m = Matrix2::identity() * d + p * p.transpose() * (2.0 * (k.k1 + 2.0 * k.k2 * r2));
    let dp = Matrix2x3::new(iz, 0.0, -p.x * iz, 0.0, iz, -p.y * iz);
    let mut ji = Matrix2x3::from_columns(&[p * d, p * (f * r2), p * (f * r2 * r2)]);
    for (q, slot) in refined.iter().enumerate() {
        if slot.is_none() {
            ji.column_mut(q).fill(0.0);
        }
    }
    (m * dp * f, ji)
}

/// Marquardt scaling of a diagonal entry.
pub(super) fn damping(d: f64) -> f64 {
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
