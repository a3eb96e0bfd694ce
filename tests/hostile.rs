//! Hostile and broken input: each case asserts the kind of outcome, a clear error naming the
//! file and the field, never a panic, a hang or a read outside the scene folder. The server's
//! cases are in tests/serve.rs; the pickle's bounds also in src/vggt/pickle.rs.
#![cfg(not(target_arch = "wasm32"))]

mod handmade;
mod torch_save;

use handmade::{HANDMADE, variant};
use serde_json::{Value, json};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use uavloc::result::LocResult;
use uavloc::scene;

/// The error of loading a variant of the hand-made scene, after `prepare` changed its folder.
fn load_err_with(edit: impl FnOnce(&mut Value), prepare: impl FnOnce(&Path)) -> String {
    let (_d, p) = variant(edit);
    prepare(&p);
    scene::load(&p)
        .expect_err("the scene should be rejected")
        .to_string()
}

fn load_err(edit: impl FnOnce(&mut Value)) -> String {
    load_err_with(edit, |_| {})
}

fn expect(err: &str, parts: &[&str]) {
    for p in parts {
        assert!(err.contains(p), "{p:?} not in: {err}");
    }
}

/// Replaces frame 0 with `bytes`.
fn frame0(bytes: Vec<u8>) -> impl FnOnce(&Path) {
    move |dir| std::fs::write(dir.join("frames/000.jpg"), bytes).unwrap()
}

fn jpeg() -> Vec<u8> {
    std::fs::read(format!("{HANDMADE}/frames/000.jpg")).unwrap()
}

// ---- files that are not what they claim, or lead elsewhere ----

/// The error of the hand-made scene whose frame 0 was replaced by what `make` puts at its path.
fn frame0_replaced(make: impl FnOnce(&Path)) -> String {
    load_err_with(
        |_| {},
        |d| {
            let f = d.join("frames/000.jpg");
            std::fs::remove_file(&f).unwrap();
            make(&f);
        },
    )
}

fn mkfifo(path: &Path) {
    assert!(Command::new("mkfifo").arg(path).status().unwrap().success());
}

#[test]
fn a_frame_linked_to_dev_zero_is_not_read() {
    let t = Instant::now();
    let e = frame0_replaced(|f| std::os::unix::fs::symlink("/dev/zero", f).unwrap());
    expect(&e, &["frames[0].image", "leads outside the scene folder"]);
    assert!(t.elapsed() < Duration::from_secs(20));
}

#[test]
fn a_fifo_frame_does_not_hang() {
    let e = frame0_replaced(mkfifo);
    expect(&e, &["frames[0].image", "not a regular file"]);
}

#[test]
fn a_symlinked_folder_out_of_the_scene_is_refused() {
    let outside = tempfile::tempdir().unwrap();
    std::fs::copy(
        format!("{HANDMADE}/frames/000.jpg"),
        outside.path().join("000.jpg"),
    )
    .unwrap();
    let out = outside.path().to_path_buf();
    let e = load_err_with(
        |v| v["frames"][0]["image"] = json!("elsewhere/000.jpg"),
        move |d| std::os::unix::fs::symlink(&out, d.join("elsewhere")).unwrap(),
    );
    expect(&e, &["frames[0].image", "leads outside the scene folder"]);
}

#[test]
fn a_symlink_inside_the_scene_is_fine() {
    let (_d, p) = variant(|v| v["frames"][0]["image"] = json!("frames/link.jpg"));
    std::os::unix::fs::symlink(p.join("frames/000.jpg"), p.join("frames/link.jpg")).unwrap();
    scene::load(&p).unwrap();
}

#[test]
fn a_folder_as_a_frame_is_refused() {
    let e = load_err(|v| v["frames"][0]["image"] = json!("frames"));
    expect(&e, &["frames[0].image", "not a regular file"]);
}

#[test]
fn a_missing_frame_is_named() {
    let e = load_err(|v| v["frames"][1]["image"] = json!("frames/nope.jpg"));
    expect(&e, &["frames[1].image", "does not exist"]);
}

