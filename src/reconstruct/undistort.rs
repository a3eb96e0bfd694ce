//! A distorted frame resampled into the pinhole image of the same focal length and principal
//! point, for the stages that assume a pinhole (plane-sweep densification, the VGGT engine).
//! Where the pinhole image looks outside the frame (pincushion lenses, `k1 > 0`, at the corners)
//! the frame's edge pixels are repeated.

use super::pose::Intrinsics;
use crate::raster::bilinear;
use image::{Rgb, RgbImage};

/// `img`, taken through `intr`, as a pinhole camera `intr.without_distortion()` would see it.
pub fn undistort(img: &RgbImage, intr: &Intrinsics) -> RgbImage {
    if intr.radial.is_none() {
        return img.clone();
    }
    RgbImage::from_fn(img.width(), img.height(), |u, v| {
        let x = (f64::from(u) + 0.5 - intr.cx) / intr.f;
        let y = (f64::from(v) + 0.5 - intr.cy) / intr.f;
        let (xd, yd) = intr.radial.distort(x, y);
        let c = bilinear(img, intr.cx + intr.f * xd, intr.cy + intr.f * yd);
        Rgb(c.map(|c| (c * 255.0).round().clamp(0.0, 255.0) as u8))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Radial;
    use nalgebra::Vector2;

    #[test]
    fn straight_lines_come_out_straight() {
        // A grid of dark lines seen through a barrel lens bends; undistorted, each line's pixels
        // lie where the pinhole camera projects it.
        let intr = Intrinsics {
            radial: Radial { k1: -0.2, k2: 0.05 },
            ..Intrinsics::from_hfov(320, 240, 70.0)
        };
        let line_at = |x: f64| (x * 4.0).fract().abs() < 0.04;
        let img = RgbImage::from_fn(320, 240, |u, v| {
            let p = intr.normalize(&Vector2::new(f64::from(u) + 0.5, f64::from(v) + 0.5));
            Rgb(if line_at(p.x + 2.0) { [0; 3] } else { [255; 3] })
        });
        let pinhole = intr.without_distortion();
        // (dark pixels, those off every straight line by more than 2 px) of an image.
        let straightness = |img: &RgbImage| {
            let (mut dark, mut off_line) = (0, 0);
            for v in (0..240).step_by(7) {
                for u in (0..320).filter(|&u| img.get_pixel(u, v).0[0] < 64) {
                    dark += 1;
                    let uv = Vector2::new(f64::from(u) + 0.5, f64::from(v) + 0.5);
                    let off = ((pinhole.normalize(&uv).x + 2.0) * 4.0).fract();
                    if off.min(1.0 - off) > 0.04 + 4.0 * 2.0 / pinhole.f {
                        off_line += 1;
                    }
                }
            }
            (dark, off_line)
        };
        let (dark, off_line) = straightness(&undistort(&img, &intr));
        assert!(
            dark > 300 && off_line == 0,
            "{dark} dark, {off_line} off the lines"
        );
        let (dark, off_line) = straightness(&img);
        assert!(
            dark > 300 && off_line > dark / 4,
            "distorted: {off_line} of {dark} off"
        );
        // A pinhole frame is returned as it is.
        assert_eq!(undistort(&img, &pinhole), img);
    }
}
