//! `uavloc vggt`: the VGGT model on safetensors images, with its benchmark.

use super::*;

#[derive(clap::Args)]
pub(super) struct Args {
    #[arg(long)]
    config: PathBuf,
    #[arg(long)]
    weights: PathBuf,
    #[arg(long)]
    images: PathBuf,
    /// Satellite candidates `images` [K,3,H',W'] for the satellite-wise path.
    #[arg(long)]
    satellites: Option<PathBuf>,
    /// The outputs (safetensors); needed unless --bench-k.
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Backend::Flex)]
    backend: Backend,
    /// Instead of writing outputs: time the satellite-wise path against VGGT on all frames
    /// together (global attention alone, aggregator, whole model) for K = 1, 2, 3, 4, 6, 8,
    /// … up to N random candidates of the size of --images (which gives the UAV frames),
    /// with the fitted a + b·K + c·K² of each path and its query·key pair count.
    #[arg(long)]
    bench_k: Option<usize>,
}

pub(super) fn run(a: Args) -> Result<()> {
    let Args {
        config,
        weights,
        images,
        satellites,
        out,
        backend,
        bench_k,
    } = a;
    use crate::vggt::{Vggt, VggtConfig, io};
    let read = |p: &PathBuf| std::fs::read(p).with_context(|| p.display().to_string());
    let label = |p: &PathBuf, e: crate::vggt::VggtError| anyhow::anyhow!("{}: {e}", p.display());
    let (device, name) = device_of(backend)?;
    let text = String::from_utf8(read(&config)?).with_context(|| config.display().to_string())?;
    let cfg = VggtConfig::from_json(&text).map_err(|e| label(&config, e))?;
    let t = web_time::Instant::now();
    let (model, warnings) =
        Vggt::from_bytes(&cfg, &read(&weights)?, &device).map_err(|e| label(&weights, e))?;
    for w in warnings {
        println!("warning: {w}");
    }
    let load_s = t.elapsed().as_secs_f64();
    let imgs = io::read_images(&read(&images)?, &images.display().to_string(), &device)?;
    let sats = match &satellites {
        Some(p) => Some(io::read_images(
            &read(p)?,
            &p.display().to_string(),
            &device,
        )?),
        None => None,
    };
    if let Some(n) = bench_k {
        use crate::vggt::bench::{self, Stage};
        let [s, _, h, w] = imgs.dims();
        anyhow::ensure!(
            h == w,
            "--bench-k uses square frames; {images:?} is {h}×{w}"
        );
        anyhow::ensure!(n >= 1, "--bench-k needs N >= 1");
        // K = 1, 2, 3, 4, 6, 8, 12, 16, … (2^i and 3·2^i) below N, and N
        let mut ks: Vec<usize> = (0..usize::BITS - 2)
            .map(|i| 1usize << i)
            .take_while(|&p| p < n)
            .flat_map(|p| [p, 3 * p])
            .filter(|&k| k < n)
            .chain([n])
            .collect();
        ks.sort_unstable();
        ks.dedup();
        let xs: Vec<f64> = ks.iter().map(|&k| k as f64).collect();
        // Rows of K, satellite-wise, joint; then each path's fit a + b·K + c·K².
        let table = |title: &str, rows: Vec<(f64, f64)>| {
            println!(
                "{title}:\n  {:>3} {:>16} {:>16}",
                "K", "satellite-wise", "joint"
            );
            for (k, (sw, j)) in ks.iter().zip(&rows) {
                println!("  {k:>3} {sw:>16.1} {j:>16.1}");
            }
            for (path, ys) in [
                (
                    "satellite-wise",
                    rows.iter().map(|r| r.0).collect::<Vec<_>>(),
                ),
                ("joint", rows.iter().map(|r| r.1).collect()),
            ] {
                match bench::fit_quadratic(&xs, &ys) {
                    Some([a, b, c]) => {
                        println!("  fit {path:<14} {a:.2} + {b:.2}·K + {c:.3}·K²")
                    }
                    None => println!("  fit {path:<14} needs 3 or more K"),
                }
            }
        };
        let reps = 3;
        let t = bench::tokens_per_frame(model.config(), h);
        println!(
            "VGGT on {name}: {s} UAV frames and K random candidates of {h}×{w} \
             ({t} tokens each); times are the best of {reps} runs"
        );
        let pairs = ks.iter().map(|&k| {
            let (sw, j) = bench::global_pairs(model.config(), s, t, k);
            (sw as f64 / 1e6, j as f64 / 1e6)
        });
        table(
            "global attention, million query·key pairs (all blocks and heads)",
            pairs.collect(),
        );
        for (stage, what) in [
            (Stage::Attention, "global attention alone, ms"),
            (Stage::Aggregator, "aggregator, ms"),
            (Stage::Model, "whole model, ms"),
        ] {
            let rows = bench::satwise_scaling(&model, stage, s, h, &ks, reps, &device)?;
            table(
                what,
                rows.iter().map(|r| (r.satwise_ms, r.joint_ms)).collect(),
            );
        }
        return Ok(());
    }
    let Some(out) = out else {
        bail!("--out FILE is needed (where the outputs go)");
    };
    let t = web_time::Instant::now();
    let tensors = io::run(&model, imgs, sats)?;
    let run_s = t.elapsed().as_secs_f64();
    std::fs::write(&out, io::write(&tensors)?).with_context(|| out.display().to_string())?;
    for (n, s, _) in &tensors {
        println!("  {n:<24} {s:?}");
    }
    println!(
        "VGGT on {name}: weights loaded in {load_s:.2} s, forward in {run_s:.2} s; wrote {}",
        out.display()
    );
    Ok(())
}
