//! `bench --suite real`: the classical engine on real photos with GPS (the caliterra flight: 75
//! nadir photos, CC0). Every photo together, and every window of consecutive photos, is
//! reconstructed with the field of view from the photos' EXIF; the camera centres, levelled by
//! the fitted ground, are aligned to the photos' GPS by a 2-D similarity and their residuals
//! measured. Consumer GPS is off
//! by metres (its altitude more), so the figures bound the reconstruction's error from above.

use crate::geo::{self, LatLon};
use crate::reconstruct::{ClassicalEngine, Clip, Engine, Reconstruction};
use crate::scene::{GnssFix, exif};
use nalgebra::Vector3;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::path::Path;

/// The shared folder's caliterra photos: `$UAVLOC_SHARED`, `../shared` beside the crate, or
/// this machine's `/work/shared`.
pub fn shared_caliterra() -> Option<std::path::PathBuf> {
    crate::datasets::shared("data/caliterra/images").filter(|d| d.is_dir())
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
            distortion: None,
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
    /// Metres per reconstruction unit.
    pub scale: f64,
    /// The cameras' heights above the fitted ground, in metres (least, greatest): what the
    /// reconstruction says of the flight's altitude, which GPS altitude does not reliably.
    pub height_m: (f64, f64),
}

/// Levels the reconstruction by its fitted ground plane, then aligns the registered centres that
/// have a GPS fix to it by a 2-D similarity (east, north around the first fix). GPS altitude is
/// not used: consumer GPS altitude wanders by tens of metres (caliterra's climbs 114 m in a
/// 2.5-minute survey), and a 3-D similarity would tilt the track to follow it. `None` for fewer
/// than 3 such centres, no ground plane, or a degenerate set.
pub fn gps_agreement(rec: &Reconstruction, fixes: &[Option<GnssFix>]) -> Option<GpsAgreement> {
    let origin = fixes.iter().flatten().next()?;
    let o = LatLon::new(origin.lat, origin.lon);
    let cameras: Vec<Vector3<f64>> = rec
        .frames
        .iter()
        .filter_map(|f| Some(f.camera_to_world?.t))
        .collect();
    let points: Vec<Vector3<f64>> = rec.points.iter().map(|p| p.xyz).collect();
    let plane = crate::localize::ground::fit(&points, &cameras, 1)
        .ok()?
        .plane;
    let n = plane.normal;
    let u = n
        .cross(&if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        })
        .normalize();
    let v = n.cross(&u);
    let (mut src, mut dst, mut heights) = (Vec::new(), Vec::new(), Vec::new());
    for (f, fix) in rec.frames.iter().zip(fixes) {
        if let (Some(pose), Some(fix)) = (&f.camera_to_world, fix) {
            let (e, nn) = geo::east_north(o, LatLon::new(fix.lat, fix.lon));
            src.push([u.dot(&pose.t), v.dot(&pose.t)]);
            dst.push([e, nn]);
            heights.push(plane.height(&pose.t));
        }
    }
    let (scale, map) = similarity_2d(&src, &dst)?;
    let mut horizontal: Vec<f64> = src
        .iter()
        .zip(&dst)
        .map(|(a, b)| {
            let m = map(*a);
            (m[0] - b[0]).hypot(m[1] - b[1])
        })
        .collect();
    let max = horizontal.iter().fold(0.0f64, |m, &x| m.max(x));
    let (lo, hi) = heights
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &h| (a.min(h), b.max(h)));
    Some(GpsAgreement {
        registered: rec.registered().len(),
        frames: rec.frames.len(),
        horizontal_median_m: crate::metrics::median(&mut horizontal),
        horizontal_max_m: max,
        scale,
        height_m: (lo * scale, hi * scale),
    })
}

/// The least-squares similarity (scale, rotation, shift; no reflection) of the plane taking
/// `src[i]` to `dst[i]`: in complex numbers `w = a·z + b` with `a = Σ conj(z̄ᵢ)·w̄ᵢ / Σ|z̄ᵢ|²` over
/// the centred points. Returns the scale `|a|` and the map; `None` for fewer than 3 points or
/// all at one place.
fn similarity_2d(
    src: &[[f64; 2]],
    dst: &[[f64; 2]],
) -> Option<(f64, impl Fn([f64; 2]) -> [f64; 2])> {
    let n = src.len();
    if n < 3 || dst.len() != n {
        return None;
    }
    let mean = |v: &[[f64; 2]]| {
        let s = v.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0], a[1] + p[1]]);
        [s[0] / n as f64, s[1] / n as f64]
    };
    let (ms, md) = (mean(src), mean(dst));
    let (mut re, mut im, mut var) = (0.0, 0.0, 0.0);
    for (z, w) in src.iter().zip(dst) {
        let (zx, zy) = (z[0] - ms[0], z[1] - ms[1]);
        let (wx, wy) = (w[0] - md[0], w[1] - md[1]);
        // conj(z)·w
        re += zx * wx + zy * wy;
        im += zx * wy - zy * wx;
        var += zx * zx + zy * zy;
    }
    if var < 1e-18 {
        return None;
    }
    let (ar, ai) = (re / var, im / var);
    let map = move |z: [f64; 2]| {
        let (zx, zy) = (z[0] - ms[0], z[1] - ms[1]);
        [md[0] + ar * zx - ai * zy, md[1] + ar * zy + ai * zx]
    };
    Some((ar.hypot(ai), map))
}

