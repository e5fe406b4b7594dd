#!/usr/bin/env bash
# Three latency cases (docs/BENCHMARKS.md) against a fresh blushd on loopback, each
# printed as the machine's load, blushd's RSS at start and end, and the
# loadtest's stage table (server stages from /metrics, bucket-interpolated;
# client stages exact) followed by its JSON summary line.
#
#   A  16 viewers of one shared rig, 512x512 f16, max fps (60), operator 60 Hz
#   B  200 viewers of one shared rig, 256x256 f16, --fps 30, operator 60 Hz;
#      GENS_B generator processes (default 2), one of them the operator
#   C  1000 viewers, 256x256 f16, --fps 30, operator 60 Hz per generator;
#      GENS generator processes (default 4), each with its own rig instance
#      and operator, 60 s
#   BUS  two replicas A and B of one --bus stage on a nats-server started
#      here (JetStream in the folder): a 60 Hz operator on A, 16 viewers on B
#      (A -> B, across the bus) and, at the same time on another instance,
#      the same operator rate with 16 viewers on A (A -> A); first STATE
#      viewers (content 4), then 64x64 f16 frames, so the frame's own work
#      is small next to the path. Prints both side by side and B's bus lag
#      from /metrics.
#   BUSSCALE  VIEWERS_S viewers (default 1000) of one shared instance spread
#      over R replicas of one --bus stage (BUS_REPLICAS, default "2 4"), one
#      generator process per replica, one 60 Hz operator on replica 0;
#      64x64 f16, --fps 30, DURATION s. Prints fps and e2e p99 per
#      generator, and the servers' and generators' CPU per delivered frame.
#   BUSOUTAGE  OUTAGES (default 20) bus outages in a row: the test case
#      test_bus_outage (tests/integration/test_bus.c, built next to BIN in
#      ../tests) with three replicas, an operator on A streaming at 60 Hz,
#      nats-server killed for OUTAGE_MS (default 5000) each time; prints each
#      run's convergence (restart -> B and C show the newest state) and the
#      case's verdict.
#   BUSCLUSTER  the test case test_bus_cluster (three clustered nats-server
#      nodes, R3 buckets, replicas A, B, C on nodes 1, 2, 3, an operator on
#      A streaming at 60 Hz), CLUSTER_RUNS times (default 3) killing the
#      bucket's leader node and as often killing a follower node; prints,
#      for each run, how long each viewer waited for a state sent after the
#      kill.
#
# Usage: scripts/bench-latency.sh [BUILD_BIN_DIR] [CASES]
#   BUILD_BIN_DIR  default build/bin;  CASES  default "A B C" (any subset)
# Environment: DURATION (s, A and B; default 10), DURATION_C (default 60),
# GENS (C's generators, default 4), GENS_B (default 2), VIEWERS_C (default 1000), EVAL_THREADS (blushd's, default
# its own), BLUSHD (the server binary, default BUILD_BIN_DIR/blushd: an older
# build for a before/after against the same client), SERVERS (C only: that many blushd processes, one loop each, the
# generators spread over them; default 1), BLUSHD_ARGS (more blushd options), KEEP=1 keeps the folder with every JSON report and log,
# DISCARD=1 (every generator's viewers with --discard-payload: images dropped in the generator's kernel, not copied to it). Run on a quiet machine: every number here is wall-clock.
set -euo pipefail
BIN=${1:-build/bin}
CASES=${2:-"A B C"}
DURATION=${DURATION:-10}
DURATION_C=${DURATION_C:-60}
GENS=${GENS:-4}
GENS_B=${GENS_B:-2}
VIEWERS_C=${VIEWERS_C:-1000}
GEN_ARGS=()
[ "${DISCARD:-0}" = 1 ] && GEN_ARGS+=(--discard-payload)
echo "generators: ${GEN_ARGS[*]:-reading every image}"
# C needs ~1000 descriptors in blushd and ~250 per generator: the soft
# limit goes up to the hard one (often 1024 soft by default).
ulimit -n "$(ulimit -Hn)" 2>/dev/null || true
echo "descriptors (ulimit -n): $(ulimit -n)"
W=$(mktemp -d "${TMPDIR:-/tmp}/blush-bench-lat-XXXXXX")
SP=
ALL_SP=()
NSTARTED=0
cleanup() {
    for p in "${ALL_SP[@]}"; do kill "$p" 2>/dev/null || true; done
    if [ -n "${KEEP:-}" ]; then echo "kept $W"; else rm -rf "$W"; fi
}
trap cleanup EXIT
mkdir -p "$W/subjects"
"$BIN/blush" synth --out "$W/s512" --size 512 --quiet >/dev/null
"$BIN/blush" synth --out "$W/s256" --size 256 --quiet >/dev/null
# A serves a 512x512 subject at its own size; B and C a 256x256 one at its
# own size, so evaluation is not a resampling (that cost is the model's,
# measured by blush bench, not the serving path's).
cp "$W/s512/subject.exr" "$W/subjects/face.exr"
cp "$W/s256/subject.exr" "$W/subjects/face256.exr"

