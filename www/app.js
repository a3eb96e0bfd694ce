// The app page: loads a clip (demo, video, images, scene folder or zip), runs the pipeline in a
// Web Worker (www/worker.js) and shows the results on the Leaflet map drawn by the wasm module.
// User-provided text only reaches the page through textContent.
import init, { version, pageMessage, parseScene, initMap, mapBounds, showResults, unzipScene, drawArea, showArea } from "../pkg/uavloc.js";
import { sampleVideo, imageScene, LIMITS } from "./clip.js";
import { vggt, setupVggt, onWeights, stopped } from "./vggt.js";
import { showTimings } from "./timings.js";
import { poolSize, startPool } from "./pool.js";

const $ = (id) => document.getElementById(id);
const DEMO_BASE = "scene/";

// The clip being worked on: {sceneJson, files: Map(path -> Uint8Array), base, label, scene};
// `base` is the absolute URL that relative tile paths are fetched from (null: only the files).
let current = null;
let worker = null;
// The pipeline worker's pool (www/pool.js): {size, handles, terminate}; `broken` once a run found
// a worker of it dead or failing (it is then replaced).
let pool = null;
// How the last run was split, for the timings panel.
let poolNote = "";
let lastPage = null;
let thumbs = [];
let videoFile = null;
// The video's DJI flight log, dropped with it: {name, bytes} or null.
let flightLogFile = null;
// The GeoTIFF orthophoto chosen in the satellite form: {name, bytes}; null: the XYZ source.
let ortho = null;

function message(text, kind = "error") {
  const li = document.createElement("li");
  li.className = kind;
  li.textContent = text;
  $("messages").append(li);
}

function clearMessages() {
  $("messages").replaceChildren();
}

function setStage(text, share) {
  $("stage").textContent = text;
  if (share !== undefined) $("progress").value = share;
}

function setRunning(running) {
  $("run").disabled = running || !current;
  $("demo").disabled = running;
  $("cancel").disabled = !running;
}

// Frame thumbnails for the strip and the map's hover cards (blob: URLs).
function showStrip(scene, files) {
  thumbs.forEach((u) => URL.revokeObjectURL(u));
  thumbs = scene.frames.map((f) => {
    const bytes = files.get(f.image);
    return bytes ? URL.createObjectURL(new Blob([bytes])) : null;
  });
  const strip = $("strip");
  strip.replaceChildren();
  thumbs.forEach((u, i) => {
    if (!u) return;
    const img = document.createElement("img");
    img.src = u;
    img.alt = `frame ${i}`;
    img.title = scene.frames[i].image;
    strip.append(img);
  });
}

function setClip(sceneJson, files, base, label) {
  let scene;
  try {
    scene = parseScene(sceneJson);
  } catch (e) {
    message(`${label}: ${e}`);
    return false;
  }
  current = { sceneJson, files, base, label, scene };
  showStrip(scene, files);
  const g = scene.gallery;
  const gallery = g.kind === "tiles" ? `${g.tiles.length} tiles` : g.kind === "geotiff" ? `GeoTIFF ${g.url}` :
    g.kind === "wms" ? `WMS ${g.url} (${g.layers})` : `XYZ z${g.zoom} ${g.url}`;
  $("clip-info").textContent = `${label}: ${scene.frames.length} frames, gallery ${gallery}` +
    (scene.ground_truth ? ", with ground truth" : "") + (scene.gnss ? `, with the drone's GNSS (${scene.gnss.source})` : "");
  if (g.kind === "xyz") {
    // Concatenated, not new URL(): that would percent-encode the template's braces.
    const url = g.url.includes("://") || base === null ? g.url : base + g.url;
    initMap("map", url, g.zoom, g.bbox, (g.bbox.north + g.bbox.south) / 2, (g.bbox.east + g.bbox.west) / 2, g.zoom - 2);
  }
  setRunning(false);
  return true;
}

async function fetchBytes(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return new Uint8Array(await r.arrayBuffer());
}

