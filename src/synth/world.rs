//! A deterministic procedural town: a height field (surface model) and an albedo (orthophoto)
//! on a square grid, x east, y north, z up, metres, centred on the origin.
//!
//! Every cell is a pure function of its position and the seed: a road grid rotated off the axes,
//! blocks of buildings (rectangles, L-shapes, courtyards, 4–60 m, textured roofs with clutter),
//! parking lots with cars, parks with trees, fields and a river. Two other town styles
//! ([`Town`], drawn in [`towns`]) share its streets: a regular grid of near-identical blocks and a
//! suburb of low houses with gardens along curving streets.

mod towns;

use super::noise::{fbm, hash};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;

/// What a cell is made of (drives textures and facade rendering).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Material {
    Grass,
    Field,
    Water,
    Road,
    Sidewalk,
    Parking,
    Plaza,
    Roof,
    Clutter,
    Car,
    Tree,
    /// A sloped house roof (its steps are drawn in the roof's colour, not as a wall).
    PitchedRoof,
}

/// The style of a town.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(not(target_arch = "wasm32"), derive(clap::ValueEnum))]
pub enum Town {
    /// Irregular blocks of mixed buildings, parking, parks, plazas and fields, and a river.
    #[default]
    Standard,
    /// A regular street grid of near-identical blocks (one template of flat-roofed buildings;
    /// a small roof tint, trees and rooftop units differ), a few parks, fields at the edge; no river.
    Grid,
    /// Low houses with pitched roofs, gardens, hedges, driveways and pools, along curving
    /// (warped-grid) streets; no river.
    Suburb,
}

/// The generated world.
pub struct World {
    pub seed: u64,
    /// Cells per side.
    pub n: usize,
    /// Cell size in metres.
    pub cell_m: f64,
    /// Height of each cell's top (m), row-major from the north-west corner.
    pub height: Vec<f32>,
    pub albedo: Vec<[u8; 3]>,
    pub material: Vec<Material>,
    /// Building index + 1 of building cells (roof and clutter), 0 elsewhere.
    pub building: Vec<u32>,
    /// Wall colour of each building.
    pub walls: Vec<[u8; 3]>,
    /// The road grid's rotation (rad): building walls run along it.
    pub angle: f64,
    /// The street grid's period (m) along its two axes, (cos, sin)·angle and its normal (in the
    /// suburb, the period of the grid before its streets are warped).
    pub pitch_m: (f64, f64),
    pub town: Town,
    /// Centre (x, y) and height above its ground of every building.
    pub building_tops: Vec<(f64, f64, f64)>,
    /// The ground under the cells' tops.
    pub terrain: Terrain,
}

/// The ground the world stands on.
#[derive(Debug, Clone, PartialEq)]
pub enum Terrain {
    Flat,
    /// A hill and a valley ([`World::with_relief`]).
    Relief(Relief),
    /// A height per cell, as the cells are laid out ([`World::on_terrain`]).
    Cells(Vec<f32>),
}

/// A smooth terrain: a Gaussian hill and a Gaussian valley of `height_m / 2` each, `SPACING_M`
/// apart about the world's centre along a seeded direction, their width `SIGMA_M`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relief {
    pub height_m: f64,
    /// The hill's direction from the centre (rad); the valley is opposite.
    pub angle: f64,
}

impl Relief {
    const SPACING_M: f64 = 320.0;
    const SIGMA_M: f64 = 130.0;

    /// The terrain's height at (x, y).
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let (c, s) = (self.angle.cos(), self.angle.sin());
        let d = Relief::SPACING_M / 2.0;
        let bump = |cx: f64, cy: f64| {
            let r2 = (x - cx).powi(2) + (y - cy).powi(2);
            (-r2 / (2.0 * Relief::SIGMA_M * Relief::SIGMA_M)).exp()
        };
        self.height_m / 2.0 * (bump(d * c, d * s) - bump(-d * c, -d * s))
    }
}

/// The layout drawn once from the seed.
struct Layout {
    town: Town,
    angle: f64,
    spacing: (f64, f64),
    offset: (f64, f64),
    road_w: f64,
    river_angle: f64,
    river_offset: f64,
    river_w: f64,
    river_wave: (f64, f64),
}

struct Cell {
    h: f64,
    mat: Material,
    rgb: [f64; 3],
    building: u32,
}

impl World {
    /// Generates a `size_m` square standard town at `cell_m` metres per cell.
    pub fn generate(seed: u64, size_m: f64, cell_m: f64) -> World {
        World::generate_town(seed, size_m, cell_m, Town::Standard)
    }

