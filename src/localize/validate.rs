//! Candidate validation: the geometric score `S_i = N_i / ΣN − d_i / max d` (valid BEV pixels
//! landing in the tile, distance of the aligned BEV centre from the tile centre) and the
//! feature score, a softmax of the alignment correlations over the candidates, pooled over the
//! candidates that put the BEV in one place.

/// Which validation picks the reference candidate (the ablation of the method).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(not(target_arch = "wasm32"), derive(clap::ValueEnum))]
pub enum Validation {
    /// The retrieval ranking alone.
    None,
    Geometric,
    Feature,
    /// Geometric plus feature score.
    Both,
}

/// The names the command line (clap) and the page use.
impl std::str::FromStr for Validation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Validation::None),
            "geometric" => Ok(Validation::Geometric),
            "feature" => Ok(Validation::Feature),
            "both" => Ok(Validation::Both),
            other => Err(format!("{other:?} is not none|geometric|feature|both")),
        }
    }
}

/// Temperature of the feature softmax (correlations are in [−1, 1]).
pub const FEATURE_TEMPERATURE: f64 = 0.05;

/// `N_i / ΣN − d_i / max d` per candidate.
pub fn geometric(valid_px: &[f64], distance: &[f64]) -> Vec<f64> {
    let total: f64 = valid_px.iter().sum();
    let far = distance.iter().copied().fold(0.0, f64::max);
    valid_px
        .iter()
        .zip(distance)
        .map(|(n, d)| {
            let share = if total > 0.0 { n / total } else { 0.0 };
            share - if far > 0.0 { d / far } else { 0.0 }
        })
        .collect()
}

/// Softmax of `peaks / FEATURE_TEMPERATURE`.
pub fn feature(peaks: &[f64]) -> Vec<f64> {
    let top = peaks.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = peaks
        .iter()
        .map(|p| ((p - top) / FEATURE_TEMPERATURE).exp())
        .collect();
    let sum: f64 = e.iter().sum();
    e.iter().map(|v| v / sum).collect()
}

/// Per candidate, the summed scores of the candidates whose placements agree with its own
/// ([`agree`]), itself included: candidates of different tiles that put the BEV in one place
/// are one answer, so the softmax mass they split between them is pooled.
pub fn pooled(scores: &[f64], p: &[Placement], tol_m: f64) -> Vec<f64> {
    (0..scores.len())
        .map(|i| scores[i] + agreeing(i, p, tol_m).map(|j| scores[j]).sum::<f64>())
        .collect()
}

/// The other placements that agree with placement `i` ([`agree`]).
pub fn agreeing(i: usize, p: &[Placement], tol_m: f64) -> impl Iterator<Item = usize> + '_ {
    (0..p.len()).filter(move |&j| j != i && agree(&p[i], &p[j], tol_m))
}

/// Up to `n` candidates whose places are weighed: `chosen` first, then the others by `scores`,
/// each aligned and not agreeing with one before it.
pub fn contenders(
    scores: &[f64],
    p: &[Placement],
    chosen: usize,
    tol_m: f64,
    n: usize,
) -> Vec<usize> {
    let mut order: Vec<usize> = (0..scores.len()).filter(|&k| k != chosen).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let mut out = vec![chosen];
    for k in order {
        if out.len() >= n {
            break;
        }
        if p[k].theta.is_finite() && !out.iter().any(|&j| agree(&p[j], &p[k], tol_m)) {
            out.push(k);
        }
    }
    out
}

/// A candidate's verdict on where the BEV is: its centre in metres east/north of a common
/// origin and its rotation (NaN when it could not be aligned), and the candidate tile's
/// footprint (west, south, east, north, metres).
#[derive(Debug, Clone, Copy)]
pub struct Placement {
    pub east_north: [f64; 2],
    pub theta: f64,
    pub footprint: [f64; 4],
}

