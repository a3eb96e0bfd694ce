//! Stages 2–5: ground plane and BEV ([`ground`], [`bev`]), retrieval of the top-K tiles by GeM
//! descriptors ([`matcher`]), alignment of each candidate, validation ([`validate`]) and the
//! confirmation of the best places ([`confirm`]), BEV refinement, and each frame's absolute pose
//! ([`absolute`]).

pub mod absolute;
pub mod bev;
pub mod confirm;
pub mod evidence;
pub mod ground;
pub mod matcher;
pub mod mosaic;
pub mod overlay;
pub mod validate;
pub mod vggt;

use crate::metrics::median;
use crate::reconstruct::{Point, Reconstruction};
use absolute::{AbsolutePose, Similarity2, TileGeo, locate};
use bev::{Bev, BevFrame, rasterise};
use confirm::Check;
pub use evidence::{CandidateEvidence, Evidence};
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
    let side = frame.width;

    // Retrieval under each altitude hypothesis (metres per local unit = altitude / height).
    cancel(progress("retrieval", 0.25))?;
    let raster = raster_of(&first);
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
                let ms: Vec<f64> = queries.iter().map(|q| q.0).collect();
                first_round_jobs(&per_altitude, &ms, &ranked, each)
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
        // In the first round an engine's own terms validate, where it gave them for every
        // candidate.
        let terms = evidence
            .filter(|_| round == 0)
            .and_then(|ev| ev.terms(&top));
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
            c.score = match o.validation {
                Validation::None => f64::from(c.retrieval),
                Validation::Geometric => geo[k],
                Validation::Feature => feat[k],
                Validation::Both => geo[k] + feat[k],
            };
        }
        let chosen = (0..cands.len())
            .filter(|&k| cands[k].0.alignment.is_some())
            .max_by(|&a, &b| cands[a].0.score.total_cmp(&cands[b].0.score));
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
        let confirm::Confirmed {
            chosen: ci,
            agreement,
            peak,
            margin,
            rival,
            confidence,
            overruled,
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
        if confidence < 0.3 && !overruled {
            let agreed = agreement.map_or("no other tile covers that place".into(), |a| {
                format!(
                    "{:.0} % of the other tiles covering that place agree",
                    100.0 * a
                )
            });
            let runner = rival.map_or(String::new(), |(k, r)| {
                format!(
                    "; the place tile {} gives is confirmed at {r:.2}",
                    tiles[cands[k].0.tile].id
                )
            });
            warnings.push(format!(
                "low confidence {confidence:.2}: the chosen place (tile {}) correlates at {peak:.2} at best and leads the best other placement in its tile by {margin:.2}, and {agreed}{runner}; the site may not be in the gallery",
                tiles[c.tile].id,
            ));
        }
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

/// One round's validated candidates and its confirmed answer.
#[derive(Clone)]
struct Round {
    cands: Vec<(Candidate, BevFrame)>,
    confirmed: confirm::Confirmed,
}

/// The mean of the registered cameras' optical-axis intersections with the ground plane.
fn look_point(rec: &Reconstruction, plane: &ground::Plane) -> Option<Vector3<f64>> {
    let hits: Vec<Vector3<f64>> = rec
        .frames
        .iter()
        .filter_map(|f| {
            let p = f.camera_to_world?;
            let d = p.r.column(2).into_owned();
            let down = -plane.normal.dot(&d);
            (down > 1e-3).then(|| p.t + d * (plane.height(&p.t) / down))
        })
        .collect();
    (!hits.is_empty()).then(|| hits.iter().sum::<Vector3<f64>>() / hits.len() as f64)
}

/// Up to `n` tiles not in `taken` whose footprint holds `point` (metres east/north of `origin`)
/// with a 10 % margin, nearest first.
fn covering(
    tiles: &[GalleryTile],
    origin: crate::geo::LatLon,
    point: [f64; 2],
    taken: &[usize],
    n: usize,
) -> Vec<usize> {
    let mut hits: Vec<(f64, usize)> = tiles
        .iter()
        .enumerate()
        .filter(|(i, _)| !taken.contains(i))
        .filter_map(|(i, t)| {
            let (e, no) = crate::geo::east_north(origin, t.geo.center);
            let hw = 0.4 * f64::from(t.geo.width) * t.geo.meters_per_pixel;
            let hh = 0.4 * f64::from(t.geo.height) * t.geo.meters_per_pixel;
            let (dx, dy) = (point[0] - e, point[1] - no);
            (dx.abs() <= hw && dy.abs() <= hh).then_some((dx.hypot(dy), i))
        })
        .collect();
    hits.sort_by(|a, b| a.0.total_cmp(&b.0));
    hits.into_iter().take(n).map(|h| h.1).collect()
}

/// Where a candidate puts the BEV centre, in metres east/north of `origin` (NaN when it could
/// not be aligned: a verdict against), with its tile's footprint.
fn placement(
    c: &Candidate,
    f: &BevFrame,
    tiles: &[GalleryTile],
    origin: crate::geo::LatLon,
) -> validate::Placement {
    let g = &tiles[c.tile].geo;
    let at = |px: [f64; 2]| {
        let (e, n) = g.east_north(px);
        crate::geo::east_north(origin, crate::geo::from_east_north(g.center, e, n))
    };
    let (w, top) = at([0.0, 0.0]);
    let (east, bottom) = at([f64::from(g.width), f64::from(g.height)]);
    let (centre, theta) = c.alignment.map_or(([f64::NAN; 2], f64::NAN), |a| {
        let (e, n) = at(sim(&a).apply([f64::from(f.width) / 2.0, f64::from(f.height) / 2.0]));
        ([e, n], a.theta)
    });
    validate::Placement {
        east_north: centre,
        theta,
        footprint: [w, bottom, east, top],
    }
}

/// Tile pixels per BEV pixel for alignment: the BEV's own density-limited resolution (metres
/// per cell) over the tile's, at least 1.
fn shrink(bev_cell_m: f64, tile_mpp: f64) -> u32 {
    (bev_cell_m / tile_mpp).round().clamp(1.0, 8.0) as u32
}

/// Tile side (pixels) below which the matcher is not asked to work.
const ALIGN_SIDE: u32 = 256;

/// A raster resized to `side`×`side`: colours bilinearly, the mask by nearest neighbour.
fn upsample(r: &Raster, side: u32) -> Raster {
    let (w, h) = r.rgb.dimensions();
    if (w, h) == (side, side) {
        return r.clone();
    }
    let rgb = image::imageops::resize(&r.rgb, side, side, image::imageops::FilterType::Triangle);
    let mask = (0..side * side)
        .map(|k| {
            let x = ((k % side) as u64 * u64::from(w) / u64::from(side)) as usize;
            let y = ((k / side) as u64 * u64::from(h) / u64::from(side)) as usize;
            r.mask[y * w as usize + x]
        })
        .collect();
    Raster { rgb, mask }
}

/// The BEV's colours and mask as the matcher's input.
fn raster_of(b: &Bev) -> Raster {
    Raster {
        rgb: b.rgb.clone(),
        mask: b.mask.clone(),
    }
}

fn cancel(go_on: bool) -> Result<(), String> {
    if go_on {
        Ok(())
    } else {
        Err("cancelled".into())
    }
}

fn sim(a: &Alignment) -> Similarity2 {
    Similarity2 {
        theta: a.theta,
        scale: a.scale,
        t: a.t,
    }
}

/// Half-side of the square around the centroid holding 96 % of the points (local units) and a
/// cell size giving about two points per seen cell, within `max_px` cells a side.
fn footprint(frame: &BevFrame, pts: &[Vector3<f64>], max_px: u32) -> (f64, f64) {
    let mut r: Vec<f64> = pts
        .iter()
        .map(|p| {
            let ([x, y], _) = frame.to_px(p);
            x.abs().max(y.abs())
        })
        .collect();
    r.sort_by(f64::total_cmp);
    let half = r[(r.len() * 96 / 100).min(r.len() - 1)].max(1e-9);
    let cell = ((2.0 * half).powi(2) / (pts.len() as f64 / 2.0)).sqrt();
    (half, cell.max(2.0 * half / f64::from(max_px)))
}

/// The direction in the ground plane that the alignment maps to tile north (image up).
fn rotate_to_north(f: &BevFrame, a: &Alignment) -> Vector3<f64> {
    // Tile up is (0, −1) in pixels; R(−θ) takes it back to BEV pixels (−sin θ, −cos θ), and BEV
    // pixel y points to −north.
    let (s, c) = a.theta.sin_cos();
    f.north * c - f.east * s
}

/// An alignment `a` of a BEV drawn in frame `from` as the similarity from frame `to`'s pixels
/// into the same tile's (both frames lie on one ground plane, so the composite is one).
fn carry(a: &Alignment, from: &BevFrame, to: &BevFrame) -> Similarity2 {
    let map = |px: [f64; 2]| sim(a).apply(from.to_px(&to.from_px(px)).0);
    let (o, x) = (map([0.0, 0.0]), map([1.0, 0.0]));
    let d = [x[0] - o[0], x[1] - o[1]];
    Similarity2 {
        theta: d[1].atan2(d[0]).rem_euclid(std::f64::consts::TAU),
        scale: d[0].hypot(d[1]),
        t: o,
    }
}

/// Metres within which two placements of the BEV centre agree: 2 % of a tile side, ≥ 5 m.
fn agreement_tol_m(g: &TileGeo) -> f64 {
    (0.02 * f64::from(g.width) * g.meters_per_pixel).max(5.0)
}

/// Picks each candidate tile's hypothesis from `aligned` (its alignments under the scale
/// hypotheses tried): the one that the most other candidate tiles agree with (correct
/// alignments of different tiles put the BEV in one place, wrong ones scatter), then the best
/// correlation; keeps the `k` best candidates so judged, in retrieval order.
fn agreeing_hypotheses(
    aligned: Vec<(Candidate, BevFrame)>,
    tiles: &[GalleryTile],
    k: usize,
) -> Vec<(Candidate, BevFrame)> {
    let Some(first) = aligned.first().map(|c| c.0.tile) else {
        return Vec::new();
    };
    let mut tried: Vec<Vec<(Candidate, BevFrame)>> = Vec::new();
    for c in aligned {
        match tried.iter_mut().find(|t| t[0].0.tile == c.0.tile) {
            Some(t) => t.push(c),
            None => tried.push(vec![c]),
        }
    }
    let origin = tiles[first].geo.center;
    let (mut placed, mut group) = (Vec::new(), Vec::new());
    for (g, t) in tried.iter().enumerate() {
        for (c, f) in t {
            placed.push(placement(c, f, tiles, origin));
            group.push(g);
        }
    }
    let support = validate::support(&placed, &group, agreement_tol_m(&tiles[first].geo));
    let key = |s: usize, c: &Candidate| (s, c.alignment.map_or(-1.0, |a| a.peak));
    let by_key = |a: &((Candidate, BevFrame), usize), b: &((Candidate, BevFrame), usize)| {
        key(a.1, &a.0.0)
            .partial_cmp(&key(b.1, &b.0.0))
            .unwrap_or(std::cmp::Ordering::Equal)
    };
    let mut at = 0;
    let mut picks = Vec::new();
    for t in tried {
        let n = t.len();
        let best = t
            .into_iter()
            .zip(support[at..at + n].iter().copied())
            .max_by(by_key)
            .expect("a hypothesis per candidate");
        picks.push(best);
        at += n;
    }
    picks.sort_by(|a, b| by_key(b, a));
    picks.truncate(k.max(1));
    picks.sort_by(|a, b| b.0.0.retrieval.total_cmp(&a.0.0.retrieval));
    picks.into_iter().map(|p| p.0).collect()
}

/// Tiles of the overall ranking that the first round aligns (under their nearest altitude
/// hypotheses), and tiles each altitude hypothesis brings by its own retrieval: at most
/// 7 × 5 + 7 × 3 = 56 alignments (README, "Localization", for the counts tried).
const RANKED: usize = 7;
const PER_ALTITUDE: usize = 3;
/// Altitude hypotheses each ranked tile is aligned under: those nearest its retrieval's scale.
const ALTITUDES_ALIGNED: usize = 5;

/// The first round's (tile, metres per unit) pairs: each of `ranked` (tile, its best retrieval
/// scale) under the `ALTITUDES_ALIGNED` altitude hypotheses (`altitude_ms`, metres per unit)
/// nearest that scale, and each altitude hypothesis's `each` best tiles by its own retrieval;
/// each pair at the scale that altitude's retrieval implies for that tile, none twice.
fn first_round_jobs(
    per_altitude: &[Vec<(f32, f64)>],
    altitude_ms: &[f64],
    ranked: &[(usize, f64)],
    each: usize,
) -> Vec<(usize, f64)> {
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    for &(i, m) in ranked {
        let mut alts: Vec<usize> = (0..altitude_ms.len()).collect();
        alts.sort_by(|&a, &b| {
            (altitude_ms[a] / m)
                .ln()
                .abs()
                .total_cmp(&(altitude_ms[b] / m).ln().abs())
        });
        pairs.extend(alts.into_iter().take(ALTITUDES_ALIGNED).map(|a| (i, a)));
    }
    for a in 0..altitude_ms.len() {
        let sims: Vec<f32> = per_altitude.iter().map(|v| v[a].0).collect();
        for (i, _) in evidence::rank(&sims).into_iter().take(each) {
            if !pairs.contains(&(i, a)) {
                pairs.push((i, a));
            }
        }
    }
    pairs
        .into_iter()
        .map(|(i, a)| (i, per_altitude[i][a].1))
        .collect()
}

/// Draws the BEV for one candidate under the metres-per-unit hypothesis `m` (at the tile pixels
/// per BEV cell that the first BEV's `cell` gives, two tile sides across), upsamples it to the
/// matcher's working resolution and aligns it with the tile shrunk as much; the alignment is
/// in full tile pixels. An `earlier` alignment of the tile (with the frame of its BEV) starts
/// the matcher from there as well.
#[allow(clippy::too_many_arguments)]
/// Aligns candidates with the configured matcher, keeping the learned features it computed:
/// a tile's are the same for every altitude hypothesis, a BEV's for every tile.
struct Aligner<'a> {
    matcher: Matcher,
    learned: Option<&'a matcher::learned::Learned>,
    tiles: Features<(usize, u32)>,
    bevs: Features<(usize, usize, u64, u32, [u64; 3])>,
}

