//! The classical engine: no weights, runs anywhere. ORB features → verified pairs (5-point
//! essential matrix in RANSAC, homography test for degenerate pairs; neighbours in the clip plus
//! loop-closure candidates) → tracks → incremental registration with bundle adjustment (focal
//! length refined when the clip has no FOV prior, the lens's radial distortion tried when it
//! has no lens prior) → plane-sweep densification of the undistorted frames.

use super::dense::{DenseOptions, DenseView, DepthMap, DepthMaps, fuse, neighbours};
use super::features::{Features, MatchOptions, OrbOptions, match_features, orb};
use super::incremental::{PairGeometry, Settings, Sparse, register};
use super::pose::{Intrinsics, Pose, Radial};
use super::solvers::{
    RansacOptions, essential_ransac, homography_poses, homography_ransac, pose_from_essential,
    triangulate, triangulation_angle_deg,
};
use super::undistort::undistort;
use super::{
    Clip, Engine, FrameReconstruction, Point, Progress, ReconstructError, Reconstruction, tracks,
};
use crate::metrics::median;
use crate::par::Pixels;
use crate::timings::Laps;
use nalgebra::{Matrix3, Vector2, Vector3};
use std::borrow::Cow;

/// Shortest baseline, over the plane's distance, of a planar pair's homography pose; below it the
/// pair is taken as a pure rotation.
const MIN_PLANAR_BASELINE: f64 = 0.01;

/// The relative pose (|t| = 1) of a pair whose matches a homography explains: of its
/// decompositions with the most points in front (within 10 %), the one whose plane is the ground
/// of an aerial view — below the optical axis, so depth shrinks towards the image bottom (normal
/// y > 0 with y down) — when the twins differ in that by ≥ 0.3; otherwise the smaller Sampson
/// error. `None` for a baseline too short (a pure rotation).
fn ground_pose(h: &Matrix3<f64>, x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> Option<Pose> {
    let cands = homography_poses(h, x1, x2);
    let most = cands.iter().map(|c| c.2).max()?;
    let mut cands: Vec<_> = cands.into_iter().filter(|c| 10 * c.2 >= 9 * most).collect();
    cands.sort_by(|a, b| a.3.total_cmp(&b.3));
    let ny = |c: &(Pose, Vector3<f64>, usize, f64)| c.1.normalize().y;
    let best = cands.iter().max_by(|a, b| ny(a).total_cmp(&ny(b)))?;
    let pose = if ny(best) - cands.iter().map(ny).fold(f64::INFINITY, f64::min) >= 0.3 {
        best.0
    } else {
        cands[0].0
    };
    let b = pose.t.norm();
    (b > MIN_PLANAR_BASELINE).then(|| Pose {
        t: pose.t / b,
        ..pose
    })
}

/// Knobs of the classical engine; the defaults are what `uavloc` uses.
#[derive(Debug, Clone)]
pub struct ClassicalOptions {
    pub orb: OrbOptions,
    pub matching: MatchOptions,
    /// Frames matched with each frame's successors in the clip.
    pub window: usize,
    /// Features per frame used to screen non-neighbouring pairs for loop closure.
    pub loop_screen_features: usize,
    /// Non-neighbouring pairs kept per frame after screening.
    pub loop_pairs: usize,
    /// Verified matches a pair needs.
    pub min_inliers: usize,
    /// Epipolar (Sampson) inlier threshold, pixels.
    pub epipolar_px: f64,
    /// Field of view assumed to start with when the clip has none (refined by adjustment).
    pub default_hfov_deg: f64,
    pub dense: DenseOptions,
    pub seed: u64,
}

impl Default for ClassicalOptions {
    fn default() -> Self {
        ClassicalOptions {
            orb: OrbOptions::default(),
            matching: MatchOptions::default(),
            window: 3,
            loop_screen_features: 500,
            loop_pairs: 2,
            min_inliers: 30,
            epipolar_px: 1.5,
            default_hfov_deg: 60.0,
            dense: DenseOptions::default(),
            seed: 7,
        }
    }
}

#[derive(Debug, Clone, Default)]
pub struct ClassicalEngine {
    pub options: ClassicalOptions,
}

impl Engine for ClassicalEngine {
    fn name(&self) -> &'static str {
        "classical"
    }

    async fn reconstruct(
        &self,
        clip: &Clip,
        progress: &mut Progress<'_>,
    ) -> Result<Reconstruction, ReconstructError> {
        self.run(clip, progress)
    }
}

