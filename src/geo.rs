//! Geodesy: WGS84 ↔ UTM, Web Mercator pixels and tiles, local east/north offsets, headings.
//!
//! Conventions used everywhere in uavloc: angles in degrees at the API, WGS84 ellipsoid,
//! east/north in metres, heading 0 = north, 90 = east, clockwise, in [0, 360).
//!
//! UTM uses Krüger's series to order n⁶ (Karney 2011, "Transverse Mercator with an accuracy of a
//! few nanometers"), accurate to well under a millimetre within ±4° of the central meridian.
//! The `utm` crate was not used: it truncates e² to six digits and uses a third-order series.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// WGS84 semi-major axis (m).
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// Web Mercator tile size in pixels.
pub const TILE_SIZE: f64 = 256.0;
/// Latitude limit of the Web Mercator square.
pub const MERCATOR_MAX_LAT: f64 = 85.051_128_779_806_59;

const UTM_K0: f64 = 0.9996;
const UTM_FALSE_EASTING: f64 = 500_000.0;
const UTM_FALSE_NORTHING_SOUTH: f64 = 10_000_000.0;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeoError {
    #[error("latitude {0} is outside [-90, 90] or not finite")]
    BadLatitude(f64),
    #[error("longitude {0} is outside [-180, 180] or not finite")]
    BadLongitude(f64),
    #[error("latitude {0} is outside the UTM band [-80, 84]")]
    OutsideUtm(f64),
    #[error("UTM zone {0} is not in 1..=60")]
    BadZone(u8),
    #[error("UTM coordinate ({0}, {1}) is not finite")]
    BadUtm(f64, f64),
    #[error("zoom {0} is outside 0..=30")]
    BadZoom(u32),
}

/// A WGS84 position in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LatLon {
    pub lat: f64,
    pub lon: f64,
}

impl LatLon {
    pub fn new(lat: f64, lon: f64) -> Self {
        Self { lat, lon }
    }

    /// Checks that both coordinates are finite and in range.
    pub fn validate(self) -> Result<Self, GeoError> {
        if !self.lat.is_finite() || self.lat.abs() > 90.0 {
            return Err(GeoError::BadLatitude(self.lat));
        }
        if !self.lon.is_finite() || self.lon.abs() > 180.0 {
            return Err(GeoError::BadLongitude(self.lon));
        }
        Ok(self)
    }
}

/// A UTM zone: number 1..=60 and hemisphere.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct UtmZone {
    pub number: u8,
    pub north: bool,
}

impl UtmZone {
    /// The standard zone of a position, with the Norway (32V) and Svalbard (31X–37X) exceptions.
    pub fn of(p: LatLon) -> Result<Self, GeoError> {
        let p = p.validate()?;
        if !(-80.0..=84.0).contains(&p.lat) {
            return Err(GeoError::OutsideUtm(p.lat));
        }
        let lon = if p.lon >= 180.0 { p.lon - 360.0 } else { p.lon };
        let mut number = (((lon + 180.0) / 6.0).floor() as i32 + 1).clamp(1, 60) as u8;
        if (56.0..64.0).contains(&p.lat) && (3.0..12.0).contains(&lon) {
            number = 32;
        }
        if p.lat >= 72.0 {
            number = match lon {
                l if (0.0..9.0).contains(&l) => 31,
                l if (9.0..21.0).contains(&l) => 33,
                l if (21.0..33.0).contains(&l) => 35,
                l if (33.0..42.0).contains(&l) => 37,
                _ => number,
            };
        }
        Ok(Self {
            number,
            north: p.lat >= 0.0,
        })
    }

    /// Longitude of the zone's central meridian in degrees.
    pub fn central_meridian(self) -> f64 {
        f64::from(self.number) * 6.0 - 183.0
    }

    fn check(self) -> Result<Self, GeoError> {
        if (1..=60).contains(&self.number) {
            Ok(self)
        } else {
            Err(GeoError::BadZone(self.number))
        }
    }
}

/// A UTM coordinate in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Utm {
    pub zone: UtmZone,
    pub easting: f64,
    pub northing: f64,
}

/// Krüger series coefficients for WGS84, computed once from the third flattening n.
struct Kruger {
    /// Rectifying radius times k0.
    k0a: f64,
    alpha: [f64; 6],
    beta: [f64; 6],
    e: f64,
}

