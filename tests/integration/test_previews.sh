#!/usr/bin/env bash
# Hemoglobin previews of the offline tool use the one colour mapping
# (issue 14 item 14, docs/MODEL.md section 7): blush synth's hemoglobin
# PNGs and eval --preview are RGB with a colour bar (wider than the map),
# melanin stays grey at the map's size, --preview-range changes the picture
# and is checked, render's UV hemoglobin PNG is RGB with the bar too.
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-previews-XXXXXX")
trap 'rm -rf "$T"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
# PNG header: width and colour type (0 grey, 2 RGB).
ihdr() { od -An -tu1 -j16 -N10 "$1" | awk '{ print ($1 * 16777216 + $2 * 65536 + $3 * 256 + $4), $10 }'; }

"$BIN/blush" synth --out "$T/s" --size 64 --seed 4 >"$T/synth.log" 2>&1 || fail "synth"
read -r w ct <<<"$(ihdr "$T/s/neutral_hemoglobin.png")"
[ "$ct" = 2 ] && [ "$w" -gt 64 ] || fail "synth hemoglobin preview: width $w, colour type $ct (want RGB with a bar)"
read -r w ct <<<"$(ihdr "$T/s/targets/anger.png")"
[ "$ct" = 2 ] && [ "$w" -gt 64 ] || fail "synth target preview: width $w, colour type $ct"
read -r w ct <<<"$(ihdr "$T/s/neutral_melanin.png")"
[ "$ct" = 0 ] && [ "$w" = 64 ] || fail "melanin preview: width $w, colour type $ct (want grey, 64)"

S=$T/s/subject.exr
"$BIN/blush" eval "$S" --set anger=1 --preview "$T/a.png" >/dev/null || fail "eval --preview"
"$BIN/blush" eval "$S" --set anger=1 --preview "$T/b.png" --preview-range 0:0.1 >/dev/null || fail "eval --preview-range"
read -r w ct <<<"$(ihdr "$T/a.png")"
[ "$ct" = 2 ] && [ "$w" -gt 64 ] || fail "eval preview: width $w, colour type $ct"
cmp -s "$T/a.png" "$T/b.png" && fail "--preview-range 0:0.1 gave the same picture as the default 0:0.08"
for bad in 0.3:0.1 0.1 a:b 0:inf; do
    set +e
    out=$("$BIN/blush" eval "$S" --preview "$T/c.png" --preview-range "$bad" 2>&1)
    rc=$?
    set -e
    [ "$rc" = 2 ] || fail "--preview-range $bad: exit $rc, want 2"
    grep -q -- "--preview-range \"$bad\" is not LO:HI" <<<"$out" || fail "--preview-range $bad: message: $out"
done
[ ! -e "$T/c.png" ] || fail "a refused range wrote a file"

"$BIN/blush" render "$S" --uv hemoglobin --set anger=1 --out "$T/uv.png" >"$T/render.log" 2>&1 || fail "render --uv hemoglobin"
read -r w ct <<<"$(ihdr "$T/uv.png")"
[ "$ct" = 2 ] && [ "$w" -gt 64 ] || fail "render UV preview: width $w, colour type $ct"
echo "ok: synth, eval and render hemoglobin previews in the one colour mapping with a bar; --preview-range checked"