type Features<K> = std::sync::Mutex<
    std::collections::HashMap<K, Option<std::sync::Arc<Vec<crate::xfeat::Features>>>>,
>;

/// The value under `key`, computed (outside the lock) when it is not there yet.
fn cached<K: std::hash::Hash + Eq + Clone>(
    map: &Features<K>,
    key: K,
    make: impl FnOnce() -> Option<Vec<crate::xfeat::Features>>,
) -> Option<std::sync::Arc<Vec<crate::xfeat::Features>>> {
    if let Some(v) = map.lock().expect("not poisoned").get(&key) {
        return v.clone();
    }
    let v = make().map(std::sync::Arc::new);
    map.lock().expect("not poisoned").insert(key, v.clone());
    v
}

impl<'a> Aligner<'a> {
    fn new(o: &'a LocalizeOptions) -> Self {
        Self {
            matcher: o.matcher,
            learned: o.learned.as_deref(),
            tiles: Default::default(),
            bevs: Default::default(),
        }
    }

    /// The alignment of a BEV raster `r` (drawn from `points` in `frame`) with tile `i` shrunk
    /// by `ka` (`small`), with `n` [`matcher::alternatives`] of it.
    fn align(
        &self,
        r: &Raster,
        small: &RgbImage,
        hint: Option<Similarity2>,
        (i, ka, n): (usize, u32, usize),
        (points, frame): (&[Point], &BevFrame),
    ) -> Option<(Alignment, Vec<Similarity2>)> {
        let learned = self
            .learned
            .filter(|_| self.matcher != Matcher::Correlation);
        let Some(l) = learned else {
            return matcher::align_with_alternatives(r, small, hint, n);
        };
        let bev_key = (
            points.as_ptr() as usize,
            points.len(),
            frame.cell.to_bits(),
            frame.width,
            [
                frame.north.x.to_bits(),
                frame.north.y.to_bits(),
                frame.north.z.to_bits(),
            ],
        );
        let bev = cached(&self.bevs, bev_key, || l.bev_features(r).ok());
        let tile = cached(&self.tiles, (i, ka), || {
            l.features(small).ok().map(|f| vec![f])
        });
        let placed = bev
            .zip(tile)
            .and_then(|(b, t)| matcher::learned::place(&b, &t[0], LEARNED_SCALES));
        let found = placed.and_then(|m| {
            let a = matcher::verify(r, small, m.fit.sim)?;
            Some(Alignment {
                inliers: m.fit.inliers.len(),
                ..a
            })
        });
        match self.matcher {
            Matcher::Both if found.is_none_or(|a| a.inliers < MIN_INLIERS) => {
                matcher::align_with_alternatives(r, small, hint, n)
            }
            _ => found.map(|a| (a, matcher::alternatives(r, small, sim(&a), n))),
        }
    }
}

