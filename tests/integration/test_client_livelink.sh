#!/usr/bin/env bash
# Protocol 1.1 from the command line: the demo's second mode (a Live Link
# Face recording over UDP into the served rig) saves applied states whose
# curves and derived emotions move, and hemoglobin previews that change;
# `blush-client play` of a Live Link Face take sends its curves, which
# `watch --content state` prints as JSON lines with the take's values.
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
OUT=$(mktemp -d "${TMPDIR:-/tmp}/blush-ll-XXXXXX")
SERVER=
cleanup() {
    if [ -n "$SERVER" ]; then kill -TERM "$SERVER" 2>/dev/null || true; wait "$SERVER" 2>/dev/null || true; fi
    rm -rf "$OUT"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; exit 1; }

# 1. The demo, second mode, fast: the all-curves recording at 600 Hz (6 s).
BLUSH_BIN=$BIN BLUSH_DEMO_OUT=$OUT/demo BLUSH_DEMO_SIZE=64 BLUSH_DEMO_FPS=20 BLUSH_DEMO_MODE=livelink \
    BLUSH_DEMO_LL_RATE=600 bash "$SRC/scripts/demo.sh" 2>"$OUT/demo.log" || { cat "$OUT/demo.log"; fail "demo.sh livelink"; }
n=$(wc -l <"$OUT/demo/states.jsonl")
[ "$n" -ge 30 ] || { cat "$OUT/demo.log"; fail "only $n states"; }
/usr/bin/python3 - "$OUT/demo/states.jsonl" <<'PY' || fail "states do not show the recording"
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
with_curves = [r for r in rows if r["curves"]]
assert len(with_curves) >= 20, len(with_curves)
assert len(with_curves[-1]["curves"]) == 61
# Most curves of the recording were seen well up at some point. The
# recording sweeps each curve from -1 to 1; the negative half is applied
# clamped to 0 (it used to be dropped, which held the previous curve's peak
# through it), so a 20 fps watch of a 600 Hz replay samples each curve's
# upper half only briefly: 0.2, not 0.5.
seen = {k for r in with_curves for k, v in r["curves"].items() if v > 0.2}
assert len(seen) >= 40, sorted(seen)
# Derived emotions moved (the smile and frown curves pass by), exercise never did.
assert max(r["weights"]["happiness"] for r in rows) > 0.05
assert max(r["weights"]["exercise"] for r in rows) == 0
print("states", len(rows), "curves seen", len(seen))
PY
nh=$(find "$OUT/demo/frames" -name 'hemoglobin_*.png' | wc -l)
[ "$nh" -ge 10 ] || fail "only $nh hemoglobin previews"
[ "$(find "$OUT/demo/frames" -name 'hemoglobin_*.png' -exec md5sum {} + | awk '{print $1}' | sort -u | wc -l)" -ge 3 ] ||
    fail "the hemoglobin previews do not change"
grep -q "replaying" "$OUT/demo.log" || fail "demo did not say what it replayed"

# 2. play a take; watch --content state prints it.
mkdir -p "$OUT/subjects"
cp "$OUT/demo/subjects/demo.exr" "$OUT/subjects/demo.exr"
"$BIN/blushd" --subjects "$OUT/subjects" --listen 127.0.0.1:0 --port-file "$OUT/port" 2>"$OUT/blushd.log" &
SERVER=$!
for _ in $(seq 1 100); do [ -s "$OUT/port" ] && break; sleep 0.05; done
C=("$BIN/blush-client" --connect "127.0.0.1:$(cat "$OUT/port")")
cat >"$OUT/take.csv" <<'CSV'
Timecode,BlendShapeCount,JawOpen,MouthSmileLeft,MouthSmileRight,HeadYaw,state_happiness
00:00:00:00.000,61,0.1,0.2,0.2,-0.5,0
00:00:00:12.000,61,0.4,0.6,0.6,0.25,0.1
00:00:00:24.000,61,0.7,1,1,0.5,0.2
CSV
"${C[@]}" watch demo/take --content state --count 4 >"$OUT/take-states.jsonl" 2>"$OUT/watch.log" &
W=$!
sleep 0.5
"${C[@]}" play "$OUT/take.csv" demo/take --quiet 2>"$OUT/play.log" || { cat "$OUT/play.log"; fail "play take"; }
grep -q "Live Link Face take: 3 rows" "$OUT/play.log" || { cat "$OUT/play.log"; fail "play did not see a take"; }
wait "$W" || { cat "$OUT/watch.log"; fail "watch --content state"; }
/usr/bin/python3 - "$OUT/take-states.jsonl" <<'PY' || fail "watch --content state lines"
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
assert len(rows) == 4, len(rows)
assert rows[0]["curves"] == {}, rows[0]          # before the take: no curves
last = rows[-1]
assert abs(last["curves"]["jawOpen"] - 0.7) < 1e-6, last["curves"]["jawOpen"]
assert abs(last["curves"]["headYaw"] - 0.5) < 1e-6
assert last["curves"]["tongueOut"] == 0
assert last["weights"]["happiness"] > rows[1]["weights"]["happiness"] > 0
for r in rows: assert set(r) == {"seq", "t_state", "latency_ms", "global_scale", "weights", "curves"}
print("take states ok", [round(r["weights"]["happiness"], 3) for r in rows])
PY
# A take with a bad value is refused before anything is sent.
printf 'Timecode,BlendShapeCount,JawOpen\n00:00:00:00,61,1.5\n' >"$OUT/bad.csv"
if "${C[@]}" play "$OUT/bad.csv" demo/take 2>"$OUT/bad.log"; then fail "a bad take played"; fi
grep -q 'jawOpen = "1.5"' "$OUT/bad.log" || { cat "$OUT/bad.log"; fail "bad take message"; }
kill -TERM "$SERVER"; wait "$SERVER" || fail "blushd did not stop cleanly"; SERVER=

