//! A scene with its files: read from a folder natively, or from the files a page was given
//! (uploads, fetched tiles) in a browser. Paths are resolved against the scene, images decoded.

use super::{Footprint, Scene};
use crate::format::{FormatErrors, Problems};
use crate::reconstruct::Clip;
use image::RgbImage;
use std::collections::HashMap;

/// Where a scene's files come from. `rel` is a path relative to the scene (or, for tiles fetched
/// from an `http(s)` template, the tile's URL).
pub trait SceneFiles: Send + Sync {
    fn read(&self, rel: &str) -> Result<Vec<u8>, String>;
}

/// The largest file a scene may hold (a video included); larger ones are refused before they
/// are read.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// The largest scene.json read.
#[cfg(not(target_arch = "wasm32"))]
pub const MAX_JSON_BYTES: u64 = 64 << 20;

/// The most pixels an image may decode to (about 8K × 5K); a header claiming more is refused
/// before anything is allocated.
pub const MAX_IMAGE_PIXELS: u64 = 40_000_000;

/// The smallest side a frame may have: below it no features are found to match.
pub const MIN_FRAME_SIDE: u32 = 32;

/// A scene folder on disk. Only regular files inside it are read: a path through a symlink
/// that leaves the folder, a FIFO, a device, or a file over [`MAX_FILE_BYTES`] is an error.
#[cfg(not(target_arch = "wasm32"))]
pub struct Folder(pub std::path::PathBuf);

#[cfg(not(target_arch = "wasm32"))]
impl SceneFiles for Folder {
    fn read(&self, rel: &str) -> Result<Vec<u8>, String> {
        if super::is_http(rel) {
            return super::http_get(rel, MAX_FILE_BYTES);
        }
        if rel.contains("://") {
            return Err(format!("{rel}: only http(s) URLs are fetched"));
        }
        let path = self.0.join(rel);
        let real = std::fs::canonicalize(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => {
                format!("{rel:?} does not exist ({})", path.display())
            }
            _ => format!("{}: {e}", path.display()),
        })?;
        let root =
            std::fs::canonicalize(&self.0).map_err(|e| format!("{}: {e}", self.0.display()))?;
        if !real.starts_with(&root) {
            return Err(format!(
                "{rel:?} leads outside the scene folder (to {}) through a symlink",
                real.display()
            ));
        }
        read_regular(&real, MAX_FILE_BYTES).map_err(|e| format!("{rel:?}: {e}"))
    }
}

/// Reads a regular file of at most `limit` bytes: a FIFO, a device (`/dev/zero`) or a folder is
/// refused before it is opened, and a file that grows past the limit while read is cut off.
#[cfg(not(target_arch = "wasm32"))]
pub fn read_regular(path: &std::path::Path, limit: u64) -> Result<Vec<u8>, String> {
    use std::io::Read;
    let meta = std::fs::metadata(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if !meta.file_type().is_file() {
        return Err(format!("{} is not a regular file", path.display()));
    }
    if meta.len() > limit {
        return Err(format!(
            "{} is {} bytes; the limit is {limit}",
            path.display(),
            meta.len()
        ));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    std::fs::File::open(path)
        .and_then(|f| f.take(limit + 1).read_to_end(&mut bytes))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    if bytes.len() as u64 > limit {
        return Err(format!(
            "{} grew past the limit of {limit} bytes while read",
            path.display()
        ));
    }
    Ok(bytes)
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
    /// A `geotiff` gallery's orthophoto, decoded once.
    pub ortho: Option<std::sync::Arc<super::geotiff::Ortho>>,
    /// What the frames' EXIF says (the field of view when the scene gives none, the drone's
    /// GNSS, which the scene's `gnss` takes when it has none).
    pub metadata: super::exif::ClipMetadata,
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

    /// The field of view and where it came from: the scene's `camera.hfov_deg`, else the
    /// frames' EXIF.
    pub fn hfov(&self) -> Option<(f64, String)> {
        match self.scene.camera.as_ref().and_then(|c| c.hfov_deg) {
            Some(h) => Some((h, "the scene's camera.hfov_deg".into())),
            None => (self.metadata.hfov.clone()).map(|(h, why)| (h, format!("EXIF: {why}"))),
        }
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
            hfov_deg: self.hfov().map(|(h, _)| h),
            distortion: self.scene.camera.as_ref().and_then(|c| c.distortion),
        })
    }
}

