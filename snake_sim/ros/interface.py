"""What the nodes share: QoS, stamps, joint names, parameter and message checks.

Imports rclpy message types only; the physics stays in the ROS-free modules.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from snake_sim import topics
from snake_sim.arrays import Floats
from snake_sim.node_params import ParamInfo, help_text, parameters
from snake_sim.robot.robot_description import joint_names  # noqa: F401 - the nodes call it ros.joint_names
from snake_sim.ros.launch_gate import wait_for_launcher
from snake_sim.ros.publisher_lock import PublisherLock

SHUTDOWN_LIMIT = 5.0  # s a node may take to shut down cleanly after a signal before it exits anyway

# Every state and command must arrive: reliable, and a writer history of 10 s at 1 kHz, because a
# reliable keep-last writer overwrites samples a slow reader (a CPU-starved recorder) has not
# received yet, and a CPU-starved recorder on 2 cores falls more than a second behind. Writer depth
# costs no speed (reader depth does: benchmarks/bench_lockstep.py).
QOS_STREAM = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# For consumers that may fall behind a burst and must still see every sample (energy monitor);
# 1 s at 1 kHz: a deeper reader history slows the lockstep loop (benchmarks/bench_lockstep.py).
QOS_DEEP = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
# Gains are state: late joiners get the last value.
QOS_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
QOS_CLOCK = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
# ros2_control's topic-based hardware interface: it publishes commands with rclcpp::QoS(1) (reliable,
# volatile, depth 1: the newest command is the one that counts) and reads states with SensorDataQoS
# (best effort, which a reliable writer serves).
QOS_ROBOT_COMMANDS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
# /tf as tf2_ros's TransformBroadcaster offers it.
QOS_TF = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def to_stamp(nanoseconds: int) -> Time:
    """A builtin_interfaces/Time of ``nanoseconds``."""
    return Time(sec=int(nanoseconds // 1_000_000_000), nanosec=int(nanoseconds % 1_000_000_000))


class MessageRejected(ValueError):
    """A message that fails validation; the reason is the text."""


def optional_array(field: str, values: Floats, length: int) -> np.ndarray | None:
    """None for an empty array field, else :func:`checked_array`."""
    return None if len(values) == 0 else checked_array(field, values, length)


def checked_array(field: str, values: Floats, length: int) -> np.ndarray:
    """A message's array field as floats; MessageRejected unless it holds ``length`` finite values."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (length,):
        raise MessageRejected(f"{field} has {arr.size} values, expected {length}")
    if not np.isfinite(arr).all():  # the method: half the cost of np.all on these short arrays
        raise MessageRejected(f"{field} contains NaN or inf")
    return arr


def check_names(names: Sequence[str], expected: list[str]) -> None:
    """MessageRejected unless ``names`` are the robot's joint names, in order."""
    if list(names) != expected:
        shown = list(names)[:4]
        raise MessageRejected(f"joint names {shown}{'...' if len(names) > 4 else ''} do not match "
                              f"{expected[:2]}..{expected[-1:]} ({len(expected)} joints)")


def joint_arrays(msg, names: list[str], fields: Sequence[str]) -> list[np.ndarray]:
    """The named JointState arrays, checked: names must equal ``names``, each array full and finite."""
    check_names(msg.name, names)
    return [checked_array(f, getattr(msg, f), len(names)) for f in fields]


def declare_fields(node, config_class) -> dict:
    """Declare one ROS parameter per field of a config dataclass (:mod:`snake_sim.node_params`), with
    the field's default and a ParameterDescriptor carrying its description, unit, range and whether it
    may change at runtime; the values given (params file, -p) as a dict for the dataclass. Tuples become
    lists; an empty list, which has no ROS type of its own, is declared as a double array; a per-joint
    field takes a number or a list. A number field's range is rcl's FloatingPointRange or IntegerRange,
    so rcl refuses an out-of-range ``ros2 param set`` by itself; a value given at start-up that is out
    of range is a ValueError saying the declared rule."""
    values = {}
    for f, info in parameters(config_class):
        default = list(f.default) if isinstance(f.default, tuple) else f.default
        kind = Parameter.Type.DOUBLE_ARRAY if default == [] else default
        try:
            value = node.declare_parameter(f.name, kind, descriptor(f.name, info, default)).value
        except InvalidParameterValueException:
            # rcl's own words name neither the rule nor the unit: take the value without the range and
            # let the declaration say what it needs.
            value = node.declare_parameter(f.name, kind, descriptor(f.name, info, default, ranged=False)).value
            info.check(f.name, value)
            raise
        values[f.name] = () if value is None else value
    return values


