#!/usr/bin/env bash
# A new bearer token for deltavold --token-file.
#
#   scripts/new-token.sh NAME ROLE [TOKEN_FILE]
#
# ROLE: submit, read or admin (docs/security.md). Prints the token once, on stdout, for the
# client ($DELTAVOL_TOKEN or --token); the file gets only its SHA-256 ("NAME ROLE sha256:HEX"),
# appended to TOKEN_FILE (created 0600) or printed on stderr. Send the daemon SIGHUP to load it.
set -euo pipefail
name=${1:?usage: new-token.sh NAME ROLE [TOKEN_FILE]}
role=${2:?usage: new-token.sh NAME ROLE [TOKEN_FILE]}
case $role in submit|read|admin) ;; *) echo "new-token.sh: role must be submit, read or admin" >&2; exit 2;; esac
[[ $name =~ ^[A-Za-z0-9._@-]{1,64}$ ]] || { echo "new-token.sh: a name is 1-64 of [A-Za-z0-9._@-]" >&2; exit 2; }
token="dvt_$(openssl rand -hex 32)"
line="$name $role sha256:$(printf '%s' "$token" | sha256sum | cut -d' ' -f1)"
if [[ $# -ge 3 ]]; then
  (umask 077; printf '%s\n' "$line" >> "$3")
  echo "added '$name' ($role) to $3" >&2
else
  echo "$line" >&2
fi
echo "$token"
