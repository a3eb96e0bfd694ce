//! A scene packed as a zip: the folder holding the shallowest `scene.json` becomes the scene's
//! root. Entries that would leave it, and archives that inflate past a limit, are refused.

use std::collections::HashMap;
use std::io::Read;

/// Most bytes a scene zip may inflate to.
pub const MAX_UNPACKED: u64 = 2 << 30;

/// The files of the scene inside a zip, keyed by their path relative to its `scene.json`.
/// `name` labels the archive in messages.
pub fn unzip(bytes: &[u8], name: &str) -> Result<HashMap<String, Vec<u8>>, String> {
    let mut z = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| format!("{name}: not a readable zip ({e})"))?;
    let names: Vec<String> = (0..z.len())
        .filter_map(|i| z.by_index(i).ok()?.enclosed_name())
        .map(|p| p.to_string_lossy().replace('\\', "/"))
        .collect();
    let root = names
        .iter()
        .filter(|n| *n == "scene.json" || n.ends_with("/scene.json"))
        .min_by_key(|n| n.matches('/').count())
        .map(|n| n.trim_end_matches("scene.json").to_string())
        .ok_or_else(|| format!("{name}: the zip holds no scene.json"))?;
    let mut out = HashMap::new();
    let mut total = 0u64;
    for i in 0..z.len() {
        let mut f = z
            .by_index(i)
            .map_err(|e| format!("{name}: entry {i}: {e}"))?;
        let Some(path) = f.enclosed_name() else {
            continue; // An absolute or `..` path: never outside the scene.
        };
        let path = path.to_string_lossy().replace('\\', "/");
        let Some(rel) = path.strip_prefix(&root) else {
            continue;
        };
        if f.is_dir() || rel.is_empty() {
            continue;
        }
        total += f.size();
        if total > MAX_UNPACKED {
            return Err(format!(
                "{name}: inflates to more than {} MB",
                MAX_UNPACKED >> 20
            ));
        }
        let size = f.size();
        let mut data = Vec::with_capacity(size as usize);
        f.by_ref()
            .take(size)
            .read_to_end(&mut data)
            .map_err(|e| format!("{name}: {path}: {e}"))?;
        out.insert(rel.to_string(), data);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn zip_of(entries: &[(&str, &[u8])]) -> Vec<u8> {
        let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
        for (n, b) in entries {
            w.start_file(*n, zip::write::SimpleFileOptions::default())
                .unwrap();
            w.write_all(b).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    #[test]
    fn the_scene_folder_inside_the_zip_becomes_the_root() {
        let z = zip_of(&[
            ("demo/scene.json", b"{}"),
            ("demo/frames/000.jpg", b"jpg"),
            ("other/x.txt", b"no"),
        ]);
        let files = unzip(&z, "demo.zip").unwrap();
        let mut keys: Vec<&String> = files.keys().collect();
        keys.sort();
        assert_eq!(keys, ["frames/000.jpg", "scene.json"]);
        assert_eq!(files["frames/000.jpg"], b"jpg");
    }

    #[test]
    fn bad_archives_are_named() {
        let e = unzip(&zip_of(&[("a.txt", b"x")]), "a.zip").unwrap_err();
        assert_eq!(e, "a.zip: the zip holds no scene.json");
        let e = unzip(b"PK\x03\x04 truncated", "t.zip").unwrap_err();
        assert!(e.starts_with("t.zip: not a readable zip"), "{e}");
    }
}
