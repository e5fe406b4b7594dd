#!/usr/bin/env bash
# blush-client loadtest: first a short clean run (its one-line verdict on
# stderr, the size and fps in force instead of "0x0" and 0, states skipped
# by latest-wins apart from real losses, every viewer with the final
# state, and every JSON field named in docs/CLIENT.md); then across a
# server restart: blushd is killed (SIGKILL) in the middle of the
# measurement window and started again on the same port. The load
# generator must finish with its JSON, count the reconnects, time each
# client's reconnect gap, keep the fresh instance's seq-0 frame out of the
# skip count (docs/CLIENT.md "States skipped by latest-wins": with the old
# rule, 0 -> N counted N-1 skips per viewer, about as many as it received),
# and still deliver the final state. $1 = build bin dir, $2 = source root.
set -euo pipefail
BIN=$1
SRC=$2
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

"$BIN/blush-client" --connect "127.0.0.1:$PORT" loadtest t/clean --viewers 3 --rate 30 --warmup 0.3 --duration 1 \
    --server-pid "$SP" >"$OUT/clean.json" 2>"$OUT/clean.err" || { cat "$OUT/clean.err"; echo "FAIL: clean loadtest"; exit 1; }
python3 - "$OUT/clean.json" "$OUT/clean.err" "$SRC/docs/CLIENT.md" <<'PY' || { cat "$OUT/clean.json" "$OUT/clean.err"; exit 1; }
import json, re, sys
d = json.load(open(sys.argv[1]))
err = open(sys.argv[2]).read()
doc = open(sys.argv[3]).read()
def need(cond, what):
    if not cond:
        print("FAIL:", what); sys.exit(1)
c, fr = d["config"], d["frames"]
need(c["size"] == "64x64" and c["size_asked"] == "0x0", "size in force %s, asked %s" % (c["size"], c["size_asked"]))
need(c["fps"] == 60 and c["fps_asked"] == 0, "fps in force %s, asked %s" % (c["fps"], c["fps_asked"]))
need("dropped" not in fr and "dropped_fraction" not in fr, "frames still says dropped: %s" % fr)
need(fr["lost"] == 0 and fr["bad_size"] == 0 and fr["final_state_missing"] == 0, "real losses on a clean run: %s" % fr)
need(fr["skipped_latest_wins"] >= 0 and fr["received"] > 0, "frames: %s" % fr)
line = [l for l in err.splitlines() if l.startswith("blush-client loadtest: ")]
need(len(line) == 1, "one verdict line on stderr: %s" % err)
v = line[0]
need(v.startswith("blush-client loadtest: ok: 3 viewers of 64x64 hemoglobin at "), "verdict: %s" % v)
for part in ("end-to-end p50 ", " p99 ", "server CPU ", "client ", "% of states skipped by latest-wins", "0 errors", "0 lost"):
    need(part in v, "verdict has %r: %s" % (part, v))
# Every field of the report is named in docs/CLIENT.md (error codes and
# stage names are values, listed there too).
def keys(o, path):
    if isinstance(o, dict):
        for k, x in o.items():
            yield path + [k]
            if path[-1:] != ["errors"]:
                yield from keys(x, path + [k])
    elif isinstance(o, list):
        for x in o:
            yield from keys(x, path)
missing = sorted({p[-1] for p in keys(d, []) if "`%s`" % p[-1] not in doc and '"%s"' % p[-1] not in doc})
need(not missing, "fields not documented in docs/CLIENT.md: %s" % missing)
print("ok: clean run: %s" % v)
PY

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
# States made during the outage are counted apart; ordinary skips stay few.
need(fr["skipped_across_reconnect"] >= 1, "skipped_across_reconnect %d" % fr["skipped_across_reconnect"])
need(fr["skipped_latest_wins"] < fr["received"] / 4, "skipped %d of %d received" % (fr["skipped_latest_wins"], fr["received"]))
# After the restart every viewer still gets the operators' last state.
need(fr["final_state_missing"] == 0 and fr["lost"] == 0, "losses after the restart: %s" % fr)
print("ok: reconnects %d, gap max %.0f ms, skipped %d (+%d across the reconnect) of %d frames, none lost" %
      (d["reconnects"], rg["max"], fr["skipped_latest_wins"], fr["skipped_across_reconnect"], fr["received"]))
PY
grep -q "^blush-client loadtest: PROBLEMS: .*: [0-9]* reconnects$" "$OUT/lt.err" ||
    { cat "$OUT/lt.err"; echo "FAIL: the verdict does not name the reconnects"; exit 1; }
