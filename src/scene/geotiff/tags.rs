//! The TIFF structure of a GeoTIFF: the header, the tags, the GeoKeys and the sample layout.

use super::*;

/// Full-range BT.601 (JFIF), as libjpeg decodes it.
pub(super) fn ycbcr_to_rgb(y: u8, cb: u8, cr: u8) -> [u8; 3] {
    let (y, cb, cr) = (f64::from(y), f64::from(cb) - 128.0, f64::from(cr) - 128.0);
    let q = |v: f64| v.round().clamp(0.0, 255.0) as u8;
    [
        q(y + 1.402 * cr),
        q(y - 0.344_136 * cb - 0.714_136 * cr),
        q(y + 1.772 * cb),
    ]
}

/// What [`check_header`] reads from the file's header and an IFD itself.
pub(super) struct Header {
    pub(super) width: u32,
    pub(super) height: u32,
    /// Byte offset of the in-place PhotometricInterpretation SHORT.
    pub(super) photometric_at: Option<u64>,
    /// BigTIFF, little-endian.
    big: bool,
    pub(super) le: bool,
}

/// Checks the signature, that the header and IFD 0's entries lie inside the file, and reads
/// the image size.
pub(super) fn check_header(r: &mut Ranged, file: &str) -> Result<Header, GeoTiffError> {
    let len = r.len();
    let failed = |e: String| GeoTiffError::Decode {
        file: file.into(),
        detail: format!("reading the header: {e}"),
    };
    let head = r
        .bytes_at(0, len.min(16) as usize)
        .map_err(failed)?
        .unwrap_or_default();
    let sigs: [&[u8]; 4] = [b"II*\0", b"MM\0*", b"II+\0", b"MM\0+"];
    let Some(sig) = sigs
        .iter()
        .find(|s| head.starts_with(&s[..head.len().min(4)]))
    else {
        return Err(GeoTiffError::NotTiff {
            file: file.into(),
            detail: "no II*/MM* signature".into(),
        });
    };
    if head.is_empty() {
        return Err(GeoTiffError::NotTiff {
            file: file.into(),
            detail: "empty file".into(),
        });
    }
    let big = sig[2] == b'+' || sig[3] == b'+';
    let le = sig[0] == b'I';
    let need = if big { 16 } else { 8 };
    if head.len() < need {
        return Err(GeoTiffError::Truncated {
            file: file.into(),
            at: format!("the header ({} of {need} bytes)", head.len()),
        });
    }
    let off = if big {
        uint(&head[8..16], le)
    } else {
        uint(&head[4..8], le)
    };
    let h = Header {
        width: 0,
        height: 0,
        photometric_at: None,
        big,
        le,
    };
    h.ifd(r, file, off, "IFD 0")
}

/// An unsigned integer of `b.len()` bytes.
fn uint(b: &[u8], le: bool) -> u64 {
    let n = b.len();
    b.iter().enumerate().fold(0u64, |acc, (i, &v)| {
        let shift = if le { i } else { n - 1 - i };
        acc | (u64::from(v) << (8 * shift))
    })
}

