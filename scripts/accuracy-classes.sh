#!/usr/bin/env bash
# The damage classes of issue 14 (docs/accuracy.md, "Damage classes"): every case of
# scripts/accuracy-classes.txt generated with `deltavol synth --stations 10` (ray-cast scan, 0.02
# mm noise, 3 % outliers, random pose) and run with `deltavol run` and its defaults (extra
# options go to `deltavol run`). Cases on real CAD meshes (@name) use the meshes of Debian's
# libcgal-demo (downloaded with apt-get download, not installed; cached in $DELTAVOL_CACHE).
# Prints one line per case, then per class a markdown table and a summary per set, and a table
# of the classes over all cases and over the seen ones: at most 0.1 mm^2 of the damaged surface
# unseen by the synth's truth (gt.json unseen_surface_mm2, no scan hit within 3 spacings), not by
# the pipeline's own estimate (report.json unseen_area_mm2, also shown).
# Usage: scripts/accuracy-classes.sh [CLASS...] [-- run options...]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${DELTAVOL_BIN:-build/client/cli/deltavol}
cases=scripts/accuracy-classes.txt
cache=${DELTAVOL_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/deltavol}
classes=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do classes+=("$1"); shift; done
[ "${1:-}" = "--" ] && shift
run_args=("$@")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

cad_mesh() {  # name -> path of an OBJ converted from libcgal-demo's data/meshes/name.off
  local name="$1" obj="$cache/cgal/$1.obj"
  if [ ! -f "$obj" ]; then
    mkdir -p "$cache/cgal"
    if [ ! -f "$cache/cgal/data/meshes/$name.off" ]; then
      (cd "$cache/cgal" && apt-get download libcgal-demo >/dev/null 2>&1 && dpkg -x libcgal-demo_*.deb deb &&
       tar xzf deb/usr/share/doc/libcgal-dev/data.tar.gz data/meshes && rm -rf deb libcgal-demo_*.deb) ||
        { echo "cannot fetch libcgal-demo (apt-get download)" >&2; return 1; }
    fi
    /usr/bin/python3 - "$cache/cgal/data/meshes/$name.off" "$obj" <<'PY'
import sys
toks = []
for line in open(sys.argv[1]):
    line = line.split('#')[0].strip()
    if line:
        toks += line.split()
assert toks[0].endswith('OFF'), sys.argv[1] + ': not an OFF file'
nv, nf, i = int(toks[1]), int(toks[2]), 4
with open(sys.argv[2], 'w') as o:
    for _ in range(nv):
        o.write('v %s %s %s\n' % tuple(toks[i:i + 3])); i += 3
    for _ in range(nf):
        n = int(toks[i]); o.write('f ' + ' '.join(str(int(x) + 1) for x in toks[i + 1:i + 1 + n]) + '\n'); i += 1 + n
PY
  fi
  echo "$obj"
}

results="$work/results.txt"
: > "$results"
while IFS='|' read -r cls set name args; do
  case "$cls" in ''|'#'*) continue ;; esac
  if [ ${#classes[@]} -gt 0 ] && [[ ! " ${classes[*]} " == *" $cls "* ]]; then continue; fi
  synth_args=()
  for a in $args; do
    if [[ "$a" == @* ]]; then synth_args+=("$(cad_mesh "${a#@}")"); else synth_args+=("$a"); fi
  done
  rm -rf "$work/c" "$work/o"
  if ! "$bin" synth --out "$work/c" --stations 10 "${synth_args[@]}" >"$work/synth.log" 2>&1; then
    echo "$cls|$set|$name|synth failed: $(tail -1 "$work/synth.log")" | tee -a "$results"; continue
  fi
  "$bin" run --mesh "$work/c/ref.stl" --scan "$work/c/scan.ply" --out "$work/o" "${run_args[@]}" \
    >/dev/null 2>&1 || true
  /usr/bin/python3 - "$work/c/gt.json" "$work/o/report.json" "$cls" "$set" "$name" <<'PY' | tee -a "$results"
import json, sys
g = json.load(open(sys.argv[1]))
cls, st, name = sys.argv[3:6]
try:
    r = json.load(open(sys.argv[2]))
except Exception:
    print(f"{cls}|{st}|{name}|run failed"); sys.exit()
t, v = g["delta_volume_vs_ref_mm3"], r["total_volume_mm3"]
regs = r["regions"]
cons = "".join(x["construction"][0] for x in regs)
unseen = sum(x.get("scan", {}).get("unseen_area_mm2", 0) for x in regs)
flag = "" if all(x["valid"] for x in regs) else " shell flagged"
print(f"{cls}|{st}|{name}|{t:.3f}|{v:.3f}|{100 * (v - t) / t:+.3f}|{len(regs)}/{g['regions']}{flag}|"
      f"{cons}|{unseen:.0f}|{r['timings_s']['total']:.1f}|{g['unseen_surface_mm2']:.2f}")
PY
done < "$cases"

/usr/bin/python3 - "$results" <<'PY'
import collections, sys
rows = [l.rstrip("\n").split("|") for l in open(sys.argv[1]) if l.strip()]
SEEN_MM2 = 0.1
cases = []  # (class, error %, seen, regions "found/true", name)
by = collections.OrderedDict()
for r in rows:
    by.setdefault(r[0], []).append(r)
allerr = []
for cls, rs in by.items():
    print(f"\n### {cls}\n")
    print("| set | case | truth mm³ | got mm³ | error | regions (found/true) | construction | "
          "unseen mm² (reported) | truly unseen mm² | s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    sets = collections.OrderedDict()
    for r in rs:
        if len(r) < 11:
            print(f"| {r[1]} | {r[2]} | {r[3]} | | | | | | | |"); continue
        print(f"| {r[1]} | {r[2]} | {r[3]} | {r[4]} | {r[5]} % | {r[6]} | {r[7]} | {r[8]} | {r[10]} | {r[9]} |")
        sets.setdefault(r[1], []).append(float(r[5]))
        allerr.append(float(r[5]))
        cases.append((cls, float(r[5]), float(r[10]) <= SEEN_MM2, r[6].split()[0], r[2]))
    for st, e in sets.items():
        print(f"\n{cls}, {st}: {len(e)} cases, mean abs {sum(map(abs, e)) / len(e):.3f} %, "
              f"worst {max(e, key=abs):+.3f} %", end="")
    print()


def summary(rows):
    if not rows:
        return "-"
    worst = max(rows, key=lambda c: abs(c[1]))
    exact = sum(1 for c in rows if c[3].split("/")[0] == c[3].split("/")[1])
    return (f"{len(rows)}, {sum(abs(c[1]) for c in rows) / len(rows):.3f} %, {worst[1]:+.3f} % "
            f"({worst[4]}), counts exact {exact}")


# "Seen": the synth's truth, not the pipeline's own estimate: at most SEEN_MM2 of the damaged
# surface has no scan hit on it within 3 spacings (gt.json unseen_surface_mm2).
print(f"\n| class | all: cases, mean abs, worst, counts | seen (truly unseen <= {SEEN_MM2} mm^2) |")
print("|---|---|---|")
for cls in by:
    rows = [c for c in cases if c[0] == cls]
    print(f"| {cls} | {summary(rows)} | {summary([c for c in rows if c[2]])} |")
print(f"| all | {summary(cases)} | {summary([c for c in cases if c[2]])} |")
PY
