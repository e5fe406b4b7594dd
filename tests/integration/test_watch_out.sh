#!/usr/bin/env bash
# blush-client watch --out (issue 14 items 7, 15 and 12's "p50 nan"):
# files named by state seq across contents, index.csv rows that match the
# files and carry the applied state, hemoglobin PNGs in the one colour
# mapping with a colour bar; a slow disk (BLUSH_WATCH_DISK_DELAY_MS) makes
# frames go unsaved and counted while every frame is still received; a
# watch that gets no frame says so instead of printing NaN percentiles.
# $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-watchout-XXXXXX")
SERVER=
cleanup() {
    if [ -n "$SERVER" ]; then kill -TERM "$SERVER" 2>/dev/null || true; wait "$SERVER" 2>/dev/null || true; fi
    rm -rf "$T"
}
trap cleanup EXIT
fail() { echo "FAIL: $*"; for f in "$T"/*.log; do [ -f "$f" ] && { echo "--- $f"; tail -n 8 "$f"; }; done; exit 1; }

# No frames: a summary without NaN.
timeout 20 "$BIN/blush-client" --connect 127.0.0.1:1 watch t/x --content hemoglobin --duration 0.5 >"$T/none.log" 2>&1 ||
    fail "watch with no server did not exit 0"
grep -q "0 frames in .*no frames, so no latency" "$T/none.log" || fail "no 'no frames' summary"
if grep -qi "nan" "$T/none.log"; then fail "NaN in the summary"; fi

"$BIN/blush" synth --out "$T/synth" --size 64 --seed 2 >"$T/synth.log" 2>&1 || fail "synth"
mkdir -p "$T/subjects"
cp "$T/synth/subject.exr" "$T/subjects/face.exr"
"$BIN/blushd" --subjects "$T/subjects" --listen 127.0.0.1:0 --port-file "$T/port" --threads 1 2>"$T/blushd.log" &
SERVER=$!
for _ in $(seq 1 200); do [ -s "$T/port" ] && break; sleep 0.05; done
[ -s "$T/port" ] || fail "blushd did not start"
C=(--connect "127.0.0.1:$(cat "$T/port")")
printf 't,anger,global_scale\n0,0,1\n1,1,1.27\n2,0.5,1\n' >"$T/tl.csv"

# Two contents into one folder: one row per frame, names by seq.
"$BIN/blush-client" "${C[@]}" watch face/a --content hemoglobin,albedo --encoding f32 --save both --out "$T/a" \
    --idle-exit 1.5 >"$T/a.log" 2>&1 &
W=$!
sleep 0.5
"$BIN/blush-client" "${C[@]}" play "$T/tl.csv" face/a --rate 30 --quiet || fail "play"
wait "$W" || fail "watch --out exited non-zero"
head -n 1 "$T/a/index.csv" | grep -qx "seq,content,state,t_state_ns,t_ready_ns,t_recv_ns,files" || fail "index header"
rows=$(($(wc -l <"$T/a/index.csv") - 1))
[ "$rows" -ge 20 ] || fail "only $rows index rows"
# Every saved frame is one index row (two files); on a loaded machine the
# writer may fall behind and drop some, which the summary must count.
grep -qE "saved $rows frames \($((rows * 2)) files\) in $T/a, index $T/a/index.csv; [0-9]+ not saved" "$T/a.log" ||
    fail "summary does not match the index ($rows rows)"
# Every row's files exist and are named <content>_<seq>; both contents of
# a seq share the number.
tail -n +2 "$T/a/index.csv" | while IFS= read -r line; do
    seq=${line%%,*}
    rest=${line#*,}
    content=${rest%%,*}
    files=${line##*,}
    files=${files//\"/}
    for f in ${files//;/ }; do
        [ -s "$f" ] || { echo "FAIL: $f listed but missing"; exit 1; }
        case "$(basename "$f")" in "${content}_$(printf %06d "$seq")".exr | "${content}_$(printf %06d "$seq")".png) ;;
            *) echo "FAIL: $f is not named by seq $seq"; exit 1 ;; esac
    done
done || exit 1
nh=$(grep -c ",hemoglobin," "$T/a/index.csv")
both=$(tail -n +2 "$T/a/index.csv" | cut -d, -f1,2 | sort -u | cut -d, -f1 | uniq -d | wc -l)
[ "$both" -ge $((nh - 2)) ] || fail "only $both of $nh seqs have both contents"
# The state column: the applied weights of that seq. The first frames
# show the neutral state; near t = 1 s the timeline is at anger ~1, scale
# ~1.27.
grep -q '^0,hemoglobin,"g=1",' "$T/a/index.csv" || fail "seq 0 is not the neutral state"
grep -q '^0,albedo,"g=1",' "$T/a/index.csv" || fail "seq 0 (albedo) is not the neutral state"
grep -Eq '"anger=(0\.9[0-9]*|1) g=1\.2[4-7][0-9]*"' "$T/a/index.csv" || fail "no row with the state anger ~1 g ~1.27"
# Hemoglobin PNG: RGB (colour type 2) and wider than the map (colour bar).
png=$(ls "$T"/a/hemoglobin_*.png | head -n 1)
ihdr=$(od -An -tu1 -j16 -N10 "$png" | tr -s ' ')
read -r w0 w1 w2 w3 h0 h1 h2 h3 depth ctype <<<"$ihdr"
width=$(((w0 << 24) | (w1 << 16) | (w2 << 8) | w3))
[ "$ctype" = 2 ] || fail "hemoglobin preview is colour type $ctype, not RGB"
[ "$width" -gt 64 ] || fail "hemoglobin preview has no colour bar (width $width)"

# A slow disk: each write waits 100 ms, states come at 60 Hz for 3 s. The
# stream is received whole; what the queue cannot hold is not saved, and
# says so.
printf 't,anger\n0,0\n3,1\n' >"$T/slow.csv"
BLUSH_WATCH_DISK_DELAY_MS=100 "$BIN/blush-client" "${C[@]}" watch face/b --content hemoglobin --encoding f32 \
    --out "$T/b" --idle-exit 1.5 >"$T/b.log" 2>&1 &
W=$!
sleep 0.5
"$BIN/blush-client" "${C[@]}" play "$T/slow.csv" face/b --rate 60 --quiet || fail "play (slow)"
wait "$W" || fail "slow watch exited non-zero"
received=$(grep -c "^frame " "$T/b.log")
unsaved=$(grep -c "(not saved: the disk is behind)" "$T/b.log" || true)
line=$(grep "saved .* frames" "$T/b.log")
saved=$(sed -E 's/.*saved ([0-9]+) frames.*/\1/' <<<"$line")
dropped=$(sed -E 's/.*; ([0-9]+) not saved.*/\1/' <<<"$line")
rows=$(($(wc -l <"$T/b/index.csv") - 1))
echo "slow disk (100 ms a frame): $received frames received, $saved saved, $dropped not saved; $line"
[ "$dropped" -gt 0 ] || fail "nothing was dropped with a 100 ms disk"
[ "$dropped" = "$unsaved" ] || fail "summary says $dropped not saved, the frame lines $unsaved"
[ $((saved + dropped)) = "$received" ] || fail "saved $saved + dropped $dropped != received $received"
[ "$rows" = "$saved" ] || fail "index has $rows rows, $saved saved"
[ "$received" -gt $((saved + 10)) ] || fail "the stream was held back to the disk's pace ($received received, $saved saved)"
kill -TERM "$SERVER"
wait "$SERVER" || fail "blushd did not stop cleanly"
SERVER=
echo "ok: watch --out names by seq, index.csv, colour previews, slow disk drops counted, no NaN"
