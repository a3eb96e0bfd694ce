// The pool of Web Workers that runs a stage's independent jobs (src/par.rs `jobs`, src/web/pool.rs).
// The page starts it (startPool: each worker its own instance of the wasm module, compiled once
// here) and hands its ports and shared memory to the pipeline's worker, whose `client` runs a
// stage's jobs in it. The pipeline's wasm call is synchronous, so it waits on shared memory
// (Atomics.wait, allowed in workers) rather than on messages:
//   pipeline → pool worker w, over its MessagePort: {kind: "context", stage, bytes} (unless the
//     worker already keeps that context), then jobs {kind: "job", stage, bytes}, one at a time;
//   pool worker w → pipeline, through its mailbox in shared memory: the answer's chunks (state
//     READY, chunk length, total length; the pipeline empties it) or FAILED with a message; the
//     page marks a worker that dies DEAD. Every change bumps ctrl[0] and wakes the pipeline. The
//     fourth word is the worker's wasm memory in MiB, for the timings panel.
// Messages are checked by the side that receives them (src/web/messages.rs), but for `start`,
// which carries the module a pool worker's wasm instance is made from.
// The answers come back in job order whichever worker ran them, so the result is the
// single-worker one. A pool that failed is not used again in the run (its jobs run in the
// pipeline's worker, with a warning), and the page replaces it.

import { pageMessage } from "../pkg/uavloc.js";

export const EMPTY = 0, READY = 1, FAILED = 2, DEAD = 3;
const CHUNK = 4 << 20;
const MAX_WORKERS = 8;

// Mailbox w's words in ctrl: state, chunk length, total length, memory (MiB).
const at = (w) => 1 + 4 * w;

// How many workers the page can use, and why not more: {size, note}. `wanted` is the page's
// choice ("auto" or a count).
export function poolSize(wanted) {
  if (typeof SharedArrayBuffer === "undefined" || !self.crossOriginIsolated) {
    return { size: 1, note: "one worker: the page is not cross-origin isolated, so its workers cannot share memory (uavloc serve sends the headers that allow it)" };
  }
  const cores = navigator.hardwareConcurrency;
  if (wanted === "auto" && !(cores >= 1)) return { size: 1, note: "one worker: the browser does not say how many cores it has" };
  const size = Math.max(1, Math.min(MAX_WORKERS, wanted === "auto" ? cores : Number(wanted) || 1));
  if (size > 1) return { size, note: `${size} workers (${cores} cores)` };
  return { size, note: wanted === "auto" ? "one worker: the browser reports one core" : "one worker, as chosen" };
}

let compiled = null;

// Starts `size` pool workers; resolves to {handles (for the pipeline's worker, with the ports to
// transfer), terminate()} once each has instantiated the module. `onDeath(w, why)` is told when one dies.
export async function startPool(size) {
  compiled ??= WebAssembly.compileStreaming(fetch(new URL("../pkg/uavloc_bg.wasm", import.meta.url)));
  const module = await compiled;
  const ctrl = new SharedArrayBuffer(4 * at(size));
  const data = Array.from({ length: size }, () => new SharedArrayBuffer(CHUNK));
  const ctl = new Int32Array(ctrl);
  const workers = [];
  const ports = [];
  const started = Array.from({ length: size }, (_, w) => new Promise((resolve, reject) => {
    const worker = new Worker(new URL("./pool-worker.js", import.meta.url), { type: "module" });
    const channel = new MessageChannel();
    worker.onmessage = (e) => {
      try {
        const m = pageMessage(e.data);
        if (m.kind === "ready") resolve();
        else reject(new Error(`pool worker ${w + 1}: ${m.text ?? m.kind}`));
      } catch (err) {
        reject(err);
      }
    };
    worker.onerror = (e) => {
      const why = e.message || "it stopped";
      writeText(new Uint8Array(data[w]), ctl, w, why);
      signal(ctl, w, DEAD);
      reject(new Error(`pool worker ${w + 1}: ${why}`));
    };
    worker.postMessage({ kind: "start", module, ctrl, data: data[w], index: w, port: channel.port1 }, [channel.port1]);
    workers.push(worker);
    ports.push(channel.port2);
  }));
  const terminate = () => workers.forEach((w) => w.terminate());
  try {
    await Promise.all(started);
  } catch (e) {
    terminate();
    throw e;
  }
  return { size, handles: { ctrl, data, ports }, terminate };
}

// Sets mailbox `w`'s state and wakes the pipeline's worker.
function signal(ctl, w, state) {
  Atomics.store(ctl, at(w), state);
  Atomics.add(ctl, 0, 1);
  Atomics.notify(ctl, 0);
}

// In a pool worker: waits until the pipeline's worker has emptied mailbox `w`.
function emptied(ctl, w) {
  for (let s = Atomics.load(ctl, at(w)); s !== EMPTY; s = Atomics.load(ctl, at(w))) Atomics.wait(ctl, at(w), s);
}

