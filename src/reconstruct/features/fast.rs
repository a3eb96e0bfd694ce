//! Oriented FAST-9 corners: the segment test, non-maximum suppression, Harris ranking and the per-cell selection.

use super::*;

/// A rectangle of level pixels, [x0, x1) × [y0, y1).
#[derive(Clone, Copy)]
struct Rect {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

/// FAST-9 corners with score > `threshold` inside `rect`, which must keep 3 pixels from the
/// level border. The ring is the radius-3 Bresenham circle, clockwise from the top.
fn fast9<'a>(level: &'a Level, threshold: u8, rect: Rect) -> Vec<Corner> {
    let (w, img) = (level.w, &level.img);
    let (x0, x1) = (rect.x0, rect.x1);
    let mut corners = Vec::new();
    let mut candidate = vec![false; x1.saturating_sub(x0)];
    for y in rect.y0..rect.y1 {
        let rows: [&[u8]; 7] = std::array::from_fn(|k| &img[(y + k - 3) * w..(y + k - 2) * w]);
        let (up, mid, down) = (rows[0], rows[3], rows[6]);
        // Branch-free pre-test on every second ring pixel: a 9-pixel arc covers at least 4
        // cyclically consecutive of them.
        let n = x1 - x0;
        let at =
            |row: &'a [u8], dx: isize| -> &'a [u8] { &row[(x0 as isize + dx) as usize..][..n] };
        let even = [
            at(up, 0),
            at(rows[1], 2),
            at(mid, 3),
            at(rows[5], 2),
            at(down, 0),
            at(rows[5], -2),
            at(mid, -3),
            at(rows[1], -2),
        ];
        let centre = at(mid, 0);
        for (i, flag) in candidate.iter_mut().enumerate().take(n) {
            let c = centre[i];
            let (hi, lo) = (c.saturating_add(threshold), c.saturating_sub(threshold));
            let b: [bool; 8] = std::array::from_fn(|k| even[k][i] > hi);
            let d: [bool; 8] = std::array::from_fn(|k| even[k][i] < lo);
            let run = |m: [bool; 8]| {
                (0..8).fold(false, |acc, k| {
                    acc | (m[k] & m[(k + 1) % 8] & m[(k + 2) % 8] & m[(k + 3) % 8])
                })
            };
            *flag = run(b) | run(d);
        }
        for x in (x0..x1).filter(|x| candidate[x - x0]) {
            let c = mid[x];
            let ring: [u8; 16] = [
                up[x],
                up[x + 1],
                rows[1][x + 2],
                rows[2][x + 3],
                mid[x + 3],
                rows[4][x + 3],
                rows[5][x + 2],
                down[x + 1],
                down[x],
                down[x - 1],
                rows[5][x - 2],
                rows[4][x - 3],
                mid[x - 3],
                rows[2][x - 3],
                rows[1][x - 2],
                up[x - 1],
            ];
            let (hi, lo) = (c.saturating_add(threshold), c.saturating_sub(threshold));
            let mask = |f: &dyn Fn(u8) -> bool| {
                ring.iter()
                    .enumerate()
                    .fold(0u32, |m, (k, &v)| m | (u32::from(f(v)) << k))
            };
            if !has_arc(mask(&|v| v > hi)) && !has_arc(mask(&|v| v < lo)) {
                continue;
            }
            let score = fast_score(&ring, c);
            if score > threshold {
                corners.push(Corner { x, y, score });
            }
        }
    }
    corners
}

/// Whether the 16-bit circular mask has 9 consecutive set bits.
fn has_arc(mask: u32) -> bool {
    let m = mask | (mask << 16);
    let m2 = m & (m >> 1);
    let m4 = m2 & (m2 >> 2);
    let m8 = m4 & (m4 >> 4);
    m8 & (m >> 8) & 0xffff != 0
}

/// FAST score: the largest threshold for which some 9-pixel arc of the ring is entirely brighter
/// or entirely darker than the centre `c` (so the pixel is a corner for all smaller thresholds).
fn fast_score(ring: &[u8; 16], c: u8) -> u8 {
    let bright = ring.map(|v| v.saturating_sub(c));
    let dark = ring.map(|v| c.saturating_sub(v));
    best_arc(bright).max(best_arc(dark))
}

/// Max over the 16 cyclic 9-element arcs of the arc minimum (minimum over 9 by doubling).
fn best_arc(d: [u8; 16]) -> u8 {
    let m2 = min_rotated(&d, &d, 1);
    let m4 = min_rotated(&m2, &m2, 2);
    let m8 = min_rotated(&m4, &m4, 4);
    min_rotated(&m8, &d, 8).into_iter().max().unwrap_or(0)
}

/// `out[k] = min(a[k], b[(k + r) mod 16])`.
fn min_rotated(a: &[u8; 16], b: &[u8; 16], r: usize) -> [u8; 16] {
    std::array::from_fn(|k| a[k].min(b[(k + r) % 16]))
}

/// 3×3 non-maximum suppression on the FAST score (ties go to the first corner in raster order).
/// `map` (one byte per level pixel) receives the scores of `corners` and keeps them, so later
/// calls also compare against earlier corners.
fn non_max_suppression(map: &mut [u8], w: usize, corners: &[Corner]) -> Vec<Corner> {
    for c in corners {
        map[c.y * w + c.x] = c.score;
    }
    corners
        .iter()
        .copied()
        .filter(|c| {
            let idx = c.y * w + c.x;
            let before = [idx - w - 1, idx - w, idx - w + 1, idx - 1];
            let after = [idx + 1, idx + w - 1, idx + w, idx + w + 1];
            before.iter().all(|&n| map[n] < c.score) && after.iter().all(|&n| map[n] <= c.score)
        })
        .collect()
}

