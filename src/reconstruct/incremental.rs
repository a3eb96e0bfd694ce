//! Incremental registration: the initial pair, then each next frame by PnP, new points by
//! triangulation, bundle adjustment after every step; the sparse model densification starts from.

use super::bundle::{BundleOptions, Observation, bundle_adjust};
use super::features::{Features, hamming};
use super::pose::{Intrinsics, Pose};
use super::solvers::{
    RansacOptions, pnp_ransac, refine_pose, triangulate, triangulation_angle_deg,
};
use super::tracks::Tracks;
use nalgebra::{Vector2, Vector3};

/// A verified pair: inlier matches and, when the pair has parallax, its relative pose.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct PairGeometry {
    pub frames: (usize, usize),
    pub inliers: Vec<(usize, usize)>,
    /// Pose of the second frame with the first at the identity, |t| = 1.
    pub relative: Option<Pose>,
    /// Median triangulation angle of the inliers (degrees).
    pub angle_deg: f64,
    /// The matches fit a homography: `relative` comes from its decomposition, which is
    /// trusted only to start a model that no other pair can start.
    pub planar: bool,
}

/// Thresholds of the registration (pixels and counts).
pub struct Settings {
    pub pnp_threshold_px: f64,
    pub min_pnp_inliers: usize,
    pub max_reprojection_px: f64,
    pub min_angle_deg: f64,
    pub refine_focal: bool,
    /// Without a lens prior: try a radial distortion in the last adjustments, kept when it
    /// explains the keypoints markedly better ([`State::try_lens`]).
    pub estimate_distortion: bool,
    /// The frames' size in pixels.
    pub image_size: (u32, u32),
    pub seed: u64,
}

/// The sparse model: world-to-camera poses, one point per track, per-frame problems.
pub struct Sparse {
    /// The tracks, extended by guided matching.
    pub tracks: Tracks,
    pub poses: Vec<Option<Pose>>,
    pub intr: Intrinsics,
    pub points: Vec<Option<Vector3<f64>>>,
    pub errors: Vec<Option<String>>,
    pub rmse_px: f64,
}

struct State<'a> {
    tracks: Tracks,
    feats: &'a [Features],
    uv: &'a [Vec<Vector2<f64>>],
    s: &'a Settings,
    sparse: Sparse,
    retired: Vec<bool>,
    fixed: usize,
    /// The lens's distortion is being estimated.
    lens: bool,
}

/// Registers every frame it can, starting from the best-conditioned pair of `pairs`.
pub fn register(
    tracks: Tracks,
    feats: &[Features],
    uv: &[Vec<Vector2<f64>>],
    pairs: &[PairGeometry],
    intr: Intrinsics,
    s: &Settings,
    names: &[String],
) -> Result<Sparse, String> {
    let (essential, planar) = (initial_pairs(pairs, false), initial_pairs(pairs, true));
    if essential.is_empty() && planar.is_empty() {
        return Err(format!(
            "none of the {} verified pairs has a relative pose with enough parallax (median triangulation angle ≥ 2°; pure rotations have none)",
            pairs.len()
        ));
    }
    let placed = |sp: &Sparse| sp.poses.iter().flatten().count();
    let mut best: Option<Sparse> = None;
    // Up to STARTS of the essential-matrix pairs, then up to STARTS of the planar ones.
    let tried = essential
        .into_iter()
        .take(STARTS)
        .chain(planar.into_iter().take(STARTS));
    for init in tried {
        let sparse = register_from(init, tracks.clone(), feats, uv, pairs, intr, s, names);
        let enough = 2 * placed(&sparse) >= uv.len();
        if best.as_ref().is_none_or(|b| placed(&sparse) > placed(b)) {
            best = Some(sparse);
        }
        if enough {
            break;
        }
    }
    best.ok_or_else(|| "no starting pair".into())
}

/// Share of the median reprojection error that a lens distortion must remove to be kept: freed
/// on pinhole clips it removes 0.1–0.2 %, a lens moving the corner 19 px removes 2.0–2.6 % and
/// one moving it 28 px 5.7–7.9 % (seeds 3 and 5; docs/RESULTS.md, "Lens distortion").
const LENS_GAIN: f64 = 0.02;
/// Least displacement (pixels) of the image corner by a lens distortion worth modelling.
const LENS_MIN_SHIFT_PX: f64 = 1.0;

