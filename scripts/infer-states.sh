#!/usr/bin/env bash
# The inverse on rendered frames, where the truth is known: a synthetic
# subject rendered at 768² in six states (neutral, then anger, fear,
# happiness, exercise and alcohol at 0.8), its neutral frame captured and
# made an actor (`blush capture`, then `blush transfer` of the subject's
# basis onto the captured neutral), and each frame read back with `blush
# infer ACTOR FRAME.png`. Prints the colour, deformation and combined
# answers (two largest weights and the global scale) and counts the frames
# whose combined answer names the state with its weight within 0.25.
# $1 = the build's bin folder (default build/bin); BLUSH_SKIN_TYPE (default
# 3); BLUSH_INFER_ARGS more options for infer (e.g. "--reference
# neutral.png": the neutral frame, in the working folder, as the rest
# photo); BLUSH_INFER_OUT the working folder (default a temporary one).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
BIN=$(cd "${1:-$root/build/bin}" && pwd)
if [ -n "${BLUSH_INFER_OUT:-}" ]; then T=$BLUSH_INFER_OUT; mkdir -p "$T"; else
  T=$(mktemp -d "${TMPDIR:-/tmp}/blush-infer-XXXXXX"); trap 'rm -rf "$T"' EXIT; fi
cd "$T"
"$BIN/blush" synth --out syn --size 128 --skin-type "${BLUSH_SKIN_TYPE:-3}" --quiet
"$BIN/blush" render syn/subject.exr --size 768x768 --out neutral.png 2>/dev/null
"$BIN/blush" capture neutral.png --out cap.exr --size 128 --quiet
"$BIN/blush" transfer syn/subject.exr --neutral cap.exr --name actor --out actor.exr >/dev/null
for st in anger fear happiness exercise alcohol; do
  "$BIN/blush" render syn/subject.exr --set "$st=0.8" --size 768x768 --out "$st.png" 2>/dev/null
done
for st in neutral anger fear happiness exercise alcohol; do
  "$BIN/blush" infer actor.exr "$st.png" ${BLUSH_INFER_ARGS:-} --json > "$st.json" 2>/dev/null
done
python3 - <<'PY'
import json
right = 0
for st in ["neutral", "anger", "fear", "happiness", "exercise", "alcohol"]:
    j = json.load(open(st + ".json"))
    def top(d):
        w = d["weights"]
        k = sorted(w, key=lambda x: -w[x])[:2]
        return ", ".join(f"{x} {w[x]:.2f}" for x in k) + f", g {d.get('global_scale', 0):.2f}"
    comb = j["combined"]
    w = comb["weights"]
    if st == "neutral":
        ok = max(w.values()) <= 0.25
    else:
        ok = comb["dominant"] == st and abs(w[st] - 0.8) <= 0.25
    right += ok
    de = j.get("deformation")
    print(f"{st:10s} colour: {top(j['colour'])} | deformation: {top(de) if de else '-'} | "
          f"combined: {top(comb)} {'right' if ok else 'wrong'}")
print(f"{right} of 6 right (the state named, its weight within 0.25)")
PY
