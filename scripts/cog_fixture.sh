#!/usr/bin/env bash
# Makes tests/data/cog/caliterra_cog.tif, the Cloud-Optimized GeoTIFF of tests/cog.rs, with
# Debian's GDAL (gdal-bin, outside the project's code): one caliterra photo (CC0, OpenDroneMap
# odm_data_caliterra) laid north-up in UTM 14N at 0.1 m a pixel, JPEG (YCbCr) in 128-pixel
# tiles with GDAL's automatic overviews; then GDAL's own answers (sizes, pixel values at
# chosen UTM points, in the full image and in each overview) into tests/data/cog/gdal.json.
set -euo pipefail
cd "$(dirname "$0")/.."
src=${1:-../shared/data/caliterra/images/IMG_9360.jpg}
out=tests/data/cog/caliterra_cog.tif
gdal_translate -q -of COG -a_srs EPSG:32614 -a_ullr 586900 3338300 587000 3338225 \
  -co COMPRESS=JPEG -co QUALITY=85 -co BLOCKSIZE=128 "$src" "$out"
probe() { # level E N -> "r,g,b" of the pixel holding UTM (E, N) (level 0: the full image; k: overview k)
  local ovr=()
  [ "$1" -gt 0 ] && ovr=(-overview "$1")
  gdallocationinfo -valonly -geoloc "${ovr[@]}" "$out" "$2" "$3" | paste -sd,
}
{
  echo '{'
  echo '  "made_by": "scripts/cog_fixture.sh with '"$(gdalinfo --version | cut -d, -f1)"'",'
  echo '  "gdalinfo": '"$(gdalinfo -json "$out" | python3 -c 'import json,sys; d=json.load(sys.stdin); b=d["bands"][0]; print(json.dumps({"size": d["size"], "geoTransform": d["geoTransform"], "block": b["block"], "overviews": [o["size"] for o in b.get("overviews", [])]}))')"','
  echo '  "pixels": ['
  first=1
  for level in 0 1 2; do
    for en in "586920.03 3338277.51" "586950.05 3338262.49" "586980.07 3338247.53" "586933.01 3338232.55"; do
      set -- $en
      v=$(probe "$level" "$1" "$2")
      [ $first = 1 ] || echo ','
      first=0
      printf '    {"level": %s, "easting": %s, "northing": %s, "rgb": [%s]}' "$level" "$1" "$2" "$v"
    done
  done
  echo
  echo '  ]'
  echo '}'
} > tests/data/cog/gdal.json
ls -l "$out"
