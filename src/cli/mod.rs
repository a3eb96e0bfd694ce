//! The `uavloc` command line (native only).

use crate::localize::{LocalizeOptions, Matcher, Validation};
use crate::reconstruct::{AnyEngine, ClassicalEngine, export};
use crate::synth::{self, Season, Shadows, SynthConfig, Town, Trajectory};
use crate::{gallery, pipeline};
use crate::{gpu, metrics, result::LocResult, scene};
use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod bench;
mod localize;
mod serve;
mod synthetic;
mod vggt;

/// What of the scene's camera to ignore, so that it is estimated instead.
#[derive(clap::Args, Debug)]
struct CameraPrior {
    /// Ignore the scene's field of view (and the frames' EXIF) and estimate the focal length.
    #[arg(long)]
    no_fov: bool,
    /// Ignore the scene's lens distortion (camera.distortion) and estimate it.
    #[arg(long)]
    no_lens: bool,
}

impl CameraPrior {
    /// The scene's clip without the priors ignored.
    fn clip(&self, s: &scene::LoadedScene) -> Result<crate::reconstruct::Clip> {
        let mut clip = s.clip().map_err(anyhow::Error::msg)?;
        if self.no_fov {
            clip.hfov_deg = None;
        }
        if self.no_lens {
            clip.distortion = None;
        }
        Ok(clip)
    }
}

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
    /// exists and decodes (an XYZ or WMS gallery's fetched), and the ground truth; print a
    /// summary with the field of view and the drone's GNSS (its `gnss`, or its photos' EXIF).
    /// Exit 1 with one line per problem.
    Check {
        /// Scene folder or scene.json.
        scene: PathBuf,
    },
    /// Score a result.json against a scene's ground truth (R@K, AP, R_IoU@K, position and heading
    /// error, MSR@X) and print a table, or the uavloc-metrics/1 JSON with --json.
    Eval {
        /// Scene folder or scene.json (with ground_truth, or the drone's GNSS: its `gnss`, or
        /// its photos' EXIF GPS).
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
    Synth(Box<synthetic::Args>),
    /// Localize a scene's clip: reconstruct it, draw the BEV, retrieve and align the top-K
    /// gallery candidates, validate them and give every frame's position and heading. Writes
    /// OUT/result.json (uavloc-result/1), OUT/trajectory.geojson, OUT/trajectory.csv,
    /// OUT/bev.png and OUT/candidates.jpg; with ground truth also OUT/msr.svg (the MSR curve) and
    /// OUT/errors.svg (the error per frame); prints per-stage timings (and the metrics when the
    /// scene has ground truth).
    Localize(localize::Args),
    /// Reconstruct a scene's clip (camera poses and a dense coloured point cloud) and write
    /// OUT/points.ply and OUT/cameras.json; prints per-stage timings and the frames it could not
    /// register.
    Reconstruct {
        /// Scene folder or scene.json.
        scene: PathBuf,
        #[arg(long, default_value = "out/reconstruct")]
        out: PathBuf,
        #[command(flatten)]
        prior: CameraPrior,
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
    Bench(bench::Args),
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
    Vggt(vggt::Args),
    /// Serve the web app (index.html, www/, pkg/), a scene folder under /scene/ and the models
    /// folder (XFeat's weights, for the page's learned matcher) under /models/ on loopback;
    /// open the printed URL. The demo button runs the scene's scene-xyz.json.
    Serve(serve::Args),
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
    /// Worlds textured with real orthophotos (SpaceNet chips, CC BY-SA 4.0; QGIS's 3D test data
    /// with its terrain and buildings, GPL-2+): 4 sites × an orbit and a flyover, the satellite
    /// in another rendition (another sensor, or blur and gamma).
    Photo,
    /// One standard-suite scene against galleries of 25 to 201 tiles: query time per tile.
    GallerySize,
    University1652,
    Sues200,
    /// Real photos with GPS (the caliterra flight, `--data` or the shared folder's): every
    /// photo and every `--clip` consecutive ones reconstructed, the camera centres against GPS.
    Real,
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
            let l = crate::localize::matcher::learned::Learned::load(&path).map_err(|e| {
                anyhow::anyhow!("--matcher {matcher:?}: {e}; {}", crate::xfeat::WEIGHTS_HINT)
            })?;
            Some(std::sync::Arc::new(l))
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
        Command::Check { scene } => check(&scene),
        Command::Eval {
            scene,
            result,
            json,
        } => eval(&scene, &result, json),
        Command::Synth(a) => synthetic::run(*a),
        Command::Localize(a) => localize::run(a),
        Command::Reconstruct { scene, out, prior } => reconstruct(&scene, &out, &prior),
        Command::Bench(a) => bench::run(a),
        Command::Vggt(a) => vggt::run(a),
        Command::Serve(a) => serve::run(a),
        Command::Device { backend } => device(backend),
    }
}

