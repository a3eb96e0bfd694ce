#!/usr/bin/env bash
# Every test: formatting and lints, the native suite, and the browser suite in headless Chromium
# on WebGPU (SwiftShader flags in webdriver.json).
source "$(dirname "$0")/setup.sh"
t_all=$SECONDS
step "cargo fmt --check" cargo fmt --check
step "cargo clippy (native, warnings are errors)" cargo clippy --all-targets -- -D warnings
step "cargo test (native)" cargo test
export WASM_BINDGEN_TEST_TIMEOUT=${WASM_BINDGEN_TEST_TIMEOUT:-600}
step "wasm-pack test --headless --chrome --release (browser)" \
  wasm-pack test --headless --chrome --release --test 'web_*' -- --nocapture
echo "all tests passed in $((SECONDS - t_all)) s"