/// The `n` features of highest response.
fn strongest(f: &Features, n: usize) -> Features {
    let mut order: Vec<usize> = (0..f.keypoints.len()).collect();
    order.sort_by(|&a, &b| f.keypoints[b].response.total_cmp(&f.keypoints[a].response));
    order.truncate(n);
    Features {
        keypoints: order.iter().map(|&k| f.keypoints[k]).collect(),
        descriptors: order.iter().map(|&k| f.descriptors[k]).collect(),
    }
}

/// An error for each frame whose size is not the first frame's.
fn size_errors(clip: &Clip, names: &[String]) -> Vec<Option<String>> {
    let (w, h) = clip.frames[0].dimensions();
    let wrong = |(f, img): (usize, &image::RgbImage)| {
        (img.dimensions() != (w, h)).then(|| {
            format!(
                "{}: {}×{} pixels, but the clip's first frame is {w}×{h}",
                names[f],
                img.width(),
                img.height()
            )
        })
    };
    clip.frames.iter().enumerate().map(wrong).collect()
}

impl ClassicalEngine {
    /// The whole engine, synchronously: features, matching, verification, registration and
    /// densification, each a lap; a frame that fails a step carries why.
    pub fn run(
        &self,
        clip: &Clip,
        progress: &mut Progress<'_>,
    ) -> Result<Reconstruction, ReconstructError> {
        let n = clip.frames.len();
        if n < 2 {
            return Err(ReconstructError::TooFewFrames(n));
        }
        let mut laps = Laps::after(Vec::new());
        let mut warnings = Vec::new();
        let mut step = |name: &str, share: f64| {
            if progress(name, share) {
                Ok(())
            } else {
                Err(ReconstructError::Cancelled)
            }
        };
        let name = |f: usize| clip.names.get(f).cloned().unwrap_or(format!("frame {f}"));
        let names: Vec<String> = (0..n).map(name).collect();
        let mut errors = size_errors(clip, &names);

        step("features", 0.0)?;
        let (feats, uv) = self.features(clip, &mut errors, &names);
        laps.lap("features");

        step("matching", 0.2)?;
        let ok: Vec<usize> = (0..n).filter(|&f| errors[f].is_none()).collect();
        let candidates = self.candidate_pairs(&ok, &feats);
        let matching = PairMatches {
            feats: Cow::Borrowed(&feats),
            opts: self.options.matching.clone(),
        };
        let raw: Vec<Vec<(usize, usize)>> = crate::par::jobs(&matching, &candidates);
        laps.lap("matching");

        step("verification", 0.35)?;
        let intr = self.intrinsics(clip, &candidates, &raw, &uv)?;
        let work: Vec<_> = candidates.iter().copied().zip(raw).collect();
        let pairs: Vec<PairGeometry> = crate::par::jobs(&self.checks(&uv, intr), &work)
            .into_iter()
            .flatten()
            .collect();
        self.unconnected(&pairs, &ok, &mut errors, &names);
        laps.lap("verification");

        step("registration", 0.45)?;
        let sparse = self.registration(clip, (&feats, &uv), &pairs, intr, &names)?;
        for (e, s) in errors.iter_mut().zip(&sparse.errors) {
            if e.is_none() {
                e.clone_from(s);
            }
        }
        let window = self.options.window;
        let loops = pairs.iter().filter(|p| p.frames.1 - p.frames.0 > window);
        match loops.count() {
            0 => {}
            loops => warnings.push(format!("{loops} loop-closure pair(s) verified")),
        }
        laps.lap("registration");

        step("densification", 0.65)?;
        let (points, depth) = self.densify(clip, &sparse);
        laps.lap("densification");
        step("done", 1.0)?;

        let frames = (0..n)
            .map(|f| {
                let (dw, dh) = clip.frames[f].dimensions();
                let (d, scale) = depth[f].clone().unwrap_or_default();
                FrameReconstruction {
                    camera_to_world: sparse.poses[f].map(|p| p.inverse()),
                    intrinsics: sparse.intr,
                    width: dw,
                    height: dh,
                    error: errors[f].clone(),
                    depth: d,
                    depth_scale: scale,
                }
            })
            .collect();
        warnings.extend(errors.iter().flatten().cloned());
        Ok(Reconstruction {
            engine: "classical",
            frames,
            points,
            sparse: sparse.points.iter().flatten().copied().collect(),
            warnings,
            timings_ms: laps.timings,
        })
    }

