#!/usr/bin/env python3
"""The markdown table of scripts/benchmark.sh from the files it wrote in OUT."""
import json
import os
import sys

out, name, model = sys.argv[1], sys.argv[2], sys.argv[3]


def load(file):
    path = os.path.join(out, file)
    if not os.path.exists(path):
        return {}
    with open(path) as f:
        return json.load(f)


times = {}
if os.path.exists(os.path.join(out, "times.tsv")):
    for line in open(os.path.join(out, "times.tsv")):
        stage, secs, kib = line.split("\t")
        times[stage] = (float(secs), int(kib) / 1024.0)
report = load("rgm/report.json")
rgm_stage = report.get("stage_seconds", {})


def t(stage):
    return times[stage][0] if stage in times else None


def fmt(v, digits=1):
    if v is None or v == "":
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def mem(*stages):
    m = [times[s][1] for s in stages if s in times]
    return max(m) if m else None


def total(*values):
    v = [x for x in values if x is not None]
    return sum(v) if v else None


cols = ["COLMAP SIFT (incremental)", f"rgm ({model})", "COLMAP SIFT db + rgm global", "rgm db + rgm global"]
sift_pose, rgm_pose = load("sift_pose.json"), load("rgm_pose.json")
sfm = {k: load(f"{k}_sfm.json") for k in ["sift", "rgm", "sift_global", "rgm_global", "sift_init", "rgm_init"]}
sift_matching = total(t("sift_feature_extractor"), t("sift_exhaustive_matcher"))
rows = []
rows.append(("features + matching (s)", [sift_matching, total(rgm_stage.get("match"), rgm_stage.get("verify")), None, None]))
rows.append(("mapping (s)", [t("sift_mapper"), rgm_stage.get("mapper"), None, None]))
rows.append(("bundle adjustment (s)", [t("sift_bundle_adjuster"), rgm_stage.get("bundle_adjuster"), None, None]))
rows.append(("global path: averaging + triangulation + BA (s)", [None, None, t("sift_global"), t("rgm_global")]))
rows.append(("total (s)", [total(sift_matching, t("sift_mapper"), t("sift_bundle_adjuster")), t("rgm_reconstruct"),
                           total(sift_matching, t("sift_global")),
                           total(total(rgm_stage.get("database_creator"), rgm_stage.get("match"),
                                       rgm_stage.get("verify")), t("rgm_global"))]))
# Wall time of each rgm column against SIFT's incremental pipeline (the speed target is <= 1.5x).
sift_total = rows[-1][1][0]
rows.append(("wall time ratio to COLMAP SIFT (incremental)",
             [None] + [f"{v / sift_total:.2f}x" if v is not None and sift_total else None for v in rows[-1][1][1:]]))
rows.append(("peak memory (MiB; global columns: the global step alone)", [mem("sift_feature_extractor", "sift_exhaustive_matcher", "sift_mapper",
                                       "sift_bundle_adjuster"), mem("rgm_reconstruct"), mem("sift_global"),
                                   mem("rgm_global")]))
order = ["sift", "rgm", "sift_global", "rgm_global"]
def row(label, key, digits=1, scale=1.0):
    vals = []
    for k in order:
        v = sfm[k].get(key)
        vals.append(None if v is None else (v * scale if isinstance(v, float) else v))
    rows.append((label, vals if digits is None else [fmt(v, digits) if v is not None else None for v in vals]))
def images_of(d):
    return f"{d['registered_images']} / {d['images']}" if d else None
def images(k):
    return images_of(sfm[k])
rows.append(("registered images", [images(k) for k in order]))
row("points", "points", None)
row("mean track length", "mean_track_length", 2)
row("mean reprojection error (px)", "mean_reprojection_error", 3)
auc = lambda d: f"{d['auc5']:.1f} / {d['auc10']:.1f} / {d['auc20']:.1f}" if d else None
rows.append(("pair-pose AUC@5/10/20 from the database's matches", [auc(sift_pose), auc(rgm_pose), auc(sift_pose), auc(rgm_pose)]))
rows.append(("reconstruction pair AUC@5/10/20", [auc(sfm[k]) for k in order]))
def err(d, key, digits):
    return fmt(d.get(key), digits) if d and d.get(key) is not None else None
rows.append(("rotation error median / max (deg)",
             [f"{err(sfm[k], 'rotation_error_median_deg', 3)} / {err(sfm[k], 'rotation_error_max_deg', 3)}" if sfm[k] else None for k in order]))