impl Header {
    /// The size and PhotometricInterpretation offset of the IFD at byte `off` (`label` names
    /// it), checking that its entries lie inside the file.
    pub(super) fn ifd(
        &self,
        r: &mut Ranged,
        file: &str,
        off: u64,
        label: &str,
    ) -> Result<Header, GeoTiffError> {
        let (big, le, len) = (self.big, self.le, r.len());
        let truncated = || GeoTiffError::Truncated {
            file: file.into(),
            at: format!("{label} (at byte {off}, the file has {len} bytes)"),
        };
        let mut get = |at: u64, n: usize| -> Result<u64, GeoTiffError> {
            match r.bytes_at(at, n) {
                Ok(Some(b)) => Ok(uint(&b, le)),
                Ok(None) => Err(truncated()),
                Err(e) => Err(GeoTiffError::Decode {
                    file: file.into(),
                    detail: format!("reading {label}: {e}"),
                }),
            }
        };
        // Entries: tag u16, type u16, count u32|u64, value u32|u64 (SHORT/LONG values in place).
        let (count_len, entry_len, value_at) = if big { (8, 20, 12) } else { (2, 12, 8) };
        let n = get(off, count_len)?;
        let entries = off.checked_add(count_len as u64);
        let bytes = entries.and_then(|e| n.checked_mul(entry_len).map(|b| (e, b)));
        match bytes {
            Some((e, b)) if e.checked_add(b).is_some_and(|end| end <= len) => {}
            _ => return Err(truncated()),
        }
        let mut dims = [None, None];
        let mut photometric_at = None;
        for i in 0..n {
            let e = off + count_len as u64 + i * entry_len;
            let (tag, typ) = (get(e, 2)?, get(e + 2, 2)?);
            if tag == 256 || tag == 257 {
                let v = match typ {
                    3 => Some(get(e + value_at, 2)?),
                    4 => Some(get(e + value_at, 4)?),
                    16 => Some(get(e + value_at, 8)?),
                    _ => None,
                };
                dims[usize::from(tag == 257)] = v.map(|v| v.min(u64::from(u32::MAX)) as u32);
            }
            if tag == 262 && typ == 3 {
                photometric_at = Some(e + value_at);
            }
        }
        match dims {
            [Some(width), Some(height)] => Ok(Header {
                width,
                height,
                photometric_at,
                big,
                le,
            }),
            _ => Err(GeoTiffError::Decode {
                file: file.into(),
                detail: format!("{label} has no ImageWidth/ImageLength"),
            }),
        }
    }
}

/// Maps a `tiff` error: end of file → Truncated at `what`, anything else → Decode.
pub(super) fn tiff_error(e: TiffError, file: &str, what: &str, len: u64) -> GeoTiffError {
    match e {
        TiffError::IoError(io) if io.kind() == ErrorKind::UnexpectedEof => {
            GeoTiffError::Truncated {
                file: file.into(),
                at: format!("{what} (the file has {len} bytes)"),
            }
        }
        e => GeoTiffError::Decode {
            file: file.into(),
            detail: format!("{what}: {e}"),
        },
    }
}

/// Tag access with errors mapped to [`GeoTiffError`].
pub(super) struct Tags<'a, 'b> {
    pub(super) dec: &'a mut Decoder<Ranged<'b>>,
    pub(super) file: &'a str,
    pub(super) len: u64,
}

impl Tags<'_, '_> {
    pub(super) fn err(&self, e: TiffError, tag: Tag) -> GeoTiffError {
        tiff_error(e, self.file, &format!("tag {tag:?}"), self.len)
    }

    pub(super) fn f64s(&mut self, tag: Tag) -> Result<Option<Vec<f64>>, GeoTiffError> {
        match self.dec.find_tag(tag) {
            Ok(None) => Ok(None),
            Ok(Some(v)) => v.into_f64_vec().map(Some).map_err(|e| self.err(e, tag)),
            Err(e) => Err(self.err(e, tag)),
        }
    }

    pub(super) fn u64s(&mut self, tag: Tag) -> Result<Option<Vec<u64>>, GeoTiffError> {
        match self.dec.find_tag(tag) {
            Ok(None) => Ok(None),
            Ok(Some(v)) => v.into_u64_vec().map(Some).map_err(|e| self.err(e, tag)),
            Err(e) => Err(self.err(e, tag)),
        }
    }

    pub(super) fn u16s(&mut self, tag: Tag) -> Result<Option<Vec<u16>>, GeoTiffError> {
        Ok(self
            .u64s(tag)?
            .map(|v| v.into_iter().map(|x| x as u16).collect()))
    }

