use super::super::pose::{Radial, exp_so3, rotation_angle_deg};
use super::*;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const ORBIT_RADIUS: f64 = 10.0;
/// Largest distance between two camera centres of the orbit.
const EXTENT: f64 = 2.0 * ORBIT_RADIUS;

struct Scene {
    poses: Vec<Pose>,
    points: Vec<Vector3<f64>>,
    intr: Intrinsics,
    obs: Vec<Observation>,
    outlier: Vec<bool>,
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u: f64 = rng.random::<f64>().max(1e-300);
    let v: f64 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(gauss(rng), gauss(rng), gauss(rng)).normalize()
}

/// World-to-camera rotation of a camera at `c` looking at the origin, world z up.
fn look_at(c: &Vector3<f64>) -> Matrix3<f64> {
    let z = (-c).normalize();
    let x = z.cross(&Vector3::z()).normalize();
    let y = z.cross(&x);
    Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()])
}

/// `n_cams` cameras on a circle around `n_points` points in a cube of half-width 3; each
/// point seen by `per_point` random cameras (all when `None`), noise `sigma` px per
/// coordinate, a fraction `outliers` of the observations moved 20 px.
fn scene(
    n_cams: usize,
    n_points: usize,
    per_point: Option<usize>,
    sigma: f64,
    outliers: f64,
    seed: u64,
) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let intr = Intrinsics::pinhole(800.0, 640.0, 480.0);
    let poses: Vec<Pose> = (0..n_cams)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n_cams as f64;
            let c = Vector3::new(ORBIT_RADIUS * a.cos(), ORBIT_RADIUS * a.sin(), 3.0);
            Pose::from_center(look_at(&c), c)
        })
        .collect();
    let points: Vec<Vector3<f64>> = (0..n_points)
        .map(|_| Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0)))
        .collect();
    let mut obs = Vec::new();
    let mut outlier = Vec::new();
    for (p, x) in points.iter().enumerate() {
        let mut cams: Vec<usize> = (0..n_cams).collect();
        if let Some(k) = per_point {
            for i in 0..k {
                let j = rng.random_range(i..n_cams);
                cams.swap(i, j);
            }
            cams.truncate(k);
        }
        for c in cams {
            let mut uv = intr.project(&poses[c].apply(x)).expect("in front");
            uv += Vector2::new(gauss(&mut rng), gauss(&mut rng)) * sigma;
            let bad = rng.random::<f64>() < outliers;
            if bad {
                let a = rng.random_range(0.0..std::f64::consts::TAU);
                uv += Vector2::new(a.cos(), a.sin()) * 20.0;
            }
            obs.push(Observation {
                camera: c,
                point: p,
                uv,
            });
            outlier.push(bad);
        }
    }
    Scene {
        poses,
        points,
        intr,
        obs,
        outlier,
    }
}

/// Rotates every camera but the first by 1° and moves its centre and every point by 2 % of
/// the scene extent.
fn perturb(s: &Scene, seed: u64) -> (Vec<Pose>, Vec<Vector3<f64>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut poses = s.poses.clone();
    for p in poses.iter_mut().skip(1) {
        let r = exp_so3(&(unit(&mut rng) * 1f64.to_radians())) * p.r;
        *p = Pose::from_center(r, p.center() + unit(&mut rng) * 0.02 * EXTENT);
    }
    let points = s
        .points
        .iter()
        .map(|x| x + unit(&mut rng) * 0.02 * EXTENT)
        .collect();
    (poses, points)
}

/// Similarity (scale, rotation, translation) taking `src` onto `dst` in least squares.
fn umeyama(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> (f64, Matrix3<f64>, Vector3<f64>) {
    let n = src.len() as f64;
    let ms = src.iter().sum::<Vector3<f64>>() / n;
    let md = dst.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    let mut var = 0.0;
    for (s, d) in src.iter().zip(dst) {
        cov += (d - md) * (s - ms).transpose();
        var += (s - ms).norm_squared();
    }
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v"));
    let mut sign = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        sign[(2, 2)] = -1.0;
    }
    let r = u * sign * vt;
    let scale = (Matrix3::from_diagonal(&svd.singular_values) * sign).trace() / var;
    (scale, r, md - scale * r * ms)
}

