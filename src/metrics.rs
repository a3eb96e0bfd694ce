//! The metrics of SCENE_FORMAT.md: R@K, AP, R_IoU@K(τ), GPE, HE, MSR@X.
//! Null frames are failures at every MSR threshold and are left out of GPE/HE statistics.

use crate::format::{FormatErrors, Problems};
use crate::geo::{self, LatLon};
use crate::result::LocResult;
use crate::scene::{Footprint, Scene};
use serde_json::{Map, Value, json};

/// IoU thresholds reported for R_IoU@K.
pub const TAUS: [f64; 5] = [0.1, 0.2, 0.5, 0.8, 1.0];
/// Distances (m) reported for MSR@X.
pub const MSR_X: [f64; 7] = [1.0, 3.0, 5.0, 10.0, 25.0, 50.0, 100.0];

/// 1 if `truth` is among the first `k` of `ranking`.
pub fn recall_at(ranking: &[&str], truth: &str, k: usize) -> f64 {
    f64::from(u8::from(ranking.iter().take(k).any(|id| *id == truth)))
}

/// Average precision with one relevant item: 1 / its rank, 0 when absent.
pub fn average_precision(ranking: &[&str], truth: &str) -> f64 {
    ranking
        .iter()
        .position(|id| *id == truth)
        .map_or(0.0, |r| 1.0 / (r as f64 + 1.0))
}

/// Intersection over union of two footprints (east/north rectangles), measured in the tangent
/// plane at `a`'s centre.
pub fn iou(a: &Footprint, b: &Footprint) -> f64 {
    let (be, bn) = geo::east_north(a.center, b.center);
    let half = |f: &Footprint| {
        let m = f.meters_per_pixel / 2.0;
        (f64::from(f.width_px) * m, f64::from(f.height_px) * m)
    };
    let ((aw, ah), (bw, bh)) = (half(a), half(b));
    let overlap = |c0: f64, h0: f64, c1: f64, h1: f64| {
        ((c0 + h0).min(c1 + h1) - (c0 - h0).max(c1 - h1)).max(0.0)
    };
    let inter = overlap(0.0, aw, be, bw) * overlap(0.0, ah, bn, bh);
    let union = 4.0 * aw * ah + 4.0 * bw * bh - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// 1 if any of the first `k` candidates has IoU ≥ `tau` with the true footprint.
pub fn recall_iou_at(ranked: &[&Footprint], truth: &Footprint, k: usize, tau: f64) -> f64 {
    f64::from(u8::from(
        ranked.iter().take(k).any(|f| iou(truth, f) >= tau),
    ))
}

/// Planar distance (m) between two positions in the UTM zone of `truth`.
pub fn gpe_m(estimate: LatLon, truth: LatLon) -> Result<f64, geo::GeoError> {
    let zone = geo::UtmZone::of(truth)?;
    let (a, b) = (
        geo::to_utm_in(estimate, zone)?,
        geo::to_utm_in(truth, zone)?,
    );
    Ok((a.easting - b.easting).hypot(a.northing - b.northing))
}

/// Share of frames with an error ≤ `x`; `None` (not localized) is a failure.
pub fn msr(errors: &[Option<f64>], x: f64) -> f64 {
    if errors.is_empty() {
        return 0.0;
    }
    errors.iter().filter(|e| e.is_some_and(|e| e <= x)).count() as f64 / errors.len() as f64
}

/// One scene's scores.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneScore {
    /// R@1, R@5, R@10.
    pub recall: [f64; 3],
    pub ap: f64,
    /// R_IoU@1 and R_IoU@5 at each of [`TAUS`].
    pub recall_iou: [[f64; 5]; 2],
    /// Per frame: position error (m) and heading error (°), `None` when not localized.
    pub gpe_m: Vec<Option<f64>>,
    pub he_deg: Vec<Option<f64>>,
}

