//! Test helper: reads the XFeat/LighterGlue reference fixture (tests/data/xfeat) natively and in
//! the browser.
#![allow(dead_code)] // each test binary uses its own part

use safetensors::{Dtype, SafeTensors};
use std::collections::BTreeMap;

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

/// An i64 tensor of the fixture: its shape and values.
pub fn i64s(st: &SafeTensors, name: &str) -> (Vec<usize>, Vec<i64>) {
    let t = st
        .tensor(name)
        .unwrap_or_else(|_| panic!("fixture key {name}"));
    assert_eq!(t.dtype(), Dtype::I64, "{name}");
    let v = t
        .data()
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (t.shape().to_vec(), v)
}

/// A case's XFeat keypoints and descriptors.
pub struct Case {
    pub kpts: Vec<[f32; 2]>,
    pub desc: Vec<f32>,
    /// (W, H) of the input image.
    pub size: [usize; 2],
}

pub fn case(st: &SafeTensors, name: &str) -> Case {
    let (ks, k) = f32s(st, &format!("{name}.keypoints"));
    let (ds, desc) = f32s(st, &format!("{name}.descriptors"));
    assert_eq!(ks[0], ds[0]);
    assert_eq!(ds[1], 64);
    let img = st.tensor(&format!("{name}.image_u8")).expect("image");
    let s = img.shape();
    Case {
        kpts: k.chunks_exact(2).map(|p| [p[0], p[1]]).collect(),
        desc,
        size: [s[3], s[2]],
    }
}

/// The expected matches `(i, j) -> score`.
pub fn expected(st: &SafeTensors, key: &str) -> BTreeMap<(usize, usize), f32> {
    let (ms, m) = i64s(st, &format!("{key}.matches"));
    let (_, s) = f32s(st, &format!("{key}.match_scores"));
    assert_eq!(ms[1], 2);
    m.chunks_exact(2)
        .zip(s)
        .map(|(p, s)| ((p[0] as usize, p[1] as usize), s))
        .collect()
}
