#!/usr/bin/env bash
# Installs missing dependencies, then configures and builds deltavol (Release) into ./build.
# DELTAVOL_WERROR=ON (set by .ci/run) treats compiler warnings as errors.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/install-deps.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DDELTAVOL_WERROR="${DELTAVOL_WERROR:-OFF}"
cmake --build build --parallel "$(nproc)"
