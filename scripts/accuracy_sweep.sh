#!/usr/bin/env bash
# The settings table of docs/ACCURACY.md on one scene (a folder with images/
# and gt/): each setting runs rgm match, verify and map on the SAME dense
# matches (the network runs once per pair, kept under OUT/dense by
# --dense_store_path), then eval pose / eval sfm. Writes OUT/table.md.
# A benchmark, not a test.
#
#   scripts/accuracy_sweep.sh SCENE [OUT]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
SCENE="$(cd "${1:?usage: scripts/accuracy_sweep.sh SCENE [OUT]}" && pwd)"
NAME="$(basename "$SCENE")"
OUT="${2:-$ROOT/benchmark_results/accuracy_$NAME}"
RGM="$ROOT/build/rgm"
"$ROOT/scripts/build.sh" rgm >/dev/null
mkdir -p "$OUT"

# name | rgm match options | rgm map options
SETTINGS=(
  "default (anchored, affine LK, guided, adjusted)||"
  "no keypoint adjustment|--KeypointAdjustment.enabled 0|"
  "no guided matching|--Guided.enabled 0|"
  "square windows|--Refinement.affine 0|"
  "unrefined matches kept|--Refinement.keep_unrefined 1|"
  "no refinement (nor guided, adjustment)|--Refinement.enabled 0|"
  "unsnapped ends kept|--Anchors.keep_unsnapped 1|"
  "snap radius 1 px|--Anchors.snap_radius 1|"
  "snap radius 3 px|--Anchors.snap_radius 3 --KeypointAdjustment.max_move 3|"
  "colmap re-triangulation at 2 px||--Retriangulation.max_error 2"
  "sampled + cells, refined|--Keypoints.source sampled|"
  "sampled + cells, unrefined (before)|--Keypoints.source sampled --Refinement.enabled 0|"
)

# The network once per pair, so that every row's match time excludes it.
echo "==> $NAME: dense matches" >&2
rm -rf "$OUT/warm"
mkdir -p "$OUT/warm"
"$RGM" database_creator --database_path "$OUT/warm/db.db" --image_path "$SCENE/images" > "$OUT/warm/log.txt" 2>&1
"$RGM" match --database_path "$OUT/warm/db.db" --image_path "$SCENE/images" --dense_store_path "$OUT/dense" \
  --Refinement.enabled 0 >> "$OUT/warm/log.txt" 2>&1

index=0
for setting in "${SETTINGS[@]}"; do
  IFS='|' read -r label match_opts map_opts <<< "$setting"
  index=$((index + 1))
  W="$OUT/$index"
  rm -rf "$W"
  mkdir -p "$W"
  echo "==> $NAME [$index] $label" >&2
  {
    "$RGM" database_creator --database_path "$W/db.db" --image_path "$SCENE/images" \
      --ImageReader.single_camera 1 --ImageReader.camera_model SIMPLE_RADIAL
    /usr/bin/time -f "%e" -o "$W/match_seconds" "$RGM" match --database_path "$W/db.db" \
      --image_path "$SCENE/images" --dense_store_path "$OUT/dense" $match_opts
    "$RGM" verify --database_path "$W/db.db"
    /usr/bin/time -f "%e" -o "$W/map_seconds" "$RGM" map --database_path "$W/db.db" \
      --image_path "$SCENE/images" --workspace_path "$W/ws" $map_opts || true
    "$RGM" eval pose --database_path "$W/db.db" --gt_path "$SCENE/gt" --report_path "$W/pose.json"
    [ -d "$W/ws/sparse/0" ] && "$RGM" eval sfm --model_path "$W/ws/sparse/0" --gt_path "$SCENE/gt" \
      --report_path "$W/sfm.json"
  } > "$W/log.txt" 2>&1 || echo "accuracy_sweep: [$index] failed, see $W/log.txt" >&2
  echo "$label" > "$W/label"
done

python3 - "$OUT" "$NAME" "$index" > "$OUT/table.md" <<'PY'
import json, os, re, sys
out, name, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
print(f"### {name}\n")
print("| setting | DB pair AUC@5/10/20 | reconstruction AUC@5 | rotation median (deg) | mean track | reprojection (px) | points | refinement kept | match s (network excluded) | map s |")
print("|---|---|---|---|---|---|---|---|---|---|")
def load(path):
    return json.load(open(path)) if os.path.exists(path) else {}
for i in range(1, count + 1):
    w = f"{out}/{i}"
    pose, sfm = load(f"{w}/pose.json"), load(f"{w}/sfm.json")
    log = open(f"{w}/log.txt").read()
    kept = re.findall(r"refinement kept (\d+) of (\d+)", log)
    kept = f"{100.0 * int(kept[-1][0]) / max(1, int(kept[-1][1])):.0f} %" if kept else "–"
    def f(d, k, fmt="{:.1f}"):
        return fmt.format(d[k]) if k in d else "–"
    secs = lambda n: open(f"{w}/{n}").read().strip() if os.path.exists(f"{w}/{n}") else "–"
    db = "/".join(f(pose, k) for k in ("auc5", "auc10", "auc20"))
    reg = f"{sfm.get('registered_images', 0)}/{sfm.get('images', '?')}"
    print(f"| {open(w + '/label').read().strip()} | {db} | {f(sfm, 'auc5')} ({reg}) | {f(sfm, 'rotation_error_median_deg', '{:.3f}')} "
          f"| {f(sfm, 'mean_track_length', '{:.2f}')} | {f(sfm, 'mean_reprojection_error', '{:.3f}')} | {sfm.get('points', '–')} "
          f"| {kept} | {secs('match_seconds')} | {secs('map_seconds')} |")
PY
cat "$OUT/table.md"
