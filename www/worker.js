// The pipeline's Web Worker: fetches the gallery's XYZ tiles or GeoTIFF orthophoto (a COG URL by
// range requests, as the wasm reader asks; the others with a concurrency
// limit, timeout, retries but not on 403/404; failed tiles are reported and the run goes on with
// what arrived), loads the VGGT
// weights when that engine is chosen and XFeat's when the learned matcher is (www/weights.js), then runs the wasm pipeline with the tile
// descriptors kept in IndexedDB (www/descriptors.js), posting progress. The page cancels by terminating the worker.
import init, { xyzTiles, runScene, workerMessage } from "../pkg/uavloc.js";
import * as weightsStore from "./weights.js";
import * as descriptorStore from "./descriptors.js";
import { client } from "./pool.js";

const CONCURRENCY = 6;
const TIMEOUT_MS = 15000;
const RETRIES = 2;

const ready = init().then(() => postMessage({ kind: "ready" }));

async function fetchTile(url) {
  let last = "";
  for (let attempt = 0; attempt <= RETRIES; attempt++) {
    const ctrl = new AbortController();
    const timer = setTimeout(() => ctrl.abort(), TIMEOUT_MS);
    try {
      const r = await fetch(url, { signal: ctrl.signal });
      if (r.ok) return new Uint8Array(await r.arrayBuffer());
      last = `HTTP ${r.status}`;
      if (r.status === 404 || r.status === 403) break; // Retrying will not help.
    } catch (e) {
      last = e.name === "AbortError" ? `no answer in ${TIMEOUT_MS / 1000} s` : String(e.message || e);
    } finally {
      clearTimeout(timer);
    }
    await new Promise((res) => setTimeout(res, 300 * 2 ** attempt));
  }
  throw new Error(last);
}

// Fills `files` with every tile the scene needs that it does not hold; returns url -> why.
async function fetchTiles(sceneJson, files, base) {
  const todo = xyzTiles(sceneJson).filter((t) => !files.has(t.url));
  const failed = new Map();
  let done = 0;
  const next = async () => {
    while (todo.length) {
      const t = todo.pop();
      const remote = /^https?:\/\//.test(t.url);
      try {
        if (!remote && base === null) throw new Error("not among the scene's files");
        files.set(t.url, await fetchTile(remote ? t.url : new URL(t.url, base).href));
      } catch (e) {
        failed.set(t.url, e.message);
      }
      done++;
      postMessage({ kind: "progress", stage: `satellite tiles ${done}/${done + todo.length}` + (failed.size ? ` (${failed.size} failed)` : ""), share: 0 });
    }
  };
  await Promise.all(Array.from({ length: CONCURRENCY }, next));
  if (failed.size) {
    const first = [...failed].slice(0, 3).map(([u, why]) => `${u}: ${why}`).join("; ");
    postMessage({ kind: "warning", text: `${failed.size} satellite images could not be fetched (XYZ tiles are left black, WMS candidates out: ${first}${failed.size > 3 ? "; …" : ""})` });
  }
  return failed;
}

// An orthophoto on a web server (a COG URL) is read by range requests from the wasm GeoTIFF
// reader (src/scene/remote.rs), synchronously: a worker may block on an XMLHttpRequest. Throws
// when the request fails; the reader checks the status and the sizes. `ranged` counts the GETs.
const ranged = new Map();
self.uavlocHttp = (method, url, first, last) => {
  const x = new XMLHttpRequest();
  x.open(method, url, false);
  x.responseType = "arraybuffer";
  x.timeout = 60000;
  if (method === "GET") x.setRequestHeader("Range", `bytes=${first}-${last}`);
  try {
    x.send();
  } catch (e) {
    throw new Error(`${method} failed (${e.name}: the server is unreachable or too slow, does not let this site read it (CORS), or is plain http on another machine (the page reaches https and this machine only))`);
  }
  const body = x.response ? new Uint8Array(x.response) : new Uint8Array(0);
  if (method === "GET") {
    const seen = ranged.get(url) ?? { requests: 0, bytes: 0 };
    ranged.set(url, { requests: seen.requests + 1, bytes: seen.bytes + body.length });
  }
  return { status: x.status, contentRange: x.getResponseHeader("Content-Range"), contentLength: x.getResponseHeader("Content-Length"), body };
};

