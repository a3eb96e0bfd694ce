//! Browser test of XFeat on WebGPU (wasm-pack test --headless --chrome --release): the burn
//! port on burn's wgpu backend reproduces the official PyTorch outputs of
//! `tests/data/xfeat/reference.safetensors` (dense maps within 1e-3 of their largest value,
//! keypoint sets, scores and descriptors), through the asynchronous read; and on burn's CPU
//! backend in wasm, the page's learned matcher's device. LighterGlue's browser
//! test is tests/web_lighterglue.rs (its own file: each file has the runner's whole timeout).
//!
//! The weights are not in the repository: build.rs copies them (scripts/models.sh installs them)
//! to `$OUT_DIR/xfeat.pt`, or leaves an empty file there, and the test then logs a skip line.
#![cfg(target_arch = "wasm32")]

mod xfeat_fixture;
use std::collections::HashMap;
use xfeat_fixture::f32s;

use burn::tensor::{Device, Tensor, TensorData};
use safetensors::SafeTensors;
use uavloc::xfeat::{DIM, DetectOptions, Features, XFeat};
use wasm_bindgen_test::*;

mod web_common;
use web_common::{log, webgpu, without_weights};

wasm_bindgen_test_configure!(run_in_dedicated_worker);

const WEIGHTS: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/xfeat.pt"));
const REFERENCE: &[u8] = include_bytes!("data/xfeat/reference.safetensors");

/// Dense maps: max abs error relative to the reference's largest absolute value (at least 1).
const DENSE_REL_TOL: f32 = 1e-3;
/// Scores and descriptor components of keypoints at the same position, absolute.
const SPARSE_TOL: f32 = 1e-3;
/// Keypoints of each side that must find their twin (GPU float order can flip NMS ties).
const MIN_MATCHED: f64 = 0.98;

fn image(st: &SafeTensors, case: &str, device: &Device) -> Tensor<4> {
    let v = st.tensor(&format!("{case}.image_u8")).expect("image_u8");
    let s = v.shape();
    let data: Vec<f32> = v.data().iter().map(|&b| b as f32 / 255.0).collect();
    Tensor::from_data(TensorData::new(data, [s[0], s[1], s[2], s[3]]), device)
}

async fn dense_error(st: &SafeTensors<'_>, key: &str, got: Tensor<4>) -> (f32, f32) {
    let (shape, want) = f32s(st, key);
    assert_eq!(got.dims().to_vec(), shape, "{key}");
    let got = got
        .into_data_async()
        .await
        .expect("readback")
        .try_into_vec::<f32>()
        .expect("f32");
    let err = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    let scale = want.iter().map(|v| v.abs()).fold(1f32, f32::max);
    (err, scale)
}

#[wasm_bindgen_test]
async fn webgpu_xfeat_reproduces_the_reference() {
    if without_weights(WEIGHTS, "webgpu_xfeat_reproduces_the_reference", "XFeat") {
        return;
    }
    let device = webgpu().await;
    let st = SafeTensors::deserialize(REFERENCE).expect("fixture");
    let (net, unused) = XFeat::from_bytes(WEIGHTS, "xfeat.pt", &device).expect("weights");
    assert!(unused.is_empty(), "{unused:?}");
    let mut over = Vec::new();
    for case in ["cal_a_s", "ortho_s"] {
        let p = net
            .preprocess(image(&st, case, &device))
            .expect("preprocess");
        let d = net.forward(p.image).expect("forward");
        let mut outs = vec![
            ("feats", d.feats),
            ("kpt_logits", d.kpt_logits.clone()),
            ("reliability", d.reliability),
        ];
        if case == "cal_a_s" {
            outs.push((
                "heatmap",
                uavloc::xfeat::detect::keypoint_heatmap(d.kpt_logits),
            ));
        }
        for (name, t) in outs {
            let key = format!("{case}.{name}");
            let (err, scale) = dense_error(&st, &key, t).await;
            log(&format!(
                "{key:<24} max|err| = {err:.3e} (max|ref| {scale:.3e})"
            ));
            if err > DENSE_REL_TOL * scale {
                over.push(key);
            }
        }
    }
    over.extend(sparse_parity(&net, &st, &device, "WebGPU").await);
    assert!(over.is_empty(), "differ from the reference: {over:?}");
}

