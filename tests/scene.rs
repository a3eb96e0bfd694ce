//! Reading, writing and checking scenes and results: every bad input gets a line naming the
//! file, the field and the value.
#![cfg(not(target_arch = "wasm32"))]

use serde_json::{Value, json};
use std::path::Path;
use uavloc::format::FormatErrors;
use uavloc::result::LocResult;
use uavloc::scene::{self, Scene, XyzSource, xyz};

mod handmade;
use handmade::{HANDMADE, variant};

fn load_err(edit: impl FnOnce(&mut Value)) -> String {
    let (_d, p) = variant(edit);
    let e: FormatErrors = scene::load(&p).expect_err("the scene should be rejected");
    e.to_string()
}

#[test]
fn the_hand_made_scene_loads_and_round_trips() {
    let s = scene::load(Path::new(HANDMADE)).unwrap();
    assert_eq!(s.scene.frames.len(), 4);
    assert_eq!(s.footprints.len(), 3);
    assert_eq!(
        (s.footprints[0].width_px, s.footprints[0].height_px),
        (512, 512)
    );
    let back = Scene::from_json(&s.scene.to_json(), "x").unwrap();
    assert_eq!(back, s.scene);
    let text = std::fs::read_to_string(format!("{HANDMADE}/result.json")).unwrap();
    let r = LocResult::from_json(&text, "result.json", &s.scene).unwrap();
    let again = LocResult::from_json(&r.to_json(), "result.json", &s.scene).unwrap();
    assert_eq!(again, r);
    assert!(
        r.to_json().contains("\"lat\": null"),
        "null frames keep their null lat/lon"
    );
}

#[test]
fn malformed_json_names_the_line() {
    let e = Scene::from_json("{\"format\": ", "s.json")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("s.json: format: EOF while parsing a value at line 1 column 11"),
        "{e}"
    );
}

#[test]
fn a_non_numeric_field_is_named_with_its_value() {
    let e = load_err(|v| v["frames"][0]["t"] = json!(-1.0));
    assert!(
        e.contains("scene.json: frames[0].t: -1 is not a time ≥ 0 s"),
        "{e}"
    );
    let e = load_err(|v| v["frames"][1]["t"] = json!("soon"));
    assert!(
        e.contains("scene.json: frames[1].t: invalid type: string \"soon\", expected f64"),
        "{e}"
    );
    let e = load_err(|v| v["gallery"]["tiles"][2]["meters_per_pixel"] = json!("a lot"));
    assert!(e.contains("gallery") && e.contains("\"a lot\""), "{e}");
}

#[test]
fn unknown_fields_are_rejected_by_name() {
    let e = load_err(|v| v["camera"] = json!({"hfov": 60}));
    assert!(e.contains("camera.hfov: unknown field `hfov`"), "{e}");
}

#[test]
fn missing_and_corrupt_images_are_named() {
    let e = load_err(|v| v["frames"][2]["image"] = json!("frames/nope.jpg"));
    assert!(
        e.contains("frames[2].image: \"frames/nope.jpg\" does not exist"),
        "{e}"
    );
    let (_d, p) = variant(|_| {});
    let f = p.join("gallery/B.png");
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() / 2]).unwrap();
    let e = scene::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("gallery.tiles[1].image: \"gallery/B.png\" does not decode"),
        "{e}"
    );
}

#[test]
fn structural_problems_each_get_a_line() {
    let e = load_err(|v| {
        v["format"] = json!("uavloc-scene/9");
        v["frames"].as_array_mut().unwrap().truncate(1);
        v["gallery"]["tiles"][1]["id"] = json!("A");
        v["gallery"]["tiles"][2]["meters_per_pixel"] = json!(0.0);
        v["ground_truth"]["tile_id"] = json!("Z");
        v["camera"]["hfov_deg"] = json!(200.0);
        v["ground_truth"]["frames"][0]["heading_deg"] = json!(360.0);
    });
    for want in [
        "format: \"uavloc-scene/9\" is not \"uavloc-scene/1\"",
        "frames: has 1 frame(s); at least 2 are needed",
        "gallery.tiles[1].id: \"A\" is used by an earlier tile",
        "gallery.tiles[2].meters_per_pixel: 0 is not a ground resolution in 0.001–10000 m per pixel",
        "ground_truth.tile_id: \"Z\" is not a gallery tile",
        "ground_truth.frames: has 4 entries for 1 frames",
        "camera.hfov_deg: 200° is not a pinhole camera's horizontal field of view (1–170°)",
        "ground_truth.frames[0].heading_deg: 360 is not in [0, 360)",
    ] {
        assert!(e.contains(want), "missing {want:?} in\n{e}");
    }
    assert!(e.lines().all(|l| l.contains("scene.json: ")), "{e}");
}

