// The page reads an orthophoto on another web server by range requests (a COG URL): a synthetic
// flyover (seed 2) with its world as one UTM GeoTIFF, served by a small server of this test's own
// on another port (CORS, Range; Content-Range not exposed, so the page takes the size from HEAD);
// the scene's gallery names the file's URL and a search area. The run must place the flyover,
// every GET must be answered 206, and less than the whole file may be sent. Then the satellite
// form's COG URL, pointed at a path of that server that ignores ranges, must give a clear error.
import { spawnSync } from "node:child_process";
import { createServer } from "node:http";
import { readFileSync, writeFileSync, readdirSync, mkdtempSync } from "node:fs";
import { join } from "node:path";
import { tmpdir } from "node:os";
import { serve } from "./serve.mjs";

// Serves `file` at /ortho.tif (ranges honoured) and /whole.tif (ranges ignored) to any origin.
function rangeServer(file) {
  const data = readFileSync(file);
  const log = { requests: [], sent: 0, size: data.length };
  const server = createServer((req, res) => {
    res.setHeader("Access-Control-Allow-Origin", "*");
    if (req.method === "OPTIONS") {
      res.writeHead(204, { "Access-Control-Allow-Headers": "Range", "Access-Control-Allow-Methods": "GET, HEAD" });
      return res.end();
    }
    const m = /^bytes=(\d+)-(\d+)$/.exec(req.headers.range || "");
    const ranged = m && req.url === "/ortho.tif";
    const [a, b] = ranged ? [Number(m[1]), Math.min(Number(m[2]), data.length - 1)] : [0, data.length - 1];
    const body = req.method === "HEAD" ? Buffer.alloc(0) : data.subarray(a, b + 1);
    const head = { "Content-Type": "image/tiff", "Content-Length": String(b - a + 1), "Accept-Ranges": "bytes" };
    if (ranged) head["Content-Range"] = `bytes ${a}-${b}/${data.length}`;
    res.writeHead(ranged ? 206 : 200, head);
    log.requests.push({ method: req.method, url: req.url, status: ranged ? 206 : 200 });
    log.sent += body.length;
    res.end(body);
  });
  return new Promise((resolve) => server.listen(0, "127.0.0.1", () =>
    resolve({ server, log, base: `http://127.0.0.1:${server.address().port}` })));
}

// The ground truth's extent, 100 m wider on each side (about 350 m of the world's 600 m rows).
function searchArea(scene) {
  const f = scene.ground_truth.frames;
  const lat = f.map((x) => x.lat), lon = f.map((x) => x.lon);
  const dLat = 100 / 111320, dLon = dLat / Math.cos((lat[0] * Math.PI) / 180);
  return { west: Math.min(...lon) - dLon, south: Math.min(...lat) - dLat, east: Math.max(...lon) + dLon, north: Math.max(...lat) + dLat };
}

// Metres between two {lat, lon} (equirectangular: a few hundred metres apart); a frame without a
// position is infinitely far.
function metres(a, b) {
  if (a.lat === null) return Infinity;
  const k = (Math.PI / 180) * 6371008.8;
  return Math.hypot((a.lat - b.lat) * k, (a.lon - b.lon) * k * Math.cos((b.lat * Math.PI) / 180));
}

const median = (v) => [...v].sort((a, b) => a - b)[Math.floor(v.length / 2)];

