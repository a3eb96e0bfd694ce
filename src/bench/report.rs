//! Printing and JSON of the generated suites (standard, appearance, photo): a line per scene as it
//! is prepared and per row as it comes, metric tables over groups of scenes, and the appearance
//! suite's split summaries.

use super::appearance::{self, Answer, Split};
use super::{Prepared, SceneRow, Variant};
use crate::localize::LocalizeOptions;
use crate::metrics;
use crate::synth::{SynthConfig, SynthError};
use serde_json::{Value, json};
use std::path::Path;

/// A generated suite's run: its scenes (with their seeds), the variants and every row.
pub struct SuiteRun {
    pub prepared: Vec<Prepared>,
    pub seeds: Vec<u64>,
    pub variants: Vec<Variant>,
    pub rows: Vec<SceneRow>,
}

impl SuiteRun {
    /// The rows of variant `k` that `pick` selects; `None` when there are none.
    pub fn rows_of(&self, k: usize, pick: &dyn Fn(&SceneRow) -> bool) -> Option<Vec<&SceneRow>> {
        let rows: Vec<&SceneRow> = self
            .rows
            .iter()
            .filter(|r| r.variant == k && pick(r))
            .collect();
        (!rows.is_empty()).then_some(rows)
    }

    /// The seed of a row's scene.
    pub fn seed(&self, r: &SceneRow) -> Option<u64> {
        let k = self.prepared.iter().position(|p| p.name == r.scene)?;
        self.seeds.get(k).copied()
    }
}

/// Runs the standard suite, the appearance suite (under `cache`/appearance; only `split` when
/// given) or the photo suite (under `cache`/photo), its first `limit` scenes, under the method or
/// the ablation, each gallery without its site when `site_removed`; returns bench.json's metrics
/// and scenes.
pub fn generated_suite(
    suite: super::Generated,
    cache: &Path,
    split: Option<Split>,
    limit: Option<usize>,
    ablation: bool,
    site_removed: bool,
    base: &LocalizeOptions,
) -> Result<SuiteOutput, SynthError> {
    use super::Generated;
    let appearance = suite == Generated::Appearance;
    let (mut cfgs, root) = match suite {
        Generated::Standard => (super::standard_suite(), cache.to_path_buf()),
        Generated::Appearance => (appearance::appearance_suite(), cache.join("appearance")),
        Generated::Photo => (super::photo::photo_suite(), cache.join("photo")),
    };
    cfgs.retain(|c| !appearance || split.is_none_or(|s| Split::of(c.seed) == s));
    cfgs.truncate(limit.unwrap_or(cfgs.len()));
    let run = run_suite(&root, &cfgs, super::variants(ablation, base), site_removed)?;
    let mut summary = if appearance {
        let [(a, fa), (b, fb)] = split_groups(&run);
        let groups: [Group; 2] = [(a.name(), &fa), (b.name(), &fb)];
        let table = group_tables(&run, &groups);
        json!({"table": table, "splits": appearance_summary(&run)})
    } else {
        let orbit = |r: &SceneRow| r.scene.contains("orbit");
        let flyover = |r: &SceneRow| r.scene.contains("flyover");
        let groups: [Group; 3] = [
            ("all", &|_| true),
            ("orbits", &orbit),
            ("flyovers", &flyover),
        ];
        json!({"table": group_tables(&run, &groups)})
    };
    summary["rows"] = json!(per_scene_json(&run));
    Ok(SuiteOutput {
        metrics: summary,
        scenes: prepared_json(&run.prepared),
        plots: suite_plots(&run).into(),
    })
}

/// What a generated suite's run writes: bench.json's metrics and scenes, and its plots.
pub struct SuiteOutput {
    pub metrics: Value,
    pub scenes: Vec<Value>,
    pub plots: Vec<(&'static str, String)>,
}

/// `msr.svg`: each variant's MSR curve over every frame of its scenes, on one chart;
/// `scenes.svg`: each variant's per-scene median position errors as a strip.
pub fn suite_plots(run: &SuiteRun) -> [(&'static str, String); 2] {
    let of = |k: usize| run.rows.iter().filter(move |r| r.variant == k);
    let frames: Vec<Vec<Option<f64>>> = (0..run.variants.len())
        .map(|k| {
            of(k)
                .filter_map(|r| r.score.as_ref())
                .flat_map(|s| s.gpe_m.iter().copied())
                .collect()
        })
        .collect();
    let curves: Vec<(&str, &[Option<f64>])> = run
        .variants
        .iter()
        .zip(&frames)
        .map(|(v, f)| (v.name.as_str(), f.as_slice()))
        .collect();
    let strips: Vec<(&str, Vec<crate::plots::SceneError>)> = run
        .variants
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let scenes = of(k)
                .map(|r| {
                    (
                        r.scene.clone(),
                        r.score.as_ref().and_then(metrics::SceneScore::median_gpe_m),
                    )
                })
                .collect();
            (v.name.as_str(), scenes)
        })
        .collect();
    [
        ("msr.svg", crate::plots::msr_chart(&curves)),
        ("scenes.svg", crate::plots::scene_strip(&strips)),
    ]
}

