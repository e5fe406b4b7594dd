#!/usr/bin/env bash
# `blush bench pareto --quick`: it must exit 0, write pareto.csv, .json and
# .svg, have rows for every knob with finite numbers, and order the errors
# the way the model says they must be ordered (coarser basis, larger error;
# the reference itself exactly 0). $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
OUT=$(mktemp -d "${TMPDIR:-/tmp}/blush-pareto-XXXXXX")
trap 'rm -rf "$OUT"' EXIT

"$BIN/blush" bench pareto --quick --out "$OUT" >"$OUT/stdout.txt" 2>"$OUT/stderr.txt" ||
    { cat "$OUT/stderr.txt"; echo "FAIL: bench pareto exited non-zero"; exit 1; }
for f in pareto.csv pareto.json pareto.svg; do
    [ -s "$OUT/$f" ] || { echo "FAIL: $f missing or empty"; exit 1; }
done
grep -q '^<svg ' "$OUT/pareto.svg" && grep -q '</svg>' "$OUT/pareto.svg" ||
    { echo "FAIL: pareto.svg is not a complete SVG"; exit 1; }
# Every panel of the plot has points (a panel with none says so).
if grep -q 'not measured in this run' "$OUT/pareto.svg"; then
    # Only the render panel may be empty, and only when there is no renderer.
    grep -q 'render: skipped' "$OUT/stdout.txt" || { echo "FAIL: an empty plot panel"; exit 1; }
fi

# CSV columns by name, so the test does not depend on their order.
col() { head -1 "$OUT/pareto.csv" | tr ',' '\n' | grep -nx "$1" | cut -d: -f1; }
KNOB=$(col knob); SET=$(col setting); TIME=$(col time_ms); RMSE=$(col rmse); DEF=$(col is_default)
DEMAX=$(col de_max); DEMC=$(col de_max_mc); PSNR=$(col psnr_db); MAXABS=$(col max_abs)
for c in KNOB SET TIME RMSE DEF DEMAX DEMC PSNR MAXABS; do
    [ -n "${!c}" ] || { echo "FAIL: CSV lacks column for $c"; exit 1; }
done
# Free-text columns (time_what, note) come last and knob/setting hold no
# commas, so a plain split is enough for the numeric columns read here.
field() { # knob setting column
    awk -F, -v k="\"$1\"" -v s="\"$2\"" -v c="$3" '$1 == k && $2 == s { print $c; exit }' "$OUT/pareto.csv"
}
need=(basis outsize radius gauss gauss_state gauss_region method step lut)
grep -q 'render: skipped' "$OUT/stdout.txt" || need+=(render)
for k in "${need[@]}"; do
    n=$(awk -F, -v k="\"$k\"" '$1 == k' "$OUT/pareto.csv" | wc -l)
    [ "$n" -ge 2 ] || { echo "FAIL: knob $k has $n rows"; exit 1; }
    grep -q "\"knob\":\"$k\"" "$OUT/pareto.json" || { echo "FAIL: knob $k missing from JSON"; exit 1; }
done
# Timed rows have a finite, positive time; no NaN or inf anywhere but PSNR
# of the reference render (identical images).
bad=$(awk -F, -v t="$TIME" 'NR > 1 && $t != "" && !($t + 0 > 0) { print $1, $2 }' "$OUT/pareto.csv")
[ -z "$bad" ] || { echo "FAIL: bad times: $bad"; exit 1; }
bad=$(awk -F, -v a="$TIME" -v b="$PSNR" 'NR > 1 { for (c = a; c <= b; c++)
    if ($c != "" && $c !~ /^-?[0-9]+(\.[0-9]+)?(e[-+]?[0-9]+)?$/) print $1, $2, c, $c }' "$OUT/pareto.csv")
[ -z "$bad" ] || { echo "FAIL: non-numbers in numeric columns: $bad"; exit 1; }
if grep -Eqi ':(-?nan|-?inf)' "$OUT/pareto.json"; then echo "FAIL: NaN/inf in JSON"; exit 1; fi
python3 -c 'import json,sys; json.load(open(sys.argv[1]))' "$OUT/pareto.json" 2>/dev/null ||
    { command -v python3 >/dev/null && { echo "FAIL: pareto.json does not parse"; exit 1; }; }

# Ordering: basis 32² >= 128² >= 256² f16 >= full f32 == 0 (quick maps are
# 256², so 256² f32 is the full resolution and 0 as well).
e32=$(field basis "32² f32" "$RMSE"); e128=$(field basis "128² f32" "$RMSE")
e256h=$(field basis "256² f16" "$RMSE"); efull=$(field basis "full f32" "$RMSE")
awk -v a="$e32" -v b="$e128" -v c="$e256h" -v d="$efull" \
    'BEGIN { exit !(a > b && b > c && c > 0 && d == 0) }' ||
    { echo "FAIL: basis errors not ordered: 32²=$e32 128²=$e128 256²f16=$e256h full=$efull"; exit 1; }
# f16 costs far less than the basis resolution does.
awk -v c="$e256h" -v b="$e128" 'BEGIN { exit !(c < b / 10) }' || { echo "FAIL: f16 error $e256h too large"; exit 1; }
# LUT: a 8² table is worse than 96²; AD 8+8 is far closer to Monte Carlo
# than diffusion; the 40 nm step is worse than 5 nm.
l8=$(field lut "N=8" "$DEMAX"); l96=$(field lut "N=96" "$DEMAX")
awk -v a="$l8" -v b="$l96" 'BEGIN { exit !(a > b && b < 0.2) }' || { echo "FAIL: LUT N=8 $l8 vs N=96 $l96"; exit 1; }
ad=$(field method "AD 8+8" "$DEMC"); df=$(field method "diffusion" "$DEMC")
awk -v a="$ad" -v b="$df" 'BEGIN { exit !(b > 2 * a) }' || { echo "FAIL: AD $ad vs diffusion $df"; exit 1; }
s5=$(field step "5 nm" "$DEMAX"); s40=$(field step "40 nm" "$DEMAX")
awk -v a="$s5" -v b="$s40" 'BEGIN { exit !(b > a && a < 0.2) }' || { echo "FAIL: step 5 nm $s5 vs 40 nm $s40"; exit 1; }
# The Gaussian approximation is close to exact matching but not identical.
g=$(field gauss "gaussian (model)" "$RMSE")
awk -v a="$g" 'BEGIN { exit !(a > 0 && a < 0.005) }' || { echo "FAIL: gauss vs exact RMSE $g"; exit 1; }
# Render: the reference is itself, a smaller render is worse.
if [[ " ${need[*]} " == *" render "* ]]; then
    p=$(awk -F, -v k='"render"' -v c="$PSNR" '$1 == k && $c != "" { print $c }' "$OUT/pareto.csv" | sort -g | head -1)
    awk -v a="$p" 'BEGIN { exit !(a > 10 && a < 200) }' || { echo "FAIL: render PSNR $p"; exit 1; }
fi
# Every knob has its shipped default marked (render only where measured).
for k in basis radius gauss method step lut outsize; do
    d=$(awk -F, -v k="\"$k\"" -v c="$DEF" '$1 == k && $c == 1' "$OUT/pareto.csv" | wc -l)
    [ "$d" -ge 1 ] || { echo "FAIL: knob $k has no default row"; exit 1; }
done
grep -q '\[basis\]' "$OUT/stdout.txt" || { echo "FAIL: no table on stdout"; exit 1; }
echo "ok: $(($(wc -l <"$OUT/pareto.csv") - 1)) rows"
