//! Stages 2–5: ground plane and BEV ([`ground`], [`bev`]), retrieval of the top-K tiles by GeM
//! descriptors ([`matcher`]), alignment of each candidate, validation ([`validate`]) and the
//! confirmation of the best places ([`confirm`]), BEV refinement, and each frame's absolute pose
//! ([`absolute`]).

pub mod absolute;
mod aligner;
pub mod bev;
pub mod confirm;
mod court;
pub mod evidence;
mod geometry;
pub mod ground;
pub mod matcher;
pub mod mosaic;
pub mod overlay;
mod retrieval;
mod round;
pub mod validate;
pub mod vggt_evidence;

use crate::metrics::median;
use crate::reconstruct::{Point, Reconstruction};
use absolute::{AbsolutePose, Similarity2, TileGeo, locate};
pub(crate) use aligner::Aligner;
use aligner::*;
use bev::{Bev, BevFrame, rasterise};
use confirm::Check;
use court::*;
#[cfg(target_arch = "wasm32")]
pub(crate) use court::{Duels, Renders};
pub use evidence::{CandidateEvidence, Evidence};
use geometry::*;
use image::RgbImage;
use matcher::{Alignment, RIVAL_SHARE, Raster};
use nalgebra::Vector3;
#[cfg(target_arch = "wasm32")]
pub(crate) use retrieval::Queries;
use retrieval::*;
use round::*;
pub use validate::Validation;

/// Why the localizer gave no answer. The messages name what was missing or wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocalizeError {
    /// The progress callback asked to stop.
    #[error("cancelled")]
    Cancelled,
    /// A user-set option out of its range ([`LocalizeOptions::validate`]).
    #[error("{0}")]
    Options(String),
    /// No ground plane or BEV could be made of the reconstruction ([`groundwork`]).
    #[error("{0}")]
    Ground(String),
    /// The gallery's tiles, descriptors or an engine's evidence do not fit together.
    #[error("{0}")]
    Gallery(String),
    #[error("no candidate tile could be aligned with the BEV")]
    NothingAligned,
    /// A geometric degeneracy inside the rounds (an unaligned choice, a refined BEV without axes).
    #[error("{0}")]
    Degenerate(&'static str),
}

/// A gallery tile with its geography.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub struct GalleryTile {
    pub id: String,
    #[serde(with = "crate::par::rgb")]
    pub image: RgbImage,
    pub geo: TileGeo,
}

/// Options of the localizer; the defaults are the method's.
#[derive(Debug, Clone)]
pub struct LocalizeOptions {
    pub top_k: usize,
    /// BEV refinement iterations (0–3).
    pub refine: usize,
    pub validation: Validation,
    /// UAV altitudes (m above ground) tried to set the BEV's metric scale before alignment.
    pub altitudes_m: Vec<f64>,
    /// Largest BEV side in pixels.
    pub max_bev_px: u32,
    /// The BEV holds the points within this many camera heights of some camera's nadir
    /// (infinite: every point).
    pub near_heights: f64,
    /// Places (best-scored first) whose confirmation is weighed before the answer is chosen
    /// (1: the validation's choice alone).
    pub contenders: usize,
    /// Tiles of the overall ranking that the first round aligns, each under its
    /// `altitudes_aligned` nearest altitude hypotheses, and tiles each altitude hypothesis brings
    /// by its own retrieval: at most 7 × 5 + 7 × 3 = 56 alignments. Counts tried on the standard
    /// suite (docs/RESULTS.md, "Results on the standard suite"): facts about that suite.
    pub ranked: usize,
    pub per_altitude: usize,
    pub altitudes_aligned: usize,
    /// An answer below this confidence carries a warning naming what was weak (0.3, set on the
    /// standard suite's right and wrong answers: docs/RESULTS.md, "Confidence").
    pub warn_below: f64,
    pub seed: u64,
    /// How a candidate tile is aligned with the BEV.
    pub matcher: Matcher,
    /// The learned matcher's network, for [`Matcher::Learned`] and [`Matcher::Both`].
    pub learned: Option<std::sync::Arc<matcher::learned::Learned>>,
    /// Every candidate's placement and its other correlation peaks judged by the fit of the
    /// whole BEV to the gallery's mosaic ([`mosaic`]) after the confirmation, which the
    /// winner overrules when it is elsewhere.
    pub mosaic: bool,
}

