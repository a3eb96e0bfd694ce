//! The gallery as images with geography: a scene's tiles or XYZ candidates; natively, their
//! descriptors cached on disk by content.

use crate::localize::GalleryTile;
use crate::localize::absolute::TileGeo;
use crate::scene::{Gallery, LoadedScene, xyz};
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

#[cfg(not(target_arch = "wasm32"))]
/// Bump when the descriptor changes.
const DESCRIPTOR_VERSION: &str = "uavloc-descriptor-1";

#[cfg(not(target_arch = "wasm32"))]
/// 64-bit FNV-1a.
fn fnv(h: u64, bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(h, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3))
}

#[cfg(not(target_arch = "wasm32"))]
/// The descriptors of `tiles`, read from `cache_dir` when the same images were described before
/// (keyed by their pixels), computed and written there otherwise. Returns whether it was cached.
pub fn descriptors(tiles: &[GalleryTile], cache_dir: &Path) -> (Vec<Vec<f32>>, bool) {
    let mut h = fnv(0xcbf2_9ce4_8422_2325, DESCRIPTOR_VERSION.as_bytes());
    for t in tiles {
        h = fnv(h, t.id.as_bytes());
        h = fnv(h, t.image.as_raw());
    }
    let path: PathBuf = cache_dir.join(format!("{h:016x}.bin"));
    if let Some(d) = std::fs::read(&path)
        .ok()
        .and_then(|b| decode(&b, tiles.len()))
    {
        return (d, true);
    }
    let d = crate::localize::describe_gallery(tiles);
    let mut bytes = Vec::new();
    for v in &d {
        bytes.extend_from_slice(&(v.len() as u32).to_le_bytes());
        for x in v {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    // The cache is an optimisation: failing to write it is not an error.
    let _ = std::fs::create_dir_all(cache_dir).and_then(|_| std::fs::write(&path, bytes));
    (d, false)
}

#[cfg(not(target_arch = "wasm32"))]
fn decode(b: &[u8], n: usize) -> Option<Vec<Vec<f32>>> {
    let mut out = Vec::with_capacity(n);
    let mut at = 0;
    for _ in 0..n {
        let len = u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?) as usize;
        at += 4;
        let v = b
            .get(at..at + 4 * len)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        at += 4 * len;
        out.push(v);
    }
    (at == b.len()).then_some(out)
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
