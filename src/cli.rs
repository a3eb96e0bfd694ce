//! The `uavloc` command line (native only).

use crate::localize::{LocalizeOptions, Matcher, Validation};
use crate::reconstruct::{AnyEngine, ClassicalEngine, export};
use crate::synth::{self, Season, Shadows, SynthConfig, Town, Trajectory};
use crate::{gallery, pipeline};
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
    /// Generate a synthetic scene with exact ground truth: a procedural town, its satellite
    /// gallery (tiles, an XYZ pyramid and distractors) and a rendered UAV clip, in the scene
    /// format (scene.json, scene-xyz.json, synth.json with the exact cameras).
    Synth {
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder (created).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = Trajectory::Orbit)]
        trajectory: Trajectory,
        #[arg(long, default_value_t = 16)]
        frames: usize,
        #[arg(long, default_value_t = 640)]
        width: u32,
        #[arg(long, default_value_t = 480)]
        height: u32,
        #[arg(long, default_value_t = 60.0)]
        hfov: f64,
        /// Latitude and longitude of the world's centre.
        #[arg(long, default_value_t = 30.52151, allow_negative_numbers = true)]
        lat: f64,
        #[arg(long, default_value_t = 114.35712, allow_negative_numbers = true)]
        lon: f64,
        /// World side (m) and cell size (m).
        #[arg(long, default_value_t = 600.0)]
        size: f64,
        #[arg(long, default_value_t = 0.25)]
        cell: f64,
        /// Altitude at the first and last frame (m).
        #[arg(long, default_value_t = 250.0)]
        alt_start: f64,
        #[arg(long, default_value_t = 120.0)]
        alt_end: f64,
        /// Distractor worlds (other seeds) added to the gallery.
        #[arg(long, default_value_t = 1)]
        distractors: usize,
        /// UAV image noise (grey levels), blur (px), exposure jitter (stops).
        #[arg(long, default_value_t = 0.0)]
        noise: f64,
        #[arg(long, default_value_t = 0.0)]
        blur: f32,
        #[arg(long, default_value_t = 0.0)]
        exposure: f64,
        /// Skip the XYZ pyramid.
        #[arg(long)]
        no_xyz: bool,
        /// Also write the world as one UTM orthophoto (ortho.tif, a GeoTIFF) and
        /// scene-geotiff.json, whose gallery is cut from it.
        #[arg(long)]
        geotiff: bool,
        #[command(flatten)]
        look: LookArgs,
    },
    /// Localize a scene's clip: reconstruct it, draw the BEV, retrieve and align the top-K
    /// gallery candidates, validate them and give every frame's position and heading. Writes
    /// OUT/result.json (uavloc-result/1), OUT/trajectory.geojson, OUT/trajectory.csv,
    /// OUT/bev.png and OUT/candidates.jpg; with ground truth also OUT/msr.svg (the MSR curve) and
    /// OUT/errors.svg (the error per frame); prints per-stage timings (and the metrics when the
    /// scene has ground truth).
    Localize {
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
        /// mosaic (README, "The gallery's mosaic").
        #[arg(long)]
        no_mosaic: bool,
        /// Ignore the scene's field of view and estimate the focal length.
        #[arg(long)]
        no_fov: bool,
        /// VGGT weights (model.safetensors or model.pt) for --engine vggt.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// VGGT config.json (the vggt-tiny fixture's schema); default: VGGT-1B.
        #[arg(long)]
        vggt_config: Option<PathBuf>,
    },
    /// Reconstruct a scene's clip (camera poses and a dense coloured point cloud) and write
    /// OUT/points.ply and OUT/cameras.json; prints per-stage timings and the frames it could not
    /// register.
    Reconstruct {
        /// Scene folder or scene.json.
        scene: PathBuf,
        #[arg(long, default_value = "out/reconstruct")]
        out: PathBuf,
        /// Ignore the scene's field of view and estimate the focal length.
        #[arg(long)]
        no_fov: bool,
    },
    /// Run a benchmark suite: `standard` generates (and caches) 24 synthetic scenes across
    /// seeds, trajectories, altitudes and latitudes; `appearance` 24 across the appearance gap
    /// (grid and suburban towns, suns far apart or shadows on one side, another season and roof
    /// tints, coarse satellites; seeds 1–12 tune, 13–24 test, reported apart, each wrong answer
    /// classified by its offset in blocks of the street grid); `university1652` and `sues200`
    /// read those datasets' layouts from --data (listed, not localized: they have no tile
    /// geography). The generated suites are reconstructed and localized scene by scene;
    /// per-scene rows (peak, agreement, confidence) and the metrics go to OUT/bench.json, the MSR
    /// curves of every variant to OUT/msr.svg and the per-scene median errors to OUT/scenes.svg.
    Bench {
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
        /// Run the ablation: 0–3 refinement iterations and no / geometric / feature validation
        /// (each scene reconstructed once).
        #[arg(long)]
        ablation: bool,
        /// BEV refinement iterations (0–3) of the method (the ablation varies them itself).
        #[arg(long, default_value_t = LocalizeOptions::default().refine)]
        refine: usize,
        /// Only the first N scenes of the suite.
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
    },
    /// Run a small burn computation on a compute backend, check its numbers and print the
    /// adapter it ran on.
    Device {
        /// wgpu (a GPU, or Mesa's llvmpipe), or the CPU backend (flex; `ndarray` names it too).
        #[arg(long, value_enum, default_value_t = Backend::Wgpu)]
        backend: Backend,
    },
    /// Run VGGT on frames: any config in the vggt-tiny fixture's config.json schema, weights as
    /// safetensors or model.pt, `images` [S,3,H,W] in [0,1] (H, W multiples of the patch size).
    /// Writes pose_enc, depth, depth_conf, world_points, world_points_conf, extrinsic and
    /// intrinsic (and, with --satellites, sat_pose_enc, sat_world_points, sat_world_points_conf).
    Vggt {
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
    },
    /// Serve the web app (index.html, www/, pkg/) and a scene folder under /scene/ on loopback;
    /// open the printed URL. The demo button runs the scene's scene-xyz.json.
    Serve {
        #[arg(long, default_value_t = 8080)]
        port: u16,
        /// Scene folder served under /scene/ (default: out/demo when it exists).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// The folder holding index.html, www/ and pkg/.
        #[arg(long, default_value = ".")]
        app: PathBuf,
        /// Address to listen on (0.0.0.0 exposes the app to the network).
        #[arg(long, default_value = "127.0.0.1")]
        host: String,
        /// The models folder served under /models/, for the page's learned matcher (default:
        /// where scripts/models.sh puts them, $UAVLOC_MODELS or ~/.cache/uavloc/models, when it
        /// exists).
        #[arg(long)]
        models: Option<PathBuf>,
    },
}

