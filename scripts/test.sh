#!/usr/bin/env bash
# Install cloudgrid with its test extras into .venv and run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system-deps.sh --test
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip || true
.venv/bin/python -m pip install -q -e '.[test]'
.venv/bin/ruff check .
# a fresh cache per run: tests must not depend on what an earlier run left behind
export CLOUDGRID_CACHE_DIR="$(mktemp -d)"
.venv/bin/python -m pytest -q "$@"
