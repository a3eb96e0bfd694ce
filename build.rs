//! Finds the shared `vggt-tiny` fixture for the browser parity test (tests/web_vggt.rs), which
//! embeds its files at compile time: `$UAVLOC_SHARED/fixtures/vggt-tiny`, else `../shared`
//! beside the crate, else `/work/shared` (the same search as tests/vggt.rs). Its absolute path
//! is exported as `UAVLOC_VGGT_FIXTURE`; when it is absent nothing is exported, and only that
//! test fails to compile, with a message saying what to set.
//!
//! It also copies the XFeat and LighterGlue weights (`xfeat.pt`, `xfeat-lighterglue.pt` in
//! `${UAVLOC_MODELS:-~/.cache/uavloc/models}/xfeat/`, installed by scripts/models.sh) to
//! `$OUT_DIR` for tests/web_xfeat.rs and tests/web_lighterglue.rs, or writes empty files there
//! when they are not installed (those tests then skip).

use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=UAVLOC_SHARED");
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
    let candidates: Vec<PathBuf> = [
        std::env::var_os("UAVLOC_SHARED").map(PathBuf::from),
        Some(manifest.join("../shared")),
        Some("/work/shared".into()),
    ]
    .into_iter()
    .flatten()
    .map(|d| d.join("fixtures/vggt-tiny"))
    .collect();
    match candidates.iter().find(|d| d.join("config.json").is_file()) {
        Some(dir) => {
            let dir = dir.canonicalize().unwrap_or_else(|_| dir.clone());
            println!("cargo:rerun-if-changed={}", dir.display());
            println!("cargo:rustc-env=UAVLOC_VGGT_FIXTURE={}", dir.display());
        }
        // Watch where it could appear, so that a later build finds it.
        None => candidates
            .iter()
            .for_each(|d| println!("cargo:rerun-if-changed={}", d.display())),
    }
    xfeat_weights();
}

fn xfeat_weights() {
    println!("cargo:rerun-if-env-changed=UAVLOC_MODELS");
    let models = std::env::var_os("UAVLOC_MODELS")
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/uavloc/models"))
        });
    let Some(out_dir) = std::env::var_os("OUT_DIR").map(PathBuf::from) else {
        return;
    };
    for name in ["xfeat.pt", "xfeat-lighterglue.pt"] {
        let out = out_dir.join(name);
        let src = models.as_ref().map(|m| m.join("xfeat").join(name));
        // watch the file, or the folder it would appear in (a path that does not exist would
        // make cargo rerun this script on every build)
        if let Some(w) = src.iter().flat_map(|p| p.ancestors()).find(|p| p.exists()) {
            println!("cargo:rerun-if-changed={}", w.display());
        }
        let copied = src
            .filter(|p| p.is_file())
            .is_some_and(|p| std::fs::copy(p, &out).is_ok());
        if !copied {
            let _ = std::fs::write(&out, b"");
        }
    }
}