/// `uavloc synth`'s town style and the appearance gap between the gallery and the clip.
#[derive(clap::Args)]
struct LookArgs {
    /// Town style: standard; grid (a regular street grid of near-identical blocks: the aliasing
    /// case); suburb (low houses with gardens along curving streets).
    #[arg(long, value_enum, default_value_t = Town::Standard)]
    town: Town,
    /// Gallery tiles' metres per pixel: a coarser satellite (e.g. 0.3–0.6) is box-filtered
    /// from the world's 0.25 m cells; with --tile-px, the tiles' side in pixels.
    #[arg(long, default_value_t = 0.25)]
    tile_mpp: f64,
    #[arg(long, default_value_t = 512)]
    tile_px: u32,
    /// The satellite sun's azimuth minus the UAV sun's (°; e.g. 90–180 for suns far apart);
    /// default: seeded, 35–105° apart.
    #[arg(long, allow_negative_numbers = true)]
    sun_gap: Option<f64>,
    /// The satellite sun's elevation (°; low suns, e.g. 20–45, cast long shadows); default:
    /// seeded, 55–65°.
    #[arg(long)]
    sat_sun_elevation: Option<f64>,
    /// Which side has cast shadows: both, no-uav (the frames have none), no-satellite.
    #[arg(long, value_enum, default_value_t = Shadows::Both)]
    shadows: Shadows,
    /// The gallery's vegetation against the clip's: same, greener, browner.
    #[arg(long, value_enum, default_value_t = Season::Same)]
    season: Season,
    /// Turn the gallery roofs' hue by this many degrees (the clip's roofs keep theirs).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    roof_hue: f64,
    /// The orbit's radius at the first and at the last frame (m); default 200 then 130.
    #[arg(long, num_args = 2, value_names = ["START", "END"])]
    orbit_radius: Option<Vec<f64>>,
}

