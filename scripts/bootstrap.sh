#!/usr/bin/env bash
# Create (or refresh) the project's virtual environment in .venv from the pinned lock file.
# Idempotent: does nothing when .venv already matches requirements.lock and setup.py. Then warms the
# compiled code (snake_energy.warm_up).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3
stamp_src="$(cat "$root/requirements.lock" "$root/setup.py" "$root/setup.cfg" | sha256sum | cut -d' ' -f1)"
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
pip_quiet install --quiet --upgrade "pip==26.3" "setuptools==80.9.0" "wheel==0.45.1"
pip_quiet install --quiet -r "$root/requirements.lock"
pip_quiet install --quiet --no-deps --no-build-isolation -e "$root"
# Compile numba's cached functions and build matplotlib's font cache now, so that the first study,
# swim or test run takes what the second does.
"$venv/bin/python" -m snake_energy.warm_up
echo "$stamp_src" > "$venv/.bootstrap-stamp"
echo "bootstrap: done" >&2