/// Tile pixels per BEV pixel the learned matcher accepts (the correlation matcher's range).
const LEARNED_SCALES: (f64, f64) = (0.75, 1.34);
/// Matches agreeing on a placement for the combined matcher to take the learned one.
const MIN_INLIERS: usize = 12;

#[allow(clippy::too_many_arguments)]
fn align_candidate(
    aligner: &Aligner,
    points: &[crate::reconstruct::Point],
    plane: &ground::Plane,
    centroid: &Vector3<f64>,
    towards: &Vector3<f64>,
    i: usize,
    tile: &GalleryTile,
    m: f64,
    cell: f64,
    retrieval: f32,
    fallback: &BevFrame,
    earlier: Option<(Alignment, BevFrame)>,
    alternatives: bool,
) -> (Candidate, BevFrame) {
    let g = &tile.geo;
    let mut others = Vec::new();
    // The points set the BEV's resolution (k tile pixels a cell); the matcher works on a tile
    // of at least ALIGN_SIDE pixels (ka tile pixels a BEV pixel).
    let k = shrink(cell * m, g.meters_per_pixel);
    let ka = k.min((g.width.max(g.height) / ALIGN_SIDE).max(1));
    let side = (2 * g.width.max(g.height) / k).clamp(32, 1024);
    let k_cell = f64::from(k) * g.meters_per_pixel / m;
    let up = (2 * g.width.max(g.height) / ka).clamp(32, 2048);
    let up_cell = k_cell * f64::from(side) / f64::from(up);
    let frames = BevFrame::new(plane, centroid, towards, k_cell, side, side)
        .zip(BevFrame::new(plane, centroid, towards, up_cell, up, up));
    let (alignment, frame) = match frames {
        Some((drawn, frame)) => {
            let r = upsample(&raster_of(&rasterise(points, &drawn)), up);
            let small = image::imageops::resize(
                &tile.image,
                (g.width / ka).max(16),
                (g.height / ka).max(16),
                image::imageops::FilterType::Triangle,
            );
            let f = f64::from(g.width) / f64::from(small.width());
            // An earlier alignment, carried into this BEV's pixels and the shrunk tile's.
            let hint = earlier.map(|(a, from)| {
                let s = carry(&a, &from, &frame);
                Similarity2 {
                    scale: s.scale / f,
                    t: s.t.map(|v| v / f),
                    ..s
                }
            });
            let n = if alternatives { ALTERNATIVES } else { 0 };
            let found = aligner.align(&r, &small, hint, (i, ka, n), (points, &frame));
            let full = |s: Similarity2| Similarity2 {
                scale: s.scale * f,
                t: s.t.map(|v| v * f),
                ..s
            };
            let found = found.map(|(a, alts)| {
                others = alts.into_iter().map(full).collect();
                a
            });
            let a = found.map(|a| Alignment {
                scale: a.scale * f,
                t: a.t.map(|v| v * f),
                ..a
            });
            (a, frame)
        }
        None => (
            None,
            BevFrame {
                cell: f64::NAN,
                ..*fallback
            },
        ),
    };
    let candidate = Candidate {
        tile: i,
        retrieval,
        alignment,
        meters_per_unit: alignment.map_or(m, |a| a.scale * g.meters_per_pixel / frame.cell),
        alternatives: others,
        geometric: 0.0,
        feature: 0.0,
        score: 0.0,
    };
    (candidate, frame)
}

