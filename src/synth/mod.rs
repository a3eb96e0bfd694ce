//! Synthetic scenes with exact ground truth: a procedural town ([`world`]), its satellite
//! gallery (tiles and an XYZ pyramid, with distractors from other seeds), and UAV clips rendered
//! along an orbit or a flyover ([`render`]), written in the scene format. The appearance gap
//! between gallery and clip (suns, shadows, season, roof tints, the satellite's resolution) and
//! the town's style are options ([`look`], [`world::Town`]).

mod light;
mod sources;
mod trajectory;
use trajectory::{look_centroid, trajectory};
pub mod look;
mod noise;
pub mod photo;
pub mod render;
#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests;
pub mod world;

pub use world::Town;

use crate::camera::{Camera, Radial, Vec3};
use crate::geo::{self, LatLon};
use crate::scene::{Frame, Gallery, GroundTruth, SCENE_FORMAT, Scene, Tile, TruePose};
use image::RgbImage;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use world::World;

/// The kind of UAV trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(not(target_arch = "wasm32"), derive(clap::ValueEnum))]
pub enum Trajectory {
    /// University-1652-style descending spiral around a target building.
    Orbit,
    /// A straight or curved pass over the town, looking ahead and down.
    Flyover,
}

/// Which side of the appearance gap has cast shadows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[cfg_attr(not(target_arch = "wasm32"), derive(clap::ValueEnum))]
pub enum Shadows {
    /// The UAV frames and the satellite tiles.
    #[default]
    Both,
    /// Only the satellite tiles: the UAV frames are lit without cast shadows.
    NoUav,
    /// Only the UAV frames: the satellite tiles have none.
    NoSatellite,
}

/// The gallery's vegetation against the clip's (the clip keeps the world's colours).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(not(target_arch = "wasm32"), derive(clap::ValueEnum))]
pub enum Season {
    #[default]
    Same,
    /// Lusher: grass, trees and fields greener in the gallery.
    Greener,
    /// Dry or autumn: grass, trees and fields browner in the gallery.
    Browner,
}

fn is_default<T: Default + PartialEq>(t: &T) -> bool {
    *t == T::default()
}

/// Everything that shapes a synthetic scene; the same config always gives the same files.
/// (The appearance options are left out of its JSON at their defaults, so a standard scene's
/// synth.json config, which the bench cache compares, is what it was before they existed.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    pub seed: u64,
    pub trajectory: Trajectory,
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub hfov_deg: f64,
    /// Geographic position of the world's centre.
    pub lat: f64,
    pub lon: f64,
    /// Side of the square world (m) and its cell size (m).
    pub size_m: f64,
    pub cell_m: f64,
    /// Start and end altitude of the clip (m above ground).
    pub alt_start_m: f64,
    pub alt_end_m: f64,
    /// Gallery tiles: size in pixels and metres per pixel; overlap is a quarter of a tile.
    pub tile_px: u32,
    pub tile_mpp: f64,
    /// Number of other-seed worlds that add distractor tiles.
    pub distractors: usize,
    /// Write the XYZ pyramid and `scene-xyz.json`.
    pub xyz: bool,
    /// Write the world as one UTM orthophoto, `ortho.tif`, and `scene-geotiff.json`.
    #[serde(default, skip_serializing_if = "is_default")]
    pub geotiff: bool,
    /// UAV image degradations: Gaussian noise (grey levels), blur (px), exposure jitter (stops).
    pub noise: f64,
    pub blur_px: f32,
    pub exposure_stops: f64,
    /// The town's style.
    #[serde(default, skip_serializing_if = "is_default")]
    pub town: Town,
    /// The satellite sun's azimuth minus the UAV sun's (°); `None`: seeded (35–105° apart).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sun_gap_deg: Option<f64>,
    /// The satellite sun's elevation (°); `None`: seeded (55–65°).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sat_sun_elevation_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "is_default")]
    pub shadows: Shadows,
    #[serde(default, skip_serializing_if = "is_default")]
    pub season: Season,
    /// The gallery's roofs' hue turned by this much (°).
    #[serde(default, skip_serializing_if = "is_default")]
    pub roof_hue_deg: f64,
    /// The orbit's radius at the first and last frame (m); `None`: 200 → 130.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orbit_radius_m: Option<[f64; 2]>,
    /// The terrain's relief (m): a hill and a valley across the site; flat at 0.
    #[serde(default, skip_serializing_if = "is_default")]
    pub relief_m: f64,
    /// The UAV camera's lens distortion (written to the scene's `camera.distortion`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<Radial>,
    /// A world textured with a real orthophoto (its centre and side replace `lat`, `lon` and
    /// `size_m`); `None`: the procedural town.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub photo: Option<photo::PhotoWorld>,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            seed: 1,
            trajectory: Trajectory::Orbit,
            frames: 16,
            width: 640,
            height: 480,
            hfov_deg: 60.0,
            lat: 30.52151,
            lon: 114.35712,
            size_m: 600.0,
            cell_m: 0.25,
            alt_start_m: 250.0,
            alt_end_m: 120.0,
            tile_px: 512,
            tile_mpp: 0.25,
            distractors: 1,
            xyz: true,
            geotiff: false,
            noise: 0.0,
            blur_px: 0.0,
            exposure_stops: 0.0,
            town: Town::Standard,
            sun_gap_deg: None,
            sat_sun_elevation_deg: None,
            shadows: Shadows::Both,
            season: Season::Same,
            roof_hue_deg: 0.0,
            orbit_radius_m: None,
            relief_m: 0.0,
            distortion: None,
            photo: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("synth config: {field}: {problem}")]
    Config {
        field: &'static str,
        problem: String,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Image {
        path: PathBuf,
        source: image::ImageError,
    },
}

