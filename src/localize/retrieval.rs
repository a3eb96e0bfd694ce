//! Stage 3 in the localizer: every tile's retrieval similarity to the first BEV under each
//! altitude hypothesis (GeM descriptors, [`matcher::descriptor`]), and the scale each implies.

use super::*;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// The first BEV's retrieval descriptors at a tile's side in BEV pixels (one per altitude
/// hypothesis), for [`crate::par::jobs`]: a job is that side.
#[derive(Serialize, Deserialize)]
pub(crate) struct Queries<'a> {
    raster: Cow<'a, Raster>,
    centre: [f64; 2],
}

impl crate::par::Jobs for Queries<'_> {
    const STAGE: &'static str = "queries";
    type Job = f64;
    type Out = Vec<Vec<f32>>;
    fn run(&self, &side: &f64) -> Vec<Vec<f32>> {
        matcher::query_descriptors(&self.raster, self.centre, side)
    }
}

/// Retrieval under each altitude hypothesis (metres per local unit = altitude / height).
pub(super) struct Retrieved {
    /// Per hypothesis: metres per local unit.
    pub scales: Vec<f64>,
    /// Per tile and hypothesis: the similarity and the scale it implies.
    pub per_altitude: Vec<Vec<(f32, f64)>>,
    /// Per tile: the best over every hypothesis (its similarity the engine's, when it ranks).
    pub best: Vec<(f32, f64)>,
}

/// Retrieval of every tile by the first BEV's descriptors under each altitude hypothesis
/// (`o.altitudes_m`); an engine's `evidence`, when given, ranks instead.
pub(super) fn retrieve(
    gw: &Groundwork,
    tiles: &[GalleryTile],
    descriptors: &[Vec<f32>],
    o: &LocalizeOptions,
    evidence: Option<&Evidence>,
) -> Result<Retrieved, LocalizeError> {
    let (first, h, cell) = (&gw.bev, gw.height, gw.cell);
    let side = first.frame.width;
    let raster = raster_of(first);
    let centre = [f64::from(side) / 2.0; 2];
    let tile_m = tiles[0].geo.meters_per_pixel * f64::from(tiles[0].geo.width);
    let ms: Vec<f64> = o.altitudes_m.iter().map(|a| a / h).collect();
    let sides: Vec<f64> = ms.iter().map(|m| tile_m / (cell * m)).collect();
    let work = Queries {
        raster: Cow::Borrowed(&raster),
        centre,
    };
    let queries: Vec<(f64, Vec<Vec<f32>>)> = ms
        .into_iter()
        .zip(crate::par::jobs(&work, &sides))
        .collect();
    // Per tile and altitude hypothesis: the similarity and the scale it implies.
    let per_altitude: Vec<Vec<(f32, f64)>> = crate::par::map(descriptors.len(), |i| {
        queries
            .iter()
            .map(|(m, q)| {
                let (s, idx) = matcher::descriptor::best_match(q, &descriptors[i]);
                (
                    s,
                    m / matcher::descriptor::SCALES[idx / matcher::descriptor::ROTATIONS],
                )
            })
            .collect()
    });
    // Per tile: the best over every hypothesis.
    let mut best: Vec<(f32, f64)> = per_altitude
        .iter()
        .map(|v| {
            v.iter()
                .copied()
                .fold((-1.0, 0.0), |b, x| if x.0 > b.0 { x } else { b })
        })
        .collect();
    if let Some(ev) = evidence {
        if ev.retrieval.len() != tiles.len() {
            return Err(LocalizeError::Gallery(format!(
                "engine evidence: {} retrieval similarities for {} tiles",
                ev.retrieval.len(),
                tiles.len()
            )));
        }
        // The engine's similarity ranks; the BEV's retrieval still suggests the scale.
        for (b, &s) in best.iter_mut().zip(&ev.retrieval) {
            b.0 = s;
        }
    }
    Ok(Retrieved {
        scales: queries.iter().map(|q| q.0).collect(),
        per_altitude,
        best,
    })
}
