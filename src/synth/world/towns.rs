//! The blocks of the two other town styles ([`Town::Grid`], [`Town::Suburb`]); the streets,
//! sidewalks and the fields at the edge are the standard town's.

use super::{Cell, Material, Town, buildings, grey, ground, park, tree};
use crate::synth::noise::{fbm, hash};

/// The block a point is in: its key and kind draw, the point's place from the block's inner
/// corner (m) and the block's inner size (m).
pub(super) struct Block {
    pub key: u32,
    pub r: f64,
    pub a: f64,
    pub b: f64,
    pub bw: f64,
    pub bh: f64,
}

/// The lot key every grid block's buildings are drawn from, so that all blocks are alike.
const TEMPLATE: u32 = 0x51ab;

/// Grid coordinates (u, v) with the suburb's curving streets: its grid is warped by smooth noise
/// (amplitude 20 m, features of a few hundred metres); the other towns' are returned as they are.
pub(super) fn warp(seed: u64, town: Town, u: f64, v: f64) -> (f64, f64) {
    if town != Town::Suburb {
        return (u, v);
    }
    let s = 1.0 / 220.0;
    (
        u + 20.0 * fbm(seed ^ 0x5b1, u * s, v * s, 2),
        v + 20.0 * fbm(seed ^ 0x5b2, u * s, v * s, 2),
    )
}

/// A block of the grid town: one in ten is a park; the others hold the town's one template of
/// flat-roofed buildings of 4–27 m (same lots, shapes, heights and rooftop units in every
/// block), with a per-block roof tint of ±4 % and their own trees between the buildings. (With
/// the standard town's central heights, up to 45 m, three of the eight grid scenes of the
/// tuning split had too little ground in view for the localizer's ground plane.)
pub(super) fn grid_block(seed: u64, bl: &Block, x: f64, y: f64, n1: f64, n2: f64) -> Cell {
    if bl.r < 0.1 {
        return park(seed, x, y, n1, n2);
    }
    let Some(mut c) = buildings(seed, TEMPLATE, bl.a, bl.b, bl.bw, bl.bh, 0.1, n1, n2) else {
        return ground(seed, x, y, n1, n2, true);
    };
    // Each block's buildings are buildings of their own.
    c.building = (c.building ^ bl.key.wrapping_mul(0x9E37_79B1)) | 1;
    if c.mat == Material::Roof {
        let tint = 1.0 + 0.08 * (hash(seed ^ 0x6a1, i64::from(bl.key), 0) - 0.5);
        c.rgb = c.rgb.map(|v| v * tint);
    }
    c
}

/// One suburban lot: its key, the point's place along the street (m from the lot's side) and
/// its depth from the street, and the lot's frontage and depth.
struct Lot {
    id: i64,
    along: f64,
    depth: f64,
    width: f64,
    length: f64,
}

impl Lot {
    fn h(&self, salt: u64) -> f64 {
        hash(salt, self.id, 3)
    }
}

/// A suburban block (one in eight a park): two rows of 15–23 m lots, each facing its street,
/// with a house set back from it, a driveway, a lawn with trees, hedges along its sides and
/// back, and sometimes a pool behind the house.
pub(super) fn suburb_block(seed: u64, bl: &Block, x: f64, y: f64, n1: f64, n2: f64) -> Cell {
    if bl.r < 0.12 {
        return park(seed, x, y, n1, n2);
    }
    let k = i64::from(bl.key);
    let lots = ((bl.bw / (15.0 + 8.0 * hash(seed ^ 0x5c1, k, 0))).round() as i64).max(1);
    let (width, length) = (bl.bw / lots as f64, bl.bh / 2.0);
    let li = ((bl.a / width).floor() as i64).clamp(0, lots - 1);
    let row = i64::from(bl.b >= length);
    let lot = Lot {
        id: k * 64 + li * 2 + row,
        along: bl.a - li as f64 * width,
        depth: if row == 0 { bl.b } else { bl.bh - bl.b },
        width,
        length,
    };
    house(seed, &lot, n2)
        .or_else(|| garden(seed, &lot, x, y, n2))
        .unwrap_or_else(|| ground(seed, x, y, n1, n2, false))
}

