//! DJI flight logs: the `.SRT` subtitle file a DJI drone writes beside each video, one block per
//! video frame (or per second) with the drone's GNSS position. Parsed by hand: the block
//! structure is SubRip's, but the telemetry inside is DJI's own text, in three families of
//! firmware (a subtitle crate would give the blocks and none of the fields):
//!
//! - `[latitude: 47.37] [longitude: 8.54] [rel_alt: 120.0 abs_alt: 560.1]` (Mini, Air, Mavic 3;
//!   Mavic 2 writes `longtitude` and `[altitude: …]`),
//! - `GPS(8.54,47.37,19) BAROMETER:64.3` (Phantom 4, Inspire: longitude first),
//! - `GPS (8.54, 47.37, 19), D 12.3m, H 45.6m` (Mavic Pro, Spark: longitude first).

use super::GnssFix;

/// One block of the log: its start time in the video and the position, when it has one (DJI
/// writes 0, 0 before the first fix).
#[derive(Debug, Clone, PartialEq)]
pub struct LogRecord {
    pub t_s: f64,
    pub end_s: f64,
    pub fix: Option<GnssFix>,
}

/// A parsed flight log.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightLog {
    pub file: String,
    pub records: Vec<LogRecord>,
}

/// The largest log read (a 30-minute 60 fps video's log is about 50 MB).
pub const MAX_LOG_BYTES: usize = 128 << 20;

/// A log and its video may differ in length by this much, or 2 %, whichever is more.
const END_SLACK_S: f64 = 1.0;

/// A frame this far past the end of the log's last block still takes its position (rounding
/// of the frame times); one later is not of this log.
const PAST_END_S: f64 = 0.25;

/// Two records this far apart are not interpolated between (a gap in the log).
const MAX_GAP_S: f64 = 2.0;

impl FlightLog {
    /// Parses a DJI `.SRT`; `file` names it in messages.
    pub fn parse(bytes: &[u8], file: &str) -> Result<FlightLog, String> {
        if bytes.len() > MAX_LOG_BYTES {
            return Err(format!(
                "{file}: {} bytes; a flight log may have at most {MAX_LOG_BYTES}",
                bytes.len()
            ));
        }
        let text = String::from_utf8_lossy(bytes).replace("\r\n", "\n");
        let text = text.trim_start_matches('\u{feff}');
        let mut records = Vec::new();
        for (k, block) in text
            .split("\n\n")
            .filter(|b| !b.trim().is_empty())
            .enumerate()
        {
            let mut lines = block.trim().lines();
            let (_index, timing) = (lines.next(), lines.next().unwrap_or(""));
            let (t_s, end_s) = timing_line(timing).ok_or_else(|| {
                format!(
                    "{file}: block {} has no \"00:00:00,000 --> 00:00:00,033\" timing line (found {:?}): not a SubRip flight log",
                    k + 1,
                    timing.chars().take(60).collect::<String>()
                )
            })?;
            let payload: String = strip_tags(&lines.collect::<Vec<_>>().join(" "));
            records.push(LogRecord {
                t_s,
                end_s,
                fix: telemetry(&payload),
            });
        }
        if records.is_empty() {
            return Err(format!("{file}: no subtitle blocks: not a DJI flight log"));
        }
        if !records.iter().any(|r| r.fix.is_some()) {
            return Err(format!(
                "{file}: none of its {} blocks holds a GNSS position (latitude/longitude or GPS(…))",
                records.len()
            ));
        }
        if records.windows(2).any(|w| w[1].t_s < w[0].t_s) {
            return Err(format!("{file}: its blocks' times go backwards"));
        }
        Ok(FlightLog {
            file: file.into(),
            records,
        })
    }

    /// How long the log runs (the end of its last block), in seconds.
    pub fn duration_s(&self) -> f64 {
        self.records.last().map_or(0.0, |r| r.end_s)
    }

    /// Checks that the log belongs to a video `duration_s` long: they may differ by a second or
    /// 2 %, whichever is more.
    pub fn check_duration(&self, duration_s: f64) -> Result<(), String> {
        let d = self.duration_s();
        if (d - duration_s).abs() > (0.02 * duration_s).max(END_SLACK_S) {
            return Err(format!(
                "{}: the log covers {d:.1} s but the video is {duration_s:.1} s long: is it this video's log?",
                self.file
            ));
        }
        Ok(())
    }