    /// ORB features of every frame that has no error yet (a frame with too few gets one), and
    /// their keypoints as points.
    fn features(
        &self,
        clip: &Clip,
        errors: &mut [Option<String>],
        names: &[String],
    ) -> (Vec<Features>, Vec<Vec<Vector2<f64>>>) {
        let o = &self.options;
        let work = FrameFeatures {
            frames: clip
                .frames
                .iter()
                .map(|f| Pixels(Cow::Borrowed(f)))
                .collect(),
            orb: o.orb.clone(),
        };
        let todo: Vec<usize> = (0..clip.frames.len())
            .filter(|&f| errors[f].is_none())
            .collect();
        let mut feats = vec![Features::default(); clip.frames.len()];
        for (f, ft) in todo.iter().zip(crate::par::jobs(&work, &todo)) {
            feats[*f] = ft;
        }
        for (f, ft) in feats.iter().enumerate() {
            if errors[f].is_none() && ft.keypoints.len() < o.min_inliers {
                errors[f] = Some(format!(
                    "{}: {} features (textureless or blank?)",
                    names[f],
                    ft.keypoints.len()
                ));
            }
        }
        let uv = feats
            .iter()
            .map(|ft| {
                ft.keypoints
                    .iter()
                    .map(|k| Vector2::new(f64::from(k.x), f64::from(k.y)))
                    .collect()
            })
            .collect();
        (feats, uv)
    }

    /// An error for each frame of `ok` that no verified pair joins to another.
    fn unconnected(
        &self,
        pairs: &[PairGeometry],
        ok: &[usize],
        errors: &mut [Option<String>],
        names: &[String],
    ) {
        let mut degree = vec![0usize; errors.len()];
        for p in pairs {
            degree[p.frames.0] += 1;
            degree[p.frames.1] += 1;
        }
        for &f in ok {
            if degree[f] == 0 {
                errors[f] = Some(format!(
                    "{}: no other frame shares {} verified matches with it",
                    names[f], self.options.min_inliers
                ));
            }
        }
    }

    /// Incremental registration of the verified pairs' tracks, then bundle adjustment.
    fn registration(
        &self,
        clip: &Clip,
        (feats, uv): (&[Features], &[Vec<Vector2<f64>>]),
        pairs: &[PairGeometry],
        intr: Intrinsics,
        names: &[String],
    ) -> Result<Sparse, ReconstructError> {
        let counts: Vec<usize> = feats.iter().map(|f| f.keypoints.len()).collect();
        let matches: Vec<_> = pairs
            .iter()
            .map(|p| (p.frames, p.inliers.clone()))
            .collect();
        let tracks = tracks::build(&counts, &matches);
        let settings = Settings {
            pnp_threshold_px: 4.0,
            min_pnp_inliers: 12,
            max_reprojection_px: 4.0,
            min_angle_deg: 1.0,
            refine_focal: clip.hfov_deg.is_none(),
            estimate_distortion: clip.distortion.is_none(),
            image_size: clip.frames[0].dimensions(),
            seed: self.options.seed,
        };
        register(tracks, feats, uv, pairs, intr, &settings, names)
            .map_err(ReconstructError::NoInitialPair)
    }

    /// Each frame with its next `window` frames, plus the farther pairs whose strongest features
    /// already match well (loop closure).
    fn candidate_pairs(&self, ok: &[usize], feats: &[Features]) -> Vec<(usize, usize)> {
        let o = &self.options;
        let mut near = Vec::new();
        let mut far = Vec::new();
        for (i, &a) in ok.iter().enumerate() {
            for (j, &b) in ok.iter().enumerate().skip(i + 1) {
                if j - i <= o.window {
                    near.push((a, b));
                } else {
                    far.push((a, b));
                }
            }
        }
        let strongest: Vec<Features> = feats
            .iter()
            .map(|f| strongest(f, o.loop_screen_features))
            .collect();
        let screen = crate::par::map(far.len(), |i| {
            let (a, b) = far[i];
            match_features(&strongest[a], &strongest[b], &o.matching).len()
        });
        // Per frame, the few far pairs that match best, if they match at all.
        let need = o.min_inliers * 2 / 3;
        let mut ranked: Vec<(usize, (usize, usize))> = screen
            .into_iter()
            .zip(far)
            .filter(|(m, _)| *m >= need)
            .collect();
        ranked.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut per_frame = std::collections::HashMap::<usize, usize>::new();
        for (_, (a, b)) in ranked {
            let (na, nb) = (
                per_frame.get(&a).copied().unwrap_or(0),
                per_frame.get(&b).copied().unwrap_or(0),
            );
            if na < o.loop_pairs && nb < o.loop_pairs {
                per_frame.insert(a, na + 1);
                per_frame.insert(b, nb + 1);
                near.push((a, b));
            }
        }
        near
    }

