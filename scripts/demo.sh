#!/usr/bin/env bash
# The main job on the embedded default: builds the command line and the wasm package, then runs
# what the pipeline has so far on the bundled scene.
source "$(dirname "$0")/setup.sh"
BIN="$CARGO_TARGET_DIR/debug/uavloc"
DEMO=out/demo
step "build the uavloc command line" cargo build --bin uavloc
step "build the wasm package into pkg/" wasm-pack build --release --target web --out-dir pkg
step "generate the default synthetic scene into $DEMO" "$BIN" synth --seed 1 --out "$DEMO"
step "check it (tiles gallery)" "$BIN" check "$DEMO"
step "check it (xyz gallery)" "$BIN" check "$DEMO/scene-xyz.json"
step "score the hand-made result of tests/data/handmade" \
  "$BIN" eval tests/data/handmade tests/data/handmade/result.json
step "compute device self-test (CPU)" "$BIN" device --backend flex
step "compute device self-test (wgpu)" "$BIN" device --backend wgpu \
  || echo "(no native wgpu adapter here: the browser build still uses WebGPU)"
echo "Contact sheet of the default scene: $DEMO/contact.jpg"
echo "The web page: serve this folder (for example: python3 -m http.server) and open index.html."