    /// The position at each of `times` (seconds into the video): linear between the two
    /// records around it, none in a gap of the log or before its first fix.
    pub fn track(&self, times: &[f64]) -> Result<Vec<Option<GnssFix>>, String> {
        let end = self.duration_s();
        times
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                if t > end + PAST_END_S {
                    return Err(format!(
                        "{}: the log covers 0–{end:.1} s but frame {i} is at {t:.1} s: is it this video's log?",
                        self.file
                    ));
                }
                Ok(self.at(t))
            })
            .collect()
    }

    /// The scene's `gnss` for `frames`, each of which needs its `t` (seconds into the video).
    pub fn gnss(&self, frames: &[super::Frame]) -> Result<super::Gnss, String> {
        let times = frames
            .iter()
            .enumerate()
            .map(|(i, f)| {
                f.t.ok_or_else(|| {
                    format!(
                        "{}: frames[{i}] has no \"t\": a flight log is matched to frames by their time in the video",
                        self.file
                    )
                })
            })
            .collect::<Result<Vec<f64>, String>>()?;
        let frames = self.track(&times)?;
        if frames.iter().all(Option::is_none) {
            return Err(format!(
                "{}: no GNSS position at any frame's time (0–{:.1} s)",
                self.file,
                times.iter().fold(0.0f64, |a, &b| a.max(b))
            ));
        }
        Ok(super::Gnss {
            source: self.file.clone(),
            frames,
        })
    }

    fn at(&self, t: f64) -> Option<GnssFix> {
        let r = &self.records;
        let after = r.partition_point(|x| x.t_s <= t);
        let before = after.checked_sub(1)?;
        let a = &r[before];
        let fa = a.fix.as_ref()?;
        match r.get(after).filter(|b| b.t_s - a.t_s <= MAX_GAP_S) {
            Some(LogRecord {
                t_s, fix: Some(fb), ..
            }) => {
                let w = (t - a.t_s) / (t_s - a.t_s);
                let mix = |x: f64, y: f64| x + w * (y - x);
                Some(GnssFix {
                    lat: mix(fa.lat, fb.lat),
                    lon: mix(fa.lon, fb.lon),
                    alt_m: fa.alt_m.zip(fb.alt_m).map(|(x, y)| mix(x, y)),
                })
            }
            // No next fix to move towards: the block's own holds over the block.
            _ => (t <= a.end_s + PAST_END_S).then(|| fa.clone()),
        }
    }
}

/// `00:00:01,033 --> 00:00:01,066` → (1.033, 1.066).
fn timing_line(line: &str) -> Option<(f64, f64)> {
    let (a, b) = line.split_once("-->")?;
    let secs = |s: &str| -> Option<f64> {
        let s = s.trim().replace(',', ".");
        let mut parts = s.split(':');
        let (h, m, sec) = (parts.next()?, parts.next()?, parts.next()?);
        let v = h.parse::<f64>().ok()? * 3600.0 + m.parse::<f64>().ok()? * 60.0;
        Some(v + sec.parse::<f64>().ok()?).filter(|v| v.is_finite() && *v >= 0.0)
    };
    Some((secs(a)?, secs(b)?))
}

fn strip_tags(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut inside = false;
    for c in s.chars() {
        match c {
            '<' => inside = true,
            '>' => inside = false,
            c if !inside => out.push(c),
            _ => {}
        }
    }
    out
}

/// The number after `key` (a whole word, then optional spaces and `:`), e.g. `latitude : 47.1`.
fn value_after(text: &str, key: &str) -> Option<f64> {
    let lower = text.to_ascii_lowercase();
    let mut from = 0;
    while let Some(k) = lower[from..].find(key) {
        let at = from + k;
        from = at + key.len();
        let word_start = at == 0 || !lower.as_bytes()[at - 1].is_ascii_alphanumeric();
        let after = &lower[from..];
        let rest = after.trim_start();
        let rest = match rest.strip_prefix(':') {
            Some(r) => r,
            None if rest.len() < after.len() => rest,
            None => continue,
        };
        if word_start && let Some(v) = leading_number(rest.trim_start()) {
            return Some(v);
        }
    }
    None
}

fn leading_number(s: &str) -> Option<f64> {
    let end = s
        .char_indices()
        .find(|&(i, c)| !(c.is_ascii_digit() || c == '.' || (i == 0 && (c == '-' || c == '+'))))
        .map_or(s.len(), |(i, _)| i);
    s[..end].parse().ok().filter(|v: &f64| v.is_finite())
}

/// The position in one block's text, in any of the three families.
fn telemetry(text: &str) -> Option<GnssFix> {
    let (lat, lon) = match (
        value_after(text, "latitude"),
        value_after(text, "longitude").or_else(|| value_after(text, "longtitude")),
    ) {
        (Some(lat), Some(lon)) => (lat, lon),
        _ => gps_triple(text).map(|[lon, lat, _]| (lat, lon))?,
    };
    let ok = (-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon);
    if !ok || (lat == 0.0 && lon == 0.0) {
        return None;
    }
    let alt_m = value_after(text, "rel_alt")
        .or_else(|| value_after(text, "h"))
        .or_else(|| value_after(text, "barometer"))
        .or_else(|| value_after(text, "altitude"))
        .or_else(|| gps_triple(text).map(|g| g[2]));
    Some(GnssFix { lat, lon, alt_m })
}