impl LookArgs {
    fn apply(self, cfg: SynthConfig) -> SynthConfig {
        SynthConfig {
            town: self.town,
            tile_mpp: self.tile_mpp,
            tile_px: self.tile_px,
            sun_gap_deg: self.sun_gap,
            sat_sun_elevation_deg: self.sat_sun_elevation,
            shadows: self.shadows,
            season: self.season,
            roof_hue_deg: self.roof_hue,
            orbit_radius_m: self.orbit_radius.map(|r| [r[0], r[1]]),
            ..cfg
        }
    }
}

/// The appearance suite's seeds to run.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum Splits {
    All,
    /// Seeds 1–12.
    Tuning,
    /// Seeds 13–24.
    Test,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Suite {
    Standard,
    /// 24 scenes across the appearance gap (grid and suburban towns, suns far apart or shadows
    /// on one side, season and roof tints, coarse satellites); tuning and test splits.
    Appearance,
    /// One standard-suite scene against galleries of 25 to 201 tiles: query time per tile.
    GallerySize,
    University1652,
    Sues200,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Engine {
    Classical,
    Vggt,
}

#[derive(Clone, Copy, ValueEnum)]
enum Backend {
    Wgpu,
    Flex,
    Ndarray,
}

/// Fails at once, before any work, when `out` cannot be the output folder.
fn check_out(out: &std::path::Path) -> Result<()> {
    if out.exists() && !out.is_dir() {
        bail!("--out {}: is a file, not a folder", out.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("--out {}", out.display()))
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

/// Writes `files` into `out` through a temporary folder and renames (each rename is atomic).
fn publish(out: &std::path::Path, files: &[(&str, Vec<u8>)]) -> Result<()> {
    let tmp = out.join(format!(".uavloc-writing-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).with_context(|| tmp.display().to_string())?;
    for (name, bytes) in files {
        let p = tmp.join(name);
        std::fs::write(&p, bytes).with_context(|| p.display().to_string())?;
    }
    for (name, _) in files {
        let (from, to) = (tmp.join(name), out.join(name));
        std::fs::rename(&from, &to).with_context(|| to.display().to_string())?;
    }
    std::fs::remove_dir(&tmp).with_context(|| tmp.display().to_string())
}

/// The exact camera-to-world poses of a synthetic scene (its synth.json), if there is one.
fn synth_cameras(s: &scene::LoadedScene) -> Option<Vec<crate::reconstruct::Pose>> {
    let v: serde_json::Value = serde_json::from_slice(&s.files.read("synth.json").ok()?).ok()?;
    let vec3 = |c: &serde_json::Value, k: &str| -> Option<nalgebra::Vector3<f64>> {
        let a = c.get(k)?.as_array()?;
        Some(nalgebra::Vector3::new(
            a.first()?.as_f64()?,
            a.get(1)?.as_f64()?,
            a.get(2)?.as_f64()?,
        ))
    };
    v.get("cameras")?
        .as_array()?
        .iter()
        .map(|c| {
            let axes = [vec3(c, "right")?, vec3(c, "down")?, vec3(c, "forward")?];
            Some(crate::reconstruct::Pose::camera_to_world(
                axes,
                vec3(c, "center")?,
            ))
        })
        .collect()
}

/// The burn device of a `--backend` and the adapter's name.
fn device_of(backend: Backend) -> Result<(burn::tensor::Device, String)> {
    Ok(match backend {
        Backend::Wgpu => {
            let w = gpu::wgpu_native().map_err(|e| anyhow::anyhow!("no wgpu adapter: {e}"))?;
            (w.device, w.adapter)
        }
        Backend::Flex | Backend::Ndarray => (gpu::cpu(), "CPU (flex)".to_string()),
    })
}

/// The method's options with `matcher`, its XFeat network loaded (on the CPU backend) when it
/// needs one: a missing or bad weights file names itself and says how to get it.
fn with_matcher(matcher: Matcher) -> Result<LocalizeOptions> {
    let learned = match matcher {
        Matcher::Correlation => None,
        Matcher::Learned | Matcher::Both => {
            let path = crate::xfeat::weights::default_weights_path();
            let (x, _) = crate::xfeat::XFeat::load(&path, &gpu::cpu()).map_err(|e| {
                anyhow::anyhow!("--matcher {matcher:?}: {e}; {}", crate::xfeat::WEIGHTS_HINT)
            })?;
            Some(std::sync::Arc::new(
                crate::localize::matcher::learned::Learned::new(x),
            ))
        }
    };
    Ok(LocalizeOptions {
        matcher,
        learned,
        ..LocalizeOptions::default()
    })
}

/// The largest weights file read (VGGT-1B's is 5 GB).
const MAX_WEIGHTS_BYTES: u64 = 8 << 30;

/// Loads VGGT from a weights file with a config file (or VGGT-1B's).
fn load_vggt(
    config: Option<&PathBuf>,
    weights: &std::path::Path,
    device: burn::tensor::Device,
) -> Result<crate::reconstruct::VggtEngine> {
    use crate::vggt::{Vggt, VggtConfig};
    let cfg = match config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| p.display().to_string())?;
            VggtConfig::from_json(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => VggtConfig::vggt_1b(),
    };
    let bytes = scene::read_regular(weights, MAX_WEIGHTS_BYTES).map_err(anyhow::Error::msg)?;
    let (model, warnings) = Vggt::from_bytes(&cfg, &bytes, &device)
        .map_err(|e| anyhow::anyhow!("{}: {e}", weights.display()))?;
    for w in warnings {
        eprintln!("warning: {w}");
    }
    Ok(crate::reconstruct::VggtEngine::new(model, device))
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
            if let scene::Gallery::Xyz(src) = &s.scene.gallery {
                // Every tile is read and decoded: the gallery fails when none arrives.
                let m =
                    scene::xyz::mosaic(src, &scene::xyz::SceneTiles::new(s.files.as_ref(), src))
                        .map_err(|e| {
                            anyhow::anyhow!("{}: gallery.{}: {}", s.label, e.field, e.problem)
                        })?;
                for f in &m.failed {
                    println!("warning: {f}");
                }
            }
            let kind = match &s.scene.gallery {
                scene::Gallery::Tiles { .. } => "tiles",
                scene::Gallery::Xyz(_) => "xyz",
                scene::Gallery::Geotiff(_) => "geotiff",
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
        Command::Synth {
            seed,
            out,
            trajectory,
            frames,
            width,
            height,
            hfov,
            lat,
            lon,
            size,
            cell,
            alt_start,
            alt_end,
            distractors,
            noise,
            blur,
            exposure,
            no_xyz,
            geotiff,
            look,
        } => {
            let cfg = look.apply(SynthConfig {
                seed,
                trajectory,
                frames,
                width,
                height,
                hfov_deg: hfov,
                lat,
                lon,
                size_m: size,
                cell_m: cell,
                alt_start_m: alt_start,
                alt_end_m: alt_end,
                distractors,
                noise,
                blur_px: blur,
                exposure_stops: exposure,
                xyz: !no_xyz,
                geotiff,
                ..SynthConfig::default()
            });
            let t = web_time::Instant::now();
            let s = synth::generate(&cfg, &out)?;
            let stages: Vec<String> = s
                .timings
                .iter()
                .map(|(n, t)| format!("{n} {t:.2} s"))
                .collect();
            println!(
                "{}: scene {:?}, {} frames, {} gallery tiles, true tile {} ({:.2} s: {})",
                out.display(),
                s.scene.name,
                s.scene.frames.len(),
                match &s.scene.gallery {
                    scene::Gallery::Tiles { tiles } => tiles.len(),
                    scene::Gallery::Xyz(_) | scene::Gallery::Geotiff(_) => 0,
                },
                s.scene
                    .ground_truth
                    .as_ref()
                    .map_or("-", |g| g.tile_id.as_str()),
                t.elapsed().as_secs_f64(),
                stages.join(", "),
            );
        }
        Command::Localize {
            scene,
            engine,
            out,
            top_k,
            refine,
            validation,
            matcher,
            no_mosaic,
            no_fov,
            weights,
            vggt_config,
        } => {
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
                .map_err(|e| anyhow::anyhow!("--{}", e.replacen('_', "-", 1)))?;
            check_out(&out)?;
            let s = scene::load(&scene)?;
            let mut clip = s.clip().map_err(anyhow::Error::msg)?;
            if no_fov {
                clip.hfov_deg = None;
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
                Ok(l) => {
                    println!(
                        "  rank tile                 retrieval  peak margin geometric feature  score"
                    );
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
            }
            if let Some(score) = &score {
                let m = metrics::aggregate(std::slice::from_ref(score));
                print!("{}", metrics::table(&m));
            }
            if run.localization.is_err() {
                bail!(
                    "no frame localized: nothing written, {} is left as it was",
                    out.display()
                );
            }
            println!("wrote {}", out.display());
        }
        Command::Reconstruct { scene, out, no_fov } => {
            let s = scene::load(&scene)?;
            let mut clip = s.clip().map_err(anyhow::Error::msg)?;
            if no_fov {
                clip.hfov_deg = None;
            }
            let t = web_time::Instant::now();
            let r = ClassicalEngine::default().run(&clip, &mut |stage, share| {
                eprint!("\r{:>3.0} % {stage:<16}", 100.0 * share);
                true
            })?;
            eprintln!();
            std::fs::create_dir_all(&out).with_context(|| out.display().to_string())?;
            let ply = out.join("points.ply");
            std::fs::write(&ply, export::ply(&r)).with_context(|| ply.display().to_string())?;
            let cams = out.join("cameras.json");
            let json = serde_json::to_string_pretty(&export::cameras_json(&r, &clip.names))?;
            std::fs::write(&cams, json).with_context(|| cams.display().to_string())?;
            let stages: Vec<String> = r
                .timings_ms
                .iter()
                .map(|(n, ms)| format!("{n} {ms:.0} ms"))
                .collect();
            println!(
                "{}/{} frames registered, focal {:.1} px, {} dense and {} sparse points in {:.2} s ({})",
                r.registered().len(),
                r.frames.len(),
                r.frames[0].intrinsics.f,
                r.points.len(),
                r.sparse.len(),
                t.elapsed().as_secs_f64(),
                stages.join(", ")
            );
            for w in &r.warnings {
                println!("warning: {w}");
            }
            if let Some(truth) = synth_cameras(&s) {
                let est: Vec<_> = r.frames.iter().map(|f| f.camera_to_world).collect();
                if let Some(a) = crate::reconstruct::align::pose_accuracy(&est, &truth) {
                    println!(
                        "against synth.json after Sim(3): {}/{} registered, rotation median {:.3}° (max {:.3}°), centre median {:.3} % (max {:.3} %) of the {:.0} m trajectory",
                        a.registered,
                        a.frames,
                        a.rotation_median_deg,
                        a.rotation_max_deg,
                        100.0 * a.center_median_rel,
                        100.0 * a.center_max_rel,
                        a.extent
                    );
                }
            }
            println!("wrote {} and {}", ply.display(), cams.display());
        }
        Command::Bench {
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
        } => {
            if matches!(engine, Engine::Vggt) {
                bail!("--engine vggt: bench runs the classical engine");
            }
            if refine > 3 {
                bail!("--refine {refine}: at most 3 iterations");
            }
            let started = web_time::Instant::now();
            let mut summary = serde_json::Value::Null;
            let mut plots = Vec::new();
            let scenes: Vec<serde_json::Value> = match suite {
                Suite::Standard | Suite::Appearance => {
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
                    let appearance = matches!(suite, Suite::Appearance);
                    let suite = crate::bench::report::generated_suite(
                        appearance,
                        &cache,
                        split,
                        limit,
                        ablation,
                        site_removed,
                        &base,
                    )?;
                    summary = suite.metrics;
                    plots = suite.plots;
                    suite.scenes
                }
                Suite::GallerySize => {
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
                    println!(
                        "tiles  localize  retrieval  whole (with reconstruction)  R@1  GPE med"
                    );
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
                    summary = serde_json::json!({
                        "reconstruct_s": g.reconstruct_s, "descriptors_s": g.descriptors_s,
                        "gallery_tiles": g.gallery_tiles, "per_tile_ms": per_tile_ms,
                        "retrieval_per_tile_ms": retrieval_per_tile_ms, "rows": rows,
                    });
                    p.into_iter()
                        .map(|p| serde_json::json!({"name": p.name, "dir": p.dir, "seconds": p.seconds, "cached": p.cached}))
                        .collect()
                }
                Suite::University1652 | Suite::Sues200 => {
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
                    println!(
                        "  (no GPS or tile geography in this dataset: the clips are listed, not localized)"
                    );
                    set.queries
                        .iter()
                        .map(|q| serde_json::json!({"id": q.id, "frames": q.frames.len()}))
                        .collect()
                }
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
        }
        Command::Vggt {
            config,
            weights,
            images,
            satellites,
            out,
            backend,
            bench_k,
        } => {
            use crate::vggt::{Vggt, VggtConfig, io};
            let read = |p: &PathBuf| std::fs::read(p).with_context(|| p.display().to_string());
            let label =
                |p: &PathBuf, e: crate::vggt::VggtError| anyhow::anyhow!("{}: {e}", p.display());
            let (device, name) = device_of(backend)?;
            let text =
                String::from_utf8(read(&config)?).with_context(|| config.display().to_string())?;
            let cfg = VggtConfig::from_json(&text).map_err(|e| label(&config, e))?;
            let t = web_time::Instant::now();
            let (model, warnings) = Vggt::from_bytes(&cfg, &read(&weights)?, &device)
                .map_err(|e| label(&weights, e))?;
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
            std::fs::write(&out, io::write(&tensors)?)
                .with_context(|| out.display().to_string())?;
            for (n, s, _) in &tensors {
                println!("  {n:<24} {s:?}");
            }
            println!(
                "VGGT on {name}: weights loaded in {load_s:.2} s, forward in {run_s:.2} s; wrote {}",
                out.display()
            );
        }
        Command::Serve {
            port,
            scene,
            app,
            host,
            models,
        } => {
            let scene = scene.or_else(|| {
                let d = PathBuf::from("out/demo");
                d.is_dir().then_some(d)
            });
            if let Some(d) = &scene {
                anyhow::ensure!(d.is_dir(), "--scene {}: not a folder", d.display());
            }
            if let Some(d) = &models {
                anyhow::ensure!(d.is_dir(), "--models {}: not a folder", d.display());
            }
            let models = models.or_else(|| {
                let d = crate::xfeat::weights::models_dir();
                d.is_dir().then_some(d)
            });
            match &models {
                Some(d) => println!("models {} under /models/", d.display()),
                None => println!(
                    "no models folder: the page's learned matcher needs them; {}",
                    crate::xfeat::WEIGHTS_HINT
                ),
            }
            crate::serve::serve(
                &app,
                scene.as_deref(),
                models.as_deref(),
                &host,
                port,
                Default::default(),
                |url| match &scene {
                    Some(d) => println!(
                        "uavloc web app at {url} (scene {} under /scene/)",
                        d.display()
                    ),
                    None => println!(
                        "uavloc web app at {url} (no scene folder: the demo button will say so)"
                    ),
                },
            )
            .map_err(anyhow::Error::msg)?;
        }
        Command::Device { backend } => {
            let (device, name) = device_of(backend)?;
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
