//! Where a run's time went: the laps the stages record, grouped into the pipeline's stages in
//! its order, each with its substages, for the result, the command line and the page.

use serde::{Deserialize, Serialize};

/// A stage's laps as it records them: each lap's milliseconds since the one before.
pub struct Laps {
    pub timings: Vec<(&'static str, f64)>,
    t0: web_time::Instant,
}

impl Laps {
    /// Laps after `timings`, the first one timed from now.
    pub fn after(timings: Vec<(&'static str, f64)>) -> Self {
        Laps {
            timings,
            t0: web_time::Instant::now(),
        }
    }

    pub fn lap(&mut self, name: &'static str) {
        let ms = self.t0.elapsed().as_secs_f64() * 1e3;
        self.timings.push((name, ms));
        self.t0 = web_time::Instant::now();
    }
}

/// The pipeline's stages in order, and the laps each is made of.
const STAGES: &[(&str, &[&str])] = &[
    (
        "reconstruct",
        &[
            "features",
            "matching",
            "verification",
            "registration",
            "densification",
            "vggt forward",
        ],
    ),
    ("ground", &["ground"]),
    ("BEV", &["bev"]),
    (
        "retrieval",
        &["gallery", "gallery (cached)", "vggt evidence", "retrieval"],
    ),
    ("alignment", &["alignment", "refinement"]),
    ("validation", &["validation"]),
    ("confirmation", &["confirmation"]),
    ("pose", &["absolute pose"]),
];

/// The stage that laps no stage claims go to, last, so that no time goes unreported.
pub const OTHER: &str = "other";

/// One stage's time: the sum of its parts, in the order they first ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageTime {
    pub stage: String,
    pub ms: f64,
    pub parts: Vec<PartTime>,
}

/// A substage's time, summed over every round it ran in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartTime {
    pub name: String,
    pub ms: f64,
}

/// Totals among a run's timings rather than laps: `reconstruct` is that stage timed as a whole.
pub const TOTALS: [&str; 3] = ["reconstruct", "localize", "total"];

/// Groups a run's `timings` into the pipeline's stages, in its order (a lap that ran in several
/// rounds summed). Of the [`TOTALS`], the reconstruction's stands for its stage, the time its
/// laps do not cover an `unattributed` part. Stages without a lap are left out.
pub fn stages(timings: &[(&str, f64)]) -> Vec<StageTime> {
    let laps: Vec<(&str, f64)> = timings
        .iter()
        .copied()
        .filter(|t| !TOTALS.contains(&t.0))
        .collect();
    let measured: Vec<(&str, f64)> = timings
        .iter()
        .copied()
        .filter(|t| t.0 == TOTALS[0])
        .collect();
    let stage_of = |lap: &str| {
        STAGES
            .iter()
            .find(|(_, parts)| parts.contains(&lap))
            .map_or(OTHER, |s| s.0)
    };
    let names = STAGES.iter().map(|s| s.0).chain([OTHER]);
    names
        .filter_map(|stage| {
            let mut parts: Vec<PartTime> = Vec::new();
            for &(lap, ms) in laps.iter().filter(|l| stage_of(l.0) == stage) {
                match parts.iter_mut().find(|p| p.name == lap) {
                    Some(p) => p.ms += ms,
                    None => parts.push(PartTime {
                        name: lap.into(),
                        ms,
                    }),
                }
            }
            let sum: f64 = parts.iter().map(|p| p.ms).sum();
            let whole = measured.iter().find(|m| m.0 == stage).map(|m| m.1);
            if let Some(rest) = whole.map(|w| w - sum).filter(|r| *r > 0.0) {
                parts.push(PartTime {
                    name: "unattributed".into(),
                    ms: rest,
                });
            }
            (!parts.is_empty()).then(|| StageTime {
                stage: stage.into(),
                ms: whole.unwrap_or(sum).max(sum),
                parts,
            })
        })
        .collect()
}

/// The stages as lines for a terminal: each stage with its share of the whole, its parts
/// indented under it, then the total.
pub fn lines(stages: &[StageTime]) -> Vec<String> {
    let total: f64 = stages.iter().map(|s| s.ms).sum();
    let share = |ms: f64| if total > 0.0 { 100.0 * ms / total } else { 0.0 };
    let mut out = Vec::new();
    for s in stages {
        out.push(format!(
            "  {:<22} {:>9.1} ms {:>4.0} %",
            s.stage,
            s.ms,
            share(s.ms)
        ));
        for p in &s.parts {
            out.push(format!("    {:<20} {:>9.1} ms", p.name, p.ms));
        }
    }
    out.push(format!("  {:<22} {total:>9.1} ms", "total"));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laps_go_to_their_stage_in_pipeline_order_and_rounds_add_up() {
        let laps = [
            ("gallery", 5.0),
            ("features", 10.0),
            ("matching", 20.0),
            ("ground", 1.0),
            ("bev", 2.0),
            ("retrieval", 3.0),
            ("alignment", 40.0),
            ("validation", 1.0),
            ("confirmation", 6.0),
            ("refinement", 30.0),
            ("validation", 2.0),
            ("confirmation", 4.0),
            ("absolute pose", 1.5),
            ("something new", 0.5),
        ];
        let mut timings = laps.to_vec();
        timings.extend([("reconstruct", 35.0), ("localize", 99.0), ("total", 134.0)]);
        let s = stages(&timings);
        let names: Vec<&str> = s.iter().map(|s| s.stage.as_str()).collect();
        assert_eq!(
            names,
            [
                "reconstruct",
                "ground",
                "BEV",
                "retrieval",
                "alignment",
                "validation",
                "confirmation",
                "pose",
                OTHER
            ]
        );
        // The reconstruction's measured total stands, the 5 ms its laps miss shown as such.
        assert_eq!(s[0].ms, 35.0);
        assert_eq!(s[0].parts.last().unwrap().name, "unattributed");
        assert_eq!(s[0].parts.last().unwrap().ms, 5.0);
        // The gallery is retrieval's, before its ranking; rounds add up.
        let part = |k: usize, i: usize| (s[k].parts[i].name.as_str(), s[k].parts[i].ms);
        assert_eq!(part(3, 0), ("gallery", 5.0));
        assert_eq!(s[4].ms, 70.0);
        assert_eq!(s[5].ms, 3.0);
        assert_eq!(s[6].parts.len(), 1);
        assert_eq!(s[6].ms, 10.0);
        let total: f64 = s.iter().map(|s| s.ms).sum();
        assert_eq!(
            total,
            35.0 + 1.0 + 2.0 + 8.0 + 70.0 + 3.0 + 10.0 + 1.5 + 0.5
        );
        assert_eq!(
            lines(&s).last().unwrap().trim_end(),
            format!("  {:<22} {total:>9.1} ms", "total")
        );
    }
}