    /// The epipolar verification of pairs of frames with keypoints `uv` under `intr`.
    fn checks<'a>(&self, uv: &'a [Vec<Vector2<f64>>], intr: Intrinsics) -> PairChecks<'a> {
        let o = &self.options;
        PairChecks {
            uv: Cow::Borrowed(uv),
            intr,
            min_inliers: o.min_inliers,
            epipolar_px: o.epipolar_px,
            seed: o.seed,
        }
    }
}

/// The features' matching for [`crate::par::jobs`]: every frame's features and the options; a job
/// is a pair of frames.
#[derive(serde::Serialize, serde::Deserialize)]
pub(crate) struct PairMatches<'a> {
    feats: Cow<'a, [Features]>,
    opts: MatchOptions,
}

impl crate::par::Jobs for PairMatches<'_> {
    const STAGE: &'static str = "matching";
    type Job = (usize, usize);
    type Out = Vec<(usize, usize)>;
    fn run(&self, &(a, b): &(usize, usize)) -> Vec<(usize, usize)> {
        match_features(&self.feats[a], &self.feats[b], &self.opts)
    }
}

/// The epipolar verification of pairs of frames: every frame's keypoints, the intrinsics and the
/// thresholds; for [`crate::par::jobs`], a job is a pair and its raw matches.
#[derive(serde::Serialize, serde::Deserialize)]
pub(crate) struct PairChecks<'a> {
    uv: Cow<'a, [Vec<Vector2<f64>>]>,
    intr: Intrinsics,
    min_inliers: usize,
    epipolar_px: f64,
    seed: u64,
}

impl crate::par::Jobs for PairChecks<'_> {
    const STAGE: &'static str = "verification";
    type Job = ((usize, usize), Vec<(usize, usize)>);
    type Out = Option<PairGeometry>;
    fn run(&self, (frames, raw): &Self::Job) -> Option<PairGeometry> {
        self.verify(*frames, raw)
    }
}

impl PairChecks<'_> {
    /// Epipolar verification of one pair and, with parallax, its relative pose.
    fn verify(&self, frames: (usize, usize), raw: &[(usize, usize)]) -> Option<PairGeometry> {
        let (uv, intr) = (&self.uv, &self.intr);
        let o = self;
        if raw.len() < o.min_inliers {
            return None;
        }
        let (a, b) = frames;
        let x1: Vec<_> = raw.iter().map(|m| intr.normalize(&uv[a][m.0])).collect();
        let x2: Vec<_> = raw.iter().map(|m| intr.normalize(&uv[b][m.1])).collect();
        let opts = RansacOptions {
            threshold: o.epipolar_px / intr.f,
            seed: o.seed ^ ((a as u64) << 32 | b as u64),
            ..RansacOptions::default()
        };
        let ess = essential_ransac(&x1, &x2, &opts)?;
        let count = ess.inliers.iter().filter(|&&i| i).count();
        if count < o.min_inliers {
            return None;
        }
        let keep = |v: &[Vector2<f64>]| -> Vec<Vector2<f64>> {
            v.iter()
                .zip(&ess.inliers)
                .filter(|x| *x.1)
                .map(|x| *x.0)
                .collect()
        };
        let (i1, i2) = (keep(&x1), keep(&x2));
        let inliers: Vec<(usize, usize)> = raw
            .iter()
            .zip(&ess.inliers)
            .filter(|x| *x.1)
            .map(|x| *x.0)
            .collect();
        // A homography that explains the matches as well as E does means a plane or a pure
        // rotation: E's pose is then unreliable. A plane seen with a baseline gives its pose by
        // decomposing the homography; a pure rotation has no baseline and cannot start the model.
        let hom = homography_ransac(
            &x1,
            &x2,
            &RansacOptions {
                threshold: 2.0 * opts.threshold,
                max_iterations: 200,
                ..opts
            },
        );
        let h_count = hom
            .as_ref()
            .map_or(0, |h| h.inliers.iter().filter(|&&i| i).count());
        let planar = h_count as f64 > 0.9 * count as f64;
        let relative = match &hom {
            Some(h) if planar => ground_pose(&h.model, &i1, &i2),
            _ => pose_from_essential(&ess.model, &i1, &i2).map(|r| r.0),
        };
        let angle_deg = relative.map_or(0.0, |rel| {
            let c = [Vector3::zeros(), rel.center()];
            let mut angles: Vec<f64> = i1
                .iter()
                .zip(&i2)
                .filter_map(|(p, q)| triangulate(&[Pose::identity(), rel], &[*p, *q]))
                .map(|x| triangulation_angle_deg(&c, &x))
                .collect();
            median(&mut angles)
        });
        Some(PairGeometry {
            frames,
            inliers,
            relative,
            angle_deg,
            planar,
        })
    }
}