/// Whether two placements put the BEV centre within `tol_m` metres and 5° of each other.
pub fn agree(a: &Placement, b: &Placement, tol_m: f64) -> bool {
    let d = (a.east_north[0] - b.east_north[0]).hypot(a.east_north[1] - b.east_north[1]);
    let dt = (a.theta - b.theta + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI;
    d <= tol_m && dt.abs() <= 5f64.to_radians()
}

/// Per placement, how many other groups (candidate tiles) hold a placement agreeing with it
/// ([`agree`]).
pub fn support(p: &[Placement], group: &[usize], tol_m: f64) -> Vec<usize> {
    (0..p.len())
        .map(|i| {
            let mut others: Vec<usize> = agreeing(i, p, tol_m)
                .map(|j| group[j])
                .filter(|&g| g != group[i])
                .collect();
            others.sort_unstable();
            others.dedup();
            others.len()
        })
        .collect()
}

/// Independent confirmation of the chosen placement: of the other verdicts whose tile holds the
/// chosen BEV centre (well inside, 10 % margin) or that agree with it although their tile lies
/// beside it, the share that put it within `tol_m` metres and 5° of the chosen placement.
/// `None` when no other verdict covers or confirms that point or the chosen one is not aligned.
pub fn consensus(chosen: usize, p: &[Placement], tol_m: f64) -> Option<f64> {
    let c = p.get(chosen).copied().filter(|c| c.theta.is_finite())?;
    let [x, y] = c.east_north;
    let (mut eligible, mut agreeing) = (0, 0);
    for (j, q) in p.iter().enumerate() {
        if j == chosen {
            continue;
        }
        let [w, s, e, n] = q.footprint;
        let (mx, my) = (0.1 * (e - w), 0.1 * (n - s));
        // (Written as "not outside": an unbounded footprint's margins are NaN.)
        let covers = !(x < w + mx || x > e - mx || y < s + my || y > n - my);
        let agrees = agree(&c, q, tol_m);
        if covers || agrees {
            eligible += 1;
            agreeing += usize::from(agrees);
        }
    }
    (eligible > 0).then(|| agreeing as f64 / eligible as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_and_the_command_line_name_validations_and_matchers_alike() {
        for (name, v) in [("none", Validation::None), ("both", Validation::Both)] {
            assert_eq!(name.parse::<Validation>(), Ok(v));
        }
        let e = "every".parse::<Validation>().unwrap_err();
        assert!(
            e.contains("\"every\" is not none|geometric|feature|both"),
            "{e}"
        );
        use crate::localize::Matcher;
        assert_eq!("learned".parse::<Matcher>(), Ok(Matcher::Learned));
        assert!(
            "xfeat"
                .parse::<Matcher>()
                .unwrap_err()
                .contains("correlation|learned|both")
        );
        #[cfg(not(target_arch = "wasm32"))]
        {
            use clap::ValueEnum;
            for v in Validation::value_variants() {
                let name = v.to_possible_value().expect("named").get_name().to_string();
                assert_eq!(name.parse::<Validation>().as_ref(), Ok(v));
            }
            for m in Matcher::value_variants() {
                let name = m.to_possible_value().expect("named").get_name().to_string();
                assert_eq!(name.parse::<Matcher>().as_ref(), Ok(m));
            }
        }
    }

    #[test]
    fn scores_follow_the_formulas() {
        let g = geometric(&[300.0, 100.0], &[10.0, 40.0]);
        assert!((g[0] - (0.75 - 0.25)).abs() < 1e-12);
        assert!((g[1] - (0.25 - 1.0)).abs() < 1e-12);
        let f = feature(&[0.5, 0.4]);
        assert!((f[0] + f[1] - 1.0).abs() < 1e-12);
        assert!((f[0] / f[1] - (0.1f64 / FEATURE_TEMPERATURE).exp()).abs() < 1e-9);
    }

    #[test]
    fn consensus_counts_tiles_that_could_see_the_point_or_agree() {
        let at = |x: f64, y: f64, theta: f64, fp: [f64; 4]| Placement {
            east_north: [x, y],
            theta,
            footprint: fp,
        };
        let near = [-100.0, -100.0, 100.0, 100.0];
        let far = [500.0, 500.0, 700.0, 700.0];
        let p = [
            at(0.0, 0.0, 0.1, near),
            at(3.0, -2.0, 0.11, near),              // agrees
            at(40.0, 0.0, 0.1, near),               // too far
            at(0.0, 0.0, 0.5, near),                // wrong heading
            at(50.0, 0.0, 0.1, far),                // cannot see the point, disagrees: not counted
            at(f64::NAN, f64::NAN, f64::NAN, near), // not aligned: against
            at(1.0, 1.0, 0.1, far),                 // a tile beside the point that agrees
        ];
        assert_eq!(consensus(0, &p, 10.0), Some(2.0 / 5.0));
        assert_eq!(consensus(0, &[p[0], p[4]], 10.0), None);
        assert_eq!(consensus(0, &[p[0], p[6]], 10.0), Some(1.0));
        assert_eq!(consensus(5, &p, 10.0), None);
        // A verdict judging the point wherever it falls (a half of the clip on the chosen tile).
        let inf = f64::INFINITY;
        let anywhere = at(40.0, 0.0, 0.1, [-inf, -inf, inf, inf]);
        assert_eq!(consensus(0, &[p[0], anywhere], 10.0), Some(0.0));
    }

    #[test]
    fn pooled_sums_the_agreeing_scores() {
        let at = |x: f64| Placement {
            east_north: [x, 0.0],
            theta: 0.5,
            footprint: [0.0; 4],
        };
        let p = [at(0.0), at(3.0), at(90.0), at(f64::NAN)];
        let pooled = pooled(&[0.3, 0.3, 0.35, 0.05], &p, 5.0);
        assert_eq!(pooled, vec![0.6, 0.6, 0.35, 0.05]);
    }

    #[test]
    fn contenders_are_distinct_aligned_places_best_scored_first() {
        let at = |x: f64| Placement {
            east_north: [x, 0.0],
            theta: if x.is_nan() { f64::NAN } else { 0.5 },
            footprint: [0.0; 4],
        };
        // 1 agrees with the chosen 0, 3 is not aligned, 2 agrees with the better-scored 4.
        let p = [at(0.0), at(2.0), at(50.0), at(f64::NAN), at(51.0), at(90.0)];
        let scores = [0.9, 0.8, 0.5, 0.7, 0.6, 0.1];
        assert_eq!(contenders(&scores, &p, 0, 5.0, 3), vec![0, 4, 5]);
        assert_eq!(contenders(&scores, &p, 0, 5.0, 2), vec![0, 4]);
        assert_eq!(contenders(&scores, &p, 5, 5.0, 2), vec![5, 0]);
    }

    #[test]
    fn support_counts_other_tiles_once() {
        let at = |x: f64, theta: f64| Placement {
            east_north: [x, 0.0],
            theta,
            footprint: [0.0; 4],
        };
        // Tile 0 under two scales (both near 0 m), tile 1 near 0 m, tile 2 elsewhere, tile 3
        // at the right place with the wrong heading.
        let p = [
            at(0.0, 1.0),
            at(2.0, 1.0),
            at(3.0, 1.01),
            at(90.0, 1.0),
            at(0.0, 2.0),
        ];
        let group = [0, 0, 1, 2, 3];
        assert_eq!(support(&p, &group, 5.0), vec![1, 1, 1, 0, 0]);
    }
}