/// Every case's keypoints, scores and descriptors against the reference on `device` (each
/// case's time logged); the cases that differ.
async fn sparse_parity(
    net: &XFeat,
    st: &SafeTensors<'_>,
    device: &Device,
    label: &str,
) -> Vec<String> {
    let opts = DetectOptions {
        top_k: 1024,
        ..DetectOptions::default()
    };
    let mut over = Vec::new();
    for case in [
        "cal_a_s",
        "cal_b_s",
        "ortho_s",
        "cal_a_l",
        "cal_b_l",
        "ortho_l",
        "cal_a_rot",
    ] {
        let t = web_time::Instant::now();
        let f = net
            .detect_and_compute_async(image(st, case, device), &opts)
            .await
            .expect("detect");
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let f = &f[0];
        let (_, kp) = f32s(st, &format!("{case}.keypoints"));
        let (_, sc) = f32s(st, &format!("{case}.scores"));
        let (_, de) = f32s(st, &format!("{case}.descriptors"));
        let n = sc.len();
        let (matched, score_err, desc_err) = twins((&kp, &sc, &de), f);
        log(&format!(
            "{case:<10} reference {n}, {label} {}, same position {matched}, max|score err| \
             {score_err:.2e}, max|descriptor err| {desc_err:.2e}, {ms:.0} ms",
            f.len()
        ));
        let need = |k: usize| (k as f64 * MIN_MATCHED).floor() as usize;
        if matched < need(n)
            || matched < need(f.len())
            || score_err > SPARSE_TOL
            || desc_err > SPARSE_TOL
        {
            over.push(case.to_string());
        }
    }
    over
}

/// How many of `f`'s keypoints have a twin at the same position (to half a pixel) among the
/// reference's `(keypoints, scores, descriptors)`, and the largest score and descriptor errors.
fn twins((kp, sc, de): (&[f32], &[f32], &[f32]), f: &Features) -> (usize, f32, f32) {
    let key = |x: f32, y: f32| ((x * 2.0).round() as i64, (y * 2.0).round() as i64);
    let by_pos: HashMap<(i64, i64), usize> = (0..sc.len())
        .map(|i| (key(kp[2 * i], kp[2 * i + 1]), i))
        .collect();
    let (mut matched, mut score_err, mut desc_err) = (0usize, 0f32, 0f32);
    for (j, &[x, y]) in f.keypoints.iter().enumerate() {
        if let Some(&i) = by_pos.get(&key(x, y)) {
            matched += 1;
            score_err = score_err.max((sc[i] - f.scores[j]).abs());
            let d = f.descriptor(j);
            for c in 0..DIM {
                desc_err = desc_err.max((de[i * DIM + c] - d[c]).abs());
            }
        }
    }
    (matched, score_err, desc_err)
}