#[test]
fn paths_must_stay_inside_the_scene() {
    let e = load_err(|v| v["frames"][0]["image"] = json!("../../etc/passwd"));
    assert!(
        e.contains("frames[0].image: \"../../etc/passwd\" is not a relative path"),
        "{e}"
    );
}

#[test]
fn results_with_bad_fields_are_rejected() {
    let s = scene::load(Path::new(HANDMADE)).unwrap().scene;
    let text = std::fs::read_to_string(format!("{HANDMADE}/result.json")).unwrap();
    let mut v: Value = serde_json::from_str(&text).unwrap();
    v["frames"][0]["lat"] = json!("north");
    let e = LocResult::from_json(&v.to_string(), "r.json", &s)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("r.json: frames[0].lat: invalid type: string \"north\""),
        "{e}"
    );
    let mut v: Value = serde_json::from_str(&text).unwrap();
    v["frames"][1]["lon"] = Value::Null;
    v["frames"][2]["lat"] = json!(95.0);
    let e = LocResult::from_json(&v.to_string(), "r.json", &s)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("frames[1].lat: lat and lon must both be numbers or both null"),
        "{e}"
    );
    assert!(e.contains("frames[2].lat: 95 is not in [-90, 90]"), "{e}");
}

/// An xyz scene over four 256-px tiles at zoom 18, written into a folder; returns the source.
fn xyz_scene(dir: &Path, crop: u32, stride: u32) -> XyzSource {
    use uavloc::geo;
    let z = 18;
    let (tx, ty) = geo::tile_of(geo::LatLon::new(30.52151, 114.35712), z).unwrap();
    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
        let d = dir.join(format!("tiles/{z}/{}", tx + dx));
        std::fs::create_dir_all(&d).unwrap();
        let img =
            image::RgbImage::from_pixel(256, 256, image::Rgb([dx as u8 * 200, dy as u8 * 200, 50]));
        img.save(d.join(format!("{}.png", ty + dy))).unwrap();
    }
    // A bbox from 10 px inside the first tile's corner to 10 px before the last tile's end.
    let nw =
        geo::from_global_px(f64::from(tx * 256) + 10.0, f64::from(ty * 256) + 10.0, z).unwrap();
    let se =
        geo::from_global_px(f64::from(tx * 256) + 502.0, f64::from(ty * 256) + 502.0, z).unwrap();
    XyzSource {
        url: "tiles/{z}/{x}/{y}.png".into(),
        zoom: z,
        bbox: geo::BBox {
            west: nw.lon,
            south: se.lat,
            east: se.lon,
            north: nw.lat,
        },
        crop_px: crop,
        stride_px: stride,
    }
}

#[test]
fn xyz_galleries_are_cut_as_the_spec_says() {
    let dir = tempfile::tempdir().unwrap();
    let src = xyz_scene(dir.path(), 256, 128);
    let c = xyz::candidates(&src).unwrap();
    // 492 px wide: crops at 0, 128 (256 + 128 ≤ 492), not 256: 2 × 2 candidates.
    assert_eq!(c.len(), 4);
    let xyz::PixelRect { x0, y0, .. } = xyz::pixel_rect(&src).unwrap();
    assert_eq!(c[0].id, format!("z18_{x0}_{y0}"));
    assert_eq!(c[1].id, format!("z18_{}_{y0}", x0 + 128));
    let want_mpp = uavloc::geo::mercator_mpp(c[0].center.lat, 18).unwrap();
    assert!((c[0].meters_per_pixel - want_mpp).abs() < 1e-12);
    let m = xyz::mosaic(
        &src,
        &xyz::SceneTiles::new(&scene::Folder(dir.path().into()), &src),
    )
    .unwrap();
    assert!(m.failed.is_empty(), "{:?}", m.failed);
    let crop = xyz::cut(&m, &src, &c[3].id).unwrap();
    assert_eq!(crop.dimensions(), (256, 256));
    // The last crop starts at (138, 138) in the bbox, (148, 148) in the tiles: its far corner is
    // in tile (1, 1), coloured (200, 200, 50).
    assert_eq!(crop.get_pixel(255, 255).0, [200, 200, 50]);
    assert_eq!(crop.get_pixel(0, 0).0, [0, 0, 50]);
}

