#!/usr/bin/env bash
# How much `blush-client watch --out` delays the stream it saves: one blushd with a synthetic subject, a timeline played at 60 Hz
# for ~10 s on a shared rig, and watchers reading it with and without
# --out (--save both: f32 EXR + colour PNG per frame). Prints each
# watcher's own summary line (end-to-end latency p50/p99 = receive time
# in the server clock minus t_state) side by side.
#   scripts/bench-watch-out.sh [SIZE] [CLIENT...]
# SIZE: subject side (default 512). CLIENT: blush-client binaries to
# compare (default build/bin/blush-client), e.g. an older build's.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
BIN=${BLUSH_BIN:-$ROOT/build/bin}
SIZE=${1:-512}
shift || true
CLIENTS=("$@")
[ ${#CLIENTS[@]} -gt 0 ] || CLIENTS=("$BIN/blush-client")
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-bench-watch-XXXXXX")
SERVER=
cleanup() {
    if [ -n "$SERVER" ]; then kill -TERM "$SERVER" 2>/dev/null || true; wait "$SERVER" 2>/dev/null || true; fi
    rm -rf "$T"
}
trap cleanup EXIT
"$BIN/blush" synth --out "$T/synth" --size "$SIZE" --seed 1 --quiet >/dev/null 2>&1 ||
    "$BIN/blush" synth --out "$T/synth" --size "$SIZE" --seed 1 >/dev/null
mkdir -p "$T/subjects"
cp "$T/synth/subject.exr" "$T/subjects/face.exr"
"$BIN/blushd" --subjects "$T/subjects" --listen 127.0.0.1:0 --port-file "$T/port" --threads 2 2>"$T/blushd.log" &
SERVER=$!
for _ in $(seq 1 200); do [ -s "$T/port" ] && break; sleep 0.05; done
C="--connect 127.0.0.1:$(cat "$T/port")"
# 10 s: anger up and down every second, so every tick is a new state.
{
    echo "t,anger,global_scale"
    for i in $(seq 0 10); do echo "$i,$((i % 2)),1"; done
} >"$T/tl.csv"
run() { # label client args...
    local label=$1 client=$2
    shift 2
    # shellcheck disable=SC2086
    "$client" $C watch face/bench --content hemoglobin --encoding f32 --quiet --idle-exit 2 "$@" 2>"$T/w.log" &
    local w=$!
    sleep 0.5
    # shellcheck disable=SC2086
    "$BIN/blush-client" $C play "$T/tl.csv" face/bench --rate 60 --quiet
    wait "$w" || true
    echo "$label:"
    sed 's/^/    /' "$T/w.log"
    rm -rf "$T/out"
}
echo "subject ${SIZE}x${SIZE}, timeline 10 s at 60 Hz, watch --content hemoglobin --encoding f32"
for c in "${CLIENTS[@]}"; do
    run "$c (no --out)" "$c"
    run "$c --out --save both" "$c" --out "$T/out" --save both
done
