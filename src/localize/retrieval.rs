//! Stage 3 in the localizer: every tile's retrieval similarity to the first BEV under each
//! altitude hypothesis (GeM descriptors, [`matcher::descriptor`]), and the scale each implies.

use super::*;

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
    let queries: Vec<(f64, Vec<Vec<f32>>)> = crate::par::map(o.altitudes_m.len(), |k| {
        let m = o.altitudes_m[k] / h;
        (
            m,
            matcher::query_descriptors(&raster, centre, tile_m / (cell * m)),
        )
    });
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
