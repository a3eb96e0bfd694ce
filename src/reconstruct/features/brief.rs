//! Steered BRIEF: the intensity-centroid orientation and the 256 rotated binary tests.

use super::*;

/// Half-widths of the orientation disc: row dy spans |dx| ≤ `DISC[|dy|]` (dx² + dy² ≤ r²).
const DISC: [usize; PATCH_RADIUS as usize + 1] = disc_half_widths();

pub(super) const fn disc_half_widths() -> [usize; PATCH_RADIUS as usize + 1] {
    let r = PATCH_RADIUS as usize;
    let mut out = [0; PATCH_RADIUS as usize + 1];
    let mut dy = 0;
    while dy <= r {
        let mut u = 0;
        while (u + 1) * (u + 1) + dy * dy <= r * r {
            u += 1;
        }
        out[dy] = u;
        dy += 1;
    }
    out
}

/// Intensity-centroid orientation of the disc of radius [`PATCH_RADIUS`] around (x, y).
pub(super) fn orientation(level: &Level, x: usize, y: usize) -> f32 {
    let (w, img) = (level.w, &level.img);
    let (mut m10, mut m01) = (0i32, 0i32);
    for dy in -PATCH_RADIUS..=PATCH_RADIUS {
        let half = DISC[dy.unsigned_abs() as usize];
        let start = (y as isize + dy as isize) as usize * w + x - half;
        let (mut sum, mut moment) = (0i32, 0i32);
        for (k, &v) in img[start..=start + 2 * half].iter().enumerate() {
            sum += i32::from(v);
            moment += k as i32 * i32::from(v);
        }
        m10 += moment - half as i32 * sum;
        m01 += dy * sum;
    }
    (m01 as f32).atan2(m10 as f32)
}

/// The fixed 256-test BRIEF pattern: pairs of points (x1, y1, x2, y2) drawn from an isotropic
/// Gaussian around the patch centre, inside [`PATTERN_MAX_RADIUS`].
pub(super) fn pattern() -> &'static [[f32; 4]; 256] {
    static PATTERN: OnceLock<[[f32; 4]; 256]> = OnceLock::new();
    PATTERN.get_or_init(|| {
        let mut rng = ChaCha8Rng::seed_from_u64(PATTERN_SEED);
        std::array::from_fn(|_| {
            loop {
                let (a, b) = (gaussian_point(&mut rng), gaussian_point(&mut rng));
                if (a.0 - b.0).hypot(a.1 - b.1) >= PATTERN_MIN_LENGTH {
                    break [a.0, a.1, b.0, b.1];
                }
            }
        })
    })
}

/// A point from N(0, [`PATTERN_SIGMA`]²·I) truncated to the pattern disc (Box–Muller).
fn gaussian_point(rng: &mut ChaCha8Rng) -> (f32, f32) {
    loop {
        let (u1, u2): (f32, f32) = (rng.random(), rng.random());
        let r = PATTERN_SIGMA * (-2.0 * (1.0 - u1).ln()).sqrt();
        let (s, c) = (TAU * u2).sin_cos();
        if r <= PATTERN_MAX_RADIUS {
            return (r * c, r * s);
        }
    }
}

/// A pattern point rotated into one angle bin: the pixel offset of the top-left of its 2×2
/// bilinear neighbourhood and the fractional position inside it in 1/16 pixel.
#[derive(Clone, Copy, Default)]
struct Tap {
    dx: i8,
    dy: i8,
    fx: u8,
    fy: u8,
}

/// The pattern rotated to each of [`ANGLE_BINS`] angles, bin k at k·2π/ANGLE_BINS; each test
/// is a pair of taps.
fn steered_patterns() -> &'static [[[Tap; 2]; 256]] {
    static TABLES: OnceLock<Vec<[[Tap; 2]; 256]>> = OnceLock::new();
    TABLES.get_or_init(|| {
        (0..ANGLE_BINS)
            .map(|k| {
                let (s, c) = (k as f32 * TAU / ANGLE_BINS as f32).sin_cos();
                let tap = |px: f32, py: f32| {
                    // +64 keeps coordinates positive so truncation is floor.
                    let (x, y) = (c * px - s * py + 64.0, s * px + c * py + 64.0);
                    let (ix, iy) = (x as i32, y as i32);
                    let frac = |v: f32, i: i32| ((v - i as f32) * 16.0).round() as i32;
                    let (mut fx, mut fy) = (frac(x, ix), frac(y, iy));
                    let (mut ix, mut iy) = (ix - 64, iy - 64);
                    if fx == 16 {
                        (ix, fx) = (ix + 1, 0);
                    }
                    if fy == 16 {
                        (iy, fy) = (iy + 1, 0);
                    }
                    Tap {
                        dx: ix as i8,
                        dy: iy as i8,
                        fx: fx as u8,
                        fy: fy as u8,
                    }
                };
                pattern().map(|p| [tap(p[0], p[1]), tap(p[2], p[3])])
            })
            .collect()
    })
}

/// Steered BRIEF: the pattern rotated to the nearest angle bin, tests on the bilinearly
/// sampled smoothed level image.
pub(super) fn describe(level: &Level, x: usize, y: usize, angle: f32) -> [u64; 4] {
    let (w, img) = (level.w, &level.smooth);
    let centre = (y * w + x) as isize;
    let bins = ANGLE_BINS as f32;
    let bin = ((angle.rem_euclid(TAU) / TAU * bins).round() as usize) % ANGLE_BINS;
    let sample = |t: Tap| {
        let i = (centre + isize::from(t.dy) * w as isize + isize::from(t.dx)) as usize;
        let px = |k: usize| i32::from(img[k]);
        let (fx, fy) = (i32::from(t.fx), i32::from(t.fy));
        let top = 16 * px(i) + fx * (px(i + 1) - px(i));
        let bottom = 16 * px(i + w) + fx * (px(i + w + 1) - px(i + w));
        16 * top + fy * (bottom - top)
    };
    let mut d = [0u64; 4];
    for (k, [a, b]) in steered_patterns()[bin].iter().enumerate() {
        if sample(*a) < sample(*b) {
            d[k / 64] |= 1 << (k % 64);
        }
    }
    d
}
