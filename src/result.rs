//! The result format (`uavloc-result/1`): what the localizer answers for a scene.

use crate::format::{FormatErrors, Problems, parse_json};
use crate::geo::LatLon;
use crate::scene::Scene;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub const RESULT_FORMAT: &str = "uavloc-result/1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocResult {
    pub format: String,
    pub scene: String,
    pub engine: String,
    /// Gallery candidates, best first.
    pub retrieval: Vec<Ranked>,
    /// One per scene frame, in scene order.
    pub frames: Vec<FramePose>,
    #[serde(default)]
    pub timings_ms: BTreeMap<String, f64>,
    /// The same time by the pipeline's stages, in its order ([`crate::timings::stages`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stages: Vec<crate::timings::StageTime>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ranked {
    pub tile_id: String,
    pub score: f64,
}

/// A frame's estimated camera centre and heading; `lat`/`lon` null when not localized.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FramePose {
    pub image: String,
    pub lat: Option<f64>,
    pub lon: Option<f64>,
    #[serde(default)]
    pub heading_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl FramePose {
    /// The estimated position, if the frame was localized.
    pub fn position(&self) -> Option<LatLon> {
        Some(LatLon::new(self.lat?, self.lon?))
    }
}

impl LocResult {
    /// Parses a result and checks it against the scene it answers.
    pub fn from_json(text: &str, file: &str, scene: &Scene) -> Result<LocResult, FormatErrors> {
        let r: LocResult = parse_json(text, file)?;
        let mut p = Problems::new(file);
        p.check(r.format == RESULT_FORMAT, "format", || {
            format!("{:?} is not {RESULT_FORMAT:?}", r.format)
        });
        p.check(r.frames.len() == scene.frames.len(), "frames", || {
            format!(
                "has {} entries; the scene has {} frames",
                r.frames.len(),
                scene.frames.len()
            )
        });
        p.check(r.scene == scene.name, "scene", || {
            format!("{:?} is not this scene ({:?})", r.scene, scene.name)
        });
        p.check(!r.retrieval.is_empty(), "retrieval", || {
            "is empty; a result ranks at least the top 10 candidates (or all, if fewer)".into()
        });
        for (i, x) in r.retrieval.iter().enumerate() {
            p.check(x.score.is_finite(), format!("retrieval[{i}].score"), || {
                format!("{} is not finite", x.score)
            });
        }
        for (i, f) in r.frames.iter().enumerate() {
            let k = |n: &str| format!("frames[{i}].{n}");
            if let Some(want) = scene.frames.get(i) {
                p.check(f.image == want.image, k("image"), || {
                    format!("{:?} is not the scene's {:?}", f.image, want.image)
                });
            }
            match (f.lat, f.lon) {
                (Some(lat), Some(lon)) => {
                    p.number(lat, -90.0..=90.0, k("lat"));
                    p.number(lon, -180.0..=180.0, k("lon"));
                }
                (None, None) => {}
                _ => p.add(
                    k("lat"),
                    "lat and lon must both be numbers or both null".to_string(),
                ),
            }
            if let Some(h) = f.heading_deg {
                p.number(h, -360.0..=720.0, k("heading_deg"));
            }
            if let Some(c) = f.confidence {
                p.number(c, 0.0..=1.0, k("confidence"));
            }
        }
        p.finish()?;
        Ok(r)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a result always serialises")
    }
}
