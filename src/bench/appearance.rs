//! `uavloc bench --suite appearance`: the appearance gap between the satellite gallery and the
//! UAV clip (issue 18), on the standard suite's machinery. 24 scenes, seeds 1–24: seeds 1–12 tune,
//! 13–24 test; the two splits follow one design of 12 rows (trajectory, town, shadows, season,
//! coarse satellite), each seed drawing its own suns, roof tint, resolution, orbit and town.
//! Every wrong answer is classified by its offset along the town's street grid ([`grid_offset`]).

use super::{Prepared, SITES, SceneRow};
use crate::synth::{Season, Shadows, SynthConfig, Town, Trajectory};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use serde::Serialize;

/// The tuning split's seeds; the test split's are [`TEST`].
pub const TUNING: std::ops::RangeInclusive<u64> = 1..=12;
pub const TEST: std::ops::RangeInclusive<u64> = 13..=24;

/// A split of the suite.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Tuning,
    Test,
}

impl Split {
    pub fn of(seed: u64) -> Split {
        if TUNING.contains(&seed) {
            Split::Tuning
        } else {
            Split::Test
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Split::Tuning => "tuning",
            Split::Test => "test",
        }
    }
}

/// One row of the design both splits follow.
struct Design {
    trajectory: Trajectory,
    town: Town,
    shadows: Shadows,
    season: Season,
    coarse: bool,
}

const fn d(trajectory: Trajectory, town: Town, shadows: Shadows, season: Season) -> Design {
    Design {
        trajectory,
        town,
        shadows,
        season,
        coarse: false,
    }
}

const fn coarse(d: Design) -> Design {
    Design { coarse: true, ..d }
}

/// Per split: 9 orbits and 3 flyovers; 8 grid towns and 4 suburbs; both sides shadowed in 4
/// scenes (under suns 90–180° apart), the UAV or the satellite without cast shadows in 4 each;
/// vegetation greener in 5, browner in 4; a coarse satellite in 6. Every scene's roofs are
/// tinted in the gallery.
const DESIGN: [Design; 12] = {
    use {Season::*, Shadows::*, Town::*, Trajectory::*};
    [
        d(Orbit, Grid, Both, Greener),
        coarse(d(Orbit, Grid, NoUav, Browner)),
        coarse(d(Orbit, Suburb, NoSatellite, Same)),
        d(Flyover, Grid, NoSatellite, Greener),
        coarse(d(Orbit, Grid, Both, Browner)),
        d(Orbit, Suburb, NoUav, Greener),
        d(Orbit, Grid, NoSatellite, Same),
        coarse(d(Flyover, Grid, Both, Browner)),
        coarse(d(Orbit, Suburb, NoUav, Browner)),
        coarse(d(Orbit, Grid, NoSatellite, Same)),
        d(Orbit, Grid, Both, Greener),
        d(Flyover, Suburb, NoUav, Greener),
    ]
};

/// The suite's 24 scene configs, seeds 1–24.
pub fn appearance_suite() -> Vec<SynthConfig> {
    TUNING.chain(TEST).map(config).collect()
}

/// The scene of `seed` (1–24): its design row is (seed − 1) mod 12; the satellite's sun
/// 90–180° in azimuth from the UAV's (either way) at 20–45° elevation, roofs turned 20–60° in hue
/// (either way), a coarse satellite at 0.3–0.6 m per pixel (tiles of the same 128 m), orbits of
/// 140–120 → 120–100 m radius, altitudes 200–180 → 150–130 m. The draws are the same whatever
/// the design row, so each depends on the seed alone.
pub fn config(seed: u64) -> SynthConfig {
    let row = &DESIGN[((seed.max(1) - 1) % 12) as usize];
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xa99e_a4a7);
    let mut signed = |lo: f64, hi: f64| {
        let v = rng.random_range(lo..=hi);
        if rng.random_bool(0.5) { v } else { -v }
    };
    let (gap, hue) = (signed(90.0, 180.0), signed(20.0, 60.0));
    let elevation = rng.random_range(20.0..=45.0);
    let mpp: f64 = rng.random_range(0.3..=0.6);
    let radius = [
        rng.random_range(120.0..=140.0),
        rng.random_range(100.0..=120.0),
    ];
    let alts = (
        rng.random_range(180.0..=200.0),
        rng.random_range(130.0..=150.0),
    );
    let (lat, lon) = SITES[seed as usize % SITES.len()];
    let base = SynthConfig::default();
    let (tile_mpp, tile_px) = if row.coarse {
        (
            mpp,
            (f64::from(base.tile_px) * base.tile_mpp / mpp).round() as u32,
        )
    } else {
        (base.tile_mpp, base.tile_px)
    };
    SynthConfig {
        seed,
        trajectory: row.trajectory,
        lat,
        lon,
        alt_start_m: alts.0,
        alt_end_m: alts.1,
        tile_mpp,
        tile_px,
        town: row.town,
        sun_gap_deg: Some(gap),
        sat_sun_elevation_deg: Some(elevation),
        shadows: row.shadows,
        season: row.season,
        roof_hue_deg: hue,
        orbit_radius_m: Some(radius),
        ..base
    }
}

