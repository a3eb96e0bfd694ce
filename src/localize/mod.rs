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
pub mod validate;
pub mod vggt;

use crate::metrics::median;
use crate::reconstruct::{Point, Reconstruction};
use absolute::{AbsolutePose, Similarity2, TileGeo, locate};
use aligner::*;
use bev::{Bev, BevFrame, rasterise};
use confirm::Check;
use court::*;
pub use evidence::{CandidateEvidence, Evidence};
use geometry::*;
use image::RgbImage;
use matcher::{Alignment, RIVAL_SHARE, Raster};
use nalgebra::Vector3;
pub use validate::Validation;

/// A gallery tile with its geography.
pub struct GalleryTile {
    pub id: String,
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
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "wasm32"), derive(clap::ValueEnum))]
pub enum Matcher {
    Correlation,
    Learned,
    Both,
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
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=100).contains(&self.top_k) {
            return Err(format!(
                "top_k {}: candidates aligned must be 1–100",
                self.top_k
            ));
        }
        if self.refine > 3 {
            return Err(format!("refine {}: at most 3 iterations", self.refine));
        }
        if self.matcher != Matcher::Correlation && self.learned.is_none() {
            return Err(format!(
                "matcher {:?}: the XFeat weights are not loaded ({})",
                self.matcher,
                crate::xfeat::WEIGHTS_HINT
            ));
        }
        Ok(())
    }
}

/// One aligned and validated candidate.
#[derive(Debug, Clone)]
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

