//! `uavloc eval` on the hand-made scene (tests/data/handmade, made by its make.py with pyproj).
//!
//! By hand: retrieval ranks B, A, C with A true, so R@1 = 0, R@5 = R@10 = 1, AP = 1/2. B is
//! 64 m east of A and both are 128 m squares: IoU = 64·128 / (2·128² − 64·128) = 1/3, so
//! R_IoU@1 is 1 at τ = 0.1 and 0.2 and 0 above; R_IoU@5 is 1 everywhere (A itself).
//! Estimates are the truth moved by UTM offsets (0.3, 0.4), (2.4, 3.2), (12, 16) and one null:
//! GPE = 0.5, 4, 20 m: median 4, mean 24.5/3, RMSE √(416.25/3); MSR@1 = MSR@3 = 1/4,
//! MSR@5 = MSR@10 = 2/4, MSR@25.. = 3/4. Headings 12/10, 5/350, 170/180: HE = 2, 15, 10°.
#![cfg(not(target_arch = "wasm32"))]

use serde_json::Value;
use std::path::Path;
use std::process::Command;

const SCENE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/handmade");

fn uavloc(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_uavloc"))
        .args(args)
        .output()
        .unwrap();
    let s = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (out.status.success(), s(&out.stdout), s(&out.stderr))
}

fn close(v: &Value, want: f64) {
    let got = v.as_f64().unwrap_or(f64::NAN);
    assert!((got - want).abs() < 1e-3, "{got} vs {want}");
}

#[test]
fn eval_scores_the_hand_made_result() {
    let result = format!("{SCENE}/result.json");
    let (ok, out, err) = uavloc(&["eval", SCENE, &result, "--json"]);
    assert!(ok, "{err}");
    let m: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(m["format"], "uavloc-metrics/1");
    assert_eq!(m["scenes"], 1);
    assert_eq!(m["frames"], 4);
    assert_eq!(m["frames_localized"], 3);
    for (k, v) in [("r@1", 0.0), ("r@5", 1.0), ("r@10", 1.0), ("ap", 0.5)] {
        close(&m[k], v);
    }
    for (tau, v) in [
        ("0.1", 1.0),
        ("0.2", 1.0),
        ("0.5", 0.0),
        ("0.8", 0.0),
        ("1.0", 0.0),
    ] {
        close(&m["r_iou@1"][tau], v);
        close(&m["r_iou@5"][tau], 1.0);
    }
    close(&m["gpe_m"]["median"], 4.0);
    close(&m["gpe_m"]["mean"], 24.5 / 3.0);
    close(&m["gpe_m"]["rmse"], (416.25f64 / 3.0).sqrt());
    close(&m["he_deg"]["median"], 10.0);
    close(&m["he_deg"]["mean"], 9.0);
    for (x, v) in [
        ("1", 0.25),
        ("3", 0.25),
        ("5", 0.5),
        ("10", 0.5),
        ("25", 0.75),
        ("50", 0.75),
        ("100", 0.75),
    ] {
        close(&m["msr"][x], v);
    }
}

#[test]
fn eval_prints_a_table() {
    let (ok, out, err) = uavloc(&["eval", SCENE, &format!("{SCENE}/result.json")]);
    assert!(ok, "{err}");
    assert!(
        out.contains("R@1") && out.contains("AP") && out.contains("MSR@10m"),
        "{out}"
    );
    assert!(out.contains("R_IoU@1(τ=0.2)"), "{out}");
}

#[test]
fn check_summarises_the_scene() {
    let (ok, out, err) = uavloc(&["check", SCENE]);
    assert!(ok, "{err}");
    assert!(
        out.contains("4 frames") && out.contains("3 gallery candidates"),
        "{out}"
    );
}

