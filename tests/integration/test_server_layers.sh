#!/usr/bin/env bash
# The include graph of server/ (issue 15): every file sits in one layer, in
# this order from the bottom up; a file may include headers of its own layer
# or lower ones, never a higher one, and the headers include each other
# without a cycle. From other folders only their one public header may be
# included (rig.h, face.h, wire.h, rnd.h). The graph is printed, one edge a line,
# for docs/ARCHITECTURE.md and the closing note. A new server file must be
# given a layer here (the test fails for a file it does not know).
# $1 = build bin dir (unused), $2 = source root.
set -euo pipefail
SRC=$2
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-layers-XXXXXX")
trap 'rm -rf "$T"' EXIT
cat >"$T/check.py" <<'PY'
import os, re, sys
d = sys.argv[1]
order = ["net", "limits", "jobs", "subjects", "conn", "web", "streams", "bus", "session", "server", "main"]
layer = {
    # net: log, clock, HOST:PORT, port files; the counters every layer bumps.
    "net.h": "net", "net.c": "net", "counters.h": "net",
    # latency: stage stamps and histograms, and the deadline heap (issue 16).
    "latency.h": "net", "latency.c": "net", "deadline.h": "net", "deadline.c": "net",
    # limits: the one table, its options, help and docs; the configuration.
    "srv_limits.h": "limits", "srv_limits.c": "limits",
    # jobs: the queue, lanes and the one worker loop; it knows no job type.
    "jobs.h": "jobs", "jobs.c": "jobs",
    # subjects: the registry of loaded subjects; the files read at
    # start-up and by the reload job; the tokens file.
    "subjects.h": "subjects", "subjects.c": "subjects",
    "tokens.h": "subjects", "tokens.c": "subjects",
    # conn: reads, v1 framing, writes with completion callbacks,
    # backpressure, close; the plain transport. Up only through events.
    "conn.h": "conn", "conn.c": "conn",
    # ... and the WebSocket transport a /ws upgrade switches to.
    "conn_ws.h": "conn", "conn_ws.c": "conn",
    # web: HTTP only: static files, the /ws upgrade, /metrics, /healthz.
    "web.h": "web", "http.c": "web",
    # ... and the render assets the page draws the face from.
    "assets.c": "web",
    # streams: rigs, products, scheduling, the frame job, frame writes, and
    # srv_server, the loop's shared state; encodings and the emotion table.
    "streams.h": "streams", "rigs.c": "streams", "frame_work.c": "streams",
    "frame_send.c": "streams",
    "encode.h": "streams", "encode.c": "streams",
    "emotion.h": "streams", "emotion.c": "streams",
    # ... and the Live Link curve pipeline (clamps, --curve-map).
    "llcurves.h": "streams", "llcurves.c": "streams",
    # bus: --bus, shared instances across replicas on NATS JetStream (the
    # rigs tell it through srv_rig_events); its message codec.
    "bus.h": "bus", "bus.c": "bus", "busmsg.h": "bus", "busmsg.c": "bus",
    # session: the v1 messages, the upload job; Live Link datagrams.
    "session.h": "session", "session.c": "session", "livelink.c": "session",
    # server: listeners, accept, signals, reload, start and stop; --metrics.
    "server.h": "server", "server.c": "server", "metrics.c": "server",
    "main.c": "main",
}
public = {"rig.h", "face.h", "wire.h", "rnd.h"}
rank = {n: i for i, n in enumerate(order)}
fail = 0
edges = []
files = sorted(f for f in os.listdir(d) if f.endswith((".c", ".h")))
for f in files:
    if f not in layer:
        print(f"server/{f}: no layer assigned in test_server_layers.sh"); fail = 1; continue
    for line in open(os.path.join(d, f), encoding="utf-8"):
        m = re.match(r'\s*#\s*include\s+"([^"]+)"', line)
        if not m: continue
        h = m.group(1)
        if h in public: edges.append((f, h, None)); continue
        if h not in layer or not os.path.exists(os.path.join(d, h)):
            print(f"server/{f}: includes \"{h}\", neither a server header nor a public one"); fail = 1; continue
        edges.append((f, h, layer[h]))
        if rank[layer[h]] > rank[layer[f]]:
            print(f"server/{f} ({layer[f]}) includes {h} ({layer[h]}): an arrow upwards"); fail = 1
# Cycles among server headers (depth-first, colours).
graph = {}
for a, b, l in edges:
    if l is not None and a.endswith(".h"): graph.setdefault(a, []).append(b)
state = {}
def visit(n, path):
    global fail
    state[n] = 1
    for m in graph.get(n, []):
        if state.get(m) == 1:
            print("include cycle: " + " -> ".join(path + [n, m])); fail = 1
        elif not state.get(m): visit(m, path + [n])
    state[n] = 2
for n in list(graph): 
    if not state.get(n): visit(n, [])
for a, b, l in edges:
    print(f"  {a} [{layer[a]}] -> {b} [{l or 'public'}]")
print(f"{len(files)} files, {len(edges)} includes: " + ("FAIL" if fail else "no cycle, no upward arrow"))
sys.exit(fail)
PY
# The checker itself can fail: an upward include planted in a copy of
# server/ must be reported, one for a layer that is easy to get wrong
# (conn.c reaching up to the session, which it may only call through its
# events) and one for the bottom (net.c including the top).
for plant in "conn.c session.h conn session" "net.c server.h net server"; do
    set -- $plant
    rm -rf "$T/server"
    cp -r "$SRC/server" "$T/server"
    echo "#include \"$2\"" >>"$T/server/$1"
    if python3 "$T/check.py" "$T/server" >"$T/planted.txt"; then
        echo "FAIL: the planted upward include $1 -> $2 was not reported"; exit 1
    fi
    grep -q "$1 ($3) includes $2 ($4): an arrow upwards" "$T/planted.txt" || { cat "$T/planted.txt"; exit 1; }
done
# A cycle among headers must be reported too: web.h including itself
# through conn.h is planted as conn.h -> web.h (an upward arrow and a cycle).
rm -rf "$T/server"
cp -r "$SRC/server" "$T/server"
echo '#include "web.h"' >>"$T/server/conn.h"
python3 "$T/check.py" "$T/server" >"$T/planted.txt" && { echo "FAIL: the planted cycle conn.h -> web.h was not reported"; exit 1; }
grep -q 'include cycle: .*conn.h -> web.h\|include cycle: .*web.h -> conn.h' "$T/planted.txt" || { cat "$T/planted.txt"; exit 1; }
python3 "$T/check.py" "$SRC/server"
