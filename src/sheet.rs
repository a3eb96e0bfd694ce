//! Contact sheets: thumbnails on a grid, for looking at scenes and candidates at a glance.

use image::{Rgb, RgbImage, imageops};

/// Thumbnails of `images` (each fitted into `thumb`×`thumb`) on a grid of `cols` columns, on a
/// dark background; images flagged `true` get a yellow frame.
pub fn contact_sheet(images: &[(RgbImage, bool)], thumb: u32, cols: u32) -> RgbImage {
    let pad = 4;
    let cols = cols.max(1);
    let rows = (images.len() as u32).div_ceil(cols).max(1);
    let cell = thumb + 2 * pad;
    let mut out = RgbImage::from_pixel(cols * cell, rows * cell, Rgb([24, 24, 28]));
    for (k, (img, mark)) in images.iter().enumerate() {
        let (cx, cy) = ((k as u32 % cols) * cell, (k as u32 / cols) * cell);
        if *mark {
            for y in cy..cy + cell {
                for x in cx..cx + cell {
                    out.put_pixel(x, y, Rgb([240, 200, 40]));
                }
            }
        }
        let scale = f64::from(thumb) / f64::from(img.width().max(img.height()).max(1));
        let (w, h) = (
            ((f64::from(img.width()) * scale) as u32).max(1),
            ((f64::from(img.height()) * scale) as u32).max(1),
        );
        let t = imageops::resize(img, w, h, imageops::FilterType::Triangle);
        let (ox, oy) = (cx + pad + (thumb - w) / 2, cy + pad + (thumb - h) / 2);
        imageops::replace(&mut out, &t, i64::from(ox), i64::from(oy));
    }
    out
}
