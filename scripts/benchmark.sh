#!/usr/bin/env bash
# Side-by-side benchmark on one scene (a folder with images/ and gt/, gt a
# COLMAP model of the true cameras), all on this machine, in one go:
#   (a) COLMAP 3.8's SIFT pipeline on CPU: feature_extractor, exhaustive_matcher,
#       mapper, bundle_adjuster;
#   (b) rgm reconstruct with the shipped model (same camera settings);
#   (c) the global path (rgm posegraph --triangulate) on both databases;
#   (d) where a COLMAP 4 is installed (colmap-4.2 on PATH, or COLMAP4=PATH;
#       INSTALL_COLMAP4=1 installs it with scripts/install_colmap.sh 4.2):
#       its global mapper (GLOMAP) and incremental mapper on copies of rgm's
#       database, and its own SIFT pipeline (extraction, exhaustive matching,
#       incremental and global mapping), timed the same way, and rgm
#       reconstruct again with --colmap_path COLMAP 4 (its mapper). COLMAP 4 is a
#       benchmark tool here, not a dependency of rgm. Its global mapper wants
#       focal-length priors: without EXIF ones, its view_graph_calibrator
#       runs first (as COLMAP's documentation advises), and its time counts.
# Writes OUT/table.md (markdown), OUT/recall.png (pair-pose recall curves)
# and every log, database and model under OUT (default:
# benchmark_results/SCENE_NAME). A benchmark, not a test: it prints figures.
#
#   scripts/benchmark.sh SCENE [OUT] [extra rgm reconstruct options...]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SCENE="${1:?usage: scripts/benchmark.sh SCENE [OUT] [rgm options...]}"
SCENE="$(cd "$SCENE" && pwd)"
NAME="$(basename "$SCENE")"
OUT="${2:-$ROOT/benchmark_results/$NAME}"
shift $(( $# >= 2 ? 2 : 1 ))
EXTRA=("$@")
[ -d "$SCENE/images" ] || { echo "benchmark: $SCENE/images: no such folder" >&2; exit 1; }
[ -f "$SCENE/gt/images.txt" ] || [ -f "$SCENE/gt/images.bin" ] || { echo "benchmark: $SCENE/gt: no COLMAP model" >&2; exit 1; }

"$ROOT/scripts/install_deps.sh"
"$ROOT/scripts/build.sh" rgm >/dev/null
RGM="$ROOT/build/rgm"
THREADS="$(nproc)"
rm -rf "$OUT"
mkdir -p "$OUT/sift/sparse" "$OUT/rgm"
TIMES="$OUT/times.tsv"
: > "$TIMES"

# run NAME CMD...: runs a stage under GNU time; records seconds and peak RSS (KiB).
run() {
  local name="$1"; shift
  echo "==> $name" >&2
  /usr/bin/time -f "%e %M" -o "$OUT/.time" "$@" >> "$OUT/$name.log" 2>&1 || {
    echo "benchmark: $name failed (log: $OUT/$name.log)" >&2; tail -5 "$OUT/$name.log" >&2; return 1; }
  read -r secs kib < "$OUT/.time"
  printf "%s\t%s\t%s\n" "$name" "$secs" "$kib" >> "$TIMES"
}

# (a) COLMAP SIFT, CPU, one camera for the scene.
DB_SIFT="$OUT/sift/database.db"
run sift_feature_extractor colmap feature_extractor --database_path "$DB_SIFT" --image_path "$SCENE/images" \
  --ImageReader.single_camera 1 --ImageReader.camera_model SIMPLE_RADIAL \
  --SiftExtraction.use_gpu 0 --SiftExtraction.num_threads "$THREADS"
run sift_exhaustive_matcher colmap exhaustive_matcher --database_path "$DB_SIFT" \
  --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$THREADS"
run sift_mapper colmap mapper --database_path "$DB_SIFT" --image_path "$SCENE/images" --output_path "$OUT/sift/sparse"
# The mapper's largest model.
SIFT_MODEL=""; best=-1
for m in "$OUT"/sift/sparse/*/; do
  [ -d "$m" ] || continue
  n="$(colmap model_analyzer --path "$m" 2>&1 | sed -n 's/.*Registered images: *\([0-9]*\).*/\1/p' | head -1)"
  if [ -n "$n" ] && [ "$n" -gt "$best" ]; then best="$n"; SIFT_MODEL="${m%/}"; fi
done
if [ -n "$SIFT_MODEL" ]; then
  run sift_bundle_adjuster colmap bundle_adjuster --input_path "$SIFT_MODEL" --output_path "$SIFT_MODEL"
fi

# (b) rgm reconstruct with the shipped model, the same camera settings.
run rgm_reconstruct "$RGM" reconstruct --image_path "$SCENE/images" --workspace_path "$OUT/rgm" \
  --ImageReader.single_camera 1 --ImageReader.camera_model SIMPLE_RADIAL "${EXTRA[@]}" || true
RGM_MODEL=""
[ -d "$OUT/rgm/sparse/0" ] && RGM_MODEL="$OUT/rgm/sparse/0"

# (c) the global path on both databases.
run sift_global "$RGM" posegraph --database_path "$DB_SIFT" --output_path "$OUT/sift_global" --triangulate \
  --image_path "$SCENE/images" || true
if [ -f "$OUT/rgm/database.db" ]; then
  run rgm_global "$RGM" posegraph --database_path "$OUT/rgm/database.db" --output_path "$OUT/rgm_global" \
    --triangulate --image_path "$SCENE/images" || true
fi

# (d) COLMAP 4 beside it.
COLMAP4="${COLMAP4:-$(command -v colmap-4.2 || true)}"
if [ -z "$COLMAP4" ] && [ "${INSTALL_COLMAP4:-0}" = 1 ]; then COLMAP4="$("$ROOT/scripts/install_colmap.sh" 4.2 | tail -1)"; fi
# Whether a database's cameras lack a focal-length prior (then GLOMAP needs view_graph_calibrator).
no_priors() { python3 -c "import sqlite3,sys; c=sqlite3.connect(sys.argv[1]); sys.exit(0 if c.execute('select count(*) from cameras where prior_focal_length=1').fetchone()[0]==0 else 1)" "$1"; }
glomap() {  # glomap TAG DB: view_graph_calibrator when needed (timed as TAG_calibrator), then global_mapper into OUT/TAG
  mkdir -p "$OUT/$1"
  if no_priors "$2"; then run "$1_calibrator" "$COLMAP4" view_graph_calibrator --database_path "$2" || true; fi
  run "$1" "$COLMAP4" global_mapper --database_path "$2" --image_path "$SCENE/images" --output_path "$OUT/$1" || true
}
if [ -n "$COLMAP4" ]; then
  echo "benchmark: COLMAP 4 from $COLMAP4" >&2
  if [ -f "$OUT/rgm/database.db" ]; then
    cp "$OUT/rgm/database.db" "$OUT/rgm_glomap.db"; cp "$OUT/rgm/database.db" "$OUT/rgm_c4mapper.db"
    glomap rgm_glomap "$OUT/rgm_glomap.db"
    mkdir -p "$OUT/rgm_c4mapper"
    run rgm_c4mapper "$COLMAP4" mapper --database_path "$OUT/rgm_c4mapper.db" --image_path "$SCENE/images" \
      --output_path "$OUT/rgm_c4mapper" || true
  fi
  # rgm as a user who has COLMAP 4 runs it: its mapper COLMAP 4's.
  run rgm4_reconstruct "$RGM" reconstruct --image_path "$SCENE/images" --workspace_path "$OUT/rgm4" \
    --ImageReader.single_camera 1 --ImageReader.camera_model SIMPLE_RADIAL --colmap_path "$COLMAP4" "${EXTRA[@]}" || true
  DB4="$OUT/sift4/database.db"
  mkdir -p "$OUT/sift4/sparse"
  run sift4_feature_extractor "$COLMAP4" feature_extractor --database_path "$DB4" --image_path "$SCENE/images" \
    --ImageReader.single_camera 1 --ImageReader.camera_model SIMPLE_RADIAL \
    --FeatureExtraction.use_gpu 0 --FeatureExtraction.num_threads "$THREADS"
  run sift4_exhaustive_matcher "$COLMAP4" exhaustive_matcher --database_path "$DB4" \
    --FeatureMatching.use_gpu 0 --FeatureMatching.num_threads "$THREADS"
  cp "$DB4" "$OUT/sift4_glomap.db"
  run sift4_mapper "$COLMAP4" mapper --database_path "$DB4" --image_path "$SCENE/images" --output_path "$OUT/sift4/sparse" || true
  glomap sift4_glomap "$OUT/sift4_glomap.db"
fi
# The largest model under a folder of numbered models (colmap's layout), or "".
largest() { "$ROOT/scripts/largest_model.sh" "$1"; }

# Measurements against the ground truth.
GT="$SCENE/gt"
"$RGM" eval pose --database_path "$DB_SIFT" --gt_path "$GT" --errors_path "$OUT/sift_pairs.csv" \
  --report_path "$OUT/sift_pose.json" > "$OUT/eval.log" 2>&1
[ -f "$OUT/rgm/database.db" ] && "$RGM" eval pose --database_path "$OUT/rgm/database.db" --gt_path "$GT" \
  --errors_path "$OUT/rgm_pairs.csv" --report_path "$OUT/rgm_pose.json" >> "$OUT/eval.log" 2>&1
sfm() {  # sfm TAG MODEL_FOLDER
  [ -n "$2" ] && [ -d "$2" ] && "$RGM" eval sfm --model_path "$2" --gt_path "$GT" --errors_path "$OUT/$1_sfm_pairs.csv" \
    --report_path "$OUT/$1_sfm.json" >> "$OUT/eval.log" 2>&1 || true
}
sfm sift "$SIFT_MODEL"
sfm rgm "$RGM_MODEL"
sfm sift_init "$OUT/sift_global/initial"
sfm sift_global "$OUT/sift_global/sparse/0"
sfm rgm_init "$OUT/rgm_global/initial"
sfm rgm_global "$OUT/rgm_global/sparse/0"
sfm rgm4 "$OUT/rgm4/sparse/0"
for tag in rgm_glomap rgm_c4mapper sift4_glomap; do sfm "$tag" "$(largest "$OUT/$tag")"; done
sfm sift4 "$(largest "$OUT/sift4/sparse")"

PLOT_IN="$OUT/sift_pairs.csv"; LABELS="COLMAP SIFT (database)"
[ -f "$OUT/rgm_pairs.csv" ] && PLOT_IN="$PLOT_IN,$OUT/rgm_pairs.csv" && LABELS="$LABELS,rgm (database)"
"$RGM" eval recall_plot --input_paths "$PLOT_IN" --labels "$LABELS" --output_path "$OUT/recall.png" \
  --title "$NAME: relative pose error of every image pair" >> "$OUT/eval.log" 2>&1

# The model measured: its last commit, or its content hash when it differs from that commit.
MODEL_ID="models/rgm_small.rgmw @ $(git -C "$ROOT" log -1 --format=%h -- models/rgm_small.rgmw 2>/dev/null || echo '?')"
if ! git -C "$ROOT" diff --quiet -- models/rgm_small.rgmw 2>/dev/null; then
  MODEL_ID="models/rgm_small.rgmw (uncommitted, sha256 $(sha256sum "$ROOT/models/rgm_small.rgmw" | cut -c1-12))"
fi
python3 "$ROOT/scripts/benchmark_table.py" "$OUT" "$NAME" "$MODEL_ID" > "$OUT/table.md"
cat "$OUT/table.md"
# The repository's copies (BENCHMARKS.md quotes docs/benchmarks/SCENE.md).
mkdir -p "$ROOT/docs/benchmarks"
cp "$OUT/table.md" "$ROOT/docs/benchmarks/$NAME.md"
cp "$OUT/recall.png" "$ROOT/docs/benchmarks/${NAME}_recall.png"