/// What [`generate`] made.
pub struct Synthesized {
    pub scene: Scene,
    /// The exact camera of every frame, in the world frame (east/north/up metres from the centre).
    pub cameras: Vec<Camera>,
    pub world: World,
    pub origin: LatLon,
    /// Per-stage wall-clock milliseconds.
    pub timings_ms: Vec<(&'static str, f64)>,
}

impl SynthConfig {
    fn check(&self) -> Result<(), SynthError> {
        let bad = |field, problem: String| Err(SynthError::Config { field, problem });
        if self.frames < 2 || self.frames > 500 {
            return bad("frames", format!("{} is not in 2..=500", self.frames));
        }
        if self.width < 16 || self.height < 16 || self.width > 4096 || self.height > 4096 {
            return bad(
                "width/height",
                format!("{}×{} is not within 16..=4096", self.width, self.height),
            );
        }
        if !(10.0..=150.0).contains(&self.hfov_deg) {
            return bad("hfov_deg", format!("{} is not in [10, 150]", self.hfov_deg));
        }
        if let Some(d) = self.distortion {
            let corner =
                crate::reconstruct::Intrinsics::from_hfov(self.width, self.height, self.hfov_deg)
                    .corner_radius(self.width, self.height);
            d.check(corner).or_else(|why| bad("distortion", why))?;
        }
        if let Some(p) = &self.photo {
            photo::check(p)?;
            if self.town != Town::Standard {
                return bad("town", "a photo world has no town style".into());
            }
        }
        if !(0.0..=200.0).contains(&self.relief_m) {
            return bad("relief_m", format!("{} is not in [0, 200]", self.relief_m));
        }
        if !(100.0..=3000.0).contains(&self.size_m) || !(0.05..=2.0).contains(&self.cell_m) {
            return bad(
                "size_m/cell_m",
                format!(
                    "{} m at {} m/cell is out of range",
                    self.size_m, self.cell_m
                ),
            );
        }
        if self.tile_mpp <= 0.0 || f64::from(self.tile_px) * self.tile_mpp > self.size_m {
            return bad(
                "tile_px/tile_mpp",
                "tiles must be positive and smaller than the world".into(),
            );
        }
        if !(20.0..=1000.0).contains(&self.alt_start_m)
            || !(20.0..=1000.0).contains(&self.alt_end_m)
        {
            return bad(
                "alt_start_m/alt_end_m",
                "altitudes must be in [20, 1000] m".into(),
            );
        }
        geo::to_utm(LatLon::new(self.lat, self.lon)).map_err(|e| SynthError::Config {
            field: "lat/lon",
            problem: e.to_string(),
        })?;
        self.check_look()
    }

