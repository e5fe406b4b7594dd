#!/usr/bin/env bash
# The Blush demo: a synthetic subject served by blushd, driven by the bundled
# timeline (neutral -> smile -> anger -> fear -> exercise), with preview PNG
# frames of hemoglobin (and albedo, when the server offers it) saved into
# out/demo/frames/.
#
#   scripts/demo.sh            (after the README's build command)
#
# Environment: BLUSH_BIN (default build/bin), BLUSH_DEMO_OUT (out/demo),
# BLUSH_DEMO_SIZE (512), BLUSH_DEMO_FPS (preview frames per second, 10), BLUSH_DEMO_STATE_FPS (applied states per second in states.jsonl, 60),
# BLUSH_DEMO_SERVE=1 to keep serving afterwards (the timeline loops on the
# shared rig, so the viewer URL stays live) until Ctrl-C. The viewer URL it
# prints (and writes to out/demo/viewer-url) opens the demo's instance.
# BLUSH_DEMO_MODE=livelink: the second mode. Instead of the timeline, a Live
# Link Face recording (BLUSH_DEMO_RECORDING, default every ARKit curve in
# turn) is replayed over UDP into blushd --livelink, as a phone would send
# it, at BLUSH_DEMO_LL_RATE datagrams a second (60): the face moves and
# blushes by itself; the applied states go to out/demo/states.jsonl.
# Idempotent: the subject is made once and reused; old frames are replaced.
# Leaves no process behind: blushd and the watchers are stopped on any exit.
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BIN=${BLUSH_BIN:-$ROOT/build/bin}
OUT=${BLUSH_DEMO_OUT:-$ROOT/out/demo}
SIZE=${BLUSH_DEMO_SIZE:-512}
FPS=${BLUSH_DEMO_FPS:-10}
TIMELINE=$ROOT/data/timelines/demo.csv
MODE=${BLUSH_DEMO_MODE:-timeline}
RECORDING=${BLUSH_DEMO_RECORDING:-$ROOT/tests/data/livelink/debug-all-blendshapes.gesichter}

say() { echo "demo: $*" >&2; }
die() { echo "demo: $*" >&2; exit 1; }

case "$MODE" in timeline|livelink) ;; *) die "BLUSH_DEMO_MODE=$MODE: expected timeline or livelink" ;; esac

for p in blush blushd blush-client; do
    [ -x "$BIN/$p" ] || die "$BIN/$p not found; build first (see the README)"
done

mkdir -p "$OUT/subjects"
# The subjects folder holds only subject files: blushd loads every .exr in it.
if [ ! -f "$OUT/subjects/demo.exr" ]; then
    say "synthesising a ${SIZE}x${SIZE} demo subject"
    "$BIN/blush" synth --out "$OUT/synth" --size "$SIZE"
    cp "$OUT/synth/subject.exr" "$OUT/subjects/demo.exr.part"
    mv "$OUT/subjects/demo.exr.part" "$OUT/subjects/demo.exr"
fi

