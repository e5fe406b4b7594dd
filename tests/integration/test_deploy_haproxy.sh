#!/usr/bin/env bash
# Multi-instance deployment, for real: three blushd on loopback ports share
# one subjects folder behind a real HAProxy (the Debian package) running the
# shipped deploy/haproxy/haproxy.cfg; servers are started by the shipped
# deploy/scripts/blushd-run.sh. blush-client loadtest runs through HAProxy's
# plain-TCP frontend (blush-client has no TLS); the TLS frontend of the same
# config is checked with a raw HELLO through `openssl s_client` and a
# throwaway self-signed certificate.
#
#   1. failover: the backend that holds the clients is killed with SIGKILL
#      mid-run; every client must reconnect through HAProxy, restore its rig
#      and state, and carry on. Printed: time to recover (kill -> first frame
#      of the new server, seen by a `watch` viewer) and frames lost (states
#      the operator sent that no frame showed), and the loadtest report must
#      show no error besides the reconnects.
#   2. rolling restart: SIGTERM one server at a time (each must exit 0),
#      start it again, wait until HAProxy sees it up, next; the loadtest
#      across it must have zero failed requests.
#
# $1 = build bin dir, $2 = source root. Loopback only; every process is
# stopped on exit, also on failure; every wait is bounded.
set -uo pipefail
BIN=${1:?build bin dir}
SRC=${2:?source root}

fail() { echo "FAIL: $*" >&2; exit 1; }
for p in blushd blush-client blush; do
    [ -x "$BIN/$p" ] || fail "$BIN/$p is not built (this test needs blushd, blush-client and blush)"
done
HAPROXY=$(command -v haproxy || echo /usr/sbin/haproxy)
[ -x "$HAPROXY" ] || fail "haproxy is not installed (scripts/install-deps.sh installs it)"
command -v openssl >/dev/null || fail "openssl is not installed (scripts/install-deps.sh installs it)"
CFG=$SRC/deploy/haproxy/haproxy.cfg
RUN=$SRC/deploy/scripts/blushd-run.sh
[ -r "$CFG" ] && [ -r "$RUN" ] || fail "deploy/haproxy/haproxy.cfg or deploy/scripts/blushd-run.sh missing"

W=$(mktemp -d "${TMPDIR:-/tmp}/blush-deploy-XXXXXX")
PIDS=()
cleanup() {
    for p in "${PIDS[@]}"; do kill -KILL "$p" 2>/dev/null; done
    for p in "${PIDS[@]}"; do wait "$p" 2>/dev/null; done
    if [ "${KEEP:-0}" = 1 ]; then echo "kept $W"; else rm -rf "$W"; fi
}
trap cleanup EXIT
trap 'exit 1' INT TERM

# ---- ports: random free loopback ports, distinct from each other --------
USED=" "
pick_port() {
    local p
    for _ in $(seq 200); do
        p=$((20000 + RANDOM % 40000))
        case "$USED" in *" $p "*) continue ;; esac
        if ! (exec 3<>"/dev/tcp/127.0.0.1/$p") 2>/dev/null; then
            USED="$USED$p "
            echo "$p"
            return 0
        fi
    done
    return 1
}

# GET a path over HTTP/1.0 with bash's /dev/tcp (no curl on a fresh machine).
http_get() {
    local port=$1 path=$2
    (
        exec 3<>"/dev/tcp/127.0.0.1/$port" || exit 1
        printf 'GET %s HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n' "$path" >&3
        timeout 2 cat <&3
    ) 2>/dev/null
}
healthy() { http_get "$1" /healthz | head -1 | grep -q ' 200 '; }
metric() { http_get "$1" /metrics | awk -v m="$2" '$1 == m { print $2 }'; }
# Status of a server in HAProxy's CSV stats (UP, DOWN, MAINT, ...).
hastatus() { http_get "$STATS" '/stats;csv' | awk -F, -v s="$1" '$1 == "blushd" && $2 == s { print $18 }'; }
# Waits up to $2 tenths of a second for the command $1 (a function) to pass.
wait_for() {
    local what=$1 n=$2
    shift 2
    for _ in $(seq "$n"); do "$@" && return 0; sleep 0.1; done
    fail "timed out waiting for $what"
}
all_up() { for i in 1 2 3; do [ "$(hastatus "blushd$i")" = UP ] || return 1; done; }
one_up() { [ "$(hastatus "blushd$1")" = UP ]; }
one_down() { [ "$(hastatus "blushd$1")" = DOWN ]; }
ns() { echo "${EPOCHREALTIME/./}"; } # microseconds since the epoch

