//! Worlds textured with a real orthophoto: the ground of the site is an 8-bit GeoTIFF the user
//! gives (for the benchmark, SpaceNet chips and QGIS's 3D test data), resampled true-north-up
//! onto the world's cells about the photo's centre; flat unless a terrain model is given, and
//! without buildings unless a raster of their heights is (the photo's own roofs, trees and
//! shadows are painted on the ground). The satellite sees it in another rendition: another photo
//! of the same place (another sensor or date), and a blur and gamma of its own.

use super::SynthError;
use super::world::World;
use crate::geo::LatLon;
use crate::scene::geotiff::{self, Ortho};
use serde::{Deserialize, Serialize};

/// Where a photo world's ground and its satellite rendition come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhotoWorld {
    /// The site's orthophoto (an 8-bit GeoTIFF, grey or RGB): the ground the UAV sees. The
    /// world is the largest square about its centre that it covers; its centre and side replace
    /// the config's `lat`, `lon` and `size_m`.
    pub ground: String,
    /// Another orthophoto of the same place that the satellite sees instead (its pixels are
    /// resampled onto the same cells); `None`: the ground's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub satellite: Option<String>,
    /// The ground's height: an 8-bit grey GeoTIFF, one metre per grey level (the encoding of
    /// QGIS's test DTM), smoothed over a few metres and placed so that the site's centre is at
    /// 0; `None`: flat.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub terrain: Option<String>,
    /// The buildings' heights above the ground: an 8-bit grey GeoTIFF, one metre per grey level
    /// (0: no building); `None`: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub buildings: Option<String>,
    /// The satellite rendition's Gaussian blur (σ in world cells) and gamma (> 1 darkens the
    /// mid-tones).
    #[serde(default)]
    pub blur_cells: f32,
    #[serde(default = "one")]
    pub gamma: f64,
}

fn one() -> f64 {
    1.0
}

impl PhotoWorld {
    /// A photo world over `ground`, its satellite the same photo unblurred.
    pub fn new(ground: impl Into<String>) -> PhotoWorld {
        PhotoWorld {
            ground: ground.into(),
            satellite: None,
            terrain: None,
            buildings: None,
            blur_cells: 0.0,
            gamma: 1.0,
        }
    }
}

/// A site read from its orthophoto.
pub struct Site {
    pub center: LatLon,
    /// The side of the square the photo covers (m).
    pub side_m: f64,
    ortho: Ortho,
    photo: PhotoWorld,
}

fn bad(field: &'static str, problem: String) -> SynthError {
    SynthError::Config { field, problem }
}

/// Reads the orthophoto at `path` (`field` names it in errors).
fn read(path: &str, field: &'static str) -> Result<Ortho, SynthError> {
    let bytes = std::fs::read(path).map_err(|e| bad(field, format!("{path}: {e}")))?;
    geotiff::read(&bytes, path).map_err(|e| bad(field, e.to_string()))
}

/// The site of `p`'s ground photo: its centre, and the side of the largest centred square inside
/// it (2 % margin for a UTM grid's convergence).
pub fn site(p: &PhotoWorld) -> Result<Site, SynthError> {
    let path = &p.ground;
    let ortho = read(path, "photo.ground")?;
    let g = &ortho.georef;
    let (w, h) = (f64::from(ortho.width), f64::from(ortho.height));
    let centre = g
        .to_latlon(g.pixel_to_map([w / 2.0, h / 2.0]))
        .map_err(|e| bad("photo.ground", format!("{path}: its centre: {e}")))?;
    let box_ = geotiff::extent(&ortho).map_err(|e| bad("photo.ground", e.to_string()))?;
    let (west, north) = crate::geo::east_north(centre, LatLon::new(box_.north, box_.west));
    let (east, south) = crate::geo::east_north(centre, LatLon::new(box_.south, box_.east));
    let side_m = 0.98 * (east - west).abs().min((north - south).abs());
    Ok(Site {
        center: centre,
        side_m,
        ortho,
        photo: p.clone(),
    })
}

/// The albedo of `n`×`n` cells of `cell_m` about `center` from `o` (row-major from the
/// north-west, as [`World`]'s); cells the photo does not cover take its mean colour.
fn albedo(o: &Ortho, center: LatLon, cell_m: f64, n: usize) -> Vec<[u8; 3]> {
    let (rgb, valid) = geotiff::resample_north_up(o, center, cell_m, n as u32);
    let px = |k: usize| [rgb[3 * k], rgb[3 * k + 1], rgb[3 * k + 2]];
    let covered: Vec<usize> = (0..n * n).filter(|&k| valid[k]).collect();
    let mean = [0, 1, 2].map(|c| {
        let s: f64 = covered.iter().map(|&k| f64::from(px(k)[c])).sum();
        (s / covered.len().max(1) as f64) as u8
    });
    (0..n * n)
        .map(|k| if valid[k] { px(k) } else { mean })
        .collect()
}

