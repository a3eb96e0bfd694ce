//! `uavloc bench`: the generated suites, the gallery-size sweep and the real datasets' listings.

use super::*;
use crate::bench::report::SuiteOutput;

#[derive(clap::Args)]
pub(super) struct Args {
    #[arg(long, value_enum, default_value_t = Suite::Standard)]
    suite: Suite,
    #[arg(long, value_enum, default_value_t = Engine::Classical)]
    engine: Engine,
    /// Where generated scenes are cached.
    #[arg(long, default_value = "out/bench-cache")]
    cache: PathBuf,
    /// Where bench.json goes.
    #[arg(long, default_value = "out/bench")]
    out: PathBuf,
    /// Dataset root for the real suites.
    #[arg(long)]
    data: Option<PathBuf>,
    /// SUES-200 flight height (150, 200, 250 or 300).
    #[arg(long, default_value_t = 150)]
    height: u32,
    /// Frames per clip for the real suites.
    #[arg(long, default_value_t = 16)]
    clip: usize,
    /// Run the ablation: 0–3 refinement iterations; the validation's choice unconfirmed under
    /// no / geometric / feature / both scores; the BEV from every point; no mosaic; and each
    /// matcher when XFeat's weights load (each scene reconstructed once).
    #[arg(long)]
    ablation: bool,
    /// BEV refinement iterations (0–3) of the method (the ablation varies them itself).
    #[arg(long, default_value_t = LocalizeOptions::default().refine)]
    refine: usize,
    /// Only the first N scenes of the suite (the real suite: its first N windows).
    #[arg(long)]
    limit: Option<usize>,
    /// The appearance suite's seeds: all, tuning (1–12) or test (13–24).
    #[arg(long, value_enum, default_value_t = Splits::All)]
    split: Splits,
    /// The method's BEV-to-tile matcher; with --ablation, rows for each matcher are added
    /// when XFeat's weights load.
    #[arg(long, value_enum, default_value_t = Matcher::Correlation)]
    matcher: Matcher,
    /// The method without the gallery's mosaic (as `localize --no-mosaic`).
    #[arg(long)]
    no_mosaic: bool,
    /// Localize each generated scene against its gallery without the tiles its clip can see
    /// (every answer is then wrong, and only the confidence can say so).
    #[arg(long)]
    site_removed: bool,
}

pub(super) fn run(a: Args) -> Result<()> {
    let Args {
        suite,
        engine,
        cache,
        out,
        data,
        height,
        clip,
        ablation,
        refine,
        limit,
        split,
        matcher,
        no_mosaic,
        site_removed,
    } = a;
    if matches!(engine, Engine::Vggt) {
        bail!("--engine vggt: bench runs the classical engine");
    }
    if refine > 3 {
        bail!("--refine {refine}: at most 3 iterations");
    }
    let started = web_time::Instant::now();
    let SuiteOutput {
        metrics: summary,
        scenes,
        plots,
    } = match suite {
        Suite::Standard | Suite::Appearance | Suite::Photo => {
            let mut base = LocalizeOptions {
                refine,
                mosaic: !no_mosaic,
                ..with_matcher(matcher)?
            };
            if ablation && base.learned.is_none() {
                match with_matcher(Matcher::Learned) {
                    Ok(o) => base.learned = o.learned,
                    Err(e) => println!("no matcher rows in the ablation: {e}"),
                }
            }
            let split = match split {
                Splits::All => None,
                Splits::Tuning => Some(crate::bench::appearance::Split::Tuning),
                Splits::Test => Some(crate::bench::appearance::Split::Test),
            };
            let generated = match suite {
                Suite::Appearance => crate::bench::Generated::Appearance,
                Suite::Photo => crate::bench::Generated::Photo,
                _ => crate::bench::Generated::Standard,
            };
            crate::bench::report::generated_suite(
                generated,
                &cache,
                split,
                limit,
                ablation,
                site_removed,
                &base,
            )?
        }
        Suite::GallerySize => gallery_size(&cache, refine)?,
        Suite::University1652 | Suite::Sues200 => datasets(suite, data, height, clip)?,
        Suite::Real => real(data, clip, limit)?,
    };
    std::fs::create_dir_all(&out).with_context(|| out.display().to_string())?;
    let report = serde_json::json!({
        "suite": format!("{suite:?}").to_lowercase(), "engine": format!("{engine:?}").to_lowercase(), "site_removed": site_removed,
        "scenes": scenes, "metrics": summary, "seconds": started.elapsed().as_secs_f64(),
    });
    let files: Vec<(&str, Vec<u8>)> = plots
        .into_iter()
        .map(|(name, svg)| (name, svg.into_bytes()))
        .chain([(
            "bench.json",
            serde_json::to_string_pretty(&report)?.into_bytes(),
        )])
        .collect();
    publish(&out, &files)?;
    for (name, _) in &files {
        println!("wrote {}", out.join(name).display());
    }
    Ok(())
}