/// Largest camera-centre error (after similarity alignment) and rotation error in degrees.
fn pose_errors(est: &[Pose], truth: &[Pose]) -> (f64, f64) {
    let ce: Vec<_> = est.iter().map(Pose::center).collect();
    let ct: Vec<_> = truth.iter().map(Pose::center).collect();
    let (s, r, t) = umeyama(&ce, &ct);
    let centre = ce
        .iter()
        .zip(&ct)
        .map(|(e, g)| (s * r * e + t - g).norm())
        .fold(0.0, f64::max);
    let rot = est
        .iter()
        .zip(truth)
        .map(|(e, g)| rotation_angle_deg(&(e.r * r.transpose()), &g.r))
        .fold(0.0, f64::max);
    (centre, rot)
}

fn inlier_rmse(s: &Scene, poses: &[Pose], points: &[Vector3<f64>], intr: &Intrinsics) -> f64 {
    let r = residuals_px(poses, points, intr, &s.obs);
    let inl: Vec<f64> = r
        .iter()
        .zip(&s.outlier)
        .filter(|(_, o)| !**o)
        .map(|(r, _)| *r)
        .collect();
    (inl.iter().map(|x| x * x).sum::<f64>() / inl.len() as f64).sqrt()
}

#[test]
fn recovers_orbit_with_noise_and_outliers() {
    let s = scene(16, 2000, Some(12), 0.5, 0.05, 1);
    let (mut poses, mut points) = perturb(&s, 2);
    let mut intr = s.intr;
    let rep = bundle_adjust(
        &mut poses,
        &mut points,
        &mut intr,
        &s.obs,
        &BundleOptions::default(),
    )
    .expect("ok");
    let rmse = inlier_rmse(&s, &poses, &points, &intr);
    let (centre, rot) = pose_errors(&poses, &s.poses);
    eprintln!(
        "{rep:?} inlier rmse {rmse:.4} px, centre {:.5} of extent, rot {rot:.4} deg",
        centre / EXTENT
    );
    let floor = inlier_rmse(&s, &s.poses, &s.points, &s.intr);
    assert!(rep.converged && rep.initial_rmse_px > 10.0);
    assert!(
        rmse < 0.7 && rmse < floor,
        "inlier rmse {rmse}, at the truth {floor}"
    );
    assert!(centre < 0.005 * EXTENT, "centre error {centre}");
    assert!(rot < 0.1, "rotation error {rot}");
}

#[test]
fn refines_focal() {
    let s = scene(16, 2000, Some(12), 0.5, 0.05, 3);
    let (mut poses, mut points) = perturb(&s, 4);
    let mut intr = Intrinsics {
        f: s.intr.f * 1.1,
        ..s.intr
    };
    let opts = BundleOptions {
        refine_focal: true,
        ..BundleOptions::default()
    };
    let rep = bundle_adjust(&mut poses, &mut points, &mut intr, &s.obs, &opts).expect("ok");
    let (centre, rot) = pose_errors(&poses, &s.poses);
    let rmse = inlier_rmse(&s, &poses, &points, &intr);
    eprintln!(
        "{rep:?} f {:.3} rmse {rmse:.4} centre {:.5} rot {rot:.4}",
        intr.f,
        centre / EXTENT
    );
    assert!((intr.f / s.intr.f - 1.0).abs() < 0.01, "focal {}", intr.f);
    assert!(rmse < 0.7 && centre < 0.005 * EXTENT && rot < 0.1);
}

/// The scene seen through a lens with distortion `radial` (each observation keeps its noise and
/// outlier offset).
fn distorted(s: &Scene, radial: Radial) -> Scene {
    let lens = Intrinsics { radial, ..s.intr };
    let obs = s
        .obs
        .iter()
        .map(|o| {
            let xc = s.poses[o.camera].apply(&s.points[o.point]);
            let offset = o.uv - s.intr.project(&xc).expect("in front");
            Observation {
                uv: lens.project(&xc).expect("in front") + offset,
                ..*o
            }
        })
        .collect();
    Scene {
        poses: s.poses.clone(),
        points: s.points.clone(),
        intr: lens,
        obs,
        outlier: s.outlier.clone(),
    }
}

