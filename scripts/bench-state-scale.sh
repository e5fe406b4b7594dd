#!/usr/bin/env bash
# The state stream at scale: `blush-client loadtest --content state` with
# N viewers of one shared rig whose operator sends 60 states a second, on
# one blushd (docs/BENCHMARKS.md, "The state stream at scale"). Prints, per
# N, the load average, the loadtest summary (fps, end-to-end p50/p99/max),
# blushd's CPU and its loop thread's, and the server CPU per delivered
# state (blushd CPU seconds over the window / states delivered).
#
#   scripts/bench-state-scale.sh [BIN]      # BIN: build/bin
#   VIEWERS="1000 5000" DURATION=10 WARMUP=2 KEEP=1 BLUSHD_ARGS="--max-fps 120"
set -euo pipefail
BIN=${1:-build/bin}
VIEWERS=${VIEWERS:-"1000 5000"}
DURATION=${DURATION:-10}
WARMUP=${WARMUP:-2}
# Each viewer is a descriptor in blushd and one in the generator: the soft
# limit goes up to the hard one, which must hold the largest N.
ulimit -n "$(ulimit -Hn)" 2>/dev/null || true
max=0
for n in $VIEWERS; do [ "$n" -gt "$max" ] && max=$n; done
if [ "$(ulimit -n)" != unlimited ] && [ "$(ulimit -n)" -lt $((max + 256)) ]; then
    echo "ulimit -n is $(ulimit -n) (hard $(ulimit -Hn)): $max viewers need $((max + 256)) descriptors" >&2
    exit 2
fi
echo "descriptors (ulimit -n): $(ulimit -n); cores: $(nproc)"
W=$(mktemp -d "${TMPDIR:-/tmp}/blush-bench-state-XXXXXX")
SP=
cleanup() {
    [ -n "$SP" ] && kill "$SP" 2>/dev/null || true
    if [ -n "${KEEP:-}" ]; then echo "kept $W"; else rm -rf "$W"; fi
}
trap cleanup EXIT
mkdir -p "$W/subjects"
"$BIN/blush" synth --out "$W/s256" --size 256 --quiet >/dev/null
cp "$W/s256/subject.exr" "$W/subjects/face.exr"
thread_cpu() { awk -v hz="$(getconf CLK_TCK)" '{ sub(/^.*\) /, ""); print ($12 + $13) / hz }' "/proc/$1/task/$1/stat"; }
for n in $VIEWERS; do
    rm -f "$W/port"
    "$BIN/blushd" --subjects "$W/subjects" --listen 127.0.0.1:0 --port-file "$W/port" \
        --max-connections $((n + 64)) ${BLUSHD_ARGS:-} 2>"$W/blushd-$n.log" &
    SP=$!
    for _ in $(seq 200); do [ -s "$W/port" ] && break; sleep 0.05; done
    echo "== $n viewers, --content state, operator 60 Hz, ${DURATION} s after ${WARMUP} s warm-up${BLUSHD_ARGS:+, blushd ${BLUSHD_ARGS}}"
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
    l0=$(thread_cpu "$SP")
    t0=$(date +%s.%N)
    "$BIN/blush-client" --connect "127.0.0.1:$(cat "$W/port")" loadtest face/scale --viewers "$n" --content state \
        --rate 60 --duration "$DURATION" --warmup "$WARMUP" --server-pid "$SP" >"$W/state-$n.json" 2>"$W/state-$n.err" ||
        { cat "$W/state-$n.err"; exit 1; }
    t1=$(date +%s.%N)
    l1=$(thread_cpu "$SP")
    grep -v '^blush-client: ' "$W/state-$n.err" || true
    python3 - "$W/state-$n.json" "$DURATION" "$n" <<'PY'
import json, sys
d = json.load(open(sys.argv[1])); dur = float(sys.argv[2]); n = int(sys.argv[3])
v, l, s = d["viewers"], d["latency_ms"], d.get("server") or {}
cpu = s.get("cpu_percent")
delivered = v["fps_mean"] * v["count"] * dur
print("viewers %d  fps min %.2f mean %.2f  e2e p50 %.2f p99 %.2f max %.2f ms  skipped %d  lost %d  errors %s"
      % (v["count"], v["fps_min"], v["fps_mean"], l["end_to_end"]["p50"], l["end_to_end"]["p99"],
         l["end_to_end"]["max"], d["frames"]["skipped_latest_wins"], d["frames"]["lost"], d["errors"]))
if cpu is not None and delivered > 0:
    print("server cpu %.1f %%  generator cpu %s %%  delivered %.0f states/s  server CPU per delivered state %.2f us"
          % (cpu, d.get("client_cpu_percent"), delivered / dur, cpu / 100 * dur / delivered * 1e6))
PY
    echo "blushd loop thread CPU over the run (setup included): $(awk -v a="$l0" -v b="$l1" -v t0="$t0" -v t1="$t1" 'BEGIN { printf "%.1f%%", (b - a) / (t1 - t0) * 100 }')"
    kill "$SP"; wait "$SP" 2>/dev/null || true; SP=
done