    pub(super) fn ascii(&mut self, tag: Tag) -> Result<Option<String>, GeoTiffError> {
        match self.dec.find_tag(tag) {
            Ok(None) => Ok(None),
            Ok(Some(v)) => Ok(v.into_string().ok()),
            Err(e) => Err(self.err(e, tag)),
        }
    }
}

/// GeoKeys → CRS, ModelTransformation or Tiepoint + PixelScale → origin and pixel size.
pub(super) fn read_georef(t: &mut Tags) -> Result<Georef, GeoTiffError> {
    let file = t.file;
    let missing = |detail: &str| GeoTiffError::MissingGeoref {
        file: file.into(),
        detail: detail.into(),
    };
    let rotated = |detail: String| GeoTiffError::Rotated {
        file: file.into(),
        detail,
    };
    let keys = t
        .u16s(Tag::GeoKeyDirectoryTag)?
        .ok_or_else(|| missing("no GeoKeyDirectoryTag (34735), so no CRS"))?;
    // Header [version, revision, minor, count], then [key, location, count, value] entries;
    // the keys used here are SHORTs stored in place (location 0).
    let key = |id: u16| {
        keys.get(4..)?
            .chunks_exact(4)
            .find(|e| e[0] == id && e[1] == 0)
            .map(|e| e[3])
    };
    let unsupported = |code: u16, kind: &str| GeoTiffError::UnsupportedCrs {
        file: file.into(),
        epsg: (code != USER_DEFINED).then_some(u32::from(code)),
        crs: if code == USER_DEFINED {
            format!("user-defined {kind} CRS, no EPSG code")
        } else {
            format!("EPSG {code}")
        },
    };
    let crs = match (
        key(KEY_PROJECTED_CS_TYPE),
        key(KEY_GEOGRAPHIC_TYPE),
        key(KEY_MODEL_TYPE),
    ) {
        (Some(p), _, _) => {
            Crs::from_epsg(u32::from(p)).ok_or_else(|| unsupported(p, "projected"))?
        }
        (None, Some(g), m) if m != Some(1) => {
            Crs::from_epsg(u32::from(g)).ok_or_else(|| unsupported(g, "geographic"))?
        }
        (None, _, Some(1)) => return Err(unsupported(USER_DEFINED, "projected")),
        _ => return Err(missing("GeoKeys name no projected or geographic CRS")),
    };

    let (mut origin, pixel) = if let Some(m) = t.f64s(Tag::ModelTransformationTag)? {
        if m.len() < 8 {
            return Err(missing("ModelTransformationTag has fewer than 8 values"));
        }
        // Row-major 4×4: x = m0·i + m1·j + m3, y = m4·i + m5·j + m7.
        if m[1] != 0.0 || m[4] != 0.0 {
            return Err(rotated(format!(
                "ModelTransformationTag shear terms {} and {}",
                m[1], m[4]
            )));
        }
        ([m[3], m[7]], [m[0], -m[5]])
    } else {
        let tie = t.f64s(Tag::ModelTiepointTag)?;
        let scale = t.f64s(Tag::ModelPixelScaleTag)?;
        match (tie, scale) {
            (Some(tp), Some(s)) if tp.len() >= 6 && s.len() >= 2 => {
                // Tiepoint (I, J, K, X, Y, Z): raster (I, J) is at map (X, Y).
                ([tp[3] - tp[0] * s[0], tp[4] + tp[1] * s[1]], [s[0], s[1]])
            }
            (Some(tp), None) if tp.len() > 6 => {
                return Err(missing(
                    "only ground control points (no ModelPixelScaleTag); warp with gdalwarp",
                ));
            }
            _ => {
                return Err(missing(
                    "no ModelTransformationTag, or ModelTiepointTag with ModelPixelScaleTag",
                ));
            }
        }
    };
    if !(pixel[0] > 0.0 && pixel[1] > 0.0) {
        return Err(rotated(format!(
            "not north-up: pixel size {} × {}",
            pixel[0], -pixel[1]
        )));
    }
    if key(KEY_RASTER_TYPE) == Some(RASTER_PIXEL_IS_POINT) {
        // The tiepoint is the centre of pixel (0, 0); GDAL shifts it to the corner.
        origin[0] -= 0.5 * pixel[0];
        origin[1] += 0.5 * pixel[1];
    }
    if !origin.iter().chain(&pixel).all(|v| v.is_finite()) {
        return Err(missing("non-finite origin or pixel size"));
    }
    Ok(Georef { crs, origin, pixel })
}