/// Harris response of the 7×7 Sobel structure tensor at level pixel (x, y).
fn harris(level: &Level, x: usize, y: usize) -> f32 {
    let (w, img) = (level.w as isize, &level.img);
    let px = |i: isize| i32::from(img[i as usize]);
    let (mut sxx, mut syy, mut sxy) = (0i64, 0i64, 0i64);
    for dy in -HARRIS_HALF..=HARRIS_HALF {
        let row = (y as isize + dy as isize) * w + x as isize;
        for dx in -HARRIS_HALF..=HARRIS_HALF {
            let i = row + dx as isize;
            let gx = px(i - w + 1) + 2 * px(i + 1) + px(i + w + 1)
                - px(i - w - 1)
                - 2 * px(i - 1)
                - px(i + w - 1);
            let gy = px(i + w - 1) + 2 * px(i + w) + px(i + w + 1)
                - px(i - w - 1)
                - 2 * px(i - w)
                - px(i - w + 1);
            sxx += i64::from(gx * gx);
            syy += i64::from(gy * gy);
            sxy += i64::from(gx * gy);
        }
    }
    // Sobel is 8× the derivative; express gradients in intensity/255 per pixel.
    let norm = 1.0 / (8.0 * 255.0f64).powi(2);
    let (a, b, c) = (sxx as f64 * norm, syy as f64 * norm, sxy as f64 * norm);
    (a * b - c * c - f64::from(HARRIS_K) * (a + b) * (a + b)) as f32
}

/// Level-pixel ranges [start, end) of the grid cells along one axis of `n` level pixels, inside
/// the border; a pixel belongs to the cell holding its full-resolution centre. Empty cells have
/// start ≥ end.
fn cell_ranges(n: usize, scale: f32, full: f32, cells: usize) -> Vec<(usize, usize)> {
    let mut ranges = vec![(usize::MAX, 0); cells];
    for i in BORDER..n - BORDER {
        let c = (((i as f32 + 0.5) * scale * cells as f32 / full) as usize).min(cells - 1);
        ranges[c] = (ranges[c].0.min(i), i + 1);
    }
    ranges
}

/// Up to `quota` corners of one level, spread over the grid: each cell contributes its
/// best-Harris FAST corners (re-detected with a lower threshold where the cell has too few), and
/// leftover slots go to the best remaining corners anywhere.
pub(super) fn select(
    level: &Level,
    quota: usize,
    opts: &OrbOptions,
    full: (f32, f32),
) -> Vec<Ranked> {
    if quota == 0 {
        return Vec::new();
    }
    let (gx, gy) = (opts.grid.0.max(1) as usize, opts.grid.1.max(1) as usize);
    let (xs, ys) = (
        cell_ranges(level.w, level.sx, full.0, gx),
        cell_ranges(level.h, level.sy, full.1, gy),
    );
    let inner = Rect {
        x0: BORDER,
        x1: level.w - BORDER,
        y0: BORDER,
        y1: level.h - BORDER,
    };
    let mut map = vec![0u8; level.w * level.h];
    let mut cells: Vec<Vec<Corner>> = vec![Vec::new(); gx * gy];
    for c in non_max_suppression(&mut map, level.w, &fast9(level, opts.fast_threshold, inner)) {
        let cx = xs
            .iter()
            .position(|r| (r.0..r.1).contains(&c.x))
            .unwrap_or(0);
        let cy = ys
            .iter()
            .position(|r| (r.0..r.1).contains(&c.y))
            .unwrap_or(0);
        cells[cy * gx + cx].push(c);
    }
    let per_cell = ((quota as f32 * CELL_SHARE) as usize).div_ceil(gx * gy);
    let low = opts.fast_threshold.min(LOW_FAST_THRESHOLD);
    let mut chosen = Vec::new();
    let mut spare = Vec::new();
    for (k, cell) in cells.iter_mut().enumerate() {
        let ((x0, x1), (y0, y1)) = (xs[k % gx], ys[k / gx]);
        if cell.len() < per_cell && low < opts.fast_threshold && x0 < x1 && y0 < y1 {
            let rect = Rect { x0, x1, y0, y1 };
            *cell = non_max_suppression(&mut map, level.w, &fast9(level, low, rect));
        }
        let mut ranked: Vec<Ranked> = cell
            .iter()
            .map(|&corner| Ranked {
                corner,
                response: harris(level, corner.x, corner.y),
            })
            .collect();
        sort_by_response(&mut ranked);
        spare.extend(ranked.split_off(per_cell.min(ranked.len())));
        chosen.extend(ranked);
    }
    sort_by_response(&mut chosen);
    chosen.truncate(quota);
    if chosen.len() < quota {
        sort_by_response(&mut spare);
        spare.truncate(quota - chosen.len());
        chosen.extend(spare);
    }
    chosen
}

/// Strongest first; ties (and NaN-free equal responses) keep a position-based order.
fn sort_by_response(v: &mut [Ranked]) {
    v.sort_by(|a, b| {
        b.response
            .total_cmp(&a.response)
            .then((a.corner.y, a.corner.x).cmp(&(b.corner.y, b.corner.x)))
    });
}
