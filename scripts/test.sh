#!/usr/bin/env bash
# The test suite: bootstraps .venv from the pinned lock file, then runs ruff and pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export PYTHONDONTWRITEBYTECODE=1
bash scripts/bootstrap.sh
.venv/bin/ruff check .
# Two workers: every test that starts ROS nodes runs on one of them, in turn, as it would alone (the
# conftest puts them in one xdist group); the ROS-free tests fill the other core.
exec .venv/bin/python -m pytest -n 2 --dist loadgroup "$@"