impl SceneScore {
    /// The median position error of the localized frames; `None` when none is.
    pub fn median_gpe_m(&self) -> Option<f64> {
        let mut v: Vec<f64> = self.gpe_m.iter().flatten().copied().collect();
        (!v.is_empty()).then(|| median(&mut v))
    }
}

/// Scores a result against its scene's ground truth; `footprints` are the gallery's candidates.
pub fn score(
    scene: &Scene,
    footprints: &[Footprint],
    result: &LocResult,
    file: &str,
) -> Result<SceneScore, FormatErrors> {
    let Some(gt) = &scene.ground_truth else {
        let mut p = Problems::new(file);
        p.add(
            "ground_truth",
            format!("scene {:?} has none: nothing to score against", scene.name),
        );
        return Err(p.finish().unwrap_err());
    };
    let truth: Vec<Option<(LatLon, Option<f64>)>> = gt
        .frames
        .iter()
        .map(|t| Some((t.position(), Some(t.heading_deg))))
        .collect();
    score_with(
        &gt.tile_id,
        "ground_truth.tile_id",
        &truth,
        footprints,
        result,
        file,
    )
}

/// Scores a result against the drone's own GNSS (the scene's `gnss`): positions only (GNSS has
/// no camera heading), frames without a fix left out, and retrieval against the candidate whose
/// centre is nearest the fixes' mean (for a camera that looks ahead, the ground it sees lies
/// beyond, so R@K here is approximate). `None` when the scene has no `gnss`.
pub fn score_gnss(
    scene: &Scene,
    footprints: &[Footprint],
    result: &LocResult,
    file: &str,
) -> Option<Result<SceneScore, FormatErrors>> {
    let g = scene.gnss.as_ref()?;
    let fixes: Vec<LatLon> = g
        .frames
        .iter()
        .flatten()
        .map(|f| LatLon::new(f.lat, f.lon))
        .collect();
    let origin = *fixes.first()?;
    let n = fixes.len() as f64;
    let (e, nn) = fixes.iter().fold((0.0, 0.0), |(e, n), &f| {
        let (de, dn) = geo::east_north(origin, f);
        (e + de, n + dn)
    });
    let centre = [e / n, nn / n];
    let dist = |f: &Footprint| {
        let (de, dn) = geo::east_north(origin, f.center);
        (de - centre[0]).hypot(dn - centre[1])
    };
    let tile = footprints
        .iter()
        .min_by(|a, b| dist(a).total_cmp(&dist(b)))?;
    let truth: Vec<Option<(LatLon, Option<f64>)>> = g
        .frames
        .iter()
        .map(|f| f.as_ref().map(|f| (LatLon::new(f.lat, f.lon), None)))
        .collect();
    Some(score_with(
        &tile.id, "gnss", &truth, footprints, result, file,
    ))
}

/// Scores `result` against a true tile and, per frame, a true position and heading (`None`:
/// the frame is left out; a `None` heading is not scored).
fn score_with(
    tile_id: &str,
    tile_field: &str,
    truth: &[Option<(LatLon, Option<f64>)>],
    footprints: &[Footprint],
    result: &LocResult,
    file: &str,
) -> Result<SceneScore, FormatErrors> {
    let mut p = Problems::new(file);
    let find = |id: &str| footprints.iter().find(|f| f.id == id);
    let ranking: Vec<&str> = result
        .retrieval
        .iter()
        .map(|r| r.tile_id.as_str())
        .collect();
    let mut ranked = Vec::new();
    for (i, id) in ranking.iter().enumerate() {
        match find(id) {
            Some(f) => ranked.push(f),
            None => p.add(
                format!("retrieval[{i}].tile_id"),
                format!("{id:?} is not a gallery tile"),
            ),
        }
    }
    let true_tile = find(tile_id);
    p.check(true_tile.is_some(), tile_field, || {
        format!("{tile_id:?} is not a gallery tile")
    });
    let mut gpe = Vec::new();
    let mut he = Vec::new();
    for (i, (f, t)) in result.frames.iter().zip(truth).enumerate() {
        let Some((position, heading)) = t else {
            continue;
        };
        match f.position().map(|pos| gpe_m(pos, *position)) {
            Some(Err(err)) => p.add(format!("frames[{i}].lat"), err.to_string()),
            Some(Ok(d)) => gpe.push(Some(d)),
            None => gpe.push(None),
        }
        if let Some(h) = heading {
            he.push(
                f.position()
                    .and(f.heading_deg)
                    .map(|e| geo::heading_diff_deg(e, *h)),
            );
        }
    }
    p.finish()?;
    let truth = true_tile.expect("checked above");
    let riou = |k| TAUS.map(|tau| recall_iou_at(&ranked, truth, k, tau));
    Ok(SceneScore {
        recall: [1, 5, 10].map(|k| recall_at(&ranking, tile_id, k)),
        ap: average_precision(&ranking, tile_id),
        recall_iou: [riou(1), riou(5)],
        gpe_m: gpe,
        he_deg: he,
    })
}