fn kruger() -> Kruger {
    let n = WGS84_F / (2.0 - WGS84_F);
    let (n2, n3) = (n * n, n * n * n);
    let (n4, n5, n6) = (n3 * n, n3 * n2, n3 * n3);
    let a = WGS84_A / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0);
    let alpha = [
        n / 2.0 - 2.0 * n2 / 3.0 + 5.0 * n3 / 16.0 + 41.0 * n4 / 180.0 - 127.0 * n5 / 288.0
            + 7891.0 * n6 / 37800.0,
        13.0 * n2 / 48.0 - 3.0 * n3 / 5.0 + 557.0 * n4 / 1440.0 + 281.0 * n5 / 630.0
            - 1983433.0 * n6 / 1935360.0,
        61.0 * n3 / 240.0 - 103.0 * n4 / 140.0 + 15061.0 * n5 / 26880.0 + 167603.0 * n6 / 181440.0,
        49561.0 * n4 / 161280.0 - 179.0 * n5 / 168.0 + 6601661.0 * n6 / 7257600.0,
        34729.0 * n5 / 80640.0 - 3418889.0 * n6 / 1995840.0,
        212378941.0 * n6 / 319334400.0,
    ];
    let beta = [
        n / 2.0 - 2.0 * n2 / 3.0 + 37.0 * n3 / 96.0 - n4 / 360.0 - 81.0 * n5 / 512.0
            + 96199.0 * n6 / 604800.0,
        n2 / 48.0 + n3 / 15.0 - 437.0 * n4 / 1440.0 + 46.0 * n5 / 105.0
            - 1118711.0 * n6 / 3870720.0,
        17.0 * n3 / 480.0 - 37.0 * n4 / 840.0 - 209.0 * n5 / 4480.0 + 5569.0 * n6 / 90720.0,
        4397.0 * n4 / 161280.0 - 11.0 * n5 / 504.0 - 830251.0 * n6 / 7257600.0,
        4583.0 * n5 / 161280.0 - 108847.0 * n6 / 3991680.0,
        20648693.0 * n6 / 638668800.0,
    ];
    Kruger {
        k0a: UTM_K0 * a,
        alpha,
        beta,
        e: (WGS84_F * (2.0 - WGS84_F)).sqrt(),
    }
}

/// tan of the conformal latitude from tan of the geodetic latitude.
fn conformal_tan(tau: f64, e: f64) -> f64 {
    let sigma = (e * (e * tau / tau.hypot(1.0)).atanh()).sinh();
    tau * sigma.hypot(1.0) - sigma * tau.hypot(1.0)
}

/// WGS84 → UTM in the position's standard zone.
pub fn to_utm(p: LatLon) -> Result<Utm, GeoError> {
    to_utm_in(p, UtmZone::of(p)?)
}

/// WGS84 → UTM in a chosen zone (for points near a zone edge, or a whole scene in one zone).
pub fn to_utm_in(p: LatLon, zone: UtmZone) -> Result<Utm, GeoError> {
    let p = p.validate()?;
    let zone = zone.check()?;
    let k = kruger();
    let phi = p.lat.to_radians();
    let mut dlon = p.lon - zone.central_meridian();
    dlon = (dlon + 540.0).rem_euclid(360.0) - 180.0;
    let lam = dlon.to_radians();
    let t = conformal_tan(phi.tan(), k.e);
    let xi_p = t.atan2(lam.cos());
    let eta_p = (lam.sin() / t.hypot(1.0)).atanh();
    let (mut xi, mut eta) = (xi_p, eta_p);
    for (j, a) in k.alpha.iter().enumerate() {
        let m = 2.0 * (j as f64 + 1.0);
        xi += a * (m * xi_p).sin() * (m * eta_p).cosh();
        eta += a * (m * xi_p).cos() * (m * eta_p).sinh();
    }
    let northing = k.k0a * xi
        + if zone.north {
            0.0
        } else {
            UTM_FALSE_NORTHING_SOUTH
        };
    Ok(Utm {
        zone,
        easting: UTM_FALSE_EASTING + k.k0a * eta,
        northing,
    })
}

