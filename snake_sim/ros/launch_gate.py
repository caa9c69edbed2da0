"""The start gate between ``swim`` and the nodes it starts: a node imports its modules (seconds of
numba, numpy and rclpy) while the launcher still listens for a free ROS domain, and joins ROS only
when the launcher tells it which domain, or leaves quietly when the swim does not start. ROS-free.

The launcher passes each child the read end of a pipe and names it in ``SNAKE_LAUNCH_GATE``; a node
started any other way (``ros2 run``, a script) has no gate and goes straight on.
"""

from __future__ import annotations

import os
import sys

GATE_ENV = "SNAKE_LAUNCH_GATE"


def wait_for_launcher() -> None:
    """Block until the launcher opens the gate: then ``ROS_DOMAIN_ID`` is the domain it chose. If it
    closes the gate without a domain (the swim did not start), exit 0 with nothing done."""
    fd_text = os.environ.pop(GATE_ENV, None)
    if fd_text is None:
        return
    try:
        with os.fdopen(int(fd_text), "r") as gate:
            line = gate.readline().strip()
    except (ValueError, OSError) as exc:
        print(f"{GATE_ENV}={fd_text!r} is not a start gate this process can read ({exc}); unset it to "
              "start without swim", file=sys.stderr)
        raise SystemExit(2) from None
    if not line:
        raise SystemExit(0)
    if not line.isdigit():
        print(f"the launcher's start gate gave {line!r}, not a ROS domain id", file=sys.stderr)
        raise SystemExit(2)
    os.environ["ROS_DOMAIN_ID"] = line
