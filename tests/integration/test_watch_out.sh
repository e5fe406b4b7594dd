#!/usr/bin/env bash
# blush-client watch --out: frames numbered in the folder (contents of one
# state share the number), index.csv rows that match the files and carry
# the applied state (also below the state rate), a used folder refused
# without --append/--overwrite, two watchers into one folder, two `set`
# runs with the same seq, hemoglobin PNGs in the one colour mapping with a
# colour bar; a slow disk (BLUSH_WATCH_DISK_DELAY_MS) makes frames go
# unsaved and counted while every frame is still received, and --keep-all
# saves them all; a watch that gets no frame says so instead of printing
# NaN percentiles.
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

# Two contents into one folder: one row per frame, numbered in the
# folder; both contents of one state share the number.
"$BIN/blush-client" "${C[@]}" watch face/a --content hemoglobin,albedo --encoding f32 --save both --out "$T/a" \
    --idle-exit 1 >"$T/a.log" 2>&1 &
W=$!
sleep 0.5
"$BIN/blush-client" "${C[@]}" play "$T/tl.csv" face/a --rate 30 --quiet || fail "play"
wait "$W" || fail "watch --out exited non-zero"
HEADER="frame,watcher,seq,content,state,t_state_ns,t_ready_ns,t_recv_ns,timecode_ns,files"
head -n 1 "$T/a/index.csv" | grep -qx "$HEADER" || fail "index header"
rows=$(($(wc -l <"$T/a/index.csv") - 1))
[ "$rows" -ge 20 ] || fail "only $rows index rows"
# Every saved frame is one index row (two files); on a loaded machine the
# writer may fall behind and drop some, which the summary must count.
grep -qE "saved $rows frames \($((rows * 2)) files, numbers [0-9]+\.\.[0-9]+\) in $T/a, index $T/a/index.csv; [0-9]+ not saved" "$T/a.log" ||
    fail "summary does not match the index ($rows rows)"
