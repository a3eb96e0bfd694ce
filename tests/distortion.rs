//! Lens distortion: a synthetic orbit rendered through a barrel lens, reconstructed and localized
//! with the lens given by the scene, with it estimated, and with it ignored, against the same
//! orbit through a pinhole.
#![cfg(not(target_arch = "wasm32"))]

mod scene_run;

use nalgebra::Vector3;
use scene_run::localize;
use std::path::Path;
use uavloc::camera::{Camera, Radial};
use uavloc::reconstruct::accuracy::{PoseAccuracy, pose_accuracy};
use uavloc::reconstruct::{ClassicalEngine, Clip, Intrinsics, Pose};
use uavloc::scene::{self, LoadedScene};
use uavloc::synth::{self, SynthConfig, Synthesized, Trajectory};

/// A wide lens's barrel distortion: 28 pixels at the corner of a 60° 640×480 frame.
const LENS: Radial = Radial {
    k1: -0.15,
    k2: 0.03,
};

fn scene(distortion: Option<Radial>, dir: &Path) -> (Synthesized, LoadedScene) {
    let cfg = SynthConfig {
        seed: 3,
        trajectory: Trajectory::Orbit,
        xyz: false,
        distortion,
        ..SynthConfig::default()
    };
    (
        synth::generate(&cfg, dir).unwrap(),
        scene::load(dir).unwrap(),
    )
}

/// The scene's clip as the engine gets it when the scene's `camera.distortion` is `distortion`.
fn clip(s: &LoadedScene, distortion: Option<Radial>) -> Clip {
    Clip {
        distortion,
        ..s.clip().unwrap()
    }
}

/// Camera-to-world pose of a synthetic camera (OpenCV axes).
fn camera_to_world(c: &Camera) -> Pose {
    let v = |a: [f64; 3]| Vector3::from(a);
    Pose::camera_to_world([v(c.right), v(c.down), v(c.forward)], v(c.center))
}

/// The lens's displacement in pixels at normalised radius `r`.
fn shift(i: &Intrinsics, r: f64) -> f64 {
    i.f * r * (i.radial.factor(r * r) - 1.0)
}

#[test]
fn a_distorted_orbit_is_placed_as_well_as_a_pinhole_one() {
    let cache = tempfile::tempdir().unwrap();
    let (d_pin, d_lens) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (_, pinhole) = scene(None, d_pin.path());
    let (_, lens) = scene(Some(LENS), d_lens.path());
    assert_eq!(
        lens.scene.camera.as_ref().and_then(|c| c.distortion),
        Some(LENS)
    );
    let base = localize(
        "pinhole clip",
        &pinhole,
        &clip(&pinhole, None),
        cache.path(),
    );
    let given = localize("lens given", &lens, &clip(&lens, Some(LENS)), cache.path());
    let estimated = localize("lens estimated", &lens, &clip(&lens, None), cache.path());

    // A pinhole clip is not given a distortion it does not have.
    assert!(
        base.run.reconstruction.frames[0]
            .intrinsics
            .radial
            .is_none()
    );
    // The estimate: the displacement the lens causes at every radius out to the frame's corner,
    // 80 % of it here (the structure absorbs the rest: docs/RESULTS.md, "Lens distortion").
    let truth = Intrinsics {
        radial: LENS,
        ..Intrinsics::from_hfov(640, 480, 60.0)
    };
    let corner = truth.corner_radius(640, 480);
    for k in 1..=10 {
        let r = corner * f64::from(k) / 10.0;
        let share = shift(&estimated.run.reconstruction.frames[0].intrinsics, r) / shift(&truth, r);
        assert!(
            (0.6..=1.2).contains(&share),
            "{share} of the lens at r = {r}"
        );
    }
    // No worse than the pinhole clip: the targets, and within half a metre of its GPE.
    for o in [&given, &estimated] {
        assert!(o.msr10 >= 0.95 && o.he_median <= 2.0, "MSR@10 {}", o.msr10);
        assert!(
            o.gpe_median <= base.gpe_median + 0.5,
            "GPE {}",
            o.gpe_median
        );
    }
}

/// The classical engine's poses on `clip` against the truth, printed under `what`.
fn reconstruct(what: &str, clip: &Clip, gt: &[Pose]) -> (Intrinsics, PoseAccuracy) {
    let r = ClassicalEngine::default()
        .run(clip, &mut |_, _| true)
        .unwrap();
    let est: Vec<_> = r.frames.iter().map(|f| f.camera_to_world).collect();
    let acc = pose_accuracy(&est, gt).expect("3 frames registered");
    println!(
        "{what}: {}/{} registered, centres {:.3} % of the path, rotations {:.3}°, {} points, {}",
        acc.registered,
        acc.frames,
        100.0 * acc.center_median_rel,
        acc.rotation_median_deg,
        r.points.len(),
        r.frames[0].intrinsics
    );
    (r.frames[0].intrinsics, acc)
}

#[test]
fn ignoring_the_lens_costs_accuracy_and_a_folding_lens_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let (truth, lens) = scene(Some(LENS), d.path());
    let gt: Vec<Pose> = truth.cameras.iter().map(camera_to_world).collect();
    let (_, given) = reconstruct("lens given", &clip(&lens, Some(LENS)), &gt);
    let (_, estimated) = reconstruct("lens estimated", &clip(&lens, None), &gt);
    let (intr, ignored) = reconstruct("lens ignored", &clip(&lens, Some(Radial::NONE)), &gt);
    assert!(intr.radial.is_none());
    for acc in [&given, &estimated] {
        assert!(acc.registered == acc.frames);
        assert!(
            acc.center_median_rel < 0.75 * ignored.center_median_rel
                && acc.rotation_median_deg < 0.5 * ignored.rotation_median_deg,
            "{acc:?} against the lens ignored: {ignored:?}"
        );
    }
    // A lens whose model folds inside the frame is an error naming the field.
    let folding = clip(&lens, Some(Radial { k1: -1.5, k2: 0.0 }));
    let err = ClassicalEngine::default()
        .run(&folding, &mut |_, _| true)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("camera.distortion") && err.contains("fold"),
        "{err}"
    );
}

/// How the estimate follows the lens's strength (docs/RESULTS.md, "Lens distortion"):
/// `cargo test --release --test distortion -- --ignored --nocapture`.
#[test]
#[ignore = "a sweep that reports, run by hand"]
fn sweep_of_lens_strengths() {
    let truth_of = |k1: f64| Intrinsics {
        radial: Radial {
            k1,
            k2: 0.2 * k1.abs(),
        },
        ..Intrinsics::from_hfov(640, 480, 60.0)
    };
    for seed in [3, 5, 7] {
        for k1 in [0.0, -0.05, -0.1, -0.15, -0.25] {
            let t = truth_of(k1);
            let d = tempfile::tempdir().unwrap();
            let cfg = SynthConfig {
                seed,
                trajectory: Trajectory::Orbit,
                xyz: false,
                distortion: Some(t.radial),
                ..SynthConfig::default()
            };
            let s = synth::generate(&cfg, d.path()).unwrap();
            let l = scene::load(d.path()).unwrap();
            let gt: Vec<Pose> = s.cameras.iter().map(camera_to_world).collect();
            let corner = t.corner_radius(640, 480);
            let what = format!(
                "seed {seed}, k1 {k1}: corner shift {:.1} px",
                shift(&t, corner)
            );
            let (est, _) = reconstruct(&what, &clip(&l, None), &gt);
            println!("  estimated corner shift {:.1} px", shift(&est, corner));
        }
    }
}
