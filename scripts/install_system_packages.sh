#!/usr/bin/env bash
# Installs the Debian packages offscreen rendering needs (EGL/OSMesa, libusb for Open3D) when they
# are missing. As root it runs apt-get; otherwise it prints the exact command and carries on, since
# the Python install does not depend on them (only rendering does, and it fails with a clear error).
set -euo pipefail
missing=()
for pkg in "$@"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ]; then
  echo "installing system packages: ${missing[*]}"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >/dev/null \
    || { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${missing[@]}" >/dev/null; }
else
  echo "missing system packages for offscreen rendering; run:"
  echo "  sudo apt-get install -y ${missing[*]}"
fi
