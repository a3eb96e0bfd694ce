"""Makes the hand-made scene and result of tests/eval.rs (run once; outputs are committed).

Positions come from pyproj (PROJ 9.5.1), independently of uavloc: tile B is 64 m east of A and
C 2 km north in A's tangent plane; each estimate is its true position moved by a chosen UTM
offset, so every metric can be computed by hand (see tests/eval.rs)."""
import json
from PIL import Image
from pyproj import Transformer

A = (30.52151, 114.35712)
topo = Transformer.from_pipeline(
    "+proj=pipeline +step +proj=axisswap +order=2,1 +step +proj=unitconvert +xy_in=deg +xy_out=rad "
    f"+step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 +lat_0={A[0]} +lon_0={A[1]} +h_0=0")
def enu_to_ll(e, n):
    lat, lon, _ = topo.transform(e, n, 0.0, direction="INVERSE")
    return lat, lon
utm = Transformer.from_crs("EPSG:4326", "EPSG:32650", always_xy=True)
def utm_move(lat, lon, de, dn):
    x, y = utm.transform(lon, lat)
    lon2, lat2 = utm.transform(x + de, y + dn, direction="INVERSE")
    return lat2, lon2

tiles = []
for tid, (e, n) in [("A", (0, 0)), ("B", (64, 0)), ("C", (0, 2000))]:
    lat, lon = enu_to_ll(e, n)
    img = Image.new("RGB", (512, 512))
    img.putdata([((x * 7 + ord(tid) * 40) % 256, (y * 3) % 256, (x + y) % 256) for y in range(512) for x in range(512)])
    img.save(f"gallery/{tid}.png", optimize=True)
    tiles.append({"id": tid, "image": f"gallery/{tid}.png", "center": {"lat": lat, "lon": lon}, "meters_per_pixel": 0.25})

truth_en = [(-20, 10), (0, 30), (15, -5), (30, 20)]
truth_heading = [10.0, 350.0, 180.0, 90.0]
frames, gt = [], []
for i, (e, n) in enumerate(truth_en):
    Image.new("RGB", (64, 48), (40 * i, 100, 200 - 40 * i)).save(f"frames/{i:03}.jpg", quality=90)
    frames.append({"image": f"frames/{i:03}.jpg", "t": 0.5 * i})
    lat, lon = enu_to_ll(e, n)
    gt.append({"lat": lat, "lon": lon, "alt_m": 150.0, "heading_deg": truth_heading[i], "pitch_deg": 45.0, "roll_deg": 0.0})
scene = {"format": "uavloc-scene/1", "name": "handmade", "frames": frames, "camera": {"hfov_deg": 60.0},
         "gallery": {"kind": "tiles", "tiles": tiles}, "ground_truth": {"tile_id": "A", "frames": gt}}
json.dump(scene, open("scene.json", "w"), indent=2)

moves = [(0.3, 0.4), (2.4, 3.2), (12.0, 16.0), None]
est_heading = [12.0, 5.0, 170.0, None]
rf = []
for i, m in enumerate(moves):
    if m is None:
        rf.append({"image": frames[i]["image"], "lat": None, "lon": None, "heading_deg": None, "error": "not localized (hand-made)"})
        continue
    lat, lon = utm_move(gt[i]["lat"], gt[i]["lon"], *m)
    rf.append({"image": frames[i]["image"], "lat": lat, "lon": lon, "heading_deg": est_heading[i], "confidence": 0.9})
result = {"format": "uavloc-result/1", "scene": "handmade", "engine": "hand",
          "retrieval": [{"tile_id": "B", "score": 0.9}, {"tile_id": "A", "score": 0.8}, {"tile_id": "C", "score": 0.1}],
          "frames": rf, "timings_ms": {"total": 1.0}}
json.dump(result, open("result.json", "w"), indent=2)