export async function cogRun(browser, { bin, synthBin, runEnd, fail }) {
  const dir = mkdtempSync(join(tmpdir(), "uavloc-e2e-cog-"));
  const made = spawnSync(synthBin, ["synth", "--seed", "2", "--trajectory", "flyover", "--no-xyz", "--geotiff", "--out", dir], { encoding: "utf8" });
  if (made.status !== 0) return fail(`the COG scene was not made: ${made.stderr}`);
  const { server, log, base } = await rangeServer(join(dir, "ortho.tif"));
  const scene = JSON.parse(readFileSync(join(dir, "scene-geotiff.json"), "utf8"));
  const bbox = searchArea(scene);
  scene.gallery = { ...scene.gallery, url: `${base}/ortho.tif`, bbox };
  writeFileSync(join(dir, "scene-xyz.json"), JSON.stringify(scene)); // What the demo button loads.
  const app = serve(bin, dir);
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  if (process.env.UAVLOC_E2E_VERBOSE) page.on("console", (m) => console.log(`page: ${m.type()}: ${m.text()}`));
  try {
    await page.goto(await app.url);
    await page.waitForFunction(() => document.getElementById("device").textContent.includes("uavloc"));
    const t0 = Date.now();
    await page.click("#demo");
    await runEnd(page);
    const stage = await page.textContent("#stage");
    const msgs = await page.$$eval("#messages li", (l) => l.map((m) => m.textContent));
    const gets = log.requests.filter((r) => r.method === "GET");
    console.log(`e2e: COG URL: "${stage}" after ${((Date.now() - t0) / 1000).toFixed(1)} s; ${log.requests.length} requests ` +
      `(${gets.length} GET), ${(log.sent / 1024).toFixed(0)} KB of ${(log.size / 1024).toFixed(0)} KB sent; ${msgs.join(" | ")}`);
    if (!stage.startsWith("finished")) return fail(`the COG scene did not finish: ${stage} ${msgs.join(" | ")}`);
    // The search area renames the candidates (the truth's tile id is not among them), so the
    // exported frames are scored here.
    const [dl] = await Promise.all([page.waitForEvent("download"), page.click("#export-json")]);
    const result = JSON.parse(readFileSync(await dl.path(), "utf8"));
    const gpe = median(result.frames.map((f, i) => metres(f, scene.ground_truth.frames[i])));
    console.log(`e2e: COG URL: position error median ${gpe.toFixed(2)} m`);
    if (!(gpe <= 3)) fail(`the COG scene's flyover was not placed: position error median ${gpe} m`);
    if (!gets.length || gets.some((r) => r.status !== 206)) fail("the page did not read the COG by range requests");
    // The synthetic GeoTIFF is in strips: the search area's rows are read whole.
    if (!(log.sent < 0.8 * log.size)) fail(`the page fetched ${log.sent} of the COG's ${log.size} bytes for a search area inside it`);
    if (!msgs.some((m) => m.includes(`${base}/ortho.tif: ${gets.length} range requests, ${(log.sent / 1024).toFixed(0)} KB`))) fail(`no note of the range requests: ${msgs.join(" | ")}`);

    // The form: a COG URL whose server ignores ranges, with the scene's frames as the user's images.
    await page.$eval("#messages", (e) => e.replaceChildren());
    await page.fill("#cog-url", `${base}/whole.tif`);
    for (const [id, v] of [["bb-w", bbox.west], ["bb-s", bbox.south], ["bb-e", bbox.east], ["bb-n", bbox.north]]) {
      await page.fill(`#${id}`, String(v));
    }
    await page.fill("#hfov", String(scene.camera.hfov_deg));
    const frames = readdirSync(join(dir, "frames")).sort().map((f) => join(dir, "frames", f));
    await page.setInputFiles("#files", frames);
    await page.waitForFunction((u) => document.getElementById("clip-info").textContent.includes(`gallery GeoTIFF ${u}`), `${base}/whole.tif`, { timeout: 30000 });
    await page.click("#run");
    await runEnd(page);
    const err = await page.$$eval("#messages .error", (l) => l.map((m) => m.textContent).join(" | "));
    console.log(`e2e: COG URL without range support: "${err}"`);
    if (!err.includes(`${base}/whole.tif: the server answered a range request with HTTP 200 instead of 206`)) fail(`unclear error for a server without ranges: ${err}`);
  } finally {
    await page.close();
    app.child.kill();
    server.close();
  }
}