#[test]
fn eval_rejects_a_result_with_the_wrong_frame_count() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(Path::new(SCENE).join("result.json")).unwrap();
    let mut r: Value = serde_json::from_str(&text).unwrap();
    r["frames"].as_array_mut().unwrap().pop();
    let bad = dir.path().join("short.json");
    std::fs::write(&bad, r.to_string()).unwrap();
    let (ok, _, err) = uavloc(&["eval", SCENE, bad.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        err.contains("short.json: frames: has 3 entries; the scene has 4 frames"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn help_explains_every_subcommand() {
    let (ok, out, _) = uavloc(&["--help"]);
    assert!(ok);
    for sub in ["check", "eval", "device"] {
        assert!(out.contains(sub), "{out}");
    }
}

/// The hand-made scene without its ground truth, in a copy (`dir`), with `gnss` made from a DJI
/// flight log whose blocks hold the true positions, but no fix in the third.
fn handmade_with_flight_log(dir: &Path) -> (std::path::PathBuf, String) {
    for sub in ["frames", "gallery"] {
        std::fs::create_dir(dir.join(sub)).unwrap();
        for f in std::fs::read_dir(Path::new(SCENE).join(sub)).unwrap() {
            let f = f.unwrap().path();
            std::fs::copy(&f, dir.join(sub).join(f.file_name().unwrap())).unwrap();
        }
    }
    let mut scene: Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(SCENE).join("scene.json")).unwrap(),
    )
    .unwrap();
    let truth = scene["ground_truth"]["frames"].as_array().unwrap().clone();
    scene.as_object_mut().unwrap().remove("ground_truth");
    let mut srt = String::new();
    for (k, t) in truth.iter().enumerate() {
        let (lat, lon) = match k {
            2 => (0.0, 0.0),
            _ => (t["lat"].as_f64().unwrap(), t["lon"].as_f64().unwrap()),
        };
        let ms = |i: usize| format!("00:00:{:02},{:03}", i / 2, (i % 2) * 500);
        srt += &format!(
            "{}\n{} --> {}\n<font size=\"28\">FrameCnt: {k}\n[latitude: {lat:.9}] [longitude: {lon:.9}] [rel_alt: 120.0 abs_alt: 150.0] </font>\n\n",
            k + 1,
            ms(k),
            ms(k + 1)
        );
    }
    std::fs::write(dir.join("scene.json"), scene.to_string()).unwrap();
    (dir.join("scene.json"), srt)
}

#[test]
fn eval_scores_against_the_drones_gnss_when_there_is_no_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let (scene_file, srt) = handmade_with_flight_log(dir.path());
    let log = uavloc::scene::srt::FlightLog::parse(srt.as_bytes(), "DJI_0001.SRT").unwrap();
    let mut scene: Value =
        serde_json::from_str(&std::fs::read_to_string(&scene_file).unwrap()).unwrap();
    let s = uavloc::scene::Scene::from_json(&scene.to_string(), "scene.json").unwrap();
    scene["gnss"] = serde_json::to_value(log.gnss(&s.frames).unwrap()).unwrap();
    std::fs::write(&scene_file, scene.to_string()).unwrap();
    let result = format!("{SCENE}/result.json");
    let (ok, out, err) = uavloc(&["eval", scene_file.to_str().unwrap(), &result, "--json"]);
    assert!(ok, "{err}");
    assert!(err.contains("scoring against the drone's GNSS"), "{err}");
    let m: Value = serde_json::from_str(&out).unwrap();
    // Frame 2 has no fix and is left out; frame 3 was not localized (a failure); GPE 0.5 and
    // 4 m as against the truth; no heading to score; the tile nearest the fixes is A.
    assert_eq!(
        (m["frames"].clone(), m["frames_localized"].clone()),
        (3.into(), 2.into())
    );
    close(&m["gpe_m"]["median"], 2.25);
    close(&m["msr"]["1"], 1.0 / 3.0);
    close(&m["msr"]["5"], 2.0 / 3.0);
    assert!(m["he_deg"]["median"].is_null(), "{m}");
    close(&m["r@1"], 0.0);
    close(&m["ap"], 0.5);
    let (ok, out, _) = uavloc(&["check", scene_file.to_str().unwrap()]);
    assert!(
        ok && out.contains("drone's GNSS: 3 of 4 frames (DJI_0001.SRT)"),
        "{out}"
    );
}

#[test]
fn localize_names_a_flight_log_that_does_not_fit() {
    let dir = tempfile::tempdir().unwrap();
    let (scene_file, srt) = handmade_with_flight_log(dir.path());
    let out = dir.path().join("out");
    let run = |log: &str| {
        let path = dir.path().join("DJI_0001.SRT");
        std::fs::write(&path, log).unwrap();
        let args = [
            "localize",
            scene_file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        uavloc(&[&args[..], &["--flight-log", path.to_str().unwrap()]].concat())
    };
    // Only the first two blocks: the log ends at 1.0 s, frame 3 is at 1.5 s.
    let short: String = srt.split("\n\n").take(2).collect::<Vec<_>>().join("\n\n");
    let (ok, _, err) = run(&short);
    assert!(!ok);
    assert!(
        err.contains("DJI_0001.SRT: the log covers 0–1.0 s but frame 3 is at 1.5 s"),
        "{err}"
    );
    let (ok, _, err) = run("not a log\n");
    assert!(!ok && err.contains("DJI_0001.SRT: block 1 has no"), "{err}");
    assert!(!out.join("result.json").exists(), "nothing written");
}
