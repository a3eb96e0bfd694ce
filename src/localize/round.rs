//! One round of the localizer, step by step: the (tile, scale) jobs to align, the validation's
//! scores, the confirmation of the best places, the round kept, the refined query for the next
//! round and, after the last, each frame's place.

use super::*;
use crate::timings::Laps;

const UNALIGNED: LocalizeError = LocalizeError::Degenerate("unaligned candidate");

/// What a round aligns from: each tile's retrieval similarity and the scale it implies and,
/// after a refinement, the north-up BEV at the known scale (metres per local unit).
pub(super) struct Query {
    pub best: Vec<(f32, f64)>,
    pub north_up: Option<(Bev, f64)>,
}

/// The points of the first and of the second half of the clip (frames before `split` and
/// from it on), for the confirmation.
pub(super) fn halves(points: &[Point], split: usize) -> [Vec<Point>; 2] {
    [
        points.iter().filter(|p| p.frame < split).copied().collect(),
        points
            .iter()
            .filter(|p| p.frame >= split)
            .copied()
            .collect(),
    ]
}

/// The round's (tile, metres per unit) pairs to align. The altitude is one unknown for the
/// whole clip, so in the first round each altitude hypothesis also brings its own best tiles,
/// at the scale its retrieval implies; an engine's ranking (`engine_ranks`) brings its top K
/// alone, each under the altitude hypotheses nearest its scale; a refinement round (`known`
/// scale) aligns its top K and the last round's candidates (`earlier`) at that scale, so it
/// can only add candidates.
pub(super) fn jobs(
    known: Option<f64>,
    top: &[usize],
    earlier: &[usize],
    retrieved: &Retrieved,
    engine_ranks: bool,
    o: &LocalizeOptions,
) -> Vec<Job> {
    if let Some(m) = known {
        let mut tiles = top.to_vec();
        tiles.extend(earlier.iter().filter(|i| !top.contains(i)));
        return tiles
            .into_iter()
            .map(|tile| Job {
                tile,
                meters_per_unit: m,
            })
            .collect();
    }
    let (ranked, each) = if engine_ranks {
        (top.len(), 0)
    } else {
        (o.ranked, o.per_altitude)
    };
    let ranked: Vec<(usize, f64)> = top
        .iter()
        .take(ranked)
        .map(|&i| (i, retrieved.best[i].1))
        .collect();
    let counts = (o.altitudes_aligned, each);
    first_round_jobs(&retrieved.per_altitude, &retrieved.scales, &ranked, counts)
}

/// One round's validated candidates and its confirmed answer.
pub(super) struct Round {
    pub cands: Vec<(Candidate, BevFrame)>,
    pub confirmed: confirm::Confirmed,
}

/// A round's validated candidates as the confirmation reads them.
pub(super) struct Scored {
    /// The validation's choice: the aligned candidate of the best score.
    pub chosen: Option<usize>,
    pub peaks: Vec<f64>,
    pub margins: Vec<f64>,
    /// Where each candidate puts the BEV, in metres around `origin`'s centre.
    pub placed: Vec<validate::Placement>,
    pub origin: TileGeo,
}

