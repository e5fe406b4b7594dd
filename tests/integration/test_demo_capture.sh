#!/usr/bin/env bash
# scripts/run-demo.sh capture, the demo's third mode, in a tree laid out as
# a fresh clone holds it (the scripts and data/, no build/ and no out/):
# the portrait becomes a subject on the demo's expressions, blushd serves
# it, the timeline drives it, and the viewer link names it. build.sh is a
# stand-in (this test's build is the one run); the subject is 64² so the
# whole run stays short.
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$(cd "$1" && pwd)
SRC=$(cd "$2" && pwd)
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-demo-capture-XXXXXX")
trap 'rm -rf "$T"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

mkdir -p "$T/root/scripts" "$T/root/data"
cp "$SRC/scripts/run-demo.sh" "$SRC/scripts/demo.sh" "$T/root/scripts/"
cp -r "$SRC/data/timelines" "$SRC/data/portraits" "$T/root/data/"
cat >"$T/root/scripts/build.sh" <<'SH'
#!/usr/bin/env bash
true
SH
rel=$(realpath --relative-to="$T" "$BIN/..")
(cd "$T" && BLUSH_BUILD_DIR=$rel BLUSH_DEMO_OUT="$T/out" BLUSH_DEMO_SIZE=64 \
    timeout 240 bash root/scripts/run-demo.sh capture >"$T/run.out" 2>"$T/run.err") ||
    { tail -30 "$T/run.out" "$T/run.err"; fail "run-demo.sh capture exited non-zero"; }
for f in actor_neutral.exr actor_capture.png subjects/actor.exr subjects/demo.exr; do
    [ -s "$T/out/$f" ] || { tail -30 "$T/run.out" "$T/run.err"; fail "run-demo.sh capture did not write $f"; }
done
# The portrait's map went into the demo's expressions: the actor has the
# demo's eight bases and its own neutral (not the demo's).
"$BIN/blush" info "$T/out/subjects/actor.exr" >"$T/info.txt"
grep -q 'bases       8' "$T/info.txt" || { cat "$T/info.txt"; fail "actor.exr does not carry the demo's 8 bases"; }
cmp -s "$T/out/subjects/actor.exr" "$T/out/subjects/demo.exr" && fail "actor.exr is the demo subject itself"
url=$(cat "$T/out/viewer-url" 2>/dev/null || true)
case "$url" in
    http://127.0.0.1:*/\?subject=actor\&instance=demo\#token=*) ;;
    *) tail -30 "$T/run.out"; fail "viewer link \"$url\" does not open actor/demo" ;;
esac
grep -q "^viewer: $url" "$T/run.out" || fail "the viewer link was not printed"
echo "ok: run-demo.sh capture served actor/demo ($(grep -c '^blush demo:' "$T/run.out") outputs), viewer $url"