rss_kb() { awk '/^VmRSS:/ {print $2}' "/proc/$1/status"; }

# CPU seconds (user + system) of one thread: the loop thread is the
# process's own id.
thread_cpu() { awk -v hz="$(getconf CLK_TCK)" '{ sub(/^.*\) /, ""); print ($12 + $13) / hz }' "/proc/$1/task/$2/stat"; }

start_server() {
    rm -f "$W/port" "$W/mport"
    "${BLUSHD:-$BIN/blushd}" --subjects "$W/subjects" --listen 127.0.0.1:0 --port-file "$W/port" \
        --metrics 127.0.0.1:0 --metrics-port-file "$W/mport" --max-connections $((VIEWERS_C + 64)) \
        ${EVAL_THREADS:+--eval-threads "$EVAL_THREADS"} ${BLUSHD_ARGS:-} 2>"$W/blushd$NSTARTED.log" &
    SP=$!
    ALL_SP+=("$SP")
    NSTARTED=$((NSTARTED + 1))
    for _ in $(seq 200); do [ -s "$W/port" ] && [ -s "$W/mport" ] && break; sleep 0.05; done
    PORT=$(cat "$W/port")
    MPORT=$(cat "$W/mport")
}

stop_server() {
    kill "$SP" 2>/dev/null || true
    wait "$SP" 2>/dev/null || true
    SP=
}

summary() { # the loadtest JSON -> one line of what the targets are about
    python3 - "$1" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
v, l, e = d["viewers"], d["latency_ms"], d["errors"]
s = d.get("server") or {}
print("viewers %d  fps min %.2f mean %.2f  e2e p50 %.2f p99 %.2f max %.2f ms  skipped (latest-wins) %d  lost %d  errors %s  server cpu %s%%  generator cpu %s%%"
      % (v["count"], v["fps_min"], v["fps_mean"], l["end_to_end"]["p50"], l["end_to_end"]["p99"],
         l["end_to_end"]["max"], d["frames"]["skipped_latest_wins"], d["frames"]["lost"], e, s.get("cpu_percent"), d.get("client_cpu_percent")))
PY
}

run_case() { # name, description, loadtest args...
    local name=$1 desc=$2
    shift 2
    echo "== case $name: $desc"
    start_server
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
    echo "blushd RSS at start: $(rss_kb "$SP") kB"
    "$BIN/blush-client" --connect "127.0.0.1:$PORT" loadtest "$@" ${GEN_ARGS[@]+"${GEN_ARGS[@]}"} --server-pid "$SP" \
        --metrics "127.0.0.1:$MPORT" >"$W/$name.json" 2>"$W/$name.err" || { cat "$W/$name.err"; exit 1; }
    grep -v '^blush-client: ' "$W/$name.err" || true
    summary "$W/$name.json"
    local t1
    t1=$(date +%s.%N)
    for k in "${!sps[@]}"; do
        echo "blushd $k loop thread CPU over the run (setup included): $(awk -v a="${loop0[$k]}" -v b="$(thread_cpu "${sps[$k]}" "${sps[$k]}")" -v t0="$t0" -v t1="$t1" 'BEGIN { printf "%.1f%%", (b - a) / (t1 - t0) * 100 }')"
        echo "blushd $k RSS at end: $(rss_kb "${sps[$k]}") kB"
    done
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
    for k in "${!sps[@]}"; do SP=${sps[$k]}; stop_server; done
}