/// A town's street grid: the rotation of its first axis from east (anticlockwise) and its period
/// along each axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StreetGrid {
    pub angle_deg: f64,
    pub pitch_m: [f64; 2],
}

/// The street grid a generated scene's synth.json records.
pub fn grid_of(p: &Prepared) -> Option<StreetGrid> {
    let text = std::fs::read_to_string(p.dir.join("synth.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let w = &v["world"];
    Some(StreetGrid {
        angle_deg: w["grid_angle_deg"].as_f64()?,
        pitch_m: [
            w["block_pitch_m"][0].as_f64()?,
            w["block_pitch_m"][1].as_f64()?,
        ],
    })
}

/// An answer within this distance (m) of the truth is right (the MSR@10 m threshold), and one
/// that comes this close when moved back by a whole number of blocks is a grid period away.
pub const NEAR_M: f64 = 10.0;

/// An answer's offset from the truth along the town's grid axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GridOffset {
    /// East and north (m).
    pub offset_m: [f64; 2],
    /// Along the grid's two axes, in blocks (offset over pitch).
    pub blocks: [f64; 2],
    /// The nearest whole numbers of blocks.
    pub whole: [i64; 2],
    /// The distance (m) left after moving the answer back by `whole` blocks.
    pub residual_m: f64,
    /// `whole` is not (0, 0) and `residual_m` ≤ [`NEAR_M`]: moved back by a nonzero whole number
    /// of blocks along the grid's axes, the answer would be right.
    pub period_away: bool,
}

/// Classifies an offset (east, north; m) against the grid `g`.
pub fn grid_offset(offset_m: [f64; 2], g: &StreetGrid) -> GridOffset {
    let (s, c) = g.angle_deg.to_radians().sin_cos();
    let along = [
        offset_m[0] * c + offset_m[1] * s,
        -offset_m[0] * s + offset_m[1] * c,
    ];
    let blocks = [along[0] / g.pitch_m[0], along[1] / g.pitch_m[1]];
    let whole = blocks.map(|b| b.round() as i64);
    let residual_m = (along[0] - whole[0] as f64 * g.pitch_m[0])
        .hypot(along[1] - whole[1] as f64 * g.pitch_m[1]);
    GridOffset {
        offset_m,
        blocks,
        whole,
        residual_m,
        period_away: whole != [0, 0] && residual_m <= NEAR_M,
    }
}

/// A scene's answer as the split summary sees it.
#[derive(Debug, Clone, Serialize)]
pub struct Answer {
    pub scene: String,
    pub right: bool,
    pub gpe_median_m: Option<f64>,
    pub confidence: Option<f64>,
    /// For a wrong answer with localized frames and a known grid.
    pub grid: Option<GridOffset>,
}

/// Right when the scene's median position error is within [`NEAR_M`].
pub fn answer(row: &SceneRow, grid: Option<&StreetGrid>) -> Answer {
    let med = row
        .score
        .as_ref()
        .and_then(crate::metrics::SceneScore::median_gpe_m);
    let right = med.is_some_and(|m| m <= NEAR_M);
    Answer {
        scene: row.scene.clone(),
        right,
        gpe_median_m: med,
        confidence: row.confidence,
        grid: if right {
            None
        } else {
            row.offset_m.zip(grid).map(|(o, g)| grid_offset(o, g))
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_suite_has_24_scenes_in_two_matched_splits_of_mostly_orbits() {
        let cfgs = appearance_suite();
        assert_eq!(cfgs.len(), 24);
        let seeds: Vec<u64> = cfgs.iter().map(|c| c.seed).collect();
        assert_eq!(seeds, (1..=24).collect::<Vec<_>>());
        let split = |s: Split| cfgs.iter().filter(move |c| Split::of(c.seed) == s);
        assert!(split(Split::Tuning).all(|c| c.seed <= 12));
        assert_eq!(split(Split::Test).count(), 12);
        for s in [Split::Tuning, Split::Test] {
            let orbits = split(s)
                .filter(|c| c.trajectory == Trajectory::Orbit)
                .count();
            let grids = split(s).filter(|c| c.town == Town::Grid).count();
            let suburbs = split(s).filter(|c| c.town == Town::Suburb).count();
            let coarse = split(s).filter(|c| c.tile_mpp > 0.25).count();
            assert_eq!((orbits, grids, suburbs, coarse), (9, 8, 4, 6), "{s:?}");
        }
        for c in &cfgs {
            let gap = c.sun_gap_deg.unwrap().abs();
            assert!((90.0..=180.0).contains(&gap), "seed {}: gap {gap}", c.seed);
            let e = c.sat_sun_elevation_deg.unwrap();
            assert!((20.0..=45.0).contains(&e), "seed {}: elevation {e}", c.seed);
            assert!((20.0..=60.0).contains(&c.roof_hue_deg.abs()));
            let [r0, r1] = c.orbit_radius_m.unwrap();
            assert!((100.0..=140.0).contains(&r0) && (100.0..=140.0).contains(&r1));
            assert!(c.tile_mpp == 0.25 || (0.3..=0.6).contains(&c.tile_mpp));
            // The coarse tiles cover the same 128 m as the standard ones.
            assert!((f64::from(c.tile_px) * c.tile_mpp - 128.0).abs() < 0.4);
        }
        assert_eq!(config(13), config(13));
        assert_ne!(config(1).sun_gap_deg, config(13).sun_gap_deg);
    }

    fn grid() -> StreetGrid {
        StreetGrid {
            angle_deg: 30.0,
            pitch_m: [80.0, 70.0],
        }
    }

    /// East/north metres of `a` blocks along the first axis and `b` along the second, plus `extra`.
    fn offset(a: f64, b: f64, extra: [f64; 2]) -> [f64; 2] {
        let (s, c) = 30f64.to_radians().sin_cos();
        let (u, v) = (a * 80.0, b * 70.0);
        [u * c - v * s + extra[0], u * s + v * c + extra[1]]
    }

    #[test]
    fn an_offset_of_whole_blocks_along_the_grid_is_a_period_away() {
        let g = grid_offset(offset(2.0, -1.0, [3.0, -2.0]), &grid());
        assert_eq!(g.whole, [2, -1]);
        assert!((g.residual_m - 13f64.sqrt()).abs() < 1e-9);
        assert!(g.period_away);
        let one = grid_offset(offset(0.0, 1.0, [0.0; 2]), &grid());
        assert!(one.period_away && one.whole == [0, 1] && one.residual_m < 1e-9);
        assert!((one.blocks[1] - 1.0).abs() < 1e-12 && one.blocks[0].abs() < 1e-12);
    }

    #[test]
    fn near_the_truth_half_a_block_or_off_the_grid_axes_is_not() {
        // Within 10 m of the truth: a right answer, no whole block.
        let near = grid_offset(offset(0.0, 0.0, [6.0, -5.0]), &grid());
        assert_eq!(near.whole, [0, 0]);
        assert!(!near.period_away);
        // Half a block along one axis.
        assert!(!grid_offset(offset(1.5, 0.0, [0.0; 2]), &grid()).period_away);
        // One block plus 12 m: past the 10 m of "near".
        let far = grid_offset(offset(1.0, 0.0, [12.0, 0.0]), &grid());
        assert_eq!(far.whole, [1, 0]);
        assert!(!far.period_away);
        // 80 m due east is one first-axis pitch, but the axes are turned 30°: 0.87, −0.57 blocks.
        let east = grid_offset([80.0, 0.0], &grid());
        assert_eq!(east.whole, [1, -1]);
        assert!(!east.period_away);
    }
}
