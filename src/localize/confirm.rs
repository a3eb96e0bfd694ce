//! Confirmation before the answer is chosen: the best-scored places (the validation's choice
//! first) are each checked by evidence the validation did not use — the two halves of the clip,
//! each aligned with the contender's tile on its own, and up to three other gallery tiles that
//! cover its place — and the best-confirmed place is the answer (the validation's on a tie).

use super::matcher::RIVAL_SHARE;
use super::validate::{self, Placement};

/// Alignment correlations (masked NCC of gradients) mapped to 0 and to 1 in the confidence.
/// Observed on the standard suite: right placements 0.36–0.70, wrong ones 0.17–0.56, so the
/// correlation only grades a placement that other evidence supports (docs/RESULTS.md, "Confidence").
const PEAK_UNSURE: f64 = 0.30;
const PEAK_SURE: f64 = 0.55;
/// Margins over the best rival translation mapped to 0 and to 1 (distinctness). Observed: the
/// standard suite's right answers 0.19–0.41 (one 0.00), its wrong one 0.06; the appearance
/// tuning split's grid answers −0.08–0.07 (right or wrong: the blocks are alike), its suburbs
/// 0.17–0.38; the site-removed galleries of both −0.25–0.19 (docs/RESULTS.md, "Confidence").
const MARGIN_UNSURE: f64 = 0.05;
const MARGIN_SURE: f64 = 0.25;

/// A check of a contender's place: its tile aligned with one half of the clip, or another
/// gallery tile aligned with the whole clip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Check {
    Half { tile: usize, half: usize },
    Cover { tile: usize },
}

/// The confirmed answer: an index into the candidates, with its confidence's terms.
#[derive(Debug, Clone, Copy)]
pub struct Confirmed {
    pub chosen: usize,
    pub agreement: Option<f64>,
    pub peak: f64,
    /// The best [`Alignment::margin`](super::matcher::Alignment::margin) among the candidates
    /// that put the BEV at the place.
    pub margin: f64,
    /// The runner-up contender (an index into the candidates) and its [`confidence`] without
    /// distinctness.
    pub rival: Option<(usize, f64)>,
    /// The place's [`confidence`] less the runner-up's (at least 0).
    pub confidence: f64,
    /// Whether the gallery's mosaic put the answer elsewhere than this confirmation did
    /// (the answer is then the mosaic's, unconfirmed).
    pub overruled: bool,
    /// The gallery's mosaic's least lead for this place: over the places beyond the rival radius
    /// when it upheld the place, over every other place when it overruled the confirmation.
    /// Recorded, not weighed: on the tuning runs it does not separate right answers from wrong
    /// ones (docs/RESULTS.md, "The mosaic's lead").
    pub mosaic_lead: Option<f64>,
}

/// Weighs up to `n` contenders among the candidates (`tiles`, `peaks`, `margins` and `placed` per
/// candidate; `chosen` the validation's pick). `covering(place)` lists the other gallery tiles
/// covering a place and `verdicts(checks)` aligns each (contender, check) into a placement.
#[allow(clippy::too_many_arguments)]
pub fn confirm(
    tiles: &[usize],
    scores: &[f64],
    peaks: &[f64],
    margins: &[f64],
    placed: &[Placement],
    chosen: usize,
    tol_m: f64,
    n: usize,
    covering: impl Fn([f64; 2]) -> Vec<usize>,
    verdicts: impl FnOnce(&[(usize, Check)]) -> Vec<Placement>,
) -> Confirmed {
    let contenders = validate::contenders(scores, placed, chosen, tol_m, n.max(1));
    let mut jobs: Vec<(usize, Check)> = Vec::new();
    for &k in &contenders {
        let tile = tiles[k];
        jobs.extend((0..2).map(|half| (k, Check::Half { tile, half })));
        let cover = covering(placed[k].east_north);
        jobs.extend(cover.into_iter().map(|tile| (k, Check::Cover { tile })));
    }
    let mut more = verdicts(&jobs);
    for (v, j) in more.iter_mut().zip(&jobs) {
        if matches!(j.1, Check::Half { .. }) {
            // A half judges the contender's placement wherever it fell on the tile.
            v.footprint = [
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::INFINITY,
            ];
        }
    }
    let weighed: Vec<Confirmed> = contenders
        .iter()
        .map(|&k| {
            let mut p = placed.to_vec();
            p.extend(
                jobs.iter()
                    .zip(&more)
                    .filter(|(j, _)| j.0 == k)
                    .map(|(_, v)| *v),
            );
            let agreement = validate::consensus(k, &p, tol_m);
            // The answer is a place: its strength is the best correlation of the candidates
            // that put the BEV there.
            let best = |v: &[f64]| {
                validate::agreeing(k, placed, tol_m)
                    .map(|j| v[j])
                    .fold(v[k], f64::max)
            };
            let peak = best(peaks);
            let margin = best(margins);
            Confirmed {
                chosen: k,
                agreement,
                peak,
                margin,
                rival: None,
                confidence: confidence(agreement, peak, margin),
                overruled: false,
                mosaic_lead: None,
            }
        })
        .collect();
    // The best-confirmed place (the validation's on a tie), sure by as much as it leads the
    // next: two places that the checks confirm alike (a street grid's blocks, whose halves and
    // neighbouring tiles agree with either) are a guess between them.
    let best = weighed
        .iter()
        .copied()
        .reduce(|a, b| if b.confidence > a.confidence { b } else { a })
        .expect("the validation's choice is always a contender");
    // A rival is judged by its checks and correlation alone: a place as well confirmed is a
    // rival however ambiguous it is itself.
    // Places within the matcher's rival radius of the answer (and 5° of its heading) are the
    // answer itself, a few metres apart, not rivals.
    let a = placed[best.chosen];
    let near = |c: &&Confirmed| {
        let radius = RIVAL_SHARE * (a.footprint[2] - a.footprint[0]);
        validate::agree(&a, &placed[c.chosen], radius)
    };
    let rival = weighed
        .iter()
        .filter(|c| c.chosen != best.chosen && !near(c))
        .map(|c| (c.chosen, confidence(c.agreement, c.peak, f64::INFINITY)))
        .reduce(|a, b| if b.1 > a.1 { b } else { a });
    Confirmed {
        rival,
        confidence: (best.confidence - rival.map_or(0.0, |r| r.1)).max(0.0),
        ..best
    }
}

