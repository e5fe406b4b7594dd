#!/usr/bin/env bash
# The installed tree (issue 14 item 11): `cmake --install` to a temporary
# prefix, the tree moved elsewhere, then its own programs run from an
# unrelated folder: blush synth + blush render (spectra and face mesh from
# <prefix>/share/blush), blushd serving the viewer page from
# <prefix>/share/blush/web and a frame. Nothing may come from the source
# tree: the logs must name the installed paths, and a file removed from the
# installed tree must be missed (the error names the installed path).
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
BUILD=$(cd "$BIN/.." && pwd)
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-install-XXXXXX")
SERVER=
cleanup() {
    if [ -n "$SERVER" ]; then kill -TERM "$SERVER" 2>/dev/null || true; wait "$SERVER" 2>/dev/null || true; fi
    rm -rf "$T"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; for f in "$T"/*.log; do [ -f "$f" ] && { echo "--- $f"; tail -n 15 "$f"; }; done; exit 1; }

cmake --install "$BUILD" --prefix "$T/staged" >"$T/install.log" 2>&1 || fail "cmake --install"
for f in bin/blush bin/blushd bin/blush-client share/blush/spectra/hemoglobin_prahl.csv share/blush/face/ict_face.gltf \
         share/blush/emotion_map.csv share/blush/web/index.html share/blush/web/app.js share/blush/web/colour.js \
         share/blush/timelines/demo.csv share/doc/blush/README.md share/doc/blush/docs/FILES.md; do
    [ -e "$T/staged/$f" ] || fail "$f not installed"
done
# Moved after installing: the programs must find their data next to themselves.
mv "$T/staged" "$T/moved"
P=$T/moved
mkdir -p "$T/elsewhere"
cd "$T/elsewhere"
unset BLUSH_DATA_DIR BLUSH_SOURCE_DIR

"$P/bin/blush" synth --out "$T/synth" --size 64 --seed 3 >"$T/synth.log" 2>&1 || fail "installed blush synth"
"$P/bin/blush" render "$T/synth/subject.exr" --set anger=0.8 --size 96x96 --out "$T/frame.png" >"$T/render.log" 2>&1 ||
    fail "installed blush render"
[ -s "$T/frame.png" ] || fail "no rendered frame"
head -c 8 "$T/frame.png" | od -An -tx1 | grep -q "89 50 4e 47" || fail "frame.png is not a PNG"

# A missing installed file is missed, by its installed path: the lookup
# really is <program>/../share/blush, not the source tree.
cp -a "$P" "$T/broken"
rm "$T/broken/share/blush/face/ict_face.gltf"
if "$T/broken/bin/blush" render "$T/synth/subject.exr" --size 32x32 --out "$T/x.png" >"$T/broken.log" 2>&1; then
    fail "render worked without the installed mesh (it used another copy)"
fi
grep -q "$T/broken/share/blush/face/ict_face.gltf" "$T/broken.log" || fail "the error does not name the installed mesh"
# BLUSH_DATA_DIR wins over both.
if BLUSH_DATA_DIR=$T/nowhere "$P/bin/blush" render "$T/synth/subject.exr" --size 32x32 --out "$T/y.png" >"$T/env.log" 2>&1; then
    fail "render worked with BLUSH_DATA_DIR pointing nowhere"
fi
grep -q "$T/nowhere/" "$T/env.log" || fail "BLUSH_DATA_DIR is not used"

# blushd from the installed tree: the viewer page and a frame.
mkdir -p "$T/subjects"
cp "$T/synth/subject.exr" "$T/subjects/face.exr"
"$P/bin/blushd" --subjects "$T/subjects" --listen 127.0.0.1:0 --port-file "$T/port" --http 127.0.0.1:0 \
    --http-port-file "$T/http-port" --threads 1 2>"$T/blushd.log" &
SERVER=$!
for _ in $(seq 1 200); do
    [ -s "$T/port" ] && [ -s "$T/http-port" ] && break
    kill -0 "$SERVER" 2>/dev/null || fail "installed blushd exited"
    sleep 0.05
done
[ -s "$T/http-port" ] || fail "blushd did not write its ports"
grep -q "web client: .* from $P/share/blush/web" "$T/blushd.log" || fail "blushd does not serve the installed web files"
curl -sf "http://127.0.0.1:$(cat "$T/http-port")/" -o "$T/index.html" || fail "GET / failed"
cmp -s "$T/index.html" "$P/share/blush/web/index.html" || fail "/ is not the installed index.html"
curl -sf "http://127.0.0.1:$(cat "$T/http-port")/colour.js" -o "$T/colour.js" || fail "GET /colour.js failed"
cmp -s "$T/colour.js" "$P/share/blush/web/colour.js" || fail "/colour.js differs"
"$P/bin/blush-client" --connect "127.0.0.1:$(cat "$T/port")" watch face/stage --content hemoglobin --count 1 \
    --out "$T/frames" >"$T/watch.log" 2>&1 || fail "installed blush-client watch"
ls "$T/frames"/hemoglobin_*.exr >/dev/null 2>&1 || fail "no frame saved"
"$P/bin/blush-client" --connect "127.0.0.1:$(cat "$T/port")" watch face/stage --content frame --count 1 \
    --out "$T/frames" --append >"$T/watch-frame.log" 2>&1 || fail "no rendered frame from the installed blushd"
kill -TERM "$SERVER"
wait "$SERVER" || fail "blushd did not stop cleanly"
SERVER=
echo "ok: installed to a prefix, moved, run from $T/elsewhere: synth, render, blushd page + frames"
