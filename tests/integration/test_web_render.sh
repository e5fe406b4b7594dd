#!/usr/bin/env bash
# The face drawn in the page (client/web/gl_render.js, ?render=client)
# against `blush render`: blushd with --http and a tokens file, reference
# PNGs of the same subject, states and default camera at 512x512 from
# `blush render`, then tests/web/gl_render.test.mjs in Debian's headless
# Chromium (WebGL2 on SwiftShader) through playwright-core. The pairs and
# their CIEDE2000 maps go to $BLUSH_ARTIFACT_DIR/client-render (default
# <build>/artifacts). Every process it starts is stopped on exit.
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
ART=${BLUSH_ARTIFACT_DIR:-$(cd "$BIN/.." && pwd)/artifacts}
W=$(mktemp -d "${TMPDIR:-/tmp}/blush-webgl-XXXXXX")
SERVER=
cleanup() {
    if [ -n "$SERVER" ]; then kill -TERM "$SERVER" 2>/dev/null || true; wait "$SERVER" 2>/dev/null || true; fi
    rm -rf "$W"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; [ -f "$W/blushd.log" ] && tail -n 30 "$W/blushd.log"; exit 1; }

# Chromium, node and playwright-core (CHROMIUM is set by it).
. "$SRC/tests/web/browser-prereqs.sh"

# Two synthetic subjects: face, and a different one that replaces it.
"$BIN/blush" synth --out "$W/synth" --size 256 --seed 1 >"$W/synth.log" 2>&1 || { cat "$W/synth.log"; fail "blush synth"; }
"$BIN/blush" synth --out "$W/synth2" --size 256 --seed 2 --skin-type 5 >>"$W/synth.log" 2>&1 || { cat "$W/synth.log"; fail "blush synth 2"; }
mkdir -p "$W/subjects" "$W/ref"
cp "$W/synth/subject.exr" "$W/subjects/face.exr"
for s in "neutral" "anger --set anger=1 --global-scale 1.27" "fear --set fear=1 --global-scale 0.81"; do
    set -- $s
    name=$1; shift
    "$BIN/blush" render "$W/subjects/face.exr" --size 512x512 "$@" --out "$W/ref/$name.png" 2>>"$W/render.log" ||
        { cat "$W/render.log"; fail "blush render $name"; }
done
OP=op-$RANDOM$RANDOM
VI=view-$RANDOM$RANDOM
printf 'operator %s director\nviewer %s actor\n' "$OP" "$VI" >"$W/tokens"
"$BIN/blushd" --subjects "$W/subjects" --tokens "$W/tokens" --listen 127.0.0.1:0 \
    --http 127.0.0.1:0 --http-port-file "$W/http-port" --web-root "$SRC/client/web" \
    --livelink 127.0.0.1:0 --livelink-rig face/live --livelink-port-file "$W/udp-port" --threads 2 2>"$W/blushd.log" &
SERVER=$!
for _ in $(seq 1 600); do
    [ -s "$W/http-port" ] && break
    kill -0 "$SERVER" 2>/dev/null || fail "blushd exited"
    sleep 0.05
done
[ -s "$W/http-port" ] || fail "blushd did not write its --http port"
for _ in $(seq 1 100); do [ -s "$W/udp-port" ] && break; sleep 0.05; done
[ -s "$W/udp-port" ] || fail "blushd did not write its --livelink port"
# The render assets are made by a job after blushd listens: the page's
# first manifest may well be a 503 with Retry-After, which it retries.
mkdir -p "$ART/client-render"
node --test "$SRC/tests/web/png_de.test.mjs" || fail "png_de.test.mjs"
BLUSH_VIEWER_URL="http://127.0.0.1:$(cat "$W/http-port")/" BLUSH_OPERATOR_TOKEN=$OP BLUSH_VIEWER_TOKEN=$VI \
    BLUSH_REF_DIR="$W/ref" BLUSH_SUBJECTS="$W/subjects" BLUSH_SUBJECT2="$W/synth2/subject.exr" BLUSH_SERVER_PID=$SERVER \
    BLUSH_ARTIFACT_DIR="$ART/client-render" CHROMIUM=$CHROMIUM BLUSH_CLIENT="$BIN/blush-client" \
    BLUSH_LIVELINK="127.0.0.1:$(cat "$W/udp-port")" \
    BLUSH_RECORDING="$SRC/tests/data/livelink/debug-mouthsmileleft.gesichter" \
    timeout 600 node --test --test-concurrency=1 "$SRC/tests/web/gl_render.test.mjs" || fail "gl_render.test.mjs"
for f in neutral anger fear; do
    [ -s "$ART/client-render/$f-page.png" ] && [ -s "$ART/client-render/$f-de.png" ] || fail "no $f pair"
done
grep -q "render assets: .* off the loop" "$W/blushd.log" || fail "blushd has no render assets"
if grep -q -- "$OP" "$W/blushd.log"; then fail "the operator token is in the log"; fi
kill -TERM "$SERVER"
wait "$SERVER" || fail "blushd did not stop cleanly"
SERVER=
echo "ok: the page's own renderer matches blush render; pairs in $ART/client-render"
