//! Test helper: reads the XFeat/LighterGlue reference fixture (tests/data/xfeat) natively and in
//! the browser.

use safetensors::{Dtype, SafeTensors};

/// An f32 tensor of the fixture: its shape and values; panics naming a missing or mistyped key.
pub fn f32s(st: &SafeTensors, key: &str) -> (Vec<usize>, Vec<f32>) {
    let v = st
        .tensor(key)
        .unwrap_or_else(|_| panic!("fixture key {key}"));
    assert_eq!(v.dtype(), Dtype::F32, "{key}");
    let data = v
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    (v.shape().to_vec(), data)
}
