#!/usr/bin/env bash
# The main job: set up, build, synthesise a demo subject, evaluate a few
# emotions offline (maps + albedo previews as PNG), then serve the subject
# with blushd and stream it to blush-client along a bundled timeline.
# Idempotent: re-running rebuilds incrementally and rewrites out/demo/.
#   run-demo.sh            the timeline drives the served rig
#   run-demo.sh livelink   the second mode: a Live Link Face recording is
#                          replayed over UDP into the served rig (the face
#                          moves and blushes by itself)
#   run-demo.sh capture    the third mode: a portrait from data/portraits/
#                          ($BLUSH_DEMO_PORTRAIT) becomes a subject, its own
#                          neutral on the demo's expressions, is served and
#                          played along the timeline
# Environment: BLUSH_BUILD_DIR, BLUSH_CMAKE_ARGS (scripts/build.sh: where to
# build and with which options; the demo runs the programs built there),
# BLUSH_DEMO_OUT (out/demo), BLUSH_DEMO_SIZE (512) and scripts/demo.sh's.
set -euo pipefail
mode=${1:-timeline}
case "$mode" in timeline|livelink|capture) ;; *) echo "usage: run-demo.sh [timeline|livelink|capture]" >&2; exit 2 ;; esac
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/build.sh"
# The programs of the build build.sh just made (BLUSH_BUILD_DIR, as there;
# made absolute, because demo.sh is handed the folder).
bin="$(cd "${BLUSH_BUILD_DIR:-$root/build}" && pwd)/bin"
out="${BLUSH_DEMO_OUT:-$root/out/demo}"
subj="$out/synth"
mkdir -p "$out/subjects"
# One subject for both halves: demo.sh serves subjects/demo.exr.
if [ ! -f "$out/subjects/demo.exr" ]; then
  "$bin/blush" synth --out "$subj" --size "${BLUSH_DEMO_SIZE:-512}"
  cp "$subj/subject.exr" "$out/subjects/demo.exr.part"
  mv "$out/subjects/demo.exr.part" "$out/subjects/demo.exr"
fi
"$bin/blush" info "$out/subjects/demo.exr"
for state in neutral:"" happiness:"--set happiness=1" anger:"--set anger=0.8 --global-scale 1.27" \
             fear:"--set fear=1 --global-scale 0.81" exercise:"--set exercise=1" alcohol:"--set alcohol=1"; do
  name="${state%%:*}"
  args="${state#*:}"
  # shellcheck disable=SC2086
  "$bin/blush" eval "$out/subjects/demo.exr" $args --out "$out/$name.exr" --preview "$out/$name.png" \
    --albedo "$out/${name}_albedo.exr" --albedo-preview "$out/${name}_albedo.png"
  echo "blush demo: $out/$name.png, $out/${name}_albedo.png"
done
# The picture a person looks at: the paper's figure 1 from the renderer
# (eyes and mouth, 4x MSAA, Neutral tone map), when this build has one.
if "$bin/blush" render "$out/subjects/demo.exr" --heads 5 --out "$out/five_heads.png" 2>/dev/null; then
  echo "blush demo: $out/five_heads.png"
fi
# capture mode: the portrait to maps (blush capture), onto the demo's
# expressions (blush transfer), served as subjects/actor.exr.
rig=demo/demo
if [ "$mode" = capture ]; then
  portrait="${BLUSH_DEMO_PORTRAIT:-$root/data/portraits/obama_face.jpg}"
  side=$("$bin/blush" info "$out/subjects/demo.exr" | sed -n 's/^  neutral *\([0-9]*\)x.*/\1/p')
  "$bin/blush" capture "$portrait" --out "$out/actor_neutral.exr" --size "$side" --preview "$out/actor_capture.png"
  "$bin/blush" transfer "$out/subjects/demo.exr" --neutral "$out/actor_neutral.exr" --name actor \
    --out "$out/subjects/actor.exr"
  echo "blush demo: $out/actor_capture.png (the portrait and its captured albedo), subjects/actor.exr"
  rig=actor/demo
  mode=timeline
fi
if [ -x "$root/scripts/demo.sh" ] && [ -x "$bin/blushd" ] && [ -x "$bin/blush-client" ]; then
  BLUSH_BIN="$bin" BLUSH_DEMO_OUT="$out" BLUSH_DEMO_MODE="$mode" BLUSH_DEMO_RIG="$rig" bash "$root/scripts/demo.sh"
fi
