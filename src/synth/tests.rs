//! The appearance options and the town styles each change what they should, and nothing else.

use super::world::{Material, World};
use super::*;

/// A small scene: 2 frames of 160×120 over a 300 m town at 0.5 m cells, no distractors, no XYZ.
fn tiny() -> SynthConfig {
    SynthConfig {
        seed: 4,
        frames: 2,
        width: 160,
        height: 120,
        size_m: 300.0,
        cell_m: 0.5,
        distractors: 0,
        xyz: false,
        ..SynthConfig::default()
    }
}

fn run(cfg: &SynthConfig) -> (Synthesized, Files) {
    generate_files(cfg).expect("tiny scene")
}

fn tiles(s: &Synthesized) -> &[Tile] {
    match &s.scene.gallery {
        Gallery::Tiles { tiles } => tiles,
        _ => panic!("a tiles gallery"),
    }
}

fn decode(files: &Files, rel: &str) -> RgbImage {
    image::load_from_memory(&files[rel])
        .expect("jpeg")
        .to_rgb8()
}

/// Mean colour of a scene's gallery pixels whose world cell passes `keep`.
fn gallery_mean(s: &Synthesized, files: &Files, keep: &dyn Fn(Material) -> bool) -> [f64; 3] {
    let (mut sum, mut n) = ([0.0; 3], 0.0);
    for t in tiles(s) {
        let img = decode(files, &t.image);
        let (cx, cy) = geo::east_north(s.origin, t.center);
        let half = f64::from(img.width()) / 2.0;
        for (a, b, p) in img.enumerate_pixels().step_by(3) {
            let x = cx + (f64::from(a) + 0.5 - half) * t.meters_per_pixel;
            let y = cy - (f64::from(b) + 0.5 - half) * t.meters_per_pixel;
            if s.world
                .cell_at(x, y)
                .is_some_and(|k| keep(s.world.material[k]))
            {
                (0..3).for_each(|c| sum[c] += f64::from(p.0[c]));
                n += 1.0;
            }
        }
    }
    sum.map(|v| v / n)
}

fn frames_of(files: &Files) -> Vec<&Vec<u8>> {
    files
        .iter()
        .filter(|(k, _)| k.starts_with("frames/"))
        .map(|(_, v)| v)
        .collect()
}

fn gallery_of(files: &Files) -> Vec<&Vec<u8>> {
    files
        .iter()
        .filter(|(k, _)| k.starts_with("gallery/"))
        .map(|(_, v)| v)
        .collect()
}

#[test]
fn a_greener_season_changes_the_gallerys_vegetation_only() {
    let (s0, f0) = run(&tiny());
    let (s1, f1) = run(&SynthConfig {
        season: Season::Greener,
        ..tiny()
    });
    assert_eq!(s0.world.height, s1.world.height, "geometry");
    assert_eq!(s0.world.albedo, s1.world.albedo, "the world's own colours");
    assert_eq!(frames_of(&f0), frames_of(&f1), "the UAV frames");
    let green = |c: [f64; 3]| c[1] / (c[0] + c[1] + c[2]);
    let veg = |m| look::vegetation(m);
    let (v0, v1) = (gallery_mean(&s0, &f0, &veg), gallery_mean(&s1, &f1, &veg));
    assert!(green(v1) > green(v0) + 0.03, "{v0:?} → {v1:?}");
    let road = |m| m == Material::Road;
    let (r0, r1) = (gallery_mean(&s0, &f0, &road), gallery_mean(&s1, &f1, &road));
    assert!(
        (0..3).all(|c| (r0[c] - r1[c]).abs() < 2.0),
        "roads {r0:?} → {r1:?}"
    );
}