# multi CASE GENS VIEWERS SHARED DURATION DESC loadtest-args...: GENS
# generator processes at once. SHARED=1: all on instance CASE-0, driven by
# generator 0's operator alone (the others --no-operator); SHARED=0: each
# generator its own instance and operator. Generator 0 scrapes /metrics,
# which counts every generator's frames over (nearly) the same window.
multi() {
    local name=$1 gens=$2 total=$3 shared=$4 dur=$5 desc=$6
    shift 6
    echo "== case $name: $desc"
    local nsrv=1
    [ "$shared" = 0 ] && nsrv=${SERVERS:-1}
    local sps=() ports=() mports=() k
    for k in $(seq 0 $((nsrv - 1))); do
        start_server
        sps+=("$SP"); ports+=("$PORT"); mports+=("$MPORT")
        SP=
    done
    SP=${sps[0]}
    [ "$nsrv" -gt 1 ] && echo "$nsrv blushd processes (one loop each), generator g on server g % $nsrv"
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
    for k in "${!sps[@]}"; do echo "blushd $k RSS at start: $(rss_kb "${sps[$k]}") kB"; done
    local t0 loop0=()
    t0=$(date +%s.%N)
    for k in "${!sps[@]}"; do loop0+=("$(thread_cpu "${sps[$k]}" "${sps[$k]}")"); done
    local per=$((total / gens)) pids=() g n extra inst
    for g in $(seq 0 $((gens - 1))); do
        n=$per
        [ "$g" -eq $((gens - 1)) ] && n=$((total - per * (gens - 1)))
        extra=()
        k=$((g % nsrv))
        [ "$g" -lt "$nsrv" ] && extra+=(--metrics "127.0.0.1:${mports[$k]}")
        inst="$name$g"
        if [ "$shared" = 1 ]; then
            inst="$name"
            [ "$g" -gt 0 ] && extra+=(--no-operator)
        fi
        "$BIN/blush-client" --connect "127.0.0.1:${ports[$k]}" loadtest "face256/$inst" --viewers "$n" \
            --duration "$dur" --server-pid "${sps[$k]}" "$@" ${extra[@]+"${extra[@]}"} ${GEN_ARGS[@]+"${GEN_ARGS[@]}"} \
            >"$W/$name$g.json" 2>"$W/$name$g.err" &
        pids+=($!)
    done
    local rc=0 p
    for p in "${pids[@]}"; do wait "$p" || rc=1; done
    [ $rc -eq 0 ] || { cat "$W/$name"*.err; exit 1; }
    echo "server stages (every generator's frames on server 0), from generator 0; client rows are generator 0's:"
    grep -v '^blush-client: ' "$W/${name}0.err" || true
    for g in $(seq 0 $((gens - 1))); do echo -n "generator $g: "; summary "$W/$name$g.json"; done
    python3 - "$W/$name"[0-9]*.json <<'PY'
import json, sys
ds = [json.load(open(f)) for f in sys.argv[1:]]
fps = [x for d in ds for x in d["viewers"]["fps_per_viewer"]]
s = ds[0].get("server") or {}
rss = s.get("rss_kb", {})
print("all: %d viewers, fps min %.2f mean %.2f, viewers under 29 fps: %d; e2e p99 per generator: %s ms; server CPU %s%%, RSS start/end/max %s/%s/%s kB"
      % (len(fps), min(fps), sum(fps) / len(fps), sum(1 for x in fps if x < 29.0),
         ", ".join("%.2f" % d["latency_ms"]["end_to_end"]["p99"] for d in ds), s.get("cpu_percent"),
         rss.get("start"), rss.get("end"), rss.get("max")))
fr = [d["frames"] for d in ds]
print("all: e2e p50 per generator: %s ms; generator CPU: %s %%; errors: %s; image bytes dropped in the generators' kernel: %.1f%%"
      % (", ".join("%.2f" % d["latency_ms"]["end_to_end"]["p50"] for d in ds),
         ", ".join("%.1f" % d["client_cpu_percent"] for d in ds), [d["errors"] for d in ds],
         100.0 * sum(f.get("image_bytes_dropped_in_kernel", 0) for f in fr) / max(1, sum(f.get("image_bytes_run", 0) for f in fr))))
PY
    local t1
    t1=$(date +%s.%N)
    for k in "${!sps[@]}"; do
        echo "blushd $k loop thread CPU over the run (setup included): $(awk -v a="${loop0[$k]}" -v b="$(thread_cpu "${sps[$k]}" "${sps[$k]}")" -v t0="$t0" -v t1="$t1" 'BEGIN { printf "%.1f%%", (b - a) / (t1 - t0) * 100 }')"
        echo "blushd $k RSS at end: $(rss_kb "${sps[$k]}") kB"
    done
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
    for k in "${!sps[@]}"; do SP=${sps[$k]}; stop_server; done
}