/// The median of `v` (mean of the middle two for even counts); NaN when empty.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Writes a float key the way the spec does ("0.1", "1.0", "25").
fn key(x: f64, decimals: bool) -> String {
    if decimals {
        format!("{x:.1}")
    } else {
        format!("{x}")
    }
}

/// JSON number, or null for NaN (no localized frame).
fn num(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// The `uavloc-metrics/1` document over several scenes: retrieval averaged over scenes,
/// position and heading pooled over frames.
pub fn aggregate(scores: &[SceneScore]) -> Value {
    let n = scores.len().max(1) as f64;
    let avg = |f: &dyn Fn(&SceneScore) -> f64| scores.iter().map(f).sum::<f64>() / n;
    let riou = |k: usize| {
        let m: Map<String, Value> = TAUS
            .iter()
            .enumerate()
            .map(|(i, &t)| (key(t, true), json!(avg(&|s| s.recall_iou[k][i]))))
            .collect();
        Value::Object(m)
    };
    let all_gpe: Vec<Option<f64>> = scores
        .iter()
        .flat_map(|s| s.gpe_m.iter().copied())
        .collect();
    let mut gpe: Vec<f64> = all_gpe.iter().flatten().copied().collect();
    let mut he: Vec<f64> = scores
        .iter()
        .flat_map(|s| s.he_deg.iter().flatten().copied())
        .collect();
    let rmse = (gpe.iter().map(|e| e * e).sum::<f64>() / gpe.len() as f64).sqrt();
    let msr: Map<String, Value> = MSR_X
        .iter()
        .map(|&x| (key(x, false), json!(msr(&all_gpe, x))))
        .collect();
    json!({
        "format": "uavloc-metrics/1",
        "scenes": scores.len(),
        "frames": all_gpe.len(),
        "frames_localized": gpe.len(),
        "r@1": avg(&|s| s.recall[0]),
        "r@5": avg(&|s| s.recall[1]),
        "r@10": avg(&|s| s.recall[2]),
        "ap": avg(&|s| s.ap),
        "r_iou@1": riou(0),
        "r_iou@5": riou(1),
        "gpe_m": {"median": num(median(&mut gpe)), "mean": num(mean(&gpe)), "rmse": num(rmse)},
        "he_deg": {"median": num(median(&mut he)), "mean": num(mean(&he))},
        "msr": Value::Object(msr),
    })
}

/// The metrics document as a two-column text table.
pub fn table(m: &Value) -> String {
    let mut out = String::from("metric              value\n");
    let mut row = |name: String, v: &Value| {
        let s = v.as_f64().map_or_else(
            || v.to_string(),
            |x| {
                if x.fract() == 0.0 && x.abs() > 1.0 {
                    format!("{x}")
                } else {
                    format!("{x:.4}")
                }
            },
        );
        out.push_str(&format!("{name:<20}{s}\n"));
    };
    let Some(obj) = m.as_object() else { return out };
    for (k, v) in obj {
        match v {
            Value::String(_) => {}
            Value::Object(inner) => {
                for (ik, iv) in inner {
                    let name = match k.as_str() {
                        "msr" => format!("MSR@{ik}m"),
                        "r_iou@1" | "r_iou@5" => format!("R_IoU@{}(τ={ik})", &k[6..]),
                        _ => format!("{} {ik}", k.replace("_m", " (m)").replace("_deg", " (°)")),
                    };
                    row(name, iv);
                }
            }
            _ => row(k.replace("r@", "R@").replace("ap", "AP"), v),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fp(id: &str, e: f64, n: f64, size: u32) -> Footprint {
        // Positions near the equator built from metres (1e-5 degrees ≈ 1.1 m) are not exact, so
        // these cases use the same centre or far-apart centres where IoU is 1 or 0 exactly.
        let c = LatLon::new(n / 111_000.0, e / 111_000.0);
        Footprint {
            id: id.into(),
            center: c,
            meters_per_pixel: 0.5,
            width_px: size,
            height_px: size,
        }
    }

    #[test]
    fn recall_and_ap_by_rank() {
        let r = ["x", "y", "t", "z"];
        assert_eq!(recall_at(&r, "t", 1), 0.0);
        assert_eq!(recall_at(&r, "t", 3), 1.0);
        assert_eq!(recall_at(&r, "t", 10), 1.0);
        assert!((average_precision(&r, "t") - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(average_precision(&r, "missing"), 0.0);
        assert_eq!(recall_at(&[], "t", 5), 0.0);
    }

    #[test]
    fn iou_of_nested_identical_and_disjoint_squares() {
        let a = fp("a", 0.0, 0.0, 200);
        let inner = fp("b", 0.0, 0.0, 100);
        assert!((iou(&a, &a) - 1.0).abs() < 1e-12);
        // A 50 m square inside a 100 m square: 2500 / 10000.
        assert!((iou(&a, &inner) - 0.25).abs() < 1e-12);
        assert_eq!(iou(&a, &fp("c", 5000.0, 0.0, 200)), 0.0);
        let ranked = [&inner, &a];
        assert_eq!(recall_iou_at(&ranked, &a, 1, 0.2), 1.0);
        assert_eq!(recall_iou_at(&ranked, &a, 1, 0.5), 0.0);
        assert_eq!(recall_iou_at(&ranked, &a, 2, 1.0), 1.0);
    }

    #[test]
    fn msr_counts_null_frames_as_failures() {
        let e = [Some(0.5), Some(4.0), None, Some(30.0)];
        assert_eq!(msr(&e, 1.0), 0.25);
        assert_eq!(msr(&e, 4.0), 0.5);
        assert_eq!(msr(&e, 100.0), 0.75);
        assert_eq!(msr(&[], 10.0), 0.0);
    }

    #[test]
    fn medians_and_aggregation_over_scenes() {
        let s = |r1: f64, gpe: Vec<Option<f64>>| SceneScore {
            recall: [r1, 1.0, 1.0],
            ap: r1,
            recall_iou: [[1.0; 5], [1.0; 5]],
            he_deg: gpe.iter().map(|g| g.map(|_| 2.0)).collect(),
            gpe_m: gpe,
        };
        let m = aggregate(&[
            s(1.0, vec![Some(1.0), Some(3.0)]),
            s(0.0, vec![Some(8.0), None]),
        ]);
        assert_eq!(m["r@1"], 0.5);
        assert_eq!(m["frames"], 4);
        assert_eq!(m["frames_localized"], 3);
        assert_eq!(m["gpe_m"]["median"], 3.0);
        assert_eq!(m["gpe_m"]["mean"], 4.0);
        assert_eq!(m["msr"]["5"], 0.5);
        assert_eq!(m["he_deg"]["median"], 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
