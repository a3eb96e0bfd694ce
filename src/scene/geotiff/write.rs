//! Writes an RGB image as a north-up GeoTIFF (deflate, horizontal predictor), the inverse of
//! [`read`](super::read): for synthetic galleries and tests, so that the reader sees the tags
//! GDAL writes (ModelPixelScale, ModelTiepoint, a GeoKey directory naming the EPSG code).

use super::{
    Crs, Georef, KEY_GEOGRAPHIC_TYPE, KEY_MODEL_TYPE, KEY_PROJECTED_CS_TYPE, KEY_RASTER_TYPE,
    MODEL_GEOGRAPHIC, MODEL_PROJECTED, RASTER_PIXEL_IS_AREA,
};
use image::RgbImage;
use std::io::Cursor;
use tiff::encoder::{Compression, DeflateLevel, TiffEncoder, colortype};
use tiff::tags::{Predictor, Tag};

/// The GeoTIFF of `img` georeferenced by `g`.
pub fn write(img: &RgbImage, g: &Georef) -> Result<Vec<u8>, String> {
    let epsg = u16::try_from(g.crs.epsg()).map_err(|_| format!("EPSG {}", g.crs.epsg()))?;
    let (model, cs_key) = match g.crs {
        Crs::Wgs84 => (MODEL_GEOGRAPHIC, KEY_GEOGRAPHIC_TYPE),
        Crs::WebMercator | Crs::Utm(_) => (MODEL_PROJECTED, KEY_PROJECTED_CS_TYPE),
    };
    // Header (version 1, revision 1.0, 3 keys), then each key: id, location 0 (the value is in
    // place), count 1, value.
    let keys: [u16; 16] = [
        1,
        1,
        0,
        3,
        KEY_MODEL_TYPE,
        0,
        1,
        model,
        KEY_RASTER_TYPE,
        0,
        1,
        RASTER_PIXEL_IS_AREA,
        cs_key,
        0,
        1,
        epsg,
    ];
    let e = |e: tiff::TiffError| e.to_string();
    let mut out = Cursor::new(Vec::new());
    let mut enc = TiffEncoder::new(&mut out)
        .map_err(e)?
        .with_compression(Compression::Deflate(DeflateLevel::Fast))
        .with_predictor(Predictor::Horizontal);
    let mut im = enc
        .new_image::<colortype::RGB8>(img.width(), img.height())
        .map_err(e)?;
    let d = im.encoder();
    d.write_tag(Tag::ModelPixelScaleTag, &[g.pixel[0], g.pixel[1], 0.0][..])
        .map_err(e)?;
    d.write_tag(
        Tag::ModelTiepointTag,
        &[0.0, 0.0, 0.0, g.origin[0], g.origin[1], 0.0][..],
    )
    .map_err(e)?;
    d.write_tag(Tag::GeoKeyDirectoryTag, &keys[..]).map_err(e)?;
    im.write_data(img.as_raw()).map_err(e)?;
    Ok(out.into_inner())
}
