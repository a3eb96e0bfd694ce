//! Test helper: copies of the hand-made scene (tests/data/handmade) to change and break.

use serde_json::Value;
use std::path::{Path, PathBuf};

pub const HANDMADE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/handmade");

/// A copy of the hand-made scene in a temporary folder, with its scene.json changed by `edit`.
pub fn variant(edit: impl FnOnce(&mut Value)) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    for sub in ["frames", "gallery"] {
        std::fs::create_dir(dir.path().join(sub)).unwrap();
        for e in std::fs::read_dir(Path::new(HANDMADE).join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), dir.path().join(sub).join(e.file_name())).unwrap();
        }
    }
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{HANDMADE}/scene.json")).unwrap())
            .unwrap();
    edit(&mut v);
    std::fs::write(
        dir.path().join("scene.json"),
        serde_json::to_string_pretty(&v).unwrap(),
    )
    .unwrap();
    let p = dir.path().to_path_buf();
    (dir, p)
}