    /// Generates a `size_m` square town of style `town` at `cell_m` metres per cell.
    pub fn generate_town(seed: u64, size_m: f64, cell_m: f64, town: Town) -> World {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let lay = Layout {
            town,
            angle: rng.random_range(12.0f64..38.0).to_radians(),
            spacing: (rng.random_range(72.0..105.0), rng.random_range(64.0..95.0)),
            offset: (rng.random_range(0.0..60.0), rng.random_range(0.0..60.0)),
            // The suburb's streets are narrower (the draw is the same, so the layout is too).
            road_w: rng.random_range(8.0..12.0) * if town == Town::Suburb { 0.7 } else { 1.0 },
            river_angle: rng.random_range(-30.0f64..30.0).to_radians(),
            river_offset: rng.random_range(0.28..0.42)
                * size_m
                * if rng.random_bool(0.5) { 1.0 } else { -1.0 },
            river_w: rng.random_range(14.0..26.0),
            river_wave: (rng.random_range(8.0..25.0), rng.random_range(90.0..180.0)),
        };
        let n = (size_m / cell_m).round() as usize;
        let half = n as f64 * cell_m / 2.0;
        let mut w = World {
            seed,
            n,
            cell_m,
            height: vec![0.0; n * n],
            albedo: vec![[0; 3]; n * n],
            material: vec![Material::Grass; n * n],
            building: vec![0; n * n],
            walls: Vec::new(),
            angle: lay.angle,
            pitch_m: lay.spacing,
            town,
            building_tops: Vec::new(),
            terrain: Terrain::Flat,
        };
        let mut ids = std::collections::HashMap::new();
        for j in 0..n {
            let y = half - (j as f64 + 0.5) * cell_m;
            for i in 0..n {
                let x = (i as f64 + 0.5) * cell_m - half;
                let c = sample(seed, &lay, x, y, size_m);
                let k = j * n + i;
                w.height[k] = c.h as f32;
                w.material[k] = c.mat;
                w.albedo[k] = c.rgb.map(|v| v.clamp(0.0, 255.0) as u8);
                if c.building != 0 {
                    let next = ids.len() as u32 + 1;
                    let id = *ids.entry(c.building).or_insert(next);
                    w.building[k] = id;
                }
            }
        }
        let mut tops = vec![(0.0f64, 0.0f64, 0.0f64, 0usize); ids.len()];
        for k in 0..n * n {
            let b = w.building[k];
            if b > 0 && matches!(w.material[k], Material::Roof | Material::PitchedRoof) {
                let t = &mut tops[b as usize - 1];
                t.0 += (k % n) as f64;
                t.1 += (k / n) as f64;
                t.2 = t.2.max(f64::from(w.height[k]));
                t.3 += 1;
            }
        }
        let mut by_id: Vec<(u32, u32)> = ids.into_iter().map(|(key, id)| (id, key)).collect();
        by_id.sort_unstable();
        w.walls = by_id
            .iter()
            .map(|&(_, key)| {
                let base = 120.0 + 90.0 * hash(seed ^ 0x3a11, key as i64, 1);
                let tint = hash(seed ^ 0x3a12, key as i64, 2);
                [base + 25.0 * tint, base, base - 30.0 * tint].map(|v| v.clamp(0.0, 255.0) as u8)
            })
            .collect();
        w.building_tops = tops
            .into_iter()
            .filter(|t| t.3 > 0)
            .map(|(i, j, h, c)| {
                let (i, j) = (i / c as f64, j / c as f64);
                ((i + 0.5) * cell_m - half, half - (j + 0.5) * cell_m, h)
            })
            .collect();
        w
    }

    /// A flat world of `n`×`n` cells painted with `albedo` (row-major from the north-west): no
    /// buildings, every cell `Plaza` (no vegetation for a season to change), no street grid
    /// (angle 0, pitch 0), style `Standard`.
    pub fn textured(seed: u64, n: usize, cell_m: f64, albedo: Vec<[u8; 3]>) -> World {
        debug_assert_eq!(n * n, albedo.len(), "a textured world's albedo is n×n");
        World {
            seed,
            n,
            cell_m,
            height: vec![0.0; n * n],
            albedo,
            material: vec![Material::Plaza; n * n],
            building: vec![0; n * n],
            walls: Vec::new(),
            angle: 0.0,
            pitch_m: (0.0, 0.0),
            town: Town::Standard,
            building_tops: Vec::new(),
            terrain: Terrain::Flat,
        }
    }

