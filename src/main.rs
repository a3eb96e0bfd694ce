//! The `uavloc` command line; see `uavloc --help`.

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    uavloc::cli::main()
}

#[cfg(target_arch = "wasm32")]
fn main() {}
