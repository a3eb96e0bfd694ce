//! Brute-force Hamming matching: mutual nearest neighbours and Lowe's ratio test.

use super::*;

/// Hamming distance between two 256-bit descriptors.
pub fn hamming(a: &[u64; 4], b: &[u64; 4]) -> u32 {
    (a[0] ^ b[0]).count_ones()
        + (a[1] ^ b[1]).count_ones()
        + (a[2] ^ b[2]).count_ones()
        + (a[3] ^ b[3]).count_ones()
}

/// Brute-force Hamming matching of `a` against `b`: index pairs (into `a`, into `b`), sorted by
/// the index into `a`, whose nearest neighbour is within `max_distance`, passes the ratio test
/// against the second nearest in `b`, and (if `mutual`) is also the nearest from `b`'s side.
pub fn match_features(a: &Features, b: &Features, opts: &MatchOptions) -> Vec<(usize, usize)> {
    let mut col_best = vec![(u32::MAX, usize::MAX); b.descriptors.len()];
    let mut row_best = Vec::with_capacity(a.descriptors.len());
    let mut dists = vec![0u32; b.descriptors.len()];
    for (i, da) in a.descriptors.iter().enumerate() {
        for (d, db) in dists.iter_mut().zip(&b.descriptors) {
            *d = hamming(da, db);
        }
        let (mut d1, mut j1, mut d2) = (u32::MAX, usize::MAX, u32::MAX);
        for (j, (&d, col)) in dists.iter().zip(col_best.iter_mut()).enumerate() {
            if d < d1 {
                (d2, d1, j1) = (d1, d, j);
            } else if d < d2 {
                d2 = d;
            }
            if d < col.0 {
                *col = (d, i);
            }
        }
        row_best.push((d1, j1, d2));
    }
    row_best
        .iter()
        .enumerate()
        .filter(|&(i, &(d1, j1, d2))| {
            j1 != usize::MAX
                && d1 <= opts.max_distance
                && (d2 == u32::MAX || (d1 as f32) < opts.ratio * d2 as f32)
                && (!opts.mutual || col_best[j1].1 == i)
        })
        .map(|(i, &(_, j1, _))| (i, j1))
        .collect()
}
