//! The result's plots as standalone SVG, drawn the same for the page, `localize` and `bench`:
//! the MSR curve (the share of frames within X m, X = 1…100 m on a log axis), the per-frame
//! position and heading errors along the clip, and the per-scene median errors of a suite.
//!
//! Written by hand: a few lines, axes and dots are all they need, and the SVG is plain enough
//! for tests to count its points (`data-points`, one `circle` per value).

use crate::metrics;
use std::fmt::Write;

/// Thresholds of the MSR curve: 1 to 100 m, 24 a decade (49 points).
pub fn msr_thresholds() -> Vec<f64> {
    (0..=48).map(|k| 10f64.powf(f64::from(k) / 24.0)).collect()
}

const W: f64 = 520.0;
const H: f64 = 220.0;
const LEFT: f64 = 52.0;
const RIGHT: f64 = 12.0;
const TOP: f64 = 14.0;
const BOTTOM: f64 = 34.0;
const COLOURS: [&str; 8] = [
    "#1f6feb", "#d1242f", "#1a7f37", "#9a6700", "#8250df", "#bf3989", "#0a7e8c", "#57606a",
];

/// A plot area: x and y ranges mapped to the SVG, optionally logarithmic.
struct Axes {
    x: (f64, f64, bool),
    y: (f64, f64, bool),
    top: f64,
    height: f64,
}

impl Axes {
    fn scale((lo, hi, log): (f64, f64, bool), v: f64) -> f64 {
        let v = v.clamp(lo, hi);
        if log {
            (v.ln() - lo.ln()) / (hi.ln() - lo.ln())
        } else {
            (v - lo) / (hi - lo)
        }
    }
    fn px(&self, x: f64, y: f64) -> (f64, f64) {
        (
            LEFT + Self::scale(self.x, x) * (W - LEFT - RIGHT),
            self.top + self.height - Self::scale(self.y, y) * self.height,
        )
    }
    /// Frame, grid lines and tick labels; `xt`/`yt` the ticks with their labels.
    fn draw(&self, s: &mut String, xt: &[(f64, String)], yt: &[(f64, String)], labels: [&str; 2]) {
        let (x0, y0) = self.px(self.x.0, self.y.0);
        let (x1, y1) = self.px(self.x.1, self.y.1);
        let _ = write!(
            s,
            r##"<rect x="{x0:.1}" y="{y1:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="#8c959f"/>"##,
            x1 - x0,
            y0 - y1
        );
        for (v, t) in xt {
            let (x, _) = self.px(*v, self.y.0);
            let _ = write!(
                s,
                r##"<line x1="{x:.1}" y1="{y1:.1}" x2="{x:.1}" y2="{y0:.1}" stroke="#d0d7de"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{t}</text>"##,
                y0 + 13.0
            );
        }
        for (v, t) in yt {
            let (_, y) = self.px(self.x.0, *v);
            let _ = write!(
                s,
                r##"<line x1="{x0:.1}" y1="{y:.1}" x2="{x1:.1}" y2="{y:.1}" stroke="#d0d7de"/><text x="{:.1}" y="{:.1}" text-anchor="end">{t}</text>"##,
                x0 - 4.0,
                y + 4.0
            );
        }
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text><text transform="translate(12 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
            (x0 + x1) / 2.0,
            y0 + 28.0,
            escape(labels[0]),
            (y0 + y1) / 2.0,
            escape(labels[1])
        );
    }
}

fn open(class: &str, height: f64, title: &str) -> String {
    format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" class="plot {class}" viewBox="0 0 {W} {height}" width="{W}" height="{height}" font-family="sans-serif" font-size="11"><title>{}</title>"#,
        escape(title)
    )
}

fn ticks(values: &[f64], unit: &str) -> Vec<(f64, String)> {
    values.iter().map(|v| (*v, format!("{v}{unit}"))).collect()
}

fn legend(s: &mut String, names: &[&str]) {
    if names.len() < 2 {
        return;
    }
    for (k, n) in names.iter().enumerate() {
        let (x, y) = (LEFT + 8.0, TOP + 12.0 + 13.0 * k as f64);
        let _ = write!(
            s,
            r#"<rect x="{x}" y="{:.1}" width="10" height="3" fill="{}"/><text x="{:.1}" y="{y:.1}">{}</text>"#,
            y - 4.0,
            COLOURS[k % COLOURS.len()],
            x + 14.0,
            escape(n)
        );
    }
}

