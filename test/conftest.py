"""Shared fixtures. Every process that may touch ROS gets LOCALHOST discovery and its own domain.

Two tiers: ``pytest -m "not slow"`` is the unit tier (seconds); every test that starts a process or
a ROS context is marked ``@pytest.mark.slow``, and the guard below fails one that is not.
"""

import os
import subprocess
import sys

from support.domains import worker_domain

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(worker_domain(1, 0)))

import pytest  # noqa: E402
from support.robots import make  # noqa: E402


@pytest.fixture
def paper10():
    return make(10)


@pytest.fixture(autouse=True)
def unit_tests_start_no_process(request, monkeypatch):
    """A test outside the slow tier that starts a process or a ROS context fails and says why."""
    if request.node.get_closest_marker("slow"):
        return

    def refuse(*_args, **_kwargs):
        raise AssertionError(f"{request.node.nodeid} starts a process or a ROS context: mark it @pytest.mark.slow")

    monkeypatch.setattr(subprocess.Popen, "__init__", refuse)
    if "rclpy" in sys.modules:
        monkeypatch.setattr(sys.modules["rclpy"], "init", refuse)


@pytest.fixture
def tiny_disk(tmp_path):
    """A 512 KiB file system of its own (tmpfs; needs root, as CI has), unmounted afterwards."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(mount)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {r.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)
