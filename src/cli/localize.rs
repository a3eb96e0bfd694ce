//! `uavloc localize`: a scene run end to end, its outputs written atomically.

use super::*;

#[derive(clap::Args)]
pub(super) struct Args {
    /// Scene folder or scene.json.
    scene: PathBuf,
    #[arg(long, value_enum, default_value_t = Engine::Classical)]
    engine: Engine,
    #[arg(long, default_value = "out/localize")]
    out: PathBuf,
    /// Candidates aligned and validated.
    #[arg(long, default_value_t = 10)]
    top_k: usize,
    /// BEV refinement iterations (0–3; on the synthetic suite 0 localizes most scenes).
    #[arg(long, default_value_t = LocalizeOptions::default().refine)]
    refine: usize,
    #[arg(long, value_enum, default_value_t = Validation::Both)]
    validation: Validation,
    /// BEV-to-tile alignment: correlation (no weights), learned (XFeat matches and RANSAC)
    /// or both; the learned matcher needs XFeat's weights (`bash scripts/models.sh`).
    #[arg(long, value_enum, default_value_t = Matcher::Correlation)]
    matcher: Matcher,
    /// Place each candidate by its own tile alone: no duel of the places in the gallery's
    /// mosaic (docs/RESULTS.md, "The gallery's mosaic").
    #[arg(long)]
    no_mosaic: bool,
    #[command(flatten)]
    prior: super::CameraPrior,
    /// A DJI flight log (.SRT) of the video the frames were taken from: the drone's GNSS at
    /// each frame's `t`, scored against beside the ground truth (not exact truth).
    #[arg(long)]
    flight_log: Option<PathBuf>,
    /// VGGT weights (model.safetensors or model.pt) for --engine vggt.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// VGGT config.json (the vggt-tiny fixture's schema); default: VGGT-1B.
    #[arg(long)]
    vggt_config: Option<PathBuf>,
}

pub(super) fn run(a: Args) -> Result<()> {
    let Args {
        scene,
        engine,
        out,
        top_k,
        refine,
        validation,
        matcher,
        no_mosaic,
        prior,
        flight_log,
        weights,
        vggt_config,
    } = a;
    let engine = match engine {
        Engine::Classical => AnyEngine::Classical(ClassicalEngine::default()),
        Engine::Vggt => {
            let Some(w) = weights else {
                bail!(
                    "--engine vggt needs --weights FILE (facebook/VGGT-1B model.safetensors or model.pt)"
                );
            };
            AnyEngine::Vggt(Box::new(load_vggt(vggt_config.as_ref(), &w, gpu::cpu())?))
        }
    };
    let opts = LocalizeOptions {
        top_k,
        refine,
        validation,
        mosaic: !no_mosaic,
        ..with_matcher(matcher)?
    };
    opts.validate()
        .map_err(|e| anyhow::anyhow!("--{}", e.to_string().replacen('_', "-", 1)))?;
    check_out(&out)?;
    let mut s = scene::load(&scene)?;
    if let Some(log) = &flight_log {
        s.scene.gnss = Some(read_flight_log(log, &s.scene.frames)?);
    }
    let clip = prior.clip(&s)?;
    if let Some((h, why)) = s.hfov().filter(|_| !prior.no_fov) {
        println!("field of view {h:.2}° ({why})");
    }
    let run = pipeline::run_scene(
        &s,
        &clip,
        &engine,
        &opts,
        &gallery::default_cache(),
        &mut |stage, share| {
            eprint!(
                "\r[{:<30}] {stage:<16}",
                "#".repeat((30.0 * share) as usize)
            );
            true
        },
    )
    .map_err(anyhow::Error::msg)?;
    eprintln!();
    if let Some(f) = run.reconstruction.frames.first() {
        println!("camera: {}", f.intrinsics);
    }
    let score = match &s.scene.ground_truth {
        Some(_) => Some(metrics::score(
            &s.scene,
            &s.footprints,
            &run.result,
            "result.json",
        )?),
        None => None,
    };
    if let Ok(l) = &run.localization {
        write_outputs(&out, &run, l, score.as_ref())?;
    }
    for line in crate::timings::lines(&run.result.stages) {
        println!("{line}");
    }
    for w in &run.warnings {
        println!("warning: {w}");
    }
    match &run.localization {
        Err(e) => println!("not localized: {e}"),
        Ok(l) => print_candidates(&run, l),
    }
    if let Some(score) = &score {
        let m = metrics::aggregate(std::slice::from_ref(score));
        print!("{}", metrics::table(&m));
    }
    if let Some(g) = metrics::score_gnss(&s.scene, &s.footprints, &run.result, "result.json") {
        print_gnss_score(&s.scene, &g?);
    }
    if run.localization.is_err() {
        bail!(
            "no frame localized: nothing written, {} is left as it was",
            out.display()
        );
    }
    println!("wrote {}", out.display());
    Ok(())
}

