//! Pixel sampling shared by the stages.

/// A pixel's colour in [0, 1] at continuous pixel coordinates, clamped into the image.
pub fn bilinear(img: &image::RgbImage, x: f64, y: f64) -> [f32; 3] {
    let (w, h) = (img.width() as f64, img.height() as f64);
    let fx = (x - 0.5).clamp(0.0, w - 1.0);
    let fy = (y - 0.5).clamp(0.0, h - 1.0);
    let (x0, y0) = (fx.floor() as u32, fy.floor() as u32);
    let (x1, y1) = (
        (x0 + 1).min(img.width() - 1),
        (y0 + 1).min(img.height() - 1),
    );
    let (ax, ay) = ((fx - f64::from(x0)) as f32, (fy - f64::from(y0)) as f32);
    let p = |x: u32, y: u32| img.get_pixel(x, y).0.map(|v| f32::from(v) / 255.0);
    let (a, b, c, d) = (p(x0, y0), p(x1, y0), p(x0, y1), p(x1, y1));
    std::array::from_fn(|k| {
        let top = a[k] + ax * (b[k] - a[k]);
        let bottom = c[k] + ax * (d[k] - c[k]);
        top + ay * (bottom - top)
    })
}
