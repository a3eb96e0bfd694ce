//! The world's imagery as the gallery sources a user brings: an XYZ pyramid of Web Mercator
//! tiles and one UTM orthophoto GeoTIFF.

use super::{Files, SynthConfig, SynthError, World, nearest, ortho_px, save_jpeg, write};
use crate::geo::{self, LatLon};
use crate::scene::{Gallery, GeotiffSource, GroundTruth, Scene, XyzSource};
use crate::timings::Laps;
use image::RgbImage;

/// The world as one orthophoto on the UTM grid of its zone (turned from the world's north by
/// the meridians' convergence, as a real one is) at the gallery's resolution, as GeoTIFF
/// bytes with the source that cuts it.
fn write_geotiff(
    ortho: &RgbImage,
    w: &World,
    cfg: &SynthConfig,
    origin: LatLon,
) -> Result<(GeotiffSource, Vec<u8>), SynthError> {
    let cfg_err = |e: geo::GeoError| SynthError::Config {
        field: "lat/lon",
        problem: e.to_string(),
    };
    let zone = geo::UtmZone::of(origin).map_err(cfg_err)?;
    let half = w.size_m() / 2.0;
    let mut corners = Vec::new();
    for (e, n) in [(-half, -half), (half, -half), (-half, half), (half, half)] {
        corners.push(geo::to_utm_in(geo::from_east_north(origin, e, n), zone).map_err(cfg_err)?);
    }
    let min = |f: fn(&geo::Utm) -> f64| corners.iter().map(f).fold(f64::INFINITY, f64::min);
    let max = |f: fn(&geo::Utm) -> f64| corners.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
    let (e0, n1) = (min(|u| u.easting), max(|u| u.northing));
    let mpp = cfg.tile_mpp;
    let width = ((max(|u| u.easting) - e0) / mpp).ceil() as u32;
    let height = ((n1 - min(|u| u.northing)) / mpp).ceil() as u32;
    // The world position of each pixel, through the UTM grid every 64 pixels.
    let world_at = geo::GridMap::new(width, height, 64, |x, y| {
        let u = geo::Utm {
            zone,
            easting: e0 + x * mpp,
            northing: n1 - y * mpp,
        };
        let (e, n) = geo::east_north(origin, geo::from_utm(u).ok()?);
        Some([e, n])
    });
    if !world_at.complete() {
        return Err(SynthError::Config {
            field: "lat/lon",
            problem: "the orthophoto's UTM grid leaves its zone".into(),
        });
    }
    let img = RgbImage::from_fn(width, height, |x, y| {
        let [e, n] = world_at
            .at(f64::from(x) + 0.5, f64::from(y) + 0.5)
            .unwrap_or_default();
        image::Rgb(ortho_px(ortho, w, e, n, mpp))
    });
    let georef = crate::scene::geotiff::Georef {
        crs: crate::scene::geotiff::Crs::Utm(zone),
        origin: [e0, n1],
        pixel: [mpp, mpp],
    };
    let bytes =
        crate::scene::geotiff::write(&img, &georef).map_err(|problem| SynthError::Config {
            field: "geotiff",
            problem,
        })?;
    let src = GeotiffSource {
        url: "ortho.tif".into(),
        crop_px: cfg.tile_px,
        stride_px: cfg.tile_px / 2,
        bbox: None,
        meters_per_pixel: None,
    };
    Ok((src, bytes))
}