# 3. livelink bench --rigs: two filters on the same noisy input, one run.
rm -f "$OUT/port" "$OUT/uport"
"$BIN/blushd" --subjects "$OUT/subjects" --listen 127.0.0.1:0 --port-file "$OUT/port" --livelink 127.0.0.1:0 \
    --livelink-port-file "$OUT/uport" --livelink-rig raw=demo/raw@none --livelink-rig euro=demo/euro@oneeuro:1,0.5 \
    2>"$OUT/blushd2.log" &
SERVER=$!
for _ in $(seq 1 100); do [ -s "$OUT/port" ] && [ -s "$OUT/uport" ] && break; sleep 0.05; done
"$BIN/blush-client" --connect "127.0.0.1:$(cat "$OUT/port")" livelink bench --rigs raw=demo/raw,euro=demo/euro \
    --to "127.0.0.1:$(cat "$OUT/uport")" --seconds 3 >"$OUT/bench.txt" 2>&1 || { cat "$OUT/bench.txt"; fail "bench --rigs"; }
cat "$OUT/bench.txt"
/usr/bin/python3 - "$OUT/bench.txt" <<'PY' || fail "bench --rigs figures"
import sys
rows = {l.split()[0]: l.split() for l in open(sys.argv[1]) if l.startswith("  raw ") or l.startswith("  euro ")}
raw, euro = rows["raw"], rows["euro"]
# unfiltered: the input's jitter; One Euro: several times less
assert abs(float(raw[6].rstrip("x")) - 1.0) < 0.05, raw
assert float(euro[6].rstrip("x")) > 2.0, euro
PY
kill -TERM "$SERVER"; wait "$SERVER" || fail "blushd did not stop cleanly"; SERVER=

# 4. Takes on the server: record a Live Link recording as it is applied,
# play that take into another rig while recording it, and compare.
rm -f "$OUT/port" "$OUT/uport"
"$BIN/blushd" --subjects "$OUT/subjects" --listen 127.0.0.1:0 --port-file "$OUT/port" --livelink 127.0.0.1:0 \
    --livelink-port-file "$OUT/uport" --livelink-rig demo/live 2>"$OUT/blushd3.log" &
SERVER=$!
for _ in $(seq 1 100); do [ -s "$OUT/port" ] && [ -s "$OUT/uport" ] && break; sleep 0.05; done
C=("$BIN/blush-client" --connect "127.0.0.1:$(cat "$OUT/port")")
"${C[@]}" record demo/live --out "$OUT/A.csv" --seconds 3 2>"$OUT/recA.log" &
R=$!
# The same states saved by watch: its index and EXR headers carry the timecode.
"${C[@]}" watch demo/live --content hemoglobin --size 32x32 --out "$OUT/wtc" --duration 3 --quiet 2>"$OUT/wtc.log" &
WT=$!
sleep 0.7
"$BIN/blush-client" livelink send "$SRC/tests/data/livelink/debug-mouthsmileleft.gesichter" \
    --to "127.0.0.1:$(cat "$OUT/uport")" --rate 30 --quiet 2>"$OUT/send.log" || { cat "$OUT/send.log"; fail "livelink send"; }
