#!/usr/bin/env bash
# Create (or refresh) the project's virtual environment in .venv from the pinned lock file.
# Idempotent: does nothing when .venv already matches requirements.lock, setup.py, interfaces/ and this
# script.
# Generates the message packages PyPI lacks (interfaces/) and warms the compiled code
# (snake_energy.warm_up).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3
stamp_src="$(find "$root/requirements.lock" "$root/setup.py" "$root/setup.cfg" "$root/interfaces" \
  "$root/scripts/bootstrap.sh" -type f | sort \
  | xargs cat | sha256sum | cut -d' ' -f1)"
if [ -x "$venv/bin/python" ] && [ -f "$venv/.bootstrap-stamp" ] && [ "$(cat "$venv/.bootstrap-stamp")" = "$stamp_src" ]; then
  exit 0
fi
pip_quiet() {
  # The machine's pip config lists local index folders that may be absent: drop that noise only.
  "$venv/bin/python" -m pip --disable-pip-version-check "$@" 2>&1 | { grep -v "^WARNING: Location '.*' is ignored" || true; } >&2
  return "${PIPESTATUS[0]}"
}
echo "bootstrap: creating $venv from requirements.lock" >&2
"$python" -m venv "$venv"
# setuptools at the lock's version from the start: a newer one breaks colcon-core's pin (< 80) until
# the lock's install below brings it back, and pip says so as an ERROR when .venv is being refreshed.
pip_quiet install --quiet --upgrade "pip==26.3" "$(grep '^setuptools==' "$root/requirements.lock")" "wheel==0.45.1"
pip_quiet install --quiet -r "$root/requirements.lock"
pip_quiet install --quiet --no-deps --no-build-isolation -e "$root"
# The message packages that are not on PyPI (tf2_msgs), generated from their definitions with the
# rosidl generators into the venv, where rclpy finds them as it finds the wheels' (docs/ros.md).
for package in "$root"/interfaces/*/; do
  name="$(basename "$package")"
  build="$venv/build/$name"
  if ! { AMENT_PREFIX_PATH="$venv" cmake -S "$package" -B "$build" -DCMAKE_INSTALL_PREFIX="$venv" \
           -DCMAKE_PREFIX_PATH="$venv" -DPython3_EXECUTABLE="$venv/bin/python" -DBUILD_TESTING=OFF \
         && AMENT_PREFIX_PATH="$venv" cmake --build "$build" -j 2 && cmake --install "$build"; } >"$venv/build-$name.log" 2>&1; then
    tail -30 "$venv/build-$name.log" >&2
    echo "bootstrap: generating $name failed (log: $venv/build-$name.log)" >&2
    exit 1
  fi
done
# Compile numba's cached functions and build matplotlib's font cache now, so that the first study,
# swim or test run takes what the second does.
"$venv/bin/python" -m snake_energy.warm_up
echo "$stamp_src" > "$venv/.bootstrap-stamp"
echo "bootstrap: done" >&2
