// A worker of the page's pool (www/pool.js): its own instance of the wasm module, which keeps the
// context a stage sent last and runs that stage's jobs on it, answering through its mailbox.
import init, { poolContext, poolJob, poolMessage } from "../pkg/uavloc.js";
import { answer, failure } from "./pool.js";

onmessage = async (e) => {
  const { module, ctrl, data, index, port } = e.data;
  let wasm;
  try {
    wasm = await init({ module_or_path: module });
  } catch (err) {
    postMessage({ kind: "error", text: `the wasm module did not start: ${err.message || err}` });
    return;
  }
  const ctl = new Int32Array(ctrl);
  const buf = new Uint8Array(data);
  let contextError = null;
  port.onmessage = async (m) => {
    try {
      const { kind, stage, bytes } = poolMessage(m.data);
      if (kind === "context") {
        contextError = null;
        try {
          poolContext(stage, bytes);
        } catch (err) {
          contextError = String(err.message || err);
        }
        return;
      }
      if (contextError) throw new Error(contextError);
      answer(ctl, buf, index, await poolJob(stage, bytes), Math.ceil(wasm.memory.buffer.byteLength / 2 ** 20));
    } catch (err) {
      failure(ctl, buf, index, String(err.message || err));
    }
  };
  postMessage({ kind: "ready" });
};