/// Other local maxima of a tile's correlation surface that the mosaic weighs against its best.
const ALTERNATIVES: usize = 4;

/// The confirmed answer `c`, or the place the mosaic prefers when it is elsewhere ([`arbitrate`]):
/// that candidate's placement, unconfirmed (confidence 0, with a warning naming both places).
fn overrule(
    c: confirm::Confirmed,
    cands: &mut [(Candidate, BevFrame)],
    m: &mosaic::Mosaic,
    points: &[Point],
    tiles: &[GalleryTile],
    warnings: &mut Vec<String>,
) -> confirm::Confirmed {
    let tol = agreement_tol_m(&tiles[cands[c.chosen].0.tile].geo);
    let (k, s, lead) = match arbitrate(m, cands, c.chosen, points, tiles, tol) {
        None => return c,
        Some(Verdict::Upheld { lead }) => {
            return confirm::Confirmed {
                mosaic_lead: Some(lead),
                ..c
            };
        }
        Some(Verdict::Elsewhere { k, s, lead }) => (k, s, lead),
    };
    let origin = tiles[cands[c.chosen].0.tile].geo.center;
    let from = placement(&cands[c.chosen].0, &cands[c.chosen].1, tiles, origin);
    // The candidate's correlation terms stay those of its tile's own best placement.
    let a = cands[k].0.alignment.expect("an aligned candidate");
    cands[k].0.alignment = Some(Alignment {
        theta: s.theta,
        scale: s.scale,
        t: s.t,
        ..a
    });
    cands[k].0.meters_per_unit =
        s.scale * tiles[cands[k].0.tile].geo.meters_per_pixel / cands[k].1.cell;
    let to = placement(&cands[k].0, &cands[k].1, tiles, origin);
    let d = (from.east_north[0] - to.east_north[0]).hypot(from.east_north[1] - to.east_north[1]);
    warnings.push(format!(
        "the gallery's mosaic places the BEV with tile {} {d:.0} m from the confirmed place (tile {}), leading every other place by {lead:.3} or more: the answer is that placement, unconfirmed (low confidence 0.00: neither the clip's halves nor the covering tiles were asked about it)",
        tiles[cands[k].0.tile].id,
        tiles[cands[c.chosen].0.tile].id,
    ));
    confirm::Confirmed {
        chosen: k,
        agreement: None,
        peak: f64::from(a.peak),
        margin: 0.0,
        rival: None,
        confidence: 0.0,
        overruled: true,
        mosaic_lead: Some(lead),
    }
}

