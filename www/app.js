// The app page: for now it starts the wasm module and checks WebGPU with burn.
import init, { version, webgpuSelfTest } from "../pkg/uavloc.js";

const device = document.getElementById("device");

async function main() {
  await init();
  try {
    const r = await webgpuSelfTest();
    device.textContent = `uavloc ${version()} — WebGPU adapter: ${r.adapter}; self-test ${r.ok ? "passed" : "FAILED"}`;
  } catch (e) {
    device.textContent = `WebGPU is not available here (${e}). Use a browser with WebGPU enabled.`;
  }
}

main().catch((e) => { device.textContent = `uavloc failed to start: ${e}`; });
