//! Loading a scene from disk: paths resolved against the scene folder, images decoded.

use super::{Footprint, Gallery, Scene};
use crate::format::{FieldError, FormatErrors, Problems};
use std::path::{Path, PathBuf};

/// A checked scene and the folder its paths are relative to.
#[derive(Debug, Clone)]
pub struct LoadedScene {
    pub dir: PathBuf,
    pub scene: Scene,
    /// Every gallery candidate's footprint, in gallery order.
    pub footprints: Vec<Footprint>,
}

impl LoadedScene {
    pub fn path(&self, rel: &str) -> PathBuf {
        self.dir.join(rel)
    }
}

fn one(file: &str, field: &str, problem: String) -> FormatErrors {
    FormatErrors(vec![FieldError {
        file: file.into(),
        field: field.into(),
        problem,
    }])
}

/// Reads `scene.json` from a folder (or the file itself), checks its structure, and checks that
/// every image exists and decodes.
pub fn load(path: &Path) -> Result<LoadedScene, FormatErrors> {
    let file = if path.is_dir() {
        path.join("scene.json")
    } else {
        path.to_path_buf()
    };
    let label = file.display().to_string();
    let text = std::fs::read_to_string(&file).map_err(|e| one(&label, "(file)", e.to_string()))?;
    let scene = Scene::from_json(&text, &label)?;
    let dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut p = Problems::new(&label);
    for (i, f) in scene.frames.iter().enumerate() {
        if let Err(e) = image_size(&dir, &f.image) {
            p.add(format!("frames[{i}].image"), e);
        }
    }
    if let Some(v) = &scene.video {
        p.check(dir.join(v).is_file(), "video", || {
            format!("{v:?} does not exist")
        });
    }
    if let Gallery::Xyz(src) = &scene.gallery
        && !src.url.contains("://")
    {
        let root = dir.join(src.url.split("{z}").next().unwrap_or(""));
        p.check(root.is_dir(), "gallery.url", || {
            format!("{:?}: folder {} does not exist", src.url, root.display())
        });
    }
    let footprints = scene.footprints(|_, t| image_size(&dir, &t.image));
    let footprints = match footprints {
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
        dir,
        scene,
        footprints,
    })
}

/// Decodes an image fully (a truncated file fails here) and returns its size.
fn image_size(dir: &Path, rel: &str) -> Result<(u32, u32), String> {
    let path = dir.join(rel);
    if !path.is_file() {
        return Err(format!("{rel:?} does not exist ({})", path.display()));
    }
    let img = image::open(&path).map_err(|e| format!("{rel:?} does not decode: {e}"))?;
    Ok((img.width(), img.height()))
}
