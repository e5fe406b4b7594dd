#!/usr/bin/env bash
# Remote retargeting from a filmed actor, end to end, where the truth is
# known: a Live Link take (a smile rising and falling, then brows down with
# the jaw a little open; 60 frames) drives a served synthetic subject
# (`blush-client play` of the curves; `blush-client record` keeps the
# weights the server's emotion table applied: the source). The same take
# rendered as an image sequence (`blush render --curves`, 256²) is read
# back (`blush infer --take --cue deformation`) and the inferred take
# replayed with `blush-client play` onto another served subject, whose
# applied weights `blush-client watch` saves. Prints the mean absolute
# error of the inferred take and of the replayed rig against the source.
# $1 = the build's bin folder (default build/bin); BLUSH_VIDEO_OUT the
# working folder (default a temporary one, removed after).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
BIN=$(cd "${1:-$root/build/bin}" && pwd)
if [ -n "${BLUSH_VIDEO_OUT:-}" ]; then T=$BLUSH_VIDEO_OUT; mkdir -p "$T"; else
  T=$(mktemp -d "${TMPDIR:-/tmp}/blush-video-XXXXXX"); trap 'kill "${pid:-}" 2>/dev/null || true; rm -rf "$T"' EXIT; fi
cd "$T"
"$BIN/blush" synth --out src --size 64 --seed 3 --quiet >/dev/null
"$BIN/blush" synth --out dst --size 64 --seed 11 --quiet >/dev/null
python3 - <<'PY'
import math
rows = ["Timecode,BlendShapeCount,MouthSmileLeft,MouthSmileRight,CheekSquintLeft,CheekSquintRight,"
        "BrowDownLeft,BrowDownRight,JawOpen"]
for i in range(60):
    s = math.sin(math.pi * i / 29) if i < 30 else 0
    b = math.sin(math.pi * (i - 30) / 29) if i >= 30 else 0
    rows.append("00:00:%02d:%02d,61,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f" % (i // 60, i % 60, s, s, .6 * s, .6 * s, b, b, .3 * b))
open("take.csv", "w").write("\n".join(rows) + "\n")
PY
rm -f frame_*.png
"$BIN/blush" render src/subject.exr --curves take.csv --size 256x256 --out frame.png 2>/dev/null
start=$(date +%s.%N)
"$BIN/blush" infer src/subject.exr 'frame_%06d.png' --take inferred.csv --cue deformation --quiet
echo "infer: $(python3 -c "import sys; print('%.0f ms a frame' % ((float(sys.argv[2]) - float(sys.argv[1])) * 1000 / 60))" "$start" "$(date +%s.%N)") (this machine, with the model load)"
mkdir -p subj && cp src/subject.exr subj/src.exr && cp dst/subject.exr subj/dst.exr
rm -f port
"$BIN/blushd" --subjects subj --listen 127.0.0.1:0 --port-file port 2>blushd.log &
pid=$!
for _ in $(seq 300); do [ -s port ] && break; sleep 0.1; done
C=(--connect "127.0.0.1:$(cat port)")
# The source: the take's curves on src/a, the applied weights recorded
# (a quarter speed, so every row is a STATE of its own).
"$BIN/blush-client" "${C[@]}" record src/a --out truth.csv --seconds 7 >/dev/null 2>&1 &
rec=$!
sleep 1
"$BIN/blush-client" "${C[@]}" play take.csv src/a --speed 0.25 --quiet
wait "$rec"
# The inferred take onto another subject, its applied states watched.
rm -rf w
"$BIN/blush-client" "${C[@]}" watch dst/b --content hemoglobin --encoding f16 --size 16x16 --fps 60 --out w \
    --save png --keep-all --duration 9 --quiet >/dev/null 2>&1 &
wat=$!
sleep 1.5
"$BIN/blush-client" "${C[@]}" play inferred.csv dst/b --rate 25 --speed 0.5 --quiet
wait "$wat"
kill "$pid" && wait "$pid" 2>/dev/null || true
pid=
python3 - truth.csv inferred.csv w/index.csv <<'PY'
import csv, sys
truth = list(csv.DictReader(open(sys.argv[1])))
names = [k[6:] for k in truth[0] if k.startswith("state_")]
inf = list(csv.DictReader(l for l in open(sys.argv[2]) if not l.startswith("#")))
n = len(truth)
assert n == 60 and len(inf) == 60, "expected 60 recorded and 60 inferred rows, got %d and %d" % (n, len(inf))
def mae(get):
    per = {b: sum(abs(float(truth[i]["state_" + b]) - get(i, b)) for i in range(n)) / n for b in names}
    return sum(per.values()) / len(per), per
def show(label, r):
    print("%s: MAE %.3f over %d bases and %d frames (%s)" % (label, r[0], len(names), n,
          ", ".join("%s %.3f" % (b, v) for b, v in r[1].items() if v >= 0.0005)))
show("inferred take vs source", mae(lambda i, b: float(inf[i].get(b, 0))))
# Replayed: row i of the inferred take is at i/25 s of its timeline, played
# at half speed; the state the rig applied last by then is compared.
st = []
for r in csv.DictReader(open(sys.argv[3])):
    w = dict(kv.split("=") for kv in r["state"].split())
    st.append((int(r["t_state_ns"]), {b: float(w.get(b, 0)) for b in names}))
t0 = st[1][0]
def replayed(i, b):
    cur = st[1][1]
    for t, w in st[1:]:
        if t <= t0 + (i + 0.5) / 25 / 0.5 * 1e9: cur = w
    return cur[b]
r = mae(replayed)
show("replayed onto dst/b vs source", r)
peak = max(range(n), key=lambda i: float(truth[i]["state_happiness"]))
print("peak happiness: source %.2f, inferred %.2f (frame %d)" % (float(truth[peak]["state_happiness"]),
      float(inf[peak]["happiness"]), peak))
sys.exit(0 if r[0] <= 0.1 else 1)
PY
