#!/usr/bin/env bash
# How time and memory grow with the collection (#27): rendered collections of
# SIZES images (bench/render_collection.cc: two laps around a textured
# courtyard, true cameras known), each run through
#   rgm reconstruct --match_type retrieval   (every size)
#   rgm reconstruct --match_type exhaustive  (sizes up to EXHAUSTIVE_MAX)
#   COLMAP SIFT, exhaustive (sizes up to SIFT_EXHAUSTIVE_MAX) and sequential (unless SIFT=0)
# one at a time, under GNU time (wall seconds, peak RSS). Writes OUT/table.md,
# OUT/scale.svg (seconds per image against images) and every log and
# workspace under OUT. A benchmark, not a test: it prints figures.
#
#   scripts/scale_benchmark.sh [OUT]   (SIZES="50 100 200" EXHAUSTIVE_MAX=50 SIFT=1 SIFT_EXHAUSTIVE_MAX=100
#                                       WIDTH=640 HEIGHT=480; TABLE_ONLY=1: the table of OUT's runs, no new run)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${1:-$ROOT/benchmark_results/scale}"
SIZES="${SIZES:-50 100 200}"
EXHAUSTIVE_MAX="${EXHAUSTIVE_MAX:-50}"
SIFT="${SIFT:-1}"
SIFT_EXHAUSTIVE_MAX="${SIFT_EXHAUSTIVE_MAX:-100}"
TABLE_ONLY="${TABLE_ONLY:-0}"
WIDTH="${WIDTH:-640}"
HEIGHT="${HEIGHT:-480}"
"$ROOT/scripts/build.sh" rgm rgm_render_collection > /dev/null
RGM="$ROOT/build/rgm"
mkdir -p "$OUT"
ROWS="$OUT/rows.tsv"
[ "$TABLE_ONLY" = 1 ] || : > "$ROWS"
THREADS="$(nproc)"

# run LABEL N WORKDIR CMD...: one run under GNU time; appends label, images, seconds, peak MiB.
run() {
  local label="$1" n="$2" work="$3"; shift 3
  echo "==> $label, $n images" >&2
  /usr/bin/time -f "%e %M" -o "$work.time" "$@" > "$work.log" 2>&1 || { echo "scale: $label $n failed ($work.log)" >&2; tail -3 "$work.log" >&2; return 0; }
  read -r secs kib < "$work.time"
  printf "%s\t%s\t%s\t%s\n" "$label" "$n" "$secs" "$((kib / 1024))" >> "$ROWS"
}

[ "$TABLE_ONLY" = 1 ] && SIZES=""
for n in $SIZES; do
  C="$OUT/collection_$n"
  [ -f "$C/gt/images.txt" ] || "$ROOT/build/rgm_render_collection" "$C" "$n" "$WIDTH" "$HEIGHT" > "$OUT/render_$n.log" 2>&1
  for mode in retrieval exhaustive; do
    [ "$mode" = exhaustive ] && [ "$n" -gt "$EXHAUSTIVE_MAX" ] && continue
    W="$OUT/rgm_${mode}_$n"
    rm -rf "$W"
    run "rgm $mode" "$n" "$W" "$RGM" reconstruct --image_path "$C/images" --workspace_path "$W" --match_type "$mode" \
      --ImageReader.single_camera 1 --ImageReader.camera_model PINHOLE --report_page 0
  done
  if [ "$SIFT" = 1 ]; then
    for mode in exhaustive sequential; do
      [ "$mode" = exhaustive ] && [ "$n" -gt "$SIFT_EXHAUSTIVE_MAX" ] && continue
      W="$OUT/sift_${mode}_$n"
      rm -rf "$W" && mkdir -p "$W/sparse"
      run "sift $mode" "$n" "$W" bash -c "colmap feature_extractor --database_path '$W/database.db' --image_path '$C/images' \
          --ImageReader.single_camera 1 --ImageReader.camera_model PINHOLE --SiftExtraction.use_gpu 0 \
          --SiftExtraction.num_threads $THREADS && colmap ${mode}_matcher --database_path '$W/database.db' \
          --SiftMatching.use_gpu 0 --SiftMatching.num_threads $THREADS && colmap mapper --database_path '$W/database.db' \
          --image_path '$C/images' --output_path '$W/sparse'"
    done
  fi