/// The candidates' table (rank, tile, scores, the chosen one) and the confidence's line.
fn print_candidates(run: &pipeline::SceneRun, l: &crate::localize::Localization) {
    println!("  rank tile                 retrieval  peak margin geometric feature  score");
    for (k, c) in l.candidates.iter().enumerate() {
        println!(
            "  {:>4} {:<20} {:>9.3} {:>5.2} {:>6.2} {:>9.3} {:>7.3} {:>6.3}{}",
            k + 1,
            run.tiles[c.tile].id,
            c.retrieval,
            c.alignment.map_or(f32::NAN, |a| a.peak),
            c.alignment.map_or(f32::NAN, |a| a.margin),
            c.geometric,
            c.feature,
            c.score,
            if l.chosen == Some(k) { "  chosen" } else { "" }
        );
    }
    println!(
        "  confidence {:.2} (agreement of the other covering tiles: {}; margin {:.2})",
        l.confidence,
        l.agreement
            .map_or("none cover it".into(), |a| format!("{a:.2}")),
        l.margin
    );
}

/// The drone's GNSS at each frame's time, from a DJI `.SRT`.
fn read_flight_log(path: &std::path::Path, frames: &[scene::Frame]) -> Result<scene::Gnss> {
    let name = path.display().to_string();
    let bytes =
        scene::read_regular(path, scene::srt::MAX_LOG_BYTES as u64).map_err(anyhow::Error::msg)?;
    let log = scene::srt::FlightLog::parse(&bytes, &name).map_err(anyhow::Error::msg)?;
    log.gnss(frames).map_err(anyhow::Error::msg)
}

/// The metrics against the drone's GNSS, under a heading that says what they are.
pub(super) fn print_gnss_score(s: &scene::Scene, score: &metrics::SceneScore) {
    let source = s.gnss.as_ref().map_or("", |g| g.source.as_str());
    println!(
        "against the drone's GNSS ({source}; not exact truth: consumer GNSS is off by metres):"
    );
    let m = metrics::aggregate(std::slice::from_ref(score));
    print!("{}", metrics::table(&m));
}

/// Writes a localized run's files: all into a temporary folder inside `out` first, then each
/// renamed into place, so that a run killed while writing leaves the previous result whole.
fn write_outputs(
    out: &std::path::Path,
    run: &pipeline::SceneRun,
    l: &crate::localize::Localization,
    score: Option<&metrics::SceneScore>,
) -> Result<()> {
    let encode = |img: &image::RgbImage, format| -> Result<Vec<u8>> {
        let mut bytes = std::io::Cursor::new(Vec::new());
        img.write_to(&mut bytes, format)?;
        Ok(bytes.into_inner())
    };
    let thumbs: Vec<(image::RgbImage, bool)> = std::iter::once((l.bev.rgb.clone(), false))
        .chain(
            l.candidates
                .iter()
                .enumerate()
                .map(|(k, c)| (run.tiles[c.tile].image.clone(), Some(k) == l.chosen)),
        )
        .collect();
    let sheet = crate::sheet::contact_sheet(&thumbs, 200, 6);
    let plots = score.map(crate::plots::run_plots).into_iter().flatten();
    let files: Vec<(&str, Vec<u8>)> = plots
        .map(|(name, svg)| (name, svg.into_bytes()))
        .chain([
            (
                "trajectory.geojson",
                serde_json::to_string_pretty(&pipeline::geojson(&run.result))?.into_bytes(),
            ),
            ("trajectory.csv", pipeline::csv(&run.result).into_bytes()),
            ("bev.png", encode(&l.bev.rgb, image::ImageFormat::Png)?),
            ("candidates.jpg", encode(&sheet, image::ImageFormat::Jpeg)?),
            // Last, so that a result.json is never newer than the files beside it.
            ("result.json", run.result.to_json().into_bytes()),
        ])
        .collect();
    publish(out, &files)
}
