#!/usr/bin/env bash
# deploy/scripts/check-image.sh on a machine without podman, buildah and
# debootstrap installs all three. Its podman wrapper is a shell function, so
# a tool check by `command -v` found the function and never installed
# podman, and the check failed later at "podman: command not found". The
# script runs here with a PATH holding only the few programs it needs up to
# that step, `id` answering root and an `apt-get` stand-in that records what
# it was asked to install and fails (nothing is installed, nothing built).
# $1 = build bin dir, $2 = source root.
set -euo pipefail
SRC=$(cd "$2" && pwd)
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-check-image-XXXXXX")
trap 'rm -rf "$T"' EXIT
fail() { echo "FAIL: $*"; exit 1; }

mkdir -p "$T/bin"
for p in bash env dirname mktemp mkdir date rm tail cat; do
    ln -s "$(type -P "$p")" "$T/bin/$p"
done
printf '#!%s\necho 0\n' "$(type -P bash)" >"$T/bin/id"
printf '#!%s\necho "$*" >>"%s/apt-args"\necho "E: stand-in apt-get" >&2\nexit 100\n' "$(type -P bash)" "$T" >"$T/bin/apt-get"
chmod +x "$T/bin/id" "$T/bin/apt-get"
for t in podman buildah debootstrap; do
    [ ! -e "$T/bin/$t" ] || fail "$t in the test PATH"
done

rc=0
env -i PATH="$T/bin" BLUSH_CHECK_DIR="$T/work" "$T/bin/bash" "$SRC/deploy/scripts/check-image.sh" \
    >"$T/out" 2>"$T/err" || rc=$?
[ "$rc" = 1 ] || { cat "$T/out" "$T/err"; fail "check-image.sh exited $rc, want 1 (the stand-in apt-get fails)"; }
grep -q 'installing podman buildah debootstrap (Debian packages)' "$T/out" ||
    { cat "$T/out" "$T/err"; fail "check-image.sh did not see podman missing"; }
grep -q 'install .*podman buildah debootstrap' "$T/apt-args" || { cat "$T/apt-args"; fail "apt-get was not asked for podman"; }
grep -q 'FAILED: apt-get install podman buildah debootstrap' "$T/err" || { cat "$T/err"; fail "no FAILED line naming the step"; }
! grep -q 'command not found' "$T/err" || { cat "$T/err"; fail "a command was not found"; }
echo "ok: with no podman, buildah or debootstrap on PATH, check-image.sh asks apt-get for all three"
