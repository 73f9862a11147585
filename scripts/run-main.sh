#!/usr/bin/env bash
# Quick start, command 1: install what is missing, build, and run the main job: start the daemon
# deltavold on its embedded default storage (SQLite + on-disk blob store under
# out/deltavold-data), generate a dented part with its ground truth (deltavol synth) and run a
# repair job through the client (deltavol submit --wait), which uploads the mesh and the scan,
# follows the job and downloads the results into out/sample/result.
# DELTAVOL_PORT picks the port (default 50051); KEEP_DAEMON=1 leaves the daemon running.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
bin=build/client/cli/deltavol
port="${DELTAVOL_PORT:-50051}"
server="127.0.0.1:$port"
mkdir -p out

if "$bin" health --server "$server" --retries 0 --deadline 1 >/dev/null 2>&1; then
  echo "run-main: something already serves on $server; stop it or set DELTAVOL_PORT" >&2
  exit 1
fi
build/server/deltavold --listen "$server" --data-dir out/deltavold-data 2>out/deltavold.log &
daemon=$!
stop_daemon() {
  if [ "${KEEP_DAEMON:-0}" != 1 ] && kill -0 "$daemon" 2>/dev/null; then
    kill -TERM "$daemon" && wait "$daemon" || true
  fi
}
trap stop_daemon EXIT
for _ in $(seq 100); do
  "$bin" health --server "$server" --retries 0 --deadline 1 >/dev/null 2>&1 && break
  kill -0 "$daemon" 2>/dev/null || { cat out/deltavold.log >&2; exit 1; }
  sleep 0.1
done
echo "deltavold serving on $server (log: out/deltavold.log)"

"$bin" synth --part cylinder --size-mm 40 --max-edge-mm 0.5 --seed 7 --out out/sample
"$bin" submit --server "$server" --mesh out/sample/ref.stl --scan out/sample/scan.ply \
  --labels part_id=sample-cylinder,station=quickstart --wait --out out/sample/result
echo "ground truth: $(grep '"delta_volume_vs_ref_mm3"' out/sample/gt.json)"
echo "computed:     $(grep '"total_volume_mm3"' out/sample/result/report.json)"
if [ "${KEEP_DAEMON:-0}" = 1 ]; then echo "deltavold left running (pid $daemon)"; fi