# BUS: A -> B across a nats-server against A -> A, run at once.
bus_case() {
    command -v nats-server >/dev/null || { echo "== case BUS: skipped, nats-server is not installed"; return; }
    echo "== case BUS: 60 Hz operator on A; 16 viewers on B (A -> B) and 16 on A (A -> A) at once, ${DURATION} s each"
    local np
    np=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    mkdir -p "$W/js"
    nats-server -js -a 127.0.0.1 -p "$np" -sd "$W/js" >"$W/nats.log" 2>&1 &
    local nats=$!
    ALL_SP+=("$nats")
    for _ in $(seq 100); do (exec 3<>"/dev/tcp/127.0.0.1/$np") 2>/dev/null && break; sleep 0.05; done
    # Viewers at the server's --max-fps (BUS_MAX_FPS, default 120): at 60, the
    # 60 Hz states that reach B with the bus's jitter meet the max_fps gate
    # a little early and wait for its next slot, which measures the gate's
    # phase, not the bus (BUS_MAX_FPS=60 shows it).
    local busargs="--bus nats://127.0.0.1:$np --bus-name bench --max-fps ${BUS_MAX_FPS:-120}"
    BLUSHD_ARGS="${BLUSHD_ARGS:-} $busargs" start_server
    local pa=$PORT spa=$SP
    BLUSHD_ARGS="${BLUSHD_ARGS:-} $busargs" start_server
    local pb=$PORT mpb=$MPORT spb=$SP
    sleep 1
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
    local content
    for content in state hemoglobin; do
        echo "-- viewers of content $content (64x64 f16 for frames)"
        "$BIN/blush-client" --connect "127.0.0.1:$pb" loadtest "face256/ab-$content" --viewers 16 --size 64x64 \
            --encoding f16 --content "$content" --rate 60 --duration "$DURATION" --warmup 2 \
            --operator-connect "127.0.0.1:$pa" >"$W/bus-ab.json" 2>"$W/bus-ab.err" &
        local g1=$!
        "$BIN/blush-client" --connect "127.0.0.1:$pa" loadtest "face256/aa-$content" --viewers 16 --size 64x64 \
            --encoding f16 --content "$content" --rate 60 --duration "$DURATION" --warmup 2 >"$W/bus-aa.json" 2>"$W/bus-aa.err" &
        local g2=$!
        wait "$g1" || { cat "$W/bus-ab.err"; exit 1; }
        wait "$g2" || { cat "$W/bus-aa.err"; exit 1; }
        python3 - "$W/bus-ab.json" "$W/bus-aa.json" <<'PY'
import json, sys
ab, aa = (json.load(open(f)) for f in sys.argv[1:3])
print("%-34s %16s %16s %14s" % ("ms, p50 / p99", "A -> B (bus)", "A -> A", "extra p50/p99"))
for k in ("send_to_frame", "end_to_end", "server"):
    x, y = ab["latency_ms"][k], aa["latency_ms"][k]
    if not x.get("n") or not y.get("n"):
        continue
    print("%-34s %7.2f / %6.2f %7.2f / %6.2f %6.2f / %6.2f" % (k, x["p50"], x["p99"], y["p50"], y["p99"],
          x["p50"] - y["p50"], x["p99"] - y["p99"]))
print("%-34s %16.2f %16.2f" % ("viewer fps mean", ab["viewers"]["fps_mean"], aa["viewers"]["fps_mean"]))
print("dropped: A -> B %d, A -> A %d; errors %s / %s" % (ab["frames"]["dropped"], aa["frames"]["dropped"],
      ab["errors"], aa["errors"]))
PY
    done
    python3 - "$mpb" <<'PY'
import sys, urllib.request
t = urllib.request.urlopen("http://127.0.0.1:%s/metrics" % sys.argv[1], timeout=3).read().decode()
v = {l.split()[0]: float(l.split()[1]) for l in t.splitlines() if l.startswith("blush_bus_")}
n = v.get("blush_bus_lag_seconds_count", 0)
print("B: %d states applied from the bus, lag (bucket store -> applied on B) mean %.3f ms, max %.3f ms"
      % (v.get("blush_bus_applied_total", 0), 1e3 * v.get("blush_bus_lag_seconds_sum", 0) / max(n, 1),
         1e3 * v.get("blush_bus_lag_max_seconds", 0)))
PY
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
    SP=$spb; stop_server
    SP=$spa; stop_server
    kill "$nats" 2>/dev/null || true
    wait "$nats" 2>/dev/null || true
}

