#!/usr/bin/env bash
# Makes the GeoTIFF test fixtures in tests/data/geotiff/ and their expected georeferencing in
# tests/data/geotiff/expected.json. Needs GDAL's command-line tools (Debian: apt-get install gdal-bin) and
# python3 (standard library only). The images are synthetic: a gradient, a checkerboard and three
# coloured squares, so the output is the same on every run with the same GDAL version.
set -euo pipefail
cd "$(dirname "$0")/.."
F=tests/data/geotiff
W="$F/work"
rm -rf "$W"
mkdir -p "$W"
export GDAL_PAM_ENABLED=NO # no .aux.xml side files

# --- 1. Raw 96x80 patterns (ENVI raw + .hdr, which GDAL reads) -------------------------------
python3 - "$W" <<'PY'
import sys
out = sys.argv[1]
W, H = 96, 80
# 16x16 squares; no band is 0 anywhere outside ZERO, so GDAL's per-band nodata masks and
# "all bands are nodata" agree.
SQUARES = [((8, 8), (240, 16, 16)), ((40, 32), (16, 240, 16)), ((72, 56), (16, 16, 240))]
ZERO = (64, 0, 96, 24)  # x0, y0, x1, y1: all-zero region of the "zero" variant

def rgb(x, y):
    for (sx, sy), c in SQUARES:
        if sx <= x < sx + 16 and sy <= y < sy + 16:
            return c
    r = 16 + round(x * 223 / (W - 1))
    g = 16 + round(y * 223 / (H - 1))
    b = 64 + ((x // 8 + y // 8) % 2) * 96
    return (r, g, b)

def write(name, bands, zero=False, uint16=False):
    data = bytearray()
    for y in range(H):
        for x in range(W):
            px = list(rgb(x, y))
            if bands == 4:
                px.append((2 * (x + y)) % 200 + 30)  # "NIR"
            if zero and ZERO[0] <= x < ZERO[2] and ZERO[1] <= y < ZERO[3]:
                px = [0] * bands
            for v in px:
                data += (v * 257).to_bytes(2, "little") if uint16 else bytes([v])
    open(f"{out}/{name}.bin", "wb").write(data)
    open(f"{out}/{name}.hdr", "w").write(
        "ENVI\nsamples = %d\nlines = %d\nbands = %d\nheader offset = 0\n"
        "file type = ENVI Standard\ndata type = %d\ninterleave = bip\nbyte order = 0\n"
        % (W, H, bands, 12 if uint16 else 1))

def write_palette(name):
    # A 16x15 grid of colours as entries 0..239; 253..255 are the squares' colours.
    table = [(16 + (i % 16) * 14, 16 + (i // 16) * 14, 128) for i in range(256)]
    table[253:256] = [c for _, c in SQUARES]
    data = bytearray()
    for y in range(H):
        for x in range(W):
            c = rgb(x, y)
            sq = [k for k, (_, sc) in enumerate(SQUARES) if sc == c]
            data.append(253 + sq[0] if sq else x * 16 // W + 16 * (y * 15 // H))  # < 240
    open(f"{out}/{name}.bin", "wb").write(data)
    entries = "".join('<Entry c1="%d" c2="%d" c3="%d" c4="255"/>' % c for c in table)
    open(f"{out}/{name}.vrt", "w").write(
        f'<VRTDataset rasterXSize="{W}" rasterYSize="{H}">\n'
        '<VRTRasterBand dataType="Byte" band="1" subClass="VRTRawRasterBand">\n'
        f"<ColorInterp>Palette</ColorInterp><ColorTable>{entries}</ColorTable>\n"
        f'<SourceFilename relativetoVRT="1">{name}.bin</SourceFilename>\n'
        f"<ImageOffset>0</ImageOffset><PixelOffset>1</PixelOffset><LineOffset>{W}</LineOffset>\n"
        "</VRTRasterBand>\n</VRTDataset>\n")

write_palette("palette")
write("rgb", 3)
write("rgb_zero", 3, zero=True)
write("rgbn", 4)
write("rgb16", 3, uint16=True)
PY

T="gdal_translate -q -of GTiff"
# ENVI bands have no colour interpretation; without this GDAL writes 3 bands as MINISBLACK.
C="-colorinterp red,green,blue"
RGB="$W/rgb.bin"

# --- 2. Good files ---------------------------------------------------------------------------
# UTM 32N (near Munich), 0.5 m pixels, deflate, 32x32 tiles.
$T $C -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 \
  -co COMPRESS=DEFLATE -co TILED=YES -co BLOCKXSIZE=32 -co BLOCKYSIZE=32 "$RGB" "$F/utm32n_deflate_tiled.tif"
# UTM 33S (Angola), non-square 0.3 x 0.25 m pixels, LZW, 16-row strips.
$T $C -a_srs EPSG:32733 -a_ullr 310000 9030000 310028.8 9029980 \
  -co COMPRESS=LZW -co BLOCKYSIZE=16 "$RGB" "$F/utm33s_lzw_striped.tif"
# Geographic WGS84, 5e-6 degree pixels, JPEG in YCbCr (the usual JPEG-in-TIFF layout).
$T $C -a_srs EPSG:4326 -a_ullr 11.5 48.1 11.50048 48.0996 \
  -co COMPRESS=JPEG -co PHOTOMETRIC=YCBCR -co JPEG_QUALITY=90 "$RGB" "$F/wgs84_jpeg.tif"
# Web Mercator RGBA: the alpha band is the nodata mask of the zero region (alpha 0 there).
$T $C -a_srs EPSG:3857 -a_ullr 1280000 6125000 1280072 6124940 -a_nodata 0 \
  "$W/rgb_zero.bin" "$W/webmerc_nodata.tif"
$T -b 1 -b 2 -b 3 -b mask -colorinterp red,green,blue,alpha -co ALPHA=YES -a_nodata none \
  -co COMPRESS=DEFLATE \
  "$W/webmerc_nodata.tif" "$F/webmerc_rgba.tif"
# UTM 32N RGB with GDAL_NODATA=0 and an all-zero region.
$T $C -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -a_nodata 0 -co COMPRESS=DEFLATE \
  "$W/rgb_zero.bin" "$F/utm32n_nodata.tif"
# UTM 32N, 4 bands R,G,B,NIR, none of them alpha, three ways:
# - PHOTOMETRIC=RGB: RGB + ExtraSamples=0 (unspecified);
# - GDAL's default for 4 uninterpreted Byte bands: PHOTOMETRIC=RGB + ExtraSamples=2 (alpha!),
#   overridden by COLORINTERP=Undefined items in the GDAL_METADATA tag (42112);
# - PHOTOMETRIC=MINISBLACK: grey + 3 unspecified extra samples.
$T -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -co COMPRESS=DEFLATE \
  -co PHOTOMETRIC=RGB "$W/rgbn.bin" "$F/utm32n_4band.tif"
$T -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -co COMPRESS=DEFLATE \
  "$W/rgbn.bin" "$F/utm32n_4band_gdaldefault.tif"
$T -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -co COMPRESS=DEFLATE \
  -co PHOTOMETRIC=MINISBLACK "$W/rgbn.bin" "$F/utm32n_4band_minisblack.tif"
# The same with horizontal differencing (PREDICTOR=2): the tiff crate needs a workaround.
$T -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -co COMPRESS=DEFLATE \
  -co PREDICTOR=2 -co PHOTOMETRIC=RGB "$W/rgbn.bin" "$F/utm32n_4band_predictor.tif"
# One grey band (the green channel) and an 8-bit palette image.
$T -b 2 -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -co COMPRESS=DEFLATE \
  "$RGB" "$F/utm32n_gray.tif"
$T -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -co COMPRESS=DEFLATE \
  "$W/palette.vrt" "$F/utm32n_palette.tif"
gdal_translate -q -expand rgb "$F/utm32n_palette.tif" "$W/palette_rgb.tif" # (not a VRT:
# gdallocationinfo reports the VRT source's raw indices)
# Cloud-optimised GeoTIFF with 32x32 tiles (GDAL warns that BLOCKSIZE should be >= 128 but
# honours it): GDAL adds 48x40 and 24x20 overviews (IFDs 1, 2).
gdal_translate -q -of COG $C -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 \
  -co BLOCKSIZE=32 -co COMPRESS=DEFLATE "$RGB" "$F/utm32n_cog.tif"
# PixelIsPoint: GDAL writes GTRasterTypeGeoKey=PixelIsPoint and moves the tiepoint to the
# centre of pixel (0,0), so readers must shift it back by half a pixel.
$T $C -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -mo AREA_OR_POINT=Point \
  -co COMPRESS=DEFLATE "$RGB" "$F/utm32n_point.tif"

# --- 3. Bad files ----------------------------------------------------------------------------
# Rotated/sheared geotransform: GDAL writes ModelTransformationTag.
$T -of VRT -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 "$RGB" "$W/rot.vrt"
sed -i 's|<GeoTransform>.*</GeoTransform>|<GeoTransform>690000, 0.5, 0.05, 5335040, 0.05, -0.5</GeoTransform>|' "$W/rot.vrt"
$T -co COMPRESS=DEFLATE "$W/rot.vrt" "$F/rotated.tif"
# Lambert-93 (EPSG:2154): not a CRS the reader supports.
$T $C -a_srs EPSG:2154 -a_ullr 650000 6860040 650048 6860000 -co COMPRESS=DEFLATE "$RGB" "$F/lambert93.tif"
# 16-bit RGB.
$T $C -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -co COMPRESS=DEFLATE \
  "$W/rgb16.bin" "$F/uint16.tif"
# ZSTD compression, which the reader's build of the tiff crate does not decode.
$T $C -a_srs EPSG:32632 -a_ullr 690000 5335040 690048 5335000 -co COMPRESS=ZSTD "$RGB" "$F/zstd.tif"
# A good file cut in half.
SIZE=$(wc -c < "$F/utm33s_lzw_striped.tif")
head -c $((SIZE / 2)) "$F/utm33s_lzw_striped.tif" > "$F/truncated.tif"

# --- 4. expected.json from gdalinfo -json, gdallocationinfo and gdaltransform -------------------
python3 - "$F" <<'PY'
import json, re, subprocess, sys
F = sys.argv[1]
GOOD = {
    "utm32n_deflate_tiled.tif": {},
    "utm33s_lzw_striped.tif": {},
    "wgs84_jpeg.tif": {"lossy": True},
    "webmerc_rgba.tif": {"invalid_rect": [64, 0, 96, 24]},
    "utm32n_nodata.tif": {"invalid_rect": [64, 0, 96, 24]},
    "utm32n_4band.tif": {},
    "utm32n_4band_gdaldefault.tif": {},
    "utm32n_4band_minisblack.tif": {},
    "utm32n_4band_predictor.tif": {},
    "utm32n_gray.tif": {},
    "utm32n_palette.tif": {},
    "utm32n_cog.tif": {},
    "utm32n_point.tif": {},
}
PIXELS = {"red": [16, 16], "green": [48, 40], "blue": [80, 64], "checker": [28, 60]}

def run(*args):
    return subprocess.run(args, check=True, capture_output=True, text=True).stdout

out = {}
for name, extra in GOOD.items():
    path = f"{F}/{name}"
    info = json.loads(run("gdalinfo", "-json", path))
    epsg = re.findall(r'ID\["EPSG",(\d+)\]', info["coordinateSystem"]["wkt"])[-1]
    md = info.get("metadata", {}).get("", {})
    e = {
        "width": info["size"][0],
        "height": info["size"][1],
        "epsg": int(epsg),
        "geotransform": info["geoTransform"],
        "bands": len(info["bands"]),
        "band_colors": [b.get("colorInterpretation") for b in info["bands"]],
        "area_or_point": md.get("AREA_OR_POINT"),
        "compression": info.get("metadata", {}).get("IMAGE_STRUCTURE", {}).get("COMPRESSION"),
        "overviews": len(info["bands"][0].get("overviews", [])),
        "corner_coordinates": info["cornerCoordinates"],
        # lon, lat of upperLeft, lowerLeft, lowerRight, upperRight, upperLeft
        "wgs84_extent": info["wgs84Extent"]["coordinates"][0],
        "pixels": {},
    }
    for label, (x, y) in PIXELS.items():
        # Palette: the colours, through an expanded copy.
        query = f"{F}/work/palette_rgb.tif" if "palette" in name else path
        vals = run("gdallocationinfo", "-valonly", query, str(x), str(y)).split()
        # lon, lat of the pixel's centre (gdaltransform reads pixel/line from the file).
        lonlat = subprocess.run(["gdaltransform", "-t_srs", "EPSG:4326", path], check=True,
                                input=f"{x + 0.5} {y + 0.5}\n", capture_output=True,
                                text=True).stdout.split()[:2]
        e["pixels"][label] = {"xy": [x, y], "values": [int(float(v)) for v in vals],
                              "lonlat": [float(v) for v in lonlat]}
    e.update(extra)
    out[name] = e
out["_bad"] = {
    "rotated.tif": "Rotated",
    "lambert93.tif": "UnsupportedCrs",
    "uint16.tif": "UnsupportedSampleFormat",
    "truncated.tif": "Truncated",
    "zstd.tif": "UnsupportedCompression",
}
with open(f"{F}/expected.json", "w") as f:
    json.dump(out, f, indent=1)
    f.write("\n")
PY

rm -rf "$W"
gdalinfo --version > "$F/GDAL_VERSION"
ls -l "$F"
