//! A scene with its files: read from a folder natively, or from the files a page was given
//! (uploads, fetched tiles) in a browser. Paths are resolved against the scene, images decoded.

use super::{Footprint, Scene};
use crate::format::{FormatErrors, Problems};
use crate::reconstruct::Clip;
use image::RgbImage;
use std::collections::HashMap;

/// Where a scene's files come from. `rel` is a path relative to the scene (or, for tiles fetched
/// from an `http(s)` template, the tile's URL).
pub trait SceneFiles {
    fn read(&self, rel: &str) -> Result<Vec<u8>, String>;
}

/// A scene folder on disk.
#[cfg(not(target_arch = "wasm32"))]
pub struct Folder(pub std::path::PathBuf);

#[cfg(not(target_arch = "wasm32"))]
impl SceneFiles for Folder {
    fn read(&self, rel: &str) -> Result<Vec<u8>, String> {
        if rel.contains("://") {
            return Err(format!(
                "{rel}: the command line reads tiles from a folder; fetch http(s) tiles in the web app"
            ));
        }
        let path = self.0.join(rel);
        std::fs::read(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => {
                format!("{rel:?} does not exist ({})", path.display())
            }
            _ => format!("{}: {e}", path.display()),
        })
    }
}

/// Files held in memory; `failed` records why a file could not be had (a tile server's 404).
#[derive(Default)]
pub struct Memory {
    pub files: HashMap<String, Vec<u8>>,
    pub failed: HashMap<String, String>,
}

impl SceneFiles for Memory {
    fn read(&self, rel: &str) -> Result<Vec<u8>, String> {
        if let Some(b) = self.files.get(rel) {
            return Ok(b.clone());
        }
        Err(self.failed.get(rel).map_or_else(
            || format!("{rel}: not provided"),
            |why| format!("{rel}: {why}"),
        ))
    }
}

/// A checked scene, the files its paths refer to, and every gallery candidate's footprint.
pub struct LoadedScene {
    pub scene: Scene,
    pub files: Box<dyn SceneFiles>,
    /// Every gallery candidate's footprint, in gallery order.
    pub footprints: Vec<Footprint>,
    /// Names the scene in messages (its scene.json path).
    pub label: String,
}

impl std::fmt::Debug for LoadedScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadedScene")
            .field("label", &self.label)
            .field("scene", &self.scene.name)
            .field("footprints", &self.footprints.len())
            .finish()
    }
}

impl LoadedScene {
    /// Decodes one of the scene's images.
    pub fn image(&self, rel: &str) -> Result<RgbImage, String> {
        decode(&self.files.read(rel)?, rel).map(|i| i.to_rgb8())
    }

    /// The clip: every frame decoded, named by its path, with the scene's FOV prior.
    pub fn clip(&self) -> Result<Clip, String> {
        let frames = self
            .scene
            .frames
            .iter()
            .map(|f| self.image(&f.image))
            .collect::<Result<_, _>>()?;
        Ok(Clip {
            frames,
            names: self.scene.frames.iter().map(|f| f.image.clone()).collect(),
            hfov_deg: self.scene.camera.as_ref().and_then(|c| c.hfov_deg),
        })
    }
}

fn decode(bytes: &[u8], rel: &str) -> Result<image::DynamicImage, String> {
    image::load_from_memory(bytes).map_err(|e| format!("{rel:?} does not decode: {e}"))
}

#[cfg(not(target_arch = "wasm32"))]
fn one(file: &str, field: &str, problem: String) -> FormatErrors {
    FormatErrors(vec![crate::format::FieldError {
        file: file.into(),
        field: field.into(),
        problem,
    }])
}

/// Reads `scene.json` from a folder (or the file itself), then checks it as [`load_from`] does.
#[cfg(not(target_arch = "wasm32"))]
pub fn load(path: &std::path::Path) -> Result<LoadedScene, FormatErrors> {
    let file = if path.is_dir() {
        path.join("scene.json")
    } else {
        path.to_path_buf()
    };
    let label = file.display().to_string();
    let text = std::fs::read_to_string(&file).map_err(|e| one(&label, "(file)", e.to_string()))?;
    let dir = file.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let s = load_from(&text, &label, Box::new(Folder(dir.clone())))?;
    if let super::Gallery::Xyz(src) = &s.scene.gallery
        && !src.url.contains("://")
    {
        let root = dir.join(src.url.split("{z}").next().unwrap_or(""));
        if !root.is_dir() {
            let why = format!("{:?}: folder {} does not exist", src.url, root.display());
            return Err(one(&label, "gallery.url", why));
        }
    }
    Ok(s)
}

/// Checks a scene's structure, and that every image it names exists and decodes (a truncated
/// file fails here), before anything runs.
pub fn load_from(
    text: &str,
    label: &str,
    files: Box<dyn SceneFiles>,
) -> Result<LoadedScene, FormatErrors> {
    let scene = Scene::from_json(text, label)?;
    let mut p = Problems::new(label);
    let size = |rel: &str| -> Result<(u32, u32), String> {
        let img = decode(&files.read(rel)?, rel)?;
        Ok((img.width(), img.height()))
    };
    for (i, f) in scene.frames.iter().enumerate() {
        if let Err(e) = size(&f.image) {
            p.add(format!("frames[{i}].image"), e);
        }
    }
    if let Some(v) = &scene.video {
        p.check(files.read(v).is_ok(), "video", || {
            format!("{v:?} does not exist")
        });
    }
    let footprints = match scene.footprints(|_, t| size(&t.image)) {
        Ok(f) => f,
        Err(FormatErrors(list)) => {
            for e in list {
                p.add(e.field, e.problem);
            }
            Vec::new()
        }
    };
    p.finish()?;
    Ok(LoadedScene {
        scene,
        files,
        footprints,
        label: label.into(),
    })
}
