//! The gallery's mosaic as a court ([`mosaic`] renders the places): every aligned candidate's
//! placement and alternatives duel over the whole BEV, the winner's grid periods are tried, and
//! a winner elsewhere overrules the confirmed answer.

use super::*;
use std::borrow::Cow;

/// Other local maxima of a tile's correlation surface that the mosaic weighs against its best.
pub(super) const ALTERNATIVES: usize = 4;

/// The confirmed answer `c`, or the place the mosaic prefers when it is elsewhere ([`arbitrate`]):
/// that candidate's placement, unconfirmed (confidence 0, with a warning naming both places).
pub(super) fn overrule(
    c: confirm::Confirmed,
    cands: &mut [(Candidate, BevFrame)],
    m: &mosaic::Mosaic,
    points: &[Point],
    tiles: &[GalleryTile],
    warnings: &mut Vec<String>,
) -> confirm::Confirmed {
    let tol = agreement_tol_m(&tiles[cands[c.chosen].0.tile].geo);
    let (k, s, lead) = match arbitrate(m, cands, c.chosen, points, tiles, tol) {
        None => return c,
        Some(Verdict::Upheld { lead }) => {
            return confirm::Confirmed {
                mosaic_lead: Some(lead),
                ..c
            };
        }
        Some(Verdict::Elsewhere { k, s, lead }) => (k, s, lead),
    };
    let origin = tiles[cands[c.chosen].0.tile].geo.center;
    let from = placement(&cands[c.chosen].0, &cands[c.chosen].1, tiles, origin);
    // The candidate's correlation terms stay those of its tile's own best placement.
    let a = cands[k].0.alignment.expect("an aligned candidate");
    cands[k].0.alignment = Some(Alignment {
        theta: s.theta,
        scale: s.scale,
        t: s.t,
        ..a
    });
    cands[k].0.meters_per_unit =
        s.scale * tiles[cands[k].0.tile].geo.meters_per_pixel / cands[k].1.cell;
    let to = placement(&cands[k].0, &cands[k].1, tiles, origin);
    let d = (from.east_north[0] - to.east_north[0]).hypot(from.east_north[1] - to.east_north[1]);
    warnings.push(format!(
        "the gallery's mosaic places the BEV with tile {} {d:.0} m from the confirmed place (tile {}), leading every other place by {lead:.3} or more: the answer is that placement, unconfirmed (low confidence 0.00: neither the clip's halves nor the covering tiles were asked about it)",
        tiles[cands[k].0.tile].id,
        tiles[cands[c.chosen].0.tile].id,
    ));
    confirm::Confirmed {
        chosen: k,
        agreement: None,
        peak: f64::from(a.peak),
        margin: 0.0,
        rival: None,
        confidence: 0.0,
        overruled: true,
        mosaic_lead: Some(lead),
    }
}

/// Rounds in which the winner's grid periods (its tile's alternatives less its best) are tried
/// from the winner both ways, until it stays.
const PERIOD_ROUNDS: usize = 3;

