// End-to-end test of the web app: serves it with `uavloc serve`, opens it in headless Chromium
// (playwright-core driving /usr/bin/chromium), runs the demo, waits for the trajectory and checks
// the page; draws a search area on the map; then feeds it a video it cannot decode, too many
// images and an image over the size limit, and checks that it says so and stays usable;
// then chooses the learned matcher (XFeat's weights from /models/, twice: downloaded, then from
// browser storage) and runs the demo with it in the pool (tests/e2e/learned.mjs); then runs the demo with the VGGT engine on the vggt-tiny fixture's weights (served under
// /scene/vggt-tiny/), loads them again from browser storage, forgets them, and asks for a URL
// that answers 404; drops two real photos (their EXIF gives the field of view and the drone's
// GNSS) with a flight log but no video; reads an orthophoto on another server by range requests
// (tests/e2e/cog.mjs); in a browser without WebGPU, runs it on the CPU fallback; last, in one
// without module workers, checks that it says so. Between the first demo run and the rest, the demo runs again with 1, 2 and one worker
// per core (www/pool.js): the results must be the same bytes, and the stages' times are logged
// against UAVLOC_NATIVE_BIN's (a release build) native run of the same scene when it is given.
// Usage: node tests/e2e/app.mjs UAVLOC_BIN SCENE_DIR SCREENSHOT.png
import { spawnSync } from "node:child_process";
import { writeFileSync, readFileSync, mkdirSync, copyFileSync, existsSync } from "node:fs";
import { dirname, join } from "node:path";
import { tmpdir } from "node:os";
import { chromium } from "playwright-core";
import { cogRun } from "./cog.mjs";
import { learnedRun } from "./learned.mjs";
import { serve } from "./serve.mjs";

const [bin, sceneDir, shot] = process.argv.slice(2);
if (!bin || !sceneDir || !shot) {
  console.error("usage: node tests/e2e/app.mjs UAVLOC_BIN SCENE_DIR SCREENSHOT.png");
  process.exit(2);
}
const RUN_TIMEOUT_MS = Number(process.env.UAVLOC_E2E_TIMEOUT_MS || 600000);

function fail(msg) {
  console.error(`e2e: FAILED: ${msg}`);
  process.exitCode = 1;
}

// The vggt-tiny fixture (the same search as build.rs), copied into the scene folder to be served.
const fixture = [process.env.UAVLOC_SHARED, join(import.meta.dirname, "../../../shared"), "/work/shared"]
  .filter(Boolean).map((d) => join(d, "fixtures/vggt-tiny")).find((d) => existsSync(join(d, "config.json")));
if (!fixture) {
  console.error("e2e: the vggt-tiny fixture was not found: set UAVLOC_SHARED to the shared folder");
  process.exit(2);
}
mkdirSync(join(sceneDir, "vggt-tiny"), { recursive: true });
copyFileSync(join(fixture, "weights.safetensors"), join(sceneDir, "vggt-tiny/weights.safetensors"));

const { child: server, url: served } = serve(bin, sceneDir);
const url = await served;
console.log(`e2e: app at ${url}`);

