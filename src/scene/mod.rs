//! The scene format (`uavloc-scene/1`, docs/SCENE_FORMAT.md): one localization problem.
//!
//! [`Scene::from_json`] parses and checks the structure (no file access, so the browser can use
//! it); [`load_from`] (and [`load`], a folder natively) also resolves the paths against the scene's
//! files and decodes the images.

pub mod archive;
mod check;
pub mod exif;
mod files;
pub mod geotiff;
mod remote;
pub mod srt;
pub mod wms;
pub mod xyz;

use crate::format::{FormatErrors, parse_json};
use crate::geo::{BBox, LatLon};
use serde::{Deserialize, Serialize};

#[cfg(not(target_arch = "wasm32"))]
pub use files::{Folder, load, read_regular};
pub use files::{
    LoadedScene, MAX_FILE_BYTES, MAX_IMAGE_PIXELS, MIN_FRAME_SIDE, Memory, SceneFiles, decode,
    load_from,
};
pub use remote::HttpFile;
#[cfg(not(target_arch = "wasm32"))]
use remote::http_get;

/// Whether a scene path is an `http(s)://` URL (fetched) rather than a file of the scene.
pub fn is_http(url: &str) -> bool {
    url.starts_with("http://") || url.starts_with("https://")
}

/// The `format` value of a scene file.
pub const SCENE_FORMAT: &str = "uavloc-scene/1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub format: String,
    pub name: String,
    #[serde(default)]
    pub frames: Vec<Frame>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<Camera>,
    pub gallery: Gallery,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth: Option<GroundTruth>,
    /// The drone's own positions of the frames (docs/FORMAT_EXTENSIONS.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gnss: Option<Gnss>,
}

/// One UAV image, in flight order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Frame {
    pub image: String,
    /// Seconds since the first frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
}

/// An optional camera prior.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hfov_deg: Option<f64>,
    /// The lens's radial distortion (docs/FORMAT_EXTENSIONS.md); estimated when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<crate::camera::Radial>,
}

/// A georeferenced, north-up satellite image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tile {
    pub id: String,
    pub image: String,
    pub center: LatLon,
    pub meters_per_pixel: f64,
}

/// A slippy-map source cut into square candidates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct XyzSource {
    pub url: String,
    pub zoom: u32,
    pub bbox: BBox,
    pub crop_px: u32,
    pub stride_px: u32,
}

/// An orthophoto (a GeoTIFF or COG among the scene's files) cut into square north-up
/// candidates (scene/geotiff/cut.rs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeotiffSource {
    pub url: String,
    pub crop_px: u32,
    pub stride_px: u32,
    /// The part of the orthophoto to search (all of it when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bbox: Option<BBox>,
    /// The candidates' ground resolution (the file's own at its centre when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub meters_per_pixel: Option<f64>,
}

/// An OGC WMS endpoint asked for each candidate (scene/wms.rs): squares of `crop_px` at
/// `meters_per_pixel` every `stride_px` over `bbox`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WmsSource {
    /// The endpoint (`https://…/wms`, with any query parameters of its own).
    pub url: String,
    /// `LAYERS`, comma-separated.
    pub layers: String,
    #[serde(default)]
    pub styles: String,
    /// EPSG:3857, EPSG:4326 or CRS:84.
    #[serde(default = "WmsSource::default_crs")]
    pub crs: String,
    #[serde(default = "WmsSource::default_format")]
    pub format: String,
    /// "1.3.0" or "1.1.1".
    #[serde(default = "WmsSource::default_version")]
    pub version: String,
    pub bbox: BBox,
    pub crop_px: u32,
    pub stride_px: u32,
    pub meters_per_pixel: f64,
}

impl WmsSource {
    fn default_crs() -> String {
        "EPSG:3857".into()
    }
    fn default_format() -> String {
        "image/png".into()
    }
    fn default_version() -> String {
        "1.3.0".into()
    }
}

/// The satellite gallery to search.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Gallery {
    Tiles { tiles: Vec<Tile> },
    Xyz(XyzSource),
    Geotiff(GeotiffSource),
    Wms(WmsSource),
}

