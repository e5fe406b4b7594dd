#!/usr/bin/env bash
# The web viewer in a real browser: blushd with --http on a free loopback
# port and a tokens file (an operator and a viewer), then
# tests/web/viewer.test.mjs in Debian's headless Chromium through
# playwright-core (installed into tests/web/node_modules from its
# package-lock.json when missing). Screenshots go to $BLUSH_ARTIFACT_DIR
# (default <build>/artifacts): viewer*.png, among them the 1920x1080 and
# phone layouts, the neutral comparison and an outage (a second blushd the
# test stops). Every process it starts is stopped on exit.
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
ART=${BLUSH_ARTIFACT_DIR:-$(cd "$BIN/.." && pwd)/artifacts}
W=$(mktemp -d "${TMPDIR:-/tmp}/blush-web-XXXXXX")
SERVER=
SERVER2=
cleanup() {
    for p in $SERVER $SERVER2; do
        kill -TERM "$p" 2>/dev/null || true
        wait "$p" 2>/dev/null || true
    done
    rm -rf "$W"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; [ -f "$W/blushd.log" ] && tail -n 30 "$W/blushd.log"; exit 1; }

# Chromium, node and playwright-core (CHROMIUM is set by it).
. "$SRC/tests/web/browser-prereqs.sh"

# A small synthetic face: its cheeks are where viewer.test.mjs looks.
"$BIN/blush" synth --out "$W/synth" --size 256 --seed 1 >"$W/synth.log" 2>&1 || { cat "$W/synth.log"; fail "blush synth"; }
mkdir -p "$W/subjects"
cp "$W/synth/subject.exr" "$W/subjects/face.exr"
OP=op-$RANDOM$RANDOM
VI=view-$RANDOM$RANDOM
printf 'operator %s director\nviewer %s actor\n' "$OP" "$VI" >"$W/tokens"

"$BIN/blushd" --subjects "$W/subjects" --tokens "$W/tokens" --listen 127.0.0.1:0 \
    --http 127.0.0.1:0 --http-port-file "$W/http-port" --web-root "$SRC/client/web" \
    --livelink 127.0.0.1:0 --livelink-rig face/live --livelink-port-file "$W/udp-port" \
    --threads 2 2>"$W/blushd.log" &
SERVER=$!
for _ in $(seq 1 200); do
    [ -s "$W/http-port" ] && break
    kill -0 "$SERVER" 2>/dev/null || fail "blushd exited"
    sleep 0.05
done
[ -s "$W/http-port" ] || fail "blushd did not write its --http port"
PORT=$(cat "$W/http-port")
for _ in $(seq 1 100); do [ -s "$W/udp-port" ] && break; sleep 0.05; done
UDP_PORT=$(cat "$W/udp-port")
mkdir -p "$ART"
# A second blushd that the outage test stops (issue 14 item 9).
"$BIN/blushd" --subjects "$W/subjects" --tokens "$W/tokens" --listen 127.0.0.1:0 \
    --http 127.0.0.1:0 --http-port-file "$W/http-port2" --web-root "$SRC/client/web" --threads 1 2>"$W/blushd2.log" &
SERVER2=$!
for _ in $(seq 1 200); do [ -s "$W/http-port2" ] && break; sleep 0.05; done
[ -s "$W/http-port2" ] || fail "the second blushd did not write its --http port"

# The codec's own vectors first (no browser), then the browser.
node --test "$SRC/tests/web/wire.test.mjs" || fail "wire.test.mjs"
BLUSH_VIEWER_URL="http://127.0.0.1:$PORT/" BLUSH_OPERATOR_TOKEN=$OP BLUSH_VIEWER_TOKEN=$VI \
    BLUSH_LIVELINK="127.0.0.1:$UDP_PORT" BLUSH_CLIENT="$BIN/blush-client" \
    BLUSH_RECORDING="$SRC/tests/data/livelink/debug-mouthsmileleft.gesichter" \
    BLUSH_OUTAGE_URL="http://127.0.0.1:$(cat "$W/http-port2")/" BLUSH_OUTAGE_PID=$SERVER2 \
    BLUSH_ARTIFACT_DIR=$ART CHROMIUM=$CHROMIUM \
    timeout 300 node --test --test-concurrency=1 "$SRC/tests/web/viewer.test.mjs" || fail "viewer.test.mjs"
for f in viewer viewer-compare-side viewer-compare-split viewer-1920x1080 viewer-phone viewer-outage viewer-side-1920x1080 viewer-split-1920x1080; do
    [ -s "$ART/$f.png" ] || fail "no screenshot $f.png"
done
wait "$SERVER2" 2>/dev/null || true # stopped by the outage test
SERVER2=
# The token never shows up in the server's log.
if grep -q -- "$OP" "$W/blushd.log"; then fail "the operator token is in the log"; fi
grep -q "WebSocket from" "$W/blushd.log" || fail "no WebSocket connection logged"

kill -TERM "$SERVER"
wait "$SERVER" || fail "blushd did not stop cleanly"
SERVER=
echo "ok: browser test passed; screenshot $ART/viewer.png"