/// The BEV-to-tile alignment: the correlation matcher ([`matcher::align`]: heading and scale
/// hypotheses, masked NCC of gradients), the learned one ([`matcher::learned`]: XFeat matches
/// and RANSAC, the placement then scored by the same NCC without search), or both (the learned
/// placement where its matches agree, the correlation's otherwise).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(not(target_arch = "wasm32"), derive(clap::ValueEnum))]
pub enum Matcher {
    Correlation,
    Learned,
    Both,
}

/// The names the command line (clap) and the page use.
impl std::str::FromStr for Matcher {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "correlation" => Ok(Matcher::Correlation),
            "learned" => Ok(Matcher::Learned),
            "both" => Ok(Matcher::Both),
            other => Err(format!("{other:?} is not correlation|learned|both")),
        }
    }
}

impl Default for LocalizeOptions {
    fn default() -> Self {
        LocalizeOptions {
            top_k: 10,
            refine: 0,
            validation: Validation::Both,
            altitudes_m: (0..7).map(|k| 50.0 * 2f64.sqrt().powi(k)).collect(),
            max_bev_px: 1024,
            near_heights: 2.5,
            contenders: 3,
            ranked: 7,
            per_altitude: 3,
            altitudes_aligned: 5,
            warn_below: 0.3,
            seed: 11,
            matcher: Matcher::Correlation,
            learned: None,
            mosaic: true,
        }
    }
}

impl LocalizeOptions {
    /// The one check of user-set options, for the command line and the page alike: a message
    /// naming the option and its range.
    pub fn validate(&self) -> Result<(), LocalizeError> {
        let bad = |m: String| Err(LocalizeError::Options(m));
        if !(1..=100).contains(&self.top_k) {
            return bad(format!(
                "top_k {}: candidates aligned must be 1–100",
                self.top_k
            ));
        }
        if self.ranked == 0 || self.altitudes_aligned == 0 {
            return bad(format!(
                "ranked {} and altitudes_aligned {}: at least one tile under one altitude",
                self.ranked, self.altitudes_aligned
            ));
        }
        if !(0.0..=1.0).contains(&self.warn_below) {
            return bad(format!(
                "warn_below {}: a confidence in 0–1",
                self.warn_below
            ));
        }
        if self.refine > 3 {
            return bad(format!("refine {}: at most 3 iterations", self.refine));
        }
        if self.matcher != Matcher::Correlation && self.learned.is_none() {
            return bad(format!(
                "matcher {:?}: the XFeat weights are not loaded ({})",
                self.matcher,
                crate::xfeat::WEIGHTS_HINT
            ));
        }
        Ok(())
    }
}

/// One aligned and validated candidate.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Candidate {
    pub tile: usize,
    pub retrieval: f32,
    pub alignment: Option<Alignment>,
    /// Metres per local unit implied by the alignment.
    pub meters_per_unit: f64,
    /// Other translations at the alignment's heading and scale that fit the tile nearly as
    /// well (full tile pixels; [`matcher::alternatives`]), for the [`mosaic`] to weigh.
    pub alternatives: Vec<Similarity2>,
    pub geometric: f64,
    pub feature: f64,
    pub score: f64,
}