    /// The world set on a terrain of `height_m` relief (a hill and a valley, seeded direction):
    /// every cell raised by the terrain beneath it.
    pub fn with_relief(mut self, height_m: f64) -> World {
        if height_m <= 0.0 {
            return self;
        }
        let relief = Relief {
            height_m,
            angle: std::f64::consts::TAU * hash(self.seed ^ 0x7e22, 1, 0),
        };
        let (n, half) = (self.n, self.size_m() / 2.0);
        for j in 0..n {
            let y = half - (j as f64 + 0.5) * self.cell_m;
            for i in 0..n {
                let x = (i as f64 + 0.5) * self.cell_m - half;
                self.height[j * n + i] += relief.height(x, y) as f32;
            }
        }
        self.terrain = Terrain::Relief(relief);
        self
    }

    /// Raises the cells of `tops` (a height per cell, m) at `min_m` or more into one building:
    /// roofs of their photo's colour, walls of one grey.
    pub fn raise_buildings(&mut self, tops: &[f32], min_m: f32) {
        let mut any = false;
        for (k, &t) in tops.iter().enumerate() {
            if t >= min_m {
                self.height[k] += t;
                self.material[k] = Material::Roof;
                self.building[k] = 1;
                any = true;
            }
        }
        if any {
            self.walls = vec![[160, 152, 140]];
        }
    }

    /// The world set on a ground of a height per cell (m, as the cells are laid out): every
    /// cell raised by the ground beneath it.
    pub fn on_terrain(mut self, ground: Vec<f32>) -> World {
        for (h, g) in self.height.iter_mut().zip(&ground) {
            *h += g;
        }
        self.terrain = Terrain::Cells(ground);
        self
    }

    /// The ground's height (the terrain without buildings) at (x, y).
    pub fn ground(&self, x: f64, y: f64) -> f64 {
        match &self.terrain {
            Terrain::Flat => 0.0,
            Terrain::Relief(r) => r.height(x, y),
            Terrain::Cells(g) => self.cell_at(x, y).map_or(0.0, |k| f64::from(g[k])),
        }
    }

    /// Side length in metres.
    pub fn size_m(&self) -> f64 {
        self.n as f64 * self.cell_m
    }

    /// The albedo of the farmland that continues the ground outside the world, at (x, y).
    pub fn farmland(&self, x: f64, y: f64) -> [f64; 3] {
        let f = fbm(self.seed ^ 0xfa, x / 40.0, y / 40.0, 3);
        let stripe = ((x * 0.7 + y * 0.3) / 1.5).sin() * 6.0;
        [
            120.0 + 30.0 * f + stripe,
            128.0 + 25.0 * f + stripe,
            70.0 + 10.0 * f,
        ]
    }

    /// The cell holding world point (x, y), if inside.
    pub fn cell_at(&self, x: f64, y: f64) -> Option<usize> {
        let half = self.size_m() / 2.0;
        let i = ((x + half) / self.cell_m).floor();
        let j = ((half - y) / self.cell_m).floor();
        let n = self.n as f64;
        (i >= 0.0 && j >= 0.0 && i < n && j < n).then(|| j as usize * self.n + i as usize)
    }
}