/// The place the mosaic prefers among every candidate's placement and its alternatives, and the
/// winner's grid periods away from it, all scored in the chosen candidate's BEV ([`Court`]).
/// Returns the winner, expressed in the candidate whose tile holds it best, when it is not the
/// chosen place (farther than [`RIVAL_SHARE`] of a tile side), with its least lead over any
/// other place (`tol_m` apart); or, when it is the chosen place, its least lead over the places
/// beyond that radius. `None`: the chosen place was not rendered, or no place beyond it was.
fn arbitrate(
    m: &mosaic::Mosaic,
    cands: &[(Candidate, BevFrame)],
    chosen: usize,
    points: &[Point],
    tiles: &[GalleryTile],
    tol_m: f64,
) -> Option<Verdict> {
    let mut court = Court::new(m, cands, tiles, chosen, points, tol_m);
    let own = |k: usize| cands[k].0.alignment.map(|a| (k, sim(&a)));
    let first: Vec<Hyp> = (0..cands.len())
        .filter_map(own)
        .flat_map(|(k, s)| {
            std::iter::once((k, s)).chain(cands[k].0.alternatives.iter().map(move |a| (k, *a)))
        })
        .collect();
    court.add(&first);
    let (mut best, mut leads) = court.verdict()?;
    for _ in 0..PERIOD_ROUNDS {
        let (k, s) = court.hyps[best];
        let Some(base) = own(k) else { break };
        let o = court.centre(&base);
        let mpp = tiles[cands[k].0.tile].geo.meters_per_pixel;
        let shifted: Vec<Hyp> = cands[k]
            .0
            .alternatives
            .iter()
            .map(|a| {
                let c = court.centre(&(k, *a));
                [c[0] - o[0], c[1] - o[1]]
            })
            .flat_map(|d| [d, [-d[0], -d[1]]])
            .map(|d| {
                let t = [s.t[0] + d[0] / mpp, s.t[1] - d[1] / mpp];
                (k, Similarity2 { t, ..s })
            })
            .collect();
        if court.add(&shifted) == 0 {
            break;
        }
        let (b, l) = court.verdict()?;
        let stays = b == best;
        (best, leads) = (b, l);
        if stays {
            break;
        }
    }
    // The mosaic cannot overrule a place it could not render (too little of the BEV on the
    // gallery there), and within the matcher's rival radius of the confirmed place it is that
    // place.
    let b = court.centre(&own(chosen)?);
    let seen = (0..court.hyps.len()).any(|h| {
        let c = court.centres[h];
        court.drawn[h].is_some() && (c[0] - b[0]).hypot(c[1] - b[1]) <= tol_m
    });
    if !seen {
        return None;
    }
    let a = court.centres[best];
    let g = &tiles[cands[chosen].0.tile].geo;
    let radius = RIVAL_SHARE * f64::from(g.width.max(g.height)) * g.meters_per_pixel;
    if (a[0] - b[0]).hypot(a[1] - b[1]) <= radius {
        return court
            .least_beyond(best, &leads, radius)
            .map(|lead| Verdict::Upheld { lead });
    }
    let (k, s) = court.holder(court.hyps[best]);
    let lead = leads.iter().map(|v| v.1).fold(f64::INFINITY, f64::min);
    Some(Verdict::Elsewhere { k, s, lead })
}

/// What the mosaic says of the confirmed place ([`arbitrate`]).
enum Verdict {
    /// It wins, leading every place beyond the rival radius by `lead` or more.
    Upheld { lead: f64 },
    /// Candidate `k` under `s` wins, leading every other place by `lead` or more.
    Elsewhere { k: usize, s: Similarity2, lead: f64 },
}

/// A place the mosaic weighs: a candidate and a similarity from its BEV frame's pixels into its
/// tile's (full pixels).
type Hyp = (usize, Similarity2);

/// Whether places `a` and `b` (BEV centres `centres`) are more than `tol_m` apart.
fn apart(centres: &[[f64; 2]], tol_m: f64, a: usize, b: usize) -> bool {
    let (ca, cb) = (centres[a], centres[b]);
    (ca[0] - cb[0]).hypot(ca[1] - cb[1]) > tol_m
}

/// The gallery's renders under placements, for [`crate::par::jobs`]: a job is a placement.
#[derive(serde::Serialize, serde::Deserialize)]
pub(crate) struct Renders<'a> {
    mosaic: Cow<'a, mosaic::Mosaic<'a>>,
    samples: Cow<'a, mosaic::Samples>,
}

impl crate::par::Jobs for Renders<'_> {
    const STAGE: &'static str = "mosaic renders";
    type Job = mosaic::Placement;
    type Out = Option<Vec<f32>>;
    fn run(&self, p: &mosaic::Placement) -> Option<Vec<f32>> {
        self.mosaic.render(&self.samples, p)
    }
}

/// The duels of the places held (`ids`, each drawn), for [`crate::par::jobs`]: a job is a
/// place, its answer its lead over each other place apart from it ([`mosaic::duel`]).
#[derive(serde::Serialize, serde::Deserialize)]
pub(crate) struct Duels<'a> {
    grey: Cow<'a, [f32]>,
    drawn: Cow<'a, [Option<Vec<f32>>]>,
    centres: Cow<'a, [[f64; 2]]>,
    tol_m: f64,
    ids: Cow<'a, [usize]>,
}

