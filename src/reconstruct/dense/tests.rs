use super::*;
use nalgebra::Matrix3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Axis-aligned box standing on the ground: (min corner, max corner).
type Aabb = (Vector3<f64>, Vector3<f64>);

/// A textured ground plane z = 0 with boxes, lattice value-noise albedo.
struct Scene {
    boxes: Vec<Aabb>,
    lattice: Vec<f64>,
}

const LAT: usize = 257;

impl Scene {
    fn new(seed: u64, boxes: Vec<Aabb>) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let lattice = (0..LAT * LAT * 3).map(|_| rng.random::<f64>()).collect();
        Scene { boxes, lattice }
    }

    fn noise(&self, u: f64, v: f64, c: usize) -> f64 {
        let (fu, fv) = (u.floor(), v.floor());
        let (tu, tv) = (u - fu, v - fv);
        let at = |i: f64, j: f64| {
            let (i, j) = (
                i.rem_euclid(LAT as f64) as usize,
                j.rem_euclid(LAT as f64) as usize,
            );
            self.lattice[(j * LAT + i) * 3 + c]
        };
        let top = at(fu, fv) * (1.0 - tu) + at(fu + 1.0, fv) * tu;
        let bot = at(fu, fv + 1.0) * (1.0 - tu) + at(fu + 1.0, fv + 1.0) * tu;
        top * (1.0 - tv) + bot * tv
    }

    /// Albedo at surface coordinates (u, v) metres.
    fn albedo(&self, u: f64, v: f64) -> [f64; 3] {
        [0, 1, 2].map(|c| {
            let n = 0.5 * self.noise(u * 2.0, v * 2.0, c)
                + 0.3 * self.noise(u * 0.7 + 31.0, v * 0.7, c)
                + 0.2 * self.noise(u * 0.2, v * 0.2 + 17.0, c);
            40.0 + 180.0 * n
        })
    }

    /// Nearest hit of the ray `o + s·d`: distance and albedo.
    fn trace(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, [f64; 3])> {
        let mut best: Option<(f64, [f64; 3])> = None;
        if d.z < -1e-9 {
            let s = -o.z / d.z;
            let p = o + d * s;
            best = Some((s, self.albedo(p.x, p.y)));
        }
        for (k, (lo, hi)) in self.boxes.iter().enumerate() {
            let (mut t0, mut t1, mut axis) = (0.0f64, f64::INFINITY, 0);
            for a in 0..3 {
                let (ta, tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
                let (ta, tb) = (ta.min(tb), ta.max(tb));
                if ta > t0 {
                    t0 = ta;
                    axis = a;
                }
                t1 = t1.min(tb);
            }
            if t0 < t1 && best.is_none_or(|b| t0 < b.0) {
                let p = o + d * t0;
                let (u, v) = match axis {
                    0 => (p.y, p.z),
                    1 => (p.x, p.z),
                    _ => (p.x, p.y),
                };
                best = Some((t0, self.albedo(u + 50.0 * k as f64, v + 90.0)));
            }
        }
        best
    }

    /// Distance of `p` to the visible surface (ground outside the boxes, box faces).
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        let mut d = f64::INFINITY;
        let mut on_footprint = false;
        for (lo, hi) in &self.boxes {
            let out = Vector3::new(
                (lo.x - p.x).max(p.x - hi.x).max(0.0),
                (lo.y - p.y).max(p.y - hi.y).max(0.0),
                (lo.z - p.z).max(p.z - hi.z).max(0.0),
            );
            let inside = out.norm() == 0.0;
            let face = [p.x - lo.x, hi.x - p.x, p.y - lo.y, hi.y - p.y, hi.z - p.z]
                .into_iter()
                .fold(f64::INFINITY, f64::min);
            d = d.min(if inside { face } else { out.norm() });
            on_footprint |= p.x > lo.x && p.x < hi.x && p.y > lo.y && p.y < hi.y;
        }
        if !on_footprint { d.min(p.z.abs()) } else { d }
    }

    /// Renders a `w × h` frame from camera centre `c` looking at `target` (2 × 2 supersampled).
    fn render(
        &self,
        c: Vector3<f64>,
        target: Vector3<f64>,
        w: u32,
        h: u32,
        f: f64,
    ) -> (RgbImage, Pose, Intrinsics) {
        let fwd = (target - c).normalize();
        let right = fwd.cross(&Vector3::y()).normalize();
        let down = fwd.cross(&right);
        let r = Matrix3::from_rows(&[right.transpose(), down.transpose(), fwd.transpose()]);
        let pose = Pose::from_center(r, c);
        let intr = Intrinsics::pinhole(f, f64::from(w) / 2.0, f64::from(h) / 2.0);
        let rt = r.transpose();
        let img = RgbImage::from_fn(w, h, |i, j| {
            let mut acc = [0.0; 3];
            for (du, dv) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                let xc = Vector3::new(
                    (f64::from(i) + du - intr.cx) / f,
                    (f64::from(j) + dv - intr.cy) / f,
                    1.0,
                );
                let col = self
                    .trace(&c, &(rt * xc).normalize())
                    .map_or([0.0; 3], |h| h.1);
                (0..3).for_each(|k| acc[k] += col[k] / 4.0);
            }
            image::Rgb(acc.map(|v| v.round().clamp(0.0, 255.0) as u8))
        });
        (img, pose, intr)
    }
}

