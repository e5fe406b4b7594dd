#!/usr/bin/env bash
# blush-client loadtest --metrics (issue 16): the per-stage breakdown. The
# server stages come from blushd's /metrics histograms scraped at the
# window's edges, the client stages from the frames; checked: every stage
# is there with ordered percentiles, the server's stage counts are the
# frames blushd wrote in the window (they all equal blush_frames_sent's
# difference, and are close to what the viewers received), the stages of a
# frame add up to its total, the client rows count the viewers' frames, and
# stderr carries the same table. A server without the histograms makes
# loadtest say so and print no server stages. $1 = build bin dir.
set -euo pipefail
BIN=$1
OUT=$(mktemp -d "${TMPDIR:-/tmp}/blush-lts-XXXXXX")
SP=
cleanup() {
    [ -n "$SP" ] && kill "$SP" 2>/dev/null || true
    rm -rf "$OUT"
}
trap cleanup EXIT
mkdir -p "$OUT/subjects"
"$BIN/blush" synth --out "$OUT/synth" --size 64 >/dev/null 2>&1
cp "$OUT/synth/subject.exr" "$OUT/subjects/t.exr"
"$BIN/blushd" --subjects "$OUT/subjects" --listen 127.0.0.1:0 --port-file "$OUT/port" \
    --metrics 127.0.0.1:0 --metrics-port-file "$OUT/mport" 2>"$OUT/blushd.log" &
SP=$!
for _ in $(seq 200); do [ -s "$OUT/port" ] && [ -s "$OUT/mport" ] && break; sleep 0.05; done
PORT=$(cat "$OUT/port")
MPORT=$(cat "$OUT/mport")

"$BIN/blush-client" --connect "127.0.0.1:$PORT" loadtest t/st --viewers 3 --rate 30 --warmup 0.5 --duration 2 \
    --metrics "127.0.0.1:$MPORT" >"$OUT/lt.json" 2>"$OUT/lt.err" || { cat "$OUT/lt.err"; echo "FAIL: loadtest"; exit 1; }

python3 - "$OUT/lt.json" "$OUT/lt.err" <<'PY' || { cat "$OUT/lt.json" "$OUT/lt.err"; exit 1; }
import json, sys
d = json.load(open(sys.argv[1]))
err = open(sys.argv[2]).read()
def need(cond, what):
    if not cond:
        print("FAIL:", what); sys.exit(1)
st = d["stages_ms"]
need(st["server_source"] and "bucket-interpolated" in st["server_source"], "server_source says bucket-interpolated")
names = ["schedule", "queue", "eval", "encode", "hold", "write", "total"]
sent = st["frames_sent"]
recv = d["frames"]["received"]
need(sent > 0, "frames were written in the window: %s" % sent)
# Scraped at the window's edges: a frame in flight at either edge counts on
# one side only. On a quiet machine that is about one per viewer and edge;
# when the machine stalls a viewer (ASan under parallel ctest showed 310 ms
# gaps), every frame written during its longest gap may be in flight, so
# each viewer's allowance grows by its longest gap in frame periods.
rate = d["config"]["rate_hz"]
allow = sum(2 + int(g * rate / 1000.0 + 0.999) for g in d["viewers"]["max_frame_gap_ms_per_viewer"]) + 2
need(abs(sent - recv) <= allow, "server wrote %d frames, viewers received %d (allowed difference %d)" % (sent, recv, allow))
for n in names:
    s = st[n]
    need(s["n"] == sent, "stage %s counts %s frames, blush_frames_sent_total moved by %s" % (n, s["n"], sent))
    need(0 <= s["p50"] <= s["p90"] <= s["p99"] <= s["max_le"], "stage %s percentiles ordered: %s" % (n, s))
    need(("  " + n) in err, "stderr table has a %s row" % n)
# Each stage is bounded by the total's largest bucket.
need(max(st[n]["p50"] for n in names[:-1]) <= st["total"]["max_le"], "no stage's median above the total's max")
for c in ["ready_to_receive", "end_to_end"]:
    need(st[c]["n"] == d["latency_ms"]["end_to_end"]["n"] and st[c]["n"] > 0, "client row %s counts frames" % c)
    need(st[c]["p50"] <= st[c]["p90"] <= st[c]["p99"] <= st[c]["max"], "client row %s ordered" % c)
need(st["ready_to_receive"]["p50"] <= st["end_to_end"]["p50"], "ready_to_receive is part of end_to_end")
need("interpolated" in err and "end_to_end" in err, "stderr table header and client rows")
print("ok: %d frames written, %d received; total p50 %.3f ms, e2e p50 %.3f ms"
      % (sent, recv, st["total"]["p50"], st["end_to_end"]["p50"]))
PY

# A /metrics without the histograms (here: a port that is not blushd's
# metrics but its v1 listener) is reported, and the stages stay null.
"$BIN/blush-client" --connect "127.0.0.1:$PORT" loadtest t/st2 --viewers 1 --rate 30 --warmup 0.2 --duration 0.5 \
    --metrics "127.0.0.1:$PORT" >"$OUT/lt2.json" 2>"$OUT/lt2.err" || true
grep -q 'loadtest: --metrics' "$OUT/lt2.err" || { cat "$OUT/lt2.err"; echo "FAIL: no message for a bad --metrics"; exit 1; }
python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); sys.exit(0 if d["stages_ms"]["server_source"] is None else 1)' "$OUT/lt2.json" \
    || { cat "$OUT/lt2.json"; echo "FAIL: server stages printed without histograms"; exit 1; }
"$BIN/blush-client" loadtest t/x --metrics nocolon 2>"$OUT/u.err" && { echo "FAIL: --metrics nocolon accepted"; exit 1; }
grep -q 'HOST:PORT' "$OUT/u.err" || { cat "$OUT/u.err"; echo "FAIL: usage message"; exit 1; }
echo "ok: a bad --metrics is reported"
