#![cfg(not(target_arch = "wasm32"))]
//! Parity of the burn port with the official PyTorch VGGT on the `vggt-tiny` fixture,
//! plus error handling of bad weights and inputs.

use burn::tensor::{Device, Tensor};
use safetensors::{Dtype, SafeTensors, tensor::TensorView};
use uavloc::vggt::{Vggt, VggtConfig};

/// The fixture folder: `fixtures/vggt-tiny` in the shared folder (`uavloc::datasets::shared`).
fn fixture() -> std::path::PathBuf {
    uavloc::datasets::shared("fixtures/vggt-tiny/config.json")
        .and_then(|p| p.parent().map(std::path::Path::to_path_buf))
        .expect("the vggt-tiny fixture: set UAVLOC_SHARED to the shared folder")
}

/// Absolute tolerance of depth, points, confidences and cameras (fixture README).
const ABS_TOL: f32 = 1e-4;
/// Token tolerance, relative to the tensor's largest absolute value (fixture README).
const TOKEN_REL_TOL: f32 = 1e-3;

fn read(name: &str) -> Vec<u8> {
    std::fs::read(fixture().join(name)).expect("fixture file")
}

fn config() -> VggtConfig {
    let json = String::from_utf8(read("config.json")).expect("utf8");
    VggtConfig::from_json(&json).expect("config")
}

fn device() -> Device {
    Device::flex()
}

fn model_from(bytes: &[u8]) -> Vggt {
    let (m, warnings) = Vggt::from_bytes(&config(), bytes, &device()).expect("model");
    assert!(warnings.is_empty(), "unexpected warnings: {warnings:?}");
    m
}

mod vggt_fixture;
use vggt_fixture::{error, is_token};

fn input<const D: usize>(st: &SafeTensors, name: &str) -> Tensor<D> {
    vggt_fixture::input(st, name, &device())
}

fn values<const D: usize>(t: Tensor<D>) -> (Vec<usize>, Vec<f32>) {
    let shape = t.dims().to_vec();
    (shape, t.try_into_vec_as::<f32>().expect("readback"))
}

/// Compare with the reference; returns the max abs error. `relative`: tokens tolerance.
fn check<const D: usize>(st: &SafeTensors, name: &str, got: Tensor<D>, relative: bool) -> f32 {
    let (shape, got) = values(got);
    let (err, max_abs) = error(st, name, &shape, &got);
    let tol = if relative {
        TOKEN_REL_TOL * max_abs
    } else {
        ABS_TOL
    };
    println!("{name:<36} max|err| = {err:.3e}  (tol {tol:.1e}, max|ref| {max_abs:.3e})");
    assert!(err <= tol, "{name}: max abs error {err} > {tol}");
    err
}

fn check_all(st: &SafeTensors, outputs: Vec<vggt_fixture::Output>) {
    for o in outputs {
        check(st, &o.name, o.values, is_token(&o.name));
    }
}

fn run_case(case: &str) {
    let reference = read("reference.safetensors");
    let st = SafeTensors::deserialize(&reference).expect("reference");
    let model = model_from(&read("weights.safetensors"));
    let images: Tensor<5> = input(&st, &format!("{case}.images"));
    let [b, s, c, h, w] = images.dims();
    let out = model
        .forward(images.reshape([b * s, c, h, w]))
        .expect("forward");
    check_all(&st, vggt_fixture::outputs(case, out));
}

#[test]
fn parity_square() {
    run_case("square");
}

#[test]
fn parity_wide() {
    run_case("wide");
}

#[test]
fn parity_satwise() {
    let bytes = read("satwise.safetensors");
    let st = SafeTensors::deserialize(&bytes).expect("satwise");
    let model = model_from(&read("weights.safetensors"));
    let uav: Tensor<4> = input(&st, "satwise.uav_images");
    let sat: Tensor<4> = input(&st, "satwise.sat_images");
    let out = model.forward_satwise(uav, sat).expect("satwise forward");
    check_all(&st, vggt_fixture::satwise_outputs(out));
}