# BUSOUTAGE: the outage test case, OUTAGES times in one stage.
bus_outage() {
    command -v nats-server >/dev/null || { echo "== case BUSOUTAGE: skipped, nats-server is not installed"; return; }
    local t=$BIN/../tests/test_bus n=${OUTAGES:-20} ms=${OUTAGE_MS:-5000}
    [ -x "$t" ] || { echo "BUSOUTAGE needs $t (build the tests)"; exit 1; }
    echo "== case BUSOUTAGE: $n outages of ${ms} ms in a row, 60 Hz operator on A, viewers on A, B and C"
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
    local src
    src=$(cd "$(dirname "$0")/.." && pwd)
    BLUSH_SOURCE_DIR=$src BLUSH_BIN_DIR=$(cd "$BIN" && pwd) BLUSH_BUS_OUTAGES=$n BLUSH_BUS_OUTAGE_MS=$ms \
        TEST_TIMEOUT_S=$((n * (ms / 1000 + 10) + 60)) "$t" test_bus_outage | grep -E '^(outage|[0-9]+ outages|ok|FAIL)'
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
}

# BUSCLUSTER: the cluster test case, leader and follower kills.
bus_cluster() {
    command -v nats-server >/dev/null || { echo "== case BUSCLUSTER: skipped, nats-server is not installed"; return; }
    local t=$BIN/../tests/test_bus n=${CLUSTER_RUNS:-3} src kill i
    [ -x "$t" ] || { echo "BUSCLUSTER needs $t (build the tests)"; exit 1; }
    src=$(cd "$(dirname "$0")/.." && pwd)
    for kill in leader follower; do
        echo "== case BUSCLUSTER: three NATS nodes, R3 buckets, a $kill node killed -9 under a 60 Hz operator, $n runs"
        echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
        for i in $(seq "$n"); do
            BLUSH_SOURCE_DIR=$src BLUSH_BIN_DIR=$(cd "$BIN" && pwd) BLUSH_BUS_CLUSTER_KILL=$kill "$t" test_bus_cluster |
                grep -E '^(cluster: killed|ok|FAIL)'
        done
    done
    echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
}