/// The validation: each candidate's geometric and feature scores (an engine's own terms when it
/// gives them, as in the first round) and its score under `validation`.
pub(super) fn score(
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
pub(super) fn low_confidence(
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

/// The round's answer: the validation's choice and the other contenders, each checked by its
/// tile aligned with either half of the clip and by the other tiles covering its place, and the
/// best-confirmed of them ([`confirm::confirm`]); `None` when no candidate aligned.
pub(super) fn confirm_round(
    aligner: &Aligner,
    cands: &[(Candidate, BevFrame)],
    scored: &Scored,
    towards: &Vector3<f64>,
    best: &[(f32, f64)],
    o: &LocalizeOptions,
) -> Option<confirm::Confirmed> {
    let ci = scored.chosen?;
    let tiles = aligner.tiles();
    let g0 = scored.origin;
    let taken: Vec<usize> = cands.iter().map(|c| c.0.tile).collect();
    let scores: Vec<f64> = cands.iter().map(|c| c.0.score).collect();
    Some(confirm::confirm(
        &taken,
        &scores,
        &scored.peaks,
        &scored.margins,
        &scored.placed,
        ci,
        agreement_tol_m(&tiles[cands[ci].0.tile].geo),
        o.contenders,
        |place| covering(tiles, g0.center, place, &taken, 3),
        |checks| {
            let work: Vec<RoundJob> = checks
                .iter()
                .map(|&(k, check)| {
                    let (tile, drawn) = match check {
                        Check::Half { tile, half } => (tile, Drawn::Half(half)),
                        Check::Cover { tile } => (tile, Drawn::All),
                    };
                    let job = Job {
                        tile,
                        meters_per_unit: cands[k].0.meters_per_unit,
                    };
                    RoundJob {
                        job,
                        drawn,
                        towards: *towards,
                        retrieval: best[tile].0,
                        earlier: None,
                        alternatives: false,
                    }
                })
                .collect();
            let aligned = crate::par::jobs(aligner, &work);
            aligned
                .iter()
                .map(|(c, f)| placement(c, f, tiles, g0.center))
                .collect()
        },
    ))
}

/// The round kept, and whether it is the last: this round's answer, or the round before it when
/// a refinement round aligns nothing. `(round, refine)`: this round's number and the rounds of
/// refinement asked for.
pub(super) fn keep(
    confirmed: Option<confirm::Confirmed>,
    cands: Vec<(Candidate, BevFrame)>,
    previous: Option<Round>,
    (round, refine): (usize, usize),
    warnings: &mut Vec<String>,
) -> Result<(Round, bool), LocalizeError> {
    match (confirmed, previous) {
        (Some(confirmed), _) => Ok((Round { cands, confirmed }, round >= refine)),
        (None, Some(p)) => {
            warnings.push(format!(
                "refinement round {round} aligned no candidate tile; round {} is kept",
                round - 1
            ));
            Ok((p, true))
        }
        (None, None) => Err(LocalizeError::NothingAligned),
    }
}

/// The next round's query after a round that is not the last: the chosen alignment fixes
/// heading and scale, so the BEV is drawn again north-up at the tile's resolution and every
/// tile retrieved again with that scale.
pub(super) fn refined_query(
    gw: &Groundwork,
    round: &Round,
    tiles: &[GalleryTile],
    descriptors: &[Vec<f32>],
    o: &LocalizeOptions,
) -> Result<Query, LocalizeError> {
    let (c, f) = &round.cands[round.confirmed.chosen];
    let a = c.alignment.ok_or(UNALIGNED)?;
    let g = &tiles[c.tile].geo;
    let m = c.meters_per_unit;
    let k = shrink(gw.cell * m, g.meters_per_pixel);
    let north = rotate_to_north(f, &a);
    let side = (2 * g.width.max(g.height) / k).clamp(32, o.max_bev_px);
    let cell = f64::from(k) * g.meters_per_pixel / m;
    let frame = BevFrame::new(&gw.plane, &gw.centroid, &north, cell, side, side)
        .ok_or(LocalizeError::Degenerate("degenerate refined BEV"))?;
    let bev = rasterise(&gw.points, &frame);
    let centre = [f64::from(side) / 2.0; 2];
    let q = matcher::query_descriptors(&raster_of(&bev), centre, f64::from(g.width / k));
    let best = descriptors
        .iter()
        .map(|d| (matcher::similarity(&q, d), m))
        .collect();
    Ok(Query {
        best,
        north_up: Some((bev, m)),
    })
}

/// The answer of the last round kept: each frame's place and heading through the chosen
/// candidate's alignment, where the clip looks, the confidence and its parts.
pub(super) fn place(
    rec: &Reconstruction,
    gw: &Groundwork,
    round: Round,
    ranking: Vec<(usize, f32)>,
    (tiles, warn_below): (&[GalleryTile], f64),
    mut warnings: Vec<String>,
    mut laps: Laps,
) -> Result<Localization, LocalizeError> {
    let Round {
        cands,
        mut confirmed,
    } = round;
    // The cap's reason is the groundwork's warning; this one says what else was weak.
    let weak = confirmed.confidence < warn_below;
    if gw.unlevelled_slope {
        confirmed.confidence = confirmed.confidence.min(super::SLOPED_TRACK_CONFIDENCE);
    }
    let warning = (weak && !confirmed.overruled).then(|| low_confidence(&confirmed, &cands, tiles));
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
    let (c, f) = &cands[ci];
    let a = sim(&c.alignment.ok_or(UNALIGNED)?);
    let g = tiles[c.tile].geo;
    let frames = rec
        .frames
        .iter()
        .map(|fr| fr.camera_to_world.map(|p| locate(&p, f, &a, &g)))
        .collect();
    let look_point = look_point(rec, &gw.plane).map(|p| {
        let ([x, y], _) = f.to_px(&p);
        let (e, n) = g.east_north(a.apply([x, y]));
        crate::geo::from_east_north(g.center, e, n)
    });
    warnings.extend(warning);
    let bev = rasterise(&gw.points, f);
    let candidates = cands.into_iter().map(|c| c.0).collect();
    laps.lap("absolute pose");
    Ok(Localization {
        ranking,
        candidates,
        chosen: Some(ci),
        frames,
        confidence,
        agreement,
        peak,
        margin,
        rival: rival.map(|r| r.1),
        mosaic_lead,
        look_point,
        bev,
        bev_to_tile: Some(a),
        warnings,
        timings_ms: laps.timings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(frame: usize) -> Point {
        Point {
            xyz: Vector3::zeros(),
            rgb: [0; 3],
            confidence: 1.0,
            frame,
        }
    }

    #[test]
    fn halves_split_the_points_at_the_middle_frame() {
        let points: Vec<Point> = [0, 3, 1, 4, 2, 5].into_iter().map(point).collect();
        let [a, b] = halves(&points, 3);
        let frames = |v: &[Point]| v.iter().map(|p| p.frame).collect::<Vec<_>>();
        assert_eq!(frames(&a), [0, 1, 2]);
        assert_eq!(frames(&b), [3, 4, 5]);
    }

    /// Ten tiles, two altitude hypotheses (1 and 4 m a unit): hypothesis 0 prefers the high
    /// tiles, 1 the low ones.
    fn retrieved() -> Retrieved {
        let per_altitude: Vec<Vec<(f32, f64)>> = (0..10)
            .map(|i| {
                vec![
                    (i as f32 / 10.0, 1.0 + i as f64),
                    (1.0 - i as f32 / 10.0, 4.0),
                ]
            })
            .collect();
        let best = per_altitude.iter().map(|v| v[0]).collect();
        Retrieved {
            scales: vec![1.0, 4.0],
            per_altitude,
            best,
        }
    }

    fn o() -> LocalizeOptions {
        LocalizeOptions::default()
    }

    #[test]
    fn a_refinement_aligns_the_top_and_the_last_round_at_the_known_scale() {
        let j = jobs(Some(2.5), &[4, 1], &[1, 7], &retrieved(), false, &o());
        let tiles: Vec<usize> = j.iter().map(|j| j.tile).collect();
        assert_eq!(tiles, [4, 1, 7]);
        assert!(j.iter().all(|j| j.meters_per_unit == 2.5));
    }

    #[test]
    fn the_first_round_brings_each_hypothesis_own_tiles_unless_an_engine_ranks() {
        let r = retrieved();
        let top = [9, 8, 7];
        let own = jobs(None, &top, &[], &r, false, &o());
        // Hypothesis 1's best tiles (0, 1, 2) come at the scale it implies for them.
        for i in 0..o().per_altitude {
            assert!(own.contains(&Job {
                tile: i,
                meters_per_unit: 4.0
            }));
        }
        // Every ranked tile under both hypotheses, none twice.
        for &i in &top {
            assert_eq!(own.iter().filter(|j| j.tile == i).count(), 2);
        }
        let engine = jobs(None, &top, &[], &r, true, &o());
        assert!(engine.iter().all(|j| top.contains(&j.tile)));
        assert_eq!(engine.len(), 2 * top.len());
    }

    fn confirmed() -> confirm::Confirmed {
        confirm::Confirmed {
            chosen: 0,
            agreement: None,
            peak: 0.5,
            margin: 0.2,
            rival: None,
            confidence: 0.8,
            overruled: false,
            mosaic_lead: None,
        }
    }

    #[test]
    fn a_round_that_aligns_nothing_keeps_the_last_or_fails() {
        let mut warnings = Vec::new();
        let (_, last) = keep(Some(confirmed()), Vec::new(), None, (0, 1), &mut warnings).unwrap();
        assert!(!last, "round 0 of 1 refinement is not the last");
        let (_, last) = keep(Some(confirmed()), Vec::new(), None, (1, 1), &mut warnings).unwrap();
        assert!(last);
        assert!(warnings.is_empty());
        let before = Round {
            cands: Vec::new(),
            confirmed: confirm::Confirmed {
                confidence: 0.42,
                ..confirmed()
            },
        };
        let (kept, last) = keep(None, Vec::new(), Some(before), (1, 2), &mut warnings).unwrap();
        assert!(last && kept.confirmed.confidence == 0.42);
        assert!(warnings[0].contains("round 0 is kept"), "{warnings:?}");
        let none = keep(None, Vec::new(), None, (0, 0), &mut warnings);
        assert!(none.is_err());
    }
}
