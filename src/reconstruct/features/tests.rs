use super::super::pose::Pose;
use super::*;
use nalgebra::{Matrix3, Vector3};

fn load(name: &str) -> GrayImage {
    let path = format!("{}/tests/data/features/{name}", env!("CARGO_MANIFEST_DIR"));
    image::open(&path)
        .unwrap_or_else(|e| panic!("{path}: {e}"))
        .to_luma8()
}

/// A similarity warp `p' = scale · R(angle) · (p − c) + c'` about the image centres, onto a
/// canvas holding the whole warped image (black outside).
struct Warp {
    scale: f32,
    cos: f32,
    sin: f32,
    c: (f32, f32),
    c_out: (f32, f32),
}

impl Warp {
    pub(super) fn new(img: &GrayImage, angle_deg: f32, scale: f32) -> (Warp, u32, u32) {
        let (w, h) = (img.width() as f32, img.height() as f32);
        let (sin, cos) = angle_deg.to_radians().sin_cos();
        let ow = (scale * (cos.abs() * w + sin.abs() * h)).round();
        let oh = (scale * (sin.abs() * w + cos.abs() * h)).round();
        let warp = Warp {
            scale,
            cos,
            sin,
            c: (w / 2.0, h / 2.0),
            c_out: (ow / 2.0, oh / 2.0),
        };
        (warp, ow as u32, oh as u32)
    }

    pub(super) fn forward(&self, x: f32, y: f32) -> (f32, f32) {
        let (dx, dy) = (x - self.c.0, y - self.c.1);
        (
            self.c_out.0 + self.scale * (self.cos * dx - self.sin * dy),
            self.c_out.1 + self.scale * (self.sin * dx + self.cos * dy),
        )
    }

    pub(super) fn inverse(&self, x: f32, y: f32) -> (f32, f32) {
        let (dx, dy) = (
            (x - self.c_out.0) / self.scale,
            (y - self.c_out.1) / self.scale,
        );
        (
            self.c.0 + self.cos * dx + self.sin * dy,
            self.c.1 - self.sin * dx + self.cos * dy,
        )
    }
}

fn bilinear(img: &GrayImage, x: f32, y: f32) -> u8 {
    let (u, v) = (x - 0.5, y - 0.5);
    let (w, h) = (img.width() as f32, img.height() as f32);
    if u < 0.0 || v < 0.0 || u > w - 1.0 || v > h - 1.0 {
        return 0;
    }
    let (x0, y0) = (u.floor(), v.floor());
    let (fx, fy) = (u - x0, v - y0);
    let px = |x: f32, y: f32| {
        let (x, y) = (
            (x as u32).min(img.width() - 1),
            (y as u32).min(img.height() - 1),
        );
        f32::from(img.get_pixel(x, y)[0])
    };
    let top = px(x0, y0) * (1.0 - fx) + px(x0 + 1.0, y0) * fx;
    let bottom = px(x0, y0 + 1.0) * (1.0 - fx) + px(x0 + 1.0, y0 + 1.0) * fx;
    (top * (1.0 - fy) + bottom * fy).round() as u8
}

fn warp(img: &GrayImage, angle_deg: f32, scale: f32) -> (GrayImage, Warp) {
    let (t, w, h) = Warp::new(img, angle_deg, scale);
    let out = GrayImage::from_fn(w, h, |i, j| {
        let (x, y) = t.inverse(i as f32 + 0.5, j as f32 + 0.5);
        image::Luma([bilinear(img, x, y)])
    });
    (out, t)
}

/// (matches, fraction of matches within 2 px of the true warp).
fn warp_agreement(img: &GrayImage, angle_deg: f32, scale: f32) -> (usize, f32) {
    let (warped, t) = warp(img, angle_deg, scale);
    let opts = OrbOptions::default();
    let (a, b) = (orb(img, &opts), orb(&warped, &opts));
    let matches = match_features(&a, &b, &MatchOptions::default());
    let good = matches
        .iter()
        .filter(|&&(i, j)| {
            let (ka, kb) = (a.keypoints[i], b.keypoints[j]);
            let (x, y) = t.forward(ka.x, ka.y);
            (x - kb.x).hypot(y - kb.y) < 2.0
        })
        .count();
    (matches.len(), good as f32 / matches.len().max(1) as f32)
}