    fn check_look(&self) -> Result<(), SynthError> {
        let bad = |field, problem: String| Err(SynthError::Config { field, problem });
        if !self.sun_gap_deg.unwrap_or(0.0).is_finite() || !self.roof_hue_deg.is_finite() {
            return bad("sun_gap_deg/roof_hue_deg", "must be finite".into());
        }
        if let Some(e) = self
            .sat_sun_elevation_deg
            .filter(|e| !(5.0..=90.0).contains(e))
        {
            return bad("sat_sun_elevation_deg", format!("{e} is not in [5, 90]"));
        }
        if let Some(r) = self
            .orbit_radius_m
            .filter(|r| r.iter().any(|r| !(20.0..=2000.0).contains(r)))
        {
            return bad(
                "orbit_radius_m",
                format!("{r:?} is not within [20, 2000] m"),
            );
        }
        Ok(())
    }
}

/// A generated scene's files by their path relative to the scene folder.
pub type Files = std::collections::BTreeMap<String, Vec<u8>>;

/// Generates the world, gallery and clip of `cfg` and writes them into `out` as a scene.
pub fn generate(cfg: &SynthConfig, out: &Path) -> Result<Synthesized, SynthError> {
    let (s, files) = generate_files(cfg)?;
    for (rel, bytes) in &files {
        let path = out.join(rel);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| SynthError::Io {
                path: dir.into(),
                source,
            })?;
        }
        std::fs::write(&path, bytes).map_err(|source| SynthError::Io { path, source })?;
    }
    Ok(s)
}

/// Generates the scene of `cfg` in memory (what [`generate`] writes; a browser uses it as is).
pub fn generate_files(cfg: &SynthConfig) -> Result<(Synthesized, Files), SynthError> {
    cfg.check()?;
    let given = cfg;
    let mut laps = crate::timings::Laps::after(Vec::new());
    let site = cfg.photo.as_ref().map(photo::site).transpose()?;
    let placed;
    let cfg = match &site {
        Some(s) => {
            placed = SynthConfig {
                lat: s.center.lat,
                lon: s.center.lon,
                size_m: s.side_m,
                ..cfg.clone()
            };
            placed.check()?;
            &placed
        }
        None => cfg,
    };
    let mut files = Files::new();
    let out = &mut files;
    let origin = LatLon::new(cfg.lat, cfg.lon);
    let world = match &site {
        Some(s) => s.world(cfg.seed, cfg.cell_m)?,
        None => World::generate_town(cfg.seed, cfg.size_m, cfg.cell_m, cfg.town),
    }
    .with_relief(cfg.relief_m);
    laps.lap("world");
    let (uav_deg, sat_deg) = look::sun_angles(cfg);
    let sat_sun = light::sun(sat_deg[0], sat_deg[1]);
    let ortho = satellite_look(&world, cfg, sat_sun, site.as_ref())?;
    laps.lap("satellite look");
    let tiles = gallery_tiles(&ortho, &world, cfg, (origin, sat_sun), out)?;
    laps.lap("gallery tiles");
    let cameras = trajectory(&world, cfg);
    let (frames, truth, mut thumbs) = uav_frames(&world, &cameras, cfg, (origin, uav_deg), out)?;
    laps.lap("UAV frames");

    let look = look_centroid(&world, &cameras);
    let own: Vec<(String, LatLon)> = tiles
        .iter()
        .filter(|t| !t.id.starts_with('d'))
        .map(|t| (t.id.clone(), t.center))
        .collect();
    let scene = Scene {
        format: SCENE_FORMAT.into(),
        name: scene_name(cfg),
        frames,
        video: None,
        camera: Some(crate::scene::Camera {
            hfov_deg: Some(cfg.hfov_deg),
            distortion: cfg.distortion,
        }),
        gallery: Gallery::Tiles { tiles },
        ground_truth: Some(GroundTruth {
            tile_id: nearest(&own, origin, look),
            frames: truth,
        }),
        gnss: None,
    };
    write(out, "scene.json", scene.to_json().into_bytes());
    contact_sheet(&scene, &mut thumbs, out)?;
    sources::variant_scenes(&scene, &ortho, &world, cfg, (origin, look), out, &mut laps)?;
    let truth = truth_json(given, origin, &world, (uav_deg, sat_deg), &cameras);
    write(out, "synth.json", truth.into_bytes());
    let s = Synthesized {
        scene,
        cameras,
        world,
        origin,
        timings_ms: laps.timings,
    };
    Ok((s, files))
}

