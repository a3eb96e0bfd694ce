//! What an engine may bring to the localizer beside the BEV: its own global-descriptor
//! similarity of every tile, and for its top-K the validation terms (the VGGT engine's come from
//! [`super::vggt_evidence`]).

/// An engine's evidence for one clip against one gallery.
#[derive(Debug, Clone, Default)]
pub struct Evidence {
    /// Per gallery tile, the engine's retrieval similarity.
    pub retrieval: Vec<f32>,
    /// The validation terms of the candidates the engine could judge.
    pub candidates: Vec<CandidateEvidence>,
}

/// One candidate's validation terms: the geometric score's valid count and distance (any unit,
/// the same for every candidate) and a similarity in [−1, 1] for the feature softmax.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CandidateEvidence {
    pub tile: usize,
    pub valid: f64,
    pub distance: f64,
    pub similarity: f64,
}

impl Evidence {
    /// The terms of each of `top` (tile indices), or `None` unless every one has them.
    pub fn terms(&self, top: &[usize]) -> Option<Vec<CandidateEvidence>> {
        top.iter()
            .map(|&t| self.candidates.iter().find(|c| c.tile == t).copied())
            .collect()
    }
}

/// Tiles by similarity, best first (ties by index): the one ranking the localizer and engines
/// choose their top-K from.
pub fn rank(similarity: &[f32]) -> Vec<(usize, f32)> {
    let mut r: Vec<(usize, f32)> = similarity.iter().copied().enumerate().collect();
    r.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terms_need_every_candidate_and_rank_breaks_ties_by_index() {
        let c = |tile| CandidateEvidence {
            tile,
            valid: tile as f64,
            distance: 1.0,
            similarity: 0.5,
        };
        let ev = Evidence {
            retrieval: vec![0.2, 0.9, 0.2],
            candidates: vec![c(1), c(2)],
        };
        assert_eq!(ev.terms(&[2, 1]), Some(vec![c(2), c(1)]));
        assert_eq!(ev.terms(&[1, 0]), None);
        assert_eq!(rank(&ev.retrieval), vec![(1, 0.9), (0, 0.2), (2, 0.2)]);
    }
}