fn assert_invariant(name: &str) {
    let img = load(name);
    for (angle, scale) in [
        (30.0, 1.0),
        (90.0, 1.0),
        (180.0, 1.0),
        (0.0, 1.3),
        (-25.0, 0.8),
    ] {
        let (n, ratio) = warp_agreement(&img, angle, scale);
        eprintln!(
            "{name} {angle}° ×{scale}: {n} matches, {:.1}% within 2 px",
            ratio * 100.0
        );
        assert!(n >= 200, "{name} {angle}° ×{scale}: only {n} matches");
        assert!(
            ratio >= 0.7,
            "{name} {angle}° ×{scale}: inlier ratio {ratio}"
        );
    }
}

#[test]
fn photo_matches_survive_rotation_and_scale() {
    assert_invariant("photo.jpg");
}

#[test]
fn synthetic_frame_matches_survive_rotation_and_scale() {
    assert_invariant("orbit-000.jpg");
}

/// World-to-camera pose from a camera centre and its right/down/forward axes.
fn camera(c: [f64; 3], right: [f64; 3], down: [f64; 3], forward: [f64; 3]) -> Pose {
    let r = Matrix3::from_rows(&[
        Vector3::from(right).transpose(),
        Vector3::from(down).transpose(),
        Vector3::from(forward).transpose(),
    ]);
    Pose::from_center(r, Vector3::from(c))
}

#[test]
fn consecutive_orbit_frames_match_along_epipolar_lines() {
    // Exact cameras of frames 0 and 1 of the synthetic orbit (seed 2), 22.5° apart.
    let f = 554.2562584220408;
    let k = Matrix3::new(f, 0.0, 320.0, 0.0, f, 240.0, 0.0, 0.0, 1.0);
    let p0 = camera(
        [-123.68996339403714, -216.19858727117685, 300.0],
        [0.7988715573802235, -0.601501649880444, 0.0],
        [
            -0.4859651255025931,
            -0.6454241924687932,
            -0.5892923795292581,
        ],
        [0.3544603385488215, 0.47076892098683615, -0.8079198545825848],
    );
    let p1 = camera(
        [-171.65562141739653, -155.62945909560628, 292.0],
        [0.5078763650194922, -0.8614299726934207, 0.0],
        [-0.6945121040607874, -0.4094659972993136, -0.591599978337336],
        [0.5096219531845596, 0.30045964654357654, -0.8062316451437909],
    );
    let rel = p1.compose(&p0.inverse());
    let tx = rel.t.cross_matrix();
    let k_inv = k.try_inverse().expect("K is invertible");
    let fundamental = k_inv.transpose() * tx * rel.r * k_inv;

    let opts = OrbOptions::default();
    let (a, b) = (
        orb(&load("orbit-000.jpg"), &opts),
        orb(&load("orbit-001.jpg"), &opts),
    );
    let epi = |i: usize, j: usize| {
        let (ka, kb) = (a.keypoints[i], b.keypoints[j]);
        let xa = Vector3::new(f64::from(ka.x), f64::from(ka.y), 1.0);
        let xb = Vector3::new(f64::from(kb.x), f64::from(kb.y), 1.0);
        let line = fundamental * xa;
        (xb.dot(&line)).abs() / line.x.hypot(line.y)
    };
    let matches = match_features(&a, &b, &MatchOptions::default());
    let good = matches.iter().filter(|&&(i, j)| epi(i, j) < 2.0).count();
    let ratio = good as f32 / matches.len().max(1) as f32;
    eprintln!(
        "orbit 0→1: {} matches, {:.1}% within 2 px of epipolar line",
        matches.len(),
        ratio * 100.0
    );
    assert!(matches.len() >= 300, "only {} matches", matches.len());
    assert!(ratio >= 0.8, "epipolar inlier ratio {ratio}");
}

