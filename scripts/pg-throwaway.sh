#!/usr/bin/env bash
# A throwaway PostgreSQL for the tests: `scripts/pg-throwaway.sh start DIR` creates a cluster in
# DIR (fsync off, trust authentication, a free loopback port, its socket in DIR), starts it and
# prints its URL (postgresql://deltavol@127.0.0.1:PORT/postgres); `scripts/pg-throwaway.sh stop
# DIR` stops it and removes DIR (PG_FSYNC=on keeps fsync on, for benchmarks); `restart DIR` stops it (fast) and starts it again on the same
# port (fault tests). As root, the server runs as the postgres user (initdb refuses
# root). Needs Debian's postgresql package (scripts/install-deps.sh installs it).
set -euo pipefail
cmd=${1:?usage: pg-throwaway.sh start|stop|restart DIR}
dir=${2:?usage: pg-throwaway.sh start|stop|restart DIR}
bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1)
[ -x "$bin/pg_ctl" ] || { echo "pg-throwaway: no PostgreSQL server (apt-get install postgresql)" >&2; exit 1; }
as_pg() {
  if [ "$(id -u)" -eq 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}
start_on() {  # port
  as_pg "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 30 \
    -o "-p $1 -k $dir -c listen_addresses=127.0.0.1 -c fsync=${PG_FSYNC:-off} -c max_connections=200" \
    start >/dev/null 2>&1
}
case "$cmd" in
  start)
    mkdir -p "$dir"
    if [ "$(id -u)" -eq 0 ]; then chown postgres "$dir"; fi
    as_pg "$bin/initdb" -D "$dir/data" -A trust -U deltavol --no-sync -E UTF8 >"$dir/initdb.log" 2>&1 ||
      { cat "$dir/initdb.log" >&2; exit 1; }
    for attempt in 1 2 3 4 5 6 7 8; do
      port=$((20000 + (RANDOM * 7 + $$ + attempt * 977) % 30000))
      if start_on "$port"; then
        echo "$port" >"$dir/port"
        echo "postgresql://deltavol@127.0.0.1:$port/postgres"
        exit 0
      fi
    done
    echo "pg-throwaway: the server did not start; its log:" >&2
    cat "$dir/server.log" >&2 || true
    exit 1
    ;;
  restart)
    as_pg "$bin/pg_ctl" -D "$dir/data" -m fast -w stop >/dev/null
    start_on "$(cat "$dir/port")" || { cat "$dir/server.log" >&2; exit 1; }
    ;;
  stop)
    if [ -d "$dir/data" ]; then as_pg "$bin/pg_ctl" -D "$dir/data" -m immediate -w stop >/dev/null 2>&1 || true; fi
    rm -rf "$dir"
    ;;
  *) echo "usage: pg-throwaway.sh start|stop|restart DIR" >&2; exit 2 ;;
esac