// ---- images: truncated, bombs, too small ----

/// A 320×240 textured JPEG (tens of kilobytes, its header well under 700 bytes).
fn textured_jpeg() -> Vec<u8> {
    let img = image::RgbImage::from_fn(320, 240, |x, y| {
        image::Rgb([
            (x * 7 % 256) as u8,
            (y * 13 % 256) as u8,
            ((x * y) % 251) as u8,
        ])
    });
    let mut b = std::io::Cursor::new(Vec::new());
    img.write_to(&mut b, image::ImageFormat::Jpeg).unwrap();
    b.into_inner()
}

#[test]
fn truncated_jpegs_fail_the_check() {
    let full = textured_jpeg();
    let (_d, p) = variant(|_| {});
    frame0(full.clone())(&p);
    scene::load(&p).expect("the whole JPEG loads");
    for keep in [700, full.len() / 2, full.len() - 2] {
        let e = load_err_with(|_| {}, frame0(full[..keep].to_vec()));
        expect(&e, &["frames[0].image", "truncated JPEG"]);
    }
    // Cut inside the header: an error of the decoder, naming the frame.
    let e = load_err_with(|_| {}, frame0(full[..200].to_vec()));
    expect(&e, &["frames[0].image", "does not decode"]);
}

#[test]
fn a_jpeg_claiming_12000_by_12000_is_refused_before_decoding() {
    // The frame's own header with its size rewritten in the SOF0 marker, then cut to 2 KB.
    let mut b = jpeg();
    let sof = b
        .windows(2)
        .position(|w| w == [0xFF, 0xC0])
        .expect("a baseline JPEG");
    b[sof + 5..sof + 9].copy_from_slice(&[0x2E, 0xE0, 0x2E, 0xE0]);
    b.truncate(2048);
    let t = Instant::now();
    let e = load_err_with(|_| {}, frame0(b));
    expect(&e, &["frames[0].image", "12000×12000", "limit"]);
    assert!(t.elapsed() < Duration::from_secs(10));
}

#[test]
fn a_truncated_png_tile_is_named() {
    let e = load_err_with(
        |_| {},
        |d| {
            let png = std::fs::read(d.join("gallery/A.png")).unwrap();
            std::fs::write(d.join("gallery/A.png"), &png[..png.len() / 3]).unwrap();
        },
    );
    expect(&e, &["gallery", "A.png"]);
}

#[test]
fn text_posing_as_an_image_is_named() {
    let e = load_err_with(|_| {}, frame0(b"<html>not a jpeg</html>".to_vec()));
    expect(&e, &["frames[0].image", "does not decode"]);
}

#[test]
fn an_empty_frame_file_is_named() {
    let e = load_err_with(|_| {}, frame0(Vec::new()));
    expect(&e, &["frames[0].image"]);
}

#[test]
fn a_one_pixel_frame_is_refused_with_its_size() {
    let mut one = std::io::Cursor::new(Vec::new());
    image::RgbImage::new(1, 1)
        .write_to(&mut one, image::ImageFormat::Png)
        .unwrap();
    let e = load_err_with(|_| {}, frame0(one.into_inner()));
    expect(&e, &["frames[0].image", "1×1 pixels", "at least 32"]);
}

// ---- scene.json fields ----

#[test]
fn duplicate_frame_paths_are_refused() {
    let e = load_err(|v| v["frames"][2]["image"] = json!("frames/000.jpg"));
    expect(&e, &["frames[2].image", "already an earlier frame"]);
}

#[test]
fn an_impossible_field_of_view_names_itself() {
    for h in [179.0, 0.0, -5.0, 1e9] {
        let e = load_err(|v| v["camera"]["hfov_deg"] = json!(h));
        expect(&e, &["camera.hfov_deg", "field of view"]);
    }
}