/// Everything at one point of the world.
fn sample(seed: u64, l: &Layout, x: f64, y: f64, size: f64) -> Cell {
    let (ca, sa) = (l.angle.cos(), l.angle.sin());
    let (u, v) = towns::warp(seed, l.town, x * ca + y * sa, -x * sa + y * ca);
    let (su, sv) = l.spacing;
    let (pu, pv) = (u + l.offset.0 + 10.0 * size, v + l.offset.1 + 10.0 * size);
    let (bu, bv) = ((pu / su).floor() as i64, (pv / sv).floor() as i64);
    let (ru, rv) = (pu - bu as f64 * su, pv - bv as f64 * sv);
    let n1 = fbm(seed, x * 0.35, y * 0.35, 3);
    let n2 = fbm(seed ^ 0x77, x * 2.0, y * 2.0, 2);

    // The river, crossing the map; roads cross it on bridges.
    let (cr, sr) = (l.river_angle.cos(), l.river_angle.sin());
    let along = x * cr + y * sr;
    let across =
        -x * sr + y * cr - l.river_offset - l.river_wave.0 * (along / l.river_wave.1).sin();
    let road_du = ru.min(su - ru);
    let road_dv = rv.min(sv - rv);
    let hw = l.road_w / 2.0;
    let on_road = road_du < hw || road_dv < hw;
    let river = l.town == Town::Standard;
    if river && across.abs() < l.river_w / 2.0 && !on_road {
        let ripple = 8.0 * (x * 1.7 + y * 0.9).sin() * n2;
        return Cell {
            h: -0.5,
            mat: Material::Water,
            rgb: [38.0 + ripple, 68.0 + ripple, 96.0 + ripple + 10.0 * n1],
            building: 0,
        };
    }
    if river && across.abs() < l.river_w / 2.0 + 3.0 && !on_road {
        return Cell {
            h: 0.0,
            mat: Material::Sidewalk,
            rgb: grey(150.0 + 20.0 * n2),
            building: 0,
        };
    }
    if on_road {
        // Dashed centre line along each road, solid edge lines.
        let (d, t) = if road_du < hw {
            (road_du, rv)
        } else {
            (road_dv, ru)
        };
        let centre = d < 0.15 && (t / 3.0).floor() as i64 % 2 == 0;
        let edge = (d - (hw - 0.6)).abs() < 0.12;
        let base = 78.0 + 10.0 * n1 + 6.0 * n2;
        let rgb = if centre || edge {
            grey(215.0)
        } else {
            grey(base)
        };
        return Cell {
            h: 0.0,
            mat: Material::Road,
            rgb,
            building: 0,
        };
    }
    if road_du < hw + 2.5 || road_dv < hw + 2.5 {
        let tile = if ((x / 1.0).floor() + (y / 1.0).floor()) as i64 % 2 == 0 {
            6.0
        } else {
            0.0
        };
        return Cell {
            h: 0.12,
            mat: Material::Sidewalk,
            rgb: grey(160.0 + tile + 12.0 * n2),
            building: 0,
        };
    }
    // Inside a block: (a, b) from its inner corner; the block's kind comes from its hash.
    let m = hw + 2.5;
    let (a, b) = (ru - m, rv - m);
    let (bw, bh) = (su - 2.0 * m, sv - 2.0 * m);
    let r = hash(seed, bu, bv);
    let dist = (x * x + y * y).sqrt() / (size / 2.0);
    let key = (bu * 7919 + bv * 104_729) as u32;
    if dist > 0.85 && r < 0.5 {
        return field(seed, key, x, y, n1);
    }
    let block = towns::Block {
        key,
        r,
        a,
        b,
        bw,
        bh,
    };
    match l.town {
        Town::Standard => {}
        Town::Grid => return towns::grid_block(seed, &block, x, y, n1, n2),
        Town::Suburb => return towns::suburb_block(seed, &block, x, y, n1, n2),
    }
    let centre = 1.0 - ((x * x + y * y).sqrt() / 350.0).min(1.0);
    match r {
        r if r < 0.58 => buildings(seed, key, a, b, bw, bh, centre, n1, n2)
            .unwrap_or_else(|| ground(seed, x, y, n1, n2, true)),
        r if r < 0.7 => parking(seed, key, a, b, bw, bh, n1),
        r if r < 0.84 => park(seed, x, y, n1, n2),
        r if r < 0.92 => plaza(seed, x, y, n2),
        _ => field(seed, key, x, y, n1),
    }
}

fn grey(v: f64) -> [f64; 3] {
    [v, v, v]
}

fn ground(seed: u64, x: f64, y: f64, n1: f64, n2: f64, trees: bool) -> Cell {
    if trees && let Some(t) = tree(seed, x, y, 14.0, 0.35) {
        return t;
    }
    Cell {
        h: 0.0,
        mat: Material::Grass,
        rgb: [
            72.0 + 25.0 * n1,
            112.0 + 25.0 * n1 + 10.0 * n2,
            52.0 + 12.0 * n2,
        ],
        building: 0,
    }
}

