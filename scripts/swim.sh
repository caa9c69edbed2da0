#!/usr/bin/env bash
# The swim launcher through `ros2 run` when a ROS 2 install provides this package (colcon overlay
# sourced), otherwise through the executables installed in this checkout's .venv. Arguments go to
# `swim` (see `swim --help`).
set -euo pipefail
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
if command -v ros2 >/dev/null 2>&1 && ros2 pkg prefix underwater_snake >/dev/null 2>&1; then
    exec ros2 run underwater_snake swim "$@"
fi
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
exec "$root/.venv/bin/swim" "$@"
