#!/usr/bin/env bash
# Install the system packages Smart Pack needs, where they are missing (Debian/Ubuntu).
# PYTHON: the interpreter the Makefile chose (python3.11, python3.12 or python3.13).
set -euo pipefail
PYTHON=${PYTHON:-python3}
need=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || need+=(libusb-1.0-0)      # pyrealsense2
if ! "$PYTHON" -c "import ensurepip, venv" 2>/dev/null; then                     # Debian splits venv out
  need+=("$("$PYTHON" -c 'import sys; print("python%d.%d-venv" % sys.version_info[:2])')")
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