/// The displacement (pixels) of the image corner farthest from the principal point.
fn corner_shift_px(intr: &Intrinsics, w: u32, h: u32) -> f64 {
    let r = intr.corner_radius(w, h);
    intr.f * r * (intr.radial.factor(r * r) - 1.0).abs()
}

/// Starting pairs tried of each kind (essential, planar), best first, while a start places fewer
/// than half the frames.
const STARTS: usize = 3;

/// Registers every frame it can from the starting pair `init`.
#[allow(clippy::too_many_arguments)]
fn register_from(
    init: &PairGeometry,
    tracks: Tracks,
    feats: &[Features],
    uv: &[Vec<Vector2<f64>>],
    pairs: &[PairGeometry],
    intr: Intrinsics,
    s: &Settings,
    names: &[String],
) -> Sparse {
    let n = uv.len();
    let (a, b) = init.frames;
    let n_tracks = tracks.tracks.len();
    let mut st = State {
        tracks,
        feats,
        uv,
        s,
        sparse: Sparse {
            tracks: Tracks::default(),
            poses: vec![None; n],
            intr,
            points: vec![None; n_tracks],
            errors: vec![None; n],
            rmse_px: f64::NAN,
        },
        retired: vec![false; n_tracks],
        fixed: a,
        lens: false,
    };
    st.sparse.poses[a] = Some(Pose::identity());
    st.sparse.poses[b] = init.relative;
    st.triangulate_new();
    st.adjust(15, false);
    let mut failed = vec![false; n];
    // Next: the unregistered frame that sees the most points; by PnP, else from a verified pair.
    loop {
        let mut order: Vec<(usize, usize)> = (0..n)
            .filter(|&f| st.sparse.poses[f].is_none() && !failed[f])
            .map(|f| (st.known_points(f).len(), f))
            .collect();
        order.sort_by(|a, b| b.cmp(a));
        let mut placed = false;
        for &(_, f) in &order {
            let pose = st
                .localize(f)
                .or_else(|why| st.place_by_pair(f, pairs).ok_or(why));
            match pose {
                Ok(pose) => {
                    st.sparse.poses[f] = Some(pose);
                    st.extend_tracks(f);
                    st.triangulate_new();
                    st.adjust(10, false);
                    placed = true;
                    break;
                }
                Err(why) => st.sparse.errors[f] = Some(format!("{}: {why}", names[f])),
            }
        }
        if !placed {
            for &(_, f) in &order {
                failed[f] = true;
            }
            break;
        }
    }
    for f in 0..n {
        if st.sparse.poses[f].is_some() {
            st.sparse.errors[f] = None;
            st.extend_tracks(f);
        }
    }
    st.triangulate_new();
    st.adjust(40, true);
    if s.estimate_distortion {
        st.try_lens();
    }
    st.reject_outliers();
    st.adjust(20, true);
    st.sparse.tracks = st.tracks;
    st.sparse
}

/// Candidate starting pairs of one kind (`planar`: homography poses, or essential-matrix ones),
/// best first: by inliers weighted by parallax (full weight from 8°, none under 3°), then those
/// between 2° and 3° by angle.
fn initial_pairs(pairs: &[PairGeometry], planar: bool) -> Vec<&PairGeometry> {
    let score = |p: &PairGeometry| p.inliers.len() as f64 * p.angle_deg.min(8.0) / 8.0;
    let usable: Vec<&PairGeometry> = pairs
        .iter()
        .filter(|p| p.relative.is_some() && p.planar == planar)
        .collect();
    let mut wide: Vec<&PairGeometry> = usable
        .iter()
        .copied()
        .filter(|p| p.angle_deg >= 3.0)
        .collect();
    wide.sort_by(|x, y| score(y).total_cmp(&score(x)));
    let mut narrow: Vec<&PairGeometry> = usable
        .into_iter()
        .filter(|p| (2.0..3.0).contains(&p.angle_deg))
        .collect();
    narrow.sort_by(|x, y| y.angle_deg.total_cmp(&x.angle_deg));
    wide.extend(narrow);
    wide
}