/// Rounds in which the winner's grid periods (its tile's alternatives less its best) are tried
/// from the winner both ways, until it stays.
const PERIOD_ROUNDS: usize = 3;

/// The place the mosaic prefers among every candidate's placement and its alternatives, and the
/// winner's grid periods away from it, all scored in the chosen candidate's BEV ([`Court`]).
/// Returns the winner, expressed in the candidate whose tile holds it best, when it is not the
/// chosen place (farther than [`RIVAL_SHARE`] of a tile side), with its least lead over any
/// other place (`tol_m` apart); or, when it is the chosen place, its least lead over the places
/// beyond that radius. `None`: the chosen place was not rendered, or no place beyond it was.
fn arbitrate(
    m: &mosaic::Mosaic,
    cands: &[(Candidate, BevFrame)],
    chosen: usize,
    points: &[Point],
    tiles: &[GalleryTile],
    tol_m: f64,
) -> Option<Verdict> {
    let mut court = Court::new(m, cands, tiles, chosen, points, tol_m);
    let own = |k: usize| cands[k].0.alignment.map(|a| (k, sim(&a)));
    let first: Vec<Hyp> = (0..cands.len())
        .filter_map(own)
        .flat_map(|(k, s)| {
            std::iter::once((k, s)).chain(cands[k].0.alternatives.iter().map(move |a| (k, *a)))
        })
        .collect();
    court.add(&first);
    let (mut best, mut leads) = court.verdict()?;
    for _ in 0..PERIOD_ROUNDS {
        let (k, s) = court.hyps[best];
        let Some(base) = own(k) else { break };
        let o = court.centre(&base);
        let mpp = tiles[cands[k].0.tile].geo.meters_per_pixel;
        let shifted: Vec<Hyp> = cands[k]
            .0
            .alternatives
            .iter()
            .map(|a| {
                let c = court.centre(&(k, *a));
                [c[0] - o[0], c[1] - o[1]]
            })
            .flat_map(|d| [d, [-d[0], -d[1]]])
            .map(|d| {
                let t = [s.t[0] + d[0] / mpp, s.t[1] - d[1] / mpp];
                (k, Similarity2 { t, ..s })
            })
            .collect();
        if court.add(&shifted) == 0 {
            break;
        }
        let (b, l) = court.verdict()?;
        let stays = b == best;
        (best, leads) = (b, l);
        if stays {
            break;
        }
    }
    // The mosaic cannot overrule a place it could not render (too little of the BEV on the
    // gallery there), and within the matcher's rival radius of the confirmed place it is that
    // place.
    let b = court.centre(&own(chosen)?);
    let seen = (0..court.hyps.len()).any(|h| {
        let c = court.centres[h];
        court.drawn[h].is_some() && (c[0] - b[0]).hypot(c[1] - b[1]) <= tol_m
    });
    if !seen {
        return None;
    }
    let a = court.centres[best];
    let g = &tiles[cands[chosen].0.tile].geo;
    let radius = RIVAL_SHARE * f64::from(g.width.max(g.height)) * g.meters_per_pixel;
    if (a[0] - b[0]).hypot(a[1] - b[1]) <= radius {
        return court
            .least_beyond(best, &leads, radius)
            .map(|lead| Verdict::Upheld { lead });
    }
    let (k, s) = court.holder(court.hyps[best]);
    let lead = leads.iter().map(|v| v.1).fold(f64::INFINITY, f64::min);
    Some(Verdict::Elsewhere { k, s, lead })
}

