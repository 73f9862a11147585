#!/usr/bin/env bash
# Soak (not in CI): deltavold under a steady stream of jobs for DURATION seconds (default 600),
# 4 client loops submitting generated parts (each waited; a quarter with the result cache
# skipped, so work is done). Every 10 s it samples the daemon's RSS and open file descriptors;
# at the end it prints one JSON document with the samples' first, last and max, the jobs done
# and the failures. Bounded means: the last RSS within 1.5 x of the one after warm-up, fds
# flat. Usage: DURATION=600 scripts/soak.sh   (after scripts/build.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
duration=${DURATION:-600}
bin=build/server/deltavold
cli=build/client/cli/deltavol
tmp=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null; rm -rf "$tmp"' EXIT
for s in 1 2 3 4 5 6 7 8; do
  "$cli" synth --part cylinder --size-mm 20 --max-edge-mm 1 --spacing-mm 0.3 --dent-radius-mm 4 \
    --dent-depth-mm 1 --seed "$s" --out "$tmp/case$s" >/dev/null 2>&1
done
"$bin" --listen 127.0.0.1:0 --data-dir "$tmp/data" --workers 2 --job-threads 1 \
  2>"$tmp/daemon.log" &
pid=$!
. scripts/daemon-port.sh
port=$(daemon_port "$tmp/daemon.log")
end=$(( $(date +%s) + duration ))
for loop in 1 2 3 4; do
  (
    n=0
    while [ "$(date +%s)" -lt "$end" ]; do
      s=$(( (n + loop) % 8 + 1 ))
      extra=""
      [ $(( n % 4 )) = 0 ] && extra="--skip-cache"
      rc=0
      "$cli" submit --server "127.0.0.1:$port" --mesh "$tmp/case$s/ref.stl" \
        --scan "$tmp/case$s/scan.ply" --wait $extra >/dev/null 2>"$tmp/err.$loop" || rc=$?
      if [ "$rc" = 0 ]; then
        echo ok >> "$tmp/done.$loop"
      else
        echo "fail $rc case$s $(tail -1 "$tmp/err.$loop")" >> "$tmp/done.$loop"
      fi
      n=$((n + 1))
    done
  ) &
done
echo "[" > "$tmp/samples"
while [ "$(date +%s)" -lt "$end" ]; do
  rss=$(awk '/VmRSS/ {print $2}' "/proc/$pid/status")
  fds=$(ls "/proc/$pid/fd" | wc -l)
  echo "{\"t\": $(( duration - (end - $(date +%s)) )), \"rss_kb\": $rss, \"fds\": $fds}," >> "$tmp/samples"
  sleep 10
done
wait $(jobs -p | grep -v "^$pid$") 2>/dev/null || true
/usr/bin/python3 - "$tmp" "$duration" <<'PY'
import glob, json, sys
tmp, duration = sys.argv[1], int(sys.argv[2])
text = open(f"{tmp}/samples").read().rstrip().rstrip(",") + "]"
s = json.loads(text)
lines = [l.strip() for f in glob.glob(f"{tmp}/done.*") for l in open(f)]
fails = [l for l in lines if l.startswith("fail")]
warm = s[min(3, len(s) - 1)]
print(json.dumps({
    "duration_s": duration, "samples": len(s), "jobs_ok": lines.count("ok"),
    "jobs_failed": len(fails), "failures": sorted(set(fails))[:10],
    "rss_kb": {"first": s[0]["rss_kb"], "after_30s": warm["rss_kb"], "last": s[-1]["rss_kb"],
               "max": max(x["rss_kb"] for x in s)},
    "fds": {"first": s[0]["fds"], "last": s[-1]["fds"], "max": max(x["fds"] for x in s)},
    "rss_last_vs_after_30s": s[-1]["rss_kb"] / warm["rss_kb"],
}, indent=2))
PY
kill -TERM "$pid"
wait "$pid"
