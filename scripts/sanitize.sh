#!/usr/bin/env bash
# The whole unit test suite once under AddressSanitizer (with leak checks) and
# UndefinedBehaviorSanitizer (gcc), in ./build-asan. Not part of .ci/run: it took 34 minutes on
# 2 cores (build 22, tests 12; session 13: 240 tests clean, the PLY address-space-cap test
# skipped). Any report fails the test that caused it (halt_on_error / abort_on_error), so the
# script fails. deploy_check is left out: sanitized binaries need libasan and libubsan, which the
# Dockerfile's runtime stage rightly lacks.
# Usage: scripts/sanitize.sh [ctest options...]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
flags="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g -O1"
cmake -S . -B build-asan -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_FLAGS="$flags" \
  -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" -DDELTAVOL_BUILD_BENCH=OFF >/dev/null
cmake --build build-asan --parallel "$(nproc)"
export ASAN_OPTIONS=abort_on_error=1:detect_leaks=1:strict_string_checks=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
ctest --test-dir build-asan --output-on-failure --parallel "$(nproc)" --timeout 1800 \
  -E '^deploy_check$' "$@"
