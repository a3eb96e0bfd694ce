//! Browser test of LighterGlue on WebGPU (wasm-pack test --headless --chrome --release): from
//! the reference keypoints and descriptors of `tests/data/xfeat/reference.safetensors`, the burn
//! port on burn's wgpu backend gives the official code's match set for the pair of two real
//! aerial photos, with point pruning (the default), scores within 1e-3. The rotated pair and the
//! unpruned path are checked natively (tests/lighterglue.rs): on SwiftShader one pair takes
//! 100–250 s, most of it compiling kernels for each layer's new token count.
//!
//! The weights are not in the repository: build.rs copies them (scripts/models.sh installs them)
//! to `$OUT_DIR/xfeat-lighterglue.pt`, or leaves an empty file there, and the test logs a skip.
#![cfg(target_arch = "wasm32")]

mod xfeat_fixture;
use xfeat_fixture::{case, expected};

use safetensors::SafeTensors;
use uavloc::xfeat::lighterglue::LighterGlue;
use wasm_bindgen_test::*;

mod web_common;
use web_common::{log, webgpu, without_weights};

wasm_bindgen_test_configure!(run_in_dedicated_worker);

const LIGHTERGLUE: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/xfeat-lighterglue.pt"));
const REFERENCE: &[u8] = include_bytes!("data/xfeat/reference.safetensors");

/// Match scores of the pairs both sides found, absolute.
const SPARSE_TOL: f32 = 1e-3;

#[wasm_bindgen_test]
async fn webgpu_lighterglue_reproduces_the_reference_matches() {
    let test = "webgpu_lighterglue_reproduces_the_reference_matches";
    if without_weights(LIGHTERGLUE, test, "LighterGlue") {
        return;
    }
    let device = webgpu().await;
    let st = SafeTensors::deserialize(REFERENCE).expect("fixture");
    let lg = LighterGlue::from_bytes(LIGHTERGLUE, &device).expect("weights");
    // The two real aerial photos at their larger size (1024 keypoints each).
    let (ca, cb) = (case(&st, "cal_a_l"), case(&st, "cal_b_l"));
    let t = web_time::Instant::now();
    let m = lg
        .match_async(&ca.kpts, &ca.desc, ca.size, &cb.kpts, &cb.desc, cb.size)
        .await
        .expect("match");
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let want = expected(&st, "pair0");
    let mut same = 0;
    let mut worst = 0f32;
    for (p, s) in m.pairs.iter().zip(&m.scores) {
        if let Some(w) = want.get(&(p[0], p[1])) {
            same += 1;
            worst = worst.max((w - s).abs());
        }
    }
    log(&format!(
        "pair0 reference {} matches, WebGPU {}, common {same}, max|score err| {worst:.2e}, \
         {ms:.0} ms",
        want.len(),
        m.pairs.len()
    ));
    assert_eq!(same, want.len(), "reference matches WebGPU missed");
    assert_eq!(same, m.pairs.len(), "WebGPU matches the reference lacks");
    assert!(
        worst <= SPARSE_TOL,
        "match score error {worst:.2e} over {SPARSE_TOL:.0e}"
    );
}