#[test]
fn absurd_ground_resolutions_are_refused() {
    for m in [1e308, 1e-300, 0.0, -0.25, 2e4] {
        let e = load_err(|v| v["gallery"]["tiles"][1]["meters_per_pixel"] = json!(m));
        expect(&e, &["gallery.tiles[1].meters_per_pixel", "m per pixel"]);
    }
}

#[test]
fn an_unknown_field_inside_a_tile_is_named() {
    let e = load_err(|v| v["gallery"]["tiles"][1]["colour"] = json!("red"));
    expect(&e, &["gallery", "tiles[1]", "unknown field `colour`"]);
}

#[test]
fn a_bad_type_inside_a_tile_is_named() {
    let e = load_err(|v| v["gallery"]["tiles"][0]["center"]["lat"] = json!("north"));
    expect(&e, &["tiles[0].center.lat", "invalid type"]);
}

#[test]
fn an_unknown_gallery_kind_is_named() {
    let e = load_err(|v| v["gallery"]["kind"] = json!("wmts"));
    expect(&e, &["gallery", "kind", "wmts"]);
    let e = load_err(|v| {
        v["gallery"].as_object_mut().unwrap().remove("kind");
    });
    expect(&e, &["gallery", "kind", "missing"]);
}

#[test]
fn paths_that_leave_the_scene_are_refused() {
    for bad in ["/etc/passwd", "../scene.json", "frames/../../x.jpg"] {
        let e = load_err(|v| v["frames"][0]["image"] = json!(bad));
        expect(&e, &["frames[0].image"]);
    }
}

#[test]
fn a_single_frame_is_not_a_clip() {
    let e = load_err(|v| {
        v["frames"].as_array_mut().unwrap().truncate(1);
        v.as_object_mut().unwrap().remove("ground_truth");
    });
    expect(&e, &["frames", "at least 2"]);
}

#[test]
fn an_empty_gallery_is_refused() {
    let e = load_err(|v| {
        v["gallery"]["tiles"] = json!([]);
        v.as_object_mut().unwrap().remove("ground_truth");
    });
    expect(&e, &["gallery.tiles", "is empty"]);
}

#[test]
fn a_duplicate_tile_id_is_refused() {
    let e = load_err(|v| v["gallery"]["tiles"][1]["id"] = json!("A"));
    expect(&e, &["gallery.tiles[1].id", "earlier tile"]);
}

#[test]
fn scene_json_that_is_not_json_names_its_line() {
    let (_d, p) = variant(|_| {});
    std::fs::write(p.join("scene.json"), "{\"format\": [1, 2,").unwrap();
    let e = scene::load(&p).unwrap_err().to_string();
    expect(&e, &["scene.json", "line 1"]);
}

#[test]
fn a_scene_json_that_is_a_fifo_does_not_hang() {
    let (_d, p) = variant(|_| {});
    std::fs::remove_file(p.join("scene.json")).unwrap();
    mkfifo(&p.join("scene.json"));
    let e = scene::load(&p).unwrap_err().to_string();
    expect(&e, &["scene.json", "not a regular file"]);
}

#[test]
fn an_xyz_gallery_whose_tiles_are_all_missing_fails_check() {
    let dir = tempfile::tempdir().unwrap();
    let bad = bad_xyz(dir.path());
    let out = uavloc(&["check", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    expect(&stderr(&out), &["gallery", "no tile"]);
}

/// The hand-made scene with an xyz gallery over an empty tile folder.
fn bad_xyz(dir: &Path) -> std::path::PathBuf {
    let (_d, p) = variant(|v| {
        v["gallery"] = json!({"kind": "xyz", "url": "xyz/{z}/{x}/{y}.png", "zoom": 18,
            "bbox": {"west": 114.356, "south": 30.520, "east": 114.359, "north": 30.523},
            "crop_px": 256, "stride_px": 128});
        v.as_object_mut().unwrap().remove("ground_truth");
    });
    copy_dir(&p, dir);
    std::fs::create_dir_all(dir.join("xyz/18")).unwrap();
    dir.join("scene.json")
}

fn copy_dir(from: &Path, to: &Path) {
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            std::fs::create_dir_all(&dest).unwrap();
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), dest).unwrap();
        }
    }
}

