#!/usr/bin/env bash
# Create (or update) .venv from environment.lock, install the project, and the system packages the tests use.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
stamp=.venv/.lock-sha256
want=$(sha256sum environment.lock pyproject.toml | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/python -m pip install --quiet --upgrade "pip>=24"
  # Every file is checked against its sha256 in the lock. torch is the CPU build (torch==2.13.0+cpu): pip finds
  # it through its configured find-links here; elsewhere run with
  # PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu (PyTorch's CPU index).
  .venv/bin/python -m pip install --quiet --require-hashes -r environment.lock
  .venv/bin/python -m pip install --quiet --no-deps --no-build-isolation -e .
  echo "$want" > "$stamp"
fi
# evo keeps user settings in ~/.evo; the project sets its backend in code, this only keeps it quiet.
export MPLBACKEND=Agg
if [ "${FOD_SYSTEM_PACKAGES:-1}" = "1" ] && ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing Debian chromium (browser test) ..."
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    echo "note: chromium not found and not root: the browser test will be skipped" >&2
  fi
fi
# ORB-SLAM3 (pyorbslam3, in environment.lock) loads Pangolin's GL/X11 libraries even when headless.
ORBSLAM3_DEBS="libgl1 libegl1 libopengl0 libsm6 libice6 libx11-6 libxext6"
if [ "${FOD_SYSTEM_PACKAGES:-1}" = "1" ] && ! .venv/bin/python -c "import pyorbslam3._core" >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing Debian runtime libraries for ORB-SLAM3 ($ORBSLAM3_DEBS) ..."
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $ORBSLAM3_DEBS >/dev/null
  else
    echo "note: ORB-SLAM3 does not load and not root: apt-get install $ORBSLAM3_DEBS; its tests will be skipped" >&2
  fi
fi