async function loadDemo() {
  clearMessages();
  setStage("loading the demo scene…", 0);
  const r = await fetch(DEMO_BASE + "scene-xyz.json");
  if (!r.ok) throw new Error(`the demo scene is not served (${DEMO_BASE}scene-xyz.json: HTTP ${r.status}); start it with scripts/demo.sh`);
  const text = await r.text();
  const scene = parseScene(text);
  const files = new Map();
  await Promise.all(scene.frames.map(async (f) => files.set(f.image, await fetchBytes(DEMO_BASE + f.image))));
  return setClip(text, files, new URL(DEMO_BASE, location.href).href, "demo scene");
}

// A scene's files handed over as File objects with relative paths.
async function sceneFromFiles(list) {
  const files = new Map();
  let sceneJson = null;
  let total = 0;
  for (const f of list) {
    total += f.size;
    if (total > LIMITS.sceneBytes) throw new Error(`the files are over ${LIMITS.sceneBytes >> 20} MB together`);
    const rel = (f.webkitRelativePath || f.name).split("/").slice(f.webkitRelativePath ? 1 : 0).join("/");
    const bytes = new Uint8Array(await f.arrayBuffer());
    if (rel === "scene.json") sceneJson = new TextDecoder().decode(bytes);
    files.set(rel, bytes);
  }
  return { sceneJson, files };
}

// The tile URL template: http(s):// or relative to this page, with {z}, {x} and {y}.
function checkedUrl() {
  const url = $("xyz-url").value.trim();
  if (!/^https?:\/\//.test(url) && (url.includes(":") || url.startsWith("/") || url.startsWith("\\"))) {
    throw new Error("the XYZ URL must be http(s):// or relative to this page");
  }
  if (!["{z}", "{x}", "{y}"].every((k) => url.includes(k))) throw new Error("the XYZ URL needs {z}, {x} and {y}");
  return url;
}