/// One reconstruction's figures: against the GPS, against COLMAP's centres (median and largest
/// distance in metres), and its time.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowRun {
    pub gps: Option<GpsAgreement>,
    pub colmap_m: Option<(f64, f64)>,
    pub seconds: f64,
    /// The first frame's camera as reconstructed (its lens estimated).
    pub camera: crate::reconstruct::Intrinsics,
}

/// Reconstructs frames `range` of `photos` and measures them against the GPS and, when given,
/// COLMAP's centres in metres (one per photo).
pub fn reconstruct_window(
    photos: &Photos,
    range: std::ops::Range<usize>,
    colmap: Option<&[Option<Vector3<f64>>]>,
) -> Result<WindowRun, String> {
    let clip = Clip {
        frames: photos.clip.frames[range.clone()].to_vec(),
        names: photos.clip.names[range.clone()].to_vec(),
        hfov_deg: photos.clip.hfov_deg,
        distortion: photos.clip.distortion,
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
    Ok(WindowRun {
        gps: gps_agreement(&rec, &photos.fixes[range.clone()]),
        colmap_m: colmap.and_then(|c| agreement_with(&rec, &c[range])),
        seconds: t.elapsed().as_secs_f64(),
        camera: rec.frames[0].intrinsics,
    })
}

/// Reference camera centres from COLMAP, by photo name (tests/data/caliterra, made by
/// scripts/colmap_caliterra.sh), in COLMAP's frame.
pub fn colmap_centres(path: &Path) -> Result<HashMap<String, Vector3<f64>>, String> {
    #[derive(serde::Deserialize)]
    struct Doc {
        centres: HashMap<String, [f64; 3]>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let d: Doc = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(d.centres
        .into_iter()
        .map(|(k, c)| (k, Vector3::from(c)))
        .collect())
}

/// COLMAP's centres of `names` in metres east, north and up of the first GPS fix: COLMAP's
/// frame carried onto the GPS by one 3-D similarity over the whole flight (for its scale and
/// orientation; its residuals are GPS's error against COLMAP, returned as their median).
pub fn colmap_in_metres(
    colmap: &HashMap<String, Vector3<f64>>,
    names: &[String],
    fixes: &[Option<GnssFix>],
) -> Option<(Vec<Option<Vector3<f64>>>, f64)> {
    let origin = fixes.iter().flatten().next()?;
    let o = LatLon::new(origin.lat, origin.lon);
    let enu = |f: &GnssFix| {
        let (e, n) = geo::east_north(o, LatLon::new(f.lat, f.lon));
        Vector3::new(e, n, f.alt_m.zip(origin.alt_m).map_or(0.0, |(a, b)| a - b))
    };
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = names
        .iter()
        .zip(fixes)
        .filter_map(|(n, f)| Some((*colmap.get(n)?, enu(f.as_ref()?))))
        .collect();
    let (src, dst): (Vec<_>, Vec<_>) = pairs.iter().copied().unzip();
    let sim = crate::reconstruct::accuracy::umeyama(&src, &dst)?;
    let mut gps_error: Vec<f64> = pairs
        .iter()
        .map(|(c, g)| {
            let d = sim.apply(c) - g;
            d.x.hypot(d.y)
        })
        .collect();
    let out = names
        .iter()
        .map(|n| Some(sim.apply(colmap.get(n)?)))
        .collect();
    Some((out, crate::metrics::median(&mut gps_error)))
}

/// The median and largest distance (in the reference's units) of the registered centres to
/// `reference` after the 3-D similarity that best aligns them.
pub fn agreement_with(
    rec: &Reconstruction,
    reference: &[Option<Vector3<f64>>],
) -> Option<(f64, f64)> {
    let (src, dst): (Vec<_>, Vec<_>) = rec
        .frames
        .iter()
        .zip(reference)
        .filter_map(|(f, r)| Some((f.camera_to_world?.t, (*r)?)))
        .unzip();
    let sim = crate::reconstruct::accuracy::umeyama(&src, &dst)?;
    let mut d: Vec<f64> = src
        .iter()
        .zip(&dst)
        .map(|(a, b)| (sim.apply(a) - b).norm())
        .collect();
    let max = d.iter().fold(0.0f64, |m, &x| m.max(x));
    Some((crate::metrics::median(&mut d), max))
}

fn row(id: String, a: &Result<WindowRun, String>) -> Value {
    match a {
        Ok(w) => {
            let mut v = json!({"id": id, "seconds": w.seconds, "camera": w.camera.to_string()});
            if let Some(g) = &w.gps {
                v["registered"] = json!(g.registered);
                v["frames"] = json!(g.frames);
                v["gps_horizontal_median_m"] = json!(g.horizontal_median_m);
                v["gps_horizontal_max_m"] = json!(g.horizontal_max_m);
                v["height_m"] = json!([g.height_m.0, g.height_m.1]);
            } else {
                v["error"] =
                    json!("fewer than 3 registered centres, no ground plane, or collinear");
            }
            if let Some((median, max)) = w.colmap_m {
                v["colmap_median_m"] = json!(median);
                v["colmap_max_m"] = json!(max);
            }
            v
        }
        Err(e) => json!({"id": id, "error": e}),
    }
}

/// The figures of a set of windows: the median and largest of their medians, and their largest.
fn spread(runs: &[(f64, f64)]) -> Value {
    let medians: Vec<f64> = runs.iter().map(|r| r.0).collect();
    let most = |v: &[f64]| v.iter().fold(0.0f64, |m, &x| m.max(x));
    let max: Vec<f64> = runs.iter().map(|r| r.1).collect();
    json!({"median_of_medians": crate::metrics::median(&mut medians.clone()), "largest_median": most(&medians), "largest": most(&max), "count": runs.len()})
}

/// Where `bench --suite real` finds COLMAP's centres of the caliterra photos.
pub fn colmap_fixture() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/caliterra/colmap_centres.json")
}

/// The caliterra rows: every photo, then every `window` consecutive photos (the first `limit`
/// windows when given).
pub fn caliterra(
    dir: &Path,
    window: usize,
    limit: Option<usize>,
) -> Result<(Value, Vec<Value>), String> {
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
    let colmap = match colmap_centres(&colmap_fixture()) {
        Ok(c) => colmap_in_metres(&c, &photos.clip.names, &photos.fixes),
        Err(e) => {
            println!("  no COLMAP reference ({e}): GPS only");
            None
        }
    };
    if let Some((_, gps_error)) = &colmap {
        println!(
            "  the photos' GPS against COLMAP's centres (one similarity): median {gps_error:.2} m"
        );
    }
    let reference = colmap.as_ref().map(|c| c.0.as_slice());
    let all = reconstruct_window(&photos, 0..n, reference);
    let mut rows = vec![row(format!("all {n}"), &all)];
    println!("  {}", rows[0]);
    let mut windows = Vec::new();
    let last = n
        .saturating_sub(window)
        .min(limit.map_or(usize::MAX, |l| l.max(1) - 1));
    for s in 0..=last {
        let r = reconstruct_window(&photos, s..s + window, reference);
        let v = row(
            format!(
                "{}–{}",
                photos.clip.names[s],
                photos.clip.names[s + window - 1]
            ),
            &r,
        );
        println!("  {v}");
        rows.push(v);
        windows.push(r);
    }
    let ok: Vec<&WindowRun> = windows.iter().filter_map(|w| w.as_ref().ok()).collect();
    let gps: Vec<(f64, f64)> = ok
        .iter()
        .filter_map(|w| w.gps.as_ref())
        .map(|g| (g.horizontal_median_m, g.horizontal_max_m))
        .collect();
    let against_colmap: Vec<(f64, f64)> = ok.iter().filter_map(|w| w.colmap_m).collect();
    let lenses = ok.iter().filter(|w| !w.camera.radial.is_none()).count();
    println!("  a lens estimated in {lenses} of {} windows", ok.len());
    let complete = ok
        .iter()
        .filter_map(|w| w.gps.as_ref())
        .filter(|g| g.registered == g.frames)
        .count();
    let summary = json!({
        "photos": n,
        "hfov_deg": photos.clip.hfov_deg,
        "gps_against_colmap_median_m": colmap.as_ref().map(|c| c.1),
        "all": rows[0],
        "window": window,
        "windows": windows.len(),
        "windows_reconstructed": ok.len(),
        "windows_fully_registered": complete,
        "windows_with_a_lens": lenses,
        "windows_against_gps_horizontal_m": spread(&gps),
        "windows_against_colmap_m": spread(&against_colmap),
    });
    Ok((summary, rows))
}