/// One suite scene against 25–201 tiles: the query time per tile.
fn gallery_size(cache: &std::path::Path, refine: usize) -> Result<SuiteOutput> {
    let cfg = crate::bench::gallery_size_config();
    let root = cache.join("gallery-size");
    let mut log = |p: &crate::bench::Prepared| {
        let how = if p.cached { "cached" } else { "generated" };
        println!("  {:<28} {how} in {:.2} s", p.name, p.seconds);
    };
    let p = crate::bench::prepare(&root, &[cfg], &mut log)?;
    let g = crate::bench::gallery_size(
        &p[0].dir,
        &[25, 50, 100, 201],
        3,
        &LocalizeOptions {
            refine,
            ..LocalizeOptions::default()
        },
    )
    .map_err(anyhow::Error::msg)?;
    println!(
        "reconstruction {:.2} s; descriptors of {} tiles {:.2} s ({:.1} ms a tile, apart)",
        g.reconstruct_s,
        g.gallery_tiles,
        g.descriptors_s,
        1e3 * g.descriptors_s / g.gallery_tiles as f64
    );
    println!("tiles  localize  retrieval  whole (with reconstruction)  R@1  GPE med");
    let mut rows = Vec::new();
    for r in &g.rows {
        let m = r
            .score
            .as_ref()
            .map(|s| metrics::aggregate(std::slice::from_ref(s)));
        let gpe = m.as_ref().and_then(|m| m["gpe_m"]["median"].as_f64());
        println!(
            "{:>5} {:>8.2} s {:>7.0} ms {:>10.2} s {:>21} {:>8}",
            r.tiles,
            r.localize_s,
            1e3 * r.retrieval_s,
            g.reconstruct_s + r.localize_s,
            m.as_ref().map_or("—".into(), |m| m["r@1"].to_string()),
            gpe.map_or("—".into(), |x| format!("{x:.2} m"))
        );
        rows.push(serde_json::json!({"tiles": r.tiles, "localize_s": r.localize_s, "retrieval_s": r.retrieval_s, "score": m}));
    }
    let (a, b) = (g.rows.first(), g.rows.last());
    let slope = |f: &dyn Fn(&crate::bench::SizeRow) -> f64| {
        a.zip(b)
            .filter(|(a, b)| b.tiles > a.tiles)
            .map(|(a, b)| 1e3 * (f(b) - f(a)) / (b.tiles - a.tiles) as f64)
    };
    let per_tile_ms = slope(&|r| r.localize_s);
    let retrieval_per_tile_ms = slope(&|r| r.retrieval_s);
    if let (Some(ms), Some(rms)) = (per_tile_ms, retrieval_per_tile_ms) {
        println!(
            "each extra tile at query time: {ms:.2} ms of localize ({rms:.2} ms of retrieval; the rest is alignment, which varies with the tiles in the top K)"
        );
    }
    let metrics = serde_json::json!({
        "reconstruct_s": g.reconstruct_s, "descriptors_s": g.descriptors_s,
        "gallery_tiles": g.gallery_tiles, "per_tile_ms": per_tile_ms,
        "retrieval_per_tile_ms": retrieval_per_tile_ms, "rows": rows,
    });
    Ok(SuiteOutput {
        metrics,
        scenes: crate::bench::report::prepared_json(&p),
        plots: Vec::new(),
    })
}

/// The caliterra photos (`data`, else the shared folder's `data/caliterra/images`) against
/// their GPS.
fn real(data: Option<PathBuf>, window: usize, limit: Option<usize>) -> Result<SuiteOutput> {
    let dir = match data {
        Some(d) => d,
        None => crate::bench::real::shared_caliterra().ok_or_else(|| {
            anyhow::anyhow!("--data DIR (the caliterra images): no shared folder found (UAVLOC_SHARED, ../shared, /work/shared)")
        })?,
    };
    if window < 3 {
        bail!("--clip {window}: a window of at least 3 photos is needed to align to GPS");
    }
    let (metrics, scenes) =
        crate::bench::real::caliterra(&dir, window, limit).map_err(anyhow::Error::msg)?;
    Ok(SuiteOutput {
        metrics,
        scenes,
        plots: Vec::new(),
    })
}

/// The clips of University-1652 or SUES-200 under `data` (listed: no tile geography).
fn datasets(suite: Suite, data: Option<PathBuf>, height: u32, clip: usize) -> Result<SuiteOutput> {
    let Some(root) = data else {
        bail!("--data DIR is needed for the {suite:?} suite")
    };
    let set = match suite {
        Suite::Sues200 => crate::datasets::sues200(&root, height, clip)?,
        _ => crate::datasets::university1652(&root, clip)?,
    };
    println!(
        "{}: {} clips, {} gallery images",
        set.name,
        set.queries.len(),
        set.gallery.len()
    );
    println!("  (no GPS or tile geography in this dataset: the clips are listed, not localized)");
    Ok(SuiteOutput {
        metrics: serde_json::Value::Null,
        scenes: set
            .queries
            .iter()
            .map(|q| serde_json::json!({"id": q.id, "frames": q.frames.len()}))
            .collect(),
        plots: Vec::new(),
    })
}