# Every row's files exist and are named <content>_<frame number>.
check_rows() { # folder
    tail -n +2 "$1/index.csv" | while IFS= read -r line; do
        num=${line%%,*}
        rest=${line#*,}
        rest=${rest#*,}
        rest=${rest#*,}
        content=${rest%%,*}
        files=${line##*,}
        files=${files//\"/}
        for f in ${files//;/ }; do
            [ -s "$f" ] || { echo "FAIL: $f listed but missing"; exit 1; }
            case "$(basename "$f")" in "${content}_$(printf %06d "$num")".exr | "${content}_$(printf %06d "$num")".png) ;;
                *) echo "FAIL: $f is not named by its frame number $num"; exit 1 ;; esac
        done
    done
}
check_rows "$T/a" || exit 1
nh=$(grep -c ",hemoglobin," "$T/a/index.csv")
both=$(tail -n +2 "$T/a/index.csv" | cut -d, -f1,4 | sort -u | cut -d, -f1 | uniq -d | wc -l)
[ "$both" -ge $((nh - 2)) ] || fail "only $both of $nh frame numbers have both contents"
# The state column: the applied weights of that seq. The first frames
# show the neutral state; near t = 1 s the timeline is at anger ~1, scale
# ~1.27. No row is left without a state.
grep -qE '^1,[0-9]+/1,0,hemoglobin,"g=1",' "$T/a/index.csv" || fail "frame 1 is not seq 0, the neutral state"
grep -qE '^1,[0-9]+/1,0,albedo,"g=1",' "$T/a/index.csv" || fail "frame 1 (albedo) is not seq 0, the neutral state"
grep -Eq '"anger=(0\.9[0-9]*|1) g=1\.2[4-7][0-9]*"' "$T/a/index.csv" || fail "no row with the state anger ~1 g ~1.27"
if grep -q ',"",' "$T/a/index.csv"; then fail "a row without a state"; fi
# Hemoglobin PNG: RGB (colour type 2) and wider than the map (colour bar).
png=$(ls "$T"/a/hemoglobin_*.png | head -n 1)
ihdr=$(od -An -tu1 -j16 -N10 "$png" | tr -s ' ')
read -r w0 w1 w2 w3 h0 h1 h2 h3 depth ctype <<<"$ihdr"
width=$(((w0 << 24) | (w1 << 16) | (w2 << 8) | w3))
[ "$ctype" = 2 ] || fail "hemoglobin preview is colour type $ctype, not RGB"
[ "$width" -gt 64 ] || fail "hemoglobin preview has no colour bar (width $width)"

# --fps below the state rate (10 fps, states at 30 Hz): the frames' seqs
# are states the frame stream never showed as such, yet every row names
# its applied state (the index's own state stream runs at the server's
# rate).
"$BIN/blush-client" "${C[@]}" watch face/f --content hemoglobin --fps 10 --out "$T/f" --idle-exit 1 --quiet \
    >"$T/f.log" 2>&1 &
W=$!
sleep 0.5
"$BIN/blush-client" "${C[@]}" play "$T/tl.csv" face/f --rate 30 --quiet || fail "play (fps 10)"
wait "$W" || fail "watch --fps 10 exited non-zero"
frows=$(($(wc -l <"$T/f/index.csv") - 1))
[ "$frows" -ge 8 ] || fail "--fps 10: only $frows rows"
nstates=$(tail -n +2 "$T/f/index.csv" | grep -cE ',hemoglobin,"([a-z_]+=[0-9.e+-]+ )*g=[0-9.e+-]+",' || true)
[ "$nstates" = "$frows" ] || fail "--fps 10: $nstates of $frows rows name their state: $(grep -v ',"[a-z]' "$T/f/index.csv" | head -n 3)"
grep -q "0 rows with state unknown" "$T/f.log" || fail "--fps 10: $(tail -n 1 "$T/f.log")"
grep -qE "skipped: [1-9][0-9]* states by latest-wins" "$T/f.log" || fail "--fps 10 skipped no state: $(cat "$T/f.log")"

# A second run into the same folder is refused and changes nothing;
# --append goes on numbering; --overwrite starts again.
before=$(md5sum <"$T/f/index.csv")
rc=0; "$BIN/blush-client" "${C[@]}" watch face/f --content hemoglobin --out "$T/f" --count 1 >"$T/f2.log" 2>&1 || rc=$?
[ "$rc" = 2 ] || fail "a run into a used folder exited $rc: $(cat "$T/f2.log")"
grep -qF -- "--out $T/f is not empty" "$T/f2.log" && grep -qF -- "--append" "$T/f2.log" || fail "refusal: $(cat "$T/f2.log")"
[ "$(md5sum <"$T/f/index.csv")" = "$before" ] || fail "the refused run changed the index"
"$BIN/blush-client" "${C[@]}" watch face/f --content hemoglobin --out "$T/f" --count 1 --append >"$T/f3.log" 2>&1 ||
    fail "--append: $(cat "$T/f3.log")"
[ "$(($(wc -l <"$T/f/index.csv") - 1))" = $((frows + 1)) ] || fail "--append: not one row more"
[ "$(grep -c '^frame,' "$T/f/index.csv")" = 1 ] || fail "--append repeated the header"
tail -n 1 "$T/f/index.csv" | grep -q "^$((frows + 1)),.*hemoglobin_$(printf %06d $((frows + 1))).exr\"$" ||
    fail "--append did not go on numbering: $(tail -n 1 "$T/f/index.csv")"
touch "$T/f/notes.txt"
"$BIN/blush-client" "${C[@]}" watch face/f --content hemoglobin --out "$T/f" --count 1 --overwrite >"$T/f4.log" 2>&1 ||
    fail "--overwrite: $(cat "$T/f4.log")"
[ "$(wc -l <"$T/f/index.csv")" = 2 ] || fail "--overwrite: $(cat "$T/f/index.csv")"
[ "$(ls "$T/f"/hemoglobin_*.exr)" = "$T/f/hemoglobin_000001.exr" ] || fail "--overwrite left frames: $(ls "$T/f")"
[ -f "$T/f/notes.txt" ] || fail "--overwrite removed a file that is not watch's"

# Two watch processes into one folder (as the demo runs them): one index,
# whole rows of both, numbers unique in the folder.
"$BIN/blush-client" "${C[@]}" watch face/t --content hemoglobin --save both --out "$T/t" --append --idle-exit 1 \
    --quiet >"$T/t1.log" 2>&1 &
W1=$!
"$BIN/blush-client" "${C[@]}" watch face/t --content albedo --save png --out "$T/t" --append --idle-exit 1 \
    --quiet >"$T/t2.log" 2>&1 &
W2=$!
sleep 0.5
"$BIN/blush-client" "${C[@]}" play "$T/tl.csv" face/t --rate 60 --quiet || fail "play (two watchers)"
wait "$W1" || fail "watcher 1: $(cat "$T/t1.log")"
wait "$W2" || fail "watcher 2: $(cat "$T/t2.log")"
s1=$(sed -nE 's/.*saved ([0-9]+) frames.*/\1/p' "$T/t1.log")
s2=$(sed -nE 's/.*saved ([0-9]+) frames.*/\1/p' "$T/t2.log")
trows=$(($(wc -l <"$T/t/index.csv") - 1))
echo "two watchers: $s1 + $s2 frames saved, $trows index rows"
[ "$trows" = $((s1 + s2)) ] || fail "two watchers saved $s1 + $s2 frames, the index has $trows rows"
[ "$(grep -c '^frame,' "$T/t/index.csv")" = 1 ] || fail "two watchers: the header is not once at the top"
bad=$(tail -n +2 "$T/t/index.csv" | grep -cvE '^[0-9]+,[0-9]+/[0-9]+,[0-9]+,(hemoglobin|albedo),"[^"]+",[0-9]+,[0-9]+,[0-9]+,[0-9]*,"[^"]+"$' || true)
[ "$bad" = 0 ] || fail "two watchers: $bad malformed rows"
dups=$(tail -n +2 "$T/t/index.csv" | cut -d, -f1 | sort | uniq -d | wc -l)
[ "$dups" = 0 ] || fail "two watchers: $dups frame numbers used twice"
check_rows "$T/t" || exit 1

# Two `set` runs are both seq 1 (seqs count per connection): two frames,
# two numbers, each row with its own state.
"$BIN/blush-client" "${C[@]}" watch face/s --content hemoglobin --out "$T/s" --idle-exit 1 --quiet >"$T/s.log" 2>&1 &
W=$!
sleep 0.5
"$BIN/blush-client" "${C[@]}" set face/s anger=0.5 >/dev/null 2>&1 || fail "set anger"
sleep 0.3
"$BIN/blush-client" "${C[@]}" set face/s happiness=0.5 >/dev/null 2>&1 || fail "set happiness"
wait "$W" || fail "watch (set) exited non-zero"
grep -qE '^[0-9]+,[0-9]+/1,1,hemoglobin,"anger=0.5 g=1",.*hemoglobin_[0-9]{6}\.exr"$' "$T/s/index.csv" ||
    fail "no row for anger: $(cat "$T/s/index.csv")"
grep -qE '^[0-9]+,[0-9]+/1,1,hemoglobin,"happiness=0.5 g=1",' "$T/s/index.csv" || fail "no row for happiness"
[ "$(tail -n +2 "$T/s/index.csv" | cut -d, -f1 | sort -u | wc -l)" = "$(($(wc -l <"$T/s/index.csv") - 1))" ] ||
    fail "frame numbers repeat: $(cat "$T/s/index.csv")"

# The first frame of a subscription shows a state set long before: its
# latency is timed from the SUBSCRIBE, not from that state's t_state, and
# stays out of the state-to-frame percentiles.
"$BIN/blush-client" "${C[@]}" watch face/l --content hemoglobin --idle-exit 4 --quiet >"$T/l0.log" 2>&1 &
W=$!
sleep 0.3
"$BIN/blush-client" "${C[@]}" set face/l anger=0.5 >/dev/null 2>&1 || fail "set (first frame)"
sleep 1.5
"$BIN/blush-client" "${C[@]}" watch face/l --content hemoglobin --count 1 >"$T/l.log" 2>&1 || fail "watch --count 1"
kill -TERM "$W" 2>/dev/null || true
wait "$W" || true
first=$(sed -nE 's/^frame 0 hemoglobin seq 1 .* first frame ([0-9.]+) ms after SUBSCRIBE$/\1/p' "$T/l.log")
[ -n "$first" ] || fail "the first frame's line: $(cat "$T/l.log")"
awk -v f="$first" 'BEGIN { exit !(f < 1000) }' || fail "first frame $first ms after SUBSCRIBE: the state's age counted"
grep -q "first frame [0-9.]* ms after SUBSCRIBE (p50 of 1); no later frame, so no state-to-frame latency" "$T/l.log" ||
    fail "the summary: $(tail -n 2 "$T/l.log")"

# A slow disk: each write waits 100 ms, the queue holds 8 frames, states
# come at 60 Hz for 1.5 s. The stream is received whole; what the queue
# cannot hold is not saved, and says so.
printf 't,anger\n0,0\n1.5,1\n' >"$T/slow.csv"
BLUSH_WATCH_QUEUE_FRAMES=8 BLUSH_WATCH_DISK_DELAY_MS=100 "$BIN/blush-client" "${C[@]}" watch face/b --content hemoglobin --encoding f32 \
    --out "$T/b" --idle-exit 1 >"$T/b.log" 2>&1 &
W=$!
sleep 0.5
"$BIN/blush-client" "${C[@]}" play "$T/slow.csv" face/b --rate 60 --quiet || fail "play (slow)"
wait "$W" || fail "slow watch exited non-zero"
received=$(grep -c "^frame " "$T/b.log")
unsaved=$(grep -c "(not saved: the disk is behind)" "$T/b.log" || true)
line=$(grep "saved .* frames" "$T/b.log")
saved=$(sed -E 's/.*saved ([0-9]+) frames.*/\1/' <<<"$line")
dropped=$(sed -E 's/.*; ([0-9]+) not saved.*/\1/' <<<"$line")
grep -qE "skipped: [0-9]+ states by latest-wins .*, $dropped frames by the disk \(not saved\)" "$T/b.log" ||
    fail "the summary does not tell latest-wins and disk skips apart: $(grep skipped: "$T/b.log")"
rows=$(($(wc -l <"$T/b/index.csv") - 1))
echo "slow disk (100 ms a frame): $received frames received, $saved saved, $dropped not saved; $line"
[ "$dropped" -gt 0 ] || fail "nothing was dropped with a 100 ms disk"
[ "$dropped" = "$unsaved" ] || fail "summary says $dropped not saved, the frame lines $unsaved"
[ $((saved + dropped)) = "$received" ] || fail "saved $saved + dropped $dropped != received $received"
[ "$rows" = "$saved" ] || fail "index has $rows rows, $saved saved"
[ "$received" -gt $((saved + 10)) ] || fail "the stream was held back to the disk's pace ($received received, $saved saved)"
# --keep-all with a slow disk (30 ms a frame, twice the states' pace):
# nothing goes unsaved; reading pauses instead, and the start says so.
BLUSH_WATCH_QUEUE_FRAMES=8 BLUSH_WATCH_DISK_DELAY_MS=30 "$BIN/blush-client" "${C[@]}" watch face/k --content hemoglobin --encoding f32 \
    --out "$T/k" --keep-all --idle-exit 1 >"$T/k.log" 2>&1 &
W=$!
sleep 0.5
"$BIN/blush-client" "${C[@]}" play "$T/slow.csv" face/k --rate 60 --quiet || fail "play (keep-all)"
wait "$W" || fail "keep-all watch exited non-zero"
grep -q -- "--keep-all: every frame received is saved" "$T/k.log" || fail "--keep-all does not say what it does"
kreceived=$(grep -c "^frame " "$T/k.log")
krows=$(($(wc -l <"$T/k/index.csv") - 1))
kline=$(grep "saved .* frames" "$T/k.log")
echo "slow disk with --keep-all: $kreceived frames received, $krows saved; $kline"
grep -q "; 0 not saved (--keep-all: reading paused [1-9][0-9]* time" <<<"$kline" || fail "--keep-all: $kline"
grep -q ", 0 frames by the disk (not saved) with --keep-all" "$T/k.log" || fail "--keep-all: $(grep skipped: "$T/k.log")"
[ "$krows" = "$kreceived" ] || fail "--keep-all: $kreceived received, $krows saved"
[ "$krows" -gt "$saved" ] || fail "--keep-all saved $krows, no more than the dropping run's $saved"

kill -TERM "$SERVER"
wait "$SERVER" || fail "blushd did not stop cleanly"
SERVER=
echo "ok: watch --out numbers frames in the folder, index.csv with a state on every row (also at --fps 10), refuses a used folder without --append/--overwrite, two watchers share one index, colour previews, slow disk drops counted, --keep-all saves all, no NaN"
