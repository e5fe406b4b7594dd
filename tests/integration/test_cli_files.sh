#!/usr/bin/env bash
# What `blush` says about the files it is given and writes:
#   - every command that writes a file refuses an output name of another
#     format before any work (transfer, build, unmix and lut wrote OpenEXR
#     under a .png name with exit 0; eval and render refused already);
#   - eval --help shows --out as optional (any one output is enough);
#   - info on a map file says it is a map file, with its channels, not a
#     subject ("no part named neutral" before);
#   - a subject is called by the name blushd lists and blush-client uses,
#     its file name, in info and in errors; the name stored in the file is
#     shown beside it where it differs.
# $1 = build bin dir, $2 = source root.
set -uo pipefail
BIN=$1
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-files-XXXXXX")
SERVER=
trap '[ -n "$SERVER" ] && kill "$SERVER" 2>/dev/null; rm -rf "$T"' EXIT
fail() { echo "FAIL: $*"; exit 1; }
# expect CODE TEXT CMD...: the command exits CODE and its stdout+stderr contain TEXT.
expect() {
    local code=$1 text=$2; shift 2
    local out rc
    out=$("$@" 2>&1); rc=$?
    [ "$rc" -eq "$code" ] || fail "$* exited $rc, not $code: $out"
    [ -z "$text" ] || grep -qF -- "$text" <<<"$out" || fail "$* did not say \"$text\": $out"
}

"$BIN/blush" synth --out "$T/s" --size 32 --seed 3 >/dev/null 2>&1 || fail "synth"
S=$T/s/subject.exr
stored=$("$BIN/blush" info "$S" --json | sed -n 's/.*"stored_name":"\([^"]*\)".*/\1/p')
[ -n "$stored" ] && [ "$stored" != subject ] || fail "synth's subject has no stored name of its own: \"$stored\""

# Output names: refused with exit 2, nothing written.
expect 2 'blush transfer: --out "'"$T"'/t.png" must end in .exr' \
    "$BIN/blush" transfer "$S" --neutral "$T/s/neutral.exr" --out "$T/t.png"
expect 2 'blush build: --out "'"$T"'/b.png" must end in .exr' \
    "$BIN/blush" build --neutral "$T/s/neutral.exr" --target anger="$T/s/targets/anger.exr" --out "$T/b.png"
expect 2 'blush unmix: --out "'"$T"'/u.png" must end in .exr' \
    "$BIN/blush" unmix "$T/s/neutral_hemoglobin.png" --out "$T/u.png"
expect 2 'blush lut: --out "'"$T"'/l.png" must end in .exr' "$BIN/blush" lut --size 8 --out "$T/l.png"
expect 2 'blush lut: --png "'"$T"'/l2.exr" must end in .png' "$BIN/blush" lut --size 8 --out "$T/l.exr" --png "$T/l2.exr"
expect 2 'blush eval: --out "'"$T"'/e.png" must end in .exr' "$BIN/blush" eval "$S" --out "$T/e.png"
for f in t.png b.png u.png l.png l.exr l2.exr e.png; do [ ! -e "$T/$f" ] || fail "refused output $f was written"; done
# The right names still work, in any case of the extension.
expect 0 "" "$BIN/blush" transfer "$S" --neutral "$T/s/neutral.exr" --out "$T/T.EXR" --quiet
expect 0 "" "$BIN/blush" lut --size 8 --out "$T/l.exr" --png "$T/l.png" --no-cache
echo "ok: output names of another format refused (transfer, build, unmix, lut, eval)"

# eval --help: --out in brackets, like the other outputs; one of them is enough.
help=$("$BIN/blush" eval --help)
grep -qF -- "[--out H.exr]" <<<"$help" || fail "eval --help shows --out as required: $(head -1 <<<"$help")"
expect 0 "" "$BIN/blush" eval "$S" --set anger=1 --albedo "$T/a.exr"
[ -s "$T/a.exr" ] && [ ! -e "$T/h.exr" ] || fail "eval --albedo alone"
expect 2 "nothing to write: give --out, --albedo, --preview or --albedo-preview" "$BIN/blush" eval "$S"
echo "ok: eval --help shows --out as optional"

# info on map files: named as map files, with size and channels.
"$BIN/blush" eval "$S" --set anger=1 --out "$T/h.exr" >/dev/null || fail "eval --out"
expect 1 "$T/h.exr: this is a map file (32x32, channels hemoglobin), not a subject" "$BIN/blush" info "$T/h.exr"
expect 1 "$T/a.exr: this is a map file (32x32, channels B, G, R), not a subject" "$BIN/blush" info "$T/a.exr"
expect 1 "this is a map file (32x32, channels hemoglobin, melanin), not a subject" "$BIN/blush" info "$T/s/neutral.exr"
expect 1 "this is a map file (32x32, channels hemoglobin), not a subject" "$BIN/blush" eval "$T/h.exr" --out "$T/h2.exr"
echo "ok: info on a map file names it and its channels"

# Names: the file name, as blushd lists it; the stored name beside it.
mkdir -p "$T/subj"
cp "$S" "$T/subj/hero.exr"
expect 0 "$T/subj/hero.exr: subject \"hero\" (stored in the file as \"$stored\")" "$BIN/blush" info "$T/subj/hero.exr"
expect 0 '"subject":"hero","stored_name":"'"$stored"'"' "$BIN/blush" info "$T/subj/hero.exr" --json
expect 1 'subject "hero" has no basis "angr"' "$BIN/blush" eval "$T/subj/hero.exr" --set angr=1 --out "$T/h.exr"
# A file whose name and stored name agree shows one name.
"$BIN/blush" transfer "$S" --neutral "$T/s/neutral.exr" --out "$T/subj/villain.exr" >/dev/null || fail "transfer"
out=$("$BIN/blush" info "$T/subj/villain.exr") || fail "info villain: $out"
[ "$(head -1 <<<"$out")" = "$T/subj/villain.exr: subject \"villain\"" ] || fail "info villain: $(head -1 <<<"$out")"
# build and transfer say the same of what they write.
expect 0 "$T/subj/bar.exr: subject \"bar\" (stored in the file as \"foo\"), 32x32, 1 bases" "$BIN/blush" build \
    --neutral "$T/s/neutral.exr" --target anger="$T/s/targets/anger.exr" --name foo --out "$T/subj/bar.exr" --quiet
expect 0 "$T/subj/baz.exr: subject \"baz\" from \"bar\"" \
    "$BIN/blush" transfer "$T/subj/bar.exr" --neutral "$T/s/neutral.exr" --out "$T/subj/baz.exr" --quiet
rm "$T/subj/bar.exr" "$T/subj/baz.exr"
# What blushd lists for the same folder.
"$BIN/blushd" --subjects "$T/subj" --listen 127.0.0.1:0 --port-file "$T/port" 2>"$T/blushd.log" &
SERVER=$!
for _ in $(seq 1 100); do [ -s "$T/port" ] && break; sleep 0.1; done
[ -s "$T/port" ] || { cat "$T/blushd.log"; fail "blushd did not start"; }
listed=$("$BIN/blush-client" --connect "127.0.0.1:$(cat "$T/port")" subjects --timeout 5 | awk '{print $1}' | sort | tr '\n' ' ')
[ "$listed" = "hero villain " ] || fail "blushd lists \"$listed\", info says hero and villain"
echo "ok: info and errors use the name blushd lists ($listed), stored name \"$stored\" beside it"
