//! The `uavloc` command line (native only).

use crate::{gpu, metrics, result::LocResult, scene};
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "uavloc",
    version,
    about = "UAV cross-view geo-localization: from a drone clip and \
a gallery of satellite tiles to each frame's latitude, longitude and heading."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check a scene (a folder with scene.json, or the file): its structure, that every image
    /// exists and decodes, and the ground truth; print a summary. Exit 1 with one line per problem.
    Check {
        /// Scene folder or scene.json.
        scene: PathBuf,
    },
    /// Score a result.json against a scene's ground truth (R@K, AP, R_IoU@K, position and heading
    /// error, MSR@X) and print a table, or the uavloc-metrics/1 JSON with --json.
    Eval {
        /// Scene folder or scene.json (must have ground_truth).
        scene: PathBuf,
        /// The uavloc-result/1 file to score.
        result: PathBuf,
        /// Print the metrics as JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Run a small burn computation on a compute backend, check its numbers and print the
    /// adapter it ran on.
    Device {
        /// wgpu (a GPU, or Mesa's llvmpipe), or the CPU backend (flex; `ndarray` names it too).
        #[arg(long, value_enum, default_value_t = Backend::Wgpu)]
        backend: Backend,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum Backend {
    Wgpu,
    Flex,
    Ndarray,
}

/// Runs the command line; errors are printed as one line each.
pub fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Check { scene } => {
            let s = scene::load(&scene)?;
            let kind = match &s.scene.gallery {
                scene::Gallery::Tiles { .. } => "tiles",
                scene::Gallery::Xyz(_) => "xyz",
            };
            println!(
                "{}: scene {:?}: {} frames, {} gallery candidates ({kind}), ground truth: {}",
                scene.display(),
                s.scene.name,
                s.scene.frames.len(),
                s.footprints.len(),
                s.scene
                    .ground_truth
                    .as_ref()
                    .map_or("none".into(), |g| format!("tile {}", g.tile_id)),
            );
        }
        Command::Eval {
            scene,
            result,
            json,
        } => {
            let s = scene::load(&scene)?;
            let label = result.display().to_string();
            let text = std::fs::read_to_string(&result).with_context(|| label.clone())?;
            let r = LocResult::from_json(&text, &label, &s.scene)?;
            let m = metrics::aggregate(&[metrics::score(&s.scene, &s.footprints, &r, &label)?]);
            if json {
                println!("{}", serde_json::to_string_pretty(&m)?);
            } else {
                print!("{}", metrics::table(&m));
            }
        }
        Command::Device { backend } => {
            let (device, name) = match backend {
                Backend::Wgpu => {
                    let w =
                        gpu::wgpu_native().map_err(|e| anyhow::anyhow!("no wgpu adapter: {e}"))?;
                    (w.device, w.adapter)
                }
                Backend::Flex | Backend::Ndarray => (gpu::cpu(), "CPU (flex)".to_string()),
            };
            let got = pollster::block_on(gpu::selftest(&device)).map_err(anyhow::Error::msg)?;
            let want = gpu::selftest_expected();
            let ok = got
                .iter()
                .zip(&want)
                .all(|(a, b)| (a - b).abs() <= 1e-4 * b.abs().max(1.0));
            println!("adapter: {name}\nself-test: {got:?} (expected {want:?})");
            if !ok {
                bail!("self-test numbers differ from the expected ones");
            }
        }
    }
    Ok(())
}