/// Four views of a 60 m patch with three boxes from 50 m up, baselines of ~8 m.
fn town() -> (Scene, Vec<(RgbImage, Pose, Intrinsics)>) {
    let b = |x0: f64, y0: f64, x1: f64, y1: f64, z: f64| {
        (Vector3::new(x0, y0, 0.0), Vector3::new(x1, y1, z))
    };
    let scene = Scene::new(
        7,
        vec![
            b(-12.0, -6.0, -4.0, 4.0, 9.0),
            b(5.0, 3.0, 13.0, 9.0, 5.0),
            b(-3.0, 10.0, 3.0, 16.0, 14.0),
        ],
    );
    let centres = [(-6.0, -4.0), (4.0, -5.0), (5.0, 5.0), (-5.0, 6.0)];
    let frames = centres
        .iter()
        .map(|&(x, y)| {
            scene.render(
                Vector3::new(x, y, 50.0),
                Vector3::new(x * 0.3, y * 0.3 + 6.0, 0.0),
                320,
                240,
                280.0,
            )
        })
        .collect();
    (scene, frames)
}

fn views(frames: &[(RgbImage, Pose, Intrinsics)], range: (f64, f64)) -> Vec<DenseView<'_>> {
    frames
        .iter()
        .map(|(img, pose, intr)| DenseView {
            rgb: img,
            pose: *pose,
            intr: *intr,
            depth_range: range,
        })
        .collect()
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q) as usize]
}

#[test]
fn dense_cloud_lies_on_the_known_surface() {
    let (scene, frames) = town();
    let vs = views(&frames, (30.0, 65.0));
    let opts = DenseOptions::default();
    let pts = densify(&vs, &opts);
    let mut err: Vec<f64> = pts.iter().map(|p| scene.distance(&p.xyz)).collect();
    let extent = 60.0;
    let (med, p90) = (quantile(&mut err, 0.5), quantile(&mut err, 0.9));
    println!("points {} median {:.3} m p90 {:.3} m", pts.len(), med, p90);
    assert!(pts.len() > 10_000, "{} points", pts.len());
    assert!(med < 0.002 * extent, "median error {med}");
    assert!(p90 < 0.01 * extent, "90 % error {p90}");
    let on_roof = pts.iter().filter(|p| (p.xyz.z - 14.0).abs() < 0.3).count();
    assert!(on_roof > 300, "{on_roof} points on the tallest roof");
}

#[test]
fn points_carry_reference_colour_and_pixel() {
    let (_, frames) = town();
    let vs = views(&frames, (30.0, 65.0));
    let pts = densify(&vs, &DenseOptions::default());
    assert!(!pts.is_empty());
    for p in pts.iter().step_by(97) {
        let v = &vs[p.frame];
        let uv = v.intr.project(&v.pose.apply(&p.xyz)).expect("in front");
        assert!(
            (uv.x - p.pixel[0]).hypot(uv.y - p.pixel[1]) < 3.0,
            "{uv:?} vs {:?}",
            p.pixel
        );
        let c = v.rgb.get_pixel(p.pixel[0] as u32, p.pixel[1] as u32).0;
        assert!((0..3).all(|k| (i32::from(c[k]) - i32::from(p.rgb[k])).abs() < 40));
        assert!(p.confidence >= 0.5 && p.confidence <= 1.0);
    }
}