#[test]
fn xyz_missing_tiles_are_reported_and_the_rest_kept() {
    let dir = tempfile::tempdir().unwrap();
    let src = xyz_scene(dir.path(), 256, 128);
    let xyz::PixelRect { x0, y0, .. } = xyz::pixel_rect(&src).unwrap();
    let gone = dir
        .path()
        .join(format!("tiles/18/{}/{}.png", x0 / 256 + 1, y0 / 256));
    std::fs::remove_file(&gone).unwrap();
    let m = xyz::mosaic(
        &src,
        &xyz::SceneTiles::new(&scene::Folder(dir.path().into()), &src),
    )
    .unwrap();
    assert_eq!(m.failed.len(), 1);
    assert!(m.failed[0].starts_with("tile 18/"), "{:?}", m.failed);
    std::fs::remove_dir_all(dir.path().join("tiles")).unwrap();
    let e = xyz::mosaic(
        &src,
        &xyz::SceneTiles::new(&scene::Folder(dir.path().into()), &src),
    );
    assert!(
        e.unwrap_err()
            .to_string()
            .contains("no tile could be had (4 failed")
    );
}

#[test]
fn xyz_sources_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let good = xyz_scene(dir.path(), 256, 128);
    let bad = |f: &dyn Fn(&mut XyzSource)| {
        let mut s = good.clone();
        f(&mut s);
        xyz::candidates(&s).unwrap_err().to_string()
    };
    assert!(bad(&|s| s.url = "javascript:alert({z}{x}{y})".into()).starts_with("url: "));
    assert!(bad(&|s| s.url = "tiles/{z}/{x}.png".into()).contains("has no {y}"));
    assert!(bad(&|s| s.zoom = 40).starts_with("zoom: 40 is above 24"));
    assert!(bad(&|s| s.crop_px = 512).contains("smaller than crop_px 512"));
    assert!(bad(&|s| s.stride_px = 0).starts_with("stride_px: 0"));
    assert!(bad(&|s| std::mem::swap(&mut s.bbox.west, &mut s.bbox.east)).contains("west < east"));
    // As a scene: the same problem is reported under gallery.
    let sc = json!({"format": "uavloc-scene/1", "name": "x",
        "frames": [{"image": "a.jpg"}, {"image": "b.jpg"}],
        "gallery": {"kind": "xyz", "url": "t/{z}/{x}/{y}.png", "zoom": 40,
                    "bbox": {"west": 0.0, "south": 0.0, "east": 0.001, "north": 0.001},
                    "crop_px": 256, "stride_px": 128}});
    let e = Scene::from_json(&sc.to_string(), "scene.json")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("scene.json: gallery.zoom: 40 is above 24"),
        "{e}"
    );
    let small = Scene::from_json(&sc.to_string().replace("40", "18"), "scene.json");
    let e = small.unwrap_err().to_string();
    assert!(
        e.contains("scene.json: gallery.bbox: is ")
            && e.contains("px at zoom 18, smaller than crop_px 256"),
        "{e}"
    );
}

#[test]
fn the_format_spec_is_kept_in_step_with_shared() {
    let ours =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/SCENE_FORMAT.md"))
            .unwrap();
    let beside = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/docs/SCENE_FORMAT.md");
    let shared = [beside, "/work/shared/docs/SCENE_FORMAT.md".into()]
        .into_iter()
        .find(|p| p.is_file())
        .unwrap_or_else(|| "../shared/docs/SCENE_FORMAT.md".into());
    match std::fs::read_to_string(&shared) {
        Ok(s) => assert_eq!(
            ours,
            s,
            "docs/SCENE_FORMAT.md differs from {}",
            shared.display()
        ),
        Err(e) => println!("SKIPPED: {} not readable ({e})", shared.display()),
    }
}
