//! Candidate validation: the geometric score `S_i = N_i / ΣN − d_i / max d` (valid BEV pixels
//! landing in the tile, distance of the aligned BEV centre from the tile centre) and the
//! feature score, a softmax of the alignment correlations over the candidates.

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_follow_the_formulas() {
        let g = geometric(&[300.0, 100.0], &[10.0, 40.0]);
        assert!((g[0] - (0.75 - 0.25)).abs() < 1e-12);
        assert!((g[1] - (0.25 - 1.0)).abs() < 1e-12);
        let f = feature(&[0.5, 0.4]);
        assert!((f[0] + f[1] - 1.0).abs() < 1e-12);
        assert!((f[0] / f[1] - (0.1f64 / FEATURE_TEMPERATURE).exp()).abs() < 1e-9);
    }
}