# BUSSCALE: one operator, viewers spread over R replicas of one stage.
bus_scale() {
    command -v nats-server >/dev/null || { echo "== case BUSSCALE: skipped, nats-server is not installed"; return; }
    local total=${VIEWERS_S:-1000} r
    for r in ${BUS_REPLICAS:-2 4}; do
        echo "== case BUSSCALE: $total viewers over $r replicas of one --bus stage, 64x64 f16, --fps 30, one 60 Hz operator, ${DURATION} s"
        local np
        np=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
        rm -rf "$W/js"; mkdir -p "$W/js"
        nats-server -js -a 127.0.0.1 -p "$np" -sd "$W/js" >"$W/nats.log" 2>&1 &
        local nats=$!
        ALL_SP+=("$nats")
        for _ in $(seq 100); do (exec 3<>"/dev/tcp/127.0.0.1/$np") 2>/dev/null && break; sleep 0.05; done
        local sps=() ports=() mports=() k
        for k in $(seq 0 $((r - 1))); do
            BLUSHD_ARGS="${BLUSHD_ARGS:-} --bus nats://127.0.0.1:$np --bus-name scale$r" start_server
            sps+=("$SP"); ports+=("$PORT"); mports+=("$MPORT")
        done
        sleep 1
        echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
        local cpu0=() f0=() pids=() per=$((total / r)) n extra
        for k in $(seq 0 $((r - 1))); do
            cpu0+=("$(awk -v hz="$(getconf CLK_TCK)" '{ sub(/^.*\) /, ""); print ($12 + $13) / hz }' "/proc/${sps[$k]}/stat")")
            f0+=("$(python3 -c 'import sys,urllib.request; t=urllib.request.urlopen("http://127.0.0.1:%s/metrics" % sys.argv[1]).read().decode(); print([l.split()[1] for l in t.splitlines() if l.startswith("blush_frames_sent_total ")][0])' "${mports[$k]}")")
        done
        local t0
        t0=$(date +%s.%N)
        for k in $(seq 0 $((r - 1))); do
            n=$per
            [ "$k" -eq $((r - 1)) ] && n=$((total - per * (r - 1)))
            extra=()
            [ "$k" -gt 0 ] && extra+=(--no-operator)
            "$BIN/blush-client" --connect "127.0.0.1:${ports[$k]}" loadtest face256/scale --viewers "$n" --size 64x64 \
                --encoding f16 --fps 30 --rate 60 --duration "$DURATION" --warmup 3 ${extra[@]+"${extra[@]}"} \
                ${GEN_ARGS[@]+"${GEN_ARGS[@]}"} >"$W/scale$r-$k.json" 2>"$W/scale$r-$k.err" &
            pids+=($!)
        done
        local rc=0 p
        for p in "${pids[@]}"; do wait "$p" || rc=1; done
        [ $rc -eq 0 ] || { cat "$W/scale$r"-*.err; exit 1; }
        local t1 cpu=0 frames=0
        t1=$(date +%s.%N)
        for k in $(seq 0 $((r - 1))); do
            local c1 fr1
            c1=$(awk -v hz="$(getconf CLK_TCK)" '{ sub(/^.*\) /, ""); print ($12 + $13) / hz }' "/proc/${sps[$k]}/stat")
            fr1=$(python3 -c 'import sys,urllib.request; t=urllib.request.urlopen("http://127.0.0.1:%s/metrics" % sys.argv[1]).read().decode(); print([l.split()[1] for l in t.splitlines() if l.startswith("blush_frames_sent_total ")][0])' "${mports[$k]}")
            cpu=$(awk -v a="$cpu" -v b="$c1" -v c="${cpu0[$k]}" 'BEGIN { print a + b - c }')
            frames=$((frames + fr1 - ${f0[$k]}))
        done
        python3 - "$cpu" "$frames" "$t0" "$t1" "$W/scale$r"-*.json <<'PY'
import json, sys
cpu, frames, t0, t1 = float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
ds = [json.load(open(f)) for f in sys.argv[5:]]
fps = [x for d in ds for x in d["viewers"]["fps_per_viewer"]]
got = sum(d["viewers"]["fps_mean"] * d["viewers"]["count"] * d["window_s"] for d in ds)
gcpu = sum(d["client_cpu_percent"] / 100.0 * d["window_s"] for d in ds)
for i, d in enumerate(ds):
    print("generator %d (replica %d): %d viewers, fps mean %.2f min %.2f, e2e p50 %.2f p99 %.2f ms, cpu %.0f%%"
          % (i, i, d["viewers"]["count"], d["viewers"]["fps_mean"], d["viewers"]["fps_min"],
             d["latency_ms"]["end_to_end"]["p50"], d["latency_ms"]["end_to_end"]["p99"], d["client_cpu_percent"]))
print("all: %d viewers, fps mean %.2f min %.2f; servers: %d frames sent, %.1f CPU s over %.1f s wall = %.1f us per frame;"
      " generators: %.0f frames received in the windows, %.1f us CPU per frame"
      % (len(fps), sum(fps) / len(fps), min(fps), frames, cpu, t1 - t0, 1e6 * cpu / max(frames, 1), got,
         1e6 * gcpu / max(got, 1)))
PY
        echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
        for k in "${!sps[@]}"; do SP=${sps[$k]}; stop_server; done
        kill "$nats" 2>/dev/null || true
        wait "$nats" 2>/dev/null || true
    done
}

for c in $CASES; do
    case $c in
    A) run_case A "16 viewers, one shared rig, 512x512 f16, max fps, operator 60 Hz, ${DURATION} s" \
           face/a --viewers 16 --size 512x512 --encoding f16 --rate 60 --duration "$DURATION" --warmup 2 ;;
    B) multi B "$GENS_B" 200 1 "$DURATION" \
           "200 viewers of one shared rig in $GENS_B generators, 256x256 f16, --fps 30, operator 60 Hz, ${DURATION} s" \
           --size 256x256 --encoding f16 --fps 30 --rate 60 --warmup 2 ;;
    C) multi C "$GENS" "$VIEWERS_C" 0 "$DURATION_C" \
           "$VIEWERS_C viewers in $GENS generators (one rig and one 60 Hz operator each), 256x256 f16, --fps 30, ${DURATION_C} s" \
           --size 256x256 --encoding f16 --fps 30 --rate 60 --warmup 3 ;;
    BUS) bus_case ;;
    BUSSCALE) bus_scale ;;
    BUSOUTAGE) bus_outage ;;
    BUSCLUSTER) bus_cluster ;;
    *) echo "unknown case $c (A, B, C, BUS, BUSSCALE, BUSOUTAGE or BUSCLUSTER)"; exit 2 ;;
    esac
done