/// A tree on a jittered grid of `spacing` metres, present with probability `p`.
fn tree(seed: u64, x: f64, y: f64, spacing: f64, p: f64) -> Option<Cell> {
    let (gi, gj) = ((x / spacing).floor() as i64, (y / spacing).floor() as i64);
    for dj in -1..=1 {
        for di in -1..=1 {
            let (ci, cj) = (gi + di, gj + dj);
            if hash(seed ^ 0x7ee, ci, cj) > p {
                continue;
            }
            let cx = (ci as f64 + 0.2 + 0.6 * hash(seed ^ 0x7e1, ci, cj)) * spacing;
            let cy = (cj as f64 + 0.2 + 0.6 * hash(seed ^ 0x7e2, ci, cj)) * spacing;
            let radius = 2.0 + 3.0 * hash(seed ^ 0x7e3, ci, cj);
            let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
            if d < radius {
                let h = 6.0 + 9.0 * hash(seed ^ 0x7e4, ci, cj);
                let dome = (1.0 - (d / radius).powi(2)).sqrt();
                let leaf = fbm(seed ^ 0x7e5, x * 1.3, y * 1.3, 2);
                let shade = 0.75 + 0.25 * dome + 0.2 * leaf;
                return Some(Cell {
                    h: h * (0.55 + 0.45 * dome),
                    mat: Material::Tree,
                    rgb: [38.0 * shade, 82.0 * shade, 36.0 * shade],
                    building: 0,
                });
            }
        }
    }
    None
}

fn park(seed: u64, x: f64, y: f64, n1: f64, n2: f64) -> Cell {
    tree(seed, x, y, 9.0, 0.7).unwrap_or_else(|| ground(seed, x, y, n1, n2, false))
}

fn plaza(seed: u64, x: f64, y: f64, n2: f64) -> Cell {
    if let Some(t) = tree(seed ^ 0x91, x, y, 16.0, 0.5) {
        return t;
    }
    let check = if ((x / 2.0).floor() + (y / 2.0).floor()) as i64 % 2 == 0 {
        10.0
    } else {
        -4.0
    };
    Cell {
        h: 0.05,
        mat: Material::Plaza,
        rgb: [176.0 + check + 8.0 * n2, 165.0 + check, 148.0 + check],
        building: 0,
    }
}

fn field(seed: u64, key: u32, x: f64, y: f64, n1: f64) -> Cell {
    let ang = hash(seed ^ 0xf1e, i64::from(key), 0) * std::f64::consts::PI;
    let t = x * ang.cos() + y * ang.sin();
    let stripe = ((t / 1.6).sin() * 0.5 + 0.5) * 18.0;
    let crop = hash(seed ^ 0xf1f, i64::from(key), 1);
    let base = if crop < 0.5 {
        [150.0, 135.0, 80.0]
    } else {
        [105.0, 135.0, 62.0]
    };
    Cell {
        h: 0.0,
        mat: Material::Field,
        rgb: [
            base[0] + stripe + 15.0 * n1,
            base[1] + stripe + 15.0 * n1,
            base[2] + stripe * 0.5,
        ],
        building: 0,
    }
}

#[allow(clippy::too_many_arguments)]
fn parking(seed: u64, key: u32, a: f64, b: f64, bw: f64, bh: f64, n1: f64) -> Cell {
    let k = i64::from(key);
    // Rows of 2.6 m stalls, 5.5 m deep, with 6 m aisles.
    let (stall_w, depth, aisle) = (2.6, 5.5, 6.0);
    let period = 2.0 * depth + aisle;
    let (ra, rb) = (a.rem_euclid(stall_w), b.rem_euclid(period));
    let (si, sj) = ((a / stall_w).floor() as i64, (b / period).floor() as i64);
    let in_stall = rb < 2.0 * depth && a > 1.0 && a < bw - 1.0 && b > 1.0 && b < bh - 1.0;
    let line = in_stall && ra < 0.12;
    if in_stall && !line {
        let side = i64::from(rb >= depth);
        let car = hash(seed ^ 0xca7, si * 31 + k, sj * 2 + side);
        let (ca, cb) = (ra - stall_w / 2.0, rb.rem_euclid(depth) - depth / 2.0);
        if car < 0.7 && ca.abs() < 0.92 && cb.abs() < 2.25 {
            let hue = hash(seed ^ 0xca8, si * 31 + k, sj * 2 + side);
            let body = match (hue * 6.0) as u32 {
                0 => [200.0, 200.0, 205.0],
                1 => [30.0, 30.0, 35.0],
                2 => [150.0, 30.0, 30.0],
                3 => [40.0, 60.0, 130.0],
                4 => [120.0, 120.0, 125.0],
                _ => [230.0, 230.0, 230.0],
            };
            let glass = cb.abs() < 1.0 && cb.abs() > 0.3;
            return Cell {
                h: 1.5,
                mat: Material::Car,
                rgb: if glass { grey(40.0) } else { body },
                building: 0,
            };
        }
    }
    let rgb = if line {
        grey(220.0)
    } else {
        grey(70.0 + 8.0 * n1)
    };
    Cell {
        h: 0.02,
        mat: Material::Parking,
        rgb,
        building: 0,
    }
}