#[test]
fn degenerate_images_give_no_features() {
    let opts = OrbOptions::default();
    let cases = [
        GrayImage::new(0, 0),
        GrayImage::new(0, 50),
        GrayImage::new(640, 480),
        GrayImage::from_pixel(640, 480, image::Luma([200])),
        GrayImage::from_fn(8, 8, |x, y| image::Luma([((x * 37 + y * 91) % 256) as u8])),
        GrayImage::from_fn(32, 200, |x, y| {
            image::Luma([((x * 37 + y * 91) % 256) as u8])
        }),
    ];
    for img in &cases {
        let f = orb(img, &opts);
        assert!(
            f.keypoints.is_empty() && f.descriptors.is_empty(),
            "{:?}",
            img.dimensions()
        );
    }
    let real = orb(&load("photo.jpg"), &opts);
    let empty = Features::default();
    assert!(match_features(&empty, &real, &MatchOptions::default()).is_empty());
    assert!(match_features(&real, &empty, &MatchOptions::default()).is_empty());
}

#[test]
fn bad_options_do_not_panic() {
    let img = load("orbit-000.jpg");
    let huge = OrbOptions {
        max_features: usize::MAX,
        ..OrbOptions::default()
    };
    assert!(!orb(&img, &huge).keypoints.is_empty());
    let zero = OrbOptions {
        max_features: 0,
        ..OrbOptions::default()
    };
    assert!(orb(&img, &zero).keypoints.is_empty());
    let odd = OrbOptions {
        levels: 0,
        scale_factor: f32::NAN,
        fast_threshold: 255,
        grid: (0, 0),
        ..OrbOptions::default()
    };
    let f = orb(&img, &odd);
    assert!(f.keypoints.iter().all(|k| k.octave == 0));
    let nan = MatchOptions {
        ratio: f32::NAN,
        ..MatchOptions::default()
    };
    assert!(match_features(&f, &f, &nan).is_empty());
}

#[test]
fn features_are_bounded_spread_and_deterministic() {
    let img = load("photo.jpg");
    let opts = OrbOptions::default();
    let f = orb(&img, &opts);
    assert_eq!(f, orb(&img, &opts));
    assert_eq!(f.keypoints.len(), f.descriptors.len());
    assert!(f.keypoints.len() <= opts.max_features);
    assert!(
        f.keypoints.len() >= opts.max_features * 9 / 10,
        "{}",
        f.keypoints.len()
    );
    let (gx, gy) = opts.grid;
    let mut occupied = vec![false; (gx * gy) as usize];
    for k in &f.keypoints {
        assert!(k.x > 0.0 && k.x < 640.0 && k.y > 0.0 && k.y < 480.0);
        let (cx, cy) = (
            (k.x / 640.0 * gx as f32) as u32,
            (k.y / 480.0 * gy as f32) as u32,
        );
        occupied[(cy * gx + cx) as usize] = true;
    }
    let filled = occupied.iter().filter(|&&o| o).count();
    assert_eq!(
        filled,
        occupied.len(),
        "only {filled} grid cells have features"
    );
    let octaves = f.keypoints.iter().map(|k| k.octave).max().unwrap_or(0);
    assert!(octaves >= 6, "coarsest octave {octaves}");
}

#[test]
fn self_match_is_identity() {
    let f = orb(&load("orbit-000.jpg"), &OrbOptions::default());
    let m = match_features(&f, &f, &MatchOptions::default());
    assert!(
        m.len() >= f.keypoints.len() * 9 / 10,
        "{} of {}",
        m.len(),
        f.keypoints.len()
    );
    assert!(m.iter().all(|&(i, j)| i == j));
}

#[test]
fn pattern_is_inside_patch_and_unbiased() {
    let p = pattern();
    for t in p {
        assert!(t[0].hypot(t[1]) <= PATTERN_MAX_RADIUS && t[2].hypot(t[3]) <= PATTERN_MAX_RADIUS);
        assert!((t[0] - t[2]).hypot(t[1] - t[3]) >= PATTERN_MIN_LENGTH);
    }
    let mean_x = p.iter().map(|t| t[0] + t[2]).sum::<f32>() / 512.0;
    let mean_y = p.iter().map(|t| t[1] + t[3]).sum::<f32>() / 512.0;
    assert!(
        mean_x.abs() < 1.0 && mean_y.abs() < 1.0,
        "{mean_x} {mean_y}"
    );
    let var = p.iter().map(|t| t[0] * t[0] + t[1] * t[1]).sum::<f32>() / 256.0 / 2.0;
    assert!((var.sqrt() - PATTERN_SIGMA).abs() < 1.5, "σ {}", var.sqrt());
}
