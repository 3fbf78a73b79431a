#!/usr/bin/env bash
# Install the system packages Smart Pack needs, where they are missing (Debian/Ubuntu).
set -euo pipefail
need=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || need+=(libusb-1.0-0)      # pyrealsense2
if ! command -v python3.11 >/dev/null; then
  need+=(python3.11 python3.11-venv)
elif ! python3.11 -c "import ensurepip, venv" 2>/dev/null; then
  need+=(python3.11-venv)                                                           # Debian splits venv out
fi
if [ -z "${SMARTPACK_NO_BROWSER:-}" ]; then
  command -v chromium >/dev/null || need+=(chromium)                             # browser tests
fi
[ ${#need[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null; then
  echo "error: please install: ${need[*]}" >&2
  exit 1
fi
sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
echo "installing system packages: ${need[*]}"
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}" >/dev/null
