#!/usr/bin/env bash
# Test job: set up the environment (venv from environment.lock, chromium) and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
export MPLBACKEND=Agg
# Lint first (pyproject.toml [tool.ruff]): seconds, and a failure names file and line.
.venv/bin/python -m ruff check .
exec .venv/bin/python -m pytest -q -p no:cacheprovider --timeout=900 "$@"
