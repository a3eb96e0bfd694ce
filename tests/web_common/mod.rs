//! Test helper for the browser suites: console logging and the WebGPU device.
#![allow(dead_code)] // each test binary uses its own part

use burn::tensor::Device;

pub fn log(s: &str) {
    web_sys::console::log_1(&s.into());
}

/// Whether build.rs left `weights` empty (the models are not installed): logs the skip line of
/// `test`, naming the model and how to install it.
pub fn without_weights(weights: &[u8], test: &str, model: &str) -> bool {
    if weights.is_empty() {
        log(&format!(
            "skip {test}: no {model} weights at build time (bash scripts/models.sh, then rebuild)"
        ));
    }
    weights.is_empty()
}

/// burn's device on the page's WebGPU adapter, which it logs; panics without one.
pub async fn webgpu() -> Device {
    let w = uavloc::gpu::wgpu_async()
        .await
        .expect("WebGPU adapter (run Chromium with --enable-unsafe-webgpu)");
    log(&format!("WebGPU adapter: {}", w.adapter));
    w.device
}
