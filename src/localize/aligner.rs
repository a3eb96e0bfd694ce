//! The alignment stage: each candidate tile aligned with the BEV under the altitude hypotheses
//! (by the correlation matcher, the learned one or both, their features and surfaces cached), and
//! each tile's hypothesis chosen by the consensus of the tiles' placements.

use super::*;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// Metres within which two placements of the BEV centre agree: 2 % of a tile side, ≥ 5 m.
pub(super) fn agreement_tol_m(g: &TileGeo) -> f64 {
    (0.02 * f64::from(g.width) * g.meters_per_pixel).max(5.0)
}

/// Picks each candidate tile's hypothesis from `aligned` (its alignments under the scale
/// hypotheses tried): the one that the most other candidate tiles agree with (correct
/// alignments of different tiles put the BEV in one place, wrong ones scatter), then the best
/// correlation; keeps the `k` best candidates so judged, in retrieval order.
pub(super) fn agreeing_hypotheses(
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

/// The first round's (tile, metres per unit) pairs: each of `ranked` (tile, its best retrieval
/// scale) under the `(near, each).0` altitude hypotheses (`altitude_ms`, metres per unit)
/// nearest that scale, and each altitude hypothesis's `(near, each).1` best tiles by its own retrieval;
/// each pair at the scale that altitude's retrieval implies for that tile, none twice.
pub(super) fn first_round_jobs(
    per_altitude: &[Vec<(f32, f64)>],
    altitude_ms: &[f64],
    ranked: &[(usize, f64)],
    (near, each): (usize, usize),
) -> Vec<Job> {
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    for &(i, m) in ranked {
        let mut alts: Vec<usize> = (0..altitude_ms.len()).collect();
        alts.sort_by(|&a, &b| {
            (altitude_ms[a] / m)
                .ln()
                .abs()
                .total_cmp(&(altitude_ms[b] / m).ln().abs())
        });
        pairs.extend(alts.into_iter().take(near).map(|a| (i, a)));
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
        .map(|(i, a)| Job {
            tile: i,
            meters_per_unit: per_altitude[i][a].1,
        })
        .collect()
}

/// Aligns candidate tiles of the gallery with the clip's ground by the configured matcher,
/// keeping the learned features it computed: a tile's are the same for every altitude
/// hypothesis, a BEV's for every tile. It is also a round's context for [`crate::par::jobs`]:
/// its ground and tiles travel to the page's pool; with the learned matcher its jobs stay in this
/// worker, which keeps their features, and only XFeat's go to the pool (the stage of
/// [`matcher::learned::Learned`]).
#[derive(Serialize, Deserialize)]
pub(crate) struct Aligner<'a> {
    ground: Ground<'a>,
    tiles: Cow<'a, [GalleryTile]>,
    matcher: Matcher,
    #[serde(skip)]
    learned: Option<&'a matcher::learned::Learned>,
    #[serde(skip)]
    tile_features: Features<(usize, u32)>,
    #[serde(skip)]
    bevs: Features<(usize, usize, u64, u32, [u64; 3])>,
}

/// What the BEVs are drawn on and from: the ground plane, the first BEV's centroid, cell and
/// frame ([`Groundwork`]), the points and those of each half of the clip ([`halves`]).
#[derive(Serialize, Deserialize)]
struct Ground<'a> {
    plane: ground::Plane,
    centroid: Vector3<f64>,
    cell: f64,
    fallback: BevFrame,
    points: Cow<'a, [Point]>,
    halves: [Cow<'a, [Point]>; 2],
}

/// The points a BEV is drawn from: the ground's, or one half of the clip's (the confirmation's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) enum Drawn {
    All,
    Half(usize),
}

/// One alignment: the tile and its metres-per-unit hypothesis, the points drawn, the BEV's up
/// direction, the tile's retrieval similarity and earlier alignment, whether to keep its
/// alternatives.
#[derive(Serialize, Deserialize)]
pub(crate) struct RoundJob {
    pub(super) job: Job,
    pub(super) drawn: Drawn,
    pub(super) towards: Vector3<f64>,
    pub(super) retrieval: f32,
    pub(super) earlier: Option<(Alignment, BevFrame)>,
    pub(super) alternatives: bool,
}

