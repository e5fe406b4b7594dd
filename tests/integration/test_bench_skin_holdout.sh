#!/usr/bin/env bash
# `blush bench skin --measured --holdout` on a few NIST subjects: the fixed
# split (ranked by ITA°, alternate ranks) puts the same subjects in the same
# halves on every run, both halves are reported as given and held out, by
# tone group, with the largest residuals named; a tuning of βm moves it and
# an unknown field is refused by name. $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
OUT=$(mktemp -d "${TMPDIR:-/tmp}/blush-bench-skin-XXXXXX")
trap 'rm -rf "$OUT"' EXIT
export BLUSH_CACHE_DIR=$OUT/cache BLUSH_DATA_DIR=$SRC/data
fail() { echo "FAIL: $*"; exit 1; }

# Six subjects: 001 light, 002 very light, 006 brown, 008 tan, 009 intermediate, 017 brown.
cut -d, -f1,2,3,7,9,10,18 "$SRC/data/skin_measured/nist_skin_reflectance.csv" >"$OUT/six.csv"

"$BIN/blush" bench skin --measured "$OUT/six.csv" --holdout --tune none >"$OUT/a.txt" 2>"$OUT/err.txt" ||
    { cat "$OUT/err.txt"; fail "holdout exited non-zero"; }
"$BIN/blush" bench skin --measured "$OUT/six.csv" --holdout --tune none >"$OUT/b.txt" 2>&1 ||
    fail "second run exited non-zero"
# Timings aside, the two runs print the same.
sed -E "s/[0-9.]+ s\\)/T s)/" "$OUT/a.txt" >"$OUT/a2.txt"
sed -E "s/[0-9.]+ s\\)/T s)/" "$OUT/b.txt" >"$OUT/b2.txt"
cmp -s "$OUT/a2.txt" "$OUT/b2.txt" || fail "two runs differ: $(diff "$OUT/a2.txt" "$OUT/b2.txt")"
T=$OUT/a.txt
grep -q "alternate ranks to half A (3) and B (3)" "$T" || fail "split sizes: $(cat "$T")"
grep -q "half A, set blush2026 as given" "$T" || fail "no half A"
grep -q "half B, set blush2026 as given" "$T" || fail "no half B"
grep -q "reported on half B (held out" "$T" || fail "no held-out report on B"
grep -q "reported on half A (held out" "$T" || fail "no held-out report on A"
for g in "light (>41)" "intermediate (28-41)" "tan (10-28)" "brown (-30-10)" "dark (<-30)"; do
    grep -qF "   $g" "$T" || fail "no group $g"
done
[ "$(grep -c "largest residuals" "$T")" = 2 ] || fail "largest residuals not named twice"
# Ranked lightest first: 002 (very light), 001, 009, 008, 006/017 (brown):
# even ranks (002, 009, and the lighter brown) form half A. The held-out
# report on B names only B's subjects.
awk '/reported on half B/{b=1} /reported on half A/{b=0} b' "$T" >"$OUT/repB.txt"
grep -q "subject_002" "$OUT/repB.txt" && fail "half A's subject 002 reported as held out in B"
grep -q "subject_001_light" "$OUT/repB.txt" || fail "subject 001 not in half B: $(cat "$OUT/repB.txt")"

# A real tuning of βm on three subjects: it runs, and says what it chose.
"$BIN/blush" bench skin --measured "$OUT/six.csv" --holdout --tune betam >"$OUT/t.txt" 2>&1 ||
    fail "tuning exited non-zero: $(cat "$OUT/t.txt")"
grep -Eq "tuned on half A: betam [0-9.e-]+ \(in-sample" "$OUT/t.txt" || fail "no tuned value: $(cat "$OUT/t.txt")"

set +e
"$BIN/blush" bench skin --measured "$OUT/six.csv" --holdout --tune nosuch >"$OUT/u.txt" 2>&1
rc=$?
set -e
[ $rc = 2 ] || fail "unknown field: exit $rc"
grep -q 'unknown field "nosuch"' "$OUT/u.txt" || fail "unknown field not named: $(cat "$OUT/u.txt")"
echo "ok: bench skin --holdout"
