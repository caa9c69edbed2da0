#!/usr/bin/env bash
# The main job: bootstraps .venv, then swims the paper's n = 10 robot 4 m and prints the summary.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
bash scripts/bootstrap.sh
exec .venv/bin/snake-swim --n 10 --gait lateral_undulation --alpha 20 --omega 70 --delta 20 --distance 4 "$@"
