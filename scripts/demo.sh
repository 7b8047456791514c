#!/usr/bin/env bash
# Install cloudgrid into .venv and run the embedded default (a generated scene; no data, no download).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system-deps.sh
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip || true
.venv/bin/python -m pip install -q -e .
.venv/bin/cloudgrid demo "$@"
