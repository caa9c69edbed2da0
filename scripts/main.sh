#!/usr/bin/env bash
# The main job: bootstraps .venv, then runs the three ROS 2 nodes (simulator, controller, energy
# monitor) in lockstep until the paper's n = 10 robot has swum 4 m, and prints the summary.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
bash scripts/bootstrap.sh
exec .venv/bin/swim --distance 4 "$@"