#[test]
fn refines_focal_and_distortion() {
    let truth = Radial {
        k1: -0.12,
        k2: 0.05,
    };
    let s = distorted(&scene(16, 2000, Some(12), 0.5, 0.05, 3), truth);
    let (mut poses, mut points) = perturb(&s, 4);
    let mut intr = Intrinsics::pinhole(s.intr.f * 1.05, s.intr.cx, s.intr.cy);
    let opts = BundleOptions {
        refine_focal: true,
        refine_distortion: true,
        ..BundleOptions::default()
    };
    let rep = bundle_adjust(&mut poses, &mut points, &mut intr, &s.obs, &opts).expect("ok");
    let (centre, rot) = pose_errors(&poses, &s.poses);
    let rmse = inlier_rmse(&s, &poses, &points, &intr);
    // The lens as the pixels see it: the displacement at each radius the points are seen at.
    let shift = |i: &Intrinsics, r: f64| i.f * r * (i.radial.factor(r * r) - 1.0);
    let worst = (1..=10)
        .map(|k| 0.04 * f64::from(k))
        .map(|r| (shift(&intr, r) - shift(&s.intr, r)).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "{rep:?} f {:.2} {:?} rmse {rmse:.4} centre {:.5} rot {rot:.4} lens within {worst:.3} px",
        intr.f,
        intr.radial,
        centre / EXTENT
    );
    assert!((intr.f / s.intr.f - 1.0).abs() < 0.01, "focal {}", intr.f);
    assert!(
        (intr.radial.k1 - truth.k1).abs() < 0.02,
        "{:?}",
        intr.radial
    );
    assert!(worst < 0.2, "distortion off by {worst} px");
    assert!(rmse < 0.7 && centre < 0.005 * EXTENT && rot < 0.1);
    // Without the distortion in the model the same data fit worse (the points are seen within
    // r = 0.4, where the focal length absorbs most of the lens: 0.84 px against 0.66 px).
    let (mut poses, mut points) = perturb(&s, 4);
    let mut pinhole = Intrinsics::pinhole(s.intr.f * 1.05, s.intr.cx, s.intr.cy);
    let opts = BundleOptions {
        refine_distortion: false,
        ..opts
    };
    bundle_adjust(&mut poses, &mut points, &mut pinhole, &s.obs, &opts).expect("ok");
    let rmse_pinhole = inlier_rmse(&s, &poses, &points, &pinhole);
    eprintln!("pinhole model: rmse {rmse_pinhole:.4}");
    assert!(rmse_pinhole > 1.2 * rmse, "{rmse_pinhole} against {rmse}");
}

#[test]
fn huber_and_two_fixed_cameras() {
    let s = scene(16, 2000, Some(12), 0.5, 0.05, 5);
    let (mut poses, mut points) = perturb(&s, 6);
    poses[8] = s.poses[8];
    let mut intr = s.intr;
    let opts = BundleOptions {
        loss: RobustLoss::Huber,
        fixed_cameras: vec![0, 8],
        ..BundleOptions::default()
    };
    let rep = bundle_adjust(&mut poses, &mut points, &mut intr, &s.obs, &opts).expect("ok");
    let (centre, rot) = pose_errors(&poses, &s.poses);
    let rmse = inlier_rmse(&s, &poses, &points, &intr);
    eprintln!(
        "huber {rep:?} rmse {rmse:.4} centre {:.5} rot {rot:.4}",
        centre / EXTENT
    );
    assert_eq!((poses[0], poses[8]), (s.poses[0], s.poses[8]));
    assert!(rmse < 0.75 && centre < 0.01 * EXTENT && rot < 0.2);
}