impl State<'_> {
    /// (point, keypoint pixel) of the triangulated tracks that frame `f` observes.
    fn known_points(&self, f: usize) -> Vec<(Vector3<f64>, Vector2<f64>)> {
        let mut v: Vec<_> = self.tracks.of[f]
            .iter()
            .filter_map(|(&k, &t)| self.sparse.points[t].map(|p| (k, p)))
            .collect();
        v.sort_by_key(|x| x.0);
        v.into_iter().map(|(k, p)| (p, self.uv[f][k])).collect()
    }

    fn localize(&self, f: usize) -> Result<Pose, String> {
        let known = self.known_points(f);
        if known.len() < self.s.min_pnp_inliers {
            return Err(format!(
                "sees {} reconstructed points (needs {}): too few matches with the registered frames",
                known.len(),
                self.s.min_pnp_inliers
            ));
        }
        let intr = &self.sparse.intr;
        let pts: Vec<_> = known.iter().map(|k| k.0).collect();
        let x: Vec<_> = known.iter().map(|k| intr.normalize(&k.1)).collect();
        let opts = RansacOptions {
            threshold: self.s.pnp_threshold_px / intr.f,
            seed: self.s.seed ^ f as u64,
            ..RansacOptions::default()
        };
        let (pose, inliers) = pnp_ransac(&pts, &x, &opts)
            .ok_or_else(|| format!("PnP found no pose from {} points", pts.len()))?;
        let count = inliers.iter().filter(|&&i| i).count();
        if count < self.s.min_pnp_inliers {
            return Err(format!(
                "PnP kept {count} of {} points (needs {})",
                pts.len(),
                self.s.min_pnp_inliers
            ));
        }
        Ok(refine_pose(&pose, &pts, &x, &inliers))
    }

    /// A frame that PnP cannot place, from its relative pose to a registered frame, the scale
    /// taken from the points both see (the median depth ratio over ≥ 5 of them).
    fn place_by_pair(&self, f: usize, pairs: &[PairGeometry]) -> Option<Pose> {
        let intr = &self.sparse.intr;
        let mut best: Option<(usize, Pose)> = None;
        for p in pairs.iter().filter(|p| !p.planar) {
            let (g, rel, flip) = match p.frames {
                (a, b) if b == f => (a, p.relative?, false),
                (a, b) if a == f => (b, p.relative?.inverse(), true),
                _ => continue,
            };
            let Some(pose_g) = self.sparse.poses[g] else {
                continue;
            };
            let mut ratios = Vec::new();
            for &(ka, kb) in &p.inliers {
                let (kg, kf) = if flip { (kb, ka) } else { (ka, kb) };
                let Some(x) = self.tracks.of[g]
                    .get(&kg)
                    .and_then(|&t| self.sparse.points[t])
                else {
                    continue;
                };
                let (xg, xf) = (
                    intr.normalize(&self.uv[g][kg]),
                    intr.normalize(&self.uv[f][kf]),
                );
                if let Some(y) = triangulate(&[Pose::identity(), rel], &[xg, xf]) {
                    ratios.push(pose_g.apply(&x).z / y.z);
                }
            }
            if ratios.len() < 5 || best.as_ref().is_some_and(|b| b.0 >= ratios.len()) {
                continue;
            }
            let scale = crate::metrics::median(&mut ratios);
            if scale.is_finite() && scale > 0.0 {
                let step = Pose {
                    r: rel.r,
                    t: rel.t * scale,
                };
                best = Some((ratios.len(), step.compose(&pose_g)));
            }
        }
        best.map(|b| b.1)
    }

    /// Guided matching: every point projected into registered frame `f` takes the keypoint
    /// nearest in descriptor within a few pixels that has no point yet (merging that keypoint's
    /// track into the point's), so tracks span more frames.
    fn extend_tracks(&mut self, f: usize) {
        const RADIUS_PX: f64 = 6.0;
        const MAX_DISTANCE: u32 = 50;
        let Some(pose) = self.sparse.poses[f] else {
            return;
        };
        let intr = self.sparse.intr;
        let cell = 16.0;
        let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
        for (k, p) in self.uv[f].iter().enumerate() {
            let free = self.tracks.of[f]
                .get(&k)
                .is_none_or(|&t| self.sparse.points[t].is_none());
            if free {
                grid.entry(((p.x / cell) as i64, (p.y / cell) as i64))
                    .or_default()
                    .push(k);
            }
        }
        let mut taken = std::collections::HashSet::new();
        for t in 0..self.tracks.tracks.len() {
            let Some(x) = self.sparse.points[t] else {
                continue;
            };
            if self.tracks.tracks[t].iter().any(|o| o.0 == f) {
                continue;
            }
            let Some(q) = intr.project(&pose.apply(&x)) else {
                continue;
            };
            let (ci, cj) = ((q.x / cell) as i64, (q.y / cell) as i64);
            let mut best: Option<(u32, usize)> = None;
            for di in -1..=1 {
                for dj in -1..=1 {
                    for &k in grid.get(&(ci + di, cj + dj)).into_iter().flatten() {
                        if taken.contains(&k) || (self.uv[f][k] - q).norm() > RADIUS_PX {
                            continue;
                        }
                        let d = self.tracks.tracks[t]
                            .iter()
                            .map(|&(g, kg)| {
                                hamming(
                                    &self.feats[g].descriptors[kg],
                                    &self.feats[f].descriptors[k],
                                )
                            })
                            .min()
                            .unwrap_or(u32::MAX);
                        if d <= MAX_DISTANCE && best.is_none_or(|b| d < b.0) {
                            best = Some((d, k));
                        }
                    }
                }
            }
            if let Some((_, k)) = best {
                taken.insert(k);
                self.merge(t, f, k);
            }
        }
    }

    /// Adds keypoint `k` of frame `f` to track `t`, with the rest of the keypoint's own track when
    /// that shares no frame with `t`.
    fn merge(&mut self, t: usize, f: usize, k: usize) {
        let moved = match self.tracks.of[f].get(&k) {
            None => vec![(f, k)],
            Some(&u) => {
                let frames: Vec<usize> = self.tracks.tracks[t].iter().map(|o| o.0).collect();
                if self.tracks.tracks[u].iter().any(|o| frames.contains(&o.0)) {
                    return;
                }
                self.retired[u] = true;
                std::mem::take(&mut self.tracks.tracks[u])
            }
        };
        for (g, kg) in moved {
            self.tracks.of[g].insert(kg, t);
            self.tracks.tracks[t].push((g, kg));
        }
    }

    /// Triangulates tracks with ≥ 2 registered views that have no point yet.
    fn triangulate_new(&mut self) {
        let intr = self.sparse.intr;
        for (t, obs) in self.tracks.tracks.iter().enumerate() {
            if self.sparse.points[t].is_some() || self.retired[t] {
                continue;
            }
            let seen: Vec<(Pose, Vector2<f64>)> = obs
                .iter()
                .filter_map(|&(f, k)| self.sparse.poses[f].map(|p| (p, self.uv[f][k])))
                .collect();
            if seen.len() < 2 {
                continue;
            }
            let poses: Vec<Pose> = seen.iter().map(|s| s.0).collect();
            let x: Vec<_> = seen.iter().map(|s| intr.normalize(&s.1)).collect();
            let Some(p) = triangulate(&poses, &x) else {
                continue;
            };
            let centres: Vec<_> = poses.iter().map(Pose::center).collect();
            if triangulation_angle_deg(&centres, &p) < self.s.min_angle_deg {
                continue;
            }
            if seen.iter().all(|(pose, uv)| {
                intr.project(&pose.apply(&p))
                    .is_some_and(|q| (q - uv).norm() < self.s.max_reprojection_px)
            }) {
                self.sparse.points[t] = Some(p);
            }
        }
    }

    /// Drops points with an observation reprojecting worse than the threshold.
    fn reject_outliers(&mut self) {
        for t in 0..self.tracks.tracks.len() {
            let bad = self
                .track_residuals_px(t)
                .any(|r| r.is_none_or(|r| r > self.s.max_reprojection_px));
            if bad {
                self.sparse.points[t] = None;
                self.retired[t] = true;
            }
        }
    }

    /// The reprojection error (pixels) of each observation of track `t`'s point by a registered
    /// frame; `None` where the point is behind that camera. Empty for a track without a point.
    fn track_residuals_px(&self, t: usize) -> impl Iterator<Item = Option<f64>> + '_ {
        let point = self.sparse.points[t];
        self.tracks.tracks[t].iter().filter_map(move |&(f, k)| {
            let (p, pose) = (point?, self.sparse.poses[f]?);
            Some(
                self.sparse
                    .intr
                    .project(&pose.apply(&p))
                    .map(|q| (q - self.uv[f][k]).norm()),
            )
        })
    }

    /// Adjusts with the lens's radial distortion free, and keeps the result when it lowers the
    /// median reprojection error by [`LENS_GAIN`] and moves the image corner by at least
    /// [`LENS_MIN_SHIFT_PX`]; otherwise the pinhole model is restored as it was.
    fn try_lens(&mut self) {
        let before = (
            self.sparse.poses.clone(),
            self.sparse.points.clone(),
            self.sparse.intr,
            self.sparse.rmse_px,
        );
        let median0 = self.median_residual_px();
        self.lens = true;
        self.adjust(40, true);
        let median1 = self.median_residual_px();
        let (w, h) = self.s.image_size;
        let shift = corner_shift_px(&self.sparse.intr, w, h);
        if median1 < (1.0 - LENS_GAIN) * median0 && shift >= LENS_MIN_SHIFT_PX {
            // The pinhole left out the points its error kept above the threshold: mostly those
            // near the edges, which tell the lens best.
            for _ in 0..2 {
                self.triangulate_new();
                self.adjust(40, true);
            }
            return;
        }
        self.lens = false;
        let s = &mut self.sparse;
        (s.poses, s.points, s.intr, s.rmse_px) = before;
    }

    /// Median reprojection error (pixels) of the registered frames' observations of points in
    /// front of them.
    fn median_residual_px(&self) -> f64 {
        let mut r: Vec<f64> = (0..self.tracks.tracks.len())
            .flat_map(|t| self.track_residuals_px(t).flatten())
            .collect();
        crate::metrics::median(&mut r)
    }

    /// Bundle adjustment of every registered frame and point; the focal length is refined only
    /// in the `last` adjustments, the distortion once [`State::try_lens`] has kept it.
    fn adjust(&mut self, iterations: usize, last: bool) {
        let frames: Vec<usize> = (0..self.sparse.poses.len())
            .filter(|&f| self.sparse.poses[f].is_some())
            .collect();
        let mut cam_of = vec![usize::MAX; self.sparse.poses.len()];
        for (i, &f) in frames.iter().enumerate() {
            cam_of[f] = i;
        }
        let mut poses: Vec<Pose> = frames
            .iter()
            .filter_map(|&f| self.sparse.poses[f])
            .collect();
        let mut ids = Vec::new();
        let mut points = Vec::new();
        let mut obs = Vec::new();
        for (t, track) in self.tracks.tracks.iter().enumerate() {
            let Some(p) = self.sparse.points[t] else {
                continue;
            };
            for &(f, k) in track {
                if cam_of[f] != usize::MAX {
                    obs.push(Observation {
                        camera: cam_of[f],
                        point: points.len(),
                        uv: self.uv[f][k],
                    });
                }
            }
            ids.push(t);
            points.push(p);
        }
        let opts = BundleOptions {
            max_iterations: iterations,
            loss_px: 2.0,
            refine_focal: last && self.s.refine_focal,
            refine_distortion: last && self.lens,
            fixed_cameras: vec![cam_of[self.fixed]],
            ..BundleOptions::default()
        };
        let mut intr = self.sparse.intr;
        if let Ok(report) = bundle_adjust(&mut poses, &mut points, &mut intr, &obs, &opts) {
            for (i, &f) in frames.iter().enumerate() {
                self.sparse.poses[f] = Some(poses[i]);
            }
            for (i, &t) in ids.iter().enumerate() {
                self.sparse.points[t] = Some(points[i]);
            }
            self.sparse.intr = intr;
            self.sparse.rmse_px = report.final_rmse_px;
        }
    }
}
