//! Photo worlds: synthetic worlds whose ground is a real orthophoto (tests/data/spacenet,
//! tests/data/qgis). The world is the photo where GDAL puts it (its centre, its pixels), stands
//! on the terrain model with the buildings extruded, and bad photos are refused naming the file.
#![cfg(not(target_arch = "wasm32"))]

mod scene_run;

use serde_json::Value;
use std::path::PathBuf;
use uavloc::geo::{self, LatLon};
use uavloc::synth::photo::{self, PhotoWorld};
use uavloc::synth::world::{Terrain, World};
use uavloc::synth::{self, SynthConfig};
use uavloc::{bench, scene};

fn data(rel: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel);
    p.to_string_lossy().into_owned()
}

/// GDAL's answers for `file` of `folder` (scripts/photo_gdal.py).
fn gdal(folder: &str, file: &str) -> Value {
    let text = std::fs::read_to_string(data(&format!("{folder}/gdal.json"))).unwrap();
    serde_json::from_str::<Value>(&text).unwrap()["files"][file].clone()
}

fn latlon(v: &Value) -> LatLon {
    LatLon::new(v["lat"].as_f64().unwrap(), v["lon"].as_f64().unwrap())
}

/// Each of GDAL's points as (east, north) from `centre` with its band-1 value.
fn points(g: &Value, centre: LatLon) -> Vec<(f64, f64, f64)> {
    g["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let (e, n) = geo::east_north(centre, latlon(p));
            (e, n, p["band1"].as_f64().unwrap())
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The median |world − GDAL| of band 1 over GDAL's points, the world read `shift_m` east.
fn median_difference(w: &World, pts: &[(f64, f64, f64)], shift_m: f64) -> f64 {
    let d: Vec<f64> = pts
        .iter()
        .filter_map(|&(e, n, v)| {
            let k = w.cell_at(e + shift_m, n)?;
            Some((f64::from(w.albedo[k][0]) - v).abs())
        })
        .collect();
    assert!(
        d.len() >= 40,
        "{} of GDAL's points are in the world",
        d.len()
    );
    median(d)
}

#[test]
fn the_world_is_the_photo_where_gdal_puts_it() {
    // GDAL's values are the nearest pixel's, the world's bilinear between pixels: the two differ
    // more the coarser the photo, so the check is that the world matches GDAL's points better
    // than it matches them 6 of the photo's pixels away.
    for (folder, file, pixel_m) in [
        ("spacenet", "vegas_pan.tif", 0.3),
        ("spacenet", "atlanta_pan.tif", 0.5),
        ("spacenet", "rotterdam_ms.tif", 1.0),
        ("qgis", "ortho.tif", 2.0),
    ] {
        let g = gdal(folder, file);
        let site = photo::site(&PhotoWorld::new(data(&format!("{folder}/{file}")))).unwrap();
        let (e, n) = geo::east_north(site.center, latlon(&g["center"]));
        assert!(
            e.hypot(n) < 0.05,
            "{file}: centre {e:.3}, {n:.3} m from GDAL's"
        );
        let w = site.world(1, 0.25).unwrap();
        let pts = points(&g, site.center);
        let (here, shifted) = (
            median_difference(&w, &pts, 0.0),
            median_difference(&w, &pts, 6.0 * pixel_m),
        );
        println!(
            "{file}: {:.0} m world, median |Δ| {here:.1} here, {shifted:.1} 6 pixels east",
            site.side_m
        );
        assert!(
            here <= 12.0 && shifted >= 2.0 * here,
            "{file}: {here} here, {shifted} shifted"
        );
    }
}

#[test]
fn the_qgis_world_stands_on_its_terrain_with_its_buildings() {
    let p = PhotoWorld {
        terrain: Some(data("qgis/dtm.tif")),
        buildings: Some(data("qgis/buildings.tif")),
        ..PhotoWorld::new(data("qgis/ortho.tif"))
    };
    let site = photo::site(&p).unwrap();
    let w = site.world(1, 0.5).unwrap();
    assert_eq!(w.ground(0.0, 0.0), 0.0, "the site's centre is at 0");
    let dtm = gdal("qgis", "dtm.tif");
    let pts = points(&dtm, site.center);
    let at_centre = pts[pts.len() / 2].2;
    let worst = pts
        .iter()
        .map(|&(e, n, v)| (w.ground(e, n) - (v - at_centre)).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1.5, "the ground is {worst:.2} m from GDAL's DTM");
    let Terrain::Cells(ground) = &w.terrain else {
        panic!("the world is not on its terrain model");
    };
    let above = w
        .height
        .iter()
        .zip(ground)
        .map(|(h, g)| f64::from(h - g))
        .sum::<f64>()
        / w.height.len() as f64;
    let gdal_mean = gdal("qgis", "buildings.tif")["band1_mean"]
        .as_f64()
        .unwrap();
    assert!(
        (above - gdal_mean).abs() <= 0.1 * gdal_mean,
        "buildings: {above:.3} m a cell on average, GDAL's raster {gdal_mean:.3}"
    );
}

/// The error generating a scene over `p` (in a town `town`) gives.
fn refusal(p: PhotoWorld, town: synth::Town) -> String {
    let cfg = SynthConfig {
        frames: 2,
        xyz: false,
        town,
        photo: Some(p),
        ..SynthConfig::default()
    };
    match synth::generate_files(&cfg) {
        Ok(_) => panic!("{cfg:?} was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_photos_are_refused_naming_the_file() {
    let ok = || PhotoWorld::new(data("spacenet/rotterdam_pan.tif"));
    let standard = synth::Town::Standard;
    let cases = [
        (
            PhotoWorld::new("nope.tif"),
            standard,
            ["photo.ground", "nope.tif"],
        ),
        (
            PhotoWorld::new(data("geotiff/uint16.tif")),
            standard,
            ["photo.ground", "uint16.tif"],
        ),
        (
            PhotoWorld {
                satellite: Some("gone.tif".into()),
                ..ok()
            },
            standard,
            ["photo.satellite", "gone.tif"],
        ),
        (
            PhotoWorld {
                terrain: Some(data("geotiff/utm32n_gray.tif")),
                ..ok()
            },
            standard,
            ["photo.terrain", "does not cover the site"],
        ),
        (
            PhotoWorld { gamma: 0.0, ..ok() },
            standard,
            ["photo.gamma", "0.2"],
        ),
        (ok(), synth::Town::Grid, ["town", "no town style"]),
    ];
    for (p, town, words) in cases {
        let e = refusal(p, town);
        for w in words {
            assert!(e.contains(w), "{e:?} does not say {w:?}");
        }
    }
}

/// The photo suite's flyover over the Las Vegas chip (`bench --suite photo`, seed 2; nothing of
/// the method was tuned on it): its satellite the same photo blurred and darker.
#[test]
fn a_flyover_over_a_real_orthophoto_is_placed() {
    let d = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    synth::generate(&bench::photo::config(2), d.path()).unwrap();
    let s = scene::load(d.path()).unwrap();
    let p = scene_run::localize("Las Vegas flyover", &s, &s.clip().unwrap(), cache.path());
    let (gpe, he, msr) = (p.gpe_median, p.he_median, p.msr10);
    assert!(
        gpe <= 3.0 && he <= 1.0 && msr >= 0.9,
        "GPE {gpe} m, HE {he}°, MSR@10 {msr}"
    );
}