done

# The table: seconds per image, peak memory, pairs per image, registered, reconstruction AUC@5 against the truth.
RGM="$RGM" python3 - "$OUT" <<'PY'
import csv, json, os, re, sqlite3, subprocess, sys
out = sys.argv[1]
rows = [r for r in csv.reader(open(os.path.join(out, "rows.tsv")), delimiter="\t")]
rgm = os.environ["RGM"]
lines = ["| run | images | seconds | s per image | peak MiB | matched pairs per image | registered | model AUC@5 |",
         "|---|---|---|---|---|---|---|---|"]
points = {}
for label, n, secs, mib in rows:
    n = int(n); secs = float(secs)
    tool, mode = label.split()
    w = os.path.join(out, f"{tool}_{mode}_{n}")
    db = os.path.join(w, "database.db")
    pairs = reg = auc = "-"
    if os.path.exists(db):
        c = sqlite3.connect(db)
        pairs = "%.1f" % (2.0 * c.execute("select count(*) from matches where rows > 0").fetchone()[0] / n)
    sparse = os.path.join(w, "sparse")
    models = sorted(d for d in os.listdir(sparse)) if os.path.isdir(sparse) else []
    best = None
    for m in models:
        p = os.path.join(sparse, m)
        r = subprocess.run([rgm, "eval", "sfm", "--model_path", p, "--gt_path", os.path.join(out, f"collection_{n}", "gt")],
                           capture_output=True, text=True)
        t = r.stdout + r.stderr
        a = re.search(r"AUC@5/10/20: ([\d.]+)", t)
        m_an = subprocess.run(["colmap", "model_analyzer", "--path", p], capture_output=True, text=True)
        g = re.search(r"Registered images: *(\d+)", m_an.stdout + m_an.stderr)
        if g and (best is None or int(g.group(1)) > best[0]):
            best = (int(g.group(1)), a.group(1) if a else "-")
    if best:
        reg, auc = f"{best[0]}/{n}", best[1]
    lines.append(f"| {label} | {n} | {secs:.0f} | {secs / n:.2f} | {mib} | {pairs} | {reg} | {auc} |")
    points.setdefault(label, []).append((n, secs / n))
open(os.path.join(out, "table.md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
# scale.svg: seconds per image against the number of images, a line per run kind.
W, H, L, B = 640, 360, 60, 40
xs = [x for v in points.values() for x, _ in v] or [1]
ys = [y for v in points.values() for _, y in v] or [1]
xmax, ymax = max(xs) * 1.05, max(ys) * 1.15
colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e"]
def px(x): return L + (W - L - 20) * x / xmax
def py(y): return H - B - (H - B - 20) * y / ymax
svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" font-family="sans-serif" font-size="12">',
       f'<rect width="{W}" height="{H}" fill="white"/>',
       f'<line x1="{L}" y1="{H-B}" x2="{W-20}" y2="{H-B}" stroke="black"/><line x1="{L}" y1="20" x2="{L}" y2="{H-B}" stroke="black"/>',
       f'<text x="{W/2}" y="{H-8}" text-anchor="middle">images</text>',
       f'<text x="14" y="{H/2}" transform="rotate(-90 14 {H/2})" text-anchor="middle">seconds per image</text>']
for k in range(5):
    y = ymax * k / 4
    svg.append(f'<text x="{L-6}" y="{py(y)+4}" text-anchor="end">{y:.1f}</text>')
for x in sorted(set(xs)):
    svg.append(f'<text x="{px(x)}" y="{H-B+16}" text-anchor="middle">{x}</text>')
for i, (label, v) in enumerate(sorted(points.items())):
    v.sort(); col = colours[i % len(colours)]
    svg.append('<polyline fill="none" stroke="%s" stroke-width="2" points="%s"/>' % (col, " ".join(f"{px(x)},{py(y)}" for x, y in v)))
    for x, y in v: svg.append(f'<circle cx="{px(x)}" cy="{py(y)}" r="3" fill="{col}"/>')
    svg.append(f'<text x="{L+10}" y="{30+16*i}" fill="{col}">{label}</text>')
svg.append("</svg>")
open(os.path.join(out, "scale.svg"), "w").write("\n".join(svg))
PY
