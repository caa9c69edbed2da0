#!/usr/bin/env bash
# The main job: bootstraps .venv, then runs the three ROS 2 nodes (simulator, controller, energy
# monitor) and the recorder in lockstep until the paper's n = 10 robot has swum 4 m, and prints the
# summary. An offline recorded swim: --composed puts the nodes in one process on one executor, the
# fastest offline run with the same numbers (docs/ros.md); `.venv/bin/swim` without it starts them as
# separate processes, as `ros2 run` does.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
bash scripts/bootstrap.sh
exec .venv/bin/swim --composed --distance 4 "$@"