/// synth.json: the configuration, the world's frame and grid, the suns and the true cameras.
fn truth_json(
    given: &SynthConfig,
    origin: LatLon,
    world: &World,
    (uav_deg, sat_deg): ([f64; 2], [f64; 2]),
    cameras: &[Camera],
) -> String {
    let truth_file = serde_json::json!({
        "config": given,
        "origin": origin,
        "world": {"size_m": world.size_m(), "cell_m": world.cell_m, "frame": "east/north/up metres from origin",
            "town": given.town, "grid_angle_deg": world.angle.to_degrees(), "block_pitch_m": [world.pitch_m.0, world.pitch_m.1]},
        "suns": {"uav": {"azimuth_deg": uav_deg[0], "elevation_deg": uav_deg[1]},
            "satellite": {"azimuth_deg": sat_deg[0], "elevation_deg": sat_deg[1]}},
        "cameras": cameras.iter().map(|c| serde_json::json!({
            "K": c.k(), "center": c.center, "right": c.right, "down": c.down, "forward": c.forward,
        })).collect::<Vec<_>>(),
    });
    serde_json::to_string_pretty(&truth_file).unwrap_or_default()
}

/// The site's gallery tiles cut from `ortho`, then each distractor town's, lit by the
/// satellite's sun, 3 km apart east of the site.
fn gallery_tiles(
    ortho: &RgbImage,
    world: &World,
    cfg: &SynthConfig,
    (origin, sat_sun): (LatLon, Vec3),
    out: &mut Files,
) -> Result<Vec<Tile>, SynthError> {
    let mut tiles = write_tiles(ortho, world, cfg, origin, "", [0.0, 0.0], out)?;
    for k in 0..cfg.distractors {
        let other = World::generate_town(
            cfg.seed.wrapping_add(1000 * (k as u64 + 1)),
            (cfg.size_m / 2.0).max(f64::from(cfg.tile_px) * cfg.tile_mpp * 1.8),
            cfg.cell_m,
            cfg.town,
        );
        let o = satellite_look(&other, cfg, sat_sun, None)?;
        let shift = [3000.0 * (k as f64 + 1.0), -1500.0];
        let prefix = format!("d{}_", k + 1);
        tiles.extend(write_tiles(&o, &other, cfg, origin, &prefix, shift, out)?);
    }
    Ok(tiles)
}

/// The clip: each camera's frame rendered under the UAV's sun and degraded, its true pose, and
/// up to 8 of the frames for the contact sheet.
#[allow(clippy::type_complexity)]
fn uav_frames(
    world: &World,
    cameras: &[Camera],
    cfg: &SynthConfig,
    (origin, uav_deg): (LatLon, [f64; 2]),
    out: &mut Files,
) -> Result<(Vec<Frame>, Vec<TruePose>, Vec<(RgbImage, bool)>), SynthError> {
    let pyr = render::MaxPyramid::new(world);
    let uav_sun = light::sun(uav_deg[0], uav_deg[1]);
    let shadow = look::shadows(world, uav_sun, cfg.shadows.cast().0);
    let light = render::Light {
        sun: uav_sun,
        shadow: &shadow,
    };
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    let mut thumbs = Vec::new();
    for (k, cam) in cameras.iter().enumerate() {
        let r = render::render(world, &pyr, &light, cam);
        let img = degrade(r.rgb, cfg, k);
        let rel = format!("frames/{k:03}.jpg");
        save_jpeg(out, &img, &rel, 92)?;
        if k % cameras.len().div_ceil(8).max(1) == 0 && thumbs.len() < 8 {
            thumbs.push((img.clone(), false));
        }
        frames.push(Frame {
            image: rel,
            t: Some(k as f64 * 0.5),
        });
        let p = geo::from_east_north(origin, cam.center[0], cam.center[1]);
        let (heading, pitch) = cam.heading_pitch();
        truth.push(TruePose {
            lat: p.lat,
            lon: p.lon,
            alt_m: cam.center[2],
            heading_deg: heading,
            pitch_deg: pitch,
            roll_deg: 0.0,
        });
    }
    Ok((frames, truth, thumbs))
}

/// `town-0001-orbit` and the like.
fn scene_name(cfg: &SynthConfig) -> String {
    let town = match cfg.town {
        _ if cfg.photo.is_some() => "photo",
        Town::Standard => "town",
        Town::Grid => "grid",
        Town::Suburb => "suburb",
    };
    let trajectory = match cfg.trajectory {
        Trajectory::Orbit => "orbit",
        Trajectory::Flyover => "flyover",
    };
    format!("{town}-{:04}-{trajectory}", cfg.seed)
}

