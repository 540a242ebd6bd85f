#!/usr/bin/env python3
"""Row-for-row comparison of two COLMAP databases' keypoints, matches and
two-view geometries (for refactors that must not change results).

  scripts/compare_databases.py A.db B.db

Prints per table the rows of each and how many differ (missing on one side or
another value); exits 1 when any differs."""
import sqlite3
import sys


def rows(path, table, key):
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    out = {r[0]: r[1:] for r in db.execute(f"SELECT * FROM {table} ORDER BY {key}")}
    db.close()
    return out


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    a, b = sys.argv[1:]
    differ = 0
    for table, key in (("images", "image_id"), ("keypoints", "image_id"), ("matches", "pair_id"),
                       ("two_view_geometries", "pair_id")):
        ra, rb = rows(a, table, key), rows(b, table, key)
        n = sum(1 for k in set(ra) | set(rb) if ra.get(k) != rb.get(k))
        differ += n
        print(f"{table}: {len(ra)} / {len(rb)} rows, {n} differ")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