/// What the mosaic says of the confirmed place ([`arbitrate`]).
enum Verdict {
    /// It wins, leading every place beyond the rival radius by `lead` or more.
    Upheld { lead: f64 },
    /// Candidate `k` under `s` wins, leading every other place by `lead` or more.
    Elsewhere { k: usize, s: Similarity2, lead: f64 },
}

/// A place the mosaic weighs: a candidate and a similarity from its BEV frame's pixels into its
/// tile's (full pixels).
type Hyp = (usize, Similarity2);

/// Places rendered from the gallery's mosaic under one BEV (the chosen candidate's, drawn from
/// the points at about [`mosaic::SAMPLES`] a side), and their duels.
struct Court<'a> {
    m: &'a mosaic::Mosaic<'a>,
    cands: &'a [(Candidate, BevFrame)],
    tiles: &'a [GalleryTile],
    coarse: BevFrame,
    samples: mosaic::Samples,
    grey: Vec<f32>,
    tol_m: f64,
    hyps: Vec<Hyp>,
    /// Each held place's BEV centre ([`Court::centre`]).
    centres: Vec<[f64; 2]>,
    drawn: Vec<Option<Vec<f32>>>,
}

impl<'a> Court<'a> {
    fn new(
        m: &'a mosaic::Mosaic<'a>,
        cands: &'a [(Candidate, BevFrame)],
        tiles: &'a [GalleryTile],
        chosen: usize,
        points: &[Point],
        tol_m: f64,
    ) -> Court<'a> {
        let f = cands[chosen].1;
        let q = (f.width / mosaic::SAMPLES).max(1);
        let coarse = BevFrame {
            cell: f.cell * f64::from(q),
            width: f.width / q,
            height: f.height / q,
            ..f
        };
        let bev = rasterise(points, &coarse);
        let samples = mosaic::Samples::new(&bev.rgb, &bev.mask);
        let mut court = Court {
            m,
            cands,
            tiles,
            coarse,
            samples,
            grey: Vec::new(),
            tol_m,
            hyps: Vec::new(),
            centres: Vec::new(),
            drawn: Vec::new(),
        };
        if let Some(a) = cands[chosen].0.alignment {
            let p = court.placement(&(chosen, sim(&a)));
            court.grey = court.samples.grey(court.samples.spacing(&p));
        }
        court
    }

    /// Coarse BEV pixels to metres east/north of the mosaic's origin under `h`.
    fn placement(&self, (k, s): &Hyp) -> mosaic::Placement {
        let (fk, t) = (&self.cands[*k].1, self.cands[*k].0.tile);
        let (g, c) = (&self.tiles[t].geo, self.m.centre(t));
        let at = |p: [f64; 2]| {
            let (e, n) = g.east_north(s.apply(fk.to_px(&self.coarse.from_px(p)).0));
            [e + c[0], n + c[1]]
        };
        let (o, x, y) = (at([0.0, 0.0]), at([1.0, 0.0]), at([0.0, 1.0]));
        [
            x[0] - o[0],
            y[0] - o[0],
            o[0],
            x[1] - o[1],
            y[1] - o[1],
            o[1],
        ]
    }

    /// Where `h` puts the BEV centre (metres east/north of the origin).
    fn centre(&self, h: &Hyp) -> [f64; 2] {
        let p = self.placement(h);
        let (x, y) = (
            f64::from(self.coarse.width) / 2.0,
            f64::from(self.coarse.height) / 2.0,
        );
        [p[0] * x + p[1] * y + p[2], p[3] * x + p[4] * y + p[5]]
    }

    fn apart(&self, a: usize, b: usize) -> bool {
        let (ca, cb) = (self.centres[a], self.centres[b]);
        (ca[0] - cb[0]).hypot(ca[1] - cb[1]) > self.tol_m
    }

    /// Renders the places of `new` that are apart from every place held; returns how many.
    fn add(&mut self, new: &[Hyp]) -> usize {
        let mut fresh: Vec<(Hyp, [f64; 2])> = Vec::new();
        for h in new {
            let c = self.centre(h);
            let near = |d: &[f64; 2]| (c[0] - d[0]).hypot(c[1] - d[1]) <= self.tol_m;
            if !self
                .centres
                .iter()
                .chain(fresh.iter().map(|f| &f.1))
                .any(near)
            {
                fresh.push((*h, c));
            }
        }
        let drawn = crate::par::map(fresh.len(), |i| {
            self.m.render(&self.samples, &self.placement(&fresh[i].0))
        });
        self.hyps.extend(fresh.iter().map(|f| f.0));
        self.centres.extend(fresh.iter().map(|f| f.1));
        self.drawn.extend(drawn);
        fresh.len()
    }

    /// The place that wins the most duels (then the largest summed lead), and its lead over
    /// each other place it dueled (that place's index and the lead).
    fn verdict(&self) -> Option<(usize, Vec<(usize, f64)>)> {
        let ids: Vec<usize> = (0..self.hyps.len())
            .filter(|&a| self.drawn[a].is_some())
            .collect();
        let n = ids.len();
        let mut lead: Vec<Vec<(usize, f64)>> = crate::par::map(n, |i| {
            let a = ids[i];
            ids.iter()
                .filter_map(|&b| match (&self.drawn[a], &self.drawn[b]) {
                    (Some(x), Some(y)) if a != b && self.apart(a, b) => {
                        mosaic::duel(&self.grey, x, y).map(|v| (b, v))
                    }
                    _ => None,
                })
                .collect()
        });
        let key = |a: usize| {
            let wins = lead[a].iter().filter(|v| v.1 > 0.0).count();
            (wins, lead[a].iter().map(|v| v.1).sum::<f64>())
        };
        let best = (0..n).max_by(|&a, &b| {
            key(a)
                .partial_cmp(&key(b))
                .unwrap_or(std::cmp::Ordering::Equal)
        })?;
        Some((ids[best], lead.swap_remove(best)))
    }

    /// The least of `leads` over the places farther than `radius` from place `h`.
    fn least_beyond(&self, h: usize, leads: &[(usize, f64)], radius: f64) -> Option<f64> {
        let c = self.centres[h];
        leads
            .iter()
            .filter(|(b, _)| {
                let d = self.centres[*b];
                (c[0] - d[0]).hypot(c[1] - d[1]) > radius
            })
            .map(|v| v.1)
            .reduce(f64::min)
    }

    /// `h` expressed in the aligned candidate whose tile holds its BEV centre farthest from the
    /// tile's edges (`h` itself when none holds it).
    fn holder(&self, h: Hyp) -> Hyp {
        let c = self.centre(&h);
        let room = |j: usize| {
            let t = self.cands[j].0.tile;
            let g = &self.tiles[t].geo;
            let o = self.m.centre(t);
            let hw = 0.5 * f64::from(g.width) * g.meters_per_pixel;
            let hh = 0.5 * f64::from(g.height) * g.meters_per_pixel;
            (hw - (c[0] - o[0]).abs()).min(hh - (c[1] - o[1]).abs())
        };
        let holder = (0..self.cands.len())
            .filter(|&j| self.cands[j].0.alignment.is_some() && room(j) > 0.0)
            .max_by(|&a, &b| room(a).total_cmp(&room(b)));
        let Some(j) = holder.filter(|&j| j != h.0) else {
            return h;
        };
        // Frame j's pixels → the ground → frame k's pixels → tile k → metres → tile j.
        let (fj, fk) = (&self.cands[j].1, &self.cands[h.0].1);
        let (gk, ck) = (
            &self.tiles[self.cands[h.0].0.tile].geo,
            self.m.centre(self.cands[h.0].0.tile),
        );
        let tj = self.cands[j].0.tile;
        let (gj, cj) = (&self.tiles[tj].geo, self.m.centre(tj));
        let map = |p: [f64; 2]| {
            let (e, n) = gk.east_north(h.1.apply(fk.to_px(&fj.from_px(p)).0));
            let (e, n) = (e + ck[0] - cj[0], n + ck[1] - cj[1]);
            [
                e / gj.meters_per_pixel + f64::from(gj.width) / 2.0,
                f64::from(gj.height) / 2.0 - n / gj.meters_per_pixel,
            ]
        };
        let (o, x) = (map([0.0, 0.0]), map([1.0, 0.0]));
        let d = [x[0] - o[0], x[1] - o[1]];
        let s = Similarity2 {
            theta: d[1].atan2(d[0]).rem_euclid(std::f64::consts::TAU),
            scale: d[0].hypot(d[1]),
            t: o,
        };
        (j, s)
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