impl ClassicalEngine {
    /// The camera the registration starts from: the clip's field of view, or the focal length
    /// under which the best-matched pairs verify best (bundle adjustment refines it); the clip's
    /// lens, else a pinhole (bundle adjustment tries a lens at the end).
    fn intrinsics(
        &self,
        clip: &Clip,
        candidates: &[(usize, usize)],
        raw: &[Vec<(usize, usize)>],
        uv: &[Vec<Vector2<f64>>],
    ) -> Result<Intrinsics, ReconstructError> {
        let (w, h) = clip.frames[0].dimensions();
        let mut best: Vec<usize> = (0..candidates.len()).collect();
        best.sort_by_key(|&i| std::cmp::Reverse(raw[i].len()));
        best.truncate(4);
        let inliers = |intr: &Intrinsics| {
            best.iter()
                .filter_map(|&i| self.checks(uv, *intr).verify(candidates[i], &raw[i]))
                .map(|p| p.inliers.len())
                .sum::<usize>()
        };
        let radial = clip.distortion.unwrap_or(Radial::NONE);
        let intr = match clip.hfov_deg {
            Some(hfov) => Intrinsics::from_hfov(w, h, hfov),
            None => self.focal_search(w, h, radial, &inliers),
        };
        radial.check(intr.corner_radius(w, h)).map_err(|why| {
            ReconstructError::Engine(format!("the lens's distortion (camera.distortion): {why}"))
        })?;
        Ok(Intrinsics { radial, ..intr })
    }

    /// Without a FOV prior: the focal length (with lens `radial`) under which the best-matched
    /// pairs have the most epipolar inliers.
    fn focal_search(
        &self,
        w: u32,
        h: u32,
        radial: Radial,
        inliers: &(impl Fn(&Intrinsics) -> usize + Sync),
    ) -> Intrinsics {
        let hfovs: Vec<f64> = (0..=16).map(|k| 30.0 + 5.0 * k as f64).collect();
        let scores = crate::par::map(hfovs.len(), |k| {
            inliers(&Intrinsics {
                radial,
                ..Intrinsics::from_hfov(w, h, hfovs[k])
            })
        });
        let k = (0..hfovs.len()).max_by_key(|&k| scores[k]).unwrap_or(0);
        let hfov = if scores[k] == 0 {
            self.options.default_hfov_deg
        } else {
            hfovs[k]
        };
        Intrinsics::from_hfov(w, h, hfov)
    }

