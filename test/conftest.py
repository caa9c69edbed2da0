"""Shared fixtures. Every process that may touch ROS gets LOCALHOST discovery and its own domain.

Two tiers: ``pytest -m "not slow"`` is the unit tier (seconds); every test that starts a process or
a ROS context is marked ``@pytest.mark.slow``, and the guard below fails one that is not.
"""

import os
import subprocess
import sys

from domains import worker_domain

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(worker_domain(1, 0)))

import pytest  # noqa: E402

from snake_control.controller import GaitController  # noqa: E402
from snake_control.gait import Gait  # noqa: E402
from snake_control.pd import JointPD  # noqa: E402
from snake_sim.model import SnakeModel  # noqa: E402
from snake_sim.params import load_preset  # noqa: E402


def make(n: int = 10, alpha: float = 20.0, omega: float = 70.0, delta: float = 20.0, shape: str = "lateral_undulation",
         preset: str = "paper", current=(0.0, 0.0), feedforward: str = "acceleration"):
    model = SnakeModel(load_preset(preset, n=n, current=current))
    gait = Gait.from_degrees(n, alpha, omega, delta, shape=shape)
    ctrl = GaitController(gait, JointPD.create(n - 1, feedforward=feedforward))
    return model, ctrl


def read_all(bag) -> dict[str, list]:
    """topic -> [(log time, message)] of a bag, read with rosbags (strict CDR sizes)."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for conn, log_time, raw in reader.messages():
            out.setdefault(conn.topic, []).append((log_time, reader.deserialize(raw, conn.msgtype)))
    return out


def ns(msg) -> int:
    """A recorded message's header stamp in integer nanoseconds."""
    from snake_sim.stamps import stamp_ns

    return stamp_ns(msg.header.stamp)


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