SERVER= WATCH_H= WATCH_A= WATCH_S=
cleanup() {
    for p in $WATCH_H $WATCH_A $WATCH_S; do kill -TERM "$p" 2>/dev/null || true; done
    for p in $WATCH_H $WATCH_A $WATCH_S; do wait "$p" 2>/dev/null || true; done
    if [ -n "$SERVER" ]; then
        kill -TERM "$SERVER" 2>/dev/null || true
        wait "$SERVER" 2>/dev/null || true
    fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# blushd binds port 0 and writes the port it got: picking a "free" port
# here and binding it later races with anything else on the machine.
rm -f "$OUT/port" "$OUT/http-port" "$OUT/udp-port" "$OUT/viewer-url"
LIVELINK=()
[ "$MODE" = livelink ] && LIVELINK=(--livelink 127.0.0.1:0 --livelink-rig demo/demo --livelink-port-file "$OUT/udp-port")
"$BIN/blushd" --subjects "$OUT/subjects" --listen 127.0.0.1:0 --port-file "$OUT/port" --http 127.0.0.1:0 \
    --http-port-file "$OUT/http-port" "${LIVELINK[@]}" 2>"$OUT/blushd.log" &
SERVER=$!
for _ in $(seq 1 100); do
    [ -s "$OUT/port" ] && [ -s "$OUT/http-port" ] && break
    kill -0 "$SERVER" 2>/dev/null || die "blushd exited; see $OUT/blushd.log"
    sleep 0.1
done
[ -s "$OUT/port" ] || die "blushd did not start listening; see $OUT/blushd.log"
ADDR=127.0.0.1:$(cat "$OUT/port")
CLIENT=("$BIN/blush-client" --connect "$ADDR")
"${CLIENT[@]}" subjects --timeout 2 >/dev/null || die "blushd does not answer on $ADDR; see $OUT/blushd.log"
say "blushd serving $OUT/subjects on $ADDR"
# The web viewer on the same server (docs/WEB.md), opening the rig the demo
# drives: subject and instance in the query, the token in the fragment (the
# browser never sends a fragment to the server). Without --tokens blushd
# serves loopback only and takes any token; BLUSH_DEMO_TOKEN names one.
RIG=${BLUSH_DEMO_RIG:-demo/demo} # run-demo.sh capture serves actor/demo
VIEWER_URL="http://127.0.0.1:$(cat "$OUT/http-port")/?subject=${RIG%/*}&instance=${RIG#*/}#token=${BLUSH_DEMO_TOKEN:-demo}"
echo "viewer: $VIEWER_URL"
echo "$VIEWER_URL" >"$OUT/viewer-url"

# Two watchers share one folder (each content on its own, so a server
# without albedo still gives hemoglobin): --append lets the second in, and
# they share the folder's numbering and index.csv under its lock.
rm -rf "$OUT/frames"
mkdir -p "$OUT/frames"
"${CLIENT[@]}" watch "$RIG" --content hemoglobin --fps "$FPS" --save png --quiet \
    --out "$OUT/frames" --append 2>"$OUT/watch-hemoglobin.log" &
WATCH_H=$!
"${CLIENT[@]}" watch "$RIG" --content albedo --fps "$FPS" --save png --quiet \
    --out "$OUT/frames" --append 2>"$OUT/watch-albedo.log" &
WATCH_A=$!
# Start playing once the hemoglobin watcher has its first frame.
for _ in $(seq 1 100); do
    grep -q ',hemoglobin,' "$OUT/frames/index.csv" 2>/dev/null && break
    kill -0 "$WATCH_H" 2>/dev/null || die "watch failed: $(cat "$OUT/watch-hemoglobin.log")"
    sleep 0.1
done

if [ "$MODE" = livelink ]; then
    UDP=127.0.0.1:$(cat "$OUT/udp-port")
    "${CLIENT[@]}" watch "$RIG" --content state --fps "${BLUSH_DEMO_STATE_FPS:-60}" >"$OUT/states.jsonl" 2>"$OUT/watch-state.log" &
    WATCH_S=$!
    say "replaying $RECORDING over UDP to $UDP (Live Link Face) into $RIG"
    "$BIN/blush-client" livelink send "$RECORDING" --to "$UDP" --rate "${BLUSH_DEMO_LL_RATE:-60}" --quiet
else
    say "playing $TIMELINE on $RIG"
    "${CLIENT[@]}" play "$TIMELINE" "$RIG" --quiet
fi
sleep 0.5 # the trailing frame of the last state
if [ -n "$WATCH_S" ]; then
    kill -TERM "$WATCH_S" 2>/dev/null || true
    wait "$WATCH_S" || die "state watch failed: $(cat "$OUT/watch-state.log")"
    WATCH_S=
    say "$(wc -l <"$OUT/states.jsonl") applied states (weights and curves, JSON lines) in $OUT/states.jsonl"
fi

for p in $WATCH_H $WATCH_A; do kill -TERM "$p" 2>/dev/null || true; done
wait "$WATCH_H" || die "hemoglobin watch failed: $(cat "$OUT/watch-hemoglobin.log")"
if ! wait "$WATCH_A"; then
    say "no albedo previews: $(tail -n 1 "$OUT/watch-albedo.log")"
fi
WATCH_H= WATCH_A=
if [ "${BLUSH_DEMO_SERVE:-0}" = 1 ]; then
    if [ "$MODE" = livelink ]; then
        say "serving until Ctrl-C: viewer $VIEWER_URL (rig $RIG) looping the recording"
        "$BIN/blush-client" livelink send "$RECORDING" --to "$UDP" --rate "${BLUSH_DEMO_LL_RATE:-60}" --loop --quiet || true
    else
        say "serving until Ctrl-C: viewer $VIEWER_URL (rig $RIG) looping the timeline"
        "${CLIENT[@]}" play "$TIMELINE" "$RIG" --quiet --loop || true
    fi
fi
kill -TERM "$SERVER"
wait "$SERVER" || die "blushd did not stop cleanly; see $OUT/blushd.log"
SERVER=

nh=$(find "$OUT/frames" -name 'hemoglobin_*.png' | wc -l)
na=$(find "$OUT/frames" -name 'albedo_*.png' | wc -l)
tail -n 1 "$OUT/watch-hemoglobin.log" >&2 || true
say "saved $nh hemoglobin and $na albedo preview frames in $OUT/frames"
