#!/usr/bin/env bash
# Builds the libFuzzer targets of tests/fuzz with clang (ASan + UBSan, into ./build-fuzz) and runs
# each on its seed corpus for FUZZ_SECONDS (default 60) under -rss_limit_mb=2048, two at a time.
# New corpus entries go to a scratch directory, never into the repository. A crash, a sanitizer
# report, a leak or an input over the memory limit fails the script; the input that caused it is
# kept in build-fuzz/findings/ and printed (add it to the corpus and a regression test).
# Usage: scripts/fuzz.sh [TARGET...]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh fuzz
seconds=${FUZZ_SECONDS:-60}
flags="-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g -O1"
cmake -S . -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_CXX_FLAGS="$flags" \
  -DDELTAVOL_FUZZ=ON -DDELTAVOL_BUILD_TESTS=OFF -DDELTAVOL_BUILD_BENCH=OFF >/dev/null
cmake --build build-fuzz --parallel "$(nproc)" --target fuzz_targets
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  for d in tests/fuzz/corpus/*/; do targets+=("$(basename "$d")"); done
fi
findings=build-fuzz/findings
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
mkdir -p "$findings"
run_one() {
  local t=$1
  mkdir -p "$scratch/$t"
  if UBSAN_OPTIONS=print_stacktrace=1 "build-fuzz/tests/fuzz/$t" -max_total_time="$seconds" \
       -rss_limit_mb=2048 -timeout=20 -print_final_stats=1 -artifact_prefix="$findings/$t-" \
       "$scratch/$t" "tests/fuzz/corpus/$t" >"$scratch/$t.log" 2>&1; then
    echo "fuzz: $t clean: $(grep -m1 -o 'stat::number_of_executed_units: *[0-9]*' "$scratch/$t.log" | grep -o '[0-9]*$') runs in ${seconds} s"
  else
    echo "fuzz: $t FAILED"; tail -40 "$scratch/$t.log"; ls "$findings/$t-"* 2>/dev/null
    return 1
  fi
}
status=0
pids=()
for t in "${targets[@]}"; do
  run_one "$t" &
  pids+=($!)
  if [ ${#pids[@]} -ge "$(nproc)" ]; then wait "${pids[0]}" || status=1; pids=("${pids[@]:1}"); fi
done
for p in "${pids[@]}"; do wait "$p" || status=1; done
exit $status
