#!/usr/bin/env bash
# COLMAP's camera centres for the caliterra photos (a reference for `bench --suite real`): Debian's
# colmap 3.8 (BSD-3-Clause), run outside uavloc's code, on the CPU. Writes
# tests/data/caliterra/colmap_centres.json: each photo's centre in COLMAP's frame (arbitrary
# similarity), which the bench aligns to uavloc's by Umeyama.
# Usage: bash scripts/colmap_caliterra.sh [IMAGES_DIR]   (default: ../shared/data/caliterra/images)
set -euo pipefail
cd "$(dirname "$0")/.."
images=${1:-../shared/data/caliterra/images}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export QT_QPA_PLATFORM=offscreen
colmap feature_extractor --database_path "$work/db.db" --image_path "$images" \
  --ImageReader.camera_model SIMPLE_RADIAL --ImageReader.single_camera 1 \
  --SiftExtraction.use_gpu 0 --SiftExtraction.num_threads 2
colmap sequential_matcher --database_path "$work/db.db" --SiftMatching.use_gpu 0 \
  --SiftMatching.num_threads 2 --SequentialMatching.overlap 10
mkdir -p "$work/sparse" "$work/txt"
colmap mapper --database_path "$work/db.db" --image_path "$images" --output_path "$work/sparse" \
  --Mapper.num_threads 2
colmap model_converter --input_path "$work/sparse/0" --output_path "$work/txt" --output_type TXT
mkdir -p tests/data/caliterra
python3 - "$work/txt/images.txt" tests/data/caliterra/colmap_centres.json <<'PY'
import json, sys
def centre(q, t):
    w, x, y, z = q
    r = [[1 - 2*(y*y + z*z), 2*(x*y - z*w), 2*(x*z + y*w)],
         [2*(x*y + z*w), 1 - 2*(x*x + z*z), 2*(y*z - x*w)],
         [2*(x*z - y*w), 2*(y*z + x*w), 1 - 2*(x*x + y*y)]]
    return [-sum(r[j][i] * t[j] for j in range(3)) for i in range(3)]
lines = [l for l in open(sys.argv[1]) if not l.startswith("#")]
out = {}
for l in lines[0::2]:
    v = l.split()
    if len(v) < 10:
        continue
    out[v[9]] = [round(c, 6) for c in centre(list(map(float, v[1:5])), list(map(float, v[5:8])))]
doc = {"source": "COLMAP 3.8 (Debian), SIMPLE_RADIAL, one camera, sequential matching (overlap 10), CPU",
       "photos": "shared/data/caliterra/images (CC0 1.0)", "centres": dict(sorted(out.items()))}
json.dump(doc, open(sys.argv[2], "w"), indent=1)
print(f"{len(out)} photos registered by COLMAP -> {sys.argv[2]}")
PY
