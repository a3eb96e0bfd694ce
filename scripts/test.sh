#!/usr/bin/env bash
# Every test: formatting and lints, the native suite, the browser suite in headless Chromium on
# WebGPU (SwiftShader flags in webdriver.json), and the web app end to end (served, driven by
# playwright-core, screenshot in out/e2e/app.png; the demo with 1, 2 and one worker per core,
# timed against the native release run, and with the learned matcher in the pool).
source "$(dirname "$0")/setup.sh"
t_all=$SECONDS
# The learned features' parity tests fail, rather than skip, without their weights.
export UAVLOC_REQUIRE_MODELS=1
step "cargo fmt --check" cargo fmt --check
step "cargo clippy (native, warnings are errors)" cargo clippy --all-targets -- -D warnings
step "cargo clippy (wasm32, warnings are errors)" \
  cargo clippy --target wasm32-unknown-unknown --lib --tests -- -D warnings
step "cargo test (native)" cargo test
export WASM_BINDGEN_TEST_TIMEOUT=${WASM_BINDGEN_TEST_TIMEOUT:-600}
step "wasm-pack test --headless --chrome --release (browser)" \
  wasm-pack test --headless --chrome --release --test 'web_*' -- --nocapture
step "build the command line" cargo build --bin uavloc
# The e2e test times the page's stages against the native release run of the same scene.
step "build the command line (release, for the e2e's native timings)" cargo build --release --bin uavloc
step "build the wasm package into pkg/" wasm-pack build --release --target web --out-dir pkg
step "generate the demo scene into out/demo" "$CARGO_TARGET_DIR/debug/uavloc" synth --seed 1 --out out/demo
step "web app end to end (uavloc serve + headless Chromium)" \
  env UAVLOC_NATIVE_BIN="$CARGO_TARGET_DIR/release/uavloc" node tests/e2e/app.mjs "$CARGO_TARGET_DIR/debug/uavloc" out/demo out/e2e/app.png
echo "all tests passed in $((SECONDS - t_all)) s"