/// Prepares `cfgs` under `cache` (generated once, then cached), then reconstructs and localizes
/// each scene under every variant (against its gallery without its site when `site_removed`),
/// printing as it goes.
pub fn run_suite(
    cache: &Path,
    cfgs: &[SynthConfig],
    variants: Vec<Variant>,
    site_removed: bool,
) -> Result<SuiteRun, SynthError> {
    println!("preparing {} scenes in {}", cfgs.len(), cache.display());
    let prepared = super::prepare(cache, cfgs, &mut print_prepared)?;
    println!(
        "scene                         variant               R@1   GPE med   HE med  MSR@10  peak margin agree rival  lead  conf   time"
    );
    let cache = crate::gallery::default_cache();
    let rows = super::run(&prepared, &variants, &cache, site_removed, &mut print_row);
    Ok(SuiteRun {
        prepared,
        seeds: cfgs.iter().map(|c| c.seed).collect(),
        variants,
        rows,
    })
}

/// One line for a prepared scene.
pub fn print_prepared(p: &Prepared) {
    let how = if p.cached { "cached" } else { "generated" };
    println!("  {:<28} {how} in {:.2} s", p.name, p.seconds);
}

fn scene_metrics(r: &SceneRow) -> Option<Value> {
    r.score
        .as_ref()
        .map(|s| metrics::aggregate(std::slice::from_ref(s)))
}

fn opt(x: Option<f64>) -> String {
    x.map_or("—".into(), |x| format!("{x:.2}"))
}

/// One line for a (scene, variant) row.
pub fn print_row(r: &SceneRow, v: &Variant) {
    let m = scene_metrics(r);
    let f = |k: &str, sub: &str| opt(m.as_ref().and_then(|m| m[k][sub].as_f64()));
    println!(
        "  {:<28}{:<20}{:>5} {:>9} {:>8} {:>7} {:>5} {:>6} {:>5} {:>5} {:>6} {:>5} {:>6.1} s{}",
        r.scene,
        v.name,
        m.as_ref().map_or("—".into(), |m| m["r@1"].to_string()),
        f("gpe_m", "median"),
        f("he_deg", "median"),
        f("msr", "10"),
        opt(r.peak),
        opt(r.margin),
        opt(r.agreement),
        opt(r.rival),
        opt(r.mosaic_lead),
        opt(r.confidence),
        r.seconds,
        r.error
            .as_ref()
            .map_or(String::new(), |e| format!("  ({e})")),
    );
}

/// A named group of a suite's scenes.
pub type Group<'a> = (&'a str, &'a dyn Fn(&SceneRow) -> bool);

/// Prints and returns the metrics of every variant over each group.
pub fn group_tables(run: &SuiteRun, groups: &[Group]) -> Vec<Value> {
    let mut table = Vec::new();
    for (k, v) in run.variants.iter().enumerate() {
        for (kind, pick) in groups {
            let Some(rows) = run.rows_of(k, pick) else {
                continue;
            };
            let scores: Vec<_> = rows.iter().filter_map(|r| r.score.clone()).collect();
            let m = metrics::aggregate(&scores);
            let (scored, n) = (scores.len(), rows.len());
            println!("\n{} — {kind} ({scored} of {n} scenes scored)", v.name);
            print!("{}", metrics::table(&m));
            table.push(
                json!({"variant": v.name, "scenes": kind, "scored": scored, "of": n, "metrics": m}),
            );
        }
    }
    table
}