impl crate::par::Jobs for Duels<'_> {
    const STAGE: &'static str = "mosaic duels";
    type Job = usize;
    type Out = Vec<(usize, f64)>;
    fn run(&self, &a: &usize) -> Vec<(usize, f64)> {
        let (drawn, far) = (&self.drawn, |b| apart(&self.centres, self.tol_m, a, b));
        self.ids
            .iter()
            .filter_map(|&b| match (&drawn[a], &drawn[b]) {
                (Some(x), Some(y)) if a != b && far(b) => {
                    mosaic::duel(&self.grey, x, y).map(|v| (b, v))
                }
                _ => None,
            })
            .collect()
    }
}

/// Places rendered from the gallery's mosaic under one BEV (the chosen candidate's, drawn from
/// the points at about [`mosaic::SAMPLES`] a side), and their duels.
struct Court<'a> {
    m: &'a mosaic::Mosaic<'a>,
    cands: &'a [(Candidate, BevFrame)],
    tiles: &'a [GalleryTile],
    coarse: BevFrame,
    samples: mosaic::Samples,
    grey: Vec<f32>,
    tol_m: f64,
    hyps: Vec<Hyp>,
    /// Each held place's BEV centre ([`Court::centre`]).
    centres: Vec<[f64; 2]>,
    drawn: Vec<Option<Vec<f32>>>,
}