/// A house's footprint in its lot (m).
struct HousePlan {
    /// Along the street from the lot's corner.
    offset: f64,
    /// Back from the street.
    setback: f64,
    /// Frontage.
    w: f64,
    /// Depth.
    d: f64,
}

/// The house's footprint in its lot.
fn footprint(seed: u64, lot: &Lot) -> HousePlan {
    let w = (lot.width - 5.0).min(8.0 + 6.0 * lot.h(seed ^ 0x5d1));
    let d = (lot.length - 9.0).min(7.0 + 5.0 * lot.h(seed ^ 0x5d2));
    let setback = 3.5 + 3.0 * lot.h(seed ^ 0x5d3);
    let offset = (lot.width - w) * (0.3 + 0.4 * lot.h(seed ^ 0x5d4));
    HousePlan {
        offset,
        setback,
        w,
        d,
    }
}

/// A one- or two-storey house with a gable roof along its longer side (tiles in one of five
/// colours, the two slopes in two tones); its rim is at the eaves, so its walls are drawn as walls.
fn house(seed: u64, lot: &Lot, n2: f64) -> Option<Cell> {
    let HousePlan {
        offset,
        setback,
        w,
        d,
    } = footprint(seed, lot);
    let (pa, pd) = (lot.along - offset, lot.depth - setback);
    if w < 5.0 || d < 4.0 || pa < 0.0 || pd < 0.0 || pa > w || pd > d {
        return None;
    }
    let eave = if lot.h(seed ^ 0x5d5) < 0.6 { 3.0 } else { 5.8 };
    let (half, off) = if w >= d {
        (d / 2.0, pd - d / 2.0)
    } else {
        (w / 2.0, pa - w / 2.0)
    };
    let palette = [
        [165.0, 82.0, 60.0],
        [112.0, 62.0, 52.0],
        [82.0, 82.0, 90.0],
        [58.0, 64.0, 74.0],
        [146.0, 124.0, 102.0],
    ];
    let base = palette[(lot.h(seed ^ 0x5d6) * 4.99) as usize];
    let tone = (if off < 0.0 { 1.0 } else { 0.84 }) + 0.05 * n2;
    let rim = pa.min(w - pa).min(pd).min(d - pd) < 0.5;
    Some(Cell {
        h: eave + if rim { 0.0 } else { 0.6 * (half - off.abs()) },
        mat: if rim {
            Material::Roof
        } else {
            Material::PitchedRoof
        },
        rgb: base.map(|c| c * tone),
        building: (lot.id as u32).wrapping_mul(0x2545_F491) | 1,
    })
}

/// The garden around a house: driveway, hedges, a pool (three lots in ten) and trees.
fn garden(seed: u64, lot: &Lot, x: f64, y: f64, n2: f64) -> Option<Cell> {
    let HousePlan {
        offset,
        setback,
        w,
        d,
    } = footprint(seed, lot);
    let drive = if lot.h(seed ^ 0x5e1) < 0.5 {
        1.0
    } else {
        lot.width - 4.0
    };
    let flat = |mat, rgb| {
        Some(Cell {
            h: 0.03,
            mat,
            rgb,
            building: 0,
        })
    };
    if lot.along > drive && lot.along < drive + 3.0 && lot.depth < setback + d * 0.6 {
        return flat(Material::Plaza, grey(168.0 + 10.0 * n2));
    }
    if lot.along < 0.7 || lot.along > lot.width - 0.7 || lot.depth > lot.length - 0.7 {
        return Some(Cell {
            h: 1.4,
            mat: Material::Tree,
            rgb: [40.0, 80.0, 38.0].map(|c| c * (0.9 + 0.2 * n2)),
            building: 0,
        });
    }
    let (pa, pd) = (lot.along - offset, lot.depth - setback - d - 2.0);
    if lot.h(seed ^ 0x5e2) < 0.3 && pa > 0.0 && pa < w.min(8.0) && pd > 0.0 && pd < 4.0 {
        let rim = pa.min(w.min(8.0) - pa).min(pd).min(4.0 - pd) < 0.4;
        return if rim {
            flat(Material::Plaza, grey(212.0))
        } else {
            flat(Material::Water, [78.0, 168.0, 205.0])
        };
    }
    tree(seed ^ 0x5e3, x, y, 11.0, 0.3)
}
