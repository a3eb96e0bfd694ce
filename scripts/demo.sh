#!/usr/bin/env bash
# The main job on the embedded default: builds the command line and the wasm package, then runs
# what the pipeline has so far on the bundled scene.
source "$(dirname "$0")/setup.sh"
BIN="$CARGO_TARGET_DIR/debug/uavloc"
SCENE=tests/data/handmade
step "build the uavloc command line" cargo build --bin uavloc
step "build the wasm package into pkg/" wasm-pack build --release --target web --out-dir pkg
step "check the demo scene" "$BIN" check "$SCENE"
step "score the demo result" "$BIN" eval "$SCENE" "$SCENE/result.json"
step "compute device self-test (CPU)" "$BIN" device --backend flex
step "compute device self-test (wgpu)" "$BIN" device --backend wgpu \
  || echo "(no native wgpu adapter here: the browser build still uses WebGPU)"
echo "The web page: serve this folder (for example: python3 -m http.server) and open index.html."