    /// Plane-sweep depth maps of the registered frames, undistorted (depth range from their
    /// sparse points), fused into coloured points.
    #[allow(clippy::type_complexity)]
    fn densify(&self, clip: &Clip, sparse: &Sparse) -> (Vec<Point>, Vec<Option<(Vec<f32>, u32)>>) {
        let pinhole: Vec<Option<image::RgbImage>> = crate::par::map(clip.frames.len(), |f| {
            (sparse.poses[f].is_some() && !sparse.intr.radial.is_none())
                .then(|| undistort(&clip.frames[f], &sparse.intr))
        });
        let (frames, views): (Vec<usize>, Vec<DenseView>) = (0..clip.frames.len())
            .filter_map(|f| {
                let pose = sparse.poses[f]?;
                let mut z: Vec<f64> = sparse.tracks.of[f]
                    .values()
                    .filter_map(|&t| sparse.points[t])
                    .map(|p| pose.apply(&p).z)
                    .filter(|z| *z > 0.0)
                    .collect();
                if z.len() < 10 {
                    return None;
                }
                z.sort_by(f64::total_cmp);
                let (lo, hi) = (z[z.len() / 50], z[z.len() - 1 - z.len() / 50]);
                let view = DenseView {
                    rgb: pinhole[f].as_ref().unwrap_or(&clip.frames[f]),
                    pose,
                    intr: sparse.intr.without_distortion(),
                    depth_range: (lo * 0.8, hi * 1.25),
                };
                Some((f, view))
            })
            .unzip();
        let opts = &self.options.dense;
        let nbrs = neighbours(&views, opts.neighbours);
        let work = DepthMaps::new(&views, nbrs.clone(), opts);
        let maps: Vec<DepthMap> = crate::par::jobs(&work, &(0..views.len()).collect::<Vec<_>>());
        let points = fuse(&views, &maps, &nbrs, opts)
            .into_iter()
            .map(|p| Point {
                xyz: p.xyz,
                rgb: p.rgb,
                confidence: p.confidence,
                frame: frames[p.frame],
            })
            .collect();
        let mut depth = vec![None; clip.frames.len()];
        for (i, m) in maps.into_iter().enumerate() {
            depth[frames[i]] = Some((m.depth, m.scale));
        }
        (points, depth)
    }
}

/// The ORB features' context for [`crate::par::jobs`]: the frames and the options; a job is a
/// frame's index.
#[derive(serde::Serialize, serde::Deserialize)]
pub(crate) struct FrameFeatures<'a> {
    frames: Vec<Pixels<'a>>,
    orb: OrbOptions,
}

impl crate::par::Jobs for FrameFeatures<'_> {
    const STAGE: &'static str = "features";
    type Job = usize;
    type Out = Features;
    fn run(&self, &f: &usize) -> Features {
        orb(
            &image::imageops::grayscale(self.frames[f].0.as_ref()),
            &self.orb,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reconstruct::pose::rotation_angle_deg;
    use nalgebra::Rotation3;

    /// Matches of ground points between two oblique views (pitch 40° below the horizon, image y
    /// down): the second camera `step` plane distances ahead, yawed 3°.
    fn ground_matches(step: f64) -> (Pose, Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
        let p = 40f64.to_radians();
        let n = Vector3::new(0.0, p.cos(), p.sin());
        let ahead = Vector3::new(0.0, -p.sin(), p.cos());
        let r2 = Rotation3::from_axis_angle(&Vector3::y_axis(), 3f64.to_radians()).into_inner();
        let cam2 = Pose::from_center(r2, step * ahead + Vector3::new(0.2 * step, 0.0, 0.0));
        let (mut x1, mut x2) = (Vec::new(), Vec::new());
        for i in 0..20 {
            for j in 0..15 {
                let ray = Vector3::new(-0.5 + i as f64 / 19.0, -0.1 + 0.5 * j as f64 / 14.0, 1.0);
                let x = ray / n.dot(&ray);
                let c = cam2.apply(&x);
                x1.push(Vector2::new(ray.x, ray.y));
                x2.push(Vector2::new(c.x / c.z, c.y / c.z));
            }
        }
        (cam2, x1, x2)
    }

    #[test]
    fn planar_pairs_get_the_ground_pose_and_pure_rotations_none() {
        let opts = RansacOptions {
            threshold: 1e-3,
            ..RansacOptions::default()
        };
        let (cam2, x1, x2) = ground_matches(0.08);
        let h = homography_ransac(&x1, &x2, &opts).expect("homography");
        let pose = ground_pose(&h.model, &x1, &x2).expect("a pose");
        let rot = rotation_angle_deg(&pose.r, &cam2.r);
        let dir = pose.t.angle(&cam2.t.normalize()).to_degrees();
        println!("planar pair: rotation error {rot:.4}°, translation direction {dir:.4}°");
        assert!(rot < 0.05 && dir < 0.5, "rotation {rot}°, direction {dir}°");
        // Its twin decomposition, the one Sampson's error cannot tell apart, is far off.
        let twins = homography_poses(&h.model, &x1, &x2);
        assert!(
            twins
                .iter()
                .any(|c| rotation_angle_deg(&c.0.r, &cam2.r) > 1.0)
        );
        let (_, r1, r2) = ground_matches(1e-4);
        let h = homography_ransac(&r1, &r2, &opts).expect("homography");
        assert!(ground_pose(&h.model, &r1, &r2).is_none());
    }
}