// ---- results given to eval ----

fn result_err(edit: impl FnOnce(&mut Value)) -> String {
    let s = scene::load(Path::new(HANDMADE)).unwrap().scene;
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{HANDMADE}/result.json")).unwrap())
            .unwrap();
    edit(&mut v);
    LocResult::from_json(&v.to_string(), "result.json", &s)
        .unwrap_err()
        .to_string()
}

#[test]
fn a_result_of_another_scene_is_refused() {
    let e = result_err(|v| v["scene"] = json!("somewhere-else"));
    expect(
        &e,
        &["result.json: scene", "somewhere-else", "not this scene"],
    );
}

#[test]
fn an_empty_retrieval_list_is_refused() {
    let e = result_err(|v| v["retrieval"] = json!([]));
    expect(&e, &["result.json: retrieval", "is empty"]);
}

#[test]
fn a_result_with_too_few_frames_is_refused() {
    let e = result_err(|v| {
        v["frames"].as_array_mut().unwrap().pop();
    });
    expect(&e, &["result.json: frames", "has 3 entries"]);
}

// ---- the command line ----

fn uavloc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_uavloc"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn top_k_zero_and_refine_four_are_refused_before_any_work() {
    for (flag, value, msg) in [
        ("--top-k", "0", "--top-k 0"),
        ("--top-k", "101", "1–100"),
        ("--refine", "4", "at most 3"),
    ] {
        let out = tempfile::tempdir().unwrap();
        let o = uavloc(&[
            "localize",
            HANDMADE,
            "--out",
            out.path().to_str().unwrap(),
            flag,
            value,
        ]);
        assert!(!o.status.success());
        expect(&stderr(&o), &[msg]);
    }
}

#[test]
fn out_pointing_at_a_file_fails_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("taken");
    std::fs::write(&file, "keep me").unwrap();
    let t = Instant::now();
    let o = uavloc(&["localize", HANDMADE, "--out", file.to_str().unwrap()]);
    assert!(!o.status.success());
    expect(&stderr(&o), &["--out", "is a file"]);
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "failed after {:?}",
        t.elapsed()
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
}

#[test]
fn a_run_that_localizes_nothing_keeps_the_old_result_and_fails() {
    // Two frames of flat grey: nothing to reconstruct, so nothing is localized.
    let (_d, p) = variant(|v| {
        v["frames"].as_array_mut().unwrap().truncate(2);
        v.as_object_mut().unwrap().remove("ground_truth");
    });
    let mut grey = std::io::Cursor::new(Vec::new());
    image::RgbImage::from_pixel(320, 240, image::Rgb([128, 128, 128]))
        .write_to(&mut grey, image::ImageFormat::Jpeg)
        .unwrap();
    for f in ["frames/000.jpg", "frames/001.jpg"] {
        std::fs::write(p.join(f), grey.get_ref()).unwrap();
    }
    let out = tempfile::tempdir().unwrap();
    for f in ["result.json", "bev.png", "candidates.jpg"] {
        std::fs::write(out.path().join(f), format!("old {f}")).unwrap();
    }
    let o = uavloc(&[
        "localize",
        p.to_str().unwrap(),
        "--out",
        out.path().to_str().unwrap(),
    ]);
    assert!(!o.status.success(), "exit code 0 with nothing localized");
    for f in ["result.json", "bev.png", "candidates.jpg"] {
        let now = std::fs::read_to_string(out.path().join(f)).unwrap();
        assert_eq!(now, format!("old {f}"), "{f} was touched");
    }
    assert_eq!(
        std::fs::read_dir(out.path()).unwrap().count(),
        3,
        "no temporary folder left"
    );
}

#[test]
fn a_scene_that_does_not_exist_is_named() {
    let o = uavloc(&["check", "/nonexistent/scene"]);
    assert!(!o.status.success());
    expect(&stderr(&o), &["/nonexistent/scene"]);
}

// ---- weights ----

