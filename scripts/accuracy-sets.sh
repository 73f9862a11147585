#!/usr/bin/env bash
# The held-out, stress and CAD sets of docs/accuracy.md (session 6): generated cases that no
# setting was chosen on, run with `deltavol run` and its defaults (extra options after the set
# name go to `deltavol run`). Prints one line per case and, per set, mean abs / mean / worst
# error. Usage: scripts/accuracy-sets.sh [held|stress|cad|all] [run options...]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${DELTAVOL_BIN:-build/client/cli/deltavol}
which="${1:-all}"
shift || true
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

one() {  # name synth-args...
  local name="$1"; shift
  rm -rf "$work/c" "$work/o"
  "$bin" synth --out "$work/c" "$@" >/dev/null 2>&1
  "$bin" run --mesh "$work/c/ref.stl" --scan "$work/c/scan.ply" --out "$work/o" "${run_args[@]}" \
    >/dev/null 2>&1 || true
  /usr/bin/python3 - "$work/c/gt.json" "$work/o/report.json" "$name" <<'PY'
import json, sys
g = json.load(open(sys.argv[1]))
try:
    r = json.load(open(sys.argv[2]))
except Exception:
    print(f"{sys.argv[3]:14s} FAILED"); sys.exit()
t, v = g["delta_volume_vs_ref_mm3"], r["total_volume_mm3"]
bad = " shell flagged" if any(not x.get("valid", True) for x in r["regions"]) else ""
print(f"{sys.argv[3]:14s} truth {t:9.3f} got {v:9.3f} err {100 * (v - t) / t:+.3f} % "
      f"regions {len(r['regions'])}/{g['regions']}{bad}")
PY
}

summary() {
  /usr/bin/python3 -c '
import re, sys
e = [float(m.group(1)) for l in sys.stdin for m in [re.search(r"err ([-+0-9.]+) %", l)] if m]
print("%s: %d cases, mean abs %.3f %%, mean %+.3f %%, worst %.3f %%" % (sys.argv[1], len(e),
      sum(map(abs, e)) / len(e), sum(e) / len(e), max(map(abs, e))))' "$1"
}

held() {
  for s in 21 22 23; do one "sph$s" --part sphere --max-edge-mm 0.5 --seed $s; done
  for s in 21 22 23; do one "cyl$s" --part cylinder --max-edge-mm 0.5 --seed $s; done
  for s in 21 22; do one "box$s" --part box --max-edge-mm 0.5 --seed $s; done
  one cadbox23 --part box --seed 23
  for s in 21 22; do one "chip$s" --part box --max-edge-mm 0.5 --dent-on-edge --seed $s; done
  one cadchip23 --part box --dent-on-edge --seed 23
  one cyl2d25 --part cylinder --max-edge-mm 0.5 --dents 2 --seed 25
  one cadcyl21 --part cylinder --seed 21
  one cadsph21 --part sphere --seed 21
}

stress() {
  for s in 31 32; do one "sph${s}sp04" --part sphere --max-edge-mm 0.5 --seed $s --spacing-mm 0.4; done
  for s in 31 32; do
    one "cyl${s}small" --part cylinder --max-edge-mm 0.5 --seed $s --dent-radius-mm 3 --dent-depth-mm 0.5
  done
  one box31wide --part box --max-edge-mm 0.5 --seed 31 --dent-radius-mm 10 --dent-depth-mm 1
  one box32noisy --part box --max-edge-mm 0.5 --seed 32 --noise-mm 0.05
  one cadcyl33 --part cylinder --seed 33
  one sph34e1 --part sphere --max-edge-mm 1 --seed 34
}

cad() {
  for s in 41 42 43 44 47 48; do
    one "cadsph$s" --part sphere --seed $s
    one "cadcyl$s" --part cylinder --seed $s
  done
  one cadcyl45_2d --part cylinder --seed 45 --dents 2
  one cadsph46_2d --part sphere --seed 46 --dents 2
  one cadcyl49s --part cylinder --seed 49 --dent-radius-mm 3 --dent-depth-mm 0.5
  one cadsph50s --part sphere --seed 50 --dent-radius-mm 3 --dent-depth-mm 0.5
}

run_args=("$@")
for set in held stress cad; do
  [ "$which" = all ] || [ "$which" = "$set" ] || continue
  "$set" | tee "$work/$set.txt"
  summary "$set" < "$work/$set.txt"
done