wait "$R" || { cat "$OUT/recA.log"; fail "record demo/live"; }
wait "$WT" || { cat "$OUT/wtc.log"; fail "watch --out demo/live"; }
/usr/bin/python3 - "$OUT/wtc/index.csv" "$SRC/tests/data/livelink/debug-mouthsmileleft.gesichter" <<'PY' || fail "watch index timecodes"
import csv, gzip, struct, sys
r = list(csv.reader(open(sys.argv[1])))
assert r[0][-2] == "timecode_ns", r[0]
d = gzip.open(sys.argv[2]).read(); n = struct.unpack(">I", d[1:5])[0]; off = 5; times = set()
for _ in range(n):
    L = struct.unpack(">I", d[off:off + 4])[0]; p = d[off + 4:off + 4 + L]; off += 4 + L
    frame, sub, num, den = struct.unpack(">ifii", p[59:75])
    times.add(round((frame + sub) * den / num * 1e9))
tc = [int(x[-2]) for x in r[1:] if x[-2]]
# Live Link drove these states: most rows carry a timecode (the first, the
# rig's neutral before the first packet, has none), each one a packet's
# (frame + sub-frame) at its rate, to the nanosecond.
assert len(tc) >= 10, (len(r) - 1, len(tc))
assert all(min(abs(t - u) for u in times) <= 1 for t in tc), [t for t in tc if min(abs(t - u) for u in times) > 1][:5]
print("watch index:", len(r) - 1, "rows,", len(tc), "with a frame-exact timecode")
PY
if command -v exrheader >/dev/null; then
    last=$(ls "$OUT"/wtc/hemoglobin_*.exr | tail -n 1)
    exrheader "$last" | grep -q 'blush:timecode' || fail "no blush:timecode in $last"
fi
"${C[@]}" record demo/copy --out "$OUT/B.csv" --seconds 4 2>"$OUT/recB.log" &
R=$!
sleep 0.7
"${C[@]}" play "$OUT/A.csv" demo/copy --quiet 2>"$OUT/playA.log" || { cat "$OUT/playA.log"; fail "play the recorded take"; }
wait "$R" || { cat "$OUT/recB.log"; fail "record demo/copy"; }
/usr/bin/python3 - "$OUT/A.csv" "$OUT/B.csv" "$SRC/tests/data/livelink/debug-mouthsmileleft.gesichter" <<'PY' || fail "take round trip"
import csv, gzip, struct, sys
def rows(p):
    r = list(csv.reader(open(p)))
    return r[0], r[1:]
ha, a = rows(sys.argv[1]); hb, b = rows(sys.argv[2])
assert ha == hb, (ha, hb)
assert ha[:3] == ["Timecode", "BlendShapeCount", "EyeBlinkLeft"] and ha[63].startswith("state_"), ha[:4]
assert len(ha) == 2 + 61 + 8, len(ha)   # the demo subject's 8 bases
# Timecodes: frame-exact against the packets' own frame numbers.
d = gzip.open(sys.argv[3]).read(); n = struct.unpack(">I", d[1:5])[0]; off = 5; frames = set()
for _ in range(n):
    L = struct.unpack(">I", d[off:off + 4])[0]; p = d[off + 4:off + 4 + L]; off += 4 + L
    frames.add(struct.unpack(">i", p[59:63])[0])
def frame(tc):
    h, m, s, f = tc.split(":"); return round((int(h) * 3600 + int(m) * 60 + int(s)) * 60 + float(f))
fa = [frame(r[0]) for r in a]
assert len(a) >= 20 and all(f in frames for f in fa), (len(a), fa[:5], sorted(frames)[:5])
# Played back: every row of B is a row of A, in order, curves to 1e-6.
cur = lambda r: [float(x) for x in r[2:63]]
j = 0
for r in b:
    while j < len(a) and max(abs(x - y) for x, y in zip(cur(a[j]), cur(r))) > 1e-6: j += 1
    assert j < len(a), ("a played row is no recorded row", r[:6])
assert cur(b[-1]) == cur(a[-1])
assert len(b) >= len(a) // 2, (len(a), len(b))
print("take round trip:", len(a), "rows recorded,", len(b), "played back and recorded, curves equal to 1e-6; timecodes frame-exact")
PY
# A take with a row missing a column: refused, nothing sent.
head -c 2000 "$OUT/A.csv" | head -2 | sed '2s/,[^,]*$//' >"$OUT/short.csv"
if "${C[@]}" play "$OUT/short.csv" demo/copy2 2>"$OUT/short.log"; then fail "a take with a missing column played"; fi
grep -q "fields, the header has" "$OUT/short.log" || { cat "$OUT/short.log"; fail "missing-column message"; }
kill -TERM "$SERVER"; wait "$SERVER" || fail "blushd did not stop cleanly"; SERVER=
echo "ok: demo livelink mode ($n states, $nh previews), play take, watch --content state, bench --rigs, record/play round trip"
