//! `uavloc synth`: a synthetic scene from its options.

use super::*;

#[derive(clap::Args)]
pub(super) struct Args {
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
    /// The terrain's relief (m, up to 200): a hill and a valley across the site.
    #[arg(long, default_value_t = 0.0)]
    relief: f64,
    /// The UAV camera's radial lens distortion "k1,k2" (e.g. -0.15,0.03), written to the scene's
    /// camera.distortion.
    #[arg(long, value_parser = parse_lens, allow_hyphen_values = true)]
    lens: Option<crate::camera::Radial>,
    #[command(flatten)]
    look: LookArgs,
    #[command(flatten)]
    photo: PhotoArgs,
}

/// A world textured with a real orthophoto.
#[derive(clap::Args)]
struct PhotoArgs {
    /// Texture the world with this orthophoto (an 8-bit GeoTIFF, grey or RGB) instead of a
    /// procedural town: flat ground about the photo's centre, which replaces --lat, --lon and
    /// --size.
    #[arg(long, value_name = "GEOTIFF")]
    photo: Option<String>,
    /// With --photo: the satellite sees this other orthophoto of the same place instead.
    #[arg(long, value_name = "GEOTIFF", requires = "photo")]
    photo_satellite: Option<String>,
    /// With --photo: the ground's height from this 8-bit GeoTIFF, one metre a grey level.
    #[arg(long, value_name = "GEOTIFF", requires = "photo")]
    photo_terrain: Option<String>,
    /// With --photo: buildings extruded from this 8-bit GeoTIFF of heights above the ground,
    /// one metre a grey level.
    #[arg(long, value_name = "GEOTIFF", requires = "photo")]
    photo_buildings: Option<String>,
    /// With --photo: the satellite rendition's blur (σ, world cells) and gamma.
    #[arg(long, default_value_t = 0.0, requires = "photo")]
    photo_blur: f32,
    #[arg(long, default_value_t = 1.0, requires = "photo")]
    photo_gamma: f64,
}

impl PhotoArgs {
    fn world(self) -> Option<crate::synth::photo::PhotoWorld> {
        Some(crate::synth::photo::PhotoWorld {
            ground: self.photo?,
            satellite: self.photo_satellite,
            terrain: self.photo_terrain,
            buildings: self.photo_buildings,
            blur_cells: self.photo_blur,
            gamma: self.photo_gamma,
        })
    }
}

/// "k1" or "k1,k2".
fn parse_lens(s: &str) -> Result<crate::camera::Radial, String> {
    let k: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{s:?} is not k1 or k1,k2: {e}"))?;
    match k[..] {
        [k1] => Ok(crate::camera::Radial { k1, k2: 0.0 }),
        [k1, k2] => Ok(crate::camera::Radial { k1, k2 }),
        _ => Err(format!("{s:?} has {} numbers; k1 or k1,k2", k.len())),
    }
}

pub(super) fn run(a: Args) -> Result<()> {
    let Args {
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
        relief,
        lens,
        look,
        photo,
    } = a;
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
        relief_m: relief,
        distortion: lens,
        photo: photo.world(),
        ..SynthConfig::default()
    });
    let t = web_time::Instant::now();
    let s = synth::generate(&cfg, &out)?;
    let stages: Vec<String> = s
        .timings_ms
        .iter()
        .map(|(n, ms)| format!("{n} {:.2} s", ms / 1e3))
        .collect();
    println!(
        "{}: scene {:?}, {} frames, {} gallery tiles, true tile {} ({:.2} s: {})",
        out.display(),
        s.scene.name,
        s.scene.frames.len(),
        match &s.scene.gallery {
            scene::Gallery::Tiles { tiles } => tiles.len(),
            scene::Gallery::Xyz(_) | scene::Gallery::Geotiff(_) | scene::Gallery::Wms(_) => 0,
        },
        s.scene
            .ground_truth
            .as_ref()
            .map_or("-", |g| g.tile_id.as_str()),
        t.elapsed().as_secs_f64(),
        stages.join(", "),
    );
    Ok(())
}
