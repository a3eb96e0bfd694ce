#!/usr/bin/env bash
# Makes tests/data/qgis/{ortho,dtm,buildings}.tif: an 800 m square of QGIS's 3D test data (Debian's
# qgis source package 3.22.16+dfsg-1, tests/testdata/3d: an RGB orthophoto at 2 m, a terrain model
# and building outlines of a village near Taunton, in OSGB 1936 / British National Grid; GPL-2+,
# the `Files: *` stanza of the package's debian/copyright), warped by GDAL (Debian's gdal-bin,
# outside the project's code) into UTM 30N (EPSG:32630) about 492063 E 5656551 N:
#   ortho.tif      the RGB orthophoto, 2 m a pixel (bilinear);
#   dtm.tif        the terrain model, 8-bit, one metre a grey level as in QGIS's file, 2 m a pixel;
#   buildings.tif  the building outlines rasterised at 0.5 m, 6 m high (the data give no heights).
# and gdal.json, GDAL's answers for them (scripts/photo_gdal.py). `uavloc bench --suite photo`
# flies over them (synth's photo world with terrain and buildings).
set -euo pipefail
cd "$(dirname "$0")/.."
export GDAL_PAM_ENABLED=NO # no .aux.xml side files
OUT=tests/data/qgis
ORIG=qgis_3.22.16+dfsg.orig.tar.xz
SHA256=81dc07a63dde1bbbeea3703e1e23f4e8858a5e001a67cdaae98180b65af3c976
TE="491663 5656151 492463 5656951"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
curl -sSfL -o "$tmp/$ORIG" "http://deb.debian.org/debian/pool/main/q/qgis/$ORIG"
echo "$SHA256  $tmp/$ORIG" | sha256sum -c --quiet
tar -xJf "$tmp/$ORIG" -C "$tmp" --wildcards '*/tests/testdata/3d/*'
src=$(echo "$tmp"/qgis-*/tests/testdata/3d)
mkdir -p "$OUT"
co=(-co COMPRESS=DEFLATE -co TILED=YES -co BLOCKXSIZE=256 -co BLOCKYSIZE=256)
gdalwarp -q -overwrite -t_srs EPSG:32630 -te $TE -tr 2 2 -r bilinear "${co[@]}" "$src/rgb.tif" "$OUT/ortho.tif"
gdalwarp -q -overwrite -srcnodata None -dstnodata None -t_srs EPSG:32630 -te $TE -tr 2 2 -r bilinear -ot Byte \
  "${co[@]}" "$src/dtm.tif" "$OUT/dtm.tif"
ogr2ogr -t_srs EPSG:32630 "$tmp/buildings.shp" "$src/buildings.shp"
gdal_rasterize -q -burn 6 -init 0 -te $TE -tr 0.5 0.5 -ot Byte "${co[@]}" "$tmp/buildings.shp" "$OUT/buildings.tif"
python3 scripts/photo_gdal.py "$OUT"
ls -l "$OUT"
