//! The gallery as images with geography: a scene's tiles or XYZ candidates, and their
//! descriptors cached by content (natively on disk, in the browser in IndexedDB by the page).

use crate::localize::GalleryTile;
use crate::localize::absolute::TileGeo;
use crate::scene::{Gallery, LoadedScene, geotiff, wms, xyz};
#[cfg(not(target_arch = "wasm32"))]
use std::path::{Path, PathBuf};

/// Decodes every candidate of a loaded scene; problems with single candidates are warnings.
pub fn load(s: &LoadedScene) -> Result<(Vec<GalleryTile>, Vec<String>), String> {
    let mut warnings = Vec::new();
    let mut tiles = Vec::new();
    match &s.scene.gallery {
        Gallery::Tiles { tiles: list } => {
            for (t, fp) in list.iter().zip(&s.footprints) {
                match s.image(&t.image) {
                    Ok(image) => tiles.push(GalleryTile {
                        id: t.id.clone(),
                        image,
                        geo: geo(fp),
                    }),
                    Err(e) => warnings.push(e),
                }
            }
        }
        Gallery::Xyz(src) => {
            let tiles_of = xyz::SceneTiles::new(s.files.as_ref(), src);
            let m = xyz::mosaic(src, &tiles_of).map_err(|e| format!("gallery.{e}"))?;
            warnings.extend(m.failed.iter().cloned());
            for fp in &s.footprints {
                if let Some(img) = xyz::cut(&m, src, &fp.id) {
                    tiles.push(GalleryTile {
                        id: fp.id.clone(),
                        image: img,
                        geo: geo(fp),
                    });
                }
            }
        }
        Gallery::Wms(src) => {
            let fps = &s.footprints;
            let got = crate::par::map(fps.len(), |k| {
                let url = wms::getmap_url(src, &fps[k]);
                let bytes = s
                    .files
                    .read(&url)
                    .map_err(|e| format!("candidate {}: {e}", fps[k].id))?;
                wms::answer(&bytes, &fps[k])
            });
            for (fp, r) in fps.iter().zip(got) {
                match r {
                    Ok(image) => tiles.push(GalleryTile {
                        id: fp.id.clone(),
                        image,
                        geo: geo(fp),
                    }),
                    Err(e) => warnings.push(format!("gallery: {e}")),
                }
            }
            if tiles.is_empty() {
                return Err(format!(
                    "gallery: none of the {} WMS candidates arrived ({})",
                    fps.len(),
                    warnings.first().map_or("", |w| w.as_str())
                ));
            }
        }
        Gallery::Geotiff(src) => {
            let o = s
                .ortho
                .as_ref()
                .ok_or("gallery.url: the orthophoto was not read")?;
            let (o, fps) = (o.as_ref(), &s.footprints);
            let cut: Vec<Option<image::RgbImage>> =
                crate::par::map(fps.len(), |k| geotiff::cut(o, &fps[k]));
            let empty = cut.iter().filter(|c| c.is_none()).count();
            if empty > 0 {
                warnings.push(format!(
                    "gallery: {empty} of {} candidates of {} have less than {:.0} % data and are left out",
                    cut.len(),
                    src.url,
                    100.0 * geotiff::MIN_VALID
                ));
            }
            for (fp, image) in s.footprints.iter().zip(cut) {
                if let Some(image) = image {
                    tiles.push(GalleryTile {
                        id: fp.id.clone(),
                        image,
                        geo: geo(fp),
                    });
                }
            }
        }
    }
    if tiles.is_empty() {
        return Err("gallery: no candidate image could be read".into());
    }
    let (w, h) = tiles[0].image.dimensions();
    if let Some(t) = tiles.iter().find(|t| t.image.dimensions() != (w, h)) {
        warnings.push(format!(
            "gallery: tile {} is {}×{} but tile {} is {w}×{h}; tiles are compared at their own size",
            t.id,
            t.image.width(),
            t.image.height(),
            tiles[0].id
        ));
    }
    Ok((tiles, warnings))
}

