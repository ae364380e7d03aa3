#!/usr/bin/env bash
# Bootstrap a fresh Debian bookworm machine (as root) for vista-mani. Idempotent and quick on a rerun:
# system packages are checked before apt runs; the venv is reinstalled only when pyproject.toml changes.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null || PY=python3

need_mesa() {
  local v
  v="$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)"
  [ -z "$v" ] && return 0
  dpkg --compare-versions "$v" lt 24.3 && return 0
  dpkg-query -W -f='${Status}' libvulkan1 2>/dev/null | grep -q "install ok installed" || return 0
  dpkg-query -W -f='${Status}' libusb-1.0-0 2>/dev/null | grep -q "install ok installed" || return 0
  return 1
}

if need_mesa; then
  echo "[setup] installing system packages (Mesa >= 24.3 lavapipe from bookworm-backports, libvulkan1, libusb-1.0-0)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
    $SUDO tee /etc/apt/sources.list.d/bookworm-backports.sources >/dev/null <<'SRC'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
  fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libusb-1.0-0 libegl1 libgl1
fi

# headless Chromium: tests/test_html_report.py screenshots the HTML report with it
if ! dpkg-query -W -f='${Status}' chromium 2>/dev/null | grep -q "install ok installed"; then
  echo "[setup] installing chromium (headless screenshots of the HTML report)"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium
fi

STAMP=".venv/.vista-mani-installed"
HASH="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv with $PY"
  "$PY" -m venv .venv
fi
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$HASH" ]; then
  echo "[setup] installing vista-mani (editable, dev extras) into .venv"
  .venv/bin/python -m pip install -q --upgrade pip
  # torch first and pinned: 2.13.0 resolves to the CPU wheel on this machine; unpinned pulls CUDA builds.
  .venv/bin/python -m pip install -q "torch==2.13.0"
  .venv/bin/python -m pip install -q -e ".[dev]"
  echo "$HASH" > "$STAMP"
fi
echo "[setup] ok: $(.venv/bin/python -c 'import vista_mani, sys; print("vista_mani", vista_mani.__version__, "python", sys.version.split()[0])')"
