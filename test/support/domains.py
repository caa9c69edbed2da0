"""ROS domain ids for test processes, ROS-free (conftest.py and support.ros take theirs here)."""

import os


def worker_domain(first: int, serial: int) -> int:
    """The ``serial``-th domain id of this pytest process among the 100 from ``first``. pytest-xdist's
    workers run ROS tests side by side, so each worker takes every ``count``-th id (gw0 the first, gw1
    the second, ...): two workers' tests never share a domain; the pid spreads separate runs."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    per_worker = 100 // count
    return first + worker % count + count * ((os.getpid() + serial) % per_worker)