/// The same imagery as Web Mercator tiles `xyz/{z}/{x}/{y}.jpg` at the three zooms up to the
/// one closest to the gallery's resolution; returns the source describing the finest zoom.
fn write_xyz(
    ortho: &RgbImage,
    w: &World,
    cfg: &SynthConfig,
    origin: LatLon,
    out: &mut Files,
) -> Result<XyzSource, SynthError> {
    let cfg_err = |e: geo::GeoError| SynthError::Config {
        field: "lat/lon",
        problem: e.to_string(),
    };
    let mut zmax = 0;
    while zmax < 22 && geo::mercator_mpp(cfg.lat, zmax + 1).map_err(cfg_err)? >= cfg.tile_mpp * 0.75
    {
        zmax += 1;
    }
    let half = w.size_m() / 2.0;
    let nw = geo::from_east_north(origin, -half, half);
    let se = geo::from_east_north(origin, half, -half);
    for z in zmax.saturating_sub(2)..=zmax {
        let (tx0, ty0) = geo::tile_of(nw, z).map_err(cfg_err)?;
        let (tx1, ty1) = geo::tile_of(se, z).map_err(cfg_err)?;
        for tx in tx0..=tx1 {
            for ty in ty0..=ty1 {
                // World positions of the tile's pixels, from its corners.
                let world_at = geo::GridMap::new(256, 256, 256, |a, b| {
                    let (x, y) = (f64::from(tx) * 256.0 + a, f64::from(ty) * 256.0 + b);
                    let (e, n) = geo::east_north(origin, geo::from_global_px(x, y, z).ok()?);
                    Some([e, n])
                });
                if !world_at.complete() {
                    return Err(SynthError::Config {
                        field: "lat/lon",
                        problem: format!("tile {z}/{tx}/{ty} is outside Web Mercator"),
                    });
                }
                let img = RgbImage::from_fn(256, 256, |a, b| {
                    let [e, n] = world_at
                        .at(f64::from(a) + 0.5, f64::from(b) + 0.5)
                        .unwrap_or_default();
                    image::Rgb(ortho_px(ortho, w, e, n, cfg.tile_mpp))
                });
                save_jpeg(out, &img, &format!("xyz/{z}/{tx}/{ty}.jpg"), 85)?;
            }
        }
    }
    let inset = 2.0;
    let nw = geo::from_east_north(origin, -half + inset, half - inset);
    let se = geo::from_east_north(origin, half - inset, -half + inset);
    Ok(XyzSource {
        url: "xyz/{z}/{x}/{y}.jpg".into(),
        zoom: zmax,
        bbox: geo::BBox {
            west: nw.lon,
            south: se.lat,
            east: se.lon,
            north: nw.lat,
        },
        crop_px: cfg.tile_px,
        stride_px: cfg.tile_px / 2,
    })
}

/// The scene over the world's other galleries (an XYZ pyramid, a GeoTIFF, as `cfg` asks), each
/// as scene-xyz.json or scene-geotiff.json with its true tile the candidate nearest the clip's
/// look point.
pub(super) fn variant_scenes(
    scene: &Scene,
    ortho: &RgbImage,
    world: &World,
    cfg: &SynthConfig,
    (origin, look): (LatLon, [f64; 2]),
    out: &mut Files,
    laps: &mut Laps,
) -> Result<(), SynthError> {
    let variant = |suffix: &str, gallery: Gallery, cands: &[crate::scene::Footprint]| {
        let near: Vec<(String, LatLon)> = cands.iter().map(|c| (c.id.clone(), c.center)).collect();
        let truth = scene.ground_truth.as_ref().map(|g| GroundTruth {
            tile_id: nearest(&near, origin, look),
            frames: g.frames.clone(),
        });
        Scene {
            name: format!("{}-{suffix}", scene.name),
            gallery,
            ground_truth: truth,
            ..scene.clone()
        }
    };
    if cfg.xyz {
        let src = write_xyz(ortho, world, cfg, origin, out)?;
        let cands = crate::scene::xyz::candidates(&src).map_err(|e| SynthError::Config {
            field: "xyz",
            problem: e.to_string(),
        })?;
        let xyz_scene = variant("xyz", Gallery::Xyz(src), &cands);
        write(out, "scene-xyz.json", xyz_scene.to_json().into_bytes());
        laps.lap("XYZ pyramid");
    }
    if cfg.geotiff {
        let (src, bytes) = write_geotiff(ortho, world, cfg, origin)?;
        // The candidates as a user's run cuts them, from the file read back.
        let cands = crate::scene::geotiff::read(&bytes, &src.url)
            .map_err(|e| e.to_string())
            .and_then(|o| crate::scene::geotiff::candidates(&src, &o).map_err(|e| e.to_string()))
            .map_err(|problem| SynthError::Config {
                field: "geotiff",
                problem,
            })?;
        write(out, &src.url, bytes);
        let geotiff_scene = variant("geotiff", Gallery::Geotiff(src), &cands);
        write(
            out,
            "scene-geotiff.json",
            geotiff_scene.to_json().into_bytes(),
        );
        laps.lap("GeoTIFF orthophoto");
    }
    Ok(())
}