/// Decodes an image, refusing before any allocation one whose header claims more than
/// [`MAX_IMAGE_PIXELS`], and a JPEG cut short (the decoder would fill its missing rows grey).
pub fn decode(bytes: &[u8], rel: &str) -> Result<image::DynamicImage, String> {
    let reader = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| format!("{rel:?} does not decode: {e}"))
    };
    let (w, h) = reader()?
        .into_dimensions()
        .map_err(|e| format!("{rel:?} does not decode: {e}"))?;
    if u64::from(w) * u64::from(h) > MAX_IMAGE_PIXELS {
        return Err(format!(
            "{rel:?} is {w}×{h} pixels; the limit is {MAX_IMAGE_PIXELS} pixels"
        ));
    }
    let mut r = reader()?;
    if r.format() == Some(image::ImageFormat::Jpeg) && !jpeg_complete(bytes) {
        return Err(format!(
            "{rel:?} is a truncated JPEG (no end-of-image marker after its scan)"
        ));
    }
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(u64::from(w) * u64::from(h) * 8 + (16 << 20));
    r.limits(limits);
    r.decode()
        .map_err(|e| format!("{rel:?} does not decode: {e}"))
}

/// Whether a JPEG's last scan ends in an end-of-image marker (`FF D9` after the last
/// start-of-scan `FF DA`: inside a scan a data byte `FF` is always followed by `00` or a restart
/// marker, and an EXIF thumbnail's scan comes before the image's).
fn jpeg_complete(bytes: &[u8]) -> bool {
    let Some(sos) = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]) else {
        return false;
    };
    bytes[sos..].windows(2).any(|w| w == [0xFF, 0xD9])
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
    let bytes = read_regular(&file, MAX_JSON_BYTES).map_err(|e| one(&label, "(file)", e))?;
    let text =
        String::from_utf8(bytes).map_err(|e| one(&label, "(file)", format!("not UTF-8: {e}")))?;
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
    let mut photos = Vec::new();
    for (i, f) in scene.frames.iter().enumerate() {
        let read = files.read(&f.image);
        match read.and_then(|b| {
            let img = decode(&b, &f.image)?;
            Ok((img.width(), img.height(), b))
        }) {
            Err(e) => p.add(format!("frames[{i}].image"), e),
            Ok((w, h, _)) if w.min(h) < MIN_FRAME_SIDE => p.add(
                format!("frames[{i}].image"),
                format!(
                    "{:?} is {w}×{h} pixels; a frame needs at least {MIN_FRAME_SIDE} on each side",
                    f.image
                ),
            ),
            Ok((w, h, b)) => photos.push((f.image.clone(), super::exif::read(&b, w, h))),
        }
    }
    let metadata = super::exif::clip_metadata(&photos);
    if let Some(v) = &scene.video {
        p.check(files.read(v).is_ok(), "video", || {
            format!("{v:?} does not exist")
        });
    }
    let ortho = match &scene.gallery {
        super::Gallery::Geotiff(src) => match read_ortho(files.as_ref(), src) {
            Ok(o) => Some(std::sync::Arc::new(o)),
            Err(e) => {
                p.add("gallery.url", e);
                None
            }
        },
        _ => None,
    };
    let footprints = match scene.footprints(|_, t| size(&t.image), ortho.as_deref()) {
        Ok(f) => f,
        Err(FormatErrors(list)) => {
            for e in list {
                p.add(e.field, e.problem);
            }
            Vec::new()
        }
    };
    p.finish()?;
    let mut scene = scene;
    if scene.gnss.is_none() {
        scene.gnss = metadata.gnss.clone();
    }
    Ok(LoadedScene {
        scene,
        files,
        footprints,
        ortho,
        metadata,
        label: label.into(),
    })
}

/// A `geotiff` gallery's orthophoto over its bbox, at its resolution's overview: natively, an
/// http(s) URL is read by range requests ([`super::HttpFile`], natively and in the page's
/// worker); otherwise the file is read whole.
fn read_ortho(
    files: &dyn SceneFiles,
    src: &super::GeotiffSource,
) -> Result<super::geotiff::Ortho, String> {
    let want = super::geotiff::Want {
        bbox: src.bbox,
        mpp: src.meters_per_pixel,
    };
    if super::is_http(&src.url) {
        let remote = super::HttpFile::open(&src.url)?;
        return super::geotiff::read_from(&remote, &src.url, &want).map_err(|e| e.to_string());
    }
    let bytes = files.read(&src.url)?;
    super::geotiff::read_from(&bytes.as_slice(), &src.url, &want).map_err(|e| e.to_string())
}
