#!/usr/bin/env python3
"""GDAL's answers for the photo worlds' GeoTIFFs (tests/photo.rs checks uavloc against them):
writes FOLDER/gdal.json with, for each .tif in FOLDER, its centre in WGS 84 (gdalinfo's
cornerCoordinates.center through gdaltransform), the mean of band 1 (gdalinfo -stats) and the values of band 1 (`gdallocationinfo
-wgs84`, the pixel containing the point) at 49 points on a 7 x 7 grid of 40 m about the centre.
Needs Debian's gdal-bin; python3's standard library only.

  python3 scripts/photo_gdal.py tests/data/spacenet
"""
import json
import math
import subprocess
import sys
from pathlib import Path


def run(*args, stdin=None):
    return subprocess.run(args, input=stdin, capture_output=True, text=True, check=True).stdout


def main(folder):
    folder = Path(folder)
    out = {"gdal": run("gdalinfo", "--version").strip(), "files": {}}
    for tif in sorted(folder.glob("*.tif")):
        info = json.loads(run("gdalinfo", "-json", "-nomd", "-stats", str(tif)))
        cx, cy = info["cornerCoordinates"]["center"]
        srs = "EPSG:" + info["stac"]["proj:epsg"].__str__()
        lon, lat = map(float, run("gdaltransform", "-s_srs", srs, "-t_srs", "EPSG:4326",
                                  stdin=f"{cx} {cy}\n").split()[:2])
        points = []
        for j in range(-3, 4):
            for i in range(-3, 4):
                e, n = 40.0 * i, 40.0 * j
                plat = lat + n / 111_132.954
                plon = lon + e / (111_319.49 * math.cos(math.radians(lat)))
                v = run("gdallocationinfo", "-valonly", "-wgs84", str(tif), repr(plon), repr(plat))
                first = v.split()
                if first:
                    points.append({"lat": plat, "lon": plon, "band1": float(first[0])})
        mean = info["bands"][0]["mean"]
        out["files"][tif.name] = {"center": {"lat": lat, "lon": lon}, "band1_mean": mean,
                                  "points": points}
    (folder / "gdal.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"{folder / 'gdal.json'}: {len(out['files'])} files")


if __name__ == "__main__":
    main(sys.argv[1])
