#!/usr/bin/env bash
# Issue 14, items 3, 5, 12 and 13: what `blush` and `blushd` say when a user
# gets something wrong, and what they say when it works. Each check names
# the exact text or exit code a user sees. $1 = build bin dir, $2 = source root.
set -uo pipefail
BIN=$1
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-msg-XXXXXX")
trap 'rm -rf "$T"' EXIT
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

# 3: weights summing over 1 are applied divided by the sum, and eval says so.
expect 0 "applied state: anger=0.5 happiness=0.5, global scale 1 (the weights sum to 2 > 1" \
    "$BIN/blush" eval "$S" --set anger=1 --set happiness=1 --out "$T/h.exr"
expect 0 "applied state: anger=0.3, global scale 1.2" \
    "$BIN/blush" eval "$S" --set anger=0.3 --global-scale 1.2 --out "$T/h.exr"
if "$BIN/blush" eval "$S" --set anger=0.3 --out "$T/h.exr" | grep -q "sum"; then fail "a sum under 1 is reported"; fi

# 5: an output name that does not match its format is refused before any work.
expect 2 "x.png\" must end in .exr" "$BIN/blush" eval "$S" --out "$T/x.png"
expect 2 "x.jpg\" must end in .png" "$BIN/blush" eval "$S" --preview "$T/x.jpg"
expect 2 "a.png\" must end in .exr" "$BIN/blush" eval "$S" --albedo "$T/a.png"
expect 2 "a.exr\" must end in .png" "$BIN/blush" eval "$S" --albedo-preview "$T/a.exr"
[ ! -e "$T/x.png" ] && [ ! -e "$T/x.jpg" ] || fail "a refused output was written"
expect 0 "" "$BIN/blush" eval "$S" --out "$T/UPPER.EXR" --preview "$T/p.PNG"

# 12: a misspelt basis lists the subject's bases.
expect 1 'has no basis "angr" (it has: alcohol, anger, disgust, exercise, fear, happiness, sadness, surprise)' \
    "$BIN/blush" eval "$S" --set angr=1 --out "$T/h.exr"
# 12: a file of another format where an EXR is expected says what it is.
expect 1 "neutral_hemoglobin.png: this is a PNG image, not an OpenEXR file" \
    "$BIN/blush" eval "$T/s/neutral_hemoglobin.png" --out "$T/h.exr"
printf '\xff\xd8\xff\xe0\x00\x10JFIF\x00' > "$T/photo.exr"
expect 1 "photo.exr: this is a JPEG image, not an OpenEXR file" "$BIN/blush" info "$T/photo.exr"
: > "$T/empty.exr"
expect 1 "empty.exr: this is an empty file, not an OpenEXR file" "$BIN/blush" info "$T/empty.exr"
printf 'plain text, no known magic\n' > "$T/text.exr"
expect 1 "text.exr: not a readable OpenEXR file" "$BIN/blush" info "$T/text.exr"
# 12: a twice-given --target is bad usage (2) in build, like a twice-given --set in eval.
expect 2 '--target "anger" is given twice' "$BIN/blush" build --neutral "$T/s/neutral.exr" \
    --target anger="$T/s/targets/anger.exr" --target anger="$T/s/targets/fear.exr" --out "$T/b.exr"
expect 2 'basis "anger" is given twice' "$BIN/blush" eval "$S" --set anger=0.1 --set anger=0.2 --out "$T/h.exr"
# 12: blushd refuses a public --http without tokens before anything listens.
mkdir -p "$T/subj" && cp "$S" "$T/subj/t.exr"
out=$("$BIN/blushd" --subjects "$T/subj" --listen 127.0.0.1:0 --http 0.0.0.0:0 2>&1); rc=$?
[ "$rc" -eq 2 ] || fail "blushd --http 0.0.0.0:0 without tokens exited $rc: $out"
grep -qF -- "--http 0.0.0.0:0: without --tokens the server listens on loopback only" <<<"$out" || fail "no reason: $out"
if grep -q listening <<<"$out"; then fail "blushd logged listening before refusing: $out"; fi

