#!/usr/bin/env bash
# Wall time against COLMAP 4's CPU SIFT pipeline, several runs, interleaved
# so that the machine's drift falls on both alike. Per round and scene:
#   - COLMAP 4 SIFT: feature_extractor, exhaustive_matcher, mapper (one
#     camera, SIMPLE_RADIAL, every core), as scripts/benchmark.sh runs it;
#   - rgm reconstruct with the same camera settings, its mapper COLMAP 4's
#     (--colmap_path, what a user who has COLMAP 4 runs);
#   - rgm reconstruct with the default colmap (3.8 on Debian 12).
# Each model measured against the scene's gt/ (rgm eval sfm). Writes
# OUT/speed.tsv (one line per run) and OUT/speed.md (a table per scene:
# seconds of each run, the ratios, AUC@5, registered images). A benchmark,
# not a test: it prints figures.
#
#   scripts/speed_benchmark.sh OUT RUNS SCENE [SCENE...]   (COLMAP4=PATH, else colmap-4.2 on PATH;
#                                                          RGM_OPTIONS: extra rgm reconstruct options;
#                                                          FIRST_RUN=K: runs K.. appended to OUT's)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${1:?usage: scripts/speed_benchmark.sh OUT RUNS SCENE [SCENE...]}"
RUNS="${2:?usage: scripts/speed_benchmark.sh OUT RUNS SCENE [SCENE...]}"
shift 2
[ "$#" -ge 1 ] || { echo "speed_benchmark: no scene given" >&2; exit 1; }
COLMAP4="${COLMAP4:-$(command -v colmap-4.2 || true)}"
[ -n "$COLMAP4" ] || { echo "speed_benchmark: no COLMAP 4 (set COLMAP4, or scripts/install_colmap.sh 4.2)" >&2; exit 1; }
RGM="${RGM:-$ROOT/build/rgm}"
[ -x "$RGM" ] || "$ROOT/scripts/build.sh" rgm >/dev/null
read -r -a EXTRA <<< "${RGM_OPTIONS:-}"
THREADS="$(nproc)"
mkdir -p "$OUT"
TSV="$OUT/speed.tsv"
FIRST_RUN="${FIRST_RUN:-1}"  # FIRST_RUN=K: number the runs from K and append to OUT/speed.tsv (runs added later)
if [ "$FIRST_RUN" = 1 ] || [ ! -f "$TSV" ]; then printf "scene\trun\tpipeline\tseconds\tregistered\timages\tauc5\n" > "$TSV"; fi

timed() {  # timed LOG CMD...: seconds of CMD (its output to LOG), or fails
  local start end
  start="$(date +%s.%N)"
  "${@:2}" >> "$1" 2>&1 || { echo "speed_benchmark: failed (log: $1)" >&2; tail -5 "$1" >&2; return 1; }
  end="$(date +%s.%N)"
  python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.2f}')" "$start" "$end"
}
measure() {  # measure MODEL GT: "registered images auc5"
  local model="$1"
  [ -n "$model" ] || { echo "0 0 0"; return; }
  "$RGM" eval sfm --model_path "$model" --gt_path "$2" --report_path "$model.eval.json" > /dev/null 2>&1 || { echo "0 0 0"; return; }
  python3 -c "import json, sys; r = json.load(open(sys.argv[1])); print(r['registered_images'], r['images'], round(r['auc5'], 2))" "$model.eval.json"
}

for run in $(seq "$FIRST_RUN" $((FIRST_RUN + RUNS - 1))); do
  for scene in "$@"; do
    scene="$(cd "$scene" && pwd)"; name="$(basename "$scene")"
    W="$OUT/$name/run$run"; rm -rf "$W"; mkdir -p "$W/sift4/sparse"
    echo "==> $name, run $run" >&2
    db="$W/sift4/database.db"
    s1="$(timed "$W/sift4.log" "$COLMAP4" feature_extractor --database_path "$db" --image_path "$scene/images" \
      --ImageReader.single_camera 1 --ImageReader.camera_model SIMPLE_RADIAL \
      --FeatureExtraction.use_gpu 0 --FeatureExtraction.num_threads "$THREADS")"
    s2="$(timed "$W/sift4.log" "$COLMAP4" exhaustive_matcher --database_path "$db" \
      --FeatureMatching.use_gpu 0 --FeatureMatching.num_threads "$THREADS")"
    s3="$(timed "$W/sift4.log" "$COLMAP4" mapper --database_path "$db" --image_path "$scene/images" \
      --output_path "$W/sift4/sparse")"
    sift="$(python3 -c "import sys; print(f'{sum(map(float, sys.argv[1:])):.2f}')" "$s1" "$s2" "$s3")"
    printf "%s\t%s\tCOLMAP 4 SIFT\t%s\t%s\n" "$name" "$run" "$sift" "$(measure "$("$ROOT/scripts/largest_model.sh" "$W/sift4/sparse")" "$scene/gt" | tr ' ' '\t')" >> "$TSV"
    for variant in rgm_colmap4 rgm; do
      colmap_option=()
      [ "$variant" = rgm_colmap4 ] && colmap_option=(--colmap_path "$COLMAP4")
      s="$(timed "$W/$variant.log" "$RGM" reconstruct --image_path "$scene/images" --workspace_path "$W/$variant" \
        --ImageReader.single_camera 1 --ImageReader.camera_model SIMPLE_RADIAL "${colmap_option[@]}" "${EXTRA[@]}")"
      label="rgm, COLMAP 4's mapper"; [ "$variant" = rgm ] && label="rgm, colmap $(colmap help 2>&1 | sed -n 's/^COLMAP \([0-9.]*\).*/\1/p' | head -1)'s mapper"
      printf "%s\t%s\t%s\t%s\t%s\n" "$name" "$run" "$label" "$s" "$(measure "$W/$variant/sparse/0" "$scene/gt" | tr ' ' '\t')" >> "$TSV"
    done
  done
done

python3 - "$TSV" > "$OUT/speed.md" <<'PY'
import collections, sys
rows = [l.rstrip("\n").split("\t") for l in open(sys.argv[1])][1:]
by = collections.OrderedDict()
for scene, run, pipe, secs, reg, n, auc in rows:
    by.setdefault(scene, collections.OrderedDict()).setdefault(pipe, []).append((float(secs), reg, n, auc))
print("| scene | pipeline | seconds per run | ratio to COLMAP 4 SIFT per run | registered | AUC@5 per run |")
print("|---|---|---|---|---|---|")
for scene, pipes in by.items():
    sift = [r[0] for r in pipes.get("COLMAP 4 SIFT", [])]
    for pipe, runs in pipes.items():
        ratio = " / ".join(f"{r[0] / s:.2f}x" for r, s in zip(runs, sift)) if pipe != "COLMAP 4 SIFT" else "–"
        print(f"| {scene} | {pipe} | {' / '.join(f'{r[0]:.1f}' for r in runs)} | {ratio} | "
              f"{' / '.join(f'{r[1]}/{r[2]}' for r in runs)} | {' / '.join(r[3] for r in runs)} |")
PY
cat "$OUT/speed.md"
