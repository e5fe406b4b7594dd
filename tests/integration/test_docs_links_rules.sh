#!/usr/bin/env bash
# The docs link check (test_docs_links.sh) gives the same answer whatever a
# run has left in the working tree, and still catches what it should. It is
# run on a copy of the source tree (symbolic links to the files, no build
# or out/ folder):
#   1. as a fresh clone: passes;
#   2. with what the demo and a user's `watch --out out` leave under out/
#      (out/demo/..., out/hemoglobin_000034.png): passes the same way (the
#      README's order, the demo before the tests, used to fail here);
#   3. with a planted page holding one of each fault: a tracker reference,
#      a notes folder, a workplace path, a Markdown link into out/, a path
#      under out/demo/ that the demo does not write, a missing repository
#      path: fails, naming each one;
#   4. with a planted page citing what the demo does write (out/demo/frames/,
#      out/demo/viewer-url, out/demo/subjects/demo.exr): passes.
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$(cd "$2" && pwd)
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-links-rules-XXXXXX")
trap 'rm -rf "$T"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

mkdir "$T/src"
for e in "$SRC"/* "$SRC"/.gitignore; do
    case "$(basename "$e")" in build | build-* | out) continue ;; esac
    cp -rs "$e" "$T/src/"
done
# The help texts are collected once (the build is the same each time).
check() { BLUSH_DOCS_HELP_DIR=$T/help bash "$SRC/tests/integration/test_docs_links.sh" "$BIN" "$T/src" >"$T/out.txt" 2>&1; }

check || { cat "$T/out.txt"; fail "1: the check fails on a fresh copy of the tree"; }
echo "ok 1: fresh tree: $(tail -1 "$T/out.txt")"

mkdir -p "$T/src/out/demo/frames" "$T/src/out/demo/subjects"
: >"$T/src/out/demo/frames/hemoglobin_000000.png"
: >"$T/src/out/demo/viewer-url"
: >"$T/src/out/hemoglobin_000001.png"
check || { cat "$T/out.txt"; fail "2: what a run leaves under out/ changes the check's answer"; }
echo "ok 2: with run leftovers under out/: $(tail -1 "$T/out.txt")"

cat >"$T/src/docs/ZZ_PLANTED.md" <<'MD'
# Planted

As issue 16 found, the stream was slow; the closing note has the numbers.
The history is in notes/issue-15-server.md and in /work/notes/x.md.
A picture: ![frame](../out/demo/frames/hemoglobin_000000.png).
The demo writes out/demo/no-such-output.txt and reads scripts/no-such-script.sh.
MD
if check; then cat "$T/out.txt"; fail "3: the planted faults passed"; fi
for want in 'a tracker reference ("issue 16")' 'a tracker reference ("closing note")' \
    'cites a notes folder that is not in the repository: notes/issue-15-server.md' \
    'a workplace path outside the repository' \
    'link target ../out/demo/frames/hemoglobin_000000.png is in a folder a run makes' \
    'path out/demo/no-such-output.txt is not one the demo writes' \
    'path scripts/no-such-script.sh does not exist'; do
    grep -F "docs/ZZ_PLANTED.md" "$T/out.txt" | grep -qF -- "$want" || { cat "$T/out.txt"; fail "3: not reported: $want"; }
done
others=$(grep '^FAIL:' "$T/out.txt" | grep -vc 'docs/ZZ_PLANTED.md' || true)
[ "$others" = 0 ] || { cat "$T/out.txt"; fail "3: $others failures outside the planted page"; }
echo "ok 3: each planted fault named ($(grep -c '^FAIL:' "$T/out.txt") lines)"

cat >"$T/src/docs/ZZ_PLANTED.md" <<'MD'
# Planted

The demo's frames are in out/demo/frames/ (out/demo/frames/index.csv lists
them), its viewer address in
out/demo/viewer-url and its subject in out/demo/subjects/demo.exr; a
`watch --out out` of your own writes out/hemoglobin_000034.png.
MD
check || { cat "$T/out.txt"; fail "4: what the demo writes was refused"; }
echo "ok 4: paths the demo writes pass"