/// Checks compression and sample layout before decoding.
pub(super) fn read_layout(t: &mut Tags) -> Result<Layout, GeoTiffError> {
    let file = t.file;
    let unsupported = |detail: String| GeoTiffError::UnsupportedSampleFormat {
        file: file.into(),
        detail,
    };
    check_compression(t)?;
    let spp = t
        .u16s(Tag::SamplesPerPixel)?
        .and_then(|v| v.first().copied())
        .unwrap_or(1);
    let spp = usize::from(spp.max(1));
    let bits = t.u16s(Tag::BitsPerSample)?.unwrap_or_else(|| vec![1]);
    let format = t.u16s(Tag::SampleFormat)?.unwrap_or_else(|| vec![1]);
    let photometric = t
        .u16s(Tag::PhotometricInterpretation)?
        .and_then(|v| v.first().copied());
    let fmt_name = match format.first() {
        Some(2) => "signed integer",
        Some(3) => "floating-point",
        _ => "unsigned integer",
    };
    if bits.iter().any(|&b| b != 8) || format.iter().any(|&f| f != 1) {
        let b = bits.iter().copied().max().unwrap_or(0);
        return Err(unsupported(if photometric == Some(3) {
            format!("{b}-bit palette indices; convert with gdal_translate -expand rgb")
        } else {
            format!(
                "{b}-bit {fmt_name} samples without a colour map; \
                 convert with gdal_translate -ot Byte -scale"
            )
        }));
    }
    let colour = colour_model(t, photometric, spp)?;
    // The decoder returns all samples of MINISBLACK but only the colour samples of RGB and
    // YCbCr, plus an alpha extra sample if it is the first.
    let out = match colour {
        Colour::Palette(_) => spp,
        _ => usize::from(
            t.dec
                .colortype()
                .map_err(|e| unsupported(format!("{e}")))?
                .num_samples(),
        ),
    };
    let as_grey =
        matches!(colour, Colour::Palette(_)) || (matches!(colour, Colour::Rgb) && out < spp);
    let colour_samples = if matches!(colour, Colour::Rgb | Colour::YCbCr) {
        3
    } else {
        1
    };
    if spp < colour_samples {
        return Err(unsupported(format!(
            "{spp} samples per pixel for a {colour_samples}-sample colour model"
        )));
    }
    // ExtraSamples describe the last samples; GDAL's COLORINTERP metadata overrides them.
    let extra = t.u16s(Tag::ExtraSamples)?.unwrap_or_default();
    let gdal_md = t
        .ascii(Tag::Unknown(TAG_GDAL_METADATA))?
        .unwrap_or_default();
    let out = if as_grey { spp } else { out };
    let alpha = (colour_samples..out).find_map(|s| {
        let tagged = s
            .checked_sub(spp.saturating_sub(extra.len()))
            .and_then(|k| extra.get(k).copied());
        let is_alpha = match gdal_colorinterp(&gdal_md, s) {
            Some(ci) => ci.eq_ignore_ascii_case("alpha"),
            None => matches!(tagged, Some(1 | 2)),
        };
        is_alpha.then_some((s, tagged == Some(1)))
    });
    Ok(Layout {
        colour,
        spp: out,
        alpha,
        as_grey,
    })
}

