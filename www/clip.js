// Clips the user brings: a video sampled into frames (HTMLVideoElement seek + canvas), or a set
// of images; either becomes a uavloc-scene/1 with the satellite form's XYZ gallery. The photos'
// EXIF (field of view, GPS) and a video's DJI flight log (.SRT) are read by the wasm module:
// re-encoding the frames drops the EXIF, so it is read from the original files.
import { clipMetadata, flightLog } from "../pkg/uavloc.js";

export const LIMITS = {
  videoBytes: 1024 << 20,
  imageBytes: 50 << 20,
  sceneBytes: 1024 << 20,
  maxFrames: 64,
  maxSide: 1280,
  logBytes: 128 << 20,
  // The EXIF of a JPEG is in its first 64 KiB (an APP1 segment).
  exifHead: 256 << 10,
};

// `camera`: {hfov_deg, distortion}, each null when unknown (docs/FORMAT_EXTENSIONS.md).
function scene(name, frames, gallery, camera, gnss) {
  const s = { format: "uavloc-scene/1", name, frames, gallery };
  const known = Object.entries(camera).filter(([, v]) => v !== null);
  if (known.length) s.camera = Object.fromEntries(known);
  if (gnss) s.gnss = gnss;
  return JSON.stringify(s, null, 2);
}

function canvasJpeg(canvas) {
  return new Promise((resolve, reject) => canvas.toBlob(
    (b) => (b ? b.arrayBuffer().then((a) => resolve(new Uint8Array(a)), reject) : reject(new Error("the frame could not be encoded"))),
    "image/jpeg", 0.92));
}

// Frames no larger than LIMITS.maxSide on their long side.
function sized(w, h) {
  const k = Math.min(1, LIMITS.maxSide / Math.max(w, h));
  return [Math.round(w * k), Math.round(h * k)];
}

function seek(video, t) {
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`the video did not seek to ${t.toFixed(2)} s in 10 s`)), 10000);
    video.onseeked = () => { clearTimeout(timer); resolve(); };
    video.currentTime = t;
  });
}

// Samples `count` frames evenly (or one every `every` seconds when > 0). `log` ({name, bytes}
// or null) is the video's DJI flight log; one that does not fit is a note, and the clip loads.
export async function sampleVideo(file, { count, every }, gallery, camera, onProgress, log) {
  const video = document.createElement("video");
  video.muted = true;
  video.preload = "auto";
  const url = URL.createObjectURL(file);
  try {
    await new Promise((resolve, reject) => {
      const timer = setTimeout(() => reject(new Error(`${file.name}: the browser could not open this video in 20 s`)), 20000);
      video.onloadeddata = () => { clearTimeout(timer); resolve(); };
      video.onerror = () => { clearTimeout(timer); reject(new Error(`${file.name}: the browser cannot decode this video (${video.error?.message || "unsupported format"})`)); };
      video.src = url;
    });
    const d = video.duration;
    if (!Number.isFinite(d) || d <= 0) throw new Error(`${file.name}: the video has no duration`);
    let times;
    if (every > 0) {
      times = [];
      for (let t = 0; t < d && times.length < LIMITS.maxFrames; t += every) times.push(t);
    } else {
      const n = Math.max(2, Math.min(LIMITS.maxFrames, Math.round(count) || 16));
      times = Array.from({ length: n }, (_, i) => (d * (i + 0.5)) / n);
    }
    if (times.length < 2) throw new Error(`${file.name}: sampling gives ${times.length} frame; at least 2 are needed`);
    const [w, h] = sized(video.videoWidth, video.videoHeight);
    if (!w || !h) throw new Error(`${file.name}: the video has no picture`);
    const canvas = document.createElement("canvas");
    canvas.width = w;
    canvas.height = h;
    const ctx = canvas.getContext("2d");
    const files = new Map();
    const frames = [];
    for (const [i, t] of times.entries()) {
      await seek(video, t);
      ctx.drawImage(video, 0, 0, w, h);
      const name = `frames/${String(i).padStart(3, "0")}.jpg`;
      files.set(name, await canvasJpeg(canvas));
      frames.push({ image: name, t: Number(t.toFixed(3)) });
      onProgress((i + 1) / times.length);
    }
    const notes = [];
    let gnss = null;
    if (log) {
      try {
        gnss = flightLog(log.bytes, log.name, frames, d);
        notes.push(`${log.name}: the drone's GNSS at ${gnss.frames.filter((f) => f).length} of ${frames.length} frames (not exact truth)`);
      } catch (e) {
        notes.push(`${e}; the clip is loaded without it`);
      }
    }
    return { sceneJson: scene(file.name, frames, gallery, camera, gnss), files, notes };
  } finally {
    URL.revokeObjectURL(url);
  }
}

// An image file as JPEG bytes no larger than LIMITS.maxSide, with its own size.
async function frameOf(f) {
  let bmp;
  try {
    bmp = await createImageBitmap(f);
  } catch {
    throw new Error(`${f.name} does not decode as an image`);
  }
  const [w, h] = sized(bmp.width, bmp.height);
  const canvas = document.createElement("canvas");
  canvas.width = w;
  canvas.height = h;
  canvas.getContext("2d").drawImage(bmp, 0, 0, w, h);
  const size = [bmp.width, bmp.height];
  bmp.close();
  return { jpeg: await canvasJpeg(canvas), size };
}

// Images in name order become the clip's frames (downscaled to LIMITS.maxSide); their EXIF gives
// the field of view when `camera.hfov_deg` is null, and the drone's GNSS.
export async function imageScene(images, gallery, camera) {
  if (images.length < 2) throw new Error(`${images.length} image given; at least 2 frames are needed`);
  if (images.length > LIMITS.maxFrames) throw new Error(`${images.length} images; at most ${LIMITS.maxFrames} frames`);
  const sorted = [...images].sort((a, b) => a.name.localeCompare(b.name, undefined, { numeric: true }));
  const files = new Map();
  const frames = [];
  const heads = [];
  const sizes = [];
  for (const [i, f] of sorted.entries()) {
    if (f.size > LIMITS.imageBytes) throw new Error(`${f.name} is over ${LIMITS.imageBytes >> 20} MB`);
    const name = `frames/${String(i).padStart(3, "0")}.jpg`;
    const { jpeg, size } = await frameOf(f);
    files.set(name, jpeg);
    frames.push({ image: name });
    heads.push(new Uint8Array(await f.slice(0, LIMITS.exifHead).arrayBuffer()));
    sizes.push(...size);
  }
  const meta = clipMetadata(heads, sizes, sorted.map((f) => f.name));
  const notes = [...meta.warnings];
  if (camera.hfov_deg === null && meta.hfov_deg !== null) {
    camera = { ...camera, hfov_deg: meta.hfov_deg };
    notes.push(`field of view ${meta.hfov_deg.toFixed(1)}° (${meta.hfov_from})`);
  }
  if (meta.gnss) notes.push(`the drone's GNSS from ${meta.gnss.source} (not exact truth)`);
  return { sceneJson: scene(`${images.length} images`, frames, gallery, camera, meta.gnss), files, notes };
}
