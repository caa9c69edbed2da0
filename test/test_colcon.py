"""`colcon build` of the package as a real ROS workspace would do it, and an installed executable run."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from sensor_msgs.msg import JointState
from support.ros import ROOT, env_for, fresh_domain, listener, spin_until

from snake_sim import topics

pytestmark = pytest.mark.slow  # every test here starts processes

EXECUTABLES = ("simulator", "controller", "energy_monitor", "swim")


def _colcon() -> str:
    found = Path(sys.executable).with_name("colcon")
    return str(found) if found.exists() else shutil.which("colcon")


def test_colcon_build_installs_what_ros2_run_finds(tmp_path):
    src = tmp_path / "src" / "underwater_snake"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "build", "install", "log",
                                                             "__pycache__", "*.egg-info", ".pytest_cache"))
    r = subprocess.run([_colcon(), "build", "--base-paths", "src", "--build-base", "build", "--install-base",
                        "install"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    prefix = tmp_path / "install" / "underwater_snake"
    lib = prefix / "lib" / "underwater_snake"
    for exe in EXECUTABLES:
        assert os.access(lib / exe, os.X_OK), exe
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "underwater_snake").is_file()
    assert (prefix / "share" / "underwater_snake" / "package.xml").is_file()
    assert (prefix / "share" / "underwater_snake" / "config" / "swim.yaml").is_file()

    site = next((prefix / "lib").glob("python3*/site-packages"))
    domain = fresh_domain()
    env = env_for(domain) | {"PYTHONPATH": str(site)}
    # A refused parameter proves the executable parses --ros-args -p ...
    bad = subprocess.run([str(lib / "simulator"), "--ros-args", "-p", "control_period:=-1.0"], env=env,
                         capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert bad.returncode == 2 and "control_period" in bad.stderr, bad.stderr
    # ... and an accepted one changes what it publishes (n = 5: four joints), from the installed copy.
    # Not paused: while no controller answers, lockstep resends the state, so a late listener gets it.
    proc = subprocess.Popen([str(lib / "simulator"), "--ros-args", "-p", "n:=5"], env=env,
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    states = []
    try:
        with listener(domain) as (node, ex):
            node.create_subscription(JointState, topics.JOINT_STATES, states.append, 10)
            assert spin_until(ex, lambda: bool(states), timeout=60)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    assert list(states[0].name) == ["joint_1", "joint_2", "joint_3", "joint_4"]
    where = subprocess.run([sys.executable, "-c", "import snake_sim; print(snake_sim.__file__)"], env=env,
                           capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert where.stdout.strip().startswith(str(site))
