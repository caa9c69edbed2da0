#!/usr/bin/env bash
# The test suite: bootstraps .venv from the pinned lock file, then runs ruff, mypy and pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export PYTHONDONTWRITEBYTECODE=1
bash scripts/bootstrap.sh
.venv/bin/ruff check .
.venv/bin/mypy  # packages and settings: pyproject.toml [tool.mypy]
# Two workers (pyproject.toml's addopts), each with its own ROS domains (test/support/domains.py).
exec .venv/bin/python -m pytest "$@"