/// Chunked attention (tiny budget) must give the same numbers as one-shot attention.
#[test]
fn attention_chunking_is_exact() {
    let reference = read("reference.safetensors");
    let st = SafeTensors::deserialize(&reference).expect("reference");
    let model = model_from(&read("weights.safetensors")).with_attention_budget(256);
    let images: Tensor<5> = input(&st, "square.images");
    let [b, s, c, h, w] = images.dims();
    let out = model
        .forward(images.reshape([b * s, c, h, w]))
        .expect("forward");
    check(&st, "square.depth", out.depth, false);
    check(&st, "square.world_points", out.world_points, false);
}

/// Rebuild `weights.safetensors` with `edit` applied to each (name, dtype, shape, bytes).
fn rewrite(
    edit: impl Fn(&str, Dtype, Vec<usize>, Vec<u8>) -> Option<(Dtype, Vec<usize>, Vec<u8>)>,
) -> Vec<u8> {
    let bytes = read("weights.safetensors");
    let st = SafeTensors::deserialize(&bytes).expect("weights");
    let owned: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = st
        .iter()
        .filter_map(|(n, v)| {
            edit(n, v.dtype(), v.shape().to_vec(), v.data().to_vec())
                .map(|(d, s, b)| (n.to_string(), d, s, b))
        })
        .collect();
    let views: Vec<(String, TensorView)> = owned
        .iter()
        .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).expect("view")))
        .collect();
    safetensors::serialize(views, None).expect("serialize")
}

