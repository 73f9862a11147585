#!/usr/bin/env bash
# Quick start, command 1: install what is missing, build, and run the main job: generate a dented
# part with its ground truth (deltavol synth) and compute its delta volume (deltavol run).
# Results in out/sample/result (delta.stl, region-*.stl, report.json).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
bin=build/client/cli/deltavol
"$bin" synth --part cylinder --size-mm 40 --max-edge-mm 0.5 --seed 7 --out out/sample
"$bin" run --mesh out/sample/ref.stl --scan out/sample/scan.ply --out out/sample/result
echo "ground truth: $(grep '"delta_volume_vs_ref_mm3"' out/sample/gt.json)"
echo "computed:     $(grep '"total_volume_mm3"' out/sample/result/report.json)"