#[test]
fn depth_map_of_the_ground_is_accurate() {
    let scene = Scene::new(3, Vec::new());
    let frames: Vec<_> = [(-4.0, 0.0), (4.0, 0.0), (0.0, 5.0)]
        .iter()
        .map(|&(x, y)| {
            scene.render(
                Vector3::new(x, y, 40.0),
                Vector3::new(0.0, 0.0, 0.0),
                240,
                180,
                220.0,
            )
        })
        .collect();
    let vs = views(&frames, (25.0, 70.0));
    let map = depth_map(&vs, 0, &[1, 2], &DenseOptions::default());
    assert_eq!((map.width, map.height), (120, 90));
    let (pose, intr) = (frames[0].1, scaled(&frames[0].2, map.scale));
    let inv = pose.inverse();
    let mut rel = Vec::new();
    for (i, &d) in map.depth.iter().enumerate() {
        if d.is_finite() {
            let (u, v) = ((i % 120) as f64 + 0.5, (i / 120) as f64 + 0.5);
            let ray = inv.r * Vector3::new((u - intr.cx) / intr.f, (v - intr.cy) / intr.f, 1.0);
            let truth = -inv.t.z / ray.z;
            rel.push((f64::from(d) - truth).abs() / truth);
        }
    }
    let valid = rel.len() as f64 / map.depth.len() as f64;
    let med = quantile(&mut rel, 0.5);
    println!("valid {valid:.2} median relative error {med:.5}");
    assert!(valid > 0.6, "valid fraction {valid}");
    assert!(med < 0.003, "median relative depth error {med}");
}

#[test]
fn neighbours_skip_views_without_overlap_or_baseline() {
    let img = RgbImage::new(64, 48);
    let intr = Intrinsics::from_hfov(64, 48, 60.0);
    let down = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let at = |x: f64| DenseView {
        rgb: &img,
        pose: Pose::from_center(down, Vector3::new(x, 0.0, 100.0)),
        intr,
        depth_range: (90.0, 110.0),
    };
    let vs = vec![at(0.0), at(15.0), at(0.0), at(500.0), at(-30.0)];
    let nb = neighbours(&vs, 3);
    assert_eq!(nb[0], vec![1, 4], "{nb:?}");
    assert!(nb.iter().all(|n| !n.contains(&3)));
    assert!(nb[3].is_empty());
    assert!(nb[1].contains(&0) && nb[1].contains(&2));
}

#[test]
fn degenerate_input_gives_empty_output() {
    let opts = DenseOptions::default();
    assert!(densify(&[], &opts).is_empty());
    assert!(neighbours(&[], 3).is_empty());
    let tiny = RgbImage::new(0, 0);
    let intr = Intrinsics::pinhole(100.0, 0.0, 0.0);
    let v = |range| DenseView {
        rgb: &tiny,
        pose: Pose::identity(),
        intr,
        depth_range: range,
    };
    let vs = vec![v((1.0, 2.0)), v((f64::NAN, 3.0)), v((5.0, 1.0))];
    assert!(densify(&vs, &opts).is_empty());
    assert_eq!(depth_map(&vs, 9, &[0], &opts).depth.len(), 0);
    let (_, frames) = town();
    let mut good = views(&frames, (30.0, 65.0));
    good[0].depth_range = (f64::NAN, f64::NAN);
    let m = depth_map(&good, 0, &[1, 2, 3], &opts);
    assert!(m.depth.iter().all(|d| d.is_nan()));
    assert!(
        depth_map(&good, 1, &[], &opts)
            .depth
            .iter()
            .all(|d| d.is_nan())
    );
    let bad = DepthMap {
        width: 5,
        height: 5,
        scale: 2,
        depth: vec![1.0; 3],
        score: vec![],
    };
    let maps = vec![bad.clone(), bad.clone(), bad.clone(), bad];
    assert!(fuse(&good, &maps, &neighbours(&good, 2), &opts).is_empty());
    assert!(fuse(&good, &maps[..2], &neighbours(&good, 2), &opts).is_empty());
}

#[test]
fn fusion_drops_inconsistent_depths() {
    let (scene, frames) = town();
    let vs = views(&frames, (30.0, 65.0));
    let opts = DenseOptions::default();
    let nbrs = neighbours(&vs, opts.neighbours);
    let mut maps: Vec<DepthMap> = (0..vs.len())
        .map(|r| depth_map(&vs, r, &nbrs[r], &opts))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    maps[0]
        .depth
        .iter_mut()
        .filter(|d| d.is_finite())
        .for_each(|d| *d *= rng.random_range(0.8..1.25f32));
    let pts = fuse(&vs, &maps, &nbrs, &opts);
    let from0: Vec<&DensePoint> = pts.iter().filter(|p| p.frame == 0).collect();
    let bad = from0
        .iter()
        .filter(|p| scene.distance(&p.xyz) > 0.5)
        .count();
    println!(
        "{} points from the corrupted frame, {bad} off the surface",
        from0.len()
    );
    assert!(bad * 10 <= from0.len().max(10), "{bad} of {}", from0.len());
    assert!(pts.len() > 10_000);
    assert_eq!(pts, fuse(&vs, &maps, &nbrs, &opts));
}