/// Heights of `n`×`n` cells of `cell_m` about `center` from the grey levels of `path` (one metre
/// a level; 0 where it has no data), `field` naming it in errors.
fn heights(
    path: &str,
    field: &'static str,
    center: LatLon,
    cell_m: f64,
    n: usize,
) -> Result<Vec<f32>, SynthError> {
    let o = read(path, field)?;
    let (grey, valid) = geotiff::resample_north_up(&o, center, cell_m, n as u32);
    if !valid.iter().any(|&v| v) {
        return Err(bad(field, format!("{path} does not cover the site")));
    }
    Ok((0..n * n)
        .map(|k| {
            if valid[k] {
                f32::from(grey[3 * k])
            } else {
                0.0
            }
        })
        .collect())
}

/// A cell this many metres above its ground, or more, is a building's.
const MIN_BUILDING_M: f32 = 1.0;
/// The terrain model is smoothed by a Gaussian of this σ (m): an 8-bit model's one-metre levels
/// would otherwise stand as terraces, drawn as walls along its contours in the UAV's frames.
const TERRAIN_SIGMA_M: f64 = 4.0;

/// `h` (`n`×`n` cells of 0–255 m) blurred by a Gaussian of `sigma` cells (image's box
/// approximation, which saturates f32 samples at 1: they are blurred as fractions of 255 m).
fn smoothed(h: Vec<f32>, n: usize, sigma: f32) -> Vec<f32> {
    let unit: Vec<f32> = h.iter().map(|v| v / 255.0).collect();
    let img = image::ImageBuffer::<image::Luma<f32>, Vec<f32>>::from_raw(n as u32, n as u32, unit)
        .expect("a square world's heights");
    let out = image::imageops::fast_blur(&img, sigma).into_raw();
    out.into_iter().map(|v| v * 255.0).collect()
}

impl Site {
    /// The world of this site at `cell_m` metres per cell: the photo's colours, on the terrain
    /// model when given (its height at the centre at 0), the buildings extruded when given.
    pub fn world(&self, seed: u64, cell_m: f64) -> Result<World, SynthError> {
        let p = &self.photo;
        let n = (self.side_m / cell_m).floor() as usize;
        let mut w = World::textured(seed, n, cell_m, albedo(&self.ortho, self.center, cell_m, n));
        if let Some(path) = &p.buildings {
            let tops = heights(path, "photo.buildings", self.center, cell_m, n)?;
            w.raise_buildings(&tops, MIN_BUILDING_M);
        }
        if let Some(path) = &p.terrain {
            let raw = heights(path, "photo.terrain", self.center, cell_m, n)?;
            let mut ground = smoothed(raw, n, (TERRAIN_SIGMA_M / cell_m) as f32);
            let centre = ground[(n / 2) * n + n / 2];
            ground.iter_mut().for_each(|g| *g -= centre);
            w = w.on_terrain(ground);
        }
        Ok(w)
    }
}

impl Site {
    /// The satellite's albedo of `w` (this site's world): the satellite photo's when given.
    pub fn satellite_albedo(&self, w: &World) -> Result<Option<Vec<[u8; 3]>>, SynthError> {
        let Some(path) = &self.photo.satellite else {
            return Ok(None);
        };
        let o = read(path, "photo.satellite")?;
        Ok(Some(albedo(&o, self.center, w.cell_m, w.n)))
    }

    /// The satellite rendition's blur and gamma applied to its orthophoto.
    pub fn render(&self, img: image::RgbImage) -> image::RgbImage {
        render(&self.photo, img)
    }
}

fn render(p: &PhotoWorld, img: image::RgbImage) -> image::RgbImage {
    let mut img = if p.blur_cells > 0.0 {
        image::imageops::blur(&img, p.blur_cells)
    } else {
        img
    };
    if p.gamma != 1.0 {
        let lut: Vec<u8> = (0..=255u8)
            .map(|v| (255.0 * (f64::from(v) / 255.0).powf(p.gamma)).round() as u8)
            .collect();
        img.pixels_mut()
            .for_each(|px| px.0 = px.0.map(|v| lut[usize::from(v)]));
    }
    img
}

/// Refuses a rendition that cannot be drawn.
pub fn check(p: &PhotoWorld) -> Result<(), SynthError> {
    if !(0.0..=50.0).contains(&p.blur_cells) {
        return Err(bad(
            "photo.blur_cells",
            format!("{} is not in [0, 50]", p.blur_cells),
        ));
    }
    if !(0.2..=5.0).contains(&p.gamma) {
        return Err(bad(
            "photo.gamma",
            format!("{} is not in [0.2, 5]", p.gamma),
        ));
    }
    Ok(())
}