#[test]
fn single_fixed_camera_keeps_scale() {
    let s = scene(16, 500, None, 0.5, 0.0, 7);
    let (mut poses, mut points) = perturb(&s, 8);
    let dist = |p: &[Pose], i: usize| (p[i].center() - p[0].center()).norm();
    let far = (1..16)
        .max_by(|&a, &b| dist(&poses, a).total_cmp(&dist(&poses, b)))
        .expect("cameras");
    let before = dist(&poses, far);
    let mut intr = s.intr;
    let opts = BundleOptions {
        loss: RobustLoss::Squared,
        ..BundleOptions::default()
    };
    let rep = bundle_adjust(&mut poses, &mut points, &mut intr, &s.obs, &opts).expect("ok");
    let drift = dist(&poses, far) / before - 1.0;
    eprintln!("scale {rep:?} drift {drift:.2e}");
    assert!(rep.converged);
    assert_eq!(poses[0], s.poses[0]);
    assert!(drift.abs() < 1e-3);
}

#[test]
fn independent_of_observation_order() {
    let s = scene(16, 300, Some(6), 0.5, 0.05, 9);
    let (poses0, points0) = perturb(&s, 10);
    let opts = BundleOptions {
        refine_focal: true,
        ..BundleOptions::default()
    };
    let run = |obs: &[Observation]| {
        let (mut poses, mut points, mut intr) = (poses0.clone(), points0.clone(), s.intr);
        bundle_adjust(&mut poses, &mut points, &mut intr, obs, &opts).expect("ok");
        (poses, points, intr)
    };
    let (pa, xa, ia) = run(&s.obs);
    let mut shuffled = s.obs.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for i in (1..shuffled.len()).rev() {
        shuffled.swap(i, rng.random_range(0..=i));
    }
    let (pb, xb, ib) = run(&shuffled);
    assert!((ia.f - ib.f).abs() < 1e-6);
    for (a, b) in pa.iter().zip(&pb) {
        assert!((a.r - b.r).norm() < 1e-8 && (a.t - b.t).norm() < 1e-7);
    }
    assert!(xa.iter().zip(&xb).all(|(a, b)| (a - b).norm() < 1e-7));
}

#[test]
fn skips_points_behind_or_seen_once() {
    let mut s = scene(8, 200, None, 0.0, 0.0, 12);
    // A point behind camera 0 but in front of cameras 3 and 5, and a point seen only once.
    let behind = s.poses[0].center() * 1.5;
    let single = Vector3::new(0.5, 0.5, 0.5);
    s.points.extend([behind, single]);
    for (c, p) in [(0, 200), (3, 200), (5, 200), (2, 201)] {
        let xc = s.poses[c].apply(&s.points[p]);
        let uv = if xc.z > 0.0 {
            s.intr.project(&xc).expect("front")
        } else {
            Vector2::new(100.0, 100.0)
        };
        s.obs.push(Observation {
            camera: c,
            point: p,
            uv,
        });
    }
    let (mut poses, mut points) = perturb(&s, 13);
    points[201] = single + Vector3::new(0.1, 0.0, 0.0);
    let moved_single = points[201];
    let mut intr = s.intr;
    let rep = bundle_adjust(
        &mut poses,
        &mut points,
        &mut intr,
        &s.obs,
        &BundleOptions::default(),
    )
    .expect("ok");
    let r = residuals_px(&poses, &points, &intr, &s.obs);
    assert_eq!(rep.observations_used, s.obs.len() - 2);
    assert_eq!(points[201], moved_single);
    assert!(r[r.len() - 4].is_infinite() && r[r.len() - 1] > 1.0);
    let max = r[..r.len() - 1]
        .iter()
        .filter(|v| v.is_finite())
        .fold(0.0, |a: f64, v| a.max(*v));
    assert!(max < 1e-3, "largest residual {max}");
}