/// The MSR curve of each named set of per-frame position errors (`None`: a frame not
/// localized, a failure), on one chart: one `polyline.series` of [`msr_thresholds`] points each.
pub fn msr_chart(series: &[(&str, &[Option<f64>])]) -> String {
    let xs = msr_thresholds();
    let mut s = open("msr", H, "MSR: share of frames within X m");
    let a = Axes {
        x: (1.0, 100.0, true),
        y: (0.0, 1.0, false),
        top: TOP,
        height: H - TOP - BOTTOM,
    };
    let xt = ticks(&[1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0], "");
    let yt = ticks(&[0.0, 0.25, 0.5, 0.75, 1.0], "");
    a.draw(&mut s, &xt, &yt, ["X (m)", "MSR@X"]);
    for (k, (name, errors)) in series.iter().enumerate() {
        let pts: Vec<String> = xs
            .iter()
            .map(|&x| {
                let (px, py) = a.px(x, metrics::msr(errors, x));
                format!("{px:.1},{py:.1}")
            })
            .collect();
        let _ = write!(
            s,
            r#"<polyline class="series" data-name="{}" data-points="{}" points="{}" fill="none" stroke="{}" stroke-width="2"><title>{}</title></polyline>"#,
            escape(name),
            pts.len(),
            pts.join(" "),
            COLOURS[k % COLOURS.len()],
            escape(name)
        );
    }
    let names: Vec<&str> = series.iter().map(|(n, _)| *n).collect();
    legend(&mut s, &names);
    s.push_str("</svg>");
    s
}