// One line per orthophoto read by range requests in the last run.
function rangedNote() {
  const lines = [...ranged].map(([url, r]) => `${url}: ${r.requests} range requests, ${(r.bytes / 1024).toFixed(0)} KB`);
  ranged.clear();
  if (lines.length) postMessage({ kind: "info", text: `orthophoto read by range requests: ${lines.join("; ")}` });
}

// The weights this worker holds or is loading, by model ("vggt", "xfeat"): {key, promise of the
// bytes}. runScene keeps the VGGT model built from them while the same array comes back.
const held = {};

// XFeat's weights as `uavloc serve` serves them (scripts/models.sh puts them in the models folder).
const XFEAT = { url: new URL("../models/xfeat/xfeat.pt", self.location.href).href };

function ensureWeights(source, model = "vggt") {
  const key = weightsStore.storageKey(source);
  const weights = held[model];
  if (weights && weights.key === key) return weights.promise;
  const name = weightsStore.label(source);
  const promise = weightsStore.load(source, (loaded, total, from) =>
    postMessage({ kind: "weights-progress", model, name, loaded, total, from })).then((got) => {
    postMessage({ kind: "weights", model, name, bytes: got.bytes.length, from: got.from });
    if (got.warning) postMessage({ kind: "warning", text: got.warning });
    return got.bytes;
  });
  held[model] = { key, promise };
  // A failed load is not kept: the next request tries again.
  promise.catch(() => { if (held[model]?.promise === promise) delete held[model]; });
  return promise;
}

// The learned matcher's weights, or a warning and the correlation matcher when they cannot be had.
async function withXfeat(options) {
  if (!options.matcher || options.matcher === "correlation") return;
  try {
    options.xfeat = await ensureWeights(XFEAT, "xfeat");
  } catch (err) {
    postMessage({ kind: "warning", text: `the learned matcher's XFeat weights could not be loaded (${err.message || err}); ` +
      "running the correlation matcher instead. Run scripts/models.sh where uavloc serve runs, then reload." });
    options.matcher = "correlation";
  }
}

// The page's pool (www/pool.js), once it has sent one; a run that asks for it exposes it to the
// wasm pipeline as self.uavlocPool (src/web/pool.rs).
let pool = null;

// Every message is checked first (src/web/messages.rs): a malformed one is answered with an error.
onmessage = async (e) => {
  let m;
  try {
    await ready;
    m = workerMessage(e.data);
  } catch (err) {
    postMessage({ kind: "error", text: String(err.message || err) });
    return;
  }
  if (m.kind === "pool") {
    pool = client(m.handles, postMessage);
    return;
  }
  if (m.kind === "forget") {
    for (const k of Object.keys(held)) delete held[k];
    return;
  }
  if (m.kind === "weights" && m.model === "xfeat") {
    await withXfeat({ matcher: "learned" });
    return;
  }
  if (m.kind === "weights") {
    try {
      await ensureWeights(m.source);
    } catch (err) {
      postMessage({ kind: "weights-error", text: String(err.message || err) });
    }
    return;
  }
  if (m.kind !== "run") return;
  self.uavlocPool = m.usePool && pool ? pool : undefined;
  try {
    const t0 = performance.now();
    const options = { ...m.options };
    if (options.engine === "vggt") {
      try {
        options.weights = await ensureWeights(m.weights);
      } catch (err) {
        postMessage({ kind: "weights-error", text: String(err.message || err), inRun: true });
        throw new Error(`VGGT weights: ${err.message || err}`);
      }
    }
    await withXfeat(options);
    const failed = await fetchTiles(m.sceneJson, m.files, m.base);
    options.descriptors = await descriptorStore.load();
    ranged.clear();
    const page = await runScene(m.sceneJson, m.files, failed, options, (stage, share) => postMessage({ kind: "progress", stage, share }));
    rangedNote();
    for (const text of page.notes) postMessage({ kind: "info", text });
    await descriptorStore.save(page.descriptors);
    delete page.descriptors;
    postMessage({ kind: "done", page, ms: performance.now() - t0, poolMemory: self.uavlocPool?.memory() ?? null });
  } catch (err) {
    rangedNote();
    postMessage({ kind: "error", text: String(err.message || err) });
  }
};