def descriptor(name: str, info: ParamInfo, default: object, ranged: bool = True) -> ParameterDescriptor:
    """The ParameterDescriptor of a declared field (its range for a float or int default)."""
    out = ParameterDescriptor(
        name=name, description=f"{info.description}{f' [{info.unit}]' if info.unit else ''}",
        additional_constraints=info.constraint(), read_only=not info.runtime, dynamic_typing=info.per_joint)
    kind = None if isinstance(default, bool) else type(default) if isinstance(default, int | float) else None
    bounds = info.bounds(kind) if ranged and kind is not None else None
    if bounds is not None and kind is float:
        out.floating_point_range = [FloatingPointRange(from_value=bounds[0], to_value=bounds[1], step=0.0)]
    elif bounds is not None:
        out.integer_range = [IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]), step=0)]
    return out


def domain_conflict(node) -> str | None:
    """Why this ROS domain seems to hold more than one swim (their messages would mix), or None: a
    second publisher of a topic that only one node of a swim publishes."""
    for topic in topics.SINGLE_PUBLISHER:
        if node.count_publishers(topic) > 1:
            names = sorted(i.node_name for i in node.get_publishers_info_by_topic(topic))
            return f"several nodes publish {topic} ({', '.join(names)}): two swims on this ROS domain?"
    return None


class TrustedInputs:
    """A node's inputs whose first publisher is locked in (:mod:`snake_sim.ros.publisher_lock`): messages that
    arrive while a topic has more than one publisher are refused, and :meth:`problems` says why the
    node's results are not to be trusted."""

    def __init__(self, node) -> None:
        self.node = node
        self.locks: dict[str, PublisherLock] = {}
        self.reported: set[str] = set()

    def subscribe(self, msg_type, topic: str, callback: Callable, qos, raw: bool = False, each_message: bool = True):
        """``node.create_subscription`` with the lock. ``each_message``: count the publishers at every
        message (a few microseconds; for the pose-rate topics), else only in :meth:`problems`."""
        lock = self.locks[topic] = PublisherLock(topic)
        count = self.node.count_publishers

        def guarded(msg) -> None:
            publishers = count(topic)
            if lock.gid is None and publishers == 1:
                self._look(lock)  # the first message's sender is the one trusted
            if lock.admit(publishers):
                callback(msg)
            else:
                self._look(lock)

        def first_only(msg) -> None:
            if lock.gid is None and count(topic) == 1:
                self._look(lock)
            callback(msg)

        return self.node.create_subscription(msg_type, topic, guarded if each_message else first_only, qos, raw=raw)

    def _look(self, lock: PublisherLock) -> None:
        lock.on_graph((bytes(i.endpoint_gid), i.node_name) for i in self.node.get_publishers_info_by_topic(lock.topic))
        problem = lock.problem
        if problem is not None and lock.topic not in self.reported:
            self.reported.add(lock.topic)
            self.node.get_logger().error(problem)

    def problems(self) -> list[str]:
        """Look at the graph now (call it once a second); one line per topic that had an intruder."""
        for lock in self.locks.values():
            self._look(lock)
        return [lock.problem for lock in self.locks.values() if lock.problem is not None]


def ensure_localhost_discovery() -> None:
    """Never multicast onto the network (see README); respect an explicit user choice."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def stop_on_signals(exit_after: float | None = None) -> dict:
    """SIGINT, SIGTERM and SIGHUP set ``flag["signal"]`` instead of raising, so a loop can finish its
    work (drain a recorder, stop a player between messages). With ``exit_after``, a process whose clean
    shutdown has not ended that many seconds after the signal exits anyway: a stuck shutdown must not
    leave an orphan."""
    flag: dict = {"signal": None}

    def on_signal(signum, _frame) -> None:
        if flag["signal"] is None and exit_after is not None:
            timer = threading.Timer(exit_after, os._exit, args=(128 + signum,))
            timer.daemon = True  # a clean exit does not wait for it
            timer.start()
        flag["signal"] = signum

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    return flag


def make_executor(preferred: str = "events", context=None):
    """``events``: rclpy's EventsExecutor (experimental in Jazzy; a quarter of the per-callback overhead
    of the SingleThreadedExecutor, which bounds the lockstep rate); ``single``: the classic one, for
    nodes that must take every message of a burst (docs/ros.md). SNAKE_EXECUTOR overrides both.
    ``context``: the rclpy context of the nodes it will serve (default: the global one)."""

    if os.environ.get("SNAKE_EXECUTOR", preferred) == "single":
        return SingleThreadedExecutor(context=context)

    return EventsExecutor(context=context)


class Ticks(NamedTuple):
    """A node's periodic work, run by :func:`spin` at its deadlines."""

    seconds_until_due: Callable[[], float | None]  # <= 0: due now; None: nothing scheduled
    on_due: Callable[[], object]


