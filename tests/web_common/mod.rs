//! Test helper for the browser suites: console logging and the WebGPU device.
#![allow(dead_code)] // each test binary uses its own part

use burn::tensor::Device;

pub fn log(s: &str) {
    web_sys::console::log_1(&s.into());
}

/// burn's device on the page's WebGPU adapter, which it logs; panics without one.
pub async fn webgpu() -> Device {
    let w = uavloc::gpu::wgpu_async()
        .await
        .expect("WebGPU adapter (run Chromium with --enable-unsafe-webgpu)");
    log(&format!("WebGPU adapter: {}", w.adapter));
    w.device
}
