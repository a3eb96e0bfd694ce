//! Structural checks of a scene: everything that needs no file access.

use super::{Gallery, GroundTruth, SCENE_FORMAT, Scene, geotiff, xyz};
use crate::format::{FormatErrors, Problems};
use std::collections::HashSet;

/// The ground resolutions a tile may have: from a centimetre-scale drone orthophoto to a
/// 10 km-per-pixel overview. Outside it a value is a mistake (and 1e308 or 1e-300 would overflow
/// every scale derived from it).
pub const MPP_RANGE: std::ops::RangeInclusive<f64> = 0.001..=10_000.0;

/// Horizontal fields of view a pinhole camera model can take: beyond 170° the image plane is
/// nearly parallel to the rays at its edges (a fisheye needs a lens model).
pub const HFOV_RANGE: std::ops::RangeInclusive<f64> = 1.0..=170.0;

/// Largest |k1|, |k2| accepted: real lenses have |k1| < 0.5; beyond 2 the model folds within
/// a normalised radius of 0.4 (a 45° field of view), which [`crate::camera::Radial::check`]
/// reports against the frame's own corner.
pub const DISTORTION_RANGE: f64 = 2.0;

pub(super) fn structure(s: &Scene, file: &str) -> Result<(), FormatErrors> {
    let mut p = Problems::new(file);
    p.check(s.format == SCENE_FORMAT, "format", || {
        format!("{:?} is not {SCENE_FORMAT:?}", s.format)
    });
    p.check(!s.name.trim().is_empty(), "name", || "is empty".into());
    if s.video.is_none() || !s.frames.is_empty() {
        p.check(s.frames.len() >= 2, "frames", || {
            format!("has {} frame(s); at least 2 are needed", s.frames.len())
        });
    }
    let mut frame_paths = HashSet::new();
    for (i, f) in s.frames.iter().enumerate() {
        check_path(&mut p, &f.image, &format!("frames[{i}].image"));
        p.check(
            frame_paths.insert(f.image.as_str()),
            format!("frames[{i}].image"),
            || format!("{:?} is already an earlier frame", f.image),
        );
        if let Some(t) = f.t {
            p.check(t.is_finite() && t >= 0.0, format!("frames[{i}].t"), || {
                format!("{t} is not a time ≥ 0 s")
            });
        }
    }
    if let Some(v) = &s.video {
        check_path(&mut p, v, "video");
    }
    if let Some(h) = s.camera.as_ref().and_then(|c| c.hfov_deg) {
        p.check(HFOV_RANGE.contains(&h), "camera.hfov_deg", || {
            format!(
                "{h}° is not a pinhole camera's horizontal field of view ({}–{}°)",
                HFOV_RANGE.start(),
                HFOV_RANGE.end()
            )
        });
    }
    if let Some(d) = s.camera.as_ref().and_then(|c| c.distortion) {
        for (k, v) in [("k1", d.k1), ("k2", d.k2)] {
            p.number(
                v,
                -DISTORTION_RANGE..=DISTORTION_RANGE,
                format!("camera.distortion.{k}"),
            );
        }
    }
    let ids = gallery(&mut p, &s.gallery);
    if let Some(gt) = &s.ground_truth {
        ground_truth(&mut p, gt, s.frames.len(), &ids);
    }
    if let Some(g) = &s.gnss {
        gnss(&mut p, g, s.frames.len());
    }
    p.finish()
}