fn geo(fp: &crate::scene::Footprint) -> TileGeo {
    TileGeo {
        center: fp.center,
        meters_per_pixel: fp.meters_per_pixel,
        width: fp.width_px,
        height: fp.height_px,
    }
}

/// Bump when the descriptor changes.
const DESCRIPTOR_VERSION: &str = "uavloc-descriptor-2";

/// 64-bit FNV-1a.
fn fnv(h: u64, bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(h, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
}

/// The key a tile's descriptor is cached under: the descriptor version and the tile's pixels.
pub fn descriptor_key(t: &GalleryTile) -> String {
    let mut h = fnv(0xcbf2_9ce4_8422_2325, DESCRIPTOR_VERSION.as_bytes());
    h = fnv(h, &t.image.width().to_le_bytes());
    h = fnv(h, &t.image.height().to_le_bytes());
    format!("{:016x}", fnv(h, t.image.as_raw()))
}

/// Descriptors computed by [`describe`], with their keys, for the caller's cache.
pub type Computed = Vec<(String, Vec<f32>)>;

/// The descriptors of `tiles`: those `known` has under their [`descriptor_key`], the rest
/// computed (and also returned as [`Computed`]).
pub fn describe(
    tiles: &[GalleryTile],
    known: &dyn Fn(&str) -> Option<Vec<f32>>,
) -> (Vec<Vec<f32>>, Computed) {
    let keys: Vec<String> = tiles.iter().map(descriptor_key).collect();
    let mut out: Vec<Option<Vec<f32>>> = keys.iter().map(|k| known(k)).collect();
    let missing: Vec<usize> = (0..tiles.len()).filter(|&i| out[i].is_none()).collect();
    let computed = crate::par::jobs(&Describe::new(tiles), &missing);
    let mut new = Vec::with_capacity(missing.len());
    for (i, d) in missing.into_iter().zip(computed) {
        new.push((keys[i].clone(), d.clone()));
        out[i] = Some(d);
    }
    (out.into_iter().flatten().collect(), new)
}

/// The tile descriptors' context for [`crate::par::jobs`]: the tiles; a job is a tile's index.
#[derive(serde::Serialize, serde::Deserialize)]
pub struct Describe<'a> {
    tiles: std::borrow::Cow<'a, [GalleryTile]>,
}

impl<'a> Describe<'a> {
    pub fn new(tiles: &'a [GalleryTile]) -> Self {
        Describe {
            tiles: std::borrow::Cow::Borrowed(tiles),
        }
    }
}

impl crate::par::Jobs for Describe<'_> {
    const STAGE: &'static str = "tile descriptors";
    type Job = usize;
    type Out = Vec<f32>;
    fn run(&self, &i: &usize) -> Vec<f32> {
        crate::localize::matcher::tile_descriptor(&self.tiles[i].image)
    }
}

/// A cache entry: `UAVD`, the float count (u32), the floats, then the FNV-1a checksum of what
/// precedes it (u64), all little-endian.
pub fn encode_descriptor(d: &[f32]) -> Vec<u8> {
    let mut b = b"UAVD".to_vec();
    b.extend((d.len() as u32).to_le_bytes());
    b.extend(d.iter().flat_map(|x| x.to_le_bytes()));
    let sum = fnv(0xcbf2_9ce4_8422_2325, &b);
    b.extend(sum.to_le_bytes());
    b
}

