//! Browser tests of VGGT on WebGPU (wasm-pack test --headless --chrome --release): the
//! vggt-tiny fixture's model reproduces every output of the official PyTorch code within 1e-3
//! absolute (issue 6). The fixture is embedded at compile time from the folder build.rs found.
#![cfg(target_arch = "wasm32")]

use std::collections::BTreeMap;

use burn::tensor::{Device, Tensor};
use safetensors::SafeTensors;
use uavloc::vggt::{Vggt, VggtConfig};
use wasm_bindgen_test::*;

mod vggt_parity;
use vggt_parity::{Output, error, group, input};

// In a dedicated worker: the page (and the test runner polling it) stays responsive.
wasm_bindgen_test_configure!(run_in_dedicated_worker);

macro_rules! fixture {
    ($file:literal) => {
        include_bytes!(concat!(
            env!(
                "UAVLOC_VGGT_FIXTURE",
                "build.rs found no vggt-tiny fixture: set UAVLOC_SHARED to the shared folder \
                 (the one holding fixtures/vggt-tiny) and build again"
            ),
            "/",
            $file
        ))
    };
}

const CONFIG: &[u8] = fixture!("config.json");
const WEIGHTS: &[u8] = fixture!("weights.safetensors");
const REFERENCE: &[u8] = fixture!("reference.safetensors");
const SATWISE: &[u8] = fixture!("satwise.safetensors");

/// The tolerance on WebGPU, for every tensor.
const TOL: f32 = 1e-3;

fn log(s: &str) {
    web_sys::console::log_1(&s.into());
}

async fn webgpu() -> Device {
    let w = uavloc::gpu::wgpu_async()
        .await
        .expect("WebGPU adapter (run Chromium with --enable-unsafe-webgpu)");
    log(&format!("WebGPU adapter: {}", w.adapter));
    w.device
}

fn config() -> VggtConfig {
    VggtConfig::from_json(std::str::from_utf8(CONFIG).expect("utf8")).expect("config")
}

fn model(device: &Device) -> Vggt {
    let (m, warnings) = Vggt::from_bytes(&config(), WEIGHTS, device).expect("model");
    assert!(warnings.is_empty(), "unexpected warnings: {warnings:?}");
    m
}

/// Reads every output back (asynchronously), logs its error and each group's worst, and fails
/// naming every tensor over the tolerance.
async fn check_all(st: &SafeTensors<'_>, outputs: Vec<Output>) {
    let mut worst: BTreeMap<String, f32> = BTreeMap::new();
    let mut over = Vec::new();
    for o in outputs {
        let got = o
            .values
            .into_data_async()
            .await
            .unwrap_or_else(|e| panic!("{}: readback: {e:?}", o.name))
            .try_into_vec::<f32>()
            .unwrap_or_else(|e| panic!("{}: {e:?}", o.name));
        let (err, max_abs) = error(st, &o.name, &o.shape, &got);
        log(&format!(
            "{:<36} max|err| = {err:.3e}  (tol {TOL:.0e}, max|ref| {max_abs:.3e})",
            o.name
        ));
        let w = worst.entry(group(&o.name)).or_default();
        *w = w.max(err);
        if err > TOL {
            over.push(format!("{}: {err:.3e}", o.name));
        }
    }
    for (g, e) in &worst {
        log(&format!("group {g:<32} max|err| = {e:.3e}"));
    }
    assert!(over.is_empty(), "over {TOL:.0e}: {over:?}");
}

#[wasm_bindgen_test]
async fn webgpu_reproduces_the_reference_cases() {
    let device = webgpu().await;
    let st = SafeTensors::deserialize(REFERENCE).expect("reference");
    let t = web_time::Instant::now();
    let model = model(&device);
    log(&format!(
        "model built in {:.2} s",
        t.elapsed().as_secs_f64()
    ));
    for case in ["square", "wide"] {
        let t = web_time::Instant::now();
        let images: Tensor<5> = input(&st, &format!("{case}.images"), &device);
        let [b, s, c, h, w] = images.dims();
        let out = model
            .forward(images.reshape([b * s, c, h, w]))
            .expect("forward");
        check_all(&st, vggt_parity::outputs(case, out)).await;
        log(&format!(
            "{case}: {s} frames of {h}x{w}, forward and readback in {:.2} s",
            t.elapsed().as_secs_f64()
        ));
    }
}

#[wasm_bindgen_test]
async fn webgpu_reproduces_the_satwise_reference() {
    let device = webgpu().await;
    let st = SafeTensors::deserialize(SATWISE).expect("satwise");
    let model = model(&device);
    let t = web_time::Instant::now();
    let uav: Tensor<4> = input(&st, "satwise.uav_images", &device);
    let sat: Tensor<4> = input(&st, "satwise.sat_images", &device);
    let out = model.forward_satwise(uav, sat).expect("satwise forward");
    check_all(&st, vggt_parity::satwise_outputs(out)).await;
    log(&format!(
        "satwise: forward and readback in {:.2} s",
        t.elapsed().as_secs_f64()
    ));
}