impl<'a> Court<'a> {
    pub(super) fn new(
        m: &'a mosaic::Mosaic<'a>,
        cands: &'a [(Candidate, BevFrame)],
        tiles: &'a [GalleryTile],
        chosen: usize,
        points: &[Point],
        tol_m: f64,
    ) -> Court<'a> {
        let f = cands[chosen].1;
        let q = (f.width / mosaic::SAMPLES).max(1);
        let coarse = BevFrame {
            cell: f.cell * f64::from(q),
            width: f.width / q,
            height: f.height / q,
            ..f
        };
        let bev = rasterise(points, &coarse);
        let samples = mosaic::Samples::new(&bev.rgb, &bev.mask);
        let mut court = Court {
            m,
            cands,
            tiles,
            coarse,
            samples,
            grey: Vec::new(),
            tol_m,
            hyps: Vec::new(),
            centres: Vec::new(),
            drawn: Vec::new(),
        };
        if let Some(a) = cands[chosen].0.alignment {
            let p = court.placement(&(chosen, sim(&a)));
            court.grey = court.samples.grey(court.samples.spacing(&p));
        }
        court
    }

    /// Coarse BEV pixels to metres east/north of the mosaic's origin under `h`.
    pub(super) fn placement(&self, (k, s): &Hyp) -> mosaic::Placement {
        let (fk, t) = (&self.cands[*k].1, self.cands[*k].0.tile);
        let (g, c) = (&self.tiles[t].geo, self.m.centre(t));
        let at = |p: [f64; 2]| {
            let (e, n) = g.east_north(s.apply(fk.to_px(&self.coarse.from_px(p)).0));
            [e + c[0], n + c[1]]
        };
        let (o, x, y) = (at([0.0, 0.0]), at([1.0, 0.0]), at([0.0, 1.0]));
        [
            x[0] - o[0],
            y[0] - o[0],
            o[0],
            x[1] - o[1],
            y[1] - o[1],
            o[1],
        ]
    }

    /// Where `h` puts the BEV centre (metres east/north of the origin).
    pub(super) fn centre(&self, h: &Hyp) -> [f64; 2] {
        let p = self.placement(h);
        let (x, y) = (
            f64::from(self.coarse.width) / 2.0,
            f64::from(self.coarse.height) / 2.0,
        );
        [p[0] * x + p[1] * y + p[2], p[3] * x + p[4] * y + p[5]]
    }

    /// Renders the places of `new` that are apart from every place held; returns how many.
    pub(super) fn add(&mut self, new: &[Hyp]) -> usize {
        let mut fresh: Vec<(Hyp, [f64; 2])> = Vec::new();
        for h in new {
            let c = self.centre(h);
            let near = |d: &[f64; 2]| (c[0] - d[0]).hypot(c[1] - d[1]) <= self.tol_m;
            if !self
                .centres
                .iter()
                .chain(fresh.iter().map(|f| &f.1))
                .any(near)
            {
                fresh.push((*h, c));
            }
        }
        let work = Renders {
            mosaic: Cow::Borrowed(self.m),
            samples: Cow::Borrowed(&self.samples),
        };
        let placements: Vec<_> = fresh.iter().map(|f| self.placement(&f.0)).collect();
        let drawn = crate::par::jobs(&work, &placements);
        self.hyps.extend(fresh.iter().map(|f| f.0));
        self.centres.extend(fresh.iter().map(|f| f.1));
        self.drawn.extend(drawn);
        fresh.len()
    }

    /// The place that wins the most duels (then the largest summed lead), and its lead over
    /// each other place it dueled (that place's index and the lead).
    pub(super) fn verdict(&self) -> Option<(usize, Vec<(usize, f64)>)> {
        let ids: Vec<usize> = (0..self.hyps.len())
            .filter(|&a| self.drawn[a].is_some())
            .collect();
        let n = ids.len();
        let work = Duels {
            grey: Cow::Borrowed(&self.grey),
            drawn: Cow::Borrowed(&self.drawn),
            centres: Cow::Borrowed(&self.centres),
            tol_m: self.tol_m,
            ids: Cow::Borrowed(&ids),
        };
        let mut lead: Vec<Vec<(usize, f64)>> = crate::par::jobs(&work, &ids);
        let key = |a: usize| {
            let wins = lead[a].iter().filter(|v| v.1 > 0.0).count();
            (wins, lead[a].iter().map(|v| v.1).sum::<f64>())
        };
        let best = (0..n).max_by(|&a, &b| {
            key(a)
                .partial_cmp(&key(b))
                .unwrap_or(std::cmp::Ordering::Equal)
        })?;
        Some((ids[best], lead.swap_remove(best)))
    }

    /// The least of `leads` over the places farther than `radius` from place `h`.
    fn least_beyond(&self, h: usize, leads: &[(usize, f64)], radius: f64) -> Option<f64> {
        let c = self.centres[h];
        leads
            .iter()
            .filter(|(b, _)| {
                let d = self.centres[*b];
                (c[0] - d[0]).hypot(c[1] - d[1]) > radius
            })
            .map(|v| v.1)
            .reduce(f64::min)
    }

    /// `h` expressed in the aligned candidate whose tile holds its BEV centre farthest from the
    /// tile's edges (`h` itself when none holds it).
    fn holder(&self, h: Hyp) -> Hyp {
        let c = self.centre(&h);
        let room = |j: usize| {
            let t = self.cands[j].0.tile;
            let g = &self.tiles[t].geo;
            let o = self.m.centre(t);
            let hw = 0.5 * f64::from(g.width) * g.meters_per_pixel;
            let hh = 0.5 * f64::from(g.height) * g.meters_per_pixel;
            (hw - (c[0] - o[0]).abs()).min(hh - (c[1] - o[1]).abs())
        };
        let holder = (0..self.cands.len())
            .filter(|&j| self.cands[j].0.alignment.is_some() && room(j) > 0.0)
            .max_by(|&a, &b| room(a).total_cmp(&room(b)));
        let Some(j) = holder.filter(|&j| j != h.0) else {
            return h;
        };
        // Frame j's pixels → the ground → frame k's pixels → tile k → metres → tile j.
        let (fj, fk) = (&self.cands[j].1, &self.cands[h.0].1);
        let (gk, ck) = (
            &self.tiles[self.cands[h.0].0.tile].geo,
            self.m.centre(self.cands[h.0].0.tile),
        );
        let tj = self.cands[j].0.tile;
        let (gj, cj) = (&self.tiles[tj].geo, self.m.centre(tj));
        let map = |p: [f64; 2]| {
            let (e, n) = gk.east_north(h.1.apply(fk.to_px(&fj.from_px(p)).0));
            let (e, n) = (e + ck[0] - cj[0], n + ck[1] - cj[1]);
            [
                e / gj.meters_per_pixel + f64::from(gj.width) / 2.0,
                f64::from(gj.height) / 2.0 - n / gj.meters_per_pixel,
            ]
        };
        let (o, x) = (map([0.0, 0.0]), map([1.0, 0.0]));
        let d = [x[0] - o[0], x[1] - o[1]];
        let s = Similarity2 {
            theta: d[1].atan2(d[0]).rem_euclid(std::f64::consts::TAU),
            scale: d[0].hypot(d[1]),
            t: o,
        };
        (j, s)
    }
}