/// Refuses a compression this build of `tiff` does not decode, naming it.
fn check_compression(t: &mut Tags) -> Result<(), GeoTiffError> {
    let compression = t
        .u16s(Tag::Compression)?
        .and_then(|v| v.first().copied())
        .unwrap_or(1);
    // None, LZW, JPEG, deflate (2 codes), PackBits: what this build of `tiff` decodes.
    if ![1, 5, 7, 8, 32946, 32773].contains(&compression) {
        let name = match compression {
            6 => "old-style JPEG",
            34887 => "LERC",
            34925 => "LZMA",
            50000 => "ZSTD",
            50001 => "WebP",
            50002 => "JPEG XL",
            2..=4 => "CCITT fax",
            _ => "unknown",
        };
        return Err(GeoTiffError::UnsupportedCompression {
            file: t.file.into(),
            compression: format!("{name}, code {compression}"),
        });
    }
    Ok(())
}

/// The colour model of `photometric` (PhotometricInterpretation) with `spp` samples a pixel;
/// a palette's map read.
fn colour_model(
    t: &mut Tags,
    photometric: Option<u16>,
    spp: usize,
) -> Result<Colour, GeoTiffError> {
    let file = t.file;
    let unsupported = |detail: String| GeoTiffError::UnsupportedSampleFormat {
        file: file.into(),
        detail,
    };
    Ok(match photometric {
        Some(0 | 1) if spp >= 3 => Colour::Rgb,
        Some(0 | 1) => Colour::Grey,
        Some(2) => Colour::Rgb,
        Some(6) => Colour::YCbCr,
        Some(3) => {
            let map = t
                .u16s(Tag::ColorMap)?
                .filter(|m| m.len() == 3 * 256)
                .ok_or_else(|| unsupported("palette image without a 256-entry ColorMap".into()))?;
            Colour::Palette(
                (0..256)
                    .map(|i| [0, 256, 512].map(|c| (map[c + i] >> 8) as u8))
                    .collect(),
            )
        }
        other => {
            let name = match other {
                Some(4) => "transparency mask",
                Some(5) => "CMYK",
                Some(8..=10) => "CIE L*a*b*",
                _ => "unknown",
            };
            return Err(unsupported(format!(
                "photometric interpretation {} ({name}); convert with gdal_translate -expand rgb \
                 or to RGB",
                other.map_or("missing".into(), |p| p.to_string())
            )));
        }
    })
}

/// The COLORINTERP GDAL recorded for a sample in its GDAL_METADATA XML, if any.
fn gdal_colorinterp(xml: &str, sample: usize) -> Option<&str> {
    let needle = format!("sample=\"{sample}\" role=\"colorinterp\">");
    let start = xml.find(&needle)? + needle.len();
    let end = xml[start..].find('<')?;
    Some(xml[start..start + end].trim())
}

/// Checks that every strip or tile lies inside the file, naming the first that does not.
pub(super) fn check_chunks(t: &mut Tags) -> Result<(), GeoTiffError> {
    let (offsets, counts, what) = match t.dec.get_chunk_type() {
        ChunkType::Strip => (Tag::StripOffsets, Tag::StripByteCounts, "strip"),
        ChunkType::Tile => (Tag::TileOffsets, Tag::TileByteCounts, "tile"),
    };
    let (Some(offs), Some(counts)) = (t.u64s(offsets)?, t.u64s(counts)?) else {
        return Ok(()); // the decoder reports missing tags
    };
    let len = t.len;
    for (i, (&o, &c)) in offs.iter().zip(&counts).enumerate() {
        if o.saturating_add(c) > len {
            return Err(GeoTiffError::Truncated {
                file: t.file.into(),
                at: format!(
                    "{what} {i} (0-based) of {} (bytes {o}..{}, the file has {len} bytes)",
                    offs.len(),
                    o.saturating_add(c)
                ),
            });
        }
    }
    Ok(())
}
