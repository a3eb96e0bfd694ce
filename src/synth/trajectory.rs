//! The clip's cameras: an orbit or a flyover over the world, and the point they look at.

use super::{SynthConfig, Trajectory, World, noise};
use crate::camera::{Camera, Vec3};
use crate::geo;

/// The cameras of the clip.
pub(super) fn trajectory(w: &World, cfg: &SynthConfig) -> Vec<Camera> {
    let n = cfg.frames;
    let lerp = |a: f64, b: f64, s: f64| a + (b - a) * s;
    let r = |k: i64| noise::hash(cfg.seed ^ 0x7a7, k, 0);
    let cam = |c: Vec3, h: f64, p: f64| Camera {
        radial: cfg.distortion.unwrap_or_default(),
        ..Camera::new(
            cfg.width,
            cfg.height,
            cfg.hfov_deg,
            c,
            geo::normalize_deg(h),
            p.clamp(30.0, 60.0),
            0.0,
        )
    };
    match cfg.trajectory {
        Trajectory::Orbit => {
            // Target: the tallest building near the centre.
            let target = w
                .building_tops
                .iter()
                .filter(|t| t.0.hypot(t.1) < w.size_m() * 0.2)
                .max_by(|a, b| a.2.total_cmp(&b.2))
                .copied()
                .unwrap_or((0.0, 0.0, 0.0));
            let start = r(1) * 360.0;
            (0..n)
                .map(|k| {
                    let s = k as f64 / (n - 1) as f64;
                    let ang = (start + 360.0 * k as f64 / n as f64).to_radians();
                    let [r0, r1] = cfg.orbit_radius_m.unwrap_or([200.0, 130.0]);
                    let radius = lerp(r0, r1, s);
                    let alt = lerp(cfg.alt_start_m, cfg.alt_end_m, s);
                    let c = [
                        target.0 + radius * ang.sin(),
                        target.1 + radius * ang.cos(),
                        alt + w.ground(target.0, target.1),
                    ];
                    let (dx, dy) = (target.0 - c[0], target.1 - c[1]);
                    let pitch = (alt - target.2 / 2.0)
                        .atan2(dx.hypot(dy))
                        .to_degrees()
                        .clamp(35.0, 60.0);
                    cam(c, geo::heading_deg(dx, dy), pitch)
                })
                .collect()
        }
        Trajectory::Flyover => {
            let heading0 = r(2) * 360.0;
            let curvature = (r(3) - 0.5) * 2.0 / 400.0;
            let pitch = 30.0 + 30.0 * r(4);
            let length = 240.0;
            let alt_mid = (cfg.alt_start_m + cfg.alt_end_m) / 2.0;
            let ahead = alt_mid / pitch.to_radians().tan();
            // Integrate the arc from its middle, then move it back by the look-ahead distance.
            let ds = length / (n - 1) as f64;
            let mut pts = vec![(0.0, 0.0, heading0)];
            for k in 1..n {
                let (x, y, h) = pts[k - 1];
                let hr = h.to_radians();
                pts.push((
                    x + ds * hr.sin(),
                    y + ds * hr.cos(),
                    h + (curvature * ds).to_degrees(),
                ));
            }
            let (mx, my, mh) = pts[n / 2];
            let back = (mh.to_radians().sin() * ahead, mh.to_radians().cos() * ahead);
            pts.iter()
                .enumerate()
                .map(|(k, &(x, y, h))| {
                    let alt =
                        lerp(cfg.alt_start_m, cfg.alt_end_m, k as f64 / (n - 1) as f64).min(220.0);
                    let (x, y) = (x - mx - back.0, y - my - back.1);
                    cam([x, y, alt + w.ground(0.0, 0.0)], h, pitch)
                })
                .collect()
        }
    }
}

/// Mean ground point of the frames' optical axes (on the terrain, by a few fixed-point steps).
pub(super) fn look_centroid(w: &World, cams: &[Camera]) -> [f64; 2] {
    let mut s = [0.0, 0.0];
    for c in cams {
        let mut g = 0.0;
        let mut p = [c.center[0], c.center[1]];
        for _ in 0..4 {
            let t = (c.center[2] - g) / (-c.forward[2]).max(1e-3);
            p = [
                c.center[0] + c.forward[0] * t,
                c.center[1] + c.forward[1] * t,
            ];
            g = w.ground(p[0], p[1]);
        }
        s[0] += p[0];
        s[1] += p[1];
    }
    s.map(|v| v / cams.len() as f64)
}