fn pt_with_pickle(pickle: Vec<u8>) -> Vec<u8> {
    torch_save::zip(&[
        ("archive/data.pkl".into(), pickle),
        ("archive/version".into(), b"3\n".to_vec()),
    ])
}

fn weights_err(bytes: &[u8]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("evil.pt");
    std::fs::write(&w, bytes).unwrap();
    let o = uavloc(&[
        "localize",
        HANDMADE,
        "--engine",
        "vggt",
        "--weights",
        w.to_str().unwrap(),
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(o.status.code().is_some(), "killed by a signal: {o:?}");
    stderr(&o)
}

#[test]
fn deeply_nested_weights_are_an_error_naming_the_file() {
    let mut p = vec![0x80, 2];
    for _ in 0..20_000 {
        p.extend_from_slice(b"}\x8c\x01a");
    }
    p.push(b'}');
    p.extend(std::iter::repeat_n(b's', 20_000));
    p.push(b'.');
    expect(
        &weights_err(&pt_with_pickle(p)),
        &["evil.pt", "deeper than"],
    );
}

#[test]
fn a_flood_of_marks_in_weights_is_refused() {
    let mut p = vec![0x80, 2];
    p.extend(std::iter::repeat_n(b'(', 8 << 20));
    p.push(b'.');
    expect(&weights_err(&pt_with_pickle(p)), &["evil.pt", "stack"]);
}

#[test]
fn truncated_weights_are_an_error_naming_the_file() {
    let good = torch_save::write(&[("a.weight".into(), "FloatStorage", vec![2], vec![0; 8])]);
    expect(&weights_err(&good[..good.len() / 2]), &["evil.pt"]);
}

#[test]
fn weights_that_are_dev_zero_are_not_read() {
    let dir = tempfile::tempdir().unwrap();
    let w = dir.path().join("zero.pt");
    std::os::unix::fs::symlink("/dev/zero", &w).unwrap();
    let o = uavloc(&[
        "localize",
        HANDMADE,
        "--engine",
        "vggt",
        "--weights",
        w.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    expect(&stderr(&o), &["zero", "not a regular file"]);
}

/// A `geotiff` gallery whose orthophoto is missing, cut short, rotated or in another CRS: one
/// line naming `gallery.url`, the file and the problem, before anything runs.
#[test]
fn bad_orthophotos_are_named() {
    let gallery = |v: &mut Value| {
        v["gallery"] =
            json!({"kind": "geotiff", "url": "ortho.tif", "crop_px": 16, "stride_px": 8});
        v.as_object_mut().unwrap().remove("ground_truth");
    };
    let e = load_err(gallery);
    expect(&e, &["gallery.url", "ortho.tif"]);
    let fixture = |name: &'static str| {
        move |dir: &Path| {
            let src = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/data/geotiff")
                .join(name);
            std::fs::copy(src, dir.join("ortho.tif")).unwrap();
        }
    };
    for (name, problem) in [
        ("truncated.tif", "ortho.tif: truncated"),
        ("rotated.tif", "ortho.tif: rotated"),
        ("lambert93.tif", "EPSG 2154"),
        ("uint16.tif", "16-bit"),
    ] {
        let e = load_err_with(gallery, fixture(name));
        expect(&e, &["gallery.url", problem]);
    }
    // A good file whose candidates do not fit: named under its field.
    let big = |v: &mut Value| {
        gallery(v);
        v["gallery"]["crop_px"] = json!(4096);
        v["gallery"]["stride_px"] = json!(64);
    };
    let e = load_err_with(big, fixture("utm32n_deflate_tiled.tif"));
    expect(&e, &["gallery", "crop_px", "4096"]);
    let remote = |v: &mut Value| {
        gallery(v);
        v["gallery"]["url"] = json!("http://127.0.0.1:9/ortho.tif");
    };
    // Nothing listens on port 9 (discard): the orthophoto's URL and the failure are named.
    expect(
        &load_err(remote),
        &["gallery.url", "http://127.0.0.1:9/ortho.tif"],
    );
}
