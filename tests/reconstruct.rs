//! The classical engine on synthetic clips with exact ground truth: poses, focal length and
//! dense points after a similarity alignment, and the bad-input behaviour.
#![cfg(not(target_arch = "wasm32"))]

use nalgebra::Vector3;
use uavloc::camera::Camera;
use uavloc::metrics::median;
use uavloc::reconstruct::accuracy::{PoseAccuracy, pose_accuracy};
use uavloc::reconstruct::{ClassicalEngine, Clip, Pose, ReconstructError, Reconstruction};
use uavloc::synth::{self, SynthConfig, Synthesized, Trajectory, render};

/// A 16-frame 640×480 clip (the size) without the gallery.
fn clip_of(seed: u64, trajectory: Trajectory, hfov_deg: f64) -> (Synthesized, Clip) {
    let cfg = SynthConfig {
        seed,
        trajectory,
        hfov_deg,
        distractors: 0,
        xyz: false,
        ..SynthConfig::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let s = synth::generate(&cfg, dir.path()).unwrap();
    let frames = s
        .scene
        .frames
        .iter()
        .map(|f| image::open(dir.path().join(&f.image)).unwrap().to_rgb8())
        .collect();
    let names = s.scene.frames.iter().map(|f| f.image.clone()).collect();
    (
        s,
        Clip {
            frames,
            names,
            hfov_deg: Some(hfov_deg),
            distortion: None,
        },
    )
}

/// Camera-to-world pose of a synthetic camera (OpenCV axes).
fn truth(c: &Camera) -> Pose {
    let v = |a: [f64; 3]| Vector3::from(a);
    Pose::camera_to_world([v(c.right), v(c.down), v(c.forward)], v(c.center))
}

fn run(clip: &Clip) -> Result<Reconstruction, ReconstructError> {
    ClassicalEngine::default().run(clip, &mut |_, _| true)
}

fn accuracy(s: &Synthesized, r: &Reconstruction) -> PoseAccuracy {
    let est: Vec<_> = r.frames.iter().map(|f| f.camera_to_world).collect();
    let gt: Vec<_> = s.cameras.iter().map(truth).collect();
    pose_accuracy(&est, &gt).expect("at least 3 registered frames")
}

/// Median distance of the aligned dense points to the true surface (along the true camera's
/// ray through each point), and the extent of the surface they cover (robust diagonal).
fn surface_error(s: &Synthesized, r: &Reconstruction, acc: &PoseAccuracy) -> (f64, f64) {
    let pyr = render::MaxPyramid::new(&s.world);
    let mut err = Vec::new();
    let mut hits = Vec::new();
    for p in r.points.iter().step_by(7) {
        let q = acc.sim3.apply(&p.xyz);
        let c = Vector3::from(s.cameras[p.frame].center);
        let d = q - c;
        let hit = render::trace(&s.world, &pyr, c.into(), d.into())
            .map(|h| Vector3::from(h.point))
            .or_else(|| (d.z < 0.0).then(|| c + d * (-c.z / d.z)));
        if let Some(h) = hit {
            err.push((q - h).norm());
            hits.push(h);
        }
    }
    let mut extent = 0.0;
    for k in 0..3 {
        let mut v: Vec<f64> = hits.iter().map(|h| h[k]).collect();
        v.sort_by(f64::total_cmp);
        let (lo, hi) = (v[v.len() / 50], v[v.len() - 1 - v.len() / 50]);
        extent += (hi - lo) * (hi - lo);
    }
    (median(&mut err), f64::sqrt(extent))
}

fn check_scene(seed: u64, trajectory: Trajectory) {
    let (s, clip) = clip_of(seed, trajectory, 60.0);
    let t = web_time::Instant::now();
    let r = run(&clip).unwrap();
    let acc = accuracy(&s, &r);
    let (surf, extent) = surface_error(&s, &r, &acc);
    println!(
        "seed {seed} {trajectory:?}: {:.1} s, {}/{} registered, rotation median {:.3}°, centre median {:.3} % of {:.0} m, {} dense points, surface median {:.2} m of {:.0} m, warnings {:?}, timings {:?}",
        t.elapsed().as_secs_f64(),
        acc.registered,
        acc.frames,
        acc.rotation_median_deg,
        100.0 * acc.center_median_rel,
        acc.extent,
        r.points.len(),
        surf,
        extent,
        r.warnings,
        r.timings_ms
    );
    assert!(acc.registered as f64 >= 0.95 * acc.frames as f64);
    assert!(acc.rotation_median_deg <= 0.5);
    assert!(acc.center_median_rel <= 0.01);
    assert!(r.points.len() >= 100_000, "{} dense points", r.points.len());
    assert!(
        surf <= 0.01 * extent,
        "surface error {surf} m of {extent} m"
    );
}

#[test]
fn orbit_is_reconstructed_within_the_accuracy_targets() {
    check_scene(3, Trajectory::Orbit);
}

#[test]
fn flyover_is_reconstructed_within_the_accuracy_targets() {
    check_scene(4, Trajectory::Flyover);
}

#[test]
fn focal_length_is_recovered_without_a_fov_prior() {
    let (s, mut clip) = clip_of(6, Trajectory::Orbit, 50.0);
    clip.hfov_deg = None;
    let r = run(&clip).unwrap();
    let f_true = s.cameras[0].fx;
    let f = r.frames[0].intrinsics.f;
    println!("focal {f:.1} px, true {f_true:.1} px");
    assert!((f / f_true - 1.0).abs() <= 0.05, "focal {f} vs {f_true}");
    assert!(accuracy(&s, &r).rotation_median_deg <= 0.5);
}

#[test]
fn bad_frames_are_named_and_the_rest_is_reconstructed() {
    let (_, clip) = clip_of(8, Trajectory::Flyover, 60.0);
    let one = Clip {
        frames: clip.frames[..1].to_vec(),
        names: clip.names[..1].to_vec(),
        hfov_deg: clip.hfov_deg,
        distortion: None,
    };
    assert!(matches!(run(&one), Err(ReconstructError::TooFewFrames(1))));

    let mut frames = clip.frames[..8].to_vec();
    frames[2] = image::RgbImage::from_pixel(640, 480, image::Rgb([90, 90, 90]));
    frames[5] = image::imageops::thumbnail(&frames[5], 320, 240);
    frames[6] = frames[7].clone();
    let bad = Clip {
        frames,
        names: clip.names[..8].to_vec(),
        hfov_deg: clip.hfov_deg,
        distortion: None,
    };
    let r = run(&bad).unwrap();
    let err = |f: usize| r.frames[f].error.clone().unwrap_or_default();
    assert!(
        err(2).contains("frames/002.jpg") && err(2).contains("features"),
        "{}",
        err(2)
    );
    assert!(
        err(5).contains("frames/005.jpg") && err(5).contains("320×240"),
        "{}",
        err(5)
    );
    assert!(r.frames[2].camera_to_world.is_none() && r.frames[5].camera_to_world.is_none());
    let registered = r.registered();
    for f in [0, 1, 3, 4, 6, 7] {
        assert!(
            registered.contains(&f),
            "frame {f} not registered: {}",
            err(f)
        );
    }
    // The duplicated frame sits where its twin is.
    let c = |f: usize| r.frames[f].camera_to_world.unwrap().t;
    assert!((c(6) - c(7)).norm() < 1e-3 * (c(0) - c(7)).norm());
}