/// UTM → WGS84.
pub fn from_utm(u: Utm) -> Result<LatLon, GeoError> {
    let zone = u.zone.check()?;
    if !u.easting.is_finite() || !u.northing.is_finite() {
        return Err(GeoError::BadUtm(u.easting, u.northing));
    }
    let k = kruger();
    let n0 = if zone.north {
        0.0
    } else {
        UTM_FALSE_NORTHING_SOUTH
    };
    let xi = (u.northing - n0) / k.k0a;
    let eta = (u.easting - UTM_FALSE_EASTING) / k.k0a;
    let (mut xi_p, mut eta_p) = (xi, eta);
    for (j, b) in k.beta.iter().enumerate() {
        let m = 2.0 * (j as f64 + 1.0);
        xi_p -= b * (m * xi).sin() * (m * eta).cosh();
        eta_p -= b * (m * xi).cos() * (m * eta).sinh();
    }
    // tan of the conformal latitude, then Newton's method for the geodetic one (Karney's tauf).
    let tau_p = xi_p.sin() / eta_p.sinh().hypot(xi_p.cos());
    let e2m = 1.0 - k.e * k.e;
    let mut tau = tau_p / e2m;
    for _ in 0..5 {
        let tp = conformal_tan(tau, k.e);
        let d = (tau_p - tp) * (1.0 + e2m * tau * tau) / (e2m * tau.hypot(1.0) * tp.hypot(1.0));
        tau += d;
        if d.abs() < 1e-14 {
            break;
        }
    }
    let lam = eta_p.sinh().atan2(xi_p.cos());
    let lon = zone.central_meridian() + lam.to_degrees();
    Ok(LatLon {
        lat: tau.atan().to_degrees(),
        lon: (lon + 540.0).rem_euclid(360.0) - 180.0,
    })
}

fn world_px(zoom: u32) -> Result<f64, GeoError> {
    if zoom > 30 {
        return Err(GeoError::BadZoom(zoom));
    }
    Ok(TILE_SIZE * f64::from(1u32 << zoom))
}

/// Lat/lon → fractional global pixel (x right, y down) at `zoom`; latitudes are clamped to the
/// Mercator square.
pub fn to_global_px(p: LatLon, zoom: u32) -> Result<(f64, f64), GeoError> {
    let p = p.validate()?;
    let w = world_px(zoom)?;
    let phi = p
        .lat
        .clamp(-MERCATOR_MAX_LAT, MERCATOR_MAX_LAT)
        .to_radians();
    let x = (p.lon + 180.0) / 360.0 * w;
    let y = (1.0 - (phi.tan() + 1.0 / phi.cos()).ln() / PI) / 2.0 * w;
    Ok((x, y))
}

/// Fractional global pixel at `zoom` → lat/lon.
pub fn from_global_px(x: f64, y: f64, zoom: u32) -> Result<LatLon, GeoError> {
    let w = world_px(zoom)?;
    let lon = x / w * 360.0 - 180.0;
    let lat = (PI * (1.0 - 2.0 * y / w)).sinh().atan().to_degrees();
    Ok(LatLon { lat, lon })
}

/// The tile (x, y) holding a position at `zoom`.
pub fn tile_of(p: LatLon, zoom: u32) -> Result<(u32, u32), GeoError> {
    let (x, y) = to_global_px(p, zoom)?;
    let last = f64::from(1u32 << zoom) - 1.0;
    let t = |v: f64| (v / TILE_SIZE).floor().clamp(0.0, last) as u32;
    Ok((t(x), t(y)))
}

/// A west/south/east/north box in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BBox {
    pub west: f64,
    pub south: f64,
    pub east: f64,
    pub north: f64,
}

/// The geographic bounds of tile (x, y) at `zoom`.
pub fn tile_bounds(x: u32, y: u32, zoom: u32) -> Result<BBox, GeoError> {
    let nw = from_global_px(f64::from(x) * TILE_SIZE, f64::from(y) * TILE_SIZE, zoom)?;
    let se = from_global_px(
        f64::from(x + 1) * TILE_SIZE,
        f64::from(y + 1) * TILE_SIZE,
        zoom,
    )?;
    Ok(BBox {
        west: nw.lon,
        south: se.lat,
        east: se.lon,
        north: nw.lat,
    })
}

/// Ground metres per Web Mercator pixel at a latitude and zoom.
pub fn mercator_mpp(lat: f64, zoom: u32) -> Result<f64, GeoError> {
    let p = LatLon::new(lat, 0.0).validate()?;
    Ok(2.0 * PI * WGS84_A * p.lat.to_radians().cos() / world_px(zoom)?)
}

fn ecef(p: LatLon) -> [f64; 3] {
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let (phi, lam) = (p.lat.to_radians(), p.lon.to_radians());
    let n = WGS84_A / (1.0 - e2 * phi.sin().powi(2)).sqrt();
    [
        n * phi.cos() * lam.cos(),
        n * phi.cos() * lam.sin(),
        n * (1.0 - e2) * phi.sin(),
    ]
}

