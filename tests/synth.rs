//! Synthetic scenes: exact ground truth, determinism, and the written scene's validity.
#![cfg(not(target_arch = "wasm32"))]

use std::path::Path;
use uavloc::camera::Camera;
use uavloc::geo::{self, LatLon};
use uavloc::scene::{self, Gallery, xyz};
use uavloc::synth::{self, SynthConfig, Trajectory};

fn small(seed: u64, trajectory: Trajectory) -> SynthConfig {
    SynthConfig {
        seed,
        trajectory,
        frames: 6,
        width: 240,
        height: 180,
        size_m: 360.0,
        distractors: 1,
        ..SynthConfig::default()
    }
}

/// The camera a frame's ground truth describes (lat/lon/alt/heading/pitch/roll), rebuilt from
/// scene.json alone.
fn camera_from_truth(s: &scene::Scene, origin: LatLon, k: usize, w: u32, h: u32) -> Camera {
    let t = &s.ground_truth.as_ref().unwrap().frames[k];
    let (e, n) = geo::east_north(origin, t.position());
    let hfov = s.camera.as_ref().unwrap().hfov_deg.unwrap();
    Camera::new(
        w,
        h,
        hfov,
        [e, n, t.alt_m],
        t.heading_deg,
        t.pitch_deg,
        t.roll_deg,
    )
}

#[test]
fn rendered_points_reproject_through_the_ground_truth_within_half_a_pixel() {
    let dir = tempfile::tempdir().unwrap();
    for traj in [Trajectory::Orbit, Trajectory::Flyover] {
        let cfg = small(5, traj);
        let out = dir.path().join(format!("{traj:?}"));
        let s = synth::generate(&cfg, &out).unwrap();
        let pyr = synth::render::MaxPyramid::new(&s.world);
        let mut checked = 0;
        for k in 0..cfg.frames {
            let cam = camera_from_truth(&s.scene, s.origin, k, cfg.width, cfg.height);
            // Known 3D points of the world: each building's roof centre, where the renderer's ray
            // through the projected pixel meets that roof (visible, not occluded).
            for &(x, y, h) in &s.world.building_tops {
                let Some(cell) = s.world.cell_at(x, y) else {
                    continue;
                };
                let top = f64::from(s.world.height[cell]);
                if (top - h).abs() > 0.5 {
                    continue; // a courtyard or clutter at the centroid
                }
                let Some((u, v, depth)) = cam.project([x, y, top]) else {
                    continue;
                };
                if u < 0.0 || v < 0.0 || u >= f64::from(cfg.width) || v >= f64::from(cfg.height) {
                    continue;
                }
                let (pu, pv) = (u.floor() + 0.5, v.floor() + 0.5);
                let Some(hit) = synth::render::trace(&s.world, &pyr, cam.center, cam.ray(pu, pv))
                else {
                    continue;
                };
                if (hit.point[2] - top).abs() > 1e-6 || hit.normal[2] != 1.0 {
                    continue; // hidden behind something else
                }
                let (ru, rv, _) = cam.project(hit.point).unwrap();
                assert!(
                    (ru - pu).abs() < 0.5 && (rv - pv).abs() < 0.5,
                    "frame {k}: drawn at ({pu}, {pv}), reprojects to ({ru}, {rv})"
                );
                // Within a pixel's footprint on the roof (oblique by at most 60°) of the true point.
                let d = (hit.point[0] - x).hypot(hit.point[1] - y);
                assert!(
                    d < 2.0 * depth / cam.fx,
                    "frame {k}: roof centre drawn {d} m away"
                );
                checked += 1;
            }
            // And every pixel: the drawn point projects back into that pixel.
            let r = synth::render::render(
                &s.world,
                &pyr,
                &synth::render::Light {
                    sun: [0.0, 0.0, 1.0],
                    shadow: &vec![f32::MIN; s.world.n * s.world.n],
                },
                &cam,
            );
            for (idx, p) in r.points.iter().enumerate().step_by(7) {
                if p[0].is_nan() {
                    continue;
                }
                let (i, j) = (
                    (idx as u32 % cfg.width) as f64 + 0.5,
                    (idx as u32 / cfg.width) as f64 + 0.5,
                );
                let (u, v, _) = cam.project(*p).unwrap();
                assert!(
                    (u - i).abs() < 0.5 && (v - j).abs() < 0.5,
                    "pixel ({i}, {j}) reprojects to ({u}, {v})"
                );
            }
        }
        assert!(
            checked >= 5,
            "{traj:?}: only {checked} roof centres were visible"
        );
        // The truth's cameras are the renderer's cameras.
        for (k, c) in s.cameras.iter().enumerate() {
            let t = camera_from_truth(&s.scene, s.origin, k, cfg.width, cfg.height);
            for a in 0..3 {
                assert!(
                    (t.center[a] - c.center[a]).abs() < 1e-4
                        && (t.forward[a] - c.forward[a]).abs() < 1e-9
                );
            }
        }
    }
}