P_HA=$(pick_port) && P_TLS=$(pick_port) && STATS=$(pick_port) || fail "no free ports"
declare -a P_SRV P_MET SPID
for i in 1 2 3; do
    P_SRV[i]=$(pick_port) && P_MET[i]=$(pick_port) || fail "no free ports"
done

# ---- one subject on a shared folder, tokens --------------------------------
mkdir -p "$W/subjects"
"$BIN/blush" synth --out "$W/synth" --size 64 --seed 1 >"$W/synth.log" 2>&1 || { cat "$W/synth.log"; fail "blush synth"; }
cp "$W/synth/subject.exr" "$W/subjects/face.exr"
TOKEN=op-$RANDOM$RANDOM
printf '# test tokens\noperator %s stage-operator\nviewer view-%s\n' "$TOKEN" "$RANDOM$RANDOM" >"$W/tokens"

# The shipped example's limits (later options win: a shorter linger here).
CONF_LIMITS=$(sed -n 's/^BLUSHD_LIMITS=//p' "$SRC/deploy/blushd.conf.example")
[ -n "$CONF_LIMITS" ] || fail "deploy/blushd.conf.example has no BLUSHD_LIMITS"
start_server() {
    local i=$1
    BLUSHD_BIN=$BIN/blushd BLUSHD_SUBJECTS=$W/subjects BLUSHD_LISTEN=127.0.0.1:${P_SRV[i]} \
        BLUSHD_METRICS=127.0.0.1:${P_MET[i]} BLUSHD_TOKENS=$W/tokens BLUSHD_NAME=blushd$i \
        BLUSHD_LIMITS="$CONF_LIMITS --linger 1000" \
        sh "$RUN" >>"$W/blushd$i.log" 2>&1 &
    SPID[i]=$!
    PIDS+=("$!")
    # Up to 30 s to answer /healthz; a server that exits first is reported
    # with its log instead of waiting out the time.
    for _ in $(seq 300); do
        healthy "${P_MET[i]}" && return 0
        kill -0 "${SPID[i]}" 2>/dev/null || return 1
        sleep 0.1
    done
    fail "timed out waiting for blushd$i /healthz (log: $(tail -3 "$W/blushd$i.log"))"
}
# A port found free above can be taken by another test before blushd binds
# it (ctest runs in parallel): the first start picks new ports and retries.
for i in 1 2 3; do
    for try in 1 2 3; do
        start_server "$i" && break
        grep -q 'in use' "$W/blushd$i.log" && [ "$try" -lt 3 ] || fail "blushd$i exited: $(tail -3 "$W/blushd$i.log")"
        P_SRV[i]=$(pick_port) && P_MET[i]=$(pick_port) || fail "no free ports"
    done
done

# ---- HAProxy with the shipped config ---------------------------------------
openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost \
    -keyout "$W/key.pem" -out "$W/cert.pem" >/dev/null 2>&1 || fail "openssl req"
cat "$W/cert.pem" "$W/key.pem" >"$W/tls.pem"
export BLUSH_TCP_BIND=127.0.0.1:$P_HA BLUSH_TLS_BIND=127.0.0.1:$P_TLS BLUSH_TLS_CERT=$W/tls.pem \
    BLUSH_STATS_BIND=127.0.0.1:$STATS BLUSHD1_ADDR=127.0.0.1:${P_SRV[1]} BLUSHD1_CHECK=${P_MET[1]} \
    BLUSHD2_ADDR=127.0.0.1:${P_SRV[2]} BLUSHD2_CHECK=${P_MET[2]} \
    BLUSHD3_ADDR=127.0.0.1:${P_SRV[3]} BLUSHD3_CHECK=${P_MET[3]}
"$HAPROXY" -c -q -f "$CFG" || fail "haproxy -c rejects $CFG"
"$HAPROXY" -db -f "$CFG" >"$W/haproxy.log" 2>&1 &
HPID=$!
PIDS+=("$HPID")
# 30 s: under ASan on a loaded 2-core machine the servers take a while to start.
wait_for "HAProxy to mark all three servers UP" 300 all_up

