// Model weights for the pipeline worker (VGGT's, XFeat's): from a URL (streamed, with progress and a stall timeout)
// or a picked file, kept in the browser's Cache Storage after the first load (keyed by the URL,
// or by the file's name and size) so that later visits read them from disk.

export const CACHE = "uavloc-vggt-weights-v1";
// No bytes for this long aborts a download.
export const STALL_MS = 30000;
// wasm32 memory is 4 GiB at most, shared with the clip and the gallery.
export const MAX_BYTES = 4 * 2 ** 30 - 256 * 2 ** 20;

const MB = 2 ** 20;
const mb = (n) => (n / MB).toFixed(n < 100 * MB ? 1 : 0);

// What identifies stored weights: the URL, or a same-origin name for a picked file.
export function storageKey(source) {
  if (source.url) return new URL(source.url, self.location.href).href;
  const f = source.file;
  return new URL(`uavloc-weights/${encodeURIComponent(f.name)}?size=${f.size}`, self.location.href).href;
}

export function label(source) {
  if (!source.url) return source.file.name;
  const last = source.url.split("?")[0].split("/").pop();
  try {
    return decodeURIComponent(last) || source.url;
  } catch {
    return last || source.url;
  }
}

function tooBig(name, n) {
  if (n > MAX_BYTES) {
    throw new Error(`${name} is ${mb(n)} MB; the browser's WebAssembly memory holds at most ${mb(MAX_BYTES)} MB ` +
      "of weights: use float16 safetensors weights (VGGT-1B: about 2.5 GB)");
  }
}

// Reads a response body into one array, calling progress(loaded, total); `stalled` arms the
// download's stall timer before every chunk (a no-op for stored and picked weights).
async function readBody(response, name, progress, stalled = () => {}) {
  const total = Number(response.headers.get("Content-Length")) || 0;
  tooBig(name, total);
  const reader = response.body.getReader();
  // With a known size the bytes go straight into one array; without, into chunks joined at the end.
  // (A compressed transfer announces fewer bytes than it delivers: then chunks too.)
  let whole = total ? new Uint8Array(total) : null;
  let chunks = [];
  let loaded = 0;
  for (;;) {
    stalled();
    const { done, value } = await reader.read();
    if (done) break;
    if (whole && loaded + value.length > total) {
      chunks = [whole.subarray(0, loaded)];
      whole = null;
    }
    if (whole) whole.set(value, loaded);
    else chunks.push(value);
    loaded += value.length;
    tooBig(name, loaded);
    progress(loaded, total);
  }
  if (whole) {
    if (loaded !== total) throw new Error(`${name}: got ${loaded} of ${total} bytes (the connection broke off?)`);
    return whole;
  }
  const bytes = new Uint8Array(loaded);
  let at = 0;
  for (const c of chunks) {
    bytes.set(c, at);
    at += c.length;
  }
  return bytes;
}

async function download(url, name, progress) {
  const ctrl = new AbortController();
  let timer = null;
  const stalled = () => {
    clearTimeout(timer);
    timer = setTimeout(() => ctrl.abort(), STALL_MS);
  };
  stalled();
  try {
    let r;
    try {
      r = await fetch(url, { signal: ctrl.signal });
    } catch (e) {
      if (e.name === "AbortError") throw new Error(`${url}: no answer in ${STALL_MS / 1000} s`);
      throw new Error(`${url}: the request failed (offline, or the server does not allow this page to read it: CORS)`);
    }
    if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
    return await readBody(r, name, progress, stalled);
  } catch (e) {
    if (e.name === "AbortError") throw new Error(`${url}: no data for ${STALL_MS / 1000} s, download stopped`);
    throw e;
  } finally {
    clearTimeout(timer);
  }
}

async function openCache() {
  try {
    return await caches.open(CACHE);
  } catch {
    return null; // No Cache Storage (e.g. not a secure context): load every time.
  }
}

// Loads `source` ({url} or {file}); progress(loaded, total, from). Returns {bytes, from, warning}.
export async function load(source, progress) {
  const name = label(source);
  const key = storageKey(source);
  const cache = await openCache();
  const stored = cache && (await cache.match(key));
  if (stored) {
    const bytes = await readBody(stored, name, (l, t) => progress(l, t, "browser storage"));
    return { bytes, from: "browser storage", warning: null };
  }
  let bytes;
  if (source.url) {
    bytes = await download(source.url, name, (l, t) => progress(l, t, "download"));
  } else {
    tooBig(name, source.file.size);
    bytes = await readBody(new Response(source.file), name, (l) => progress(l, source.file.size, "file"));
  }
  let warning = null;
  if (cache) {
    try {
      await cache.put(key, new Response(bytes, { headers: { "Content-Length": String(bytes.length) } }));
    } catch (e) {
      warning = `the weights could not be kept in browser storage (${e.message || e}); they will be loaded again next time`;
    }
  } else {
    warning = "this browser offers no Cache Storage here; the weights will be loaded again next time";
  }
  return { bytes, from: source.url ? "download" : "file", warning };
}

// Names and sizes of the stored weights.
export async function stored() {
  const cache = await openCache();
  if (!cache) return [];
  const keys = await cache.keys();
  return Promise.all(keys.map(async (req) => {
    const r = await cache.match(req);
    return { url: req.url, bytes: Number(r.headers.get("Content-Length")) || 0 };
  }));
}

export async function forget() {
  return caches.delete(CACHE);
}

export { mb };