rows.append(("centre error median / max (% of extent)",
             [f"{100 * sfm[k]['centre_error_median'] / sfm[k]['scene_extent']:.3f} / {100 * sfm[k]['centre_error_max'] / sfm[k]['scene_extent']:.3f}"
              if sfm[k] and sfm[k].get('centre_error_median') is not None else None for k in order]))
rows.append(("initial poses (before triangulation): rotation median / centre median (%)",
             [None, None] + [f"{err(sfm[k], 'rotation_error_median_deg', 3)} / {100 * sfm[k]['centre_error_median'] / sfm[k]['scene_extent']:.3f}"
                             if sfm[k] and sfm[k].get('centre_error_median') is not None else None for k in ["sift_init", "rgm_init"]]))

print(f"### {name}\n")
print("| | " + " | ".join(cols) + " |")
print("|---|" + "---|" * len(cols))
for label, vals in rows:
    print(f"| {label} | " + " | ".join(fmt(v) if not isinstance(v, str) else v for v in vals) + " |")
print()
print(f"Recall curves: `{os.path.join(os.path.basename(out), 'recall.png')}`. Pair-pose AUC: E from each database's verified"
      " matches with the true intrinsics, RANSAC at 0.5 px (LoFTR/DKM protocol); a pair without matches is a failure."
      " The global columns reuse the same database as the column to their left two places (no second matching).")

# COLMAP 4 beside it (where benchmark.sh found one): the mappers on rgm's
# database, and COLMAP 4's own SIFT pipeline.
sfm4 = {k: load(f"{k}_sfm.json") for k in ["rgm_glomap", "rgm_c4mapper", "sift4", "sift4_glomap", "rgm4"]}
report4 = load("rgm4/report.json").get("stage_seconds", {})
if any(sfm4.values()) or "sift4_feature_extractor" in times:
    rgm_matching = total(rgm_stage.get("database_creator"), rgm_stage.get("match"), rgm_stage.get("verify"))
    sift4_matching = total(t("sift4_feature_extractor"), t("sift4_exhaustive_matcher"))
    glomap_rgm = total(t("rgm_glomap_calibrator"), t("rgm_glomap"))
    glomap_sift = total(t("sift4_glomap_calibrator"), t("sift4_glomap"))
    cols4 = [("rgm db: rgm global", sfm["rgm_global"], t("rgm_global"), total(rgm_matching, t("rgm_global"))),
             ("rgm db: COLMAP 4 global_mapper (GLOMAP)", sfm4["rgm_glomap"], glomap_rgm, total(rgm_matching, glomap_rgm)),
             ("rgm db: COLMAP 4 mapper", sfm4["rgm_c4mapper"], t("rgm_c4mapper"), total(rgm_matching, t("rgm_c4mapper"))),
             ("rgm db: colmap 3.8 mapper (rgm reconstruct)", sfm["rgm"], total(rgm_stage.get("mapper"), rgm_stage.get("bundle_adjuster")),
              t("rgm_reconstruct")),
             ("rgm reconstruct --colmap_path COLMAP 4 (its mapper)", sfm4["rgm4"],
              total(report4.get("mapper"), report4.get("bundle_adjuster")), t("rgm4_reconstruct")),
             ("COLMAP 4 SIFT: mapper", sfm4["sift4"], t("sift4_mapper"), total(sift4_matching, t("sift4_mapper"))),
             ("COLMAP 4 SIFT: global_mapper", sfm4["sift4_glomap"], glomap_sift, total(sift4_matching, glomap_sift))]
    print()
    print(f"#### {name}: beside COLMAP 4\n")
    sift4_total = total(sift4_matching, t("sift4_mapper"))
    print("| pipeline | registered | reconstruction AUC@5/10/20 | rotation median (deg) | map time (s) | total (s) |"
          " total / COLMAP 4 SIFT's |")
    print("|---|---|---|---|---|---|---|")
    for label, d, map_s, total_s in cols4:
        ratio = f"{total_s / sift4_total:.2f}x" if total_s is not None and sift4_total else "–"
        print(f"| {label} | {images_of(d) if d else '–'} | {auc(d) or '–'} | {err(d, 'rotation_error_median_deg', 3) or '–'} |"
              f" {fmt(map_s)} | {fmt(total_s)} | {ratio} |")
    print()
    print("COLMAP 4's global mapper without focal-length priors runs after its view_graph_calibrator; both count in its"
          " map time. Total: matching (rgm's, or COLMAP 4's extraction and matching) plus the mapper.")