/// The gallery's own fields; its tile ids where the scene alone gives them (`tiles`, `xyz`,
/// `wms`; a GeoTIFF's need the file).
fn gallery(p: &mut Problems, g: &Gallery) -> Vec<String> {
    match g {
        Gallery::Tiles { tiles } => {
            p.check(!tiles.is_empty(), "gallery.tiles", || "is empty".into());
            let mut seen = HashSet::new();
            for (i, t) in tiles.iter().enumerate() {
                let f = |k: &str| format!("gallery.tiles[{i}].{k}");
                p.check(!t.id.is_empty(), f("id"), || "is empty".into());
                p.check(seen.insert(t.id.as_str()), f("id"), || {
                    format!("{:?} is used by an earlier tile", t.id)
                });
                check_path(p, &t.image, &f("image"));
                p.number(t.center.lat, -90.0..=90.0, f("center.lat"));
                p.number(t.center.lon, -180.0..=180.0, f("center.lon"));
                let m = t.meters_per_pixel;
                p.check(MPP_RANGE.contains(&m), f("meters_per_pixel"), || {
                    format!(
                        "{m} is not a ground resolution in {}–{} m per pixel",
                        MPP_RANGE.start(),
                        MPP_RANGE.end()
                    )
                });
            }
            tiles.iter().map(|t| t.id.clone()).collect()
        }
        Gallery::Xyz(src) => match xyz::candidates(src) {
            Ok(c) => c.into_iter().map(|c| c.id).collect(),
            Err(e) => {
                p.add(format!("gallery.{}", e.field), e.problem);
                Vec::new()
            }
        },
        Gallery::Wms(src) => match super::wms::candidates(src) {
            Ok(c) => c.into_iter().map(|c| c.id).collect(),
            Err(e) => {
                p.add(format!("gallery.{}", e.field), e.problem);
                Vec::new()
            }
        },
        // Its candidates need the file: only the source's own fields are checked here.
        Gallery::Geotiff(src) => {
            if let Err(e) = geotiff::check(src) {
                p.add(format!("gallery.{}", e.field), e.problem);
            }
            Vec::new()
        }
    }
}

/// The ground truth against the gallery's tile `ids` (empty: unknown) and the clip's `frames`.
fn ground_truth(p: &mut Problems, gt: &GroundTruth, frames: usize, ids: &[String]) {
    let ok = ids.is_empty() || ids.contains(&gt.tile_id);
    p.check(ok, "ground_truth.tile_id", || {
        format!("{:?} is not a gallery tile", gt.tile_id)
    });
    if frames > 0 {
        p.check(gt.frames.len() == frames, "ground_truth.frames", || {
            format!("has {} entries for {} frames", gt.frames.len(), frames)
        });
    }
    for (i, f) in gt.frames.iter().enumerate() {
        let k = |n: &str| format!("ground_truth.frames[{i}].{n}");
        p.number(f.lat, -90.0..=90.0, k("lat"));
        p.number(f.lon, -180.0..=180.0, k("lon"));
        p.number(f.alt_m, -1e4..=1e5, k("alt_m"));
        p.check(
            f.heading_deg.is_finite() && (0.0..360.0).contains(&f.heading_deg),
            k("heading_deg"),
            || format!("{} is not in [0, 360)", f.heading_deg),
        );
        p.number(f.pitch_deg, -90.0..=90.0, k("pitch_deg"));
        p.number(f.roll_deg, -180.0..=180.0, k("roll_deg"));
    }
}

fn gnss(p: &mut Problems, g: &super::Gnss, frames: usize) {
    p.check(!g.source.trim().is_empty(), "gnss.source", || {
        "is empty".into()
    });
    if frames > 0 {
        p.check(g.frames.len() == frames, "gnss.frames", || {
            format!("has {} entries for {frames} frames", g.frames.len())
        });
    }
    for (i, f) in g.frames.iter().enumerate() {
        let Some(f) = f else { continue };
        let k = |n: &str| format!("gnss.frames[{i}].{n}");
        p.number(f.lat, -90.0..=90.0, k("lat"));
        p.number(f.lon, -180.0..=180.0, k("lon"));
        if let Some(a) = f.alt_m {
            p.number(a, -1e4..=1e5, k("alt_m"));
        }
    }
}

/// Scene paths are relative, inside the scene folder.
fn check_path(p: &mut Problems, path: &str, field: &str) {
    let bad = path.is_empty()
        || path.starts_with('/')
        || path.starts_with('\\')
        || path.contains(':')
        || path.split(['/', '\\']).any(|c| c == "..");
    p.check(!bad, field, || {
        format!("{path:?} is not a relative path inside the scene folder")
    });
}
