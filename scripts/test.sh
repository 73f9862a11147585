#!/usr/bin/env bash
# Quick start, command 2: install what is missing, build, and run the whole test suite.
# The job-store conformance suite also runs against PostgreSQL: unless DELTAVOL_TEST_POSTGRES
# names a server already, a throwaway one is started for the run (scripts/pg-throwaway.sh) and
# removed at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/build.sh
if [ -z "${DELTAVOL_TEST_POSTGRES:-}" ]; then
  pgdir=$(mktemp -d "${TMPDIR:-/tmp}/deltavol-pg.XXXXXX")
  trap 'scripts/pg-throwaway.sh stop "$pgdir"' EXIT
  DELTAVOL_TEST_POSTGRES=$(scripts/pg-throwaway.sh start "$pgdir")
  export DELTAVOL_TEST_POSTGRES
  echo "test: throwaway PostgreSQL at $DELTAVOL_TEST_POSTGRES"
fi
ctest --test-dir build --output-on-failure --parallel "$(nproc)"