# 13: progress on stderr when asked (BLUSH_PROGRESS=always stands in for a
# terminal without a one-second wait), a final line, none with --quiet,
# none when stderr is not a terminal.
err=$(BLUSH_PROGRESS=always "$BIN/blush" bench eval --size 64 --runs 3 2>&1 >/dev/null)
grep -qF "blush: bench eval done (" <<<"$err" || fail "bench eval: no final progress line: $err"
grep -qF "%" <<<"$err" || fail "bench eval: no percentage: $err"
err=$(BLUSH_PROGRESS=always "$BIN/blush" bench eval --size 64 --runs 3 --quiet 2>&1 >/dev/null)
[ -z "$err" ] || fail "bench eval --quiet printed: $err"
err=$("$BIN/blush" bench eval --size 64 --runs 3 2>&1 >/dev/null)
[ -z "$err" ] || fail "bench eval printed progress to a non-terminal: $err"
err=$(BLUSH_PROGRESS=always "$BIN/blush" build --neutral "$T/s/neutral.exr" --target anger="$T/s/targets/anger.exr" \
      --out "$T/b.exr" 2>&1 >/dev/null)
grep -qF "blush: build done (" <<<"$err" || fail "build: no final progress line: $err"
err=$(BLUSH_PROGRESS=always "$BIN/blush" transfer "$S" --neutral "$T/s/neutral.exr" --out "$T/tr.exr" --quiet 2>&1 >/dev/null)
[ -z "$err" ] || fail "transfer --quiet printed: $err"
err=$(BLUSH_PROGRESS=always "$BIN/blush" eval "$S" --out "$T/h.exr" 2>&1 >/dev/null)
grep -qF "blush: eval done (" <<<"$err" || fail "eval: no final progress line: $err"
# 13: the progress covers the whole job, also its long parts (an albedo's
# lookup and EXR compression, unmix's per-pixel fit and writing): the
# percentages never fall, rise by at most 20 at a time, reach 100 and are
# followed by the final line.
progress_covers() { # NAME STDERR
    local pcts
    pcts=$(tr '\r' '\n' <<<"$2" | sed -n "s/^blush: $1 *\([0-9]*\)% (.*/\1/p")
    [ -n "$pcts" ] || fail "$1: no percentages: $2"
    awk -v what="$1" 'NR == 1 { if ($1 > 20) { print "FAIL: " what " starts at " $1 "%"; bad = 1 } }
        NR > 1 { if ($1 < prev) { print "FAIL: " what " went back from " prev "% to " $1 "%"; bad = 1 }
                 if ($1 - prev > 20) { print "FAIL: " what " jumped from " prev "% to " $1 "%"; bad = 1 } }
        { prev = $1 } END { if (prev != 100) { print "FAIL: " what " ended at " prev "%"; bad = 1 } exit bad }' <<<"$pcts" ||
        exit 1
    tr '\r' '\n' <<<"$2" | tail -2 | grep -q "^blush: $1 done (" || fail "$1: no final line after 100 %: $2"
}
err=$(BLUSH_PROGRESS=always "$BIN/blush" eval "$S" --size 256x256 --out "$T/h.exr" --albedo "$T/a.exr" \
      --albedo-preview "$T/a.png" 2>&1 >/dev/null) || fail "eval --albedo: $err"
progress_covers eval "$err"
err=$(BLUSH_PROGRESS=always "$BIN/blush" unmix "$T/a.exr" --out "$T/u.exr" --residual 2>&1 >/dev/null) ||
    fail "unmix: $err"
progress_covers unmix "$err"
err=$(BLUSH_PROGRESS=always "$BIN/blush" unmix "$T/a.png" --out "$T/u.exr" 2>&1 >/dev/null) || fail "unmix png: $err"
progress_covers unmix "$err"
err=$("$BIN/blush" unmix "$T/a.exr" --out "$T/u.exr" 2>&1 >/dev/null)
[ -z "$err" ] || fail "unmix printed progress to a non-terminal: $err"
echo "ok: messages, extensions, exit codes, progress"
