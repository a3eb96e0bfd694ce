//! The messages between the page (`www/app.js`), the pipeline's worker (`www/worker.js`) and the
//! pool's workers (`www/pool-worker.js`): one Rust struct per message, read by the side that
//! receives it through [`worker_message`], [`page_message`] or [`pool_message`]. Each takes what
//! `postMessage` delivered, deserialises it with serde-wasm-bindgen into the struct its `kind`
//! names, and gives back the checked message (JS objects such as the scene's files, ports and
//! bytes are passed through, not copied), or throws one line naming the message and its bad
//! field. `docs/ARCHITECTURE.md` has the table of them.
//!
//! The one message left unchecked is the page's `start` to a pool worker: it carries the
//! compiled module the worker's wasm instance is made from, so it arrives before there is one.

use super::run::RunOptions;
use js_sys::{Array, Map, Object, Reflect, SharedArrayBuffer, Uint8Array};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use wasm_bindgen::prelude::*;

/// Whose weights a message is about.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    #[default]
    Vggt,
    Xfeat,
}

// Page → pipeline worker.

/// `pool`: the page's worker pool (`www/pool.js`), for the runs that ask for it.
#[derive(Serialize, Deserialize)]
pub struct Pool {
    pub handles: PoolHandles,
}

/// The pool's shared memory and ports: `ctrl` the mailboxes' words, one `data` buffer and one
/// (transferred) `MessagePort` per pool worker.
#[derive(Serialize, Deserialize)]
pub struct PoolHandles {
    #[serde(with = "serde_wasm_bindgen::preserve")]
    pub ctrl: SharedArrayBuffer,
    #[serde(with = "serde_wasm_bindgen::preserve")]
    pub data: Array,
    #[serde(with = "serde_wasm_bindgen::preserve")]
    pub ports: Array,
}

/// `run`: localize a clip. `files` maps each path of scene.json to its bytes, `base` is the URL
/// relative tiles are fetched from (null: only the files), `weights` VGGT's source.
#[derive(Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Run {
    pub scene_json: String,
    #[serde(with = "serde_wasm_bindgen::preserve")]
    pub files: Map,
    pub base: Option<String>,
    pub options: RunOptions,
    #[serde(default, with = "serde_wasm_bindgen::preserve")]
    pub weights: JsValue,
    pub use_pool: bool,
}

/// `weights`: load a model's weights ahead of a run: VGGT's from `source` (`{url}` or `{file}`),
/// XFeat's from the server's models folder.
#[derive(Serialize, Deserialize)]
pub struct LoadWeights {
    #[serde(default)]
    pub model: Model,
    #[serde(default, with = "serde_wasm_bindgen::preserve")]
    pub source: JsValue,
}

/// A message with no fields: `forget` (drop the held weights), `ready` (wasm initialised),
/// `pool-broken` (a pool worker died or failed).
#[derive(Serialize, Deserialize)]
pub struct Empty {}

// Pipeline worker → page (and a pool worker → page as it starts: `ready`, `error`).

/// `progress`: a stage started, `share` of the run done.
#[derive(Serialize, Deserialize)]
pub struct Progress {
    pub stage: String,
    pub share: f64,
}

/// `warning`, `info` and `error` (the run failed): one line for the page.
#[derive(Serialize, Deserialize)]
pub struct Text {
    pub text: String,
}

/// `weights-progress`: `loaded` of `total` bytes (0 or null: unknown) from `from`.
#[derive(Serialize, Deserialize)]
pub struct WeightsProgress {
    pub model: Model,
    pub name: String,
    pub loaded: f64,
    pub total: Option<f64>,
    pub from: String,
}

/// `weights`: a model's weights loaded, `bytes` long, from the network or browser storage.
#[derive(Serialize, Deserialize)]
pub struct WeightsLoaded {
    pub model: Model,
    pub name: String,
    pub bytes: f64,
    pub from: String,
}

/// `weights-error`: VGGT's weights failed, `inRun` when a run asked for them.
#[derive(Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct WeightsError {
    pub text: String,
    #[serde(default)]
    pub in_run: bool,
}

/// `done`: the run's view (`runScene`'s answer), its time, each pool worker's memory (MiB).
#[derive(Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Done {
    #[serde(with = "serde_wasm_bindgen::preserve")]
    pub page: Object,
    pub ms: f64,
    pub pool_memory: Option<Vec<f64>>,
}

// Pipeline worker → pool worker, over its port.

/// `context` (a stage's context) and `job` (one of its jobs): postcard bytes for `poolContext`
/// and `poolJob`.
#[derive(Serialize, Deserialize)]
pub struct StageBytes {
    pub stage: String,
    #[serde(with = "serde_wasm_bindgen::preserve")]
    pub bytes: Uint8Array,
}

/// Checks a message the pipeline's worker received from the page.
#[wasm_bindgen(js_name = workerMessage)]
pub fn worker_message(m: JsValue) -> Result<JsValue, JsError> {
    read(
        &m,
        "the page's message to the pipeline's worker",
        |kind, m| match kind {
            "pool" => check::<Pool>(kind, m, |p| p.handles.check()),
            "run" => check::<Run>(kind, m, |_| Ok(())),
            "weights" => check::<LoadWeights>(kind, m, LoadWeights::check),
            "forget" => check::<Empty>(kind, m, |_| Ok(())),
            _ => Err(unknown("pool, run, weights, forget")),
        },
    )
}

