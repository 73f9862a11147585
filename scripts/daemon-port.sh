# Sourced by scripts that start deltavold on 127.0.0.1:0 with its log in a file.
# daemon_port LOG: prints the port from the log's "listening on ... (port N)" line, waiting up
# to 10 s; on failure prints the log to stderr and returns 1.
daemon_port() {
  local log=$1 port=""
  for _ in $(seq 200); do
    port=$(grep -o '(port [0-9]*)' "$log" | grep -o '[0-9]*' || true)
    [ -n "$port" ] && { echo "$port"; return 0; }
    sleep 0.05
  done
  cat "$log" >&2
  return 1
}