fn now() -> web_time::Instant {
    web_time::Instant::now()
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
    pub warnings: Vec<String>,
    pub timings_ms: Vec<(&'static str, f64)>,
}

impl Groundwork {
    /// A tile's side in BEV pixels when the UAV flies `altitude_m` above the ground.
    pub fn tile_side_px(&self, tile: &TileGeo, altitude_m: f64) -> f64 {
        let tile_m = tile.meters_per_pixel * f64::from(tile.width);
        tile_m / (self.cell * altitude_m / self.height)
    }
}

/// Fits the ground plane and draws the first BEV; errors when the reconstruction has no frame,
/// no plausible ground or an almost empty BEV.
pub fn groundwork(rec: &Reconstruction, o: &LocalizeOptions) -> Result<Groundwork, String> {
    let mut timings = Vec::new();
    let mut warnings = Vec::new();
    let mut t0 = now();
    let reg = rec.registered();
    let cams: Vec<Vector3<f64>> = reg
        .iter()
        .filter_map(|&f| rec.frames[f].camera_to_world.map(|p| p.t))
        .collect();
    if cams.is_empty() {
        return Err("no frame was reconstructed".into());
    }
    let pts: Vec<Vector3<f64>> = rec.points.iter().map(|p| p.xyz).collect();
    let plane = ground::fit(&pts, &cams, o.seed)?.plane;
    let mut heights: Vec<f64> = cams.iter().map(|c| plane.height(c)).collect();
    let height = median(&mut heights);
    // Far terrain is left out: an oblique view's ground resolution falls as 1 + (d / h)², so
    // 2.5 camera heights from the track a pixel covers 7× the ground it covers below the camera,
    // and past that the sparse far terrain (often beyond the mapped area) fills the BEV.
    let points = ground::near(&rec.points, &cams, &plane, o.near_heights * height);
    if points.len() < 100 {
        return Err(format!(
            "only {} of {} points lie within {} camera heights of the cameras' ground track: no BEV",
            points.len(),
            rec.points.len(),
            o.near_heights
        ));
    }
    let pts: Vec<Vector3<f64>> = points.iter().map(|p| p.xyz).collect();
    timings.push(("ground", t0.elapsed().as_secs_f64() * 1e3));
    t0 = now();

    let forward = rec.frames[reg[0]]
        .camera_to_world
        .map(|p| p.r.column(2).into_owned())
        .unwrap_or(Vector3::y());
    let centroid = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let probe = BevFrame::new(&plane, &centroid, &forward, 1.0, 1, 1)
        .ok_or("the cameras look straight down the ground normal: no BEV axes")?;
    let (half, cell) = footprint(&probe, &pts, o.max_bev_px);
    let side = ((2.0 * half / cell).ceil() as u32).clamp(16, o.max_bev_px);
    let frame = BevFrame::new(&plane, &centroid, &forward, cell, side, side)
        .ok_or("degenerate BEV frame")?;
    let bev = rasterise(&points, &frame);
    if bev.valid_share() < 0.05 {
        return Err(format!(
            "the BEV is almost empty ({:.1} % of {side}×{side} cells seen)",
            100.0 * bev.valid_share()
        ));
    }
    if bev.valid_share() < 0.2 {
        warnings.push(format!(
            "the BEV is sparse: {:.0} % of its cells seen",
            100.0 * bev.valid_share()
        ));
    }
    timings.push(("bev", t0.elapsed().as_secs_f64() * 1e3));
    Ok(Groundwork {
        plane,
        height,
        points,
        centroid,
        forward,
        cell,
        bev,
        warnings,
        timings_ms: timings,
    })
}

/// Localizes a reconstruction, its ground and first BEV in `gw` ([`groundwork`]), against a
/// gallery whose tile descriptors are `descriptors`. An engine's own `evidence` (retrieval
/// similarities, validation terms of its top-K, built on the same `gw`) takes the place of the
/// BEV's in the first round.
pub fn localize(
    rec: &Reconstruction,
    gw: Groundwork,
    tiles: &[GalleryTile],
    descriptors: &[Vec<f32>],
    o: &LocalizeOptions,
    evidence: Option<&Evidence>,
    progress: &mut dyn FnMut(&str, f64) -> bool,
) -> Result<Localization, String> {
    if tiles.is_empty() || descriptors.len() != tiles.len() {
        return Err(format!(
            "gallery: {} tiles and {} descriptors",
            tiles.len(),
            descriptors.len()
        ));
    }
    cancel(progress("retrieval", 0.0))?;
    let Groundwork {
        plane,
        height: h,
        points,
        centroid,
        forward,
        cell,
        bev: first,
        mut warnings,
        timings_ms: mut timings,
    } = gw;
    if tiles.len() == 1 {
        warnings.push("gallery: a single tile, so retrieval cannot rank anything".into());
    }
    let mut t0 = now();
    let mut lap = |name, t0: &mut web_time::Instant| {
        timings.push((name, t0.elapsed().as_secs_f64() * 1e3));
        *t0 = now();
    };
    let reg = rec.registered();
    let frame = first.frame;
    cancel(progress("retrieval", 0.25))?;
    let Retrieved {
        scales,
        per_altitude,
        mut best,
    } = retrieve(&first, h, cell, tiles, descriptors, o, evidence)?;
    lap("retrieval", &mut t0);

    // The points of the first and of the second half of the clip, for the confirmation.
    let split = reg[reg.len() / 2];
    let halves: [Vec<Point>; 2] = [
        points.iter().filter(|p| p.frame < split).copied().collect(),
        points
            .iter()
            .filter(|p| p.frame >= split)
            .copied()
            .collect(),
    ];
    let mut round = 0;
    let mut north_up: Option<(Bev, f64)> = None;
    // The last round: a refinement round aligns its candidates again, starting from where they
    // were, and keeps it if it aligns nothing itself.
    let mut previous: Option<Round> = None;
    let aligner = Aligner::new(o);
    let mosaic = mosaic::Mosaic::new(tiles, tiles[0].geo.center);
    loop {
        let ranking = evidence::rank(&best.iter().map(|b| b.0).collect::<Vec<_>>());
        let top: Vec<usize> = ranking.iter().take(o.top_k).map(|r| r.0).collect();
        cancel(progress(
            "alignment",
            0.4 + 0.5 * round as f64 / (o.refine + 1) as f64,
        ))?;
        // The last round's candidates, each with the BEV frame it was aligned in.
        let earlier: &[(Candidate, BevFrame)] = previous.as_ref().map_or(&[], |p| &p.cands);
        // (tile, metres per unit) pairs to align. The altitude is one unknown for the whole
        // clip, so in the first round each altitude hypothesis also brings its own best tiles,
        // at the scale its retrieval implies; an engine's ranking brings its top K alone, each
        // under the altitude hypotheses nearest its scale; a refinement round aligns its top K
        // and the last round's candidates at the known scale, so it can only add candidates.
        let jobs: Vec<(usize, f64)> = match &north_up {
            Some(n) => {
                let mut tiles = top.clone();
                let last = earlier.iter().map(|c| c.0.tile);
                tiles.extend(last.filter(|i| !top.contains(i)));
                tiles.into_iter().map(|i| (i, n.1)).collect()
            }
            None => {
                let (ranked, each) = match evidence {
                    Some(_) => (top.len(), 0),
                    None => (RANKED, PER_ALTITUDE),
                };
                let ranked: Vec<(usize, f64)> =
                    top.iter().take(ranked).map(|&i| (i, best[i].1)).collect();
                first_round_jobs(&per_altitude, &scales, &ranked, each)
            }
        };
        let towards = north_up.as_ref().map_or(forward, |n| n.0.frame.north);
        let aligned: Vec<(Candidate, BevFrame)> = crate::par::map(jobs.len(), |k| {
            let (i, m) = jobs[k];
            let from = earlier
                .iter()
                .find(|c| c.0.tile == i)
                .and_then(|(c, f)| Some((c.alignment?, *f)));
            align_candidate(
                &aligner, &points, &plane, &centroid, &towards, i, &tiles[i], m, cell, best[i].0,
                &frame, from, o.mosaic,
            )
        });
        let mut cands = agreeing_hypotheses(aligned, tiles, o.top_k);
        lap(
            if round == 0 {
                "alignment"
            } else {
                "refinement"
            },
            &mut t0,
        );
        let Scored {
            chosen,
            peaks,
            margins,
            placed,
            origin: g0,
        } = score(
            &mut cands,
            tiles,
            evidence.filter(|_| round == 0),
            o.validation,
        );
        lap("validation", &mut t0);
        // The round's answer (which a refinement starts from) is its best-confirmed place.
        let confirmed = chosen.map(|ci| {
            let taken: Vec<usize> = cands.iter().map(|c| c.0.tile).collect();
            confirm::confirm(
                &taken,
                &cands.iter().map(|c| c.0.score).collect::<Vec<_>>(),
                &peaks,
                &margins,
                &placed,
                ci,
                agreement_tol_m(&tiles[cands[ci].0.tile].geo),
                o.contenders,
                |place| covering(tiles, g0.center, place, &taken, 3),
                |k, check| {
                    let (i, pts) = match check {
                        Check::Half { tile, half } => (tile, &halves[half][..]),
                        Check::Cover { tile } => (tile, &points[..]),
                    };
                    let m = cands[k].0.meters_per_unit;
                    let (c2, f2) = align_candidate(
                        &aligner, pts, &plane, &centroid, &towards, i, &tiles[i], m, cell,
                        best[i].0, &frame, None, false,
                    );
                    placement(&c2, &f2, tiles, g0.center)
                },
            )
        });
        // The gallery's mosaic judges the places the tiles alone cannot tell apart.
        let confirmed = match confirmed {
            Some(c) if o.mosaic => Some(overrule(
                c,
                &mut cands,
                &mosaic,
                &points,
                tiles,
                &mut warnings,
            )),
            c => c,
        };
        lap("confirmation", &mut t0);
        // A refinement round that aligns nothing keeps the round before it.
        let (this, last) = match (confirmed, previous.take()) {
            (Some(confirmed), _) => {
                let this = Round { cands, confirmed };
                (this, round >= o.refine)
            }
            (None, Some(p)) => {
                warnings.push(format!(
                    "refinement round {round} aligned no candidate tile; round {} is kept",
                    round - 1
                ));
                (p, true)
            }
            (None, None) => return Err("no candidate tile could be aligned with the BEV".into()),
        };
        let Round { cands, confirmed } = if last {
            this
        } else {
            previous.insert(this).clone()
        };
        let warning = (confirmed.confidence < 0.3 && !confirmed.overruled)
            .then(|| low_confidence(&confirmed, &cands, tiles));
        let confirm::Confirmed {
            chosen: ci,
            agreement,
            peak,
            margin,
            rival,
            confidence,
            overruled: _,
            mosaic_lead,
        } = confirmed;
        if !last {
            // Refine: the chosen alignment fixes heading and scale; redraw the BEV north-up at
            // the tile's resolution and retrieve again with that scale.
            let (c, f) = &cands[ci];
            let a = c.alignment.ok_or("unaligned candidate")?;
            let g = &tiles[c.tile].geo;
            let m = c.meters_per_unit;
            let k = shrink(cell * m, g.meters_per_pixel);
            let north = rotate_to_north(f, &a);
            let nside = (2 * g.width.max(g.height) / k).clamp(32, o.max_bev_px);
            let ncell = f64::from(k) * g.meters_per_pixel / m;
            let nf = BevFrame::new(&plane, &centroid, &north, ncell, nside, nside)
                .ok_or("degenerate refined BEV")?;
            let nb = rasterise(&points, &nf);
            let r = raster_of(&nb);
            let c2 = [f64::from(nside) / 2.0; 2];
            let q = matcher::query_descriptors(&r, c2, f64::from(g.width / k));
            for (i, d) in descriptors.iter().enumerate() {
                best[i] = (matcher::similarity(&q, d), m);
            }
            north_up = Some((nb, m));
            round += 1;
            continue;
        }
        let (c, f) = &cands[ci];
        let a = sim(&c.alignment.ok_or("unaligned candidate")?);
        let g = tiles[c.tile].geo;
        let frames = rec
            .frames
            .iter()
            .map(|fr| fr.camera_to_world.map(|p| locate(&p, f, &a, &g)))
            .collect();
        let look_point = look_point(rec, &plane).map(|p| {
            let ([x, y], _) = f.to_px(&p);
            let (e, n) = g.east_north(a.apply([x, y]));
            crate::geo::from_east_north(g.center, e, n)
        });
        warnings.extend(warning);
        let bev = rasterise(&points, f);
        let bev_to_tile = Some(a);
        let chosen_k = Some(ci);
        let candidates = cands.into_iter().map(|c| c.0).collect();
        lap("absolute pose", &mut t0);
        cancel(progress("done", 1.0))?;
        return Ok(Localization {
            ranking,
            candidates,
            chosen: chosen_k,
            frames,
            confidence,
            agreement,
            peak,
            margin,
            rival: rival.map(|r| r.1),
            mosaic_lead,
            look_point,
            bev,
            bev_to_tile,
            warnings,
            timings_ms: timings,
        });
    }
}

/// Retrieval under each altitude hypothesis (metres per local unit = altitude / height).
struct Retrieved {
    /// Per hypothesis: metres per local unit.
    scales: Vec<f64>,
    /// Per tile and hypothesis: the similarity and the scale it implies.
    per_altitude: Vec<Vec<(f32, f64)>>,
    /// Per tile: the best over every hypothesis (its similarity the engine's, when it ranks).
    best: Vec<(f32, f64)>,
}

fn retrieve(
    first: &Bev,
    h: f64,
    cell: f64,
    tiles: &[GalleryTile],
    descriptors: &[Vec<f32>],
    o: &LocalizeOptions,
    evidence: Option<&Evidence>,
) -> Result<Retrieved, String> {
    let side = first.frame.width;
    let raster = raster_of(first);
    let centre = [f64::from(side) / 2.0; 2];
    let tile_m = tiles[0].geo.meters_per_pixel * f64::from(tiles[0].geo.width);
    let queries: Vec<(f64, Vec<Vec<f32>>)> = crate::par::map(o.altitudes_m.len(), |k| {
        let m = o.altitudes_m[k] / h;
        (
            m,
            matcher::query_descriptors(&raster, centre, tile_m / (cell * m)),
        )
    });
    // Per tile and altitude hypothesis: the similarity and the scale it implies.
    let per_altitude: Vec<Vec<(f32, f64)>> = crate::par::map(descriptors.len(), |i| {
        queries
            .iter()
            .map(|(m, q)| {
                let (s, idx) = matcher::descriptor::best_match(q, &descriptors[i]);
                (
                    s,
                    m / matcher::descriptor::SCALES[idx / matcher::descriptor::ROTATIONS],
                )
            })
            .collect()
    });
    // Per tile: the best over every hypothesis.
    let mut best: Vec<(f32, f64)> = per_altitude
        .iter()
        .map(|v| {
            v.iter()
                .copied()
                .fold((-1.0, 0.0), |b, x| if x.0 > b.0 { x } else { b })
        })
        .collect();
    if let Some(ev) = evidence {
        if ev.retrieval.len() != tiles.len() {
            return Err(format!(
                "engine evidence: {} retrieval similarities for {} tiles",
                ev.retrieval.len(),
                tiles.len()
            ));
        }
        // The engine's similarity ranks; the BEV's retrieval still suggests the scale.
        for (b, &s) in best.iter_mut().zip(&ev.retrieval) {
            b.0 = s;
        }
    }
    Ok(Retrieved {
        scales: queries.iter().map(|q| q.0).collect(),
        per_altitude,
        best,
    })
}

/// A round's validated candidates as the confirmation reads them.
struct Scored {
    /// The validation's choice: the aligned candidate of the best score.
    chosen: Option<usize>,
    peaks: Vec<f64>,
    margins: Vec<f64>,
    /// Where each candidate puts the BEV, in metres around `origin`'s centre.
    placed: Vec<validate::Placement>,
    origin: TileGeo,
}

/// The validation: each candidate's geometric and feature scores (an engine's own terms when it
/// gives them, as in the first round) and its score under `validation`.
fn score(
    cands: &mut [(Candidate, BevFrame)],
    tiles: &[GalleryTile],
    evidence: Option<&Evidence>,
    validation: Validation,
) -> Scored {
    let top: Vec<usize> = cands.iter().map(|c| c.0.tile).collect();
    let valid: Vec<f64> = cands
        .iter()
        .map(|c| c.0.alignment.map_or(0.0, |a| a.valid_overlap_px as f64))
        .collect();
    let dist: Vec<f64> = cands
        .iter()
        .map(|(c, f)| {
            let g = &tiles[c.tile].geo;
            c.alignment.map_or(f64::from(g.width), |a| {
                let p = sim(&a).apply([f64::from(f.width) / 2.0, f64::from(f.height) / 2.0]);
                (p[0] - f64::from(g.width) / 2.0).hypot(p[1] - f64::from(g.height) / 2.0)
            })
        })
        .collect();
    let peaks: Vec<f64> = cands
        .iter()
        .map(|c| c.0.alignment.map_or(-1.0, |a| f64::from(a.peak)))
        .collect();
    let margins: Vec<f64> = cands
        .iter()
        .map(|c| c.0.alignment.map_or(0.0, |a| f64::from(a.margin)))
        .collect();
    // An engine's own terms validate, where it gave them for every candidate.
    let terms = evidence.and_then(|ev| ev.terms(&top));
    let (geo, feat) = match &terms {
        Some(t) => (
            validate::geometric(
                &t.iter().map(|c| c.valid).collect::<Vec<_>>(),
                &t.iter().map(|c| c.distance).collect::<Vec<_>>(),
            ),
            validate::feature(&t.iter().map(|c| c.similarity).collect::<Vec<_>>()),
        ),
        None => (
            validate::geometric(&valid, &dist),
            validate::feature(&peaks),
        ),
    };
    // Candidates that put the BEV in one place are one answer: their softmax mass is pooled.
    let g0 = tiles[cands.first().map_or(0, |c| c.0.tile)].geo;
    let placed: Vec<validate::Placement> = cands
        .iter()
        .map(|(c, f)| placement(c, f, tiles, g0.center))
        .collect();
    let feat = validate::pooled(&feat, &placed, agreement_tol_m(&g0));
    for (k, (c, _)) in cands.iter_mut().enumerate() {
        c.geometric = geo[k];
        c.feature = feat[k];
        c.score = match validation {
            Validation::None => f64::from(c.retrieval),
            Validation::Geometric => geo[k],
            Validation::Feature => feat[k],
            Validation::Both => geo[k] + feat[k],
        };
    }
    let chosen = (0..cands.len())
        .filter(|&k| cands[k].0.alignment.is_some())
        .max_by(|&a, &b| cands[a].0.score.total_cmp(&cands[b].0.score));
    Scored {
        chosen,
        peaks,
        margins,
        placed,
        origin: g0,
    }
}

/// The warning of an answer the confidence flags: what it rests on, and the runner-up.
fn low_confidence(
    c: &confirm::Confirmed,
    cands: &[(Candidate, BevFrame)],
    tiles: &[GalleryTile],
) -> String {
    let agreed = c
        .agreement
        .map_or("no other tile covers that place".into(), |a| {
            format!(
                "{:.0} % of the other tiles covering that place agree",
                100.0 * a
            )
        });
    let runner = c.rival.map_or(String::new(), |(k, r)| {
        format!(
            "; the place tile {} gives is confirmed at {r:.2}",
            tiles[cands[k].0.tile].id
        )
    });
    format!(
        "low confidence {:.2}: the chosen place (tile {}) correlates at {:.2} at best and leads the best other placement in its tile by {:.2}, and {agreed}{runner}; the site may not be in the gallery",
        c.confidence, tiles[cands[c.chosen].0.tile].id, c.peak, c.margin,
    )
}

/// One round's validated candidates and its confirmed answer.
#[derive(Clone)]
struct Round {
    cands: Vec<(Candidate, BevFrame)>,
    confirmed: confirm::Confirmed,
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
