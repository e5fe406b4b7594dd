#!/usr/bin/env bash
# Regenerates the seed corpus of tests/fuzz/corpus/fuzz_subject: small valid
# subject files of several shapes, plus truncated and bit-flipped copies.
# Usage: scripts/make-fuzz-corpus.sh [BIN_DIR]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bin="${1:-$root/build/bin}"
out="$root/tests/fuzz/corpus/fuzz_subject"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
mkdir -p "$out"
i=0
for size in 32 40; do
  "$bin/blush" synth --out "$tmp/s$size" --size "$size" --seed "$size" >/dev/null
  cp "$tmp/s$size/subject.exr" "$out/valid_$size.exr"
  cp "$tmp/s$size/neutral.exr" "$out/map_$size.exr"
done
"$bin/blush" build --neutral "$tmp/s32/neutral.exr" --target anger="$tmp/s32/targets/anger.exr" \
  --basis-size full --radius 1 --out "$tmp/full.exr" >/dev/null
cp "$tmp/full.exr" "$out/full_32.exr"
"$bin/blush" build --neutral "$tmp/s40/neutral.exr" --out "$tmp/nobasis.exr" >/dev/null
cp "$tmp/nobasis.exr" "$out/nobasis_40.exr"
# Truncations and flips of one valid file, deterministic.
src="$out/valid_32.exr"
len=$(stat -c %s "$src")
for cut in 4 8 64 200 $((len / 2)) $((len - 10)); do
  head -c "$cut" "$src" > "$out/trunc_$cut.exr"
done
for off in 12 40 100 300 $((len / 3)) $((len - 40)); do
  python3 - "$src" "$out/flip_$off.exr" "$off" <<'PY'
import sys
data = bytearray(open(sys.argv[1], 'rb').read())
off = int(sys.argv[3]) % len(data)
data[off] ^= 0x5A
open(sys.argv[2], 'wb').write(bytes(data))
PY
done
echo "wrote $(ls "$out" | wc -l) corpus files to $out"
