//! Stage 5, absolute pose: the chosen candidate's alignment carries BEV pixels into the tile,
//! whose centre and metres per pixel give east/north metres and then WGS84; headings come from
//! each optical axis projected on the ground.

use super::bev::BevFrame;
use crate::geo::{self, LatLon};
use crate::reconstruct::Pose;

/// `x_tile = scale · R(theta) · x_bev + t` in pixels (y down), `R(θ) = [[cos, −sin], [sin, cos]]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Similarity2 {
    pub theta: f64,
    pub scale: f64,
    pub t: [f64; 2],
}

impl Similarity2 {
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let v = self.rotate(p);
        [self.scale * v[0] + self.t[0], self.scale * v[1] + self.t[1]]
    }

    pub fn rotate(&self, v: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [c * v[0] - s * v[1], s * v[0] + c * v[1]]
    }
}

/// A georeferenced north-up image: centre, metres per pixel, size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TileGeo {
    pub center: LatLon,
    pub meters_per_pixel: f64,
    pub width: u32,
    pub height: u32,
}

impl TileGeo {
    /// East/north metres from the tile centre of a tile pixel position.
    pub fn east_north(&self, px: [f64; 2]) -> (f64, f64) {
        (
            (px[0] - f64::from(self.width) / 2.0) * self.meters_per_pixel,
            (f64::from(self.height) / 2.0 - px[1]) * self.meters_per_pixel,
        )
    }
}

/// A frame's absolute position and heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AbsolutePose {
    pub position: LatLon,
    pub heading_deg: f64,
    /// Height above the ground plane in metres.
    pub altitude_m: f64,
}

/// Where a camera (camera-to-world pose in the reconstruction) is on the earth, given the BEV it
/// was drawn in and that BEV's alignment to a tile.
pub fn locate(
    camera_to_world: &Pose,
    bev: &BevFrame,
    align: &Similarity2,
    tile: &TileGeo,
) -> AbsolutePose {
    let ([x, y], h) = bev.to_px(&camera_to_world.t);
    let (e, n) = tile.east_north(align.apply([x, y]));
    let f = camera_to_world.r.column(2);
    let [dx, dy] = align.rotate([f.dot(&bev.east), -f.dot(&bev.north)]);
    AbsolutePose {
        position: geo::from_east_north(tile.center, e, n),
        heading_deg: geo::heading_deg(dx, -dy),
        altitude_m: h / bev.cell * align.scale * tile.meters_per_pixel,
    }
}