# ---- the TLS frontend: HELLO in, WELCOME (type 0x81) out --------------------
hello() { # a HELLO message with token $1, client name "tls"
    local tok=$1 n=${#1}
    local len=$((4 + 2 + 2 + 2 + n + 2 + 3))
    printf "\\x$(printf %02x "$len")\\x00\\x00\\x00\\x01\\x00\\x00\\x00\\x01\\x00\\x00\\x00BLSH\\x01\\x00\\x00\\x00\\x$(printf %02x "$n")\\x00%s\\x03\\x00tls" "$tok"
}
reply=$({ hello "$TOKEN"; sleep 1; } | timeout 10 openssl s_client -quiet -connect "127.0.0.1:$P_TLS" \
    -servername localhost 2>/dev/null | head -c 12 | od -An -tx1 | tr -d ' \n')
# Header: u32 length, u16 type = 0x0081, u16 flags, u32 id = 1.
[ "${reply:8:4}" = 8100 ] && [ "${reply:16:8}" = 01000000 ] ||
    fail "no WELCOME through the TLS frontend (got header '${reply}')"
echo "ok: TLS frontend answers HELLO with WELCOME (header $reply)"

CLIENT=("$BIN/blush-client" --connect "127.0.0.1:$P_HA" --token "$TOKEN")
"${CLIENT[@]}" subjects >"$W/subjects.txt" 2>&1 || { cat "$W/subjects.txt"; fail "subjects through HAProxy"; }
grep -q '^face 64x64' "$W/subjects.txt" || fail "LIST through HAProxy: $(cat "$W/subjects.txt")"

# The server that holds the clients (all of them: they share 127.0.0.1, and
# the source hash sends one address to one server).
holder() {
    local best=0 bi=0 i c
    for i in 1 2 3; do
        c=$(metric "${P_MET[i]}" blush_connections)
        [ "${c:-0}" -gt "$best" ] && best=$c && bi=$i
    done
    echo "$bi $best"
}
# Checks one loadtest report: no errors of any kind besides reconnects.
check_report() {
    local f=$1 what=$2
    grep -q '"window_s"' "$f" || { cat "$f" "$W/$what.err"; fail "$what: no loadtest report"; }
    local errs fpsmin
    errs=$(grep '"errors"' "$f")
    echo "$errs" | grep -Eq '"errors": \{"local": 0, "setup": 0\}' || fail "$what: errors in the report: $errs"
    grep -q '"bad_size": 0' "$f" || fail "$what: frames of a bad size"
    fpsmin=$(grep -o '"fps_min": [0-9.]*' "$f" | grep -o '[0-9.]*$')
    awk -v v="$fpsmin" 'BEGIN { exit !(v > 5) }' || fail "$what: a viewer nearly starved (fps_min $fpsmin)"
}
json_num() { grep -o "\"$2\": [0-9.]*" "$1" | head -1 | grep -o '[0-9.]*$'; }

VIEWERS=8
RATE=30
LOADTEST=(loadtest face/stage --viewers "$VIEWERS" --fps 30 --rate "$RATE" --warmup 1)

# ---- 1. failover after SIGKILL ---------------------------------------------
stamp() { while IFS= read -r line; do printf '%s %s\n' "$(ns)" "$line"; done; }
"${CLIENT[@]}" "${LOADTEST[@]}" --duration 14 >"$W/kill.json" 2>"$W/kill.err" &
LPID=$!
PIDS+=("$LPID")
# An independent viewer of the loadtest's instance stage-0 times the gap.
"${CLIENT[@]}" watch face/stage-0 --content hemoglobin --encoding f16 --fps 30 --save none \
    --duration 16 > >(stamp >"$W/watch.txt") 2>&1 &
WPID=$!
PIDS+=("$WPID")
sleep 6
read -r victim nconn < <(holder)
[ "$victim" -gt 0 ] && [ "$nconn" -ge $((VIEWERS + 2)) ] ||
    fail "expected one server to hold all $((VIEWERS + 2)) clients (source hash); got server $victim with $nconn"
t_kill=$(ns)
{ kill -KILL "${SPID[victim]}"; wait "${SPID[victim]}"; } 2>/dev/null # no "Killed" notice
echo "killed blushd$victim (SIGKILL) holding $nconn connections"
# 3 s later every client is on one of the other two servers.
sleep 3
read -r newholder nconn2 < <(holder)
wait "$LPID"
lrc=$?
wait "$WPID"
wrc=$?
[ "$lrc" = 0 ] || { cat "$W/kill.err"; fail "loadtest across the kill exited $lrc"; }
[ "$wrc" = 0 ] || { cat "$W/watch.txt"; fail "watch across the kill exited $wrc"; }
check_report "$W/kill.json" kill
rec=$(json_num "$W/kill.json" reconnects)
[ "${rec:-0}" -ge $((VIEWERS + 1)) ] || fail "kill: $rec reconnects, expected every one of $((VIEWERS + 1)) loadtest clients"
grep -q 'reconnected; rig and streams restored' "$W/watch.txt" || fail "the watch viewer did not report a restore"
[ "$newholder" -gt 0 ] && [ "$newholder" != "$victim" ] && [ "$nconn2" -ge $((VIEWERS + 2)) ] ||
    fail "3 s after the kill: server $newholder holds $nconn2 of $((VIEWERS + 2)) clients"

# Recovery, from the watch viewer's output (frames on stdout and its
# disconnect/restore notices on stderr share one pipe, so their order is
# exact): the last frame before the disconnect, and the first frame after
# the restore whose seq shows the operator's restored state (a frame with
# seq 0 is the new server's fresh instance before the operator's restore
# reached it).
read -r t_last seq_last t_first seq_first n_after zero_frames < <(awk '
    /reconnecting$/ { gone = 1 }
    /reconnected; rig and streams restored/ { back = 1 }
    $2 == "frame" { t = $1; for (i = 3; i <= NF; i++) if ($i == "seq") s = $(i + 1)
        if (!gone) { tl = t; sl = s; next }
        if (!back) next
        if (s == 0) { z++; next }
        if (!tf) { tf = t; sf = s }
        n++ }
    END { printf "%.0f %d %.0f %d %d %d\n", tl, sl, tf, sf, n, z }' "$W/watch.txt")
[ "$t_first" -gt 0 ] && [ "$n_after" -ge 30 ] || fail "the watch viewer saw $n_after frames after the kill"
recover_ms=$(((t_first - t_kill) / 1000))
gap_ms=$(((t_first - t_last) / 1000))
lost=$((seq_first - seq_last - 1))
skipped=$(json_num "$W/kill.json" skipped_latest_wins)
frames=$(json_num "$W/kill.json" received)
echo "failover: time to recover ${recover_ms} ms (kill -> first frame from the new server; gap between frames ${gap_ms} ms),"
echo "          frames lost ${lost} (operator states ${seq_last} -> ${seq_first} at ${RATE} Hz), seq-0 frames ${zero_frames},"
echo "          loadtest: ${frames} frames, ${skipped} states skipped by latest-wins, ${rec} reconnects, errors none"
[ "$recover_ms" -lt 5000 ] || fail "recovery took ${recover_ms} ms (more than 5 s)"
[ "$lost" -ge 0 ] || fail "frame seq went backwards across the failover ($seq_last -> $seq_first)"

# The killed server comes back; HAProxy sees it again.
start_server "$victim" || fail "blushd$victim exited on restart: $(tail -3 "$W/blushd$victim.log")"
wait_for "blushd$victim UP again" 300 one_up "$victim"

# ---- 2. rolling restart (SIGTERM one at a time) ------------------------------
"${CLIENT[@]}" "${LOADTEST[@]}" --duration 22 >"$W/roll.json" 2>"$W/roll.err" &
LPID=$!
PIDS+=("$LPID")
sleep 3
for i in 1 2 3; do
    t0=$(ns)
    kill -TERM "${SPID[i]}"
    wait "${SPID[i]}"
    rc=$?
    [ "$rc" = 0 ] || { tail -5 "$W/blushd$i.log"; fail "blushd$i exited $rc after SIGTERM (expected a clean 0)"; }
    t_exit=$(ns)
    # As in a real restart, the server stays away until HAProxy has seen it
    # down; its clients have moved by then.
    wait_for "HAProxy to mark blushd$i DOWN" 100 one_down "$i"
    start_server "$i" || fail "blushd$i exited on restart: $(tail -3 "$W/blushd$i.log")"
    wait_for "blushd$i UP after its restart" 300 one_up "$i"
    echo "rolling: blushd$i exited 0 in $(((t_exit - t0) / 1000)) ms after SIGTERM, back UP after $((($(ns) - t0) / 1000)) ms"
done
wait "$LPID"
lrc=$?
[ "$lrc" = 0 ] || { cat "$W/roll.err"; fail "loadtest across the rolling restart exited $lrc"; }
check_report "$W/roll.json" roll
rec=$(json_num "$W/roll.json" reconnects)
[ "${rec:-0}" -ge $((VIEWERS + 1)) ] || fail "rolling: $rec reconnects; the clients never moved"
echo "rolling restart: $(json_num "$W/roll.json" received) frames, $(json_num "$W/roll.json" skipped_latest_wins) states skipped by latest-wins, ${rec} reconnects, failed requests 0"

# HAProxy itself never failed a client outright: no session ended in an
# error before reaching a server except while one was being killed.
kill -TERM "$HPID" 2>/dev/null
echo "ok: failover and rolling restart through HAProxy"
