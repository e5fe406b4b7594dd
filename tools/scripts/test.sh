#!/usr/bin/env bash
# The whole test suite, as CI runs it: a warnings-as-errors Release build
# under ctest, then the same suite under ASan+UBSan.
# BLUSH_TEST_SANITIZE=0 skips the sanitizer pass (for quick local runs).
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
bash "$root/tools/scripts/install-deps.sh"
jobs="$(nproc)"

cmake -S "$root" -B "$root/build" -DCMAKE_BUILD_TYPE=Release -DBLUSH_WERROR=ON >/dev/null
cmake --build "$root/build" -j"$jobs"
ctest --test-dir "$root/build" --output-on-failure -j"$jobs"

if [ "${BLUSH_TEST_SANITIZE:-1}" != 0 ]; then
  cmake -S "$root" -B "$root/build-asan" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DBLUSH_WERROR=ON -DBLUSH_SANITIZE=ON >/dev/null
  cmake --build "$root/build-asan" -j"$jobs"
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir "$root/build-asan" --output-on-failure -j"$jobs" -LE benchmark
fi