/// The descriptor of a cache entry; `None` for anything truncated, altered or of another layout
/// (the entry is then recomputed).
pub fn decode_descriptor(b: &[u8]) -> Option<Vec<f32>> {
    let (body, sum) = b.split_at_checked(b.len().checked_sub(8)?)?;
    let n = u32::from_le_bytes(body.get(4..8)?.try_into().ok()?) as usize;
    let ok = body.starts_with(b"UAVD")
        && n > 0
        && body.len() == 8 + 4 * n
        && fnv(0xcbf2_9ce4_8422_2325, body).to_le_bytes() == sum;
    ok.then(|| {
        body[8..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    })
}

#[cfg(not(target_arch = "wasm32"))]
/// The descriptors of `tiles`, each read from `cache_dir` when the same image was described
/// before (a file per tile, named by its [`descriptor_key`]), computed and written there
/// otherwise. Returns whether every one was cached.
pub fn descriptors(tiles: &[GalleryTile], cache_dir: &Path) -> (Vec<Vec<f32>>, bool) {
    let path = |k: &str| -> PathBuf { cache_dir.join(format!("{k}.bin")) };
    let (d, new) = describe(tiles, &|k| {
        std::fs::read(path(k))
            .ok()
            .and_then(|b| decode_descriptor(&b))
    });
    // The cache is an optimisation: failing to write it is not an error.
    let _ = std::fs::create_dir_all(cache_dir);
    for (k, v) in &new {
        // Written beside and renamed, so that a killed run leaves no half entry.
        let tmp = cache_dir.join(format!("{k}.bin.{}.tmp", std::process::id()));
        if std::fs::write(&tmp, encode_descriptor(v)).is_ok() {
            let _ = std::fs::rename(&tmp, path(k));
        }
    }
    (d, new.is_empty())
}

#[cfg(not(target_arch = "wasm32"))]
/// The default descriptor cache folder: `$XDG_CACHE_HOME/uavloc/descriptors` or
/// `~/.cache/uavloc/descriptors`.
pub fn default_cache() -> PathBuf {
    std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir)
        .join("uavloc/descriptors")
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::*;
    use crate::geo::LatLon;

    fn tile(seed: u32) -> GalleryTile {
        let image = image::RgbImage::from_fn(64, 64, |x, y| {
            let v = ((x * 7 + y * 13 + seed * 31) % 251) as u8;
            image::Rgb([v, v.wrapping_mul(3), 255 - v])
        });
        GalleryTile {
            id: format!("t{seed}"),
            geo: TileGeo {
                center: LatLon { lat: 0.0, lon: 0.0 },
                meters_per_pixel: 1.0,
                width: 64,
                height: 64,
            },
            image,
        }
    }

    #[test]
    fn descriptors_are_cached_per_tile_and_bad_entries_recomputed() {
        let dir = tempfile::tempdir().unwrap();
        let tiles = [tile(1), tile(2)];
        let (first, cached) = descriptors(&tiles, dir.path());
        assert!(!cached);
        let (again, cached) = descriptors(&tiles, dir.path());
        assert!(cached);
        assert_eq!(first, again);
        // A new tile beside known ones: only it is computed.
        let more = [tile(1), tile(3)];
        let (_, new) = describe(&more, &|k| {
            std::fs::read(dir.path().join(format!("{k}.bin")))
                .ok()
                .and_then(|b| decode_descriptor(&b))
        });
        assert_eq!(new.len(), 1);
        assert_eq!(new[0].0, descriptor_key(&more[1]));
        // A truncated entry (even to a whole number of floats) or a flipped bit is not used.
        let key = descriptor_key(&tiles[0]);
        let entry = dir.path().join(format!("{key}.bin"));
        let good = std::fs::read(&entry).unwrap();
        let mut flipped = good.clone();
        flipped[20] ^= 1;
        for bad in [
            vec![1u8, 2, 3],
            good[..good.len() - 8].to_vec(),
            good[..16].to_vec(),
            flipped,
        ] {
            std::fs::write(&entry, bad).unwrap();
            let (fixed, cached) = descriptors(&tiles, dir.path());
            assert!(!cached);
            assert_eq!(fixed, first);
            assert_eq!(
                std::fs::read(&entry).unwrap(),
                good,
                "the bad entry is rebuilt"
            );
        }
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            2,
            "no temporary files left"
        );
    }
}