/// Buildings on lots of a block: rectangles, L-shapes and courtyards; `centre` (0–1, 1 at the
/// town's centre) raises them.
#[allow(clippy::too_many_arguments)]
fn buildings(
    seed: u64,
    key: u32,
    a: f64,
    b: f64,
    bw: f64,
    bh: f64,
    centre: f64,
    n1: f64,
    n2: f64,
) -> Option<Cell> {
    let k = i64::from(key);
    let lots_a = 1 + (hash(seed ^ 0xb1, k, 0) * 2.99) as i64;
    let lots_b = 1 + (hash(seed ^ 0xb2, k, 0) * 1.99) as i64;
    let (lw, lh) = (bw / lots_a as f64, bh / lots_b as f64);
    let (li, lj) = ((a / lw).floor() as i64, (b / lh).floor() as i64);
    if li < 0 || lj < 0 || li >= lots_a || lj >= lots_b {
        return None;
    }
    let lot = k * 16 + li * 4 + lj;
    let h_r = |s: u64| hash(seed ^ s, lot, 7);
    let margin = 1.5 + 3.0 * h_r(0xb3);
    let (la, lb) = (a - li as f64 * lw - margin, b - lj as f64 * lh - margin);
    let (w, h) = (lw - 2.0 * margin, lh - 2.0 * margin);
    if la < 0.0 || lb < 0.0 || la > w || lb > h || w < 6.0 || h < 6.0 {
        return None;
    }
    let shape = h_r(0xb4);
    let inside = if shape < 0.5 {
        true
    } else if shape < 0.78 {
        // L: a corner cut away.
        let (cw, ch) = (w * (0.35 + 0.3 * h_r(0xb5)), h * (0.35 + 0.3 * h_r(0xb6)));
        !(la > w - cw && lb > h - ch)
    } else {
        // Courtyard: a ring of depth d.
        let d = (w.min(h) * 0.3).max(5.0);
        w < 2.0 * d + 4.0 || h < 2.0 * d + 4.0 || la < d || lb < d || la > w - d || lb > h - d
    };
    if !inside {
        return None;
    }
    let height = 4.0 + 56.0 * (h_r(0xb7).powf(2.0) * (0.35 + 0.65 * centre)).min(1.0);
    let height = ((height / 3.2).round() * 3.2).clamp(4.0, 60.0);
    let id = lot as u32 | 1;
    // Rooftop clutter: a jittered grid of small units, away from the edge.
    let edge = la.min(lb).min(w - la).min(h - lb);
    let (ga, gb) = ((la / 6.0).floor() as i64, (lb / 6.0).floor() as i64);
    let unit = hash(seed ^ 0xc1, lot * 97 + ga, gb);
    let (ua, ub) = (la - ga as f64 * 6.0 - 3.0, lb - gb as f64 * 6.0 - 3.0);
    let unit_size = 0.8 + 1.2 * hash(seed ^ 0xc2, lot * 97 + ga, gb);
    if edge > 2.0 && unit < 0.3 && ua.abs() < unit_size && ub.abs() < unit_size * 0.7 {
        let uh = 1.0 + 2.0 * hash(seed ^ 0xc3, lot * 97 + ga, gb);
        return Some(Cell {
            h: height + uh,
            mat: Material::Clutter,
            rgb: grey(185.0 + 20.0 * n2),
            building: id,
        });
    }
    let palette = [
        [150.0, 84.0, 64.0],
        [118.0, 118.0, 122.0],
        [72.0, 72.0, 78.0],
        [192.0, 186.0, 176.0],
        [92.0, 108.0, 94.0],
        [98.0, 112.0, 132.0],
    ];
    let base = palette[(h_r(0xb8) * 5.99) as usize];
    let ribbed = h_r(0xb9) < 0.4 && ((la / 0.8).floor() as i64) % 2 == 0;
    let parapet = edge < 0.5;
    let f = 1.0
        + 0.12 * n1
        + 0.06 * n2
        + if ribbed { 0.08 } else { 0.0 }
        + if parapet { 0.18 } else { 0.0 };
    Some(Cell {
        h: height + if parapet { 0.4 } else { 0.0 },
        mat: Material::Roof,
        rgb: base.map(|c| c * f),
        building: id,
    })
}
