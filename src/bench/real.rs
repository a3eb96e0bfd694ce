//! `bench --suite real`: the classical engine on real photos with GPS (the caliterra flight: 75
//! nadir photos, CC0). Every photo together, and every window of consecutive photos, is
//! reconstructed with the field of view from the photos' EXIF; the camera centres are aligned
//! to the photos' GPS by a similarity (Umeyama) and their residuals measured. Consumer GPS is off
//! by metres (its altitude more), so the figures bound the reconstruction's error from above.

use crate::geo::{self, LatLon};
use crate::reconstruct::{ClassicalEngine, Clip, Engine, Reconstruction, accuracy::umeyama};
use crate::scene::{GnssFix, exif};
use nalgebra::Vector3;
use serde_json::{Value, json};
use std::path::Path;

/// The shared folder's caliterra photos: `$UAVLOC_SHARED`, `../shared` beside the crate, or
/// this machine's `/work/shared`.
pub fn shared_caliterra() -> Option<std::path::PathBuf> {
    let candidates = [
        std::env::var_os("UAVLOC_SHARED").map(std::path::PathBuf::from),
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared")),
        Some("/work/shared".into()),
    ];
    candidates
        .into_iter()
        .flatten()
        .map(|d| d.join("data/caliterra/images"))
        .find(|d| d.is_dir())
}

/// A folder of photos in name order with each one's EXIF.
pub struct Photos {
    pub clip: Clip,
    pub fixes: Vec<Option<GnssFix>>,
    /// How the field of view was found.
    pub hfov_from: Option<String>,
}

/// Reads every `.jpg` under `dir` in name order (the flight's, for a camera that numbers them).
pub fn photos(dir: &Path) -> Result<Photos, String> {
    let mut paths: Vec<_> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("jpg")))
        .collect();
    paths.sort();
    if paths.len() < 2 {
        return Err(format!(
            "{}: {} JPEG photos; at least 2 are needed",
            dir.display(),
            paths.len()
        ));
    }
    let mut frames = Vec::new();
    let mut read = Vec::new();
    for p in &paths {
        let name = p
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        let bytes = crate::scene::read_regular(p, crate::scene::MAX_FILE_BYTES)?;
        let img = crate::scene::decode(&bytes, &name)?.to_rgb8();
        read.push((name, exif::read(&bytes, img.width(), img.height())));
        frames.push(img);
    }
    let meta = exif::clip_metadata(&read);
    Ok(Photos {
        fixes: read.iter().map(|(_, m)| m.fix.clone()).collect(),
        hfov_from: meta.hfov.as_ref().map(|h| h.1.clone()),
        clip: Clip {
            frames,
            names: read.into_iter().map(|(n, _)| n).collect(),
            hfov_deg: meta.hfov.map(|h| h.0),
        },
    })
}

/// How a reconstruction's camera centres agree with the photos' GPS after a similarity.
#[derive(Debug, Clone, PartialEq)]
pub struct GpsAgreement {
    pub registered: usize,
    pub frames: usize,
    pub horizontal_median_m: f64,
    pub horizontal_max_m: f64,
    pub vertical_median_m: f64,
    /// Metres per reconstruction unit.
    pub scale: f64,
}

/// Aligns the registered centres that have a GPS fix to it (east, north, up around the first
/// fix); `None` for fewer than 3 such centres or a degenerate (collinear) set.
pub fn gps_agreement(rec: &Reconstruction, fixes: &[Option<GnssFix>]) -> Option<GpsAgreement> {
    let origin = fixes.iter().flatten().next()?;
    let o = LatLon::new(origin.lat, origin.lon);
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for (f, fix) in rec.frames.iter().zip(fixes) {
        if let (Some(pose), Some(fix)) = (&f.camera_to_world, fix) {
            let (e, n) = geo::east_north(o, LatLon::new(fix.lat, fix.lon));
            let up = fix.alt_m.zip(origin.alt_m).map_or(0.0, |(a, b)| a - b);
            src.push(pose.t);
            dst.push(Vector3::new(e, n, up));
        }
    }
    let sim = umeyama(&src, &dst)?;
    let mut horizontal: Vec<f64> = Vec::new();
    let mut vertical: Vec<f64> = Vec::new();
    for (a, b) in src.iter().zip(&dst) {
        let d = sim.apply(a) - b;
        horizontal.push(d.x.hypot(d.y));
        vertical.push(d.z.abs());
    }
    let max = horizontal.iter().fold(0.0f64, |m, &x| m.max(x));
    Some(GpsAgreement {
        registered: rec.registered().len(),
        frames: rec.frames.len(),
        horizontal_median_m: crate::metrics::median(&mut horizontal),
        horizontal_max_m: max,
        vertical_median_m: crate::metrics::median(&mut vertical),
        scale: sim.s,
    })
}

