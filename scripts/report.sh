#!/usr/bin/env bash
# Main job: set up the environment, execute every report notebook with papermill, render the site into _site/.
set -euo pipefail
cd "$(dirname "$0")/.."
FOD_SYSTEM_PACKAGES=${FOD_SYSTEM_PACKAGES:-0} bash scripts/setup_env.sh
export MPLBACKEND=Agg
exec .venv/bin/python -m analysis.report_build "$@"
