// The page's VGGT controls: the weights by URL or file (the worker loads and stores them, see
// www/weights.js), an optional config.json, the load's progress and size, and "forget stored
// weights". User text reaches the page through textContent only.
import * as store from "./weights.js";

const $ = (id) => document.getElementById(id);

// What the next run uses: the weights' source ({url} or {file}) and the config.json text
// (null: VGGT-1B).
export const vggt = { source: null, config: null };

let hooks = null;
let loading = false;

function info(text) {
  $("vggt-info").textContent = text;
}

function setLoading(on) {
  loading = on;
  hooks.loading(on);
}

async function showStored() {
  try {
    const list = await store.stored();
    $("vggt-stored").textContent = list.length
      ? `stored: ${list.map((s) => `${store.label({ url: s.url })} (${store.mb(s.bytes)} MB)`).join(", ")}`
      : "nothing stored";
  } catch (e) {
    $("vggt-stored").textContent = `browser storage unavailable (${e.message || e})`;
  }
}

function load(source) {
  vggt.source = source;
  $("vggt-progress").value = 0;
  info(`${store.label(source)}: starting…`);
  setLoading(true);
  hooks.post({ kind: "weights", source });
}

function fromUrl() {
  const url = $("vggt-url").value.trim();
  if (!url) throw new Error("enter the URL of the VGGT weights (model.safetensors or model.pt)");
  if (!/^https?:\/\//.test(url) && (url.includes(":") || url.startsWith("//"))) {
    throw new Error("the weights URL must be http(s):// or relative to this page");
  }
  // Absolute: the worker would resolve a relative URL against its own script.
  load({ url: new URL(url, location.href).href });
}

async function readConfig(file) {
  if (!file) {
    vggt.config = null;
    $("vggt-config-info").textContent = "default: VGGT-1B";
    return;
  }
  const text = await file.text();
  try {
    JSON.parse(text);
  } catch (e) {
    vggt.config = null;
    $("vggt-config").value = "";
    $("vggt-config-info").textContent = "default: VGGT-1B";
    throw new Error(`${file.name}: not JSON (${e.message})`);
  }
  vggt.config = text;
  $("vggt-config-info").textContent = `${file.name} (${text.length} bytes)`;
}

// Messages of kind weights, weights-progress and weights-error from the worker.
export function onWeights(m) {
  if (m.kind === "weights-progress") {
    const total = m.total ? ` / ${store.mb(m.total)}` : "";
    info(`${m.name}: ${store.mb(m.loaded)}${total} MB (${m.from})`);
    $("vggt-progress").value = m.total ? m.loaded / m.total : 0;
  } else if (m.kind === "weights") {
    setLoading(false);
    $("vggt-progress").value = 1;
    info(`${m.name}: ${store.mb(m.bytes)} MB, from ${m.from}`);
    showStored();
  } else if (m.kind === "weights-error") {
    setLoading(false);
    $("vggt-progress").value = 0;
    info("No weights loaded.");
    if (!m.inRun) hooks.message(m.text);
  }
}

// The worker was stopped (Cancel): a load in flight is gone with it.
export function stopped() {
  if (!loading) return;
  setLoading(false);
  $("vggt-progress").value = 0;
  info("Loading cancelled.");
}

// hooks: post(message to the worker), message(text), loading(on), guard(f).
export function setupVggt(h) {
  hooks = h;
  const radios = document.querySelectorAll('input[name="engine"]');
  const toggle = () => { $("vggt-opts").hidden = !document.querySelector('input[name="engine"][value="vggt"]').checked; };
  radios.forEach((r) => r.addEventListener("change", toggle));
  toggle();
  $("vggt-load").addEventListener("click", h.guard(fromUrl));
  $("vggt-file").addEventListener("change", h.guard((e) => { if (e.target.files[0]) load({ file: e.target.files[0] }); }));
  $("vggt-config").addEventListener("change", h.guard((e) => readConfig(e.target.files[0])));
  $("vggt-forget").addEventListener("click", h.guard(async () => {
    h.post({ kind: "forget" });
    await store.forget();
    vggt.source = null;
    $("vggt-progress").value = 0;
    info("Stored weights forgotten; no weights loaded.");
    showStored();
  }));
  showStored();
}
