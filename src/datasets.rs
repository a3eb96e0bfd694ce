//! Readers for the real benchmark layouts, for users who have them (they are licence-restricted
//! and not shipped): University-1652 (test split) and SUES-200. Neither has GPS, so they give
//! retrieval cases: clips of consecutive drone frames of one building and the satellite gallery.

use std::path::{Path, PathBuf};

/// `rel` inside the project's shared folder, when it exists there: `$UAVLOC_SHARED`, else
/// `../shared` beside the crate, else this machine's `/work/shared` (so that a clone elsewhere,
/// CI's included, still finds it).
pub fn shared(rel: &str) -> Option<PathBuf> {
    let roots = [
        std::env::var_os("UAVLOC_SHARED").map(PathBuf::from),
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared")),
        Some("/work/shared".into()),
    ];
    roots
        .into_iter()
        .flatten()
        .map(|d| d.join(rel))
        .find(|p| p.exists())
}

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{0}: missing folder (expected the {1} layout)")]
    Missing(PathBuf, &'static str),
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
    #[error("{path}: building {id} has drone images but no satellite image in {gallery}")]
    NoSatellite {
        path: PathBuf,
        id: String,
        gallery: PathBuf,
    },
    #[error("{0}: no drone clips found")]
    Empty(PathBuf),
}

/// One query: `frames` consecutive drone images of building `id`.
#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    pub id: String,
    pub frames: Vec<PathBuf>,
}

/// A gallery image of building `id`.
#[derive(Debug, Clone, PartialEq)]
pub struct GalleryImage {
    pub id: String,
    pub path: PathBuf,
}

/// Queries against one gallery; each query's true match is the gallery image with its id.
#[derive(Debug, Clone, PartialEq)]
pub struct RetrievalSet {
    pub name: String,
    pub queries: Vec<Query>,
    pub gallery: Vec<GalleryImage>,
}

fn is_image(p: &Path) -> bool {
    matches!(
        p.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("jpg" | "jpeg" | "png" | "webp")
    )
}

/// Sub-folders (sorted) of `dir`.
fn folders(dir: &Path, layout: &'static str) -> Result<Vec<PathBuf>, DatasetError> {
    if !dir.is_dir() {
        return Err(DatasetError::Missing(dir.into(), layout));
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DatasetError::Io(dir.into(), e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

/// Images of a folder in natural order (`image-2` before `image-10`).
fn images(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| DatasetError::Io(dir.into(), e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_image(p))
        .collect();
    let key = |p: &PathBuf| {
        let s = p
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("")
            .to_string();
        let digits: String = s.chars().filter(char::is_ascii_digit).collect();
        (digits.parse::<u64>().unwrap_or(u64::MAX), s)
    };
    v.sort_by_key(key);
    Ok(v)
}

fn name_of(p: &Path) -> String {
    p.file_name()
        .and_then(|s| s.to_str())
        .unwrap_or("")
        .to_string()
}

/// Drone folders → clips of `clip_len` consecutive frames (the last, shorter chunk is kept if it
/// has at least two); gallery folders → one image each.
fn read(
    name: String,
    drone: &Path,
    sat: &Path,
    clip_len: usize,
    layout: &'static str,
) -> Result<RetrievalSet, DatasetError> {
    let mut gallery = Vec::new();
    for d in folders(sat, layout)? {
        if let Some(p) = images(&d)?.into_iter().next() {
            gallery.push(GalleryImage {
                id: name_of(&d),
                path: p,
            });
        }
    }
    let mut queries = Vec::new();
    for d in folders(drone, layout)? {
        let id = name_of(&d);
        let frames = images(&d)?;
        if frames.len() < 2 {
            continue;
        }
        if !gallery.iter().any(|g| g.id == id) {
            return Err(DatasetError::NoSatellite {
                path: d,
                id,
                gallery: sat.into(),
            });
        }
        for chunk in frames.chunks(clip_len.max(2)) {
            if chunk.len() >= 2 {
                queries.push(Query {
                    id: id.clone(),
                    frames: chunk.to_vec(),
                });
            }
        }
    }
    if queries.is_empty() {
        return Err(DatasetError::Empty(drone.into()));
    }
    Ok(RetrievalSet {
        name,
        queries,
        gallery,
    })
}

/// University-1652 test split: `ROOT/query_drone/<id>/image-NN.jpeg` and
/// `ROOT/gallery_satellite/<id>/<id>.jpg` (ROOT is the `test` folder).
pub fn university1652(root: &Path, clip_len: usize) -> Result<RetrievalSet, DatasetError> {
    let l = "University-1652 test (query_drone/, gallery_satellite/)";
    read(
        "University-1652".into(),
        &root.join("query_drone"),
        &root.join("gallery_satellite"),
        clip_len,
        l,
    )
}

/// SUES-200 at one flight height: `ROOT/Testing/<height>/query_drone/<id>/*.jpg` and
/// `ROOT/Testing/<height>/gallery_satellite/<id>/*`.
pub fn sues200(root: &Path, height: u32, clip_len: usize) -> Result<RetrievalSet, DatasetError> {
    let base = root.join("Testing").join(height.to_string());
    let l = "SUES-200 (Testing/<height>/query_drone/, gallery_satellite/)";
    read(
        format!("SUES-200 {height} m"),
        &base.join("query_drone"),
        &base.join("gallery_satellite"),
        clip_len,
        l,
    )
}