/// The id of the tile (of `(id, centre)`) whose centre is nearest `look` (east/north metres
/// from `origin`); empty when there is none.
fn nearest(tiles: &[(String, LatLon)], origin: LatLon, look: [f64; 2]) -> String {
    let dist = |c: LatLon| {
        let (e, n) = geo::east_north(origin, c);
        (e - look[0]).hypot(n - look[1])
    };
    tiles
        .iter()
        .min_by(|a, b| dist(a.1).total_cmp(&dist(b.1)))
        .map(|t| t.0.clone())
        .unwrap_or_default()
}

/// contact.jpg: `thumbs` (frames), then the true tile (framed) and the other tiles of the site.
fn contact_sheet(
    scene: &Scene,
    thumbs: &mut Vec<(RgbImage, bool)>,
    out: &mut Files,
) -> Result<(), SynthError> {
    let Gallery::Tiles { tiles } = &scene.gallery else {
        return Ok(());
    };
    let gt = &scene
        .ground_truth
        .as_ref()
        .map(|g| g.tile_id.clone())
        .unwrap_or_default();
    let mut site: Vec<&Tile> = tiles.iter().filter(|t| !t.id.starts_with('d')).collect();
    site.sort_by_key(|t| t.id != *gt);
    for t in site.into_iter().take(8) {
        let bytes = out.get(&t.image).map(Vec::as_slice).unwrap_or_default();
        let img = image::load_from_memory(bytes).map_err(|source| SynthError::Image {
            path: t.image.clone().into(),
            source,
        })?;
        thumbs.push((img.to_rgb8(), t.id == *gt));
    }
    let sheet = crate::sheet::contact_sheet(thumbs, 200, 8);
    save_jpeg(out, &sheet, "contact.jpg", 85)?;
    Ok(())
}

/// The satellite orthophoto of `w`: the gallery's season and roof tints, lit by the satellite's
/// sun, with its cast shadows unless the config leaves them out.
/// The satellite's orthophoto of `w`: its season and roof tints, or a photo world's rendition.
fn satellite_look(
    w: &World,
    cfg: &SynthConfig,
    sun: Vec3,
    site: Option<&photo::Site>,
) -> Result<RgbImage, SynthError> {
    let albedo = match site {
        Some(s) => s.satellite_albedo(w)?,
        None => look::satellite_albedo(w, cfg.season, cfg.roof_hue_deg),
    };
    let shadow = look::shadows(w, sun, cfg.shadows.cast().1);
    let albedo = albedo.as_deref().unwrap_or(&w.albedo);
    let img = light::satellite_ortho(w, albedo, &shadow, sun, [1.04, 1.0, 0.93], 0.06, 0.7);
    Ok(match site {
        Some(s) => s.render(img),
        None => img,
    })
}

fn write(out: &mut Files, rel: &str, bytes: Vec<u8>) {
    out.insert(rel.into(), bytes);
}

fn save_jpeg(out: &mut Files, img: &RgbImage, rel: &str, quality: u8) -> Result<(), SynthError> {
    let mut buf = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality)
        .encode_image(img)
        .map_err(|source| SynthError::Image {
            path: rel.into(),
            source,
        })?;
    write(out, rel, buf);
    Ok(())
}

/// Bilinear sample of the ortho image at world point (x, y); farmland outside.
fn ortho_at(ortho: &RgbImage, w: &World, x: f64, y: f64) -> [u8; 3] {
    let half = w.size_m() / 2.0;
    let (fx, fy) = ((x + half) / w.cell_m - 0.5, (half - y) / w.cell_m - 0.5);
    let n = w.n as f64;
    if fx < 0.0 || fy < 0.0 || fx > n - 1.0 || fy > n - 1.0 {
        return w.farmland(x, y).map(|v| v.clamp(0.0, 255.0) as u8);
    }
    let (i, j) = (fx.floor() as u32, fy.floor() as u32);
    let (a, b) = (fx - f64::from(i), fy - f64::from(j));
    let (i1, j1) = ((i + 1).min(w.n as u32 - 1), (j + 1).min(w.n as u32 - 1));
    let p = |i, j| ortho.get_pixel(i, j).0.map(f64::from);
    let (p00, p10, p01, p11) = (p(i, j), p(i1, j), p(i, j1), p(i1, j1));
    [0, 1, 2].map(|c| {
        let v = p00[c] * (1.0 - a) * (1.0 - b)
            + p10[c] * a * (1.0 - b)
            + p01[c] * (1.0 - a) * b
            + p11[c] * a * b;
        v.round().clamp(0.0, 255.0) as u8
    })
}

