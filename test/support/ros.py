"""Start nodes as subprocesses on a private ROS domain and listen to them from an in-process context."""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from support.domains import worker_domain

from snake_energy.launch.params_file import derived_overrides
from snake_energy.launch.plan import BACKGROUND_NODES, NODE_MODULES, composed_command
from snake_energy.launch.processes import lower_priority
from snake_energy.launch.progress import unmatched_by_simulator
from snake_sim import topics

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "config" / "swim.yaml"
_next_domain = [0]


def fresh_domain() -> int:
    """A domain id for this test alone (ids 101-200): the other xdist worker's tests and this process's
    earlier ones cannot hear it (support.domains.worker_domain)."""
    _next_domain[0] += 1
    return worker_domain(101, _next_domain[0])


def env_for(domain: int) -> dict:
    env = os.environ.copy()
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain)
    return env


@contextmanager
def cpu_load(processes: int = 2, seconds: float = 120.0):
    """Busy loops on this machine's cores for the block (each also stops by itself after ``seconds``)."""
    spin = f"import time\nend = time.monotonic() + {seconds!r}\nwhile time.monotonic() < end: pass"
    procs = [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(processes)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


@contextmanager
def nodes(domain: int, which: dict[str, list[str]], distance: float = 0.0, composed: bool = False,
          background_nice: int = 0, record_to: Path | None = None):
    """Run the named nodes with the default params file plus extra -p overrides (with ``composed``: all
    three in one process, snake_energy.launch.ros.composed, recording every topic to ``record_to`` if given); always
    stop them. ``background_nice``: as `swim --background-nice` does to the energy monitor."""
    derived = derived_overrides(PARAMS, distance)
    procs = []
    try:
        if composed:
            cmd = composed_command(PARAMS, {k: derived[k] + which.get(k, []) for k in derived})
            if record_to is not None:
                cmd[3:3] = ["-o", str(record_to), "--all"]  # after `python -m snake_energy.launch.ros.composed`
            procs.append(subprocess.Popen(cmd, env=env_for(domain), start_new_session=True,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        for node, extra in ({} if composed else which).items():
            cmd = [sys.executable, "-m", NODE_MODULES[node], "--ros-args", "--params-file", str(PARAMS)]
            for o in derived[node] + extra:
                cmd += ["-p", f"{node}:{o}"]
            lower = functools.partial(lower_priority, background_nice) if node in BACKGROUND_NODES else None
            procs.append(subprocess.Popen(cmd, env=env_for(domain), start_new_session=True, preexec_fn=lower,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        yield procs
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@contextmanager
def listener(domain: int):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("test_listener", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        yield node, ex
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def spin_until(ex, predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
        if predicate():
            return True
    return predicate()


DEEP = QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE)


def unpause(node, ex, timeout: float = 30.0) -> None:
    """Release a simulator started with start_paused:=true once our subscriptions are matched."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import SetBool

    diags: list = []
    watch = node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 10)
    client = node.create_client(SetBool, topics.SIMULATOR_PAUSE)
    assert client.wait_for_service(timeout_sec=timeout), "simulator did not come up"
    spin_until(ex, lambda: all(node.count_publishers(t) > 0 for t in (topics.JOINT_STATES,)), timeout)
    spin_until(ex, lambda: False, 0.5)  # the other processes' subscriptions show up in this graph
    # ... and the simulator has matched every one of them (its diagnostics say), so all get t = 0.
    assert spin_until(ex, lambda: not unmatched_by_simulator(
        {t: node.count_subscribers(t) for t in topics.SIMULATOR_STATE}, simulator_status(diags)), timeout), \
        f"the simulator did not match every subscription: {simulator_status(diags)}"
    node.destroy_subscription(watch)
    # Our own subscriptions have matched every publisher the graph shows (the monitor's, say, not only
    # the simulator's): a test that listens to them gets their first messages too.
    assert spin_until(ex, lambda: all(s.get_publisher_count() >= node.count_publishers(s.topic_name)
                                      for s in node.subscriptions), timeout), "our subscriptions did not match"
    future = client.call_async(SetBool.Request(data=False))
    assert spin_until(ex, future.done, timeout), "pause service did not answer"


def simulator_status(diags) -> dict:
    """Key/values of the newest simulator status among received DiagnosticArrays ({} if none)."""
    for m in reversed(diags):
        for st in m.status:
            if st.name == topics.SIMULATOR_STATUS:
                return {kv.key: kv.value for kv in st.values}
    return {}


def monitor_caught_up(diags: list) -> float | None:
    """The newest stamp the energy monitor says it has taken both its input streams to (s), from the
    received DiagnosticArrays; None before it says."""
    for m in reversed(diags):
        for st in m.status:
            if st.name == topics.MONITOR_STATUS:
                values = {kv.key: kv.value for kv in st.values}
                if topics.MONITOR_CAUGHT_UP in values:
                    return float(values[topics.MONITOR_CAUGHT_UP])
    return None
