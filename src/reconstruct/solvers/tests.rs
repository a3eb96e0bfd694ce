use super::*;
use crate::reconstruct::pose::{exp_so3, rotation_angle_deg};

const F: f64 = 550.0;
const NOISE: f64 = 0.5 / F;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn gauss(r: &mut ChaCha8Rng) -> f64 {
    let u: f64 = r.random::<f64>().max(1e-300);
    let v: f64 = r.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

fn unit(r: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(gauss(r), gauss(r), gauss(r)).normalize()
}

fn rotation(r: &mut ChaCha8Rng, max_deg: f64) -> Matrix3<f64> {
    let angle = r.random_range(0.0..max_deg).to_radians();
    exp_so3(&(unit(r) * angle))
}

fn project(pose: &Pose, p: &Vector3<f64>) -> Option<Vector2<f64>> {
    let c = pose.apply(p);
    (c.z > 0.1).then(|| Vector2::new(c.x / c.z, c.y / c.z))
}

fn noisy(r: &mut ChaCha8Rng, p: Vector2<f64>, sigma: f64) -> Vector2<f64> {
    p + Vector2::new(gauss(r), gauss(r)) * sigma
}

fn random_image_point(r: &mut ChaCha8Rng) -> Vector2<f64> {
    Vector2::new(
        r.random_range(-320.0..320.0) / F,
        r.random_range(-240.0..240.0) / F,
    )
}

/// Camera 2 with a random rotation (≤ `max_deg`) and unit baseline.
fn second_camera(r: &mut ChaCha8Rng, max_deg: f64) -> Pose {
    let c = Vector3::new(1.0, r.random_range(-0.3..0.3), r.random_range(-0.3..0.3));
    Pose::from_center(rotation(r, max_deg), c.normalize())
}

/// Points in front of both cameras: depth 4–12 in camera 1.
fn scene(
    r: &mut ChaCha8Rng,
    cam2: &Pose,
    n: usize,
) -> Vec<(Vector3<f64>, Vector2<f64>, Vector2<f64>)> {
    let mut out = Vec::new();
    while out.len() < n {
        let z = r.random_range(4.0..12.0);
        let p = Vector3::new(
            r.random_range(-0.5..0.5) * z,
            r.random_range(-0.4..0.4) * z,
            z,
        );
        if let (Some(a), Some(b)) = (project(&Pose::identity(), &p), project(cam2, &p)) {
            out.push((p, a, b));
        }
    }
    out
}

/// Noisy matches with the given outlier fraction; returns (x1, x2, true-inlier flags).
fn matches(
    r: &mut ChaCha8Rng,
    cam2: &Pose,
    n: usize,
    outliers: f64,
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>, Vec<bool>) {
    let (mut x1, mut x2, mut truth) = (Vec::new(), Vec::new(), Vec::new());
    for (_, a, b) in scene(r, cam2, n) {
        let out = r.random::<f64>() < outliers;
        x1.push(noisy(r, a, NOISE));
        x2.push(if out {
            random_image_point(r)
        } else {
            noisy(r, b, NOISE)
        });
        truth.push(!out);
    }
    (x1, x2, truth)
}

fn same_up_to_scale(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let (a, b) = (a / a.norm(), b / b.norm());
    (a - b).norm().min((a + b).norm())
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.dot(b) / (a.norm() * b.norm()))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[test]
fn five_point_recovers_true_essential() {
    let mut r = rng(1);
    let trials = 1000;
    let mut ok = 0;
    for _ in 0..trials {
        let cam2 = second_camera(&mut r, 30.0);
        let s = scene(&mut r, &cam2, 5);
        let x1: Vec<_> = s.iter().map(|c| c.1).collect();
        let x2: Vec<_> = s.iter().map(|c| c.2).collect();
        let truth = essential_from_pose(&cam2);
        let sols = essential_five_point(&x1, &x2);
        for e in &sols {
            for (a, b) in x1.iter().zip(&x2) {
                assert!(hom(b).dot(&(e * hom(a))).abs() < 1e-8);
            }
        }
        if sols.iter().any(|e| same_up_to_scale(e, &truth) < 1e-6) {
            ok += 1;
        }
    }
    println!("five-point success {ok}/{trials}");
    assert!(ok as f64 >= 0.99 * trials as f64, "{ok}/{trials}");
}

#[test]
fn five_point_degenerate_inputs() {
    let p = Vector2::new(0.1, 0.2);
    assert!(essential_five_point(&[p; 4], &[p; 4]).is_empty());
    assert!(essential_five_point(&[p; 5], &[p; 5]).is_empty());
    assert!(essential_five_point(&[], &[]).is_empty());
    let mut r = rng(2);
    let cam2 = second_camera(&mut r, 10.0);
    let s = scene(&mut r, &cam2, 5);
    let mut x1: Vec<_> = s.iter().map(|c| c.1).collect();
    let x2: Vec<_> = s.iter().map(|c| c.2).collect();
    x1[2].x = f64::NAN;
    assert!(essential_five_point(&x1, &x2).is_empty());
}

#[test]
fn pose_from_essential_picks_true_decomposition() {
    let mut r = rng(3);
    for _ in 0..50 {
        let cam2 = second_camera(&mut r, 40.0);
        let s = scene(&mut r, &cam2, 30);
        let x1: Vec<_> = s.iter().map(|c| c.1).collect();
        let x2: Vec<_> = s.iter().map(|c| c.2).collect();
        let e = essential_from_pose(&cam2) * -3.0;
        let (pose, count) = pose_from_essential(&e, &x1, &x2).expect("pose");
        assert_eq!(count, 30);
        assert!((pose.r - cam2.r).norm() < 1e-9);
        assert!((pose.t - cam2.t.normalize()).norm() < 1e-9);
        assert!((pose.t.norm() - 1.0).abs() < 1e-12);
    }
    assert!(
        pose_from_essential(&Matrix3::zeros(), &[Vector2::zeros()], &[Vector2::zeros()]).is_none()
    );
    assert!(pose_from_essential(&Matrix3::identity(), &[], &[]).is_none());
}

#[test]
fn essential_ransac_recovers_pose() {
    for seed in 0..8 {
        let mut r = rng(10 + seed);
        let mut cam2 = second_camera(&mut r, 15.0);
        if seed >= 5 {
            // Mostly forward motion (the hardest case for the translation direction).
            let c = Vector3::new(0.2, -0.1, 1.0).normalize();
            cam2 = Pose::from_center(cam2.r, c);
        }
        let (x1, x2, truth) = matches(&mut r, &cam2, 1000, 0.3);
        let opts = RansacOptions {
            seed,
            ..Default::default()
        };
        let tv = essential_ransac(&x1, &x2, &opts).expect("model");
        let (pose, _) = pose_from_essential(
            &tv.model,
            &select(&x1, &tv.inliers),
            &select(&x2, &tv.inliers),
        )
        .expect("pose");
        let rot = rotation_angle_deg(&pose.r, &cam2.r);
        let tra = angle_deg(&pose.t, &cam2.t);
        let found = tv
            .inliers
            .iter()
            .zip(&truth)
            .filter(|(a, b)| **a && **b)
            .count();
        let false_pos = tv
            .inliers
            .iter()
            .zip(&truth)
            .filter(|(a, b)| **a && !**b)
            .count();
        let n_in = truth.iter().filter(|&&b| b).count();
        println!(
            "essential seed {seed}: rot {rot:.4}° t {tra:.4}° inliers {found}/{n_in} fp {false_pos}"
        );
        assert!(rot < 0.2, "rotation error {rot}");
        assert!(tra < 1.0, "translation error {tra}");
        assert!(found as f64 > 0.95 * n_in as f64);
        assert!((false_pos as f64) < 0.05 * (1000 - n_in) as f64);
    }
}

#[test]
fn ransac_is_deterministic_and_handles_nan() {
    let mut r = rng(20);
    let cam2 = second_camera(&mut r, 10.0);
    let (mut x1, x2, _) = matches(&mut r, &cam2, 200, 0.3);
    x1[7] = Vector2::new(f64::NAN, 0.0);
    let opts = RansacOptions::default();
    let a = essential_ransac(&x1, &x2, &opts).expect("model");
    let b = essential_ransac(&x1, &x2, &opts).expect("model");
    assert_eq!(a, b);
    assert!(!a.inliers[7]);
    assert!(a.score > 100.0);
}

#[test]
fn ransac_degenerate_inputs() {
    let opts = RansacOptions::default();
    let p = Vector2::new(0.1, -0.1);
    let nan = Vector2::new(f64::NAN, f64::NAN);
    assert!(essential_ransac(&[], &[], &opts).is_none());
    assert!(essential_ransac(&[p; 4], &[p; 4], &opts).is_none());
    assert!(essential_ransac(&[p; 50], &[p; 50], &opts).is_none());
    assert!(essential_ransac(&[nan; 50], &[nan; 50], &opts).is_none());
    assert!(essential_ransac(&[p; 5], &[p; 6], &opts).is_none());
    assert!(homography_ransac(&[p; 3], &[p; 3], &opts).is_none());
    assert!(homography_ransac(&[p; 50], &[p; 50], &opts).is_none());
    assert!(homography_ransac(&[nan; 50], &[nan; 50], &opts).is_none());
    let bad = RansacOptions {
        threshold: f64::NAN,
        ..opts
    };
    let mut r = rng(21);
    let cam2 = second_camera(&mut r, 10.0);
    let (x1, x2, _) = matches(&mut r, &cam2, 50, 0.0);
    assert!(essential_ransac(&x1, &x2, &bad).is_none());
    let pts = vec![Vector3::new(0.0, 0.0, 5.0); 50];
    assert!(pnp_ransac(&pts, &x1, &opts).is_none());
    assert!(pnp_ransac(&[], &[], &opts).is_none());
    assert!(pnp_ransac(&vec![Vector3::repeat(f64::NAN); 50], &x1, &opts).is_none());
}

/// Points on the plane `nᵀX = d` (camera 1 frame) seen by both cameras, with `relief` of
/// uniform off-plane displacement.
fn plane_matches(
    r: &mut ChaCha8Rng,
    cam2: &Pose,
    n: &Vector3<f64>,
    d: f64,
    relief: f64,
    count: usize,
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
    let (mut x1, mut x2) = (Vec::new(), Vec::new());
    while x1.len() < count {
        let ray = hom(&random_image_point(r));
        let depth = d / n.dot(&ray);
        let p = ray * depth + n * r.random_range(-relief..=relief);
        if let (true, Some(a), Some(b)) = (
            depth > 0.0,
            project(&Pose::identity(), &p),
            project(cam2, &p),
        ) {
            x1.push(noisy(r, a, NOISE));
            x2.push(if r.random::<f64>() < 0.3 {
                random_image_point(r)
            } else {
                noisy(r, b, NOISE)
            });
        }
    }
    (x1, x2)
}

#[test]
fn adaptive_iterations_and_error_measures() {
    // ln(0.001) / ln(1 − 0.7⁵) = 37.5 → 38 samples.
    assert_eq!(required_iterations(0.7, 5, 0.999, 1000), 38);
    assert_eq!(required_iterations(1.0, 5, 0.999, 1000), 1);
    assert_eq!(required_iterations(0.0, 5, 0.999, 1000), 1000);
    assert_eq!(required_iterations(0.05, 5, 0.999, 1000), 1000);
    // Sideways baseline: epipolar lines are horizontal; the optimal correction moves both
    // points vertically by half the offset.
    let e = essential_from_pose(&Pose {
        r: Matrix3::identity(),
        t: Vector3::x(),
    });
    let d = sampson_error_sq(&e, &Vector2::new(0.0, 0.0), &Vector2::new(0.3, 0.01));
    assert!((d - 2.0 * 0.005f64.powi(2)).abs() < 1e-15);
    let h = Matrix3::identity();
    let d =
        homography_transfer_error_sq(&h, &h, &Vector2::new(0.1, 0.1), &Vector2::new(0.13, 0.14));
    assert!((d - 0.0025).abs() < 1e-15);
}

#[test]
fn homography_planar_scene() {
    let mut r = rng(30);
    let n = Vector3::new(0.1, -0.5, -1.0).normalize();
    let n = -n;
    let d = 10.0;
    let cam2 = Pose::from_center(rotation(&mut r, 10.0), Vector3::new(1.5, 0.3, 0.5));
    let (x1, x2) = plane_matches(&mut r, &cam2, &n, d, 0.0, 500);
    let tv = homography_ransac(&x1, &x2, &RansacOptions::default()).expect("model");
    let truth = cam2.r + cam2.t * n.transpose() / d;
    let err = same_up_to_scale(&tv.model, &truth);
    println!(
        "homography planar: |H − H_true| {err:.2e}, inliers {}",
        tv.inliers.iter().filter(|&&b| b).count()
    );
    assert!(err < 5e-3);
    let sols = decompose_homography(&tv.model);
    assert_eq!(sols.len(), 4);
    let best = sols
        .iter()
        .map(|(p, nn)| {
            (
                rotation_angle_deg(&p.r, &cam2.r),
                (p.t - cam2.t / d).norm() / (cam2.t.norm() / d),
                angle_deg(nn, &n),
            )
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .expect("solutions");
    println!(
        "homography planar decomposition: rot {:.3}° t rel {:.4} normal {:.3}°",
        best.0, best.1, best.2
    );
    assert!(best.0 < 0.3 && best.1 < 0.03 && best.2 < 2.0);
    let (pose, _, count) = pose_from_homography(
        &tv.model,
        &select(&x1, &tv.inliers),
        &select(&x2, &tv.inliers),
    )
    .expect("pose");
    assert!(count as f64 > 0.99 * tv.inliers.iter().filter(|&&b| b).count() as f64);
    assert!(
        sols.iter()
            .any(|(p, _)| rotation_angle_deg(&p.r, &pose.r) < 1e-9)
    );
}

#[test]
fn homography_decomposition_is_exact_and_tie_break_uses_relief() {
    let mut r = rng(31);
    for _ in 0..20 {
        let n = (Vector3::new(0.0, 0.0, -1.0) + unit(&mut r) * 0.3).normalize();
        let d = r.random_range(5.0..20.0);
        let cam2 = Pose::from_center(rotation(&mut r, 20.0), unit(&mut r) * 2.0);
        let h = (cam2.r - cam2.t * n.transpose() / d) * -2.0;
        let found = decompose_homography(&h).iter().any(|(p, nn)| {
            (p.r - cam2.r).norm() < 1e-9
                && (p.t - cam2.t / d).norm() < 1e-9
                && (nn + n).norm() < 1e-9
        });
        assert!(found);
    }
    let n = Vector3::new(0.2, -0.3, 1.0).normalize();
    let cam2 = Pose::from_center(rotation(&mut r, 10.0), Vector3::new(1.0, 0.2, 0.1));
    let (x1, x2) = plane_matches(&mut r, &cam2, &n, 8.0, 0.3, 800);
    let opts = RansacOptions {
        threshold: 0.006,
        ..Default::default()
    };
    let tv = homography_ransac(&x1, &x2, &opts).expect("model");
    let (pose, normal, _) = pose_from_homography(
        &tv.model,
        &select(&x1, &tv.inliers),
        &select(&x2, &tv.inliers),
    )
    .expect("pose");
    let rot = rotation_angle_deg(&pose.r, &cam2.r);
    println!(
        "near-planar choice: rot {rot:.3}° normal {:.3}°",
        angle_deg(&normal, &n)
    );
    assert!(rot < 0.5);
    assert!(angle_deg(&normal, &n) < 5.0);
}

#[test]
fn homography_pure_rotation() {
    let mut r = rng(32);
    let cam2 = Pose {
        r: rotation(&mut r, 15.0),
        t: Vector3::zeros(),
    };
    let s = scene(&mut r, &cam2, 600);
    let x1: Vec<_> = s.iter().map(|c| noisy(&mut r, c.1, NOISE)).collect();
    let x2: Vec<_> = s
        .iter()
        .map(|c| {
            if r.random::<f64>() < 0.3 {
                random_image_point(&mut r)
            } else {
                noisy(&mut r, c.2, NOISE)
            }
        })
        .collect();
    let tv = homography_ransac(&x1, &x2, &RansacOptions::default()).expect("model");
    let (pose, _, _) = pose_from_homography(
        &tv.model,
        &select(&x1, &tv.inliers),
        &select(&x2, &tv.inliers),
    )
    .expect("pose");
    let rot = rotation_angle_deg(&pose.r, &cam2.r);
    let direct = rotation_from_bearings(&select(&x1, &tv.inliers), &select(&x2, &tv.inliers))
        .expect("rotation");
    let rot_direct = rotation_angle_deg(&direct, &cam2.r);
    println!(
        "pure rotation: decomposition rot {rot:.4}° |t| {:.2e}, from bearings {rot_direct:.4}°",
        pose.t.norm()
    );
    assert!(rot < 0.2);
    assert!(rot_direct < 0.02);
    let p = [Vector2::new(0.1, 0.2); 5];
    assert!(rotation_from_bearings(&p, &p).is_none());
    assert!(rotation_from_bearings(&p[..1], &p[..1]).is_none());
    assert!(pose.t.norm() < 0.01);
    let exact = decompose_homography(&(cam2.r * 3.0));
    assert_eq!(exact.len(), 1);
    assert!(rotation_angle_deg(&exact[0].0.r, &cam2.r) < 1e-6 && exact[0].0.t.norm() < 1e-12);
}

#[test]
fn homography_dlt_degenerate() {
    let p: Vec<_> = (0..6)
        .map(|i| Vector2::new(i as f64 * 0.1, i as f64 * 0.05))
        .collect();
    assert!(homography_dlt(&p, &p).is_none());
    assert!(homography_dlt(&p[..3], &p[..3]).is_none());
    let q = [
        Vector2::new(0.0, 0.0),
        Vector2::new(1.0, 0.0),
        Vector2::new(0.0, 1.0),
        Vector2::new(1.0, f64::NAN),
    ];
    assert!(homography_dlt(&q, &q).is_none());
    let sq = [
        Vector2::new(0.0, 0.0),
        Vector2::new(1.0, 0.0),
        Vector2::new(0.0, 1.0),
        Vector2::new(1.0, 1.0),
    ];
    let h = homography_dlt(&sq, &sq).expect("identity");
    assert!(same_up_to_scale(&h, &Matrix3::identity()) < 1e-12);
    assert!(decompose_homography(&Matrix3::zeros()).is_empty());
    assert!(decompose_homography(&Matrix3::repeat(f64::NAN)).is_empty());
}

#[test]
fn triangulation_accuracy() {
    let mut r = rng(40);
    let mut worst_exact = 0.0f64;
    let mut noisy_err = Vec::new();
    for _ in 0..200 {
        let p = unit(&mut r) * 0.5 + Vector3::new(3.0, -2.0, 100.0);
        let poses: Vec<Pose> = (0..3)
            .map(|_| {
                let c = Vector3::new(3.0, -2.0, 90.0) + unit(&mut r) * 2.0;
                let z = (p - c).normalize();
                let x = z.cross(&Vector3::y()).normalize();
                Pose::from_center(
                    Matrix3::from_rows(&[x.transpose(), z.cross(&x).transpose(), z.transpose()]),
                    c,
                )
            })
            .collect();
        let x: Vec<_> = poses
            .iter()
            .map(|q| project(q, &p).expect("visible"))
            .collect();
        let est = triangulate(&poses, &x).expect("point");
        worst_exact = worst_exact.max((est - p).norm());
        let xn: Vec<_> = x.iter().map(|v| noisy(&mut r, *v, NOISE)).collect();
        if let Some(est) = triangulate(&poses, &xn) {
            noisy_err.push((est - p).norm());
        }
    }
    noisy_err.sort_by(f64::total_cmp);
    let median = noisy_err[noisy_err.len() / 2];
    println!(
        "triangulation: exact worst {worst_exact:.2e} m, noisy median {median:.4} m at 10 m depth, 2–4 m baseline"
    );
    assert!(worst_exact < 1e-8);
    assert!(noisy_err.len() > 190);
    assert!(median < 0.05, "depth error should be about D²σ/B ≈ 0.03 m");
}

#[test]
fn triangulation_degenerate_and_angle() {
    let a = Pose::identity();
    let b = Pose::from_center(Matrix3::identity(), Vector3::new(1.0, 0.0, 0.0));
    let p = Vector3::new(0.5, 0.2, 4.0);
    let x = [project(&a, &p).expect("a"), project(&b, &p).expect("b")];
    let est = triangulate(&[a, b], &x).expect("point");
    assert!((est - p).norm() < 1e-10);
    assert!(triangulate(&[a, a], &[x[0], x[0]]).is_none());
    assert!(triangulate(&[a], &x[..1]).is_none());
    assert!(triangulate(&[a, b], &[x[0], Vector2::new(f64::NAN, 0.0)]).is_none());
    let behind = Vector3::new(0.5, 0.2, -4.0);
    let xb = [
        Vector2::new(behind.x / behind.z, behind.y / behind.z),
        Vector2::new((behind.x - 1.0) / behind.z, behind.y / behind.z),
    ];
    assert!(triangulate(&[a, b], &xb).is_none());
    let centres = [
        Vector3::new(-1.0, 0.0, 0.0),
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.0, 0.0, 0.5),
    ];
    let ang = triangulation_angle_deg(&centres, &Vector3::new(0.0, 0.0, 1.0));
    assert!((ang - 90.0).abs() < 1e-9);
    assert_eq!(triangulation_angle_deg(&centres[..1], &Vector3::z()), 0.0);
}

fn pnp_scene(
    r: &mut ChaCha8Rng,
    n: usize,
    outliers: f64,
) -> (Pose, Vec<Vector3<f64>>, Vec<Vector2<f64>>, f64) {
    let cam = Pose::from_center(
        rotation(r, 180.0),
        Vector3::new(r.random_range(-50.0..50.0), 0.0, 30.0),
    );
    let cam_to_world = cam.inverse();
    let (mut pts, mut x) = (Vec::new(), Vec::new());
    let mut depth = 0.0;
    while pts.len() < n {
        let z = r.random_range(20.0..60.0);
        let pc = Vector3::new(
            r.random_range(-0.55..0.55) * z,
            r.random_range(-0.42..0.42) * z,
            z,
        );
        depth += z;
        pts.push(cam_to_world.apply(&pc));
        x.push(if r.random::<f64>() < outliers {
            random_image_point(r)
        } else {
            noisy(r, Vector2::new(pc.x / z, pc.y / z), NOISE)
        });
    }
    (cam, pts, x, depth / n as f64)
}

#[test]
fn p3p_exact_solution_among_candidates() {
    let mut r = rng(50);
    let mut ok = 0;
    for _ in 0..500 {
        let (cam, pts, _, _) = pnp_scene(&mut r, 3, 0.0);
        let f: [Vector3<f64>; 3] = std::array::from_fn(|i| cam.apply(&pts[i]).normalize());
        let w: [Vector3<f64>; 3] = std::array::from_fn(|i| pts[i]);
        if p3p(&f, &w).iter().any(|p| {
            rotation_angle_deg(&p.r, &cam.r) < 1e-5
                && (p.t - cam.t).norm() < 1e-6 * (1.0 + cam.t.norm())
        }) {
            ok += 1;
        }
    }
    println!("p3p exact {ok}/500");
    assert!(ok >= 495);
}

#[test]
fn pnp_ransac_recovers_pose() {
    for seed in 0..5 {
        let mut r = rng(60 + seed);
        let (cam, pts, x, depth) = pnp_scene(&mut r, 500, 0.4);
        let opts = RansacOptions {
            seed,
            ..Default::default()
        };
        let (pose, inl) = pnp_ransac(&pts, &x, &opts).expect("pose");
        let rot = rotation_angle_deg(&pose.r, &cam.r);
        let rel = (pose.center() - cam.center()).norm() / depth;
        println!(
            "pnp seed {seed}: rot {rot:.4}° centre err {:.4} % of depth, inliers {}",
            rel * 100.0,
            inl.iter().filter(|&&b| b).count()
        );
        assert!(rot < 0.2);
        assert!(rel < 0.005);
        assert!(inl.iter().filter(|&&b| b).count() > 250);
    }
}

#[test]
fn refine_pose_converges_and_resists_outliers() {
    let mut r = rng(70);
    let (cam, pts, mut x, _) = pnp_scene(&mut r, 100, 0.0);
    for (p, q) in pts.iter().zip(x.iter_mut()) {
        *q = project(&cam, p).expect("visible");
    }
    for q in x.iter_mut().take(5) {
        *q += Vector2::new(0.05, -0.03);
    }
    let start = cam.retract(
        &Vector3::new(0.01, -0.02, 0.015),
        &Vector3::new(0.3, -0.2, 0.4),
    );
    let refined = refine_pose(&start, &pts, &x, &[true; 100]);
    let rot = rotation_angle_deg(&refined.r, &cam.r);
    let tr = (refined.t - cam.t).norm();
    println!("refine with 5 % gross outliers: rot {rot:.2e}° t {tr:.2e}");
    assert!(rot < 1e-3 && tr < 1e-3);
    assert_eq!(refine_pose(&start, &pts, &x, &[false; 100]), start);
}