#[test]
fn the_written_scene_is_valid_and_the_true_tile_is_under_the_clip() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small(7, Trajectory::Orbit);
    let s = synth::generate(&cfg, dir.path()).unwrap();
    let loaded = scene::load(dir.path()).unwrap();
    assert_eq!(loaded.scene, s.scene);
    let gt = s.scene.ground_truth.as_ref().unwrap();
    assert_eq!(gt.frames.len(), cfg.frames);
    for f in &gt.frames {
        assert!(
            (35.0..=60.0).contains(&f.pitch_deg),
            "orbit pitch {}",
            f.pitch_deg
        );
        assert!((0.0..360.0).contains(&f.heading_deg));
    }
    assert!((gt.frames[0].alt_m - 250.0).abs() < 1e-9 && (gt.frames[5].alt_m - 120.0).abs() < 1e-9);
    // The true tile's footprint contains the point the clip looks at on average.
    let fp = loaded
        .footprints
        .iter()
        .find(|f| f.id == gt.tile_id)
        .unwrap();
    let mut look = [0.0, 0.0];
    for c in &s.cameras {
        let t = c.center[2] / -c.forward[2];
        look[0] += (c.center[0] + c.forward[0] * t) / s.cameras.len() as f64;
        look[1] += (c.center[1] + c.forward[1] * t) / s.cameras.len() as f64;
    }
    let (e, n) = geo::east_north(s.origin, fp.center);
    let half = f64::from(fp.width_px) * fp.meters_per_pixel / 2.0;
    assert!((look[0] - e).abs() < half && (look[1] - n).abs() < half);
    // Distractors are in the gallery and far from the site.
    let Gallery::Tiles { tiles } = &s.scene.gallery else {
        panic!("tiles gallery")
    };
    let d: Vec<_> = tiles.iter().filter(|t| t.id.starts_with("d1_")).collect();
    assert!(!d.is_empty());
    assert!(
        d.iter()
            .all(|t| geo::east_north(s.origin, t.center).0 > 1000.0)
    );
    // About half of the site is covered by two or more tiles.
    let own: Vec<_> = loaded
        .footprints
        .iter()
        .filter(|f| !f.id.starts_with('d'))
        .collect();
    let (mut two, mut any) = (0, 0);
    for gy in -40..40 {
        for gx in -40..40 {
            let (x, y) = (gx as f64 * 4.0, gy as f64 * 4.0);
            let c = own
                .iter()
                .filter(|f| {
                    let (e, n) = geo::east_north(s.origin, f.center);
                    let h = f64::from(f.width_px) * f.meters_per_pixel / 2.0;
                    (x - e).abs() < h && (y - n).abs() < h
                })
                .count();
            any += usize::from(c > 0);
            two += usize::from(c > 1);
        }
    }
    let share = two as f64 / any as f64;
    assert!(
        (0.35..0.75).contains(&share),
        "share covered twice: {share}"
    );
}

#[test]
fn the_xyz_pyramid_serves_the_same_site() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small(9, Trajectory::Flyover);
    synth::generate(&cfg, dir.path()).unwrap();
    let loaded = scene::load(&dir.path().join("scene-xyz.json")).unwrap();
    let Gallery::Xyz(src) = &loaded.scene.gallery else {
        panic!("xyz gallery")
    };
    let m = xyz::mosaic(
        src,
        &xyz::SceneTiles::new(&scene::Folder(dir.path().into()), src),
    )
    .unwrap();
    assert!(m.failed.is_empty(), "{:?}", m.failed);
    let gt = loaded.scene.ground_truth.as_ref().unwrap();
    let crop = xyz::cut(&m, src, &gt.tile_id).unwrap();
    assert_eq!(crop.width(), src.crop_px);
    // Not blank: the site's imagery has contrast.
    let lum: Vec<f64> = crop.pixels().map(|p| f64::from(p.0[1])).collect();
    let mean = lum.iter().sum::<f64>() / lum.len() as f64;
    let var = lum.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / lum.len() as f64;
    assert!(var.sqrt() > 15.0, "std {}", var.sqrt());
}

#[test]
fn generation_is_deterministic_and_the_town_has_its_parts() {
    let w1 = synth::world::World::generate(11, 400.0, 0.25);
    let w2 = synth::world::World::generate(11, 400.0, 0.25);
    assert!(w1.height == w2.height && w1.albedo == w2.albedo);
    let w3 = synth::world::World::generate(12, 400.0, 0.25);
    assert!(w1.height != w3.height);
    use synth::world::Material as M;
    let share =
        |m: M| w1.material.iter().filter(|&&x| x == m).count() as f64 / w1.material.len() as f64;
    for m in [M::Road, M::Roof, M::Tree, M::Grass] {
        assert!(share(m) > 0.01, "{m:?}: {}", share(m));
    }
    let heights: Vec<f64> = w1.building_tops.iter().map(|t| t.2).collect();
    assert!(
        heights.iter().all(|&h| (4.0..=60.5).contains(&h)),
        "{heights:?}"
    );
    assert!(heights.iter().any(|&h| h > 15.0));
    // Roads are not axis-aligned.
    assert!(w1.angle.to_degrees() > 10.0 && w1.angle.to_degrees() < 40.0);
}

#[test]
fn bad_configs_are_refused_with_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let e = synth::generate(
        &SynthConfig {
            frames: 1,
            ..SynthConfig::default()
        },
        dir.path(),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("frames: 1 is not in 2..=500"), "{e}");
    let e = synth::generate(
        &SynthConfig {
            lat: 89.0,
            ..SynthConfig::default()
        },
        dir.path(),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("lat/lon"), "{e}");
    assert!(!Path::new(&dir.path().join("scene.json")).exists());
}
