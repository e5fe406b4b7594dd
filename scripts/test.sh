#!/usr/bin/env bash
# The whole test suite, as CI runs it (after the demo: .ci/run): a
# warnings-as-errors Release build under ctest, then the same suite under
# ASan+UBSan, then the server tests under TSan.
# BLUSH_TEST_SANITIZE=0 skips the sanitizer passes (for quick local runs);
# BLUSH_TEST_TSAN=0 skips only the TSan one.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/install-deps.sh"
jobs="$(nproc)"

cmake -S "$root" -B "$root/build" -DCMAKE_BUILD_TYPE=Release -DBLUSH_WERROR=ON >/dev/null
cmake --build "$root/build" -j"$jobs"
ctest --test-dir "$root/build" --output-on-failure -j"$jobs"

# A short coverage-guided run of every libFuzzer target (clang is installed
# by install-deps.sh); new crashes fail the run. BLUSH_FUZZ_SECONDS=0 skips.
fuzz_seconds="${BLUSH_FUZZ_SECONDS:-20}"
if [ "$fuzz_seconds" != 0 ] && command -v clang >/dev/null; then
  CC=clang CXX=clang++ cmake -S "$root" -B "$root/build-fuzz" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DBLUSH_FUZZ=ON >/dev/null
  cmake --build "$root/build-fuzz" -j"$jobs" --target fuzz_targets
  for f in "$root"/build-fuzz/tests/fuzz_*; do
    name="$(basename "$f")"
    work="$root/build-fuzz/corpus-$name"
    mkdir -p "$work"
    echo "fuzz: $name for ${fuzz_seconds}s"
    "$f" -max_total_time="$fuzz_seconds" -rss_limit_mb=2048 -print_final_stats=1 \
      "$work" "$root/tests/fuzz/corpus/$name" 2>&1 | tail -n 4
  done
fi

if [ "${BLUSH_TEST_SANITIZE:-1}" != 0 ]; then
  cmake -S "$root" -B "$root/build-asan" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DBLUSH_WERROR=ON -DBLUSH_SANITIZE=ON >/dev/null
  cmake --build "$root/build-asan" -j"$jobs"
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir "$root/build-asan" --output-on-failure -j"$jobs" -LE benchmark
fi

# The server's tests under ThreadSanitizer: blushd's loop, its job threads
# and its render thread meet in queues and atomics, which ASan cannot check.
# Only what those tests run is built (the programs and four test binaries;
# test_bus: the --bus threads, the bus thread and watchers, meet the loop),
# not the whole tree. No -Werror here: GCC's -Wtsan notes are not findings.
if [ "${BLUSH_TEST_SANITIZE:-1}" != 0 ] && [ "${BLUSH_TEST_TSAN:-1}" != 0 ]; then
  tsan_t0=$(date +%s)
  cmake -S "$root" -B "$root/build-tsan" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DBLUSH_TSAN=ON >/dev/null
  cmake --build "$root/build-tsan" -j"$jobs" --target blushd blush blush-client test_server test_ws test_hostile test_bus
  TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 suppressions=$root/tests/tsan.supp" \
    ctest --test-dir "$root/build-tsan" --output-on-failure -j"$jobs" -R '^test_(server|ws|hostile|bus)$'
  echo "tsan pass: $(( $(date +%s) - tsan_t0 )) s"
fi
