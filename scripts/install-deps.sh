#!/usr/bin/env bash
# Installs exactly the Debian 12 packages deltavol needs to build and test, skipping those that
# are already present. Idempotent; needs root (or sudo) only when something is missing.
# Usage: scripts/install-deps.sh [fuzz]   (fuzz: also clang and libFuzzer, for scripts/fuzz.sh)
set -euo pipefail

PACKAGES=(
  # toolchain (clang-format: scripts/check-format.sh, run by .ci/run)
  g++ cmake ninja-build clang-format
  # engine
  libembree-dev libtbb-dev libeigen3-dev libspdlog-dev libnanoflann-dev
  # 3MF output (delta.3mf), PNG pictures (report.html)
  lib3mf-dev libpng-dev
  # daemon and client: gRPC + Protobuf, SQLite job store, SHA-256 and TLS file checks (OpenSSL
  # libcrypto); the openssl tool for scripts/make-dev-certs.sh, new-token.sh and the TLS tests
  libgrpc++-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc libsqlite3-dev libssl-dev
  openssl
  # command-line flags of deltavol and deltavold (header-only)
  libcli11-dev
  # the shared job store: libpq, and a PostgreSQL server for its tests (scripts/pg-throwaway.sh)
  libpq-dev postgresql
  # Prometheus metrics (deltavold --metrics-listen) and the queue page (--http-listen; civetweb's
  # CMake package checks that its server binary, package civetweb, is installed)
  prometheus-cpp-dev libcivetweb-dev civetweb
  # Python client example and its test (client/python)
  python3 python3-grpcio python3-protobuf
  # tests and benchmarks (python3-yaml: the deployment manifests' test; python3-open3d: an
  # independent reader of deviation.ply, and the benchmarks' Open3D baseline)
  libgtest-dev libgmock-dev libbenchmark-dev python3-yaml python3-open3d
  # report.html rendered in a browser by its test
  chromium
)
if [ "${1:-}" = "fuzz" ]; then
  PACKAGES+=(clang libclang-rt-14-dev)  # libFuzzer and the sanitizers' runtimes
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PACKAGES[@]} packages present"
  exit 0
fi

echo "install-deps: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