def spin(executor, keep_going: Callable[[], bool], ticks: Ticks | None = None) -> None:
    """``executor.spin_once`` in bounded waits while ``keep_going()``; with ``ticks``, their work runs from
    this loop at each deadline, the wait ending there. A 1 kHz rclpy timer cost the realtime simulator
    more: the EventsExecutor wakes a timer thread and hands the event over every period."""
    while keep_going():
        wait = 0.1  # s: signals are checked at least this often
        left = None if ticks is None else ticks.seconds_until_due()
        if ticks is not None and left is not None and left <= 0:
            ticks.on_due()
            left = ticks.seconds_until_due()  # still <= 0 while catching up: serve what came in, go on
        if left is not None:
            wait = max(0.0, min(wait, left))
        executor.spin_once(timeout_sec=wait)


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the program's own arguments, argv[0] with the --ros-args sections for rclpy.init). Unlike
    rclpy's remove_ros_args this leaves a ``FROM:=TO`` among the program's own arguments alone (rcl
    would take it for a deprecated remap rule)."""
    argv = list(argv)
    own, ros = argv[:1], argv[:1]
    inside = False
    for arg in argv[1:]:
        if arg == "--ros-args":
            inside = True
            ros.append(arg)
        elif inside and arg == "--":
            inside = False
        else:
            (ros if inside else own).append(arg)
    return own, ros


def answer_help(node: str, summary: str, config_class, args=None) -> None:
    """``-h`` / ``--help`` before any ``--ros-args``: print the node's parameters and exit 0, without
    creating a node (or waiting for the suite)."""
    argv = list(sys.argv[1:] if args is None else args[1:])
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if "-h" in own or "--help" in own:
        print(help_text(node, summary, config_class))
        sys.exit(0)


def parameter_error_line(exc: Exception) -> str | None:
    """One line for rclpy's refusal of a parameter's type or value (its own text spans many lines)."""

    if not isinstance(exc, ParameterException):
        return None
    return " ".join(str(exc).split())


def run_node(node_class, args=None, executor_kind: str = "events") -> None:
    """rclpy boilerplate for a node's main(): init, construct, spin, clean shutdown on Ctrl-C/SIGTERM.

    Signals only set a flag that the spin loop checks every 0.1 s: rclpy.try_shutdown() called from the
    signal handler while the EventsExecutor waited deadlocked now and then on a loaded machine (the
    node then outlived its launcher). A node whose parameters are impossible raises ValueError in its
    constructor: logged, exit 2."""


    wait_for_launcher()  # started by swim: imports done, join the domain it chose
    stop = stop_on_signals(exit_after=SHUTDOWN_LIMIT)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = node_class()
        executor = make_executor(executor_kind)
        executor.add_node(node)
        # Bounded waits: the EventsExecutor of these wheels never wakes for timers in a blocking spin().
        take_over = getattr(node, "take_over_ticks", None)
        spin(executor, lambda: rclpy.ok() and stop["signal"] is None, take_over() if take_over else None)
    except (ValueError, ParameterException) as exc:
        print(f"{node_class.__name__}: invalid parameters: {parameter_error_line(exc) or exc}", file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def applied_work(msg) -> tuple[float, float]:
    """(work J, power W) from a /snake/applied_work JointState; MessageRejected if it is not one."""
    if list(msg.name) != [topics.APPLIED_WORK_NAME] or len(msg.position) != 1 or len(msg.velocity) != 1:
        raise MessageRejected(f"expected name [{topics.APPLIED_WORK_NAME}] with one position and one velocity")
    work, power = float(msg.position[0]), float(msg.velocity[0])
    if not (math.isfinite(work) and math.isfinite(power)):
        raise MessageRejected("NaN or inf")
    return work, power
