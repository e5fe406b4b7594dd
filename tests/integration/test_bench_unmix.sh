#!/usr/bin/env bash
# `blush bench unmix` on a small size: it exits 0, times the fast path and
# the exhaustive reference on the same pixels (both rows: table colours and
# tinted), prints their ratio, and the fast path's residuals stay within
# 0.05 ΔE2000 of the reference's, pixel by pixel. $1 = build bin dir,
# $2 = source root.
set -euo pipefail
BIN=$1
OUT=$(mktemp -d "${TMPDIR:-/tmp}/blush-bench-unmix-XXXXXX")
trap 'rm -rf "$OUT"' EXIT
export BLUSH_CACHE_DIR=$OUT/cache
fail() { echo "FAIL: $*"; exit 1; }

"$BIN/blush" bench unmix --size 48 --no-photo >"$OUT/text.txt" 2>"$OUT/err.txt" ||
    { cat "$OUT/err.txt"; fail "bench unmix exited non-zero"; }
grep -q "albedo 48x48, table colours" "$OUT/text.txt" || fail "no table-colour row: $(cat "$OUT/text.txt")"
grep -q "tinted 48x12, off the table" "$OUT/text.txt" || fail "no tinted row: $(cat "$OUT/text.txt")"
grep -q "fast wall/cpu s *reference wall/cpu *ratio" "$OUT/text.txt" || fail "no labelled columns"

"$BIN/blush" bench unmix --size 48 --no-photo --json >"$OUT/b.json" 2>"$OUT/err.txt" ||
    { cat "$OUT/err.txt"; fail "bench unmix --json exited non-zero"; }
python3 - "$OUT/b.json" <<'PY'
import json, math, sys
d = json.load(open(sys.argv[1]))
rows = d["rows"]
assert len(rows) == 2, rows
for r in rows:
    for k in ("fast_wall_s", "reference_wall_s", "ratio_wall", "fast_mean_de2000", "reference_mean_de2000"):
        assert math.isfinite(r[k]) and r[k] >= 0, (k, r)
    assert r["per_pixel_max_diff_de2000"] <= 0.05, r
    assert r["pixels_worse_by_0_05"] == 0, r
    assert abs(r["fast_mean_de2000"] - r["reference_mean_de2000"]) <= 0.05, r
assert rows[0]["fast_max_de2000"] < 0.01, rows[0]   # table colours are matched
assert rows[1]["fast_mean_de2000"] > 1.0, rows[1]   # tinted ones are off the table
assert d["photo_pipeline"] is None
PY
echo "ok: bench unmix"