#[test]
fn degenerate_input_is_an_error() {
    let s = scene(4, 20, None, 0.0, 0.0, 14);
    let opts = BundleOptions::default();
    let run = |poses: &[Pose],
               points: &[Vector3<f64>],
               intr: Intrinsics,
               obs: &[Observation],
               opts: &BundleOptions| {
        let (mut poses, mut points, mut i) = (poses.to_vec(), points.to_vec(), intr);
        bundle_adjust(&mut poses, &mut points, &mut i, obs, opts)
    };
    let (p, x, k, o) = (&s.poses, &s.points, s.intr, &s.obs);
    assert_eq!(run(p, x, k, &[], &opts), Err(BundleError::NoObservations));
    let mut bad = o.clone();
    bad[3].camera = 4;
    assert_eq!(
        run(p, x, k, &bad, &opts),
        Err(BundleError::ObservationOutOfRange(3))
    );
    bad[3] = Observation { point: 20, ..o[3] };
    assert_eq!(
        run(p, x, k, &bad, &opts),
        Err(BundleError::ObservationOutOfRange(3))
    );
    bad[3] = Observation {
        uv: Vector2::new(f64::NAN, 0.0),
        ..o[3]
    };
    assert_eq!(
        run(p, x, k, &bad, &opts),
        Err(BundleError::NonFiniteObservation(3))
    );
    let mut xn = x.clone();
    xn[5].y = f64::INFINITY;
    assert_eq!(
        run(p, &xn, k, o, &opts),
        Err(BundleError::NonFinitePoint(5))
    );
    let mut pn = p.clone();
    pn[2].r[(0, 0)] = 2.0;
    assert_eq!(run(&pn, x, k, o, &opts), Err(BundleError::InvalidPose(2)));
    assert_eq!(
        run(p, x, Intrinsics { f: 0.0, ..k }, o, &opts),
        Err(BundleError::InvalidIntrinsics)
    );
    let no_fix = BundleOptions {
        fixed_cameras: vec![],
        ..BundleOptions::default()
    };
    assert_eq!(run(p, x, k, o, &no_fix), Err(BundleError::NoFixedCamera));
    let far_fix = BundleOptions {
        fixed_cameras: vec![0, 9],
        ..BundleOptions::default()
    };
    assert_eq!(
        run(p, x, k, o, &far_fix),
        Err(BundleError::FixedCameraOutOfRange(9))
    );
    let nan_loss = BundleOptions {
        loss_px: f64::NAN,
        ..BundleOptions::default()
    };
    assert!(matches!(
        run(p, x, k, o, &nan_loss),
        Err(BundleError::InvalidOptions(_))
    ));
    let one_cam: Vec<_> = o.iter().filter(|ob| ob.camera == 1).copied().collect();
    assert_eq!(
        run(p, x, k, &one_cam, &opts),
        Err(BundleError::Underconstrained)
    );
    let flipped: Vec<Pose> = p.iter().map(|q| Pose { r: q.r, t: -q.t }).collect();
    assert_eq!(
        run(&flipped, x, k, o, &opts),
        Err(BundleError::Underconstrained)
    );
    let same = vec![Vector3::new(0.0, 0.0, 0.0); 20];
    let mut coincident = p.clone();
    coincident.iter_mut().for_each(|q| *q = p[0]);
    assert!(run(&coincident, &same, k, o, &opts).is_ok());
}

#[test]
#[ignore = "timing; run with --ignored --nocapture in release"]
fn timing() {
    for (cams, pts, per_point) in [(16, 5000, 8), (100, 20000, 5)] {
        let s = scene(cams, pts, Some(per_point), 0.5, 0.05, 15);
        let (mut poses, mut points) = perturb(&s, 16);
        let mut intr = s.intr;
        let opts = BundleOptions {
            max_iterations: 20,
            function_tolerance: 0.0,
            ..BundleOptions::default()
        };
        let t0 = std::time::Instant::now();
        let rep = bundle_adjust(&mut poses, &mut points, &mut intr, &s.obs, &opts).expect("ok");
        let secs = t0.elapsed().as_secs_f64();
        eprintln!(
            "{cams} cameras, {pts} points, {} obs: {rep:?} in {secs:.3} s",
            s.obs.len()
        );
    }
}