#[test]
fn browner_vegetation_and_turned_roof_hues_in_the_satellite_albedo() {
    let w = World::generate(4, 200.0, 0.5);
    assert!(look::satellite_albedo(&w, Season::Same, 0.0).is_none());
    let brown = look::satellite_albedo(&w, Season::Browner, 40.0).unwrap();
    let mut changed = [0usize; 3];
    for (k, (&m, (a, b))) in w
        .material
        .iter()
        .zip(w.albedo.iter().zip(&brown))
        .enumerate()
    {
        let kind = if look::vegetation(m) {
            assert!(b[0] > a[0] && b[2] <= a[2], "cell {k} {m:?}: {a:?} → {b:?}");
            0
        } else if m == Material::Roof {
            1
        } else {
            assert_eq!(a, b, "cell {k} {m:?}");
            2
        };
        changed[kind] += usize::from(a != b);
    }
    assert!(changed[0] > 1000 && changed[1] > 1000, "{changed:?}");
    // The hue turn keeps the grey level and turns a colour by the angle asked.
    let red = [200.0, 60.0, 60.0];
    let t = look::turn_hue(red, 120.0);
    assert!((t.iter().sum::<f64>() - 320.0).abs() < 1e-9);
    assert!(
        (t[1] - 200.0).abs() < 1e-9 && (t[0] - 60.0).abs() < 1e-9,
        "{t:?}"
    );
}

/// The share of sample points whose material and height (within 0.5 m) are those one block
/// further along each of the grid's axes (the points, within 100 m of the centre, and their
/// shifts stay inside the edge ring of fields).
fn periodicity(w: &World) -> f64 {
    let (s, c) = w.angle.sin_cos();
    let (mut same, mut n) = (0, 0);
    for (du, dv) in [(w.pitch_m.0, 0.0), (0.0, w.pitch_m.1)] {
        let (dx, dy) = (du * c - dv * s, du * s + dv * c);
        for j in 0..60 {
            for i in 0..60 {
                let (x, y) = (-100.0 + 3.37 * f64::from(i), -100.0 + 3.37 * f64::from(j));
                let (Some(a), Some(b)) = (w.cell_at(x, y), w.cell_at(x + dx, y + dy)) else {
                    continue;
                };
                n += 1;
                same += usize::from(
                    w.material[a] == w.material[b] && (w.height[a] - w.height[b]).abs() < 0.5,
                );
            }
        }
    }
    same as f64 / n as f64
}

#[test]
fn the_grid_towns_blocks_repeat_with_the_street_period() {
    let grid = World::generate_town(7, 560.0, 0.5, Town::Grid);
    let standard = World::generate_town(7, 560.0, 0.5, Town::Standard);
    assert_eq!(grid.pitch_m, standard.pitch_m);
    assert!((64.0..=110.0).contains(&grid.pitch_m.0) && (64.0..=110.0).contains(&grid.pitch_m.1));
    let (g, s) = (periodicity(&grid), periodicity(&standard));
    assert!(g > 0.85 && g > s + 0.2, "grid {g:.3}, standard {s:.3}");
    assert!(!grid.material.contains(&Material::Water), "no river");
}

#[test]
fn the_suburb_has_low_pitched_houses_gardens_and_no_river() {
    let w = World::generate_town(5, 300.0, 0.5, Town::Suburb);
    let count = |m: Material| w.material.iter().filter(|&&x| x == m).count() as f64;
    let cells = w.material.len() as f64;
    assert!(count(Material::PitchedRoof) / cells > 0.05);
    assert!(count(Material::Grass) / cells > 0.15, "lawns");
    assert!(
        w.building_tops.len() > 40,
        "{} houses",
        w.building_tops.len()
    );
    let tallest = w.building_tops.iter().map(|t| t.2).fold(0.0, f64::max);
    assert!(tallest < 12.0, "tallest house {tallest} m");
    // Pools, not a river: every water cell is in a garden.
    assert!(count(Material::Water) / cells < 0.01);
    assert!(!w.material.contains(&Material::Car), "no parking lots");
}

