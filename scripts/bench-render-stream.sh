#!/usr/bin/env bash
# Served rate and per-frame budget of rendered streams.
#
#   scripts/bench-render-stream.sh [BUILD_BIN_DIR]      (default build/bin)
#
# For each case, starts blushd on a synthetic subject (blush synth, 512²
# maps), renders one warm-up frame (llvmpipe compiles its shaders then),
# and runs `blush-client loadtest` with one viewer of a rendered stream
# asking for --fps 30 while one operator changes the state at 60 Hz. It
# prints one row per case: the fps the viewer got, the GL thread's budget
# per frame from blushd's /metrics (render = GL work with the readback
# issued, readback = fence wait and copy out, encode), how many frames ran
# the GL pipeline and how many were rendered ahead while the previous one
# was encoded, the server's CPU % and the 1-minute load average.
#
# Cases MODE-SIDE-ENCODING-MSAA: MODE "serial" is --render-pipeline 0
# (render, readback and encode in turn on the render thread), "pipe" the
# pipeline, "base" the blushd given in $BASE_BLUSHD (e.g. one built from an
# older commit: its own defaults, no stage times in its /metrics, MSAA
# ignored). Environment: DURATION (s per case, default 10), CASES (a subset,
# e.g. CASES="base-512-jpeg-1 pipe-512-jpeg-1"), BASE_BLUSHD, ROUNDS (run the
# case list this many times, interleaved, then print each case's median
# row; default 1).
set -euo pipefail
BIN=${1:-build/bin}
DURATION=${DURATION:-10}
ROUNDS=${ROUNDS:-1}
CASES=${CASES:-"serial-512-jpeg-1 pipe-512-jpeg-1 serial-512-png-1 pipe-512-png-1 pipe-256-jpeg-1 pipe-256-png-1 pipe-512-jpeg-2 pipe-512-jpeg-4 pipe-512-png-4 pipe-256-jpeg-4 pipe-256-png-4"}
for p in blushd blush-client blush; do
    [ -x "$BIN/$p" ] || { echo "bench-render-stream: $BIN/$p not found (build first, or pass the bin folder)" >&2; exit 2; }
done
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-brs-XXXXXX")
SP=
cleanup() {
    [ -n "$SP" ] && kill "$SP" 2>/dev/null && wait "$SP" 2>/dev/null || true
    rm -rf "$T"
}
trap cleanup EXIT
mkdir -p "$T/subjects"
"$BIN/blush" synth --out "$T/synth" --size 512 --quiet >/dev/null
cp "$T/synth/subject.exr" "$T/subjects/s.exr"

metrics() { curl -s "http://127.0.0.1:$MPORT/metrics"; }

printf '%-18s %6s %10s %11s %9s %8s %7s %6s %6s\n' case fps render_ms readback_ms encode_ms gl_renders ahead cpu% load1
for round in $(seq "$ROUNDS"); do
for c in $CASES; do
    IFS=- read -r mode side enc msaa <<<"$c"
    server=("$BIN/blushd")
    case $mode in
        serial) server+=(--render-msaa "$msaa" --render-pipeline 0) ;;
        pipe) server+=(--render-msaa "$msaa" --render-pipeline 1) ;;
        base) [ -x "${BASE_BLUSHD:-}" ] || { echo "bench-render-stream: $c needs BASE_BLUSHD" >&2; exit 2; }
              server=("$BASE_BLUSHD") ;;
        *) echo "bench-render-stream: case $c: mode is serial, pipe or base" >&2; exit 2 ;;
    esac
    rm -f "$T/port" "$T/mport"
    "${server[@]}" --subjects "$T/subjects" --listen 127.0.0.1:0 --port-file "$T/port" \
        --metrics 127.0.0.1:0 --metrics-port-file "$T/mport" 2>"$T/blushd-$c.log" &
    SP=$!
    for _ in $(seq 200); do [ -s "$T/port" ] && [ -s "$T/mport" ] && break; sleep 0.05; done
    PORT=$(cat "$T/port")
    MPORT=$(cat "$T/mport")
    common=(--connect "127.0.0.1:$PORT" loadtest s/bench --viewers 1 --content frame --encoding "$enc"
            --size "${side}x${side}" --fps 30 --rate 60)
    # Warm-up: shader compilation and the subject's upload stay out of the numbers.
    "$BIN/blush-client" "${common[@]}" --warmup 0 --duration 2 >/dev/null 2>"$T/warm-$c.err" || {
        cat "$T/warm-$c.err" >&2; exit 1; }
    metrics >"$T/m0"
    "$BIN/blush-client" "${common[@]}" --warmup 1 --duration "$DURATION" --server-pid "$SP" \
        >"$T/lt-$c.json" 2>"$T/lt-$c.err" || { cat "$T/lt-$c.err" >&2; exit 1; }
    metrics >"$T/m1"
    load=$(cut -d' ' -f1 /proc/loadavg)
    python3 - "$c" "$T/m0" "$T/m1" "$T/lt-$c.json" "$load" <<'PY' | tee -a "$T/rows"
import json, re, sys
name, m0, m1, lt, load = sys.argv[1:]
def read(p):
    d = {}
    for line in open(p):
        if line.startswith("#"):
            continue
        k, _, v = line.rpartition(" ")
        if k:
            d[k] = float(v)
    return d
a, b = read(m0), read(m1)
def delta(k):
    return b.get(k, 0.0) - a.get(k, 0.0)
def per_frame(stage):
    n = delta('blush_render_stage_seconds_count{stage="%s"}' % stage)
    return 1000.0 * delta('blush_render_stage_seconds_sum{stage="%s"}' % stage) / n if n else float("nan")
j = json.load(open(lt))
v = j["viewers"]
fps = v.get("fps_mean", v.get("fps_min", float("nan")))
cpu = j.get("server", {}).get("cpu_percent", float("nan"))
print("%-18s %6.1f %10.1f %11.1f %9.1f %8d %7d %6.0f %6s" % (
    name, fps, per_frame("render"), per_frame("readback"), per_frame("encode"),
    delta("blush_frames_rendered_total"), delta("blush_render_prefetched_total"), cpu, load))
PY
    kill "$SP"
    wait "$SP" 2>/dev/null || true
    SP=
done
done
if [ "$ROUNDS" -gt 1 ]; then
    echo "median of $ROUNDS rounds:"
    python3 - "$T/rows" $CASES <<'PY'
import statistics, sys
rows = {}
for line in open(sys.argv[1]):
    f = line.split()
    rows.setdefault(f[0], []).append([float(x) for x in f[1:]])
for c in sys.argv[2:]:
    r = rows.get(c)
    if not r:
        continue
    med = [statistics.median(col) for col in zip(*r)]
    print("%-18s %6.1f %10.1f %11.1f %9.1f %8d %7d %6.0f %6.2f  (fps %s)" % (
        c, med[0], med[1], med[2], med[3], med[4], med[5], med[6], med[7],
        " ".join("%.1f" % x[0] for x in r)))
PY
fi
