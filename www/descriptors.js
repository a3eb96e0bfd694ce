// The gallery's tile descriptors kept in IndexedDB between runs, keyed by their content key
// (uavloc's descriptor_key): runScene skips the tiles it is handed and returns the ones it
// computed. Storage is an optimisation: when IndexedDB is unavailable (private windows, quota),
// runs go on without it and say so once in the console.

const DB = "uavloc";
const STORE = "descriptors";

function open() {
  return new Promise((resolve, reject) => {
    const req = indexedDB.open(DB, 1);
    req.onupgradeneeded = () => req.result.createObjectStore(STORE);
    req.onsuccess = () => resolve(req.result);
    req.onerror = () => reject(req.error);
  });
}

function done(tx) {
  return new Promise((resolve, reject) => {
    tx.oncomplete = () => resolve();
    tx.onerror = () => reject(tx.error);
    tx.onabort = () => reject(tx.error);
  });
}

// Every stored descriptor, as a Map from key to Float32Array (empty when storage fails).
export async function load() {
  const known = new Map();
  try {
    const db = await open();
    const tx = db.transaction(STORE, "readonly");
    const store = tx.objectStore(STORE);
    const [keys, values] = await Promise.all([store.getAllKeys(), store.getAll()].map((r) =>
      new Promise((resolve, reject) => { r.onsuccess = () => resolve(r.result); r.onerror = () => reject(r.error); })));
    keys.forEach((k, i) => known.set(k, values[i]));
    db.close();
  } catch (err) {
    console.warn(`tile descriptors are not cached: ${err?.message || err}`);
  }
  return known;
}

// Stores the descriptors a run computed (a Map from key to Float32Array).
export async function save(computed) {
  if (!computed || computed.size === 0) return;
  try {
    const db = await open();
    const tx = db.transaction(STORE, "readwrite");
    computed.forEach((v, k) => tx.objectStore(STORE).put(v, k));
    await done(tx);
    db.close();
  } catch (err) {
    console.warn(`tile descriptors could not be stored: ${err?.message || err}`);
  }
}
