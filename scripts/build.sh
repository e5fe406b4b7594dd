#!/usr/bin/env bash
# Installs what is missing and builds Blush into build/ (Release).
# BLUSH_BUILD_DIR, BLUSH_CMAKE_ARGS override the folder and add options.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/install-deps.sh"
dir="${BLUSH_BUILD_DIR:-$root/build}"
# shellcheck disable=SC2086
cmake -S "$root" -B "$dir" -DCMAKE_BUILD_TYPE=Release ${BLUSH_CMAKE_ARGS:-} >/dev/null
cmake --build "$dir" -j"$(nproc)"
