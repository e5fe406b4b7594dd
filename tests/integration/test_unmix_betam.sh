#!/usr/bin/env bash
# `blush unmix --betam-slices`: a photo whose left half is model skin at
# βm 0 and right half at βm 1 (8-bit sRGB from `blush skin`) comes back
# with βm 0 on the left and 1 on the right, both halves fitted within
# 1 ΔE2000, and the betam channel written; without the option nothing
# changes (no betam in the report); `blush lut --betam` writes one slice.
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
OUT=$(mktemp -d "${TMPDIR:-/tmp}/blush-unmix-betam-XXXXXX")
trap 'rm -rf "$OUT"' EXIT
export BLUSH_CACHE_DIR=$OUT/cache BLUSH_DATA_DIR=$SRC/data
fail() { echo "FAIL: $*"; exit 1; }

"$BIN/blush" skin --cm 0.03 --chd 0.02 --betam 0 --json >"$OUT/b0.json"
"$BIN/blush" skin --cm 0.03 --chd 0.02 --betam 1 --json >"$OUT/b1.json"
python3 - "$OUT" <<'PY'
import json, struct, sys, zlib
d = sys.argv[1]
c0 = json.load(open(d + "/b0.json"))["srgb8"]
c1 = json.load(open(d + "/b1.json"))["srgb8"]
assert c0 != c1, (c0, c1)
w, h = 16, 8
raw = b"".join(b"\0" + bytes(sum(([*(c0 if x < w // 2 else c1)] for x in range(w)), [])) for _ in range(h))
def chunk(t, b):
    return struct.pack(">I", len(b)) + t + b + struct.pack(">I", zlib.crc32(t + b) & 0xffffffff)
png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) \
    + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
open(d + "/two.png", "wb").write(png)
open(d + "/left.regions", "w").write("face rect 0 0 8 8\n")
open(d + "/right.regions", "w").write("face rect 8 0 16 8\n")
PY
U=("$BIN/blush" unmix "$OUT/two.png" --out "$OUT/m.exr" --calibrate off --no-shading --blur 0 --quiet --json)
for side in left right; do
    "${U[@]}" --betam-slices 3 --betam-smooth 1 --regions "$OUT/$side.regions" >"$OUT/$side.json" ||
        fail "unmix --betam-slices ($side) exited non-zero"
done
python3 - "$OUT" <<'PY'
import json, sys
d = sys.argv[1]
l = json.load(open(d + "/left.json")); r = json.load(open(d + "/right.json"))
assert l["betam_slices"] == 3, l
assert l["face_median_betam"] == 0, l
assert r["face_median_betam"] == 1, r
assert l["face_fraction_within_1de"] == 1 and r["face_fraction_within_1de"] == 1, (l, r)
PY
grep -q betam <(exrheader "$OUT/m.exr" 2>/dev/null || strings "$OUT/m.exr") || fail "no betam channel in the map file"

# Without the option: the report says 0 slices and has no βm; the maps hold no betam.
"${U[@]}" --regions "$OUT/left.regions" >"$OUT/plain.json" || fail "plain unmix exited non-zero"
python3 -c "import json,sys; d=json.load(open(sys.argv[1])); assert d['betam_slices']==0 and 'face_median_betam' not in d, d" \
    "$OUT/plain.json" || fail "plain report: $(cat "$OUT/plain.json")"
if strings "$OUT/m.exr" | grep -q betam; then fail "betam channel without --betam-slices"; fi

set +e
"$BIN/blush" unmix "$OUT/two.png" --out "$OUT/x.exr" --betam-slices 12 >"$OUT/u.txt" 2>&1
rc=$?
set -e
[ $rc = 2 ] || fail "--betam-slices 12: exit $rc"
grep -q -- '--betam-slices: "12"' "$OUT/u.txt" || fail "bad count not named: $(cat "$OUT/u.txt")"
# blush lut --betam: one slice of that axis, its own table; out of range refused.
"$BIN/blush" lut --size 8 --out "$OUT/l0.exr" --betam 0 2>"$OUT/l0.txt" || fail "lut --betam 0 failed"
grep -q "βm 0)" "$OUT/l0.txt" || fail "lut --betam 0 report: $(cat "$OUT/l0.txt")"
"$BIN/blush" lut --size 8 --out "$OUT/l1.exr" 2>/dev/null || fail "lut failed"
cmp -s "$OUT/l0.exr" "$OUT/l1.exr" && fail "lut --betam 0 is the set's table"
set +e
"$BIN/blush" lut --size 8 --out "$OUT/l2.exr" --betam 2 >"$OUT/u2.txt" 2>&1
rc=$?
set -e
[ $rc = 2 ] && grep -q -- '--betam: "2"' "$OUT/u2.txt" || fail "lut --betam 2: exit $rc, $(cat "$OUT/u2.txt")"
echo "ok: unmix --betam-slices"
