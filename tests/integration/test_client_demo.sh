#!/usr/bin/env bash
# The README's demo (scripts/demo.sh) end to end on a small subject:
# it must exit 0, leave no process behind, save hemoglobin previews that
# change over the timeline, and run again on the same folder (idempotent).
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
OUT=$(mktemp -d "${TMPDIR:-/tmp}/blush-demo-XXXXXX")
trap 'rm -rf "$OUT"' EXIT

run() { BLUSH_BIN=$BIN BLUSH_DEMO_OUT=$OUT BLUSH_DEMO_SIZE=64 BLUSH_DEMO_FPS=8 bash "$SRC/scripts/demo.sh"; }

run >"$OUT/demo1.out" 2>"$OUT/demo1.log" || { cat "$OUT/demo1.log"; echo "FAIL: demo.sh exited non-zero"; exit 1; }
n=$(find "$OUT/frames" -name 'hemoglobin_*.png' | wc -l)
# 12.5 s of timeline at 8 fps is ~100 frames; demand a clear majority.
[ "$n" -ge 40 ] || { cat "$OUT/demo1.log"; echo "FAIL: only $n hemoglobin previews"; exit 1; }
# The frames differ: the timeline moved the rig (neutral vs. the anger peak).
first=$(md5sum < "$(find "$OUT/frames" -name 'hemoglobin_*.png' | sort | head -n 1)")
mid=$(md5sum < "$(find "$OUT/frames" -name 'hemoglobin_*.png' | sort | sed -n "$((n / 2))p")")
[ "$first" != "$mid" ] || { echo "FAIL: previews do not change"; exit 1; }
grep -q "saved $n hemoglobin" "$OUT/demo1.log" || { cat "$OUT/demo1.log"; echo "FAIL: no summary"; exit 1; }
# Its two watchers share the folder: one index with a whole row for every
# saved frame of both, and a state on every row (the demo's --fps is below
# the timeline's state rate).
na=$(find "$OUT/frames" -name 'albedo_*.png' | wc -l)
rows=$(($(wc -l <"$OUT/frames/index.csv") - 1))
[ "$rows" = $((n + na)) ] || { echo "FAIL: index.csv has $rows rows for $n + $na frames"; exit 1; }
bad=$(tail -n +2 "$OUT/frames/index.csv" | grep -cvE '^[0-9]+,[0-9]+/[0-9]+,[0-9]+,(hemoglobin|albedo),"[^"]+",[0-9]+,[0-9]+,[0-9]+,[0-9]*,"[^"]+"$' || true)
[ "$bad" = 0 ] || { echo "FAIL: $bad malformed or stateless rows in index.csv"; exit 1; }
unknown=$(grep -c ',"unknown: ' "$OUT/frames/index.csv" || true)
[ "$unknown" -le $((rows / 20)) ] || { echo "FAIL: $unknown of $rows rows have no known state"; exit 1; }
echo "index.csv: $rows rows ($n hemoglobin, $na albedo), $unknown with the state unknown"
# The viewer link opens the rig the demo drives (the page side is
# test_web_viewer's "the address opens subject, instance and token").
grep -Eq '^viewer: http://127\.0\.0\.1:[0-9]+/\?subject=demo&instance=demo#token=demo$' "$OUT/demo1.out" ||
    { cat "$OUT/demo1.out"; echo "FAIL: the demo does not print the viewer link to demo/demo"; exit 1; }
[ "$(cat "$OUT/viewer-url")" = "$(sed -n 's/^viewer: //p' "$OUT/demo1.out")" ] || { echo "FAIL: viewer-url differs"; exit 1; }
# No blushd or blush-client of this run is left.
if pgrep -f -- "$OUT/" >/dev/null; then echo "FAIL: a process of the demo is still running"; exit 1; fi

# Second run: the subject is reused, not synthesised again.
run 2>"$OUT/demo2.log" || { cat "$OUT/demo2.log"; echo "FAIL: second run"; exit 1; }
if grep -q synthesising "$OUT/demo2.log"; then echo "FAIL: subject made again"; exit 1; fi
echo "ok: $n previews, idempotent"
