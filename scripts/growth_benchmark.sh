#!/usr/bin/env bash
# Growing a model and localising against it, on one scene with ground truth
# (a folder with images/ and gt/, as scripts/benchmark.sh takes):
#   (a) rgm reconstruct on every image (the single run);
#   (b) rgm reconstruct on the first two thirds of the images (by name), the
#       workspace copied aside, then the last third added and the run repeated:
#       the model extended;
#   (c) rgm localize of the last third against the copy of (b)'s two-thirds
#       model, evaluated with rgm eval localize (pair AUC of the queries with
#       the model's images);
# each with model AUC@5, registered images and the map stage's seconds
# (report.json). Writes OUT/table.md and every workspace and log under OUT
# (default: benchmark_results/growth-SCENE_NAME). A benchmark: it prints figures.
#
#   scripts/growth_benchmark.sh SCENE [OUT] [extra rgm reconstruct options...]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SCENE="$(cd "${1:?usage: scripts/growth_benchmark.sh SCENE [OUT] [rgm options...]}" && pwd)"
NAME="$(basename "$SCENE")"
OUT="${2:-$ROOT/benchmark_results/growth-$NAME}"
shift $(( $# >= 2 ? 2 : 1 ))
EXTRA=("$@")
RGM="${RGM:-$ROOT/build/rgm}"
[ -x "$RGM" ] || "$ROOT/scripts/build.sh" rgm >/dev/null
rm -rf "$OUT"
mkdir -p "$OUT/part/images" "$OUT/queries"
mapfile -t NAMES < <(cd "$SCENE/images" && ls | sort)
N=${#NAMES[@]}
KEEP=$(( (2 * N + 2) / 3 ))
for ((k = 0; k < N; ++k)); do
  if (( k < KEEP )); then ln -s "$SCENE/images/${NAMES[k]}" "$OUT/part/images/${NAMES[k]}"
  else ln -s "$SCENE/images/${NAMES[k]}" "$OUT/queries/${NAMES[k]}"; fi
done
COMMON=(--ImageReader.single_camera 1 "${EXTRA[@]}")

# field REPORT KEY: a number of report.json (nested keys joined by '.').
field() { python3 -c "import json,sys; d=json.load(open(sys.argv[1]))
for k in sys.argv[2].split('.'): d=d.get(k, {}) if isinstance(d, dict) else {}
print(d if d != {} else '-')" "$1" "$2"; }
auc5() { "$RGM" eval sfm --model_path "$1" --gt_path "$SCENE/gt" 2>&1 | sed -n 's#.*AUC@5/10/20: \([0-9.]*\).*#\1#p' | head -1; }
row() {  # label workspace seconds
  local ws="$2"
  printf "| %s | %s/%s | %s | %s | %s |\n" "$1" "$(field "$ws/report.json" registered_images)" \
    "$(field "$ws/report.json" images)" "$(auc5 "$ws/sparse/0")" "$(field "$ws/report.json" stage_seconds.mapper)" "$3"
}
timed() {  # log cmd...: runs, prints its wall seconds
  local log="$1"; shift
  local t0; t0=$(date +%s.%N)
  "$@" > "$log" 2>&1 || { echo "growth_benchmark: failed, log $log" >&2; tail -5 "$log" >&2; exit 1; }
  python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.1f}')" "$t0" "$(date +%s.%N)"
}

echo "==> (a) every image" >&2
t_full=$(timed "$OUT/full.log" "$RGM" reconstruct --image_path "$SCENE/images" --workspace_path "$OUT/full" "${COMMON[@]}")
echo "==> (b) the first $KEEP of $N images" >&2
t_part=$(timed "$OUT/part.log" "$RGM" reconstruct --image_path "$OUT/part/images" --workspace_path "$OUT/part/ws" "${COMMON[@]}")
cp -a "$OUT/part/ws" "$OUT/part/ws_two_thirds"
for f in "$OUT/queries"/*; do ln -s "$(readlink "$f")" "$OUT/part/images/$(basename "$f")"; done
echo "==> (b) the other $(( N - KEEP )) added, rerun" >&2
t_grow=$(timed "$OUT/grow.log" "$RGM" reconstruct --image_path "$OUT/part/images" --workspace_path "$OUT/part/ws" "${COMMON[@]}")
{
  echo "# $NAME: a model grown by its last third, and that third localised"
  echo
  echo "$("$RGM" --version 2>&1 | head -1), $(date -u +%Y-%m-%d), $(nproc) cores; options: ${COMMON[*]}"
  echo
  echo "| run | registered | model AUC@5 (pairs of all images) | map stage s | run s |"
  echo "| --- | --- | --- | --- | --- |"
  row "all $N images" "$OUT/full" "$t_full"
  row "first $KEEP" "$OUT/part/ws_two_thirds" "$t_part"
  row "grown by $(( N - KEEP ))" "$OUT/part/ws" "$t_grow"
  echo
  echo "Extended: $(grep -h 'model 0 extended' "$OUT/grow.log" | sed 's/^\[[^]]*\] //')"
} > "$OUT/table.md"
if "$RGM" localize -h >/dev/null 2>&1; then
  echo "==> (c) the last $(( N - KEEP )) localised against the first $KEEP" >&2
  t_loc=$(timed "$OUT/localize.log" "$RGM" localize --workspace_path "$OUT/part/ws_two_thirds" \
    --image_path "$OUT/queries" --output_path "$OUT/poses.txt" "${EXTRA[@]}")
  "$RGM" eval localize --poses "$OUT/poses.txt" --model_path "$OUT/part/ws_two_thirds/sparse/0" \
    --gt_path "$SCENE/gt" > "$OUT/localize_eval.txt" 2>&1
  {
    echo
    echo "Localised $(( N - KEEP )) queries in ${t_loc} s ($(python3 -c "print(f'{$t_loc/$(( N - KEEP )):.1f}')") s per query, model loading included):"
    echo
    sed 's/^\[[^]]*\] //' "$OUT/localize_eval.txt" | sed 's/^/    /'
  } >> "$OUT/table.md"
fi
cat "$OUT/table.md"