/// Reconstructs frames `range` of `photos` and measures them against the GPS.
pub fn reconstruct_window(
    photos: &Photos,
    range: std::ops::Range<usize>,
) -> Result<(Option<GpsAgreement>, f64), String> {
    let clip = Clip {
        frames: photos.clip.frames[range.clone()].to_vec(),
        names: photos.clip.names[range.clone()].to_vec(),
        hfov_deg: photos.clip.hfov_deg,
    };
    let t = web_time::Instant::now();
    let rec = pollster::block_on(ClassicalEngine::default().reconstruct(&clip, &mut |_, _| true))
        .map_err(|e| {
        format!(
            "{}–{}: {e}",
            clip.names[0],
            clip.names[clip.names.len() - 1]
        )
    })?;
    Ok((
        gps_agreement(&rec, &photos.fixes[range]),
        t.elapsed().as_secs_f64(),
    ))
}

fn row(id: String, a: &Result<(Option<GpsAgreement>, f64), String>) -> Value {
    match a {
        Ok((Some(g), s)) => json!({
            "id": id, "registered": g.registered, "frames": g.frames,
            "horizontal_median_m": g.horizontal_median_m, "horizontal_max_m": g.horizontal_max_m,
            "vertical_median_m": g.vertical_median_m, "seconds": s,
        }),
        Ok((None, s)) => {
            json!({"id": id, "error": "fewer than 3 registered centres, or collinear", "seconds": s})
        }
        Err(e) => json!({"id": id, "error": e}),
    }
}

/// The caliterra rows: every photo, then every `window` consecutive photos.
pub fn caliterra(dir: &Path, window: usize) -> Result<(Value, Vec<Value>), String> {
    let photos = photos(dir)?;
    let n = photos.clip.frames.len();
    println!(
        "{}: {n} photos, field of view {} ({})",
        dir.display(),
        photos
            .clip
            .hfov_deg
            .map_or("estimated".into(), |h| format!("{h:.2}°")),
        photos
            .hfov_from
            .as_deref()
            .unwrap_or("no EXIF focal length")
    );
    let all = reconstruct_window(&photos, 0..n);
    let mut rows = vec![row(format!("all {n}"), &all)];
    println!("  {}", rows[0]);
    let mut windows = Vec::new();
    for s in 0..=n.saturating_sub(window) {
        let r = reconstruct_window(&photos, s..s + window);
        let v = row(
            format!(
                "{}–{}",
                photos.clip.names[s],
                photos.clip.names[s + window - 1]
            ),
            &r,
        );
        println!("  {v}");
        windows.push(r);
        rows.push(v);
    }
    let ok: Vec<&GpsAgreement> = windows
        .iter()
        .filter_map(|w| w.as_ref().ok()?.0.as_ref())
        .collect();
    let mut medians: Vec<f64> = ok.iter().map(|g| g.horizontal_median_m).collect();
    let worst = ok.iter().map(|g| g.horizontal_max_m).fold(0.0f64, f64::max);
    let complete = ok.iter().filter(|g| g.registered == g.frames).count();
    let summary = json!({
        "photos": n,
        "hfov_deg": photos.clip.hfov_deg,
        "all": rows[0],
        "window": window,
        "windows": windows.len(),
        "windows_aligned": ok.len(),
        "windows_fully_registered": complete,
        "window_horizontal_median_m": {"median": crate::metrics::median(&mut medians), "max": medians.iter().fold(0.0f64, |m, &x| m.max(x))},
        "window_horizontal_max_m": worst,
    });
    Ok((summary, rows))
}