/// By hand rather than derived: serde's internally tagged enums buffer their content and lose
/// the path of an error inside it, so a bad field of one tile was reported as `gallery` alone.
/// Here the variant is read with its own path, which the message carries (`tiles[3].colour`).
impl<'de> Deserialize<'de> for Gallery {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Tiles {
            tiles: Vec<Tile>,
        }
        fn inner<T: serde::de::DeserializeOwned, E: Error>(v: serde_json::Value) -> Result<T, E> {
            serde_path_to_error::deserialize(v).map_err(|e| {
                let path = e.path().to_string();
                match path.as_str() {
                    "." => E::custom(e.into_inner()),
                    _ => E::custom(format!("{path}: {}", e.into_inner())),
                }
            })
        }
        let serde_json::Value::Object(mut map) = serde_json::Value::deserialize(d)? else {
            return Err(D::Error::custom("expected an object with a \"kind\""));
        };
        let kind = map.remove("kind");
        match kind.as_ref().and_then(|k| k.as_str()) {
            Some("tiles") => Ok(Gallery::Tiles {
                tiles: inner::<Tiles, _>(map.into())?.tiles,
            }),
            Some("xyz") => Ok(Gallery::Xyz(inner(map.into())?)),
            Some("geotiff") => Ok(Gallery::Geotiff(inner(map.into())?)),
            Some("wms") => Ok(Gallery::Wms(inner(map.into())?)),
            _ => Err(D::Error::custom(format!(
                "kind: {} is not \"tiles\", \"xyz\", \"geotiff\" or \"wms\"",
                kind.map_or("missing".into(), |k| k.to_string())
            ))),
        }
    }
}

/// The truth, for evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundTruth {
    pub tile_id: String,
    pub frames: Vec<TruePose>,
}

/// A frame's true camera centre and orientation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TruePose {
    pub lat: f64,
    pub lon: f64,
    pub alt_m: f64,
    pub heading_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
}

/// The drone's GNSS positions of the frames (its photos' EXIF, its flight log): a reference to
/// score against and to draw, not exact truth (consumer GNSS is off by metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gnss {
    /// Where the positions came from, in words (`DJI_0001.SRT`, "the photos' EXIF GPS").
    pub source: String,
    /// One per scene frame; `null` where the source has no position.
    pub frames: Vec<Option<GnssFix>>,
}

/// One GNSS position. `alt_m` as the source gives it: above sea level from EXIF, above the
/// take-off point from a DJI log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssFix {
    pub lat: f64,
    pub lon: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alt_m: Option<f64>,
}

impl TruePose {
    pub fn position(&self) -> LatLon {
        LatLon::new(self.lat, self.lon)
    }
}

impl Scene {
    /// Parses a scene and checks everything that needs no file access. `file` names the source
    /// in error messages.
    pub fn from_json(text: &str, file: &str) -> Result<Scene, FormatErrors> {
        let scene: Scene = parse_json(text, file)?;
        check::structure(&scene, file)?;
        Ok(scene)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a scene always serialises")
    }

    /// Every gallery candidate with its footprint. A `tiles` gallery needs each image's size
    /// (`tile_size`), a `geotiff` gallery its decoded orthophoto (`ortho`); an `xyz` gallery's
    /// candidates are cut as the spec says.
    pub fn footprints(
        &self,
        tile_size: impl Fn(usize, &Tile) -> Result<(u32, u32), String>,
        ortho: Option<&geotiff::Ortho>,
    ) -> Result<Vec<Footprint>, FormatErrors> {
        let mut p = crate::format::Problems::new("scene.json");
        let out = match &self.gallery {
            Gallery::Tiles { tiles } => tiles
                .iter()
                .enumerate()
                .filter_map(|(i, t)| match tile_size(i, t) {
                    Ok((w, h)) => Some(Footprint {
                        id: t.id.clone(),
                        center: t.center,
                        meters_per_pixel: t.meters_per_pixel,
                        width_px: w,
                        height_px: h,
                    }),
                    Err(e) => {
                        p.add(format!("gallery.tiles[{i}].image"), e);
                        None
                    }
                })
                .collect(),
            Gallery::Xyz(src) => xyz::candidates(src).unwrap_or_else(|e| {
                p.add("gallery", e.to_string());
                Vec::new()
            }),
            Gallery::Wms(src) => wms::candidates(src).unwrap_or_else(|e| {
                p.add("gallery", e.to_string());
                Vec::new()
            }),
            Gallery::Geotiff(src) => match ortho.map(|o| geotiff::candidates(src, o)) {
                Some(Ok(c)) => c,
                Some(Err(e)) => {
                    p.add("gallery", e.to_string());
                    Vec::new()
                }
                None => {
                    p.add("gallery.url", format!("{:?} was not read", src.url));
                    Vec::new()
                }
            },
        };
        p.finish().map(|_| out)
    }
}

/// A candidate's id and ground footprint: `width_px`·mpp by `height_px`·mpp metres, axis-aligned
/// (east/north), around `center`.
#[derive(Debug, Clone, PartialEq)]
pub struct Footprint {
    pub id: String,
    pub center: LatLon,
    pub meters_per_pixel: f64,
    pub width_px: u32,
    pub height_px: u32,
}