// The gallery of the satellite form: the chosen GeoTIFF or COG URL (its search area optional:
// a COG is read only inside it) or the WMS or XYZ source (its search area required).
function satelliteForm() {
  const num = (id) => Number($(id).value);
  const bbox = { west: num("bb-w"), south: num("bb-s"), east: num("bb-e"), north: num("bb-n") };
  const noArea = ["bb-w", "bb-s", "bb-e", "bb-n"].some((id) => $(id).value === "");
  const cog = $("cog-url").value.trim();
  if (!ortho && cog && !/^https?:\/\//.test(cog)) throw new Error("the COG URL must be http(s)://");
  const orthoUrl = ortho ? ortho.name : cog;
  if (orthoUrl) {
    const g = { kind: "geotiff", url: orthoUrl, crop_px: num("xyz-crop"), stride_px: num("xyz-stride") };
    return noArea ? g : { ...g, bbox };
  }
  if (noArea) throw new Error("set the search area: type W, S, E, N, draw it on the map or use the map view");
  const wms = $("wms-url").value.trim();
  if (wms) {
    if (!/^https?:\/\//.test(wms)) throw new Error("the WMS URL must be http(s)://");
    return { kind: "wms", url: wms, layers: $("wms-layers").value.trim(), crs: $("wms-crs").value, bbox,
      crop_px: num("xyz-crop"), stride_px: num("xyz-stride"), meters_per_pixel: num("wms-mpp") };
  }
  const url = checkedUrl();
  return { kind: "xyz", url, zoom: num("xyz-zoom"), bbox, crop_px: num("xyz-crop"), stride_px: num("xyz-stride") };
}

// A clip's files with the form's orthophoto among them.
function withOrtho(made) {
  if (ortho) made.files.set(ortho.name, ortho.bytes);
  return made;
}

async function setOrtho(file) {
  if (file.size > LIMITS.sceneBytes) throw new Error(`${file.name} is over ${LIMITS.sceneBytes >> 20} MB`);
  ortho = { name: file.name, bytes: new Uint8Array(await file.arrayBuffer()) };
  $("ortho-info").textContent = `${file.name} (${(file.size / 2 ** 20).toFixed(1)} MB): the gallery of your clips`;
  $("ortho-clear").hidden = false;
}

function clearOrtho() {
  ortho = null;
  $("ortho-file").value = "";
  $("ortho-info").textContent = "(or drop a .tif; EPSG:4326, 3857 or UTM, north-up, 8-bit)";
  $("ortho-clear").hidden = true;
}

async function loadDropped(list) {
  clearMessages();
  list = [...list];
  const tif = list.find((f) => /\.tiff?$/i.test(f.name));
  if (tif && !list.some((f) => f.name === "scene.json" || f.name.toLowerCase().endsWith(".zip"))) {
    await setOrtho(tif);
    list = list.filter((f) => f !== tif);
    if (list.length === 0) return message(`${tif.name}: the gallery of the next clip you load`, "info");
  }
  if (list.length === 0) return;
  const zip = list.find((f) => f.name.toLowerCase().endsWith(".zip"));
  const video = list.find((f) => f.type.startsWith("video/"));
  const json = list.find((f) => f.name === "scene.json" || (f.webkitRelativePath || "").endsWith("/scene.json"));
  if (zip) {
    if (zip.size > LIMITS.sceneBytes) throw new Error(`${zip.name} is over ${LIMITS.sceneBytes >> 20} MB`);
    const files = unzipScene(new Uint8Array(await zip.arrayBuffer()), zip.name);
    const text = new TextDecoder().decode(files.get("scene.json"));
    return setClip(text, files, null, zip.name);
  }
  if (json) {
    const { sceneJson, files } = await sceneFromFiles(list);
    return setClip(sceneJson, files, null, "scene folder");
  }
  const srt = list.find((f) => /\.srt$/i.test(f.name));
  if (srt && !video) message(`${srt.name}: a DJI flight log goes with its video: drop both together`, "warning");
  if (video) {
    if (video.size > LIMITS.videoBytes) throw new Error(`${video.name} is over ${LIMITS.videoBytes >> 20} MB`);
    if (srt && srt.size > LIMITS.logBytes) throw new Error(`${srt.name} is over ${LIMITS.logBytes >> 20} MB`);
    flightLogFile = srt ? { name: srt.name, bytes: new Uint8Array(await srt.arrayBuffer()) } : null;
    videoFile = video;
    $("video-opts").hidden = false;
    return sampleCurrentVideo();
  }
  const images = list.filter((f) => f.type.startsWith("image/"));
  if (images.length === 0) throw new Error("no video, image, scene.json or .zip among the dropped files");
  const { sceneJson, files, notes } = withOrtho(await imageScene(images, satelliteForm(), cameraForm()));
  notes.forEach((n) => message(n, "info"));
  return setClip(sceneJson, files, location.href, `${images.length} images`);
}

// The camera the form gives: {hfov_deg, distortion}, null where left empty (estimated).
function cameraForm() {
  const v = $("hfov").value;
  const lens = $("lens").value.trim();
  let distortion = null;
  if (lens !== "") {
    const parts = lens.split(",").map((x) => x.trim());
    const k = parts.map(Number);
    if (parts.length > 2 || parts.some((x) => x === "") || !k.every(Number.isFinite)) {
      throw new Error(`lens distortion ${JSON.stringify(lens)} is not "k1" or "k1, k2" (numbers)`);
    }
    distortion = { k1: k[0], k2: k[1] ?? 0 };
  }
  return { hfov_deg: v === "" ? null : Number(v), distortion };
}

async function sampleCurrentVideo() {
  if (!videoFile) return;
  const count = Number($("video-count").value);
  const every = Number($("video-every").value);
  setStage(`sampling ${videoFile.name}…`, 0);
  const { sceneJson, files, notes } = withOrtho(await sampleVideo(videoFile, { count, every }, satelliteForm(), cameraForm(),
    (share) => setStage(`sampling ${videoFile.name}…`, share), flightLogFile));
  setStage("", 0);
  notes.forEach((n) => message(n, "info"));
  return setClip(sceneJson, files, location.href, videoFile.name);
}

// Whether this browser starts module workers: one that cannot (Firefox before 114) never reads
// the option's `type` and would fail on the worker's first `import`.
const MODULE_WORKERS = (() => {
  let read = false;
  try {
    new Worker(new URL("./pool-worker.js", import.meta.url), { get type() { read = true; return "module"; } }).terminate();
  } catch {
    // A browser that reads `type` and still throws: the worker's own start will say why.
  }
  return read;
})();
const NO_MODULE_WORKERS = "this browser cannot start module Web Workers, which uavloc's pipeline and its pool run in " +
  "(Chrome 80, Firefox 114, Safari 15 and later can): the page can show a scene but not localize it";

function newWorker() {
  if (!MODULE_WORKERS) throw new Error(NO_MODULE_WORKERS);
  worker = new Worker(new URL("./worker.js", import.meta.url), { type: "module" });
  worker.onmessage = (e) => {
    let m;
    try {
      m = pageMessage(e.data);
    } catch (err) {
      m = { kind: "error", text: String(err.message || err) };
    }
    onWorker(m);
  };
  worker.onerror = (e) => {
    message(`the worker failed: ${e.message || e}`);
    stopWorker();
  };
}

function stopWorker() {
  if (worker) worker.terminate();
  worker = null;
  stopPool();
  stopped();
  setRunning(false);
}

function stopPool() {
  if (pool) pool.terminate();
  pool = null;
}

// The pool the run asks for, started (or kept) and handed to the pipeline's worker; whether the
// run uses one, and `poolNote` saying how many workers and why not more.
async function ensurePool() {
  const want = poolSize($("workers").value);
  poolNote = want.note;
  if (want.size <= 1) return false;
  if (pool && (pool.size !== want.size || pool.broken)) stopPool();
  if (!pool) {
    try {
      pool = await startPool(want.size);
    } catch (e) {
      poolNote = `one worker: the pool did not start (${e.message || e})`;
      message(poolNote, "warning");
      return false;
    }
    worker.postMessage({ kind: "pool", handles: pool.handles }, pool.handles.ports);
  }
  return true;
}

function engine() {
  return document.querySelector('input[name="engine"]:checked').value;
}

async function run() {
  if (!current) return;
  clearMessages();
  if (engine() === "vggt" && !vggt.source) {
    message("VGGT needs its weights: enter their URL and press “Load from the URL”, or choose the file");
    return;
  }
  if (!worker) newWorker();
  setRunning(true);
  setStage("starting…", 0);
  document.body.dataset.run = "running";
  const options = { top_k: Number($("top-k").value), refine: Number($("refine").value), validation: $("validation").value, matcher: $("matcher").value, xfeat_device: $("xfeat-device").value };
  if (engine() === "vggt") {
    options.engine = "vggt";
    if (vggt.config !== null) options.vggt_config = vggt.config;
  }
  // Copies: the page keeps its own files for thumbnails and reruns.
  const files = new Map([...current.files].map(([k, v]) => [k, v.slice()]));
  const usePool = await ensurePool();
  worker.postMessage({ kind: "run", sceneJson: current.sceneJson, files, base: current.base, options, weights: vggt.source, usePool });
}

// The learned matcher's weights, loaded by the worker from uavloc serve's /models/ (or browser
// storage) as a run starts.
function onXfeat(m) {
  if (m.kind === "weights-progress") setStage(`XFeat weights: ${(m.loaded / 2 ** 20).toFixed(1)} MB (${m.from})`, m.total ? m.loaded / m.total : 0);
  else if (m.kind === "weights") message(`XFeat weights (Apache-2.0): ${(m.bytes / 2 ** 20).toFixed(1)} MB from ${m.from}`, "info");
}

function onWorker(m) {
  if (m.kind.startsWith("weights") && m.model === "xfeat") onXfeat(m);
  else if (m.kind.startsWith("weights")) onWeights(m);
  else if (m.kind === "ready") $("device").textContent = `uavloc ${version()} — pipeline worker ready`;
  else if (m.kind === "progress") setStage(m.stage, m.share);
  else if (m.kind === "warning") message(m.text, "warning");
  else if (m.kind === "info") message(m.text, "info");
  else if (m.kind === "pool-broken") {
    if (pool) pool.broken = true;
    poolNote = "one worker after the pool failed (see the messages)";
  }
  else if (m.kind === "error") {
    message(m.text);
    setStage("failed", 0);
    setRunning(false);
    document.body.dataset.run = "failed";
  } else if (m.kind === "done") {
    setRunning(false);
    setStage(`finished in ${(m.ms / 1000).toFixed(1)} s`, 1);
    if (m.poolMemory) poolNote += `; their memory ${m.poolMemory.join(" + ")} MiB`;
    showPage(m.page);
    document.body.dataset.run = "finished";
  }
}

function cell(row, text, tag = "td") {
  const c = document.createElement(tag);
  c.textContent = text;
  row.append(c);
}

function table(el, rows) {
  el.replaceChildren();
  for (const [k, v] of rows) {
    const tr = document.createElement("tr");
    cell(tr, k, "th");
    cell(tr, v);
    el.append(tr);
  }
}

let urls = [];
function blobUrl(bytes, type) {
  const u = URL.createObjectURL(new Blob([bytes], { type }));
  urls.push(u);
  return u;
}

function showPage(p) {
  urls.forEach((u) => URL.revokeObjectURL(u));
  urls = [];
  lastPage = p;
  for (const w of p.warnings) message(w, "warning");
  if (p.error) message(`localization failed: ${p.error}`);
  const bev = $("bev");
  if (p.bev_png) {
    bev.src = blobUrl(p.bev_png, "image/png");
    bev.hidden = false;
  } else bev.hidden = true;
  const list = $("candidates");
  list.replaceChildren();
  // The chosen candidate first, then by validation score.
  const order = p.candidates.map((c, i) => i).sort((a, b) =>
    (p.candidates[b].chosen - p.candidates[a].chosen) || (p.candidates[b].score - p.candidates[a].score));
  order.forEach((i) => {
    const c = p.candidates[i];
    const li = document.createElement("li");
    if (c.chosen) li.className = "chosen";
    // Hovering a candidate highlights its footprint on the map.
    li.dataset.rank = c.rank;
    const paths = () => document.querySelectorAll(`.uavloc-candidate.rank-${c.rank}`);
    li.addEventListener("mouseenter", () => paths().forEach((e) => e.classList.add("hover")));
    li.addEventListener("mouseleave", () => paths().forEach((e) => e.classList.remove("hover")));
    const img = document.createElement("img");
    if (p.candidate_thumbs) img.src = blobUrl(p.candidate_thumbs[i], "image/jpeg");
    img.alt = `tile ${c.id}`;
    const text = document.createElement("span");
    text.textContent = `${c.id} — score ${c.score.toFixed(3)} (retrieval ${c.retrieval.toFixed(3)}, geometric ${c.geometric.toFixed(2)}, feature ${c.feature.toFixed(2)})` +
      (c.iou !== null ? `, IoU ${c.iou.toFixed(2)}` : "") + (c.chosen ? " ★ chosen" : "");
    li.append(img, text);
    list.append(li);
  });
  const m = p.metrics;
  const conf = p.confidence !== null ? p.confidence.toFixed(2) + (p.agreement !== null ? ` (agreement ${p.agreement.toFixed(2)})` : "") : "—";
  // Figures are null where nothing was localized.
  const fixed = (v, digits, unit = "") => (typeof v === "number" ? `${v.toFixed(digits)}${unit}` : "—");
  const g = p.gnss_metrics;
  const gnssRows = g ? [
    [`against the drone's GNSS (${p.gnss_source}; not exact truth): position error median`, fixed(g.gpe_m?.median, 2, " m")],
    ["against the drone's GNSS: MSR@10 m / @25 m", `${fixed(g.msr?.["10"], 2)} / ${fixed(g.msr?.["25"], 2)}`],
  ] : [];
  table($("metrics"), (m ? [
    ["frames localized", `${m.frames_localized} / ${m.frames}`],
    ["R@1 / R@5 / R@10", `${m["r@1"]} / ${m["r@5"]} / ${m["r@10"]}`],
    ["AP", fixed(m.ap, 3)],
    ["position error median", fixed(m.gpe_m?.median, 2, " m")],
    ["heading error median", fixed(m.he_deg?.median, 2, "°")],
    ["MSR@10 m", fixed(m.msr?.["10"], 2)],
    ["confidence", conf],
  ] : [["ground truth", "none in this scene"], ["confidence", conf]]).concat(gnssRows));
  const c = p.confidence_parts;
  table($("confidence"), c ? [
    ["agreement (the clip's halves, covering tiles)", fixed(c.agreement, 2)],
    ["strength (peak correlation)", `${fixed(c.strength, 2)} (${fixed(c.peak, 3)})`],
    ["distinctness (margin over the tile's next place)", `${fixed(c.distinctness, 2)} (${fixed(c.margin, 3)})`],
    ["runner-up place's confidence, taken off", fixed(c.rival, 2)],
    ["the gallery mosaic's least lead (recorded)", fixed(c.mosaic_lead, 3)],
  ] : []);
  showTimings($("timing-bar"), $("timings"), p.result.stages);
  $("timings-note").textContent = poolNote;
  showPlots(p.plots);
  const frames = p.result.frames.map((f, i) => ({
    lat: f.lat, lon: f.lon, heading_deg: f.heading_deg, image: f.image,
    t: current.scene.frames[i]?.t ?? null, thumb: thumbs[i] ?? null,
  }));
  const overlay = p.overlay_png && p.bev.overlay_bounds ? { url: blobUrl(p.overlay_png, "image/png"), bounds: p.bev.overlay_bounds } : null;
  showResults({
    frames, truth: p.truth, overlay, gnss: p.gnss.map((f) => ({ lat: f.lat, lon: f.lon })),
    candidates: p.candidates.map((c) => ({ id: c.id, rank: c.rank, score: c.score, chosen: c.chosen, bounds: c.bounds })),
  });
  for (const id of ["export-json", "export-geojson", "export-csv"]) $(id).disabled = false;
}

// The run's SVG plots (made by uavloc from the metrics; scene names escaped there), parsed as
// SVG rather than set as HTML, each with an export button.
function showPlots(plots) {
  const box = $("plots");
  const exports = $("export-plots");
  box.replaceChildren();
  exports.replaceChildren();
  if (!plots.length) {
    const p = document.createElement("p");
    p.className = "muted";
    p.textContent = "no ground truth in this scene: nothing to plot";
    box.append(p);
    return;
  }
  for (const { name, svg } of plots) {
    const doc = new DOMParser().parseFromString(svg, "image/svg+xml");
    const node = document.importNode(doc.documentElement, true);
    node.dataset.file = name;
    box.append(node);
    const b = document.createElement("button");
    b.type = "button";
    b.textContent = name;
    b.addEventListener("click", () => download(name, svg, "image/svg+xml"));
    exports.append(b);
  }
}

function download(name, text, type) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(new Blob([text], { type }));
  a.download = name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

function guard(f) {
  return (...args) => Promise.resolve(f(...args)).catch((e) => {
    message(String(e.message || e));
    setStage("", 0);
    setRunning(false);
  });
}

async function main() {
  await init();
  if (MODULE_WORKERS) newWorker();
  else {
    message(NO_MODULE_WORKERS);
    $("timings-note").textContent = "no worker: the browser cannot start module workers";
  }
  $("attribution").textContent = `Satellite: ${$("xyz-attr").value}`;
  $("xyz-attr").addEventListener("input", () => { $("attribution").textContent = `Satellite: ${$("xyz-attr").value}`; });
  // Start on the demo scene's area when it is served (its tiles exist only there).
  const demo = await fetch(DEMO_BASE + "scene-xyz.json").then((r) => (r.ok ? r.text() : null)).catch(() => null);
  const g = demo ? parseScene(demo).gallery : null;
  if (g && g.kind === "xyz") {
    initMap("map", new URL(DEMO_BASE, location.href).href + g.url, g.zoom, g.bbox,
      (g.bbox.north + g.bbox.south) / 2, (g.bbox.east + g.bbox.west) / 2, g.zoom - 3);
  } else {
    initMap("map", $("xyz-url").value, 19, null, 0, 0, 2);
  }
  $("demo").addEventListener("click", guard(async () => { if (await loadDemo()) await run(); }));
  $("run").addEventListener("click", guard(run));
  $("cancel").addEventListener("click", () => {
    stopWorker();
    setStage("cancelled", 0);
  });
  $("files").addEventListener("change", guard((e) => loadDropped(e.target.files)));
  $("folder").addEventListener("change", guard((e) => loadDropped(e.target.files)));
  $("video-sample").addEventListener("click", guard(sampleCurrentVideo));
  const drop = $("drop");
  drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", guard((e) => {
    e.preventDefault();
    drop.classList.remove("over");
    return loadDropped(e.dataTransfer.files);
  }));
  const BOX = ["bb-w", "bb-s", "bb-e", "bb-n"];
  const setArea = (b) => {
    [b.west, b.south, b.east, b.north].forEach((v, i) => { $(BOX[i]).value = v.toFixed(6); });
    showArea(b);
  };
  $("use-view").addEventListener("click", guard(() => setArea(mapBounds())));
  $("draw-area").addEventListener("click", guard(() => {
    message("drag a rectangle on the map to set the search area", "info");
    drawArea(setArea);
  }));
  // Typed bounds are outlined on the map once all four are numbers.
  for (const id of BOX) {
    $(id).addEventListener("change", guard(() => {
      const v = BOX.map((k) => $(k).value);
      if (v.every((x) => x !== "" && Number.isFinite(Number(x)))) {
        const [west, south, east, north] = v.map(Number);
        showArea({ west, south, east, north });
      }
    }));
  }
  $("xyz-url").addEventListener("change", guard(() => {
    initMap("map", checkedUrl(), Number($("xyz-zoom").value), null, NaN, NaN, 0);
  }));
  $("ortho-file").addEventListener("change", guard(async (e) => {
    if (e.target.files[0]) await setOrtho(e.target.files[0]);
  }));
  $("ortho-clear").addEventListener("click", clearOrtho);
  // Choosing the learned matcher loads XFeat's weights at once (a run would otherwise wait).
  $("matcher").addEventListener("change", guard(() => {
    if ($("matcher").value === "correlation") return;
    if (!worker) newWorker();
    worker.postMessage({ kind: "weights", model: "xfeat" });
  }));
  setupVggt({
    post: (m) => {
      if (!worker) newWorker();
      worker.postMessage(m);
    },
    message,
    loading: (on) => { if (document.body.dataset.run !== "running") $("cancel").disabled = !on; },
    guard,
  });
  $("export-json").addEventListener("click", () => download("result.json", JSON.stringify(lastPage.result, null, 2), "application/json"));
  $("export-geojson").addEventListener("click", () => download("trajectory.geojson", JSON.stringify(lastPage.geojson, null, 2), "application/geo+json"));
  $("export-csv").addEventListener("click", () => download("trajectory.csv", lastPage.csv, "text/csv"));
  $("device").textContent = `uavloc ${version()}`;
}

main().catch((e) => { $("device").textContent = `uavloc failed to start: ${e}`; });
