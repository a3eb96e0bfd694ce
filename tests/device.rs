//! The device self-test on the CPU backend and, when an adapter exists, on native wgpu.
#![cfg(not(target_arch = "wasm32"))]

use uavloc::gpu;

fn assert_selftest(got: &[f32]) {
    let want = gpu::selftest_expected();
    assert_eq!(got.len(), want.len());
    for (a, b) in got.iter().zip(&want) {
        assert!(
            (a - b).abs() <= 1e-4 * b.abs().max(1.0),
            "{got:?} vs {want:?}"
        );
    }
}

#[test]
fn cpu_backend_computes_gem_and_matmul() {
    assert_selftest(&pollster::block_on(gpu::selftest(&gpu::cpu())).unwrap());
}

#[test]
fn wgpu_backend_computes_gem_and_matmul_when_an_adapter_exists() {
    match gpu::wgpu_native() {
        Ok(w) => {
            println!("wgpu adapter: {}", w.adapter);
            assert_selftest(&pollster::block_on(gpu::selftest(&w.device)).unwrap());
        }
        Err(e) => println!(
            "SKIPPED: no native wgpu adapter ({e}); install Mesa (libegl1, libgl1-mesa-dri) for llvmpipe"
        ),
    }
}
