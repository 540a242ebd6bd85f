#!/usr/bin/env bash
# A masked run on one scene with ground truth (images/ and gt/): every image
# gets a mask (COLMAP's layout, MASKS/NAME.png), white but for the masked
# image, whose left half is black; rgm reconstruct --ImageReader.mask_path
# then runs, and the table says how many of that image's keypoints fall in
# the masked half (0 expected), how many images registered and the model's
# AUC@5, beside an unmasked run of the same scene. A benchmark: it prints
# figures.
#
#   scripts/mask_benchmark.sh SCENE [MASKED_IMAGE] [OUT] [extra rgm reconstruct options...]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SCENE="$(cd "${1:?usage: scripts/mask_benchmark.sh SCENE [MASKED_IMAGE] [OUT] [rgm options...]}" && pwd)"
NAME="$(basename "$SCENE")"
MASKED="${2:-$(cd "$SCENE/images" && ls | sort | sed -n 2p)}"
OUT="${3:-$ROOT/benchmark_results/mask-$NAME}"
shift $(( $# >= 3 ? 3 : $# ))
RGM="${RGM:-$ROOT/build/rgm}"
[ -x "$RGM" ] || "$ROOT/scripts/build.sh" rgm >/dev/null
rm -rf "$OUT"
mkdir -p "$OUT/masks"
# The masks: PNG written by the standard library alone (the image sizes read from the files' headers).
python3 - "$SCENE/images" "$OUT/masks" "$MASKED" <<'PY'
import os, struct, sys, zlib
src, dst, masked = sys.argv[1:4]
def size(path):
    data = open(path, 'rb').read()
    if data[:8] == b'\x89PNG\r\n\x1a\n':
        return struct.unpack('>II', data[16:24])
    i = 2
    while i < len(data):
        marker, length = data[i + 1], struct.unpack('>H', data[i + 2:i + 4])[0]
        if marker in (0xC0, 0xC1, 0xC2, 0xC3):
            h, w = struct.unpack('>HH', data[i + 5:i + 9])
            return w, h
        i += 2 + length
    raise SystemExit(path + ': no image size found')
def png(path, w, h, black_left):
    row = bytes([0]) + bytes([0] * (w // 2 if black_left else 0) + [255] * (w - (w // 2 if black_left else 0)))
    raw = row * h
    chunk = lambda t, d: struct.pack('>I', len(d)) + t + d + struct.pack('>I', zlib.crc32(t + d) & 0xffffffff)
    open(path, 'wb').write(b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', struct.pack('>IIBBBBB', w, h, 8, 0, 0, 0, 0)) +
                           chunk(b'IDAT', zlib.compress(raw, 6)) + chunk(b'IEND', b''))
for name in sorted(os.listdir(src)):
    w, h = size(os.path.join(src, name))
    png(os.path.join(dst, name + '.png'), w, h, name == masked)
PY
common=(--ImageReader.single_camera 1 "$@")
auc5() { "$RGM" eval sfm --model_path "$1" --gt_path "$SCENE/gt" 2>&1 | sed -n 's#.*AUC@5/10/20: \([0-9.]*\).*#\1#p' | head -1; }
# keypoints DB NAME: "in the left half / all" of that image's keypoints.
keypoints() { python3 - "$1" "$2" <<'PY'
import sqlite3, struct, sys
db = sqlite3.connect(sys.argv[1])
iid, cam = db.execute('SELECT image_id, camera_id FROM images WHERE name = ?', (sys.argv[2],)).fetchone()
w = db.execute('SELECT width FROM cameras WHERE camera_id = ?', (cam,)).fetchone()[0]
rows, cols, data = db.execute('SELECT rows, cols, data FROM keypoints WHERE image_id = ?', (iid,)).fetchone()
xs = [struct.unpack_from('<f', data, 4 * (r * cols))[0] for r in range(rows)]
print(f'{sum(x < w / 2 for x in xs)} / {rows}')
PY
}
for run in plain masked; do
  extra=()
  [ $run = masked ] && extra=(--ImageReader.mask_path "$OUT/masks")
  echo "==> $run" >&2
  "$RGM" reconstruct --image_path "$SCENE/images" --workspace_path "$OUT/$run" "${common[@]}" "${extra[@]}" \
    > "$OUT/$run.log" 2>&1 || { echo "mask_benchmark: $run failed, log $OUT/$run.log" >&2; exit 1; }
done
reg() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(f\"{d['registered_images']}/{d['images']}\")" "$1/report.json"; }
{
  echo "# $NAME: $MASKED with its left half masked"
  echo
  echo "$("$RGM" --version 2>&1 | head -1), $(date -u +%Y-%m-%d); options: ${common[*]}"
  echo
  echo "| run | $MASKED keypoints in the left half / all | registered | model AUC@5 |"
  echo "| --- | --- | --- | --- |"
  for run in plain masked; do
    echo "| $run | $(keypoints "$OUT/$run/database.db" "$MASKED") | $(reg "$OUT/$run") | $(auc5 "$OUT/$run/sparse/0") |"
  done
} > "$OUT/table.md"
cat "$OUT/table.md"
