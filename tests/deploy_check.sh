#!/usr/bin/env bash
# Packaging checks that need no Docker engine: the Dockerfile's build stage installs only
# packages of scripts/install-deps.sh, and its runtime stage lists the Debian package of every
# shared library the built binaries load.
set -euo pipefail
root="$1"; shift
deps=$(sed -n '/^PACKAGES=(/,/^)/p' "$root/scripts/install-deps.sh" | grep -v '^ *#' | tr -s ' ()' '\n' | grep -v '^PACKAGES=' | sort -u)
build_pkgs=$(awk '/^FROM .* AS build/{b=1} /^FROM debian:12-slim/{b=0} b' "$root/Dockerfile" | sed -n '/apt-get install/,/rm -rf/p' | tr ' \\' '\n\n' | grep -E '^[a-z0-9][a-z0-9+.-]+$' | grep -vE '^(apt-get|install|no-install-recommends|rm|rf|y|update|RUN)$' | sort -u)
runtime_pkgs=$(awk '/^FROM debian:12-slim/{r=1} r' "$root/Dockerfile" | sed -n '/apt-get install/,/rm -rf/p' | tr ' \\' '\n\n' | grep -E '^lib[a-z0-9+.-]+$' | sort -u)
# What the listed runtime packages pull in themselves, transitively (one apt-cache call; e.g.
# libpq5 -> libgssapi-krb5-2 -> libkrb5-3).
pulled_in=$(apt-cache depends --recurse --no-recommends --no-suggests --no-conflicts --no-breaks \
  --no-replaces --no-enhances $runtime_pkgs 2>/dev/null | awk '/Depends:/{print $2}' | sort -u)
fail=0
for p in $build_pkgs; do
  if ! grep -qx "$p" <<<"$deps"; then echo "Dockerfile build stage installs $p, not in install-deps.sh"; fail=1; fi
done
# Every shared library the binaries load, and its package (one dpkg call; usrmerge paths).
libs=$(for bin in "$@"; do ldd "$bin" | awk '/=>/{print $3}'; done | xargs -r readlink -f | sort -u)
owners=$( (dpkg -S $libs $(sed 's|^/usr||' <<<"$libs") 2>/dev/null || true) | cut -d: -f1 | tr ',' '\n' | tr -d ' ' | sort -u)
for pkg in $owners; do
  case "$pkg" in libc6|libgcc-s1|libstdc++6|zlib1g|libssl3) continue ;; esac
  # Direct dependencies must be listed or pulled in by a listed package.
  if ! grep -qx "$pkg" <<<"$runtime_pkgs" && ! grep -qx "$pkg" <<<"$pulled_in"; then
    echo "the binaries need $pkg, missing in the Dockerfile's runtime stage"
    fail=1
  fi
done
[ $fail -eq 0 ] && echo "packaging: Dockerfile consistent with install-deps.sh and the binaries' libraries"
exit $fail
