//! Feature tracks: keypoints linked across frames by verified pairwise matches (union–find).
//! A track that would hold two keypoints of one frame is ambiguous and dropped.

use std::collections::HashMap;

#[derive(Debug, Clone, Default)]
pub struct Tracks {
    /// Each track's (frame, keypoint) observations, frames ascending.
    pub tracks: Vec<Vec<(usize, usize)>>,
    /// Per frame: keypoint → track.
    pub of: Vec<HashMap<usize, usize>>,
}

/// Matched keypoints `[(ka, kb)]` of frames `(fa, fb)`.
pub type PairMatches = ((usize, usize), Vec<(usize, usize)>);

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// Tracks from `counts[f]` keypoints per frame and matches `((fa, fb), [(ka, kb)])`.
pub fn build(counts: &[usize], matches: &[PairMatches]) -> Tracks {
    let offset: Vec<usize> = counts
        .iter()
        .scan(0, |acc, &n| {
            let o = *acc;
            *acc += n;
            Some(o)
        })
        .collect();
    let total = counts.iter().sum();
    let mut parent: Vec<usize> = (0..total).collect();
    let mut linked = vec![false; total];
    for ((fa, fb), m) in matches {
        for &(ka, kb) in m {
            let (a, b) = (offset[*fa] + ka, offset[*fb] + kb);
            linked[a] = true;
            linked[b] = true;
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            if ra != rb {
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    let mut groups: HashMap<usize, Vec<(usize, usize)>> = HashMap::new();
    let mut order = Vec::new();
    for (f, (&o, &n)) in offset.iter().zip(counts).enumerate() {
        for k in 0..n {
            if linked[o + k] {
                let root = find(&mut parent, o + k);
                let g = groups.entry(root).or_default();
                if g.is_empty() {
                    order.push(root);
                }
                g.push((f, k));
            }
        }
    }
    let mut tracks = Vec::new();
    let mut of = vec![HashMap::new(); counts.len()];
    for root in order {
        let obs = &groups[&root];
        if obs.windows(2).any(|w| w[0].0 == w[1].0) {
            continue;
        }
        for &(f, k) in obs {
            of[f].insert(k, tracks.len());
        }
        tracks.push(obs.clone());
    }
    Tracks { tracks, of }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chains_merge_and_conflicts_drop() {
        // 0:0–1:0–2:0 is one track; 0:1–1:1 and 1:1–0:2 put two keypoints of frame 0 together.
        let m = vec![
            ((0, 1), vec![(0, 0), (1, 1)]),
            ((1, 2), vec![(0, 0)]),
            ((0, 1), vec![(2, 1)]),
        ];
        let t = build(&[3, 2, 1], &m);
        assert_eq!(t.tracks, vec![vec![(0, 0), (1, 0), (2, 0)]]);
        assert_eq!(t.of[2].get(&0), Some(&0));
        assert!(!t.of[0].contains_key(&1));
    }
}
