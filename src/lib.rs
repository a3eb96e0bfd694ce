//! uavloc: UAV cross-view geo-localization, natively and in the browser.
//!
//! Pipeline stages (one module each, one type handed to the next):
//! clip → [`reconstruct`] → [`localize`] (ground plane, BEV, retrieval with [`retrieve`]'s GeM,
//! alignment, validation, confirmation, absolute pose); docs/ARCHITECTURE.md draws them.
//! Around them: [`geo`] and [`camera`] (conventions and conversions), [`synth`] (scenes with
//! exact ground truth), [`scene`] and [`result`] (the JSON
//! formats of docs/SCENE_FORMAT.md), [`metrics`], and [`gpu`] (compute devices).

#[cfg(not(target_arch = "wasm32"))]
pub mod bench;
pub mod camera;
#[cfg(not(target_arch = "wasm32"))]
pub mod datasets;
pub mod format;
pub mod gallery;
pub mod geo;
pub mod gpu;
pub mod localize;
pub mod metrics;
pub mod par;
pub mod pipeline;
pub mod plots;
pub mod raster;
pub mod reconstruct;
pub mod result;
pub mod retrieve;
pub mod robust;
pub mod scene;
#[cfg(not(target_arch = "wasm32"))]
pub mod serve;
pub mod sheet;
pub mod synth;
pub mod timings;
pub mod vggt;
pub mod xfeat;

#[cfg(not(target_arch = "wasm32"))]
pub mod cli;
#[cfg(target_arch = "wasm32")]
pub mod web;
