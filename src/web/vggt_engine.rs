//! The VGGT engine in the browser: the weights the page hands over (`options.weights`, the bytes
//! of a model.safetensors or model.pt) and an optional config.json (VGGT-1B by default), built
//! on WebGPU or, without it, on the CPU backend with a warning. The built engine is kept for the
//! next run with the same weights array and config, so a rerun does not load 1B parameters again.

use std::cell::RefCell;

use js_sys::{Object, Reflect, Uint8Array};
use wasm_bindgen::{JsCast, JsValue};

use crate::reconstruct::VggtEngine;
use crate::vggt::{Vggt, VggtConfig};

/// The engine a run asked for, read from its options.
pub enum Choice {
    Classical,
    Vggt {
        weights: Uint8Array,
        config: Option<String>,
    },
}

/// Splits `options` into the engine choice and the rest (a copy without `weights`, for serde).
pub fn choose(options: &JsValue) -> Result<(Choice, JsValue), String> {
    if !options.is_object() {
        return Ok((Choice::Classical, options.clone()));
    }
    let (engine, rest) = super::take(options, "engine")?;
    let (weights, rest) = super::take(&rest, "weights")?;
    let (config, rest) = super::take(&rest, "vggt_config")?;
    let choice = match engine.as_string().as_deref() {
        None if engine.is_undefined() || engine.is_null() => Choice::Classical,
        Some("classical") => Choice::Classical,
        Some("vggt") => {
            let weights = weights.dyn_into::<Uint8Array>().map_err(|_| {
                "options.weights: the VGGT engine needs its weights as a Uint8Array \
                 (the bytes of model.safetensors or model.pt)"
                    .to_string()
            })?;
            let config = match config.as_string() {
                Some(c) if !c.trim().is_empty() => Some(c),
                Some(_) => None,
                None if config.is_undefined() || config.is_null() => None,
                None => {
                    return Err("options.vggt_config: expected the text of a config.json".into());
                }
            };
            Choice::Vggt { weights, config }
        }
        other => {
            let name = other.map_or_else(|| format!("{engine:?}"), |s| format!("{s:?}"));
            return Err(format!(
                "options.engine: {name} is not \"classical\" or \"vggt\""
            ));
        }
    };
    Ok((choice, rest))
}

/// The engine last built, with what it was built from.
struct Built {
    weights: Uint8Array,
    config: Option<String>,
    engine: Box<VggtEngine>,
}

thread_local! {
    static BUILT: RefCell<Option<Built>> = const { RefCell::new(None) };
}

/// A VGGT engine for `weights` and `config`, from the last run when they are the same;
/// `warnings` gets the CPU fallback and unused tensors. Hand it back with [`keep`].
pub async fn engine(
    weights: &Uint8Array,
    config: Option<&str>,
    warnings: &mut Vec<String>,
) -> Result<Box<VggtEngine>, String> {
    if let Some(b) = BUILT.take()
        && Object::is(&b.weights, weights)
        && b.config.as_deref() == config
    {
        return Ok(b.engine);
    }
    let cfg = match config {
        Some(json) => VggtConfig::from_json(json).map_err(|e| format!("config.json: {e}"))?,
        None => VggtConfig::vggt_1b(),
    };
    let device = match crate::gpu::wgpu_async().await {
        Ok(w) => w.device,
        Err(e) => {
            warnings.push(format!(
                "WebGPU is not available ({e}): VGGT runs on the CPU, which is much slower"
            ));
            crate::gpu::cpu()
        }
    };
    let bytes = copy_in(weights)?;
    let (model, unused) =
        Vggt::from_bytes(&cfg, &bytes, &device).map_err(|e| format!("VGGT: {e}"))?;
    warnings.extend(unused);
    Ok(Box::new(VggtEngine::new(model, device)))
}

/// Keeps the engine built from `weights` and `config` for the next run.
pub fn keep(weights: Uint8Array, config: Option<String>, engine: Box<VggtEngine>) {
    BUILT.set(Some(Built {
        weights,
        config,
        engine,
    }));
}

/// The weights' bytes in wasm memory, or a clear error where they do not fit.
fn copy_in(weights: &Uint8Array) -> Result<Vec<u8>, String> {
    // `length()` is a u32 and would wrap for arrays over 4 GiB.
    let len = Reflect::get(weights, &"length".into())
        .ok()
        .and_then(|v| v.as_f64())
        .unwrap_or(0.0);
    let n = len as usize;
    let mut bytes = Vec::new();
    if len > f64::from(u32::MAX) || bytes.try_reserve_exact(n).is_err() {
        return Err(format!(
            "VGGT: the weights ({:.2} GB) do not fit in this page's WebAssembly memory (4 GB at most, \
             shared with the clip and the gallery); use float16 weights (VGGT-1B: about 2.5 GB)",
            len / 1e9
        ));
    }
    bytes.resize(n, 0);
    weights.copy_to(&mut bytes);
    Ok(bytes)
}
