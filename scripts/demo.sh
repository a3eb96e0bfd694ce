#!/usr/bin/env bash
# The main job: builds the command line and the wasm package, generates the embedded default
# scene, checks it, and serves the web app with it on http://127.0.0.1:8080/ (Ctrl-C stops).
# UAVLOC_PORT picks another port.
source "$(dirname "$0")/setup.sh"
BIN="$CARGO_TARGET_DIR/debug/uavloc"
DEMO=out/demo
step "build the uavloc command line" cargo build --bin uavloc
step "build the wasm package into pkg/" wasm-pack build --release --target web --out-dir pkg
if [ ! -f "$DEMO/scene-xyz.json" ]; then
  step "generate the default synthetic scene into $DEMO" "$BIN" synth --seed 1 --out "$DEMO"
fi
step "check it (tiles gallery)" "$BIN" check "$DEMO"
step "check it (xyz gallery)" "$BIN" check "$DEMO/scene-xyz.json"
echo "Open the URL below and press “Run the demo scene”; the same run on the command line:"
echo "  $BIN localize $DEMO/scene-xyz.json --out out/demo-run"
exec "$BIN" serve --scene "$DEMO" --port "${UAVLOC_PORT:-8080}"
