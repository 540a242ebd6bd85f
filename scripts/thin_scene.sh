#!/usr/bin/env bash
# A benchmark scene thinned to every K-th image (wider steps between views):
# OUT/images holds links to SCENE/images/* 0, K, 2K, ... (in name order) and
# OUT/gt the ground truth of those images only, for scripts/benchmark.sh.
#   scripts/thin_scene.sh SCENE K OUT
set -euo pipefail
SCENE="$(cd "${1:?usage: scripts/thin_scene.sh SCENE K OUT}" && pwd)"
K="${2:?usage: scripts/thin_scene.sh SCENE K OUT}"
OUT="${3:?usage: scripts/thin_scene.sh SCENE K OUT}"
[ -f "$SCENE/gt/images.txt" ] || { echo "thin_scene: $SCENE/gt/images.txt: no text model" >&2; exit 1; }
rm -rf "$OUT"
mkdir -p "$OUT/images" "$OUT/gt"
i=0
kept=()
for f in $(ls "$SCENE/images" | sort); do
  if [ $((i % K)) -eq 0 ]; then ln -s "$SCENE/images/$f" "$OUT/images/$f"; kept+=("$f"); fi
  i=$((i + 1))
done
cp "$SCENE/gt/cameras.txt" "$OUT/gt/cameras.txt"
: > "$OUT/gt/points3D.txt"
# images.txt: two lines an image (the pose, then its points); keep the kept names' pairs of lines.
python3 - "$SCENE/gt/images.txt" "$OUT/gt/images.txt" "${kept[@]}" <<'PY'
import sys
src, dst, keep = sys.argv[1], sys.argv[2], set(sys.argv[3:])
lines = open(src).read().split("\n")
out, k = [], 0
while k < len(lines):
    line = lines[k]
    if line.startswith("#") or not line.strip():
        if line.startswith("#"): out.append(line)
        k += 1
        continue
    if line.split()[-1] in keep: out += [line, lines[k + 1] if k + 1 < len(lines) else ""]
    k += 2
open(dst, "w").write("\n".join(out) + "\n")
PY
echo "thin_scene: ${#kept[@]} of $i images of $SCENE into $OUT"