/// `uavloc check`: the scene loads, and an XYZ or WMS gallery's images arrive.
fn check(scene: &Path) -> Result<()> {
    let s = scene::load(scene)?;
    if let scene::Gallery::Xyz(src) = &s.scene.gallery {
        // Every tile is read and decoded: the gallery fails when none arrives.
        let m = scene::xyz::mosaic(src, &scene::xyz::SceneTiles::new(s.files.as_ref(), src))
            .map_err(|e| anyhow::anyhow!("{}: gallery.{}: {}", s.label, e.field, e.problem))?;
        for f in &m.failed {
            println!("warning: {f}");
        }
    }
    if let scene::Gallery::Wms(_) = &s.scene.gallery {
        // Every candidate is asked for: the gallery fails when none arrives.
        let (_, warnings) = crate::gallery::load(&s).map_err(anyhow::Error::msg)?;
        for w in &warnings {
            println!("warning: {w}");
        }
    }
    let kind = match &s.scene.gallery {
        scene::Gallery::Tiles { .. } => "tiles",
        scene::Gallery::Xyz(_) => "xyz",
        scene::Gallery::Geotiff(_) => "geotiff",
        scene::Gallery::Wms(_) => "wms",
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
    if let Some((h, why)) = s.hfov() {
        println!("  field of view {h:.2}° ({why})");
    }
    if let Some(o) = &s.ortho {
        println!(
            "  orthophoto read: {}×{} pixels at {:.3} m a pixel (the bbox's window of the level its resolution needs)",
            o.width,
            o.height,
            scene::geotiff::native_mpp(o)
        );
    }
    if let Some(g) = &s.scene.gnss {
        let n = g.frames.iter().flatten().count();
        println!(
            "  drone's GNSS: {n} of {} frames ({})",
            g.frames.len(),
            g.source
        );
    }
    for w in &s.metadata.warnings {
        println!("warning: {w}");
    }
    Ok(())
}

/// `uavloc eval`: a result's metrics against the scene's ground truth, and its drone's GNSS.
fn eval(scene: &Path, result: &Path, json: bool) -> Result<()> {
    let s = scene::load(scene)?;
    let label = result.display().to_string();
    let text = std::fs::read_to_string(result).with_context(|| label.clone())?;
    let r = LocResult::from_json(&text, &label, &s.scene)?;
    let gnss = metrics::score_gnss(&s.scene, &s.footprints, &r, &label).transpose()?;
    if s.scene.ground_truth.is_none()
        && let Some(g) = &gnss
    {
        // Only the drone's GNSS to score against: say so, and print it as the metrics.
        eprintln!("no ground_truth: scoring against the drone's GNSS (not exact truth)");
        let m = metrics::aggregate(std::slice::from_ref(g));
        match json {
            true => println!("{}", serde_json::to_string_pretty(&m)?),
            false => localize::print_gnss_score(&s.scene, g),
        }
        return Ok(());
    }
    let m = metrics::aggregate(&[metrics::score(&s.scene, &s.footprints, &r, &label)?]);
    if json {
        println!("{}", serde_json::to_string_pretty(&m)?);
    } else {
        print!("{}", metrics::table(&m));
        if let Some(g) = &gnss {
            localize::print_gnss_score(&s.scene, g);
        }
    }
    Ok(())
}

/// `uavloc reconstruct`: the classical engine's cameras and points, checked against synth.json
/// when the scene has one.
fn reconstruct(scene: &Path, out: &Path, prior: &CameraPrior) -> Result<()> {
    let s = scene::load(scene)?;
    let clip = prior.clip(&s)?;
    let t = web_time::Instant::now();
    let r = ClassicalEngine::default().run(&clip, &mut |stage, share| {
        eprint!("\r{:>3.0} % {stage:<16}", 100.0 * share);
        true
    })?;
    eprintln!();
    std::fs::create_dir_all(out).with_context(|| out.display().to_string())?;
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
        "{}/{} frames registered, {}, {} dense and {} sparse points in {:.2} s ({})",
        r.registered().len(),
        r.frames.len(),
        r.frames[0].intrinsics,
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
        if let Some(a) = crate::reconstruct::accuracy::pose_accuracy(&est, &truth) {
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
    Ok(())
}

/// `uavloc device`: burn's self-test on a backend.
fn device(backend: Backend) -> Result<()> {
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
    Ok(())
}