// WebGPU needs --enable-unsafe-webgpu here (SwiftShader); without it there is no adapter.
const launch = (webgpu) => chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: ["--no-sandbox", ...(webgpu ? ["--enable-unsafe-webgpu"] : [])],
  // A hang-up of the calling terminal must not close the browser mid-run.
  handleSIGHUP: false,
});
const browser = await launch(true);
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  const consoleErrors = [];
  page.on("console", (m) => { if (m.type() === "error") consoleErrors.push(m.text()); });
  page.on("pageerror", (e) => consoleErrors.push(String(e)));
  page.on("crash", () => console.error("e2e: the page crashed"));
  if (process.env.UAVLOC_E2E_VERBOSE) page.on("console", (m) => console.log(`page: ${m.type()}: ${m.text()}`));
  await page.goto(url);
  await page.waitForFunction(() => document.getElementById("device").textContent.includes("uavloc"));
  const t0 = Date.now();
  await page.click("#demo");
  await runEnd(page);
  const stage = await page.textContent("#stage");
  console.log(`e2e: demo run: "${stage}" after ${((Date.now() - t0) / 1000).toFixed(1)} s`);
  const errors = await page.$$eval("#messages .error", (l) => l.map((e) => e.textContent));
  if (!stage.startsWith("finished")) fail(`the demo did not finish: ${stage} ${errors.join(" | ")}`);
  const frames = await page.$$eval(".uavloc-frame", (l) => l.length);
  const cands = await page.$$eval(".uavloc-candidate", (l) => l.length);
  const chosen = await page.$$eval(".uavloc-candidate.chosen", (l) => l.length);
  const metrics = await page.$$eval("#metrics tr", (l) => l.map((r) => r.textContent));
  console.log(`e2e: ${frames} frame markers, ${cands} candidate rectangles (${chosen} chosen)`);
  console.log(`e2e: metrics: ${metrics.join("; ")}`);
  if (frames !== 16) fail(`expected 16 frame markers, found ${frames}`);
  if (cands !== 10) fail(`expected 10 candidate rectangles, found ${cands}`);
  if (chosen !== 1) fail(`expected one chosen candidate, found ${chosen}`);
  if (!metrics.some((m) => m.startsWith("R@1"))) fail("no metrics shown");
  // The stage bar: the pipeline's stages in its order, each drawn, none hidden.
  const bar = await page.$$eval("#timing-bar rect.stage", (l) => l.map((r) => r.dataset.stage));
  console.log(`e2e: stage bar: ${bar.join(" → ")}`);
  const order = ["reconstruct", "ground", "BEV", "retrieval", "alignment", "validation", "confirmation", "pose"];
  if (bar.join() !== order.join()) fail(`expected the stage bar ${order.join(" → ")}, found ${bar.join(" → ")}`);
  // The plots: the MSR curve at its 49 thresholds, a dot per localized frame in both error
  // panels, and an export button each.
  const localized = Number((metrics.find((m) => m.startsWith("frames localized")) || "").match(/(\d+) \//)?.[1]);
  const msrPoints = await page.$$eval("#plots svg.msr polyline.series", (l) => l.map((e) => e.getAttribute("points").trim().split(/\s+/).length));
  const gpeDots = await page.$$eval("#plots svg.frame-errors circle.gpe", (l) => l.length);
  const heDots = await page.$$eval("#plots svg.frame-errors circle.he", (l) => l.length);
  const plotExports = await page.$$eval("#export-plots button", (l) => l.map((b) => b.textContent));
  console.log(`e2e: plots: MSR curve points ${msrPoints.join(", ")}; ${gpeDots} position and ${heDots} heading dots for ${localized} localized frames; exports ${plotExports.join(", ")}`);
  if (msrPoints.length !== 1 || msrPoints[0] !== 49) fail(`expected one MSR curve of 49 points, found ${msrPoints.join(", ") || "none"}`);
  if (!(localized > 0) || gpeDots !== localized || heDots !== localized) fail(`expected ${localized} dots in each error panel, found ${gpeDots} and ${heDots}`);
  if (plotExports.join() !== "msr.svg,errors.svg") fail(`expected exports msr.svg, errors.svg, found ${plotExports.join(", ")}`);
  // The confidence's parts, and a candidate's footprint highlighted while its row is hovered.
  const parts = await page.$$eval("#confidence tr", (l) => l.length);
  if (parts !== 5) fail(`expected 5 rows in the confidence table, found ${parts}`);
  const listed = await page.$$eval("#candidates li", (l) => l.length);
  if (listed !== 10) fail(`expected all 10 candidates listed, found ${listed}`);
  await page.hover("#candidates li:nth-child(2)");
  const hovered = await page.$$eval(".uavloc-candidate.hover", (l) => l.map((e) => [...e.classList].find((c) => c.startsWith("rank-"))));
  const rank = await page.$eval("#candidates li:nth-child(2)", (e) => e.dataset.rank);
  if (hovered.length !== 1 || hovered[0] !== `rank-${rank}`) fail(`hovering candidate ${rank} highlighted ${hovered.join(", ") || "nothing"}`);
  mkdirSync(dirname(shot), { recursive: true });
  await page.screenshot({ path: shot, fullPage: true });
  console.log(`e2e: screenshot ${shot}`);

  await poolRuns(page);
  await drawArea(page);

  // A "video" the browser cannot decode: a clear message, and the page still works.
  for (const [id, v] of [["bb-w", "8.54"], ["bb-s", "47.37"], ["bb-e", "8.55"], ["bb-n", "47.38"]]) {
    await page.fill(`#${id}`, v);
  }
  const bad = join(tmpdir(), "uavloc-broken.mp4");
  writeFileSync(bad, Buffer.from("this is not a video".repeat(100)));
  await page.setInputFiles("#files", bad);
  await page.waitForSelector("#messages .error", { timeout: 30000 });
  const msg = await page.textContent("#messages .error");
  console.log(`e2e: broken video: "${msg}"`);
  if (!/cannot decode|could not open/.test(msg)) fail(`unclear message for a broken video: ${msg}`);
  if (await page.isDisabled("#demo")) fail("the demo button is disabled after a bad upload");
  await uploadLimits(page);
  await learnedWeights(page);
  await learnedRun(page, { runEnd, fail });
  await vggtRun(page);
  await photoMetadata(page);
  await cogRun(browser, { bin, synthBin: process.env.UAVLOC_NATIVE_BIN || bin, runEnd, fail });
  const real = consoleErrors.filter((e) => !e.includes("favicon"));
  if (real.length) console.log(`e2e: console errors: ${real.join(" | ")}`);
  await cpuFallback();
  await noModuleWorkers(browser);
} catch (e) {
  fail(String(e.stack || e));
} finally {
  await browser.close();
  server.kill();
}
console.log(process.exitCode ? "e2e: FAILED" : "e2e: passed");

// Choosing the learned matcher loads XFeat's weights from uavloc serve's /models/, and after a
// reload from browser storage.
async function learnedWeights(page) {
  for (const from of ["download", "browser storage"]) {
    await page.selectOption("#matcher", "learned");
    const text = await page.waitForFunction(() => [...document.querySelectorAll("#messages li")]
      .map((m) => m.textContent).find((t) => t.startsWith("XFeat weights")), null, { timeout: 60000 })
      .then((h) => h.jsonValue()).catch(() => "");
    console.log(`e2e: learned matcher: "${text}"`);
    if (!text.endsWith(`from ${from}`)) fail(`expected XFeat's weights from ${from}, found "${text}"`);
    await page.reload();
    await page.waitForFunction(() => document.getElementById("device").textContent.includes("uavloc"));
  }
}

// The demo rerun with 1, 2 and one worker per core: the same result (but its times), the
// worker count said in the timings panel, and the stages' times beside the native ones.
async function poolRuns(page) {
  const runs = [];
  for (const workers of ["1", "2", "auto"]) {
    await page.selectOption("#workers", workers);
    const t0 = Date.now();
    await page.click("#run");
    await runEnd(page);
    const wall = (Date.now() - t0) / 1000;
    const [dl] = await Promise.all([page.waitForEvent("download"), page.click("#export-json")]);
    const result = JSON.parse(readFileSync(await dl.path(), "utf8"));
    const note = await page.textContent("#timings-note");
    const warnings = await page.$$eval("#messages li.warning", (l) => l.map((m) => m.textContent));
    console.log(`e2e: workers ${workers}: ${wall.toFixed(1)} s, "${note}"${warnings.length ? `; warnings: ${warnings.join(" | ")}` : ""}`);
    runs.push({ workers, wall, note, warnings, stages: result.stages, result });
  }
  await poolDeath(page, runs[0].result);
  const cores = await page.evaluate(() => navigator.hardwareConcurrency);
  const isolated = await page.evaluate(() => self.crossOriginIsolated);
  if (!isolated) fail("the page is not cross-origin isolated: the pool cannot start");
  if (!runs[1].note.startsWith(`2 workers (${cores} cores); their memory `)) fail(`workers 2: the timings panel says "${runs[1].note}"`);
  const mib = runs.map((r) => (r.note.match(/memory ([\d +]+) MiB/)?.[1] ?? "").split(" + ").filter(Boolean).map(Number));
  console.log(`e2e: the pool's wasm memory (MiB): ${runs.map((r, i) => `${r.workers} w: ${mib[i].join(" + ") || "none"} = ${mib[i].reduce((a, b) => a + b, 0)}`).join("; ")}`);
  if (mib.flat().some((m) => m >= 1024)) fail("a pool worker used 1 GiB or more");
  if (runs.some((r) => r.warnings.some((w) => w.includes("pool worker")))) fail(`the pool failed: ${runs[1].warnings.join(" | ")}`);
  for (const r of runs.slice(1)) {
    if (timeless(r.result) !== timeless(runs[0].result)) fail(`the result with ${r.workers} workers differs from the single worker's`);
  }
  await page.evaluate(() => window.scrollTo(0, 0)); // The exports scrolled the page.
  // A browser that does not say how many cores it has, or says one: one worker, and why.
  const fallback = await page.evaluate(async () => {
    const { poolSize } = await import("/www/pool.js");
    const say = (n) => Object.defineProperty(navigator, "hardwareConcurrency", { get: () => n, configurable: true });
    say(undefined);
    const none = poolSize("auto");
    say(1);
    const one = poolSize("auto");
    delete navigator.hardwareConcurrency;
    return [none, one];
  });
  console.log(`e2e: the pool without a core count: ${fallback.map((f) => `${f.size}: "${f.note}"`).join("; ")}`);
  if (fallback[0].size !== 1 || !fallback[0].note.includes("does not say how many cores")) fail(`hardwareConcurrency undefined: ${JSON.stringify(fallback[0])}`);
  if (fallback[1].size !== 1 || !fallback[1].note.includes("reports one core")) fail(`hardwareConcurrency 1: ${JSON.stringify(fallback[1])}`);
  const native = nativeStages();
  const names = runs[0].stages.map((s) => s.stage);
  const cols = ["stage", ...(native ? ["native"] : []), ...runs.map((r) => `page, ${r.workers === "auto" ? cores : r.workers} w`)];
  const row = (name, pick) => [name, ...(native ? [pick(native)] : []), ...runs.map((r) => pick(r.stages))];
  const ms = (name) => (stages) => ((stages.find((s) => s.stage === name)?.ms ?? NaN) / 1000).toFixed(2);
  const total = (stages) => (stages.reduce((a, s) => a + s.ms, 0) / 1000).toFixed(2);
  const table = [cols, ...names.map((n) => row(n, ms(n))), row("total", total)];
  console.log(`e2e: the demo's stages in seconds (${cores} cores):`);
  for (const r of table) console.log(`e2e:   | ${r.join(" | ")} |`);
}

// A result.json as text without its times, which differ from run to run.
function timeless(result) {
  return JSON.stringify({ ...result, stages: null, timings_ms: null });
}

// A pool worker that dies during the alignment (an uncaught error in it, as the page sees an
// out-of-memory or a crash): the run finishes in the pipeline's worker with a warning naming the
// stage and the worker, and gives the same result.
async function poolDeath(page, single) {
  await page.selectOption("#workers", "2");
  await page.click("#run");
  await page.waitForFunction(() => /^alignment/.test(document.getElementById("stage").textContent), null, { timeout: RUN_TIMEOUT_MS, polling: 200 });
  const pool = page.workers().filter((w) => w.url().endsWith("/pool-worker.js"));
  if (pool.length !== 2) return fail(`expected 2 pool workers, found ${pool.length}`);
  await pool[0].evaluate(() => setTimeout(() => { throw new Error("e2e: this pool worker dies"); }));
  await runEnd(page);
  const stage = await page.textContent("#stage");
  const warnings = await page.$$eval("#messages li.warning", (l) => l.map((m) => m.textContent));
  const [dl] = await Promise.all([page.waitForEvent("download"), page.click("#export-json")]);
  const result = JSON.parse(readFileSync(await dl.path(), "utf8"));
  const note = await page.textContent("#timings-note");
  console.log(`e2e: a pool worker dies: "${stage}"; ${warnings.join(" | ")}; "${note}"`);
  if (!stage.startsWith("finished")) return fail(`the run did not finish after a pool worker died: ${stage}`);
  if (!warnings.some((w) => /^stage \S.*: pool worker 1 of 2 died \(.*e2e: this pool worker dies.*\): the rest of the run is in one worker$/.test(w))) fail(`no warning naming the stage and the dead worker: ${warnings.join(" | ")}`);
  if (!note.startsWith("one worker after the pool failed")) fail(`the timings panel says "${note}" after the pool failed`);
  if (timeless(result) !== timeless(single)) fail("the result after a pool worker died differs from the single worker's");
}

// The native release run of the demo's scene-xyz.json (UAVLOC_NATIVE_BIN): its result's stages.
function nativeStages() {
  const bin = process.env.UAVLOC_NATIVE_BIN;
  if (!bin) return null;
  const out = join(tmpdir(), "uavloc-e2e-native");
  const r = spawnSync(bin, ["localize", join(sceneDir, "scene-xyz.json"), "--out", out], { encoding: "utf8" });
  if (r.status !== 0) {
    fail(`the native run failed: ${r.stderr}`);
    return null;
  }
  return JSON.parse(readFileSync(join(out, "result.json"), "utf8")).stages;
}

// The page marks the end of a run on <body data-run="finished|failed">; a timeout says where
// the run stood.
async function runEnd(page) {
  try {
    await page.waitForFunction(() => ["finished", "failed"].includes(document.body.dataset.run),
      null, { timeout: RUN_TIMEOUT_MS, polling: 1000 });
  } catch (e) {
    const stage = await page.textContent("#stage");
    const msgs = await page.$$eval("#messages li", (l) => l.map((m) => m.textContent));
    throw new Error(`no end of the run in ${RUN_TIMEOUT_MS / 1000} s: stage "${stage}"; ${msgs.join(" | ")}: ${e.message}`);
  }
}

// "Draw the search area", then a drag on the map: the four bounds filled in, one outline drawn.
async function drawArea(page) {
  await page.click("#draw-area");
  await page.locator("#map").scrollIntoViewIfNeeded();
  const box = await page.locator("#map").boundingBox();
  await page.mouse.move(box.x + 0.3 * box.width, box.y + 0.3 * box.height);
  await page.mouse.down();
  await page.mouse.move(box.x + 0.6 * box.width, box.y + 0.5 * box.height, { steps: 6 });
  await page.mouse.up();
  const [w, s, e, n] = await page.evaluate(() => ["bb-w", "bb-s", "bb-e", "bb-n"]
    .map((id) => Number(document.getElementById(id).value)));
  const outlines = await page.$$eval(".uavloc-area", (l) => l.length);
  console.log(`e2e: drawn search area W ${w} S ${s} E ${e} N ${n}, ${outlines} outline`);
  if (!(w < e && s < n)) fail(`the drawn area is not a rectangle: ${[w, s, e, n]}`);
  if (outlines !== 1) fail(`expected one search-area outline, found ${outlines}`);
}

// Uploads over the limits get a message that names the limit, and the page stays usable.
async function uploadLimits(page) {
  const dir = join(tmpdir(), "uavloc-limits");
  mkdirSync(dir, { recursive: true });
  const many = Array.from({ length: 65 }, (_, i) => {
    const f = join(dir, `f${String(i).padStart(2, "0")}.jpg`);
    writeFileSync(f, Buffer.from([0xff, 0xd8, 0xff, 0xd9]));
    return f;
  });
  const big = join(dir, "big.jpg");
  writeFileSync(big, Buffer.alloc(51 << 20));
  for (const [files, want] of [[many, /65 images; at most 64 frames/], [[big, many[0]], /big\.jpg is over 50 MB/]]) {
    await page.$eval("#messages", (e) => e.replaceChildren());
    await page.setInputFiles("#files", files);
    await page.waitForSelector("#messages .error", { timeout: 30000 });
    const msg = await page.textContent("#messages .error");
    console.log(`e2e: upload limit: "${msg}"`);
    if (!want.test(msg)) fail(`unclear message for an upload over the limits: ${msg}`);
  }
  if (await page.isDisabled("#demo")) fail("the demo button is disabled after an upload over the limits");
}

async function vggtInfo(page, pattern) {
  await page.waitForFunction((p) => new RegExp(p).test(document.getElementById("vggt-info").textContent),
    pattern.source, { timeout: 60000 });
  return page.textContent("#vggt-info");
}

// The demo with the VGGT engine on the fixture's weights (downloaded): random weights, so the
// run finishes and says that it found no ground plane. Returns the page's messages.
async function vggtDemo(page, label) {
  await page.check('input[name="engine"][value="vggt"]');
  await page.fill("#vggt-url", "scene/vggt-tiny/weights.safetensors");
  await page.click("#vggt-load");
  console.log(`e2e: VGGT weights: "${await vggtInfo(page, /MB, from (download|browser storage)/)}"`);
  await page.setInputFiles("#vggt-config", join(fixture, "config.json"));
  const t0 = Date.now();
  await page.click("#demo");
  await page.waitForFunction(() => document.body.dataset.run === "running");
  await runEnd(page);
  const stage = await page.textContent("#stage");
  const msgs = await page.$$eval("#messages li", (l) => l.map((e) => e.textContent));
  console.log(`e2e: ${label}: "${stage}" after ${((Date.now() - t0) / 1000).toFixed(1)} s; ${msgs.join(" | ")}`);
  if (!stage.startsWith("finished")) fail(`${label} did not finish: ${stage} ${msgs.join(" | ")}`);
  if (!msgs.some((m) => m.includes("no plausible ground plane"))) fail(`${label}: no ground-plane message: ${msgs.join(" | ")}`);
  return msgs;
}

// A browser without WebGPU: the VGGT engine falls back to the CPU, says so, and runs.
// A browser that cannot start module workers (it ignores the `type` option, as Firefox before
// 114 did): the page says so when it opens and when the demo is asked for, and stays up.
async function noModuleWorkers(browser) {
  const page = await browser.newPage();
  try {
    await page.addInitScript(() => {
      const W = self.Worker;
      self.Worker = class extends W {
        constructor(url, opts) {
          super(url, opts?.name ? { name: opts.name } : undefined);
        }
      };
    });
    await page.goto(url);
    await page.waitForFunction(() => document.getElementById("device").textContent.includes("uavloc"));
    const errors = () => page.$$eval("#messages .error", (l) => l.map((m) => m.textContent).join(" | "));
    const opened = await errors();
    await page.click("#demo");
    await page.waitForFunction(() => document.getElementById("messages").textContent.includes("cannot start module Web Workers"), null, { timeout: 60000 }).catch(() => {});
    const asked = await errors();
    const device = await page.textContent("#device");
    console.log(`e2e: without module workers: "${device}"; on opening: ${opened}; on the demo: ${asked}`);
    for (const said of [opened, asked]) {
      if (!said.includes("cannot start module Web Workers")) fail(`expected the page to say it cannot start module workers, found "${said}"`);
    }
    if (device.includes("failed")) fail(`the page did not start: ${device}`);
  } finally {
    await page.close();
  }
}

async function cpuFallback() {
  const b = await launch(false);
  try {
    const page = await b.newPage({ viewport: { width: 1400, height: 1000 } });
    await page.goto(url);
    await page.waitForFunction(() => document.getElementById("device").textContent.includes("uavloc"));
    const msgs = await vggtDemo(page, "VGGT demo run without WebGPU");
    if (!msgs.some((m) => m.includes("VGGT runs on the CPU"))) fail(`no CPU-fallback message: ${msgs.join(" | ")}`);
  } finally {
    await b.close();
  }
}

async function vggtRun(page) {
  await vggtDemo(page, "VGGT demo run");
  // A fresh page finds the weights in browser storage; "forget" removes them.
  await page.reload();
  await page.waitForFunction(() => document.getElementById("vggt-stored").textContent.startsWith("stored"));
  await page.check('input[name="engine"][value="vggt"]');
  await page.fill("#vggt-url", "scene/vggt-tiny/weights.safetensors");
  await page.click("#vggt-load");
  console.log(`e2e: VGGT weights again: "${await vggtInfo(page, /MB, from browser storage/)}"`);
  await page.click("#vggt-forget");
  await page.waitForFunction(() => document.getElementById("vggt-stored").textContent === "nothing stored");
  // A URL that answers 404: a clear message, and the page stays usable.
  await page.fill("#vggt-url", "scene/vggt-tiny/missing.safetensors");
  await page.click("#vggt-load");
  await page.waitForSelector("#messages .error", { timeout: 30000 });
  const err = await page.textContent("#messages .error");
  console.log(`e2e: missing weights: "${err}"`);
  if (!err.includes("HTTP 404")) fail(`unclear message for missing weights: ${err}`);
  if (await page.isDisabled("#demo")) fail("the demo button is disabled after a failed weights load");
}

// Two real photos dropped (tests/data/exif, CC0): the field of view and the drone's GNSS come from
// their EXIF; a DJI flight log dropped without its video is named, and the photos still load.
async function photoMetadata(page) {
  const dir = join(import.meta.dirname, "../data/exif");
  const srt = join(tmpdir(), "DJI_0001.SRT");
  writeFileSync(srt, "1\n00:00:00,000 --> 00:00:01,000\n[latitude: 30.17] [longitude: -98.09]\n");
  // The clip takes the satellite form's gallery, which needs a search area (the page was reloaded).
  for (const [id, v] of [["bb-w", "-98.091"], ["bb-s", "30.169"], ["bb-e", "-98.087"], ["bb-n", "30.173"]]) {
    await page.fill(`#${id}`, v);
  }
  await page.$eval("#messages", (e) => e.replaceChildren());
  await page.setInputFiles("#files", [join(dir, "IMG_9360.jpg"), join(dir, "IMG_9361.jpg"), srt]);
  const loaded = await page.waitForFunction(() => /drone's GNSS/.test(document.getElementById("clip-info").textContent), null, { timeout: 30000 })
    .then(() => true, () => false);
  const notes = await page.$$eval("#messages li", (l) => l.map((e) => e.textContent));
  if (!loaded) return fail(`the photos did not load with their GNSS: ${notes.join(" | ")}`);
  console.log(`e2e: photos' EXIF: ${notes.join(" | ")}`);
  if (!notes.some((n) => /^field of view 69\.\d° \(EXIF: focal 4\.50 mm on a 6\.\d\d mm-wide sensor\)$/.test(n))) fail(`no field of view from the EXIF: ${notes.join(" | ")}`);
  if (!notes.some((n) => n.includes("the drone's GNSS from the photos' EXIF GPS"))) fail(`no GNSS from the EXIF: ${notes.join(" | ")}`);
  if (!notes.some((n) => n.includes("DJI_0001.SRT: a DJI flight log goes with its video"))) fail(`a lone flight log was not named: ${notes.join(" | ")}`);
  const info = await page.textContent("#clip-info");
  if (!info.startsWith("2 images: 2 frames")) fail(`the photos did not load: ${info}`);
}