function writeText(buf, ctl, w, text) {
  const bytes = new TextEncoder().encode(text).subarray(0, buf.length);
  buf.set(bytes);
  Atomics.store(ctl, at(w) + 1, bytes.length);
}

function readText(buf, ctl, w) {
  return new TextDecoder().decode(buf.slice(0, Atomics.load(ctl, at(w) + 1)));
}

// In the pipeline's worker: {run(stage, context, jobs)} over the pool's handles, which returns
// the answers (Uint8Arrays, in job order) or null once the pool has failed. `post` sends the
// page a message (the warning of a failure).
export function client({ ctrl, data, ports }, post) {
  const ctl = new Int32Array(ctrl);
  const bufs = data.map((d) => new Uint8Array(d));
  let broken = false;
  // The context last sent ({stage, bytes}) and the one each worker keeps: a run whose context
  // equals the last one's sends none (the tiles of an alignment, XFeat's weights, several MB).
  let last = null;
  const kept = new Array(ports.length).fill(null);
  const run = (stage, context, jobs) => {
    const n = ports.length;
    if (!(last && last.stage === stage && sameBytes(last.bytes, context))) last = { stage, bytes: context };
    const out = new Array(jobs.length);
    const busy = new Array(n).fill(-1);
    const parts = new Array(n).fill(null);
    const primed = new Array(n).fill(false);
    let next = 0;
    let done = 0;
    const give = (w) => {
      if (next >= jobs.length) return;
      if (!primed[w] && kept[w] !== last) {
        ports[w].postMessage({ kind: "context", stage, bytes: last.bytes });
        kept[w] = last;
      }
      primed[w] = true;
      busy[w] = next++;
      ports[w].postMessage({ kind: "job", stage, bytes: jobs[busy[w]] });
    };
    for (let w = 0; w < n; w++) give(w);
    while (done < jobs.length) {
      const seen = Atomics.load(ctl, 0);
      let moved = false;
      for (let w = 0; w < n; w++) {
        const state = Atomics.load(ctl, at(w));
        if (state === FAILED || state === DEAD) {
          const verb = state === DEAD ? "died" : "failed";
          throw new Error(`stage ${stage}: pool worker ${w + 1} of ${n} ${verb} (${readText(bufs[w], ctl, w)})`);
        }
        if (state !== READY) continue;
        const len = Atomics.load(ctl, at(w) + 1);
        const total = Atomics.load(ctl, at(w) + 2);
        parts[w] ??= { bytes: new Uint8Array(total), off: 0 };
        parts[w].bytes.set(bufs[w].subarray(0, len), parts[w].off);
        parts[w].off += len;
        Atomics.store(ctl, at(w), EMPTY);
        Atomics.notify(ctl, at(w));
        moved = true;
        if (parts[w].off < total) continue;
        out[busy[w]] = parts[w].bytes;
        parts[w] = null;
        done++;
        give(w);
      }
      if (!moved) Atomics.wait(ctl, 0, seen);
    }
    return out;
  };
  return {
    size: ports.length,
    // Each pool worker's wasm memory (MiB) as it last answered: it only grows.
    memory: () => ports.map((_, w) => Atomics.load(ctl, at(w) + 3)),
    run(stage, context, jobs) {
      if (broken) return null;
      try {
        return run(stage, context, jobs);
      } catch (e) {
        broken = true;
        post({ kind: "pool-broken" });
        post({ kind: "warning", text: `${e.message}: the rest of the run is in one worker` });
        return null;
      }
    },
  };
}

function sameBytes(a, b) {
  if (a.length !== b.length) return false;
  const words = a.length >> 2;
  if (a.byteOffset % 4 === 0 && b.byteOffset % 4 === 0) {
    const [x, y] = [new Int32Array(a.buffer, a.byteOffset, words), new Int32Array(b.buffer, b.byteOffset, words)];
    for (let i = 0; i < words; i++) if (x[i] !== y[i]) return false;
  } else {
    for (let i = 0; i < 4 * words; i++) if (a[i] !== b[i]) return false;
  }
  for (let i = 4 * words; i < a.length; i++) if (a[i] !== b[i]) return false;
  return true;
}

// In a pool worker: answers `bytes` through mailbox `w`, a chunk at a time, with its `memoryMiB`.
export function answer(ctl, buf, w, bytes, memoryMiB) {
  Atomics.store(ctl, at(w) + 3, memoryMiB);
  let off = 0;
  do {
    emptied(ctl, w);
    const len = Math.min(buf.length, bytes.length - off);
    buf.set(bytes.subarray(off, off + len));
    Atomics.store(ctl, at(w) + 1, len);
    Atomics.store(ctl, at(w) + 2, bytes.length);
    signal(ctl, w, READY);
    off += len;
  } while (off < bytes.length);
}

// In a pool worker: reports a failure through mailbox `w`.
export function failure(ctl, buf, w, text) {
  emptied(ctl, w);
  writeText(buf, ctl, w, text);
  signal(ctl, w, FAILED);
}
