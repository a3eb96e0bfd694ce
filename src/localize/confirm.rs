//! Confirmation before the answer is chosen: the best-scored places (the validation's choice
//! first) are each checked by evidence the validation did not use — the two halves of the clip,
//! each aligned with the contender's tile on its own, and up to three other gallery tiles that
//! cover its place — and the best-confirmed place is the answer (the validation's on a tie).

use super::validate::{self, Placement};

/// Alignment correlations (masked NCC of gradients) mapped to 0 and to 1 in the confidence.
/// Observed on the standard suite: right placements 0.36–0.70, wrong ones 0.17–0.56, so the
/// correlation only grades a placement that other evidence supports (README, "Confidence").
const PEAK_UNSURE: f64 = 0.30;
const PEAK_SURE: f64 = 0.55;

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
    pub confidence: f64,
}

/// Weighs up to `n` contenders among the candidates (`tiles`, `peaks` and `placed` per
/// candidate; `chosen` the validation's pick). `covering(place)` lists the other gallery tiles
/// covering a place and `verdict(contender, check)` aligns one check into a placement.
#[allow(clippy::too_many_arguments)]
pub fn confirm(
    tiles: &[usize],
    scores: &[f64],
    peaks: &[f64],
    placed: &[Placement],
    chosen: usize,
    tol_m: f64,
    n: usize,
    covering: impl Fn([f64; 2]) -> Vec<usize>,
    verdict: impl Fn(usize, Check) -> Placement + Sync + Send,
) -> Confirmed {
    let contenders = validate::contenders(scores, placed, chosen, tol_m, n.max(1));
    let mut jobs: Vec<(usize, Check)> = Vec::new();
    for &k in &contenders {
        let tile = tiles[k];
        jobs.extend((0..2).map(|half| (k, Check::Half { tile, half })));
        let cover = covering(placed[k].east_north);
        jobs.extend(cover.into_iter().map(|tile| (k, Check::Cover { tile })));
    }
    let more = crate::par::map(jobs.len(), |j| {
        let mut v = verdict(jobs[j].0, jobs[j].1);
        if matches!(jobs[j].1, Check::Half { .. }) {
            // A half judges the contender's placement wherever it fell on the tile.
            v.footprint = [
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::INFINITY,
            ];
        }
        v
    });
    contenders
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
            let peak = validate::agreeing(k, placed, tol_m)
                .map(|j| peaks[j])
                .fold(peaks[k], f64::max);
            Confirmed {
                chosen: k,
                agreement,
                peak,
                confidence: confidence(agreement, peak),
            }
        })
        .reduce(|a, b| if b.confidence > a.confidence { b } else { a })
        .expect("the validation's choice is always a contender")
}

/// Absolute evidence only (the softmax is relative to whatever else was retrieved): the share of
/// the verdicts covering the place that agree (0.5 when none covers it) times
/// `0.5 + 0.5 · strength`, the place's best correlation between `PEAK_UNSURE` and `PEAK_SURE`.
pub fn confidence(agreement: Option<f64>, peak: f64) -> f64 {
    let strength = ((peak - PEAK_UNSURE) / (PEAK_SURE - PEAK_UNSURE)).clamp(0.0, 1.0);
    agreement.unwrap_or(0.5) * (0.5 + 0.5 * strength)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64) -> Placement {
        Placement {
            east_north: [x, 0.0],
            theta: 0.5,
            footprint: [-1000.0, -1000.0, 1000.0, 1000.0],
        }
    }

    #[test]
    fn the_best_confirmed_place_wins_and_the_validation_keeps_a_tie() {
        // Candidate 0 (the validation's choice) at 0 m, candidate 1 at 100 m; no other gallery
        // tile covers either place, and each half's verdict is where `halves` puts it.
        let run = |n: usize, halves: [[f64; 2]; 2]| {
            confirm(
                &[10, 11],
                &[0.9, 0.5],
                &[0.4, 0.4],
                &[at(0.0), at(100.0)],
                0,
                5.0,
                n,
                |_| Vec::new(),
                |k, check| match check {
                    Check::Half { half, .. } => at(halves[k][half]),
                    Check::Cover { .. } => unreachable!("no covering tile"),
                },
            )
        };
        // Only the second place's halves agree with it.
        let c = run(3, [[40.0, -60.0], [101.0, 99.0]]);
        assert_eq!(c.chosen, 1);
        // Each candidate's footprint covers the other's place, so candidate 0 is the one verdict
        // against besides its two halves: 2 of 3 agree.
        assert_eq!(c.agreement, Some(2.0 / 3.0));
        assert!((c.confidence - 2.0 / 3.0 * (0.5 + 0.5 * 0.4)).abs() < 1e-12);
        // Both confirmed alike (and correlating alike): the validation's choice stays.
        let c = run(3, [[1.0, -1.0], [101.0, 99.0]]);
        assert_eq!(c.chosen, 0);
        // One contender: the validation's choice, however it is confirmed.
        let one = run(1, [[40.0, -60.0], [101.0, 99.0]]);
        assert_eq!((one.chosen, one.agreement), (0, Some(0.0)));
    }

    #[test]
    fn confidence_follows_agreement_and_strength() {
        assert_eq!(confidence(None, 0.0), 0.25);
        assert_eq!(confidence(Some(1.0), 1.0), 1.0);
        assert!((confidence(Some(0.5), 0.425) - 0.5 * 0.75).abs() < 1e-12);
    }
}