/// East/north offset in metres of `to` from `from`, in the tangent plane at `from`
/// (both on the ellipsoid). Meant for nearby points (a few km).
pub fn east_north(from: LatLon, to: LatLon) -> (f64, f64) {
    let (a, b) = (ecef(from), ecef(to));
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let (phi, lam) = (from.lat.to_radians(), from.lon.to_radians());
    let east = -lam.sin() * d[0] + lam.cos() * d[1];
    let north = -phi.sin() * lam.cos() * d[0] - phi.sin() * lam.sin() * d[1] + phi.cos() * d[2];
    (east, north)
}

/// Compass heading (0 = north, clockwise, [0, 360)) of an east/north direction.
pub fn heading_deg(east: f64, north: f64) -> f64 {
    normalize_deg(east.atan2(north).to_degrees())
}

/// An angle in degrees wrapped into [0, 360).
pub fn normalize_deg(a: f64) -> f64 {
    let r = a.rem_euclid(360.0);
    if r >= 360.0 { 0.0 } else { r }
}

/// Absolute difference of two headings in degrees, in [0, 180].
pub fn heading_diff_deg(a: f64, b: f64) -> f64 {
    let d = normalize_deg(a - b);
    d.min(360.0 - d)
}

/// The position whose [`east_north`] offset from `origin` is (`east`, `north`): the inverse of
/// the tangent-plane projection, by Newton steps on it (exact to micrometres within a few km).
pub fn from_east_north(origin: LatLon, east: f64, north: f64) -> LatLon {
    let m_per_deg_lat = PI / 180.0 * WGS84_A;
    let m_per_deg_lon = m_per_deg_lat * origin.lat.to_radians().cos().max(1e-6);
    let mut p = LatLon::new(
        origin.lat + north / m_per_deg_lat,
        origin.lon + east / m_per_deg_lon,
    );
    for _ in 0..8 {
        let (e, n) = east_north(origin, p);
        let (de, dn) = (east - e, north - n);
        p.lat += dn / m_per_deg_lat;
        p.lon += de / m_per_deg_lon;
        if de.abs().max(dn.abs()) < 1e-7 {
            break;
        }
    }
    p
}

/// A smooth map of an image's continuous pixel coordinates to points of the plane (another
/// image's pixels, or east/north metres), evaluated exactly every `step` pixels and bilinearly
/// between: the maps between CRSs, tangent planes and Mercator tiles bend so slowly that a
/// grid of 16–256 px is exact to well under a millimetre on the ground, at a fraction of the
/// cost of mapping every pixel.
pub struct GridMap {
    step: f64,
    cols: usize,
    nodes: Vec<Option<[f64; 2]>>,
}

impl GridMap {
    /// The map of a `width`×`height` image, `f` evaluated at the grid's nodes (pixel corners
    /// every `step` pixels, up to and beyond the last pixel); `None` where `f` is undefined.
    pub fn new(
        width: u32,
        height: u32,
        step: u32,
        mut f: impl FnMut(f64, f64) -> Option<[f64; 2]>,
    ) -> Self {
        let step = step.max(1);
        let (cols, rows) = (width.div_ceil(step) + 1, height.div_ceil(step) + 1);
        let mut nodes = Vec::with_capacity(cols as usize * rows as usize);
        for j in 0..rows {
            for i in 0..cols {
                nodes.push(f(f64::from(i * step), f64::from(j * step)));
            }
        }
        Self {
            step: f64::from(step),
            cols: cols as usize,
            nodes,
        }
    }

    /// Whether `f` was defined at every node, so [`GridMap::at`] is defined everywhere.
    pub fn complete(&self) -> bool {
        self.nodes.iter().all(Option::is_some)
    }

    /// The map at continuous pixel coordinates (`u`, `v`) inside the image; `None` where a
    /// corner of its grid cell is undefined.
    pub fn at(&self, u: f64, v: f64) -> Option<[f64; 2]> {
        let rows = self.nodes.len() / self.cols;
        let (gu, gv) = (u / self.step, v / self.step);
        let i = (gu.max(0.0) as usize).min(self.cols - 2);
        let j = (gv.max(0.0) as usize).min(rows - 2);
        let (fu, fv) = (gu - i as f64, gv - j as f64);
        let at = |a: usize, b: usize| self.nodes[b * self.cols + a];
        let (p00, p10, p01, p11) = (at(i, j)?, at(i + 1, j)?, at(i, j + 1)?, at(i + 1, j + 1)?);
        let blend = |c: usize| {
            (1.0 - fv) * ((1.0 - fu) * p00[c] + fu * p10[c])
                + fv * ((1.0 - fu) * p01[c] + fu * p11[c])
        };
        Some([blend(0), blend(1)])
    }
}
