//! The appearance gap between the satellite gallery and the UAV clip: the two suns, which side
//! has cast shadows, and the gallery's season and roof tints (the world's geometry and the UAV's
//! colours stay as they are).

use super::noise::hash;
use super::world::{Material, World};
use super::{Season, Shadows, SynthConfig};
use crate::camera::Vec3;

/// Azimuth (° clockwise from north) and elevation (°) of the UAV's sun and of the satellite's:
/// seeded as before unless the config sets the satellite's offset from the UAV's azimuth or
/// its elevation.
pub fn sun_angles(cfg: &SynthConfig) -> ([f64; 2], [f64; 2]) {
    let uav = [
        200.0 + 40.0 * hash(cfg.seed, 2, 1),
        40.0 + 15.0 * hash(cfg.seed, 2, 2),
    ];
    let sat = [
        cfg.sun_gap_deg
            .map_or(135.0 + 30.0 * hash(cfg.seed, 1, 1), |g| {
                (uav[0] + g).rem_euclid(360.0)
            }),
        cfg.sat_sun_elevation_deg
            .unwrap_or(55.0 + 10.0 * hash(cfg.seed, 1, 2)),
    ];
    (uav, sat)
}

/// The shadow surface of `sun` over `w`, or none (every cell lit) on a side without cast shadows.
pub fn shadows(w: &World, sun: Vec3, cast: bool) -> Vec<f32> {
    if cast {
        super::light::shadow_surface(w, sun)
    } else {
        vec![f32::MIN; w.n * w.n]
    }
}

impl Shadows {
    /// Whether the UAV frames and the satellite tiles have cast shadows.
    pub fn cast(self) -> (bool, bool) {
        (self != Shadows::NoUav, self != Shadows::NoSatellite)
    }
}

/// Whether a material is vegetation (what a season changes).
pub fn vegetation(m: Material) -> bool {
    matches!(m, Material::Grass | Material::Tree | Material::Field)
}

/// The satellite's albedo: the world's, with its vegetation in `season` and its roofs' hue
/// turned by `roof_hue_deg`. `None` when both leave it unchanged.
pub fn satellite_albedo(w: &World, season: Season, roof_hue_deg: f64) -> Option<Vec<[u8; 3]>> {
    if season == Season::Same && roof_hue_deg == 0.0 {
        return None;
    }
    let albedo = w.albedo.iter().zip(&w.material).map(|(c, &m)| {
        let rgb = c.map(f64::from);
        let out = if vegetation(m) {
            season_colour(season, rgb)
        } else if matches!(m, Material::Roof | Material::PitchedRoof) {
            turn_hue(rgb, roof_hue_deg)
        } else {
            rgb
        };
        out.map(|v| v.round().clamp(0.0, 255.0) as u8)
    });
    Some(albedo.collect())
}

/// Vegetation in another season: `Greener` (lush: more green, less red and blue), `Browner`
/// (dry or autumn: red up, green and blue down).
fn season_colour(season: Season, [r, g, b]: [f64; 3]) -> [f64; 3] {
    match season {
        Season::Same => [r, g, b],
        Season::Greener => [r * 0.75, g * 1.18, b * 0.8],
        Season::Browner => [r * 1.2 + 10.0, g * 0.92, b * 0.75],
    }
}

/// Rotates a colour's hue by `deg` about the grey axis (luma kept).
pub fn turn_hue([r, g, b]: [f64; 3], deg: f64) -> [f64; 3] {
    let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
    let m = (r + g + b) / 3.0;
    let (x, y, z) = (r - m, g - m, b - m);
    // Rodrigues' rotation about the unit vector (1, 1, 1)/√3; (x, y, z) is perpendicular to it.
    let k = 1.0 / 3f64.sqrt();
    let cross = [k * (z - y), k * (x - z), k * (y - x)];
    [
        m + x * c + cross[0] * s,
        m + y * c + cross[1] * s,
        m + z * c + cross[2] * s,
    ]
}