/// Absolute evidence only (the softmax is relative to whatever else was retrieved): the share of
/// the verdicts covering the place that agree (0.5 when none covers it) times
/// `0.5 + 0.5 · strength`, the place's best correlation between `PEAK_UNSURE` and `PEAK_SURE`,
/// times its distinctness, its margin over the best rival translation in its tile between
/// `MARGIN_UNSURE` and `MARGIN_SURE`: a place that another fits as well is a guess between
/// them however well both correlate, and the checks cannot tell them apart either (both halves
/// of the clip and the neighbouring tiles see the same repeating pattern).
pub fn confidence(agreement: Option<f64>, peak: f64, margin: f64) -> f64 {
    agreement.unwrap_or(0.5) * (0.5 + 0.5 * strength(peak)) * distinctness(margin)
}

/// A place's best correlation ramped from `PEAK_UNSURE` (0) to `PEAK_SURE` (1).
pub fn strength(peak: f64) -> f64 {
    ramp(peak, PEAK_UNSURE, PEAK_SURE)
}

/// A place's margin over its best rival translation ramped from `MARGIN_UNSURE` (0) to
/// `MARGIN_SURE` (1).
pub fn distinctness(margin: f64) -> f64 {
    ramp(margin, MARGIN_UNSURE, MARGIN_SURE)
}

fn ramp(v: f64, lo: f64, hi: f64) -> f64 {
    ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64) -> Placement {
        Placement {
            east_north: [x, 0.0],
            theta: 0.5,
            footprint: [-600.0, -600.0, 600.0, 600.0],
        }
    }

    #[test]
    fn the_best_confirmed_place_wins_and_the_validation_keeps_a_tie() {
        // Candidate 0 (the validation's choice) at 0 m, candidate 1 at 150 m, correlating at
        // `peaks`; no other gallery tile covers either place, and each half's verdict is where
        // `halves` puts it.
        let run = |n: usize, halves: [[f64; 2]; 2], peaks: [f64; 2]| {
            confirm(
                &[10, 11],
                &[0.9, 0.5],
                &peaks,
                &[0.3, 0.3],
                &[at(0.0), at(150.0)],
                0,
                5.0,
                n,
                |_| Vec::new(),
                |checks| {
                    let verdict = |&(k, check): &(usize, Check)| match check {
                        Check::Half { half, .. } => at(halves[k][half]),
                        Check::Cover { .. } => unreachable!("no covering tile"),
                    };
                    checks.iter().map(verdict).collect()
                },
            )
        };
        // Only the second place's halves agree with it, and it correlates 0.2 better.
        let c = run(3, [[40.0, -60.0], [151.0, 149.0]], [0.3, 0.5]);
        assert_eq!(c.chosen, 1);
        // Each candidate's footprint covers the other's place, so candidate 0 is the one verdict
        // against besides its two halves: 2 of 3 agree.
        assert_eq!(c.agreement, Some(2.0 / 3.0));
        // Its halves' and candidate 0's verdicts, none for candidate 0: it leads by all it has.
        assert_eq!(c.rival, Some((0, 0.0)));
        let want = 2.0 / 3.0 * (0.5 + 0.5 * 0.8);
        assert!((c.confidence - want).abs() < 1e-12, "{c:?}");
        // Both confirmed alike and correlating alike: the validation's choice stays, and it
        // leads by nothing.
        let c = run(3, [[1.0, -1.0], [151.0, 149.0]], [0.4, 0.4]);
        assert_eq!((c.chosen, c.confidence), (0, 0.0));
        // One contender: the validation's choice, however it is confirmed.
        let one = run(1, [[40.0, -60.0], [151.0, 149.0]], [0.3, 0.5]);
        assert_eq!((one.chosen, one.agreement), (0, Some(0.0)));
    }

    #[test]
    fn confidence_follows_agreement_strength_and_distinctness() {
        assert_eq!(confidence(None, 0.0, 1.0), 0.25);
        assert_eq!(confidence(Some(1.0), 1.0, 1.0), 1.0);
        assert!((confidence(Some(0.5), 0.425, 0.3) - 0.5 * 0.75).abs() < 1e-12);
        // A place that a rival fits as well is not sure, however strong and agreed.
        assert_eq!(confidence(Some(1.0), 1.0, 0.0), 0.0);
        assert!((confidence(Some(1.0), 1.0, 0.15) - 0.5).abs() < 1e-12);
    }
}
