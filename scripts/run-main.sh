#!/usr/bin/env bash
# Quick start, command 1: install what is missing, build, and run the main job on the sample the
# project ships (examples/bracket): inspect the reference mesh and the scan's deviation from it.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
build/client/cli/deltavol inspect --mesh examples/bracket/ref.stl --scan examples/bracket/scan.xyz