/// `GPS(lon,lat,alt)` or `GPS (lon, lat, alt)`.
fn gps_triple(text: &str) -> Option<[f64; 3]> {
    let at = text.find("GPS")?;
    let rest = text[at + 3..].trim_start().strip_prefix('(')?;
    let inner = &rest[..rest.find(')')?];
    let v: Vec<f64> = inner
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()?;
    match v[..] {
        [lon, lat, alt] => Some([lon, lat, alt]),
        [lon, lat] => Some([lon, lat, f64::NAN]),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINI: &str = "1\n00:00:00,000 --> 00:00:00,033\n<font size=\"28\">FrameCnt: 1, DiffTime: 33ms\n2023-06-10 12:34:56.789\n[iso: 100] [shutter: 1/1000.0] [fnum: 2.8] [ev: 0] [focal_len: 24.00] [latitude: 47.370000] [longitude: 8.540000] [rel_alt: 120.000 abs_alt: 560.123] </font>\n\n2\n00:00:00,033 --> 00:00:00,066\n<font size=\"28\">FrameCnt: 2, DiffTime: 33ms\n[latitude: 47.370100] [longitude: 8.540200] [rel_alt: 121.000 abs_alt: 561.1] </font>\n";

    #[test]
    fn reads_the_three_families() {
        let log = FlightLog::parse(MINI.as_bytes(), "DJI_0001.SRT").unwrap();
        assert_eq!(log.records.len(), 2);
        // The first block's position of a log.
        let first = |text: &str| {
            let f = FlightLog::parse(text.as_bytes(), "x.SRT").unwrap().records[0]
                .fix
                .clone()
                .unwrap();
            (f.lat, f.lon, f.alt_m)
        };
        assert_eq!(first(MINI), (47.37, 8.54, Some(120.0)));
        let mavic2 = "1\r\n00:00:01,000 --> 00:00:02,000\r\n[latitude : 22.5] [longtitude : 113.9] [altitude: 98.5]\r\n";
        assert_eq!(first(mavic2), (22.5, 113.9, Some(98.5)));
        let p4 = "1\n00:00:00,000 --> 00:00:01,000\nHOME(8.5,47.3) 2017.08.05 14:11:51\nGPS(8.5432,47.3684,19) BAROMETER:64.3\nISO:100 Shutter:60 EV:0 Fnum:2.2\n";
        assert_eq!(first(p4), (47.3684, 8.5432, Some(64.3)));
        let pro = "1\n00:00:00,000 --> 00:00:00,033\nF/3.5, SS 1000, ISO 100, EV 0, GPS (8.1234, 47.1234, 19), D 12.3m, H 45.6m, HS 0.0m/s\n";
        assert_eq!(first(pro), (47.1234, 8.1234, Some(45.6)));
    }

    #[test]
    fn interpolates_and_refuses_a_log_of_another_video() {
        let log = FlightLog::parse(MINI.as_bytes(), "DJI_0001.SRT").unwrap();
        let t = log.track(&[0.0, 0.0165, 0.05]).unwrap();
        let mid = t[1].clone().unwrap();
        assert!((mid.lat - 47.37005).abs() < 1e-9 && (mid.alt_m.unwrap() - 120.5).abs() < 1e-9);
        assert_eq!(t[2].as_ref().unwrap().lat, 47.3701);
        let e = log.track(&[0.0, 30.0]).unwrap_err();
        assert!(
            e.contains("DJI_0001.SRT") && e.contains("frame 1 is at 30.0 s"),
            "{e}"
        );
        assert!(log.check_duration(0.066).is_ok());
        let e = log.check_duration(61.0).unwrap_err();
        assert!(e.contains("the video is 61.0 s long"), "{e}");
    }

    #[test]
    fn names_what_is_wrong_with_a_bad_log() {
        let e = FlightLog::parse(b"hello\nworld\n", "x.SRT").unwrap_err();
        assert!(e.contains("x.SRT") && e.contains("timing line"), "{e}");
        let no_fix = "1\n00:00:00,000 --> 00:00:01,000\n[latitude: 0.0] [longitude: 0.0]\n";
        let e = FlightLog::parse(no_fix.as_bytes(), "y.SRT").unwrap_err();
        assert!(e.contains("none of its 1 blocks"), "{e}");
        assert!(
            FlightLog::parse(b"", "z.SRT")
                .unwrap_err()
                .contains("no subtitle blocks")
        );
    }
}
