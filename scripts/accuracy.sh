#!/usr/bin/env bash
# Regenerates the tables of docs/accuracy.md: every generated case (deltavol synth, default noise
# and outliers) and, when present, the shared samples, run with the default offset and with
# --offset paper; prints markdown rows. Usage: scripts/accuracy.sh [SAMPLES_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=build/client/cli/deltavol
pose_tool=build/tests/truth_at_pose  # the truth at the pose the pipeline found
samples="${1:-../shared/samples}"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

row() {  # name dir truth-key
  local name="$1" dir="$2" key="$3"
  local cells="" pose_cell=" n/a |"
  for mode in default paper; do
    local extra=""
    [ "$mode" = paper ] && extra="--offset paper"
    "$bin" run --mesh "$dir/ref.stl" --scan "$dir/scan.ply" --out "$work/out-$mode" $extra \
      >/dev/null 2>&1 || true
    cells+=$(/usr/bin/python3 - "$dir/gt.json" "$work/out-$mode/report.json" "$key" <<'PY'
import json, sys
gt = json.load(open(sys.argv[1]))
try:
    r = json.load(open(sys.argv[2]))
except Exception:
    print(" failed | |", end=""); sys.exit()
key = sys.argv[3]
truth = gt[key] if key in gt else gt.get("delta_volume_mm3", 0)
if key == "excess":
    truth = sum(b["volume_vs_ref_mm3"] for b in gt["bumps"])
    got = r["total_excess_volume_mm3"]
else:
    got = r["total_volume_mm3"]
regions = r["regions"] if key != "excess" else r["excess_regions"]
bad = [x for x in regions if not x.get("valid", x.get("closed", False))]
err = "exact" if truth == 0 and got == 0 else ("%+.2f %%" % (100 * (got - truth) / truth) if truth else "%.3f" % got)
flag = ", shell flagged" if bad else ""
print(f" {got:.3f} | {err}{flag} |", end="")
PY
)
    if [ "$mode" = default ]; then
      # The truth again with the scan placed by the pose found (symmetric parts: docs/accuracy.md).
      pose_cell=$(/usr/bin/python3 - "$dir" "$work/out-$mode/report.json" "$key" "$pose_tool" <<'PY'
import json, subprocess, sys
d, rep, key, tool = sys.argv[1:5]
gt = json.load(open(d + "/gt.json"))
try:
    r = json.load(open(rep))
    out = json.loads(subprocess.run([tool, d, rep], check=True, capture_output=True,
                                    text=True).stdout)
except Exception:
    print(" n/a |", end=""); sys.exit()
if key == "excess":
    truth, got = out["excess_volume_vs_ref_at_found_pose_mm3"], r["total_excess_volume_mm3"]
else:
    truth, got = out["delta_volume_vs_ref_at_found_pose_mm3"], r["total_volume_mm3"]
print(" exact |" if truth == 0 and got == 0 else
      (f" {truth:.3f}: {100 * (got - truth) / truth:+.2f} % |" if truth else " n/a |"), end="")
PY
)
    fi
    rm -f "$work/out-$mode/report.json"
  done
  cells+="$pose_cell"
  /usr/bin/python3 - "$dir/gt.json" "$name" "$cells" "$key" <<'PY'
import json, sys
gt = json.load(open(sys.argv[1])); key = sys.argv[4]
truth = sum(b["volume_vs_ref_mm3"] for b in gt["bumps"]) if key == "excess" else gt.get(key, gt.get("delta_volume_mm3", 0))
print(f"| {sys.argv[2]} | {truth:.3f} |{sys.argv[3]}")
PY
}

synth() {  # name args...
  local name="$1"; shift
  "$bin" synth --out "$work/case" "$@" >/dev/null 2>&1
  row "$name" "$work/case" "$([ "$name" != "${name%excess*}" ] && echo excess || echo delta_volume_vs_ref_mm3)"
  rm -rf "$work/case"
}

echo "| case | true mm^3 | default | error | \`--offset paper\` | error | default vs the truth at its pose |"
echo "|---|---|---|---|---|---|---|"
synth "sphere, 0.5 mm edges, seed 1" --part sphere --max-edge-mm 0.5 --seed 1
synth "cylinder, 0.5 mm edges, seed 1" --part cylinder --max-edge-mm 0.5 --seed 1
synth "box, 0.5 mm edges, seed 1" --part box --max-edge-mm 0.5 --seed 1
synth "cylinder, two dents, seed 5" --part cylinder --max-edge-mm 0.5 --dents 2 --seed 5
synth "box, 2 triangles per face (CAD), seed 6" --part box --seed 6
synth "sphere, pose up to 180 deg / 1 m, seed 7" --part sphere --max-edge-mm 0.5 --seed 7 \
  --max-angle-deg 180 --max-translation-mm 1000
synth "cylinder, undamaged, seed 8" --part cylinder --max-edge-mm 0.5 --dents 0 --seed 8
synth "box, 0.5 mm edges, a bump (excess), seed 12" --part box --max-edge-mm 0.5 --dents 0 \
  --bumps 1 --seed 12
for seed in 13 14 15; do
  synth "box, 0.5 mm edges, chip across the top edge, seed $seed" --part box --max-edge-mm 0.5 \
    --dent-on-edge --seed "$seed"
done
synth "box, 2 triangles per face (CAD), chip across the top edge, seed 16" --part box \
  --dent-on-edge --seed 16
synth "cylinder, CAD tessellation (side of 52 mm strips), seed 17" --part cylinder --seed 17
synth "sphere, CAD tessellation, seed 18" --part sphere --seed 18
for s in block flange rotor; do
  [ -f "$samples/$s/gt.json" ] || continue
  key=$(/usr/bin/python3 -c "import json,sys; g=json.load(open('$samples/$s/gt.json')); print('delta_volume_vs_ref_mm3' if 'delta_volume_vs_ref_mm3' in g else 'delta_volume_mm3')")
  row "sample $s" "$samples/$s" "$key"
done