/// The learned matcher in a pool worker of the page (`web::pool`'s `poolContext`/`poolJob`, as
/// www/pool-worker.js calls them): asked for WebGPU, XFeat runs there and finds the features the
/// pipeline's worker finds on the CPU; with `auto` on this software adapter it takes the CPU and
/// says why, with the same features exactly.
#[wasm_bindgen_test]
async fn a_pool_worker_runs_the_learned_matcher_on_webgpu() {
    use uavloc::localize::matcher::learned::{Learned, XfeatDevice};
    use uavloc::par::{self, Jobs, Pixels};
    use uavloc::web::pool::{pool_context, pool_job};
    if without_weights(
        WEIGHTS,
        "a_pool_worker_runs_the_learned_matcher_on_webgpu",
        "XFeat",
    ) {
        return;
    }
    let st = SafeTensors::deserialize(REFERENCE).expect("fixture");
    let v = st.tensor("cal_a_s.image_u8").expect("image_u8");
    let (h, w) = (v.shape()[2], v.shape()[3]);
    let img = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let at = |c: usize| v.data()[(c * h + y as usize) * w + x as usize];
        image::Rgb([at(0), at(1), at(2)])
    });
    let here = Learned::from_bytes(WEIGHTS.to_vec(), "xfeat.pt", XfeatDevice::Cpu)
        .expect("weights")
        .features(&img)
        .expect("features");
    let job = par::encode(&Pixels(std::borrow::Cow::Borrowed(&img))).unwrap();
    for device in [XfeatDevice::WebGpu, XfeatDevice::Auto] {
        let l = Learned::from_bytes(WEIGHTS.to_vec(), "xfeat.pt", device).expect("weights");
        pool_context(Learned::STAGE, &par::encode(&l).unwrap()).expect("context");
        let t = web_time::Instant::now();
        let answer = pool_job(Learned::STAGE.into(), job.clone())
            .await
            .expect("job");
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let out: <Learned as Jobs>::Out = par::decode(&answer, "the answer").unwrap();
        let (f, on) = out.expect("features");
        let (kp, sc) = (here.keypoints.concat(), &here.scores);
        let (matched, score_err, desc_err) = twins((&kp, sc, &here.descriptors), &f);
        log(&format!(
            "pool worker, {device:?}: {} keypoints ({} on the CPU), same position {matched}, \
             max|score err| {score_err:.2e}, max|descriptor err| {desc_err:.2e}, {ms:.0} ms \
             with the network's build; XFeat ran on {on}",
            f.len(),
            here.len()
        ));
        if device == XfeatDevice::WebGpu {
            assert!(on.starts_with("WebGPU ("), "{on}");
            let need = (here.len() as f64 * MIN_MATCHED).floor() as usize;
            assert!(matched >= need && score_err < SPARSE_TOL && desc_err < SPARSE_TOL);
        } else {
            assert!(on.contains("is a software one"), "{on}");
            assert_eq!(f, here);
        }
    }
}

/// burn's CPU backend in wasm (the learned matcher's device in the page where `auto` finds a
/// software adapter, or without a pool), on the same cases; its times beside WebGPU's
/// (SwiftShader) say which device is faster here.
#[wasm_bindgen_test]
async fn cpu_xfeat_in_the_browser_reproduces_the_reference() {
    if without_weights(
        WEIGHTS,
        "cpu_xfeat_in_the_browser_reproduces_the_reference",
        "XFeat",
    ) {
        return;
    }
    let device = Device::flex();
    let st = SafeTensors::deserialize(REFERENCE).expect("fixture");
    let (net, _) = XFeat::from_bytes(WEIGHTS, "xfeat.pt", &device).expect("weights");
    let over = sparse_parity(&net, &st, &device, "CPU").await;
    assert!(over.is_empty(), "differ from the reference: {over:?}");
}

/// Issue 18's browser timings: XFeat (top-k 4096) on a 640×480 frame and a 512×512 tile, on
/// burn's CPU backend in wasm and on WebGPU (the first WebGPU call of a size compiles its
/// shaders, so each is timed twice). Logged, not asserted: a benchmark, here for the log.
#[wasm_bindgen_test]
async fn xfeat_times_in_the_browser() {
    if without_weights(WEIGHTS, "xfeat_times_in_the_browser", "XFeat") {
        return;
    }
    let opts = DetectOptions::default();
    for (label, device) in [("CPU", Device::flex()), ("WebGPU", webgpu().await)] {
        let (net, _) = XFeat::from_bytes(WEIGHTS, "xfeat.pt", &device).expect("weights");
        for (w, h) in [(640usize, 480usize), (512, 512)] {
            // A deterministic texture with corners at many scales.
            let data: Vec<f32> = (0..3 * w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f32, ((i / w) % h) as f32);
                    0.5 + 0.25 * ((x * 0.11).sin() * (y * 0.07).cos() + (x * y * 1e-3).sin())
                })
                .collect();
            let mut ms = Vec::new();
            for _ in 0..2 {
                let img = Tensor::from_data(TensorData::new(data.clone(), [1, 3, h, w]), &device);
                let t = web_time::Instant::now();
                let f = net
                    .detect_and_compute_async(img, &opts)
                    .await
                    .expect("detect");
                ms.push(format!(
                    "{:.0} ms ({} keypoints)",
                    t.elapsed().as_secs_f64() * 1e3,
                    f[0].len()
                ));
            }
            log(&format!("XFeat {w}×{h} on {label}: {}", ms.join(", then ")));
        }
    }
}
