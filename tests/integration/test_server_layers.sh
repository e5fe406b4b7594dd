#!/usr/bin/env bash
# The include graph and the call graph of server/: every file sits in one
# layer, in this order from the bottom up; a file may include headers of
# its own layer or lower ones, never a higher one, and the headers include
# each other without a cycle. From other folders only their one public
# header may be included (rig.h, face.h, wire.h, rnd.h). The same holds for
# calls: `nm` on the build's server objects tells which global symbols each
# file defines and which it needs; a file that needs a symbol defined in a
# higher layer calls upwards (it must be handed a pointer instead), and the
# files call each other without a cycle. Both graphs are printed, one edge
# a line, for docs/ARCHITECTURE.md. A new server file must be given a layer
# here (the test fails for a file it does not know).
# $1 = build bin dir (its ../server/CMakeFiles holds the objects), $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
T=$(mktemp -d "${TMPDIR:-/tmp}/blush-layers-XXXXXX")
trap 'rm -rf "$T"' EXIT
cat >"$T/check.py" <<'PY'
import os, re, sys
d = sys.argv[1]
order = ["net", "limits", "jobs", "subjects", "conn", "web", "streams", "send", "bus", "session", "server", "main"]
layer = {
    # net: log, clock, HOST:PORT, port files; the counters every layer bumps.
    "net.h": "net", "net.c": "net", "counters.h": "net", "counters.c": "net",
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
    # streams: rigs, products, scheduling, the frame job, and srv_server,
    # the loop's shared state; encodings and the emotion table.
    "streams.h": "streams", "rigs.c": "streams", "frame_work.c": "streams",
    "encode.h": "streams", "encode.c": "streams",
    "emotion.h": "streams", "emotion.c": "streams",
    # ... and the Live Link curve pipeline (clamps, --curve-map).
    "llcurves.h": "streams", "llcurves.c": "streams",
    # send: a stream's frame written to its connection; the rigs are
    # handed srv_frame_send as srv_server.send_frame, never call it.
    "frame_send.h": "send", "frame_send.c": "send",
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

# The call graph, from the objects the build made (nm -P: a global symbol
# a file defines has an upper-case type, one it needs "U"). Symbols from
# other folders (wire, rig, libuv, libc) are no server file's and are left
# out. Run as: calls.py CHECK_PY OBJDIR..., objects named <file>.c.o; the
# layer table is check.py's, read from it so there is one.
cat >"$T/calls.py" <<'PY'
import os, subprocess, sys
src = open(sys.argv[1], encoding="utf-8").read()
exec(src[:src.index("public = ")])   # order, layer
rank = {n: i for i, n in enumerate(order)}
defs, needs, fail = {}, {}, 0
objs = []
for d in sys.argv[2:]:
    objs += [os.path.join(d, f) for f in sorted(os.listdir(d)) if f.endswith(".c.o")]
if not objs:
    print("no server objects in " + " ".join(sys.argv[2:]) + ": build blushd first"); sys.exit(1)
for o in objs:
    f = os.path.basename(o)[:-2]
    if f not in layer:
        print(f"server/{f}: no layer assigned in test_server_layers.sh"); fail = 1; continue
    out = subprocess.run(["nm", "-P", o], capture_output=True, text=True, check=True).stdout
    for line in out.splitlines():
        p = line.split()
        if len(p) < 2: continue
        sym, t = p[0], p[1]
        if t == "U": needs.setdefault(f, set()).add(sym)
        elif t.isupper() and t not in "NW": defs.setdefault(sym, f)
edges = {}
for f in sorted(needs):
    if f not in layer: continue
    for sym in sorted(needs[f]):
        g = defs.get(sym)
        if g is None or g == f: continue
        edges.setdefault((f, g), []).append(sym)
        if rank[layer[g]] > rank[layer[f]]:
            print(f"server/{f} ({layer[f]}) calls {sym}, defined in server/{g} ({layer[g]}): an upward call")
            fail = 1
# Cycles among files (depth-first, colours), within one layer too.
graph = {}
for (a, b) in edges: graph.setdefault(a, []).append(b)
state = {}
def visit(n, path):
    global fail
    state[n] = 1
    for m in sorted(graph.get(n, [])):
        if state.get(m) == 1:
            loop = path + [n]
            print("call cycle: " + " -> ".join(loop[loop.index(m):] + [m])); fail = 1
        elif not state.get(m): visit(m, path + [n])
    state[n] = 2
for n in sorted(graph):
    if not state.get(n): visit(n, [])
for (a, b), syms in sorted(edges.items()):
    more = f" (+{len(syms) - 3} more)" if len(syms) > 3 else ""
    print(f"  {a} [{layer[a]}] calls {b} [{layer[b]}]: {', '.join(syms[:3])}{more}")
print(f"{len(objs)} objects, {len(edges)} file-to-file calls: " + ("FAIL" if fail else "no cycle, no upward call"))
sys.exit(fail)
PY
OBJ="$BIN/../server/CMakeFiles"
[ -d "$OBJ/srv.dir" ] || { echo "FAIL: no $OBJ/srv.dir: the server's objects are not built"; exit 1; }
# A planted upward call must be reported: rigs.c's object linked (ld -r)
# with a few lines that call srv_frame_send (send layer) and
# srv_metrics_start (server layer) by name, in a copy of the objects. The
# checker must name caller, callee and both layers, and the circle
# rigs.c -> frame_send.c -> rigs.c that the first call closes.
rm -rf "$T/obj"
mkdir -p "$T/obj"
cp "$OBJ"/srv.dir/*.c.o "$OBJ"/blushd.dir/main.c.o "$T/obj/"
cat >"$T/planted.c" <<'EOF'
int srv_frame_send(void *c, void *st, void *f);
int srv_metrics_start(void *srv, const char *hostport, char *err, unsigned long errlen);
int planted_upward_calls(void *c) { return srv_frame_send(c, c, c) + srv_metrics_start(c, "", 0, 0); }
EOF
${CC:-cc} -c -o "$T/planted.o" "$T/planted.c"
ld -r -o "$T/obj/rigs.c.o" "$OBJ/srv.dir/rigs.c.o" "$T/planted.o"
if python3 "$T/calls.py" "$T/check.py" "$T/obj" >"$T/planted-calls.txt"; then
    cat "$T/planted-calls.txt"; echo "FAIL: the planted upward calls from rigs.c were not reported"; exit 1
fi
for want in "server/rigs.c (streams) calls srv_frame_send, defined in server/frame_send.c (send): an upward call" \
            "server/rigs.c (streams) calls srv_metrics_start, defined in server/metrics.c (server): an upward call"; do
    grep -qF "$want" "$T/planted-calls.txt" || { cat "$T/planted-calls.txt"; echo "FAIL: not reported: $want"; exit 1; }
done
grep -qE "^call cycle: (rigs\.c -> frame_send\.c -> rigs\.c|frame_send\.c -> rigs\.c -> frame_send\.c)$" "$T/planted-calls.txt" ||
    { cat "$T/planted-calls.txt"; echo "FAIL: the circle rigs.c -> frame_send.c -> rigs.c was not reported"; exit 1; }
echo "planted in a copy of rigs.c.o (calls to srv_frame_send and srv_metrics_start), reported:"
grep -E "upward call|call cycle|objects," "$T/planted-calls.txt" | sed 's/^/  /'
# The real tree: includes, then calls.
python3 "$T/check.py" "$SRC/server"
python3 "$T/calls.py" "$T/check.py" "$OBJ/srv.dir" "$OBJ/blushd.dir"
