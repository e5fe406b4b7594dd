#!/usr/bin/env bash
# The demo scripts' own set-up and refusals, without building anything:
#   - `BLUSH_BUILD_DIR=DIR scripts/run-demo.sh` runs the programs of DIR
#     (it used to build in DIR and then run build/bin/blush: rc 127). Run
#     from a copy of run-demo.sh in a tree with no build/ folder, whose
#     build.sh is a stand-in that records the folder it was asked to build
#     in; DIR is this test's build, given as a relative path;
#   - a bad BLUSH_DEMO_MODE gets its own message from both scripts, not
#     "die: command not found".
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$(cd "$1" && pwd)
SRC=$(cd "$2" && pwd)
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-demo-scripts-XXXXXX")
trap 'rm -rf "$T"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

# 1. BLUSH_BUILD_DIR: the demo's first half (synth, info, eval, render) on
# a 32x32 subject; no demo.sh in the copy, so the served half is skipped.
mkdir -p "$T/root/scripts"
cp "$SRC/scripts/run-demo.sh" "$T/root/scripts/"
cat >"$T/root/scripts/build.sh" <<'SH'
#!/usr/bin/env bash
echo "${BLUSH_BUILD_DIR:-default}" >"$(dirname "$0")/../build-dir-asked"
SH
rel=$(realpath --relative-to="$T" "$BIN/..")
(cd "$T" && BLUSH_BUILD_DIR=$rel BLUSH_DEMO_OUT="$T/out" BLUSH_DEMO_SIZE=32 \
    bash root/scripts/run-demo.sh >"$T/run.out" 2>"$T/run.err") ||
    { cat "$T/run.out" "$T/run.err"; fail "run-demo.sh with BLUSH_BUILD_DIR=$rel exited non-zero"; }
[ "$(cat "$T/root/build-dir-asked")" = "$rel" ] || fail "build.sh was not given BLUSH_BUILD_DIR=$rel"
[ ! -e "$T/root/build" ] || fail "a build/ folder appeared"
for f in subjects/demo.exr happiness.png anger_albedo.png alcohol.exr; do
    [ -s "$T/out/$f" ] || { cat "$T/run.out" "$T/run.err"; fail "run-demo.sh did not write $f"; }
done
grep -q "blush demo: $T/out/fear.png" "$T/run.out" || { cat "$T/run.out"; fail "no line for fear.png"; }
echo "ok: BLUSH_BUILD_DIR=$rel: run-demo.sh ran its programs ($(grep -c '^blush demo:' "$T/run.out") outputs)"

# 2. A bad mode: a clear refusal, exit status 1 (demo.sh) or 2 (usage).
rc=0
BLUSH_BIN=$BIN BLUSH_DEMO_OUT="$T/out" BLUSH_DEMO_MODE=bogus bash "$SRC/scripts/demo.sh" >"$T/m.out" 2>"$T/m.err" || rc=$?
[ "$rc" = 1 ] || { cat "$T/m.err"; fail "demo.sh BLUSH_DEMO_MODE=bogus: rc $rc, want 1"; }
grep -qx 'demo: BLUSH_DEMO_MODE=bogus: expected timeline or livelink' "$T/m.err" ||
    { cat "$T/m.err"; fail "demo.sh BLUSH_DEMO_MODE=bogus: unclear message"; }
! grep -q 'command not found' "$T/m.err" || fail "demo.sh: command not found"
rc=0
bash "$SRC/scripts/run-demo.sh" bogus >"$T/r.out" 2>"$T/r.err" || rc=$?
[ "$rc" = 2 ] && grep -q 'usage: run-demo.sh \[timeline|livelink|capture\]' "$T/r.err" ||
    { cat "$T/r.err"; fail "run-demo.sh bogus: rc $rc"; }
echo "ok: a bad mode is refused by name"