fn load_err(bytes: &[u8]) -> String {
    match Vggt::from_bytes(&config(), bytes, &device()) {
        Ok(_) => panic!("loading should fail"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn truncated_weights_file() {
    let bytes = read("weights.safetensors");
    for len in [4, 100, bytes.len() / 2, bytes.len() - 1] {
        let msg = load_err(&bytes[..len]);
        println!("truncated to {len}: {msg}");
        assert!(msg.contains("truncated or corrupt"), "{msg}");
    }
}

#[test]
fn missing_tensor() {
    let name = "aggregator.global_blocks.2.attn.qkv.weight";
    let bytes = rewrite(|n, d, s, b| (n != name).then_some((d, s, b)));
    let msg = load_err(&bytes);
    println!("{msg}");
    assert!(
        msg.contains("missing tensor") && msg.contains(name),
        "{msg}"
    );
}

#[test]
fn wrong_shape() {
    let name = "depth_head.projects.1.weight";
    let bytes = rewrite(|n, d, s, b| {
        if n == name {
            // [32, 128, 1, 1] -> [16, 256, 1, 1]: same byte count, different shape
            Some((d, vec![16, 256, 1, 1], b))
        } else {
            Some((d, s, b))
        }
    });
    let msg = load_err(&bytes);
    println!("{msg}");
    assert!(
        msg.contains(name) && msg.contains("[16, 256, 1, 1]") && msg.contains("[32, 128, 1, 1]"),
        "{msg}"
    );
}

#[test]
fn unsupported_dtype() {
    let name = "camera_head.trunk_norm.weight";
    let bytes = rewrite(|n, d, s, b| {
        if n == name {
            let ints: Vec<u8> = b.chunks_exact(4).flat_map(|_| 1i32.to_le_bytes()).collect();
            Some((Dtype::I32, s, ints))
        } else {
            Some((d, s, b))
        }
    });
    let msg = load_err(&bytes);
    println!("{msg}");
    assert!(
        msg.contains(name) && msg.contains("unsupported dtype") && msg.contains("I32"),
        "{msg}"
    );
}

#[test]
fn unused_tensor_is_a_warning() {
    let bytes = rewrite(|n, d, s, b| Some((d, s, b)).filter(|_| !n.is_empty()));
    let st_bytes = {
        let extra = vec![0u8; 8];
        let st = SafeTensors::deserialize(&bytes).expect("weights");
        let mut views: Vec<(String, TensorView)> =
            st.iter().map(|(n, v)| (n.to_string(), v)).collect();
        views.push((
            "extra.thing".into(),
            TensorView::new(Dtype::F32, vec![2], &extra).expect("view"),
        ));
        views.push((
            "track_head.x".into(),
            TensorView::new(Dtype::F32, vec![2], &extra).expect("view"),
        ));
        safetensors::serialize(views, None).expect("serialize")
    };
    let (_, warnings) = Vggt::from_bytes(&config(), &st_bytes, &device()).expect("model");
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("extra.thing"));
}

#[test]
fn wrong_image_size_and_shape() {
    let model = model_from(&read("weights.safetensors"));
    let bad = Tensor::<4>::zeros([2, 3, 56, 50], &device());
    let msg = match model.forward(bad) {
        Ok(_) => panic!("should fail"),
        Err(e) => e.to_string(),
    };
    println!("{msg}");
    assert!(
        msg.contains("56x50") && msg.contains("images") && msg.contains("14"),
        "{msg}"
    );
    let bad = Tensor::<4>::zeros([2, 4, 56, 56], &device());
    let msg = match model.forward(bad) {
        Ok(_) => panic!("should fail"),
        Err(e) => e.to_string(),
    };
    println!("{msg}");
    assert!(
        msg.contains("images") && msg.contains("[2, 4, 56, 56]"),
        "{msg}"
    );
    let uav = Tensor::<4>::zeros([2, 3, 56, 56], &device());
    let sat = Tensor::<4>::zeros([1, 3, 28, 30], &device());
    let msg = match model.forward_satwise(uav, sat) {
        Ok(_) => panic!("should fail"),
        Err(e) => e.to_string(),
    };
    println!("{msg}");
    assert!(msg.contains("sat_images") && msg.contains("28x30"), "{msg}");
}

#[test]
fn bad_config_is_rejected() {
    let json = String::from_utf8(read("config.json")).expect("utf8");
    let extra = json.replacen('{', "{\"bogus_field\": 1,", 1);
    let err = VggtConfig::from_json(&extra)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("bogus_field"), "{err}");
}

/// Weights stored as f16 (and bf16) load and give outputs close to the f32 ones.
#[test]
fn half_precision_weights() {
    let reference = read("reference.safetensors");
    let st = SafeTensors::deserialize(&reference).expect("reference");
    let images: Tensor<5> = input(&st, "square.images");
    let [b, s, c, h, w] = images.dims();
    let images = images.reshape([b * s, c, h, w]);
    let f32_out = model_from(&read("weights.safetensors"))
        .forward(images.clone())
        .expect("forward");
    let (_, want_depth) = values(f32_out.depth);
    let (_, want_pts) = values(f32_out.world_points);
    for (dtype, conv) in [
        (
            Dtype::F16,
            (|x: f32| half::f16::from_f32(x).to_le_bytes()) as fn(f32) -> [u8; 2],
        ),
        (Dtype::BF16, |x: f32| half::bf16::from_f32(x).to_le_bytes()),
    ] {
        let bytes = rewrite(|_, _, s, b| {
            let out: Vec<u8> = b
                .chunks_exact(4)
                .flat_map(|c| conv(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect();
            Some((dtype, s, out))
        });
        let out = model_from(&bytes).forward(images.clone()).expect("forward");
        let (_, depth) = values(out.depth);
        let (_, pts) = values(out.world_points);
        let rel = |a: &[f32], b: &[f32]| {
            let e = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0f32, f32::max);
            e / b.iter().map(|v| v.abs()).fold(0f32, f32::max)
        };
        let (rd, rp) = (rel(&depth, &want_depth), rel(&pts, &want_pts));
        println!("{dtype:?} weights: depth rel err {rd:.3e}, points rel err {rp:.3e}");
        let tol = if dtype == Dtype::F16 { 2e-2 } else { 1e-1 };
        assert!(rd < tol && rp < tol, "{dtype:?}: {rd} {rp}");
    }
}

mod torch_save;

/// A PyTorch `model.pt` (torch.save zip) held in memory loads and gives the reference numbers.
#[test]
fn pytorch_zip_checkpoint() {
    let bytes = read("weights.safetensors");
    let st = SafeTensors::deserialize(&bytes).expect("weights");
    let entries: Vec<torch_save::Entry> = st
        .iter()
        .map(|(n, v)| {
            (
                n.to_string(),
                "FloatStorage",
                v.shape().to_vec(),
                v.data().to_vec(),
            )
        })
        .collect();
    let pt = torch_save::write(&entries);
    // The writer is checked independently with pytorch-reader, which reads from a file.
    let path = format!("{}/vggt_tiny.pt", env!("CARGO_TARGET_TMPDIR"));
    std::fs::write(&path, &pt).expect("write .pt");
    let reader = pytorch_reader::PytorchReader::new(&path).expect("pytorch-reader");
    assert_eq!(reader.len(), entries.len());
    let (name, _, shape, data) = &entries[7];
    let t = reader.get(name).expect("tensor");
    assert_eq!(t.shape(), &shape[..]);
    assert_eq!(&t.read().expect("read"), data);

    let model = model_from(&pt);
    let reference = read("reference.safetensors");
    let rst = SafeTensors::deserialize(&reference).expect("reference");
    let images: Tensor<5> = input(&rst, "square.images");
    let [b, s, c, h, w] = images.dims();
    let out = model
        .forward(images.reshape([b * s, c, h, w]))
        .expect("forward");
    check(&rst, "square.depth", out.depth, false);
    check(&rst, "square.world_points", out.world_points, false);
    check(&rst, "square.extrinsic", out.extrinsic, false);

    let msg = load_err(&pt[..pt.len() - 30]);
    println!("truncated .pt: {msg}");
    assert!(
        msg.contains("truncated or corrupt") && msg.contains("PyTorch"),
        "{msg}"
    );
    let msg = load_err(&pt[..pt.len() / 2]);
    println!("half .pt: {msg}");
    assert!(msg.contains("truncated or corrupt"), "{msg}");
}

#[test]
fn vggt_1b_config_is_consistent() {
    let c = VggtConfig::vggt_1b();
    c.validate().expect("valid");
    assert_eq!(c.used_layers(), vec![4, 11, 17, 23]);
    assert_eq!(c.patch_start_idx(), 5);
}

/// `localize --engine vggt` on the fixture weights: the numbers are meaningless (random
/// weights), but the whole path runs, every frame gets a position or a reason, and the
/// ground-plane fit finds no plane (as in the browser, tests/web_vggt.rs).
#[test]
fn vggt_engine_runs_the_pipeline_end_to_end() {
    use uavloc::localize::LocalizeOptions;
    use uavloc::reconstruct::{AnyEngine, VggtEngine};
    let dir = tempfile::tempdir().unwrap();
    uavloc::synth::generate(&vggt_fixture::scene_config(), dir.path()).unwrap();
    let s = uavloc::scene::load(dir.path()).unwrap();
    let engine = AnyEngine::Vggt(Box::new(VggtEngine::new(
        model_from(&read("weights.safetensors")),
        device(),
    )));
    let cache = tempfile::tempdir().unwrap();
    let run = uavloc::pipeline::run_scene(
        &s,
        &s.clip().unwrap(),
        &engine,
        &LocalizeOptions::default(),
        cache.path(),
        &mut |_, _| true,
    )
    .unwrap();
    let rec = &run.reconstruction;
    assert_eq!(rec.engine, "vggt");
    assert_eq!(rec.registered().len(), 4);
    assert_eq!(rec.points.len(), vggt_fixture::SCENE_POINTS);
    assert_eq!(run.result.engine, "vggt");
    assert_eq!(run.result.frames.len(), 4);
    for f in &run.result.frames {
        assert!(f.lat.is_some() || f.error.is_some(), "{f:?}");
    }
    let outcome = run.localization.as_ref().err();
    println!(
        "vggt tiny end to end: {outcome:?}, warnings {:?}",
        run.warnings
    );
    assert!(
        outcome.is_some_and(|e| e.to_string().starts_with(vggt_fixture::SCENE_OUTCOME)),
        "{outcome:?}"
    );
}

/// The VGGT engine's evidence on the fixture weights: a tile that is the BEV's own crop
/// (one altitude hypothesis, no turn) has the query's DINOv2 GeM descriptor and ranks first;
/// each candidate gets satellite-wise terms (its predicted camera's view of the points, the
/// cosine of its tokens to the clip's); the localizer's first round validates with exactly
/// those terms; and the candidate cameras are the full satellite-wise path's.
#[test]
fn vggt_evidence_ranks_the_bev_crop_first_and_validates_with_satwise_terms() {
    use uavloc::localize::{LocalizeOptions, validate, vggt_evidence as vggt};
    use uavloc::reconstruct::VggtEngine;
    let engine = VggtEngine::new(model_from(&read("weights.safetensors")), device());
    let o = LocalizeOptions::default();
    let vggt_fixture::EvidenceCase {
        rec,
        gw,
        tiles,
        clip,
        crop,
    } = vggt_fixture::evidence_case(&o);
    let ev = pollster::block_on(vggt::evidence(&engine, &clip, &gw, &tiles, &o)).expect("evidence");
    assert_eq!(ev.retrieval.len(), 5);
    let ranking = uavloc::localize::evidence::rank(&ev.retrieval);
    assert_eq!(ranking[0].0, crop, "{:?}", ev.retrieval);
    assert!((ranking[0].1 - 1.0).abs() < 1e-4, "{:?}", ev.retrieval);
    assert!(ranking[1].1 < 0.9999, "{:?}", ev.retrieval);
    let order: Vec<usize> = ranking.iter().map(|r| r.0).collect();
    assert_eq!(
        ev.candidates.iter().map(|c| c.tile).collect::<Vec<_>>(),
        order
    );
    for c in &ev.candidates {
        assert!((0.0..=gw.points.len() as f64).contains(&c.valid), "{c:?}");
        assert!(c.distance.is_finite() && c.distance >= 0.0, "{c:?}");
        assert!((-1.0..=1.0).contains(&c.similarity), "{c:?}");
    }

    let descriptors: Vec<Vec<f32>> = tiles
        .iter()
        .map(|t| uavloc::localize::matcher::tile_descriptor(&t.image))
        .collect();
    let l = uavloc::localize::localize(
        &rec,
        gw,
        &tiles,
        &descriptors,
        &o,
        Some(&ev),
        &mut |_, _| true,
    )
    .expect("the crop tile aligns");
    let cands: Vec<usize> = l.candidates.iter().map(|c| c.tile).collect();
    assert_eq!(cands, order);
    let col = |f: fn(&uavloc::localize::CandidateEvidence) -> f64| {
        ev.candidates.iter().map(f).collect::<Vec<_>>()
    };
    let geo_want = validate::geometric(&col(|c| c.valid), &col(|c| c.distance));
    let feat_want = validate::feature(&col(|c| c.similarity));
    for (k, c) in l.candidates.iter().enumerate() {
        assert!((c.geometric - geo_want[k]).abs() < 1e-12, "{k}: {c:?}");
        assert!((c.feature - feat_want[k]).abs() < 1e-12, "{k}: {c:?}");
    }

    // The cameras-only path is the full satellite-wise path without its DPT heads.
    let (uav, _) = engine.clip_input(&clip).unwrap();
    let sat = engine.tensor(
        &[tiles[3].image.clone(), tiles[0].image.clone()]
            .map(|t| image::imageops::resize(&t, 56, 56, image::imageops::FilterType::Triangle)),
    );
    let full = engine
        .model
        .forward_satwise(uav.clone(), sat.clone())
        .unwrap();
    let cams = engine.model.satwise_cameras(uav, sat).unwrap();
    assert_eq!(values(full.sat_extrinsic), values(cams.sat_extrinsic));
    assert_eq!(values(full.sat_intrinsic), values(cams.sat_intrinsic));
}