/// Every row as JSON.
pub fn per_scene_json(run: &SuiteRun) -> Vec<Value> {
    run.rows
        .iter()
        .map(|r| json!({
            "scene": r.scene, "variant": run.variants[r.variant].name, "score": scene_metrics(r),
            "peak": r.peak, "margin": r.margin, "rival": r.rival, "agreement": r.agreement, "mosaic_lead": r.mosaic_lead, "confidence": r.confidence,
            "offset_m": r.offset_m, "seconds": r.seconds, "error": r.error,
        }))
        .collect()
}

/// Every prepared scene as JSON.
pub fn prepared_json(prepared: &[Prepared]) -> Vec<Value> {
    prepared
        .iter()
        .map(|p| json!({"name": p.name, "dir": p.dir, "seconds": p.seconds, "cached": p.cached}))
        .collect()
}

/// The appearance suite's two splits as groups.
pub fn split_groups(run: &SuiteRun) -> [(Split, impl Fn(&SceneRow) -> bool + '_); 2] {
    [Split::Tuning, Split::Test]
        .map(|s| (s, move |r: &SceneRow| run.seed(r).map(Split::of) == Some(s)))
}

/// Per variant and split of the appearance suite: the figures, the confidences of the right
/// and the wrong answers, and each wrong answer's offset in blocks of the street grid (printed).
pub fn appearance_summary(run: &SuiteRun) -> Vec<Value> {
    let grids: Vec<_> = run.prepared.iter().map(appearance::grid_of).collect();
    let grid = |r: &SceneRow| {
        let k = run.prepared.iter().position(|p| p.name == r.scene)?;
        grids[k].as_ref()
    };
    let mut out = Vec::new();
    for (k, v) in run.variants.iter().enumerate() {
        for (split, pick) in split_groups(run) {
            let Some(rows) = run.rows_of(k, &pick) else {
                continue;
            };
            let answers: Vec<Answer> = rows
                .iter()
                .map(|r| appearance::answer(r, grid(r)))
                .collect();
            let scores: Vec<_> = rows.iter().filter_map(|r| r.score.clone()).collect();
            let m = metrics::aggregate(&scores);
            print_split(&v.name, split, &m, &answers);
            out.push(json!({"variant": v.name, "split": split, "metrics": m, "answers": answers}));
        }
    }
    out
}

fn range(c: &[f64]) -> String {
    match (
        c.iter().copied().reduce(f64::min),
        c.iter().copied().reduce(f64::max),
    ) {
        (Some(a), Some(b)) => format!("confidence {a:.2}–{b:.2}"),
        _ => "no confidence".into(),
    }
}

fn print_split(variant: &str, split: Split, m: &Value, answers: &[Answer]) {
    let f = |k: &str, sub: &str| opt(m[k][sub].as_f64());
    println!(
        "\n{variant} — {} split, {} scenes: R@1 {} R@5 {} MSR@10m {} GPE median {} m HE median {}°",
        split.name(),
        answers.len(),
        opt(m["r@1"].as_f64()),
        opt(m["r@5"].as_f64()),
        f("msr", "10"),
        f("gpe_m", "median"),
        f("he_deg", "median"),
    );
    for right in [true, false] {
        let picked: Vec<&Answer> = answers.iter().filter(|a| a.right == right).collect();
        let conf: Vec<f64> = picked.iter().filter_map(|a| a.confidence).collect();
        let sure = crate::localize::LocalizeOptions::default().warn_below;
        let high = conf.iter().filter(|&&c| c >= sure).count();
        println!(
            "  {} answers: {}, {}, {high} at ≥ {sure}",
            if right { "right" } else { "wrong" },
            picked.len(),
            range(&conf)
        );
    }
    for a in answers.iter().filter(|a| !a.right) {
        println!("    {}", wrong_line(a));
    }
}

/// A wrong answer's line: its error, confidence and offset in blocks.
pub fn wrong_line(a: &Answer) -> String {
    let head = format!(
        "{:<24} GPE {:>8} m  conf {:>5}",
        a.scene,
        opt(a.gpe_median_m),
        opt(a.confidence)
    );
    let Some(g) = &a.grid else {
        return format!("{head}  (no offset: nothing localized or no grid)");
    };
    format!(
        "{head}  offset {:.1}, {:.1} m (E, N) = {:+.2}, {:+.2} blocks → {:+}, {:+}, {:.1} m left: {}",
        g.offset_m[0],
        g.offset_m[1],
        g.blocks[0],
        g.blocks[1],
        g.whole[0],
        g.whole[1],
        g.residual_m,
        if g.period_away {
            "a grid period away"
        } else {
            "not a grid period away"
        }
    )
}