/// Checks a message the page received from the pipeline's worker or a starting pool worker.
#[wasm_bindgen(js_name = pageMessage)]
pub fn page_message(m: JsValue) -> Result<JsValue, JsError> {
    read(&m, "a worker's message to the page", |kind, m| match kind {
        "ready" | "pool-broken" => check::<Empty>(kind, m, |_| Ok(())),
        "progress" => check::<Progress>(kind, m, |_| Ok(())),
        "warning" | "info" | "error" => check::<Text>(kind, m, |_| Ok(())),
        "weights-progress" => check::<WeightsProgress>(kind, m, |_| Ok(())),
        "weights" => check::<WeightsLoaded>(kind, m, |_| Ok(())),
        "weights-error" => check::<WeightsError>(kind, m, |_| Ok(())),
        "done" => check::<Done>(kind, m, |_| Ok(())),
        _ => Err(unknown(
            "ready, progress, warning, info, error, weights-progress, weights, weights-error, \
             done, pool-broken",
        )),
    })
}

/// Checks a message a pool worker received from the pipeline's worker.
#[wasm_bindgen(js_name = poolMessage)]
pub fn pool_message(m: JsValue) -> Result<JsValue, JsError> {
    read(
        &m,
        "the pipeline's message to a pool worker",
        |kind, m| match kind {
            "context" | "job" => check::<StageBytes>(kind, m, |_| Ok(())),
            _ => Err(unknown("context, job")),
        },
    )
}

impl PoolHandles {
    fn check(&self) -> Result<(), String> {
        if self.data.length() == 0 || self.data.length() != self.ports.length() {
            return Err(format!(
                "handles: {} data buffers and {} ports (one of each per pool worker)",
                self.data.length(),
                self.ports.length()
            ));
        }
        match self
            .data
            .iter()
            .position(|d| !d.is_instance_of::<SharedArrayBuffer>())
        {
            Some(i) => Err(format!("handles.data[{i}]: expected a SharedArrayBuffer")),
            None => Ok(()),
        }
    }
}

impl LoadWeights {
    fn check(&self) -> Result<(), String> {
        if self.model == Model::Xfeat {
            return Ok(());
        }
        let field = |k: &str| Reflect::get(&self.source, &k.into()).unwrap_or_default();
        let has_url = self.source.is_object() && field("url").as_string().is_some();
        let has_file = self.source.is_object() && field("file").is_instance_of::<web_sys::Blob>();
        if has_url || has_file {
            Ok(())
        } else {
            Err("source: VGGT's weights need {url} or {file} (a File)".into())
        }
    }
}

/// Reads `m`'s `kind` and hands it to `by_kind`; errors start with `what`.
fn read(
    m: &JsValue,
    what: &str,
    by_kind: impl Fn(&str, &JsValue) -> Result<JsValue, String>,
) -> Result<JsValue, JsError> {
    let kind = if m.is_object() {
        Reflect::get(m, &"kind".into())
            .unwrap_or_default()
            .as_string()
    } else {
        None
    };
    let Some(kind) = kind else {
        return Err(JsError::new(&format!(
            "{what}: expected an object with a string `kind`"
        )));
    };
    by_kind(&kind, m).map_err(|e| JsError::new(&format!("{what} `{kind}`: {e}")))
}

/// Deserialises `m` as `T`, checks it, and serialises it back with its `kind` (absent fields as
/// null).
fn check<T: Serialize + DeserializeOwned>(
    kind: &str,
    m: &JsValue,
    valid: impl Fn(&T) -> Result<(), String>,
) -> Result<JsValue, String> {
    let fields = Object::assign(&Object::new(), m.unchecked_ref());
    let _ = Reflect::delete_property(&fields, &"kind".into());
    let (t, out) = parse::<T>(&fields.into())?;
    valid(&t)?;
    Reflect::set(&out, &"kind".into(), &kind.into()).map_err(|_| "unwritable".to_string())?;
    Ok(out)
}

/// Deserialises `v` as `T` and serialises it back (absent fields as null), refusing a field `T`
/// does not have (serde-wasm-bindgen reads a struct's own fields only, so `deny_unknown_fields`
/// does not).
pub(crate) fn parse<T: Serialize + DeserializeOwned>(v: &JsValue) -> Result<(T, JsValue), String> {
    let t: T = serde_wasm_bindgen::from_value(v.clone()).map_err(|e| {
        let e = JsValue::from(e);
        e.dyn_ref::<js_sys::Error>()
            .map_or_else(|| format!("{e:?}"), |e| e.message().into())
    })?;
    let ser = serde_wasm_bindgen::Serializer::new().serialize_missing_as_null(true);
    let out = t.serialize(&ser).map_err(|e| e.to_string())?;
    match unknown_field(v, &out, "") {
        Some(f) => Err(format!("unknown field `{f}`")),
        None => Ok((t, out)),
    }
}

/// The first field of `given` (a plain object, and so on down) that `read` lacks.
fn unknown_field(given: &JsValue, read: &JsValue, path: &str) -> Option<String> {
    if !given.is_object() || !read.is_object() || Object::is(given, read) || given.is_array() {
        return None;
    }
    Object::keys(given.unchecked_ref::<Object>())
        .iter()
        .find_map(|k| {
            let name = format!("{path}{}", k.as_string().unwrap_or_default());
            match Reflect::has(read, &k) {
                Ok(true) => {
                    let (g, r) = (Reflect::get(given, &k).ok()?, Reflect::get(read, &k).ok()?);
                    unknown_field(&g, &r, &format!("{name}."))
                }
                _ => Some(name),
            }
        })
}

fn unknown(known: &str) -> String {
    format!("no such message (expected one of: {known})")
}