#[test]
fn a_coarse_satellites_tiles_have_the_stated_metres_per_pixel() {
    // At the default 0.25 m cells, so that each 0.5 m pixel averages 2 × 2 of them.
    let fine = SynthConfig {
        cell_m: 0.25,
        ..tiny()
    };
    let coarse = SynthConfig {
        tile_mpp: 0.5,
        tile_px: 256,
        ..fine.clone()
    };
    let ((s0, f0), (s1, f1)) = (run(&fine), run(&coarse));
    let (t0, t1) = (tiles(&s0), tiles(&s1));
    assert_eq!(t0.len(), t1.len(), "the same 128 m tiles");
    for (a, b) in t0.iter().zip(t1) {
        assert_eq!(b.meters_per_pixel, 0.5);
        assert_eq!(a.center, b.center);
        let (fa, fb) = (decode(&f0, &a.image), decode(&f1, &b.image));
        assert_eq!(fb.dimensions(), (256, 256));
        // The fine tile averaged over 2 × 2 pixels is the coarse one; its centre crop (the
        // same pixels at 0.25 m) is not.
        let halved = image::imageops::resize(&fa, 256, 256, image::imageops::FilterType::Triangle);
        let crop = image::imageops::crop_imm(&fa, 128, 128, 256, 256).to_image();
        let diff = |x: &RgbImage| {
            x.pixels()
                .zip(fb.pixels())
                .map(|(p, q)| {
                    (0..3)
                        .map(|c| f64::from(p.0[c].abs_diff(q.0[c])))
                        .sum::<f64>()
                })
                .sum::<f64>()
                / (3.0 * 256.0 * 256.0)
        };
        let (same, other) = (diff(&halved), diff(&crop));
        assert!(
            same < 6.0 && other > 2.0 * same,
            "{}: {same:.2} vs {other:.2}",
            b.id
        );
    }
}

#[test]
fn shadows_leave_one_side_and_the_sun_gap_moves_the_satellites_sun() {
    let (_, both) = run(&tiny());
    let (_, no_uav) = run(&SynthConfig {
        shadows: Shadows::NoUav,
        ..tiny()
    });
    let (_, no_sat) = run(&SynthConfig {
        shadows: Shadows::NoSatellite,
        ..tiny()
    });
    assert_eq!(gallery_of(&both), gallery_of(&no_uav));
    assert_ne!(frames_of(&both), frames_of(&no_uav));
    assert_eq!(frames_of(&both), frames_of(&no_sat));
    assert_ne!(gallery_of(&both), gallery_of(&no_sat));
    let cfg = SynthConfig {
        sun_gap_deg: Some(-150.0),
        sat_sun_elevation_deg: Some(25.0),
        ..tiny()
    };
    let ((uav, sat), (uav0, _)) = (look::sun_angles(&cfg), look::sun_angles(&tiny()));
    assert_eq!(uav, uav0, "the UAV's sun is the seed's");
    assert!(((sat[0] - uav[0]).rem_euclid(360.0) - 210.0).abs() < 1e-9);
    assert_eq!(sat[1], 25.0);
}

#[test]
fn the_default_configs_json_has_no_appearance_keys_and_others_round_trip() {
    let v = serde_json::to_value(SynthConfig::default()).unwrap();
    for k in [
        "town",
        "season",
        "shadows",
        "sun_gap_deg",
        "roof_hue_deg",
        "orbit_radius_m",
    ] {
        assert!(v.get(k).is_none(), "{k} in {v}");
    }
    let cfg = SynthConfig {
        town: Town::Suburb,
        shadows: Shadows::NoUav,
        season: Season::Browner,
        roof_hue_deg: -30.0,
        orbit_radius_m: Some([130.0, 110.0]),
        ..tiny()
    };
    let text = serde_json::to_string(&cfg).unwrap();
    assert!(text.contains("\"shadows\":\"no-uav\""), "{text}");
    assert_eq!(serde_json::from_str::<SynthConfig>(&text).unwrap(), cfg);
    let bad = SynthConfig {
        sat_sun_elevation_deg: Some(2.0),
        ..tiny()
    };
    assert!(
        bad.check()
            .unwrap_err()
            .to_string()
            .contains("sat_sun_elevation_deg")
    );
}