/// Per-frame position error (m, log axis 0.1–1000 m) and heading error (°) along the clip, in
/// two panels: one `circle.gpe` / `circle.he` per frame that has an error.
pub fn frame_errors_chart(gpe_m: &[Option<f64>], he_deg: &[Option<f64>]) -> String {
    let n = gpe_m.len().max(he_deg.len()).max(2);
    let panel = H - TOP - BOTTOM;
    let mut s = open("frame-errors", 2.0 * H - BOTTOM, "Error per frame");
    let last = (n - 1) as f64;
    let frame_ticks: Vec<(f64, String)> = (0..5)
        .map(|k| (last * f64::from(k) / 4.0).round())
        .map(|f| (f, format!("{f}")))
        .collect();
    let panels = [
        (
            "gpe",
            gpe_m,
            (0.1, 1000.0, true),
            ticks(&[0.1, 1.0, 10.0, 100.0, 1000.0], ""),
            "position error (m)",
            "m",
            TOP,
        ),
        (
            "he",
            he_deg,
            (0.0, 180.0, false),
            ticks(&[0.0, 45.0, 90.0, 135.0, 180.0], "°"),
            "heading error",
            "°",
            H - BOTTOM + TOP,
        ),
    ];
    for (k, (class, values, y, yt, label, unit, top)) in panels.into_iter().enumerate() {
        let a = Axes {
            x: (0.0, last, false),
            y,
            top,
            height: panel,
        };
        let xlabel = if k == 1 { "frame" } else { "" };
        a.draw(&mut s, &frame_ticks, &yt, [xlabel, label]);
        let pts: Vec<(usize, f64)> = values
            .iter()
            .enumerate()
            .filter_map(|(i, v)| Some((i, (*v)?)))
            .collect();
        let line: Vec<String> = pts
            .iter()
            .map(|&(i, v)| {
                let (x, y) = a.px(i as f64, v);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        let colour = COLOURS[k];
        let _ = write!(
            s,
            r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="1"/>"#,
            line.join(" ")
        );
        for &(i, v) in &pts {
            let (x, y) = a.px(i as f64, v);
            let _ = write!(
                s,
                r#"<circle class="{class}" cx="{x:.1}" cy="{y:.1}" r="2.5" fill="{colour}"><title>frame {i}: {v:.2} {unit}</title></circle>"#
            );
        }
    }
    s.push_str("</svg>");
    s
}

/// A scene's name and its median position error (m; `None`: not localized).
pub type SceneError = (String, Option<f64>);

/// Each variant's scenes as a strip of their median position errors (log axis 0.1–1000 m,
/// the 10 m of MSR@10 marked): one `circle.scene` per scored scene, a row per variant.
pub fn scene_strip(variants: &[(&str, Vec<SceneError>)]) -> String {
    let row = 26.0;
    let height = TOP + BOTTOM + row * variants.len().max(1) as f64;
    let mut s = open("scenes", height, "Median position error per scene");
    let a = Axes {
        x: (0.1, 1000.0, true),
        y: (0.0, variants.len().max(1) as f64, false),
        top: TOP,
        height: height - TOP - BOTTOM,
    };
    let xt = ticks(&[0.1, 1.0, 10.0, 100.0, 1000.0], "");
    a.draw(&mut s, &xt, &[], ["median position error (m)", ""]);
    let (x10, _) = a.px(10.0, 0.0);
    let _ = write!(
        s,
        r##"<line x1="{x10:.1}" y1="{TOP}" x2="{x10:.1}" y2="{:.1}" stroke="#d1242f" stroke-dasharray="4 3"/>"##,
        height - BOTTOM
    );
    for (k, (name, scenes)) in variants.iter().enumerate() {
        let yv = variants.len() as f64 - k as f64 - 0.5;
        let (_, y) = a.px(0.1, yv);
        let _ = write!(
            s,
            r##"<text x="{:.1}" y="{:.1}" text-anchor="start" fill="#57606a">{}</text>"##,
            LEFT + 4.0,
            y - 7.0,
            escape(name)
        );
        for (scene, m) in scenes {
            let Some(m) = m else { continue };
            let (x, _) = a.px(*m, yv);
            let _ = write!(
                s,
                r#"<circle class="scene" cx="{x:.1}" cy="{:.1}" r="3.5" fill="{}" fill-opacity="0.6"><title>{}: {m:.2} m</title></circle>"#,
                y + 4.0,
                COLOURS[k % COLOURS.len()],
                escape(scene)
            );
        }
    }
    s.push_str("</svg>");
    s
}

/// A scored run's plots, as the files `localize` writes beside its GeoJSON: `msr.svg` and
/// `errors.svg`.
pub fn run_plots(score: &metrics::SceneScore) -> [(&'static str, String); 2] {
    [
        ("msr.svg", msr_chart(&[("this run", &score.gpe_m)])),
        (
            "errors.svg",
            frame_errors_chart(&score.gpe_m, &score.he_deg),
        ),
    ]
}

/// Text safe inside SVG elements and attributes.
fn escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(s: &str, what: &str) -> usize {
        s.matches(what).count()
    }

    #[test]
    fn the_msr_curve_has_a_point_per_threshold_and_rises_to_the_share_localized() {
        let errors = [Some(0.5), Some(3.0), Some(40.0), None];
        let s = msr_chart(&[("method", &errors), ("a <b>", &errors[..2])]);
        assert_eq!(count(&s, "<polyline class=\"series\""), 2);
        assert_eq!(count(&s, "data-points=\"49\""), 2);
        assert!(
            s.contains("a &lt;b&gt;") && !s.contains("a <b>"),
            "names escaped"
        );
        // The last point of the first series is at MSR@100 = 3/4.
        let pts = s
            .split(" points=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap();
        let last_y: f64 = pts
            .rsplit(' ')
            .next()
            .unwrap()
            .split(',')
            .nth(1)
            .unwrap()
            .parse()
            .unwrap();
        let a = Axes {
            x: (1.0, 100.0, true),
            y: (0.0, 1.0, false),
            top: TOP,
            height: H - TOP - BOTTOM,
        };
        assert!((last_y - a.px(100.0, 0.75).1).abs() < 0.06, "{last_y}");
        assert!(s.starts_with("<svg") && s.ends_with("</svg>"));
    }

    #[test]
    fn frame_errors_have_a_dot_per_frame_with_an_error() {
        let s = frame_errors_chart(&[Some(1.0), None, Some(2.0)], &[Some(0.2), None, Some(0.1)]);
        assert_eq!(count(&s, "<circle class=\"gpe\""), 2);
        assert_eq!(count(&s, "<circle class=\"he\""), 2);
        assert!(s.contains("frame 2: 2.00 m"));
    }

    #[test]
    fn the_scene_strip_has_a_dot_per_scored_scene() {
        let s = scene_strip(&[
            (
                "method",
                vec![("0001-orbit".into(), Some(1.2)), ("0002".into(), None)],
            ),
            ("no mosaic", vec![("0001-orbit".into(), Some(120.0))]),
        ]);
        assert_eq!(count(&s, "<circle class=\"scene\""), 2);
        assert!(s.contains("0001-orbit: 120.00 m"));
    }
}