/// The ortho image over a square pixel of side `px_m` (m) centred at (x, y): the bilinear sample
/// at its centre when the pixel is no larger than a cell, else the mean of k × k bilinear samples
/// spread over it (a box filter: a coarser satellite resampled from the world's cells).
fn ortho_px(ortho: &RgbImage, w: &World, x: f64, y: f64, px_m: f64) -> [u8; 3] {
    let k = (px_m / w.cell_m - 1e-9).ceil().max(1.0) as usize;
    if k == 1 {
        return ortho_at(ortho, w, x, y);
    }
    let mut sum = [0.0f64; 3];
    for j in 0..k {
        for i in 0..k {
            let off = |q: usize| ((q as f64 + 0.5) / k as f64 - 0.5) * px_m;
            let p = ortho_at(ortho, w, x + off(i), y - off(j));
            (0..3).for_each(|c| sum[c] += f64::from(p[c]));
        }
    }
    sum.map(|v| (v / (k * k) as f64).round() as u8)
}

/// North-up tiles on a grid with a quarter-tile overlap, centred on the world; `shift` (m) moves
/// their stated positions (distractors are placed away from the true site).
fn write_tiles(
    ortho: &RgbImage,
    w: &World,
    cfg: &SynthConfig,
    origin: LatLon,
    prefix: &str,
    shift: [f64; 2],
    out: &mut Files,
) -> Result<Vec<Tile>, SynthError> {
    let side = f64::from(cfg.tile_px) * cfg.tile_mpp;
    let stride = side * 0.75;
    let count = ((w.size_m() - side) / stride).floor() as usize + 1;
    let start = -(stride * (count - 1) as f64) / 2.0;
    let mut tiles = Vec::new();
    for r in 0..count {
        for c in 0..count {
            let (cx, cy) = (start + c as f64 * stride, -start - r as f64 * stride);
            let t = f64::from(cfg.tile_px) / 2.0;
            let img = RgbImage::from_fn(cfg.tile_px, cfg.tile_px, |a, b| {
                let x = cx + (f64::from(a) + 0.5 - t) * cfg.tile_mpp;
                let y = cy - (f64::from(b) + 0.5 - t) * cfg.tile_mpp;
                image::Rgb(ortho_px(ortho, w, x, y, cfg.tile_mpp))
            });
            let id = format!("{prefix}s{}_{r:02}_{c:02}", w.seed);
            let rel = format!("gallery/{id}.jpg");
            save_jpeg(out, &img, &rel, 80)?;
            tiles.push(Tile {
                id,
                image: rel,
                center: geo::from_east_north(origin, cx + shift[0], cy + shift[1]),
                meters_per_pixel: cfg.tile_mpp,
            });
        }
    }
    Ok(tiles)
}

/// UAV sensor effects: exposure jitter, blur and noise, deterministic per frame.
fn degrade(img: RgbImage, cfg: &SynthConfig, k: usize) -> RgbImage {
    let gain =
        (2f64).powf(cfg.exposure_stops * (2.0 * noise::hash(cfg.seed ^ 0xe4, k as i64, 0) - 1.0));
    let mut img = if cfg.blur_px > 0.0 {
        image::imageops::blur(&img, cfg.blur_px)
    } else {
        img
    };
    if gain != 1.0 || cfg.noise > 0.0 {
        for (x, y, p) in img.enumerate_pixels_mut() {
            for c in 0..3 {
                // Sum of uniforms: a cheap, deterministic near-Gaussian.
                let g: f64 = (0..4)
                    .map(|q| {
                        noise::hash(
                            cfg.seed ^ 0x9a,
                            (k * 3 + c) as i64 * 65_536 + i64::from(x),
                            i64::from(y) * 4 + q,
                        )
                    })
                    .sum::<f64>()
                    - 2.0;
                let v = f64::from(p.0[c]) * gain + cfg.noise * g * 1.732;
                p.0[c] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    img
}
