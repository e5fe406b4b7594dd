#!/usr/bin/env bash
# blush-client loadtest across a server restart: blushd is killed (SIGKILL)
# in the middle of the measurement window and started again on the same
# port. The load generator must finish with its JSON, count the reconnects,
# time each client's reconnect gap, and keep the fresh instance's seq-0
# frame out of the drop count (docs/CLIENT.md "Frames dropped": with the
# old rule, 0 -> N counted N-1 drops per viewer, about as many as it
# received). $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
OUT=$(mktemp -d "${TMPDIR:-/tmp}/blush-lt-XXXXXX")
SP=
LP=
cleanup() {
    [ -n "$LP" ] && kill "$LP" 2>/dev/null || true
    [ -n "$SP" ] && kill -9 "$SP" 2>/dev/null || true
    rm -rf "$OUT"
}
trap cleanup EXIT
mkdir -p "$OUT/subjects"
"$BIN/blush" synth --out "$OUT/synth" --size 64 >/dev/null 2>&1
cp "$OUT/synth/subject.exr" "$OUT/subjects/t.exr"

"$BIN/blushd" --subjects "$OUT/subjects" --listen 127.0.0.1:0 --port-file "$OUT/port" 2>"$OUT/blushd1.log" &
SP=$!
for _ in $(seq 100); do [ -s "$OUT/port" ] && break; sleep 0.05; done
PORT=$(cat "$OUT/port")

"$BIN/blush-client" --connect "127.0.0.1:$PORT" loadtest t/lt --viewers 4 --rate 30 --warmup 0.5 --duration 4 \
    >"$OUT/lt.json" 2>"$OUT/lt.err" &
LP=$!
sleep 2.5   # setup (~0.2 s) + warmup: well inside the window
kill -9 "$SP"
wait "$SP" 2>/dev/null || true
"$BIN/blushd" --subjects "$OUT/subjects" --listen "127.0.0.1:$PORT" 2>"$OUT/blushd2.log" &
SP=$!
rc=0
wait "$LP" || rc=$?
LP=
[ "$rc" -eq 0 ] || { cat "$OUT/lt.err" "$OUT/lt.json"; echo "FAIL: loadtest exited $rc"; exit 1; }

python3 - "$OUT/lt.json" <<'PY' || { cat "$OUT/lt.json"; exit 1; }
import json, sys
d = json.load(open(sys.argv[1]))
fr, rg, v = d["frames"], d["reconnect_gap_ms"], d["viewers"]
def need(cond, what):
    if not cond:
        print("FAIL:", what); sys.exit(1)
need(d["reconnects"] >= 5, "every client (1 operator, 4 viewers) reconnected: %d" % d["reconnects"])
kinds = sorted(c["kind"] for c in rg["per_client"])
need(kinds == ["operator"] + ["viewer"] * 4, "one reconnect gap entry per client: %s" % kinds)
for c in rg["per_client"]:
    need(c["losses"] >= 1 and c["gaps"] and all(g is not None and 0 < g < 3000 for g in c["gaps"]),
         "client %d has a finite reconnect gap: %s" % (c["client"], c["gaps"]))
need(rg["n"] >= 5 and rg["max"] >= max(g for c in rg["per_client"] for g in c["gaps"]), "reconnect_gap_ms n/max")
# The outage is visible as the largest interval between frames.
need(len(v["max_frame_gap_ms_per_viewer"]) == 4, "per-viewer frame gaps")
need(v["max_frame_gap_ms"] >= min(c["gaps"][0] for c in rg["per_client"] if c["kind"] == "viewer") * 0.5,
     "max_frame_gap_ms %.1f covers the outage" % v["max_frame_gap_ms"])
# States made during the outage are counted apart; ordinary drops stay few.
need(fr["dropped_across_reconnect"] >= 1, "dropped_across_reconnect %d" % fr["dropped_across_reconnect"])
need(fr["dropped"] < fr["received"] / 4, "dropped %d of %d received" % (fr["dropped"], fr["received"]))
print("ok: reconnects %d, gap max %.0f ms, dropped %d (+%d across the reconnect) of %d frames" %
      (d["reconnects"], rg["max"], fr["dropped"], fr["dropped_across_reconnect"], fr["received"]))
PY