/// What the localizer found.
pub struct Localization {
    /// Every tile ranked by its final retrieval similarity, best first.
    pub ranking: Vec<(usize, f32)>,
    /// The top-K candidates of the last round, in ranking order.
    pub candidates: Vec<Candidate>,
    /// Index into `candidates` of the reference candidate.
    pub chosen: Option<usize>,
    /// Per frame of the reconstruction.
    pub frames: Vec<Option<AbsolutePose>>,
    /// In [0, 1]: the agreement of independent placements (0.5 when unknown) times
    /// `0.5 + 0.5 · strength` times distinctness ([`confirm::confidence`]), less the runner-up
    /// place's.
    pub confidence: f64,
    /// Where the clip looks on average: the optical axes' mean ground intersection.
    pub look_point: Option<crate::geo::LatLon>,
    /// The share of other candidate tiles covering the chosen place that agree with it
    /// ([`validate::consensus`]); `None` when no other tile covers it.
    pub agreement: Option<f64>,
    /// The chosen place's correlation: the best of the candidates that put the BEV there.
    pub peak: f64,
    /// The chosen place's [`Alignment::margin`] ([`confirm::Confirmed::margin`]).
    pub margin: f64,
    /// The runner-up place's confidence before the lead was taken (`None`: no other contender).
    pub rival: Option<f64>,
    /// The gallery's mosaic's least lead for the chosen place ([`confirm::Confirmed::mosaic_lead`]).
    pub mosaic_lead: Option<f64>,
    /// The BEV the chosen candidate was aligned with (north-up after a refinement round).
    pub bev: Bev,
    /// The chosen candidate's map from `bev`'s pixels to its tile's pixels.
    pub bev_to_tile: Option<Similarity2>,
    pub warnings: Vec<String>,
    pub timings_ms: Vec<(&'static str, f64)>,
}

/// The stages every engine's evidence builds on: the ground plane, the cameras' median height
/// above it (local units) and the first BEV, whose axes follow the first camera's view direction
/// and whose cell follows the point density.
pub struct Groundwork {
    pub plane: ground::Plane,
    pub height: f64,
    /// The points the BEVs are drawn from: those over the ground near the cameras.
    pub points: Vec<Point>,
    pub centroid: Vector3<f64>,
    pub forward: Vector3<f64>,
    /// Local units per BEV cell.
    pub cell: f64,
    pub bev: Bev,
    /// The ground was levelled under a straight track ([`ground::straight`]): its slope along
    /// the track, if any, is in the plane, and the answer's confidence is capped at
    /// [`SLOPED_TRACK_CONFIDENCE`].
    pub unlevelled_slope: bool,
    pub warnings: Vec<String>,
    pub timings_ms: Vec<(&'static str, f64)>,
}

/// The most confidence an answer can have when the ground slopes under a straight track
/// ([`Groundwork::unlevelled_slope`]): below the 0.3 warning, since a slope along the track
/// that the clip cannot tell from the gimbal's pitch moves the place by the height times its
/// tangent (QGIS's village flyover: 10 m at 300 m; `bench --suite photo`).
pub const SLOPED_TRACK_CONFIDENCE: f64 = 0.25;

impl Groundwork {
    /// A tile's side in BEV pixels when the UAV flies `altitude_m` above the ground.
    pub fn tile_side_px(&self, tile: &TileGeo, altitude_m: f64) -> f64 {
        let tile_m = tile.meters_per_pixel * f64::from(tile.width);
        tile_m / (self.cell * altitude_m / self.height)
    }
}

/// Fits the ground plane and draws the first BEV; errors when the reconstruction has no frame,
/// no plausible ground or an almost empty BEV.
pub fn groundwork(rec: &Reconstruction, o: &LocalizeOptions) -> Result<Groundwork, LocalizeError> {
    let mut laps = crate::timings::Laps::after(Vec::new());
    let mut warnings = Vec::new();
    let reg = rec.registered();
    let cams: Vec<Vector3<f64>> = reg
        .iter()
        .filter_map(|&f| rec.frames[f].camera_to_world.map(|p| p.t))
        .collect();
    if cams.is_empty() {
        return Err(LocalizeError::Ground("no frame was reconstructed".into()));
    }
    let pts: Vec<Vector3<f64>> = rec.points.iter().map(|p| p.xyz).collect();
    let fit = ground::fit(&pts, &cams, o.seed).map_err(LocalizeError::Ground)?;
    let rights: Vec<Vector3<f64>> = reg
        .iter()
        .filter_map(|&f| {
            rec.frames[f]
                .camera_to_world
                .map(|p| p.r.column(0).into_owned())
        })
        .collect();
    let plane = ground::level(&fit, &rights, &pts);
    let levelled = plane != fit.plane;
    if levelled {
        let tilt = plane.normal.angle(&fit.plane.normal).to_degrees();
        warnings.push(format!(
            "the ground is not flat: the best plane through it is {tilt:.1}° off the cameras' horizon, so the BEV is drawn level by the horizon"
        ));
    }
    let unlevelled_slope = levelled && ground::straight(&rights);
    if unlevelled_slope {
        warnings.push(format!(
            "a straight track over sloping ground: the horizon levels the ground only across the track, so a slope along it is drawn into the BEV and the place may slide along the track (confidence at most {SLOPED_TRACK_CONFIDENCE})"
        ));
    }
    let mut heights: Vec<f64> = cams.iter().map(|c| plane.height(c)).collect();
    let height = median(&mut heights);
    // Far terrain is left out: an oblique view's ground resolution falls as 1 + (d / h)², so
    // 2.5 camera heights from the track a pixel covers 7× the ground it covers below the camera,
    // and past that the sparse far terrain (often beyond the mapped area) fills the BEV.
    let points = ground::near(&rec.points, &cams, &plane, o.near_heights * height);
    if points.len() < 100 {
        return Err(LocalizeError::Ground(format!(
            "only {} of {} points lie within {} camera heights of the cameras' ground track: no BEV",
            points.len(),
            rec.points.len(),
            o.near_heights
        )));
    }
    let pts: Vec<Vector3<f64>> = points.iter().map(|p| p.xyz).collect();
    laps.lap("ground");

    let forward = rec.frames[reg[0]]
        .camera_to_world
        .map(|p| p.r.column(2).into_owned())
        .unwrap_or(Vector3::y());
    let centroid = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let probe = BevFrame::new(&plane, &centroid, &forward, 1.0, 1, 1).ok_or(
        LocalizeError::Degenerate("the cameras look straight down the ground normal: no BEV axes"),
    )?;
    let (half, cell) = footprint(&probe, &pts, o.max_bev_px);
    let side = ((2.0 * half / cell).ceil() as u32).clamp(16, o.max_bev_px);
    let frame = BevFrame::new(&plane, &centroid, &forward, cell, side, side)
        .ok_or(LocalizeError::Degenerate("degenerate BEV frame"))?;
    let bev = rasterise(&points, &frame);
    if bev.valid_share() < 0.05 {
        return Err(LocalizeError::Ground(format!(
            "the BEV is almost empty ({:.1} % of {side}×{side} cells seen)",
            100.0 * bev.valid_share()
        )));
    }
    if bev.valid_share() < 0.2 {
        warnings.push(format!(
            "the BEV is sparse: {:.0} % of its cells seen",
            100.0 * bev.valid_share()
        ));
    }
    laps.lap("bev");
    Ok(Groundwork {
        plane,
        height,
        points,
        centroid,
        forward,
        cell,
        bev,
        unlevelled_slope,
        warnings,
        timings_ms: laps.timings,
    })
}

/// Localizes a reconstruction, its ground and first BEV in `gw` ([`groundwork`]), against a
/// gallery whose tile descriptors are `descriptors`. An engine's own `evidence` (retrieval
/// similarities, validation terms of its top-K, built on the same `gw`) takes the place of the
/// BEV's in the first round. Each round aligns its candidates, scores and confirms them; a
/// refinement round starts again from the last round's answer, north-up at its scale.
pub fn localize(
    rec: &Reconstruction,
    mut gw: Groundwork,
    tiles: &[GalleryTile],
    descriptors: &[Vec<f32>],
    o: &LocalizeOptions,
    evidence: Option<&Evidence>,
    progress: &mut dyn FnMut(&str, f64) -> bool,
) -> Result<Localization, LocalizeError> {
    if tiles.is_empty() || descriptors.len() != tiles.len() {
        return Err(LocalizeError::Gallery(format!(
            "gallery: {} tiles and {} descriptors",
            tiles.len(),
            descriptors.len()
        )));
    }
    cancel(progress("retrieval", 0.0))?;
    let mut warnings = std::mem::take(&mut gw.warnings);
    if tiles.len() == 1 {
        warnings.push("gallery: a single tile, so retrieval cannot rank anything".into());
    }
    let mut laps = crate::timings::Laps::after(std::mem::take(&mut gw.timings_ms));
    cancel(progress("retrieval", 0.25))?;
    let retrieved = retrieve(&gw, tiles, descriptors, o, evidence)?;
    laps.lap("retrieval");
    let registered = rec.registered();
    let halves = halves(&gw.points, registered[registered.len() / 2]);
    let aligner = Aligner::new(o, &gw, tiles, &halves);
    let mosaic = mosaic::Mosaic::new(tiles, tiles[0].geo.center);
    let mut query = Query {
        best: retrieved.best.clone(),
        north_up: None,
    };
    let mut previous: Option<Round> = None;
    let mut round = 0;
    loop {
        let ranking = evidence::rank(&query.best.iter().map(|b| b.0).collect::<Vec<_>>());
        let top: Vec<usize> = ranking.iter().take(o.top_k).map(|r| r.0).collect();
        let share = round as f64 / (o.refine + 1) as f64;
        cancel(progress("alignment", 0.4 + 0.5 * share))?;
        let earlier: &[(Candidate, BevFrame)] = previous.as_ref().map_or(&[], |p| &p.cands);
        let known = query.north_up.as_ref().map(|n| n.1);
        let earlier_tiles: Vec<usize> = earlier.iter().map(|c| c.0.tile).collect();
        let jobs = jobs(
            known,
            &top,
            &earlier_tiles,
            &retrieved,
            evidence.is_some(),
            o,
        );
        let towards = query
            .north_up
            .as_ref()
            .map_or(gw.forward, |n| n.0.frame.north);
        let mut cands = aligner.round(&jobs, &towards, earlier, &query.best, o);
        laps.lap(if round == 0 {
            "alignment"
        } else {
            "refinement"
        });
        let evidence = evidence.filter(|_| round == 0);
        let scored = score(&mut cands, tiles, evidence, o.validation);
        laps.lap("validation");
        let confirmed = confirm_round(&aligner, &cands, &scored, &towards, &query.best, o);
        // The gallery's mosaic judges the places the tiles alone cannot tell apart.
        let confirmed = match confirmed {
            Some(c) if o.mosaic => Some(overrule(
                c,
                &mut cands,
                &mosaic,
                &gw.points,
                tiles,
                &mut warnings,
            )),
            c => c,
        };
        laps.lap("confirmation");
        let (this, last) = keep(
            confirmed,
            cands,
            previous.take(),
            (round, o.refine),
            &mut warnings,
        )?;
        if last {
            let loc = place(
                rec,
                &gw,
                this,
                ranking,
                (tiles, o.warn_below),
                warnings,
                laps,
            )?;
            cancel(progress("done", 1.0))?;
            return Ok(loc);
        }
        query = refined_query(&gw, &this, tiles, descriptors, o)?;
        previous = Some(this);
        round += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_carried_alignment_sends_each_ground_point_to_the_same_tile_pixel() {
        let plane = ground::Plane {
            normal: Vector3::new(0.1, -0.2, 1.0).normalize(),
            d: 0.5,
        };
        let c = Vector3::new(1.0, 2.0, 0.3);
        let from = BevFrame::new(&plane, &c, &Vector3::new(1.0, 0.3, 0.0), 0.02, 300, 300).unwrap();
        let to = BevFrame::new(&plane, &c, &Vector3::new(-0.4, 1.0, 0.2), 0.03, 200, 200).unwrap();
        let a = Alignment {
            theta: 0.7,
            scale: 1.3,
            t: [40.0, -25.0],
            peak: 0.5,
            margin: 0.2,
            valid_overlap_px: 0,
            inliers: 0,
        };
        let carried = carry(&a, &from, &to);
        for px in [[10.0, 20.0], [150.0, 30.0], [80.0, 190.0]] {
            let p = to.from_px(px);
            let want = sim(&a).apply(from.to_px(&p).0);
            let got = carried.apply(px);
            assert!(
                (want[0] - got[0]).hypot(want[1] - got[1]) < 1e-6,
                "{want:?} {got:?}"
            );
        }
        assert!((carried.scale - 1.3 * 0.03 / 0.02).abs() < 1e-9);
    }
}