impl crate::par::Jobs for Aligner<'_> {
    const STAGE: &'static str = "alignment";
    type Job = RoundJob;
    type Out = (Candidate, BevFrame);
    fn run(&self, j: &RoundJob) -> (Candidate, BevFrame) {
        let points = match j.drawn {
            Drawn::All => &self.ground.points,
            Drawn::Half(h) => &self.ground.halves[h],
        };
        self.candidate(
            points,
            &j.towards,
            j.job,
            j.retrieval,
            j.earlier,
            j.alternatives,
        )
    }
    fn portable(&self) -> bool {
        self.learned().is_none()
    }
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
    pub(super) fn new(
        o: &'a LocalizeOptions,
        gw: &'a Groundwork,
        tiles: &'a [GalleryTile],
        halves: &'a [Vec<Point>; 2],
    ) -> Self {
        Self {
            ground: Ground {
                plane: gw.plane,
                centroid: gw.centroid,
                cell: gw.cell,
                fallback: gw.bev.frame,
                points: Cow::Borrowed(&gw.points),
                halves: [Cow::Borrowed(&halves[0]), Cow::Borrowed(&halves[1])],
            },
            tiles: Cow::Borrowed(tiles),
            matcher: o.matcher,
            learned: o.learned.as_deref(),
            tile_features: Default::default(),
            bevs: Default::default(),
        }
    }

    /// The alignment of a BEV raster `r` (drawn from `points` in `frame`) with tile `i` shrunk
    /// by `ka` (`small`), with `n` [`matcher::alternatives`] of it.
    pub(super) fn align(
        &self,
        r: &Raster,
        small: &RgbImage,
        hint: Option<Similarity2>,
        (i, ka, n): (usize, u32, usize),
        (points, frame): (&[Point], &BevFrame),
    ) -> Option<(Alignment, Vec<Similarity2>)> {
        let Some(l) = self.learned() else {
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
        let tile = cached(&self.tile_features, (i, ka), || {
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

impl Aligner<'_> {
    /// The learned matcher, when the configured matcher uses it.
    fn learned(&self) -> Option<&matcher::learned::Learned> {
        self.learned
            .filter(|_| self.matcher != Matcher::Correlation)
    }
}

/// Tile pixels per BEV pixel the learned matcher accepts (the correlation matcher's range).
const LEARNED_SCALES: (f64, f64) = (0.75, 1.34);
/// Matches agreeing on a placement for the combined matcher to take the learned one.
const MIN_INLIERS: usize = 12;

/// One tile to align and the metres-per-unit hypothesis to align it under.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) struct Job {
    pub tile: usize,
    pub meters_per_unit: f64,
}

impl Aligner<'_> {
    pub(super) fn tiles(&self) -> &[GalleryTile] {
        &self.tiles
    }

    /// A round's alignments: every job ([`crate::par::jobs`]), started from the tile's `earlier`
    /// alignment if it had one, `best` giving each tile's retrieval similarity; then each
    /// tile's hypothesis chosen by the tiles' consensus, the best `o.top_k` kept
    /// ([`agreeing_hypotheses`]).
    pub(super) fn round(
        &self,
        jobs: &[Job],
        towards: &Vector3<f64>,
        earlier: &[(Candidate, BevFrame)],
        best: &[(f32, f64)],
        o: &LocalizeOptions,
    ) -> Vec<(Candidate, BevFrame)> {
        let work: Vec<RoundJob> = jobs
            .iter()
            .map(|&job| RoundJob {
                job,
                drawn: Drawn::All,
                towards: *towards,
                retrieval: best[job.tile].0,
                earlier: earlier
                    .iter()
                    .find(|c| c.0.tile == job.tile)
                    .and_then(|(c, f)| Some((c.alignment?, *f))),
                alternatives: o.mosaic,
            })
            .collect();
        let aligned = crate::par::jobs(self, &work);
        agreeing_hypotheses(aligned, &self.tiles, o.top_k)
    }

    /// Draws the BEV of `points` for `job`'s tile under its metres-per-unit hypothesis (at the
    /// tile pixels per BEV cell that the first BEV's cell gives, two tile sides across, its axes
    /// along `towards`), upsamples it to the matcher's working resolution and aligns it with
    /// the tile shrunk as much; the alignment is in full tile pixels. An `earlier` alignment of
    /// the tile (with the frame of its BEV) starts the matcher from there as well; with
    /// `alternatives`, the candidate keeps the tile's other good translations for the mosaic.
    fn candidate(
        &self,
        points: &[Point],
        towards: &Vector3<f64>,
        job: Job,
        retrieval: f32,
        earlier: Option<(Alignment, BevFrame)>,
        alternatives: bool,
    ) -> (Candidate, BevFrame) {
        let Job {
            tile: i,
            meters_per_unit: m,
        } = job;
        let tile = &self.tiles[i];
        let Ground {
            plane,
            centroid,
            cell,
            fallback,
            ..
        } = &self.ground;
        let cell = *cell;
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
                let found = self.align(&r, &small, hint, (i, ka, n), (points, &frame));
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
}
