"""The launcher's own node: releases the paused simulator once every listener is matched, then feeds
the swim's messages to a :class:`~snake_energy.launch.progress.SwimProgress` until it says the swim is
over. It takes raw bytes on the EventsExecutor: about ten messages per pose, and as message objects on
the classic executor they cost the launcher enough CPU, in bursts, to delay the simulator's ticks."""

from __future__ import annotations

import functools
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from std_msgs.msg import Float64
from std_srvs.srv import SetBool

from snake_energy.launch.plan import LaunchError, SwimPlan
from snake_energy.launch.processes import Children, exit_description
from snake_energy.launch.progress import (
    LAUNCHER_NODE,
    SUMMARY_ENERGY,
    Next,
    SwimProgress,
    not_listening,
    swim_node_names,
    unmatched_by_simulator,
)
from snake_sim import topics
from snake_sim.ros import cdr
from snake_sim.ros import interface as ros
from snake_sim.stamps import stamp_seconds

RELEASE_TIMEOUT = 60.0  # s for every node to come up and subscribe
# s after the simulator's publishers appear that observers already on the domain get to subscribe:
# recorders poll discovery (rosbag2 every 0.1 s by default, snake-bag record every second).
JOIN_GRACE = 2.0
PROGRESS_EVERY = 5.0  # s of wall time between progress lines


class Watcher:
    """rclpy node and executor in a private context; ``run`` follows the swim and returns its summary."""

    def __init__(self, plan: SwimPlan, children: Children, observers=()) -> None:


        self.plan, self.children = plan, children
        self.observers = {name.rsplit("/", 1)[-1] for name in observers}
        self.simulator_seen: float | None = None
        self.progress = SwimProgress(plan.distance, plan.duration, follows_path=plan.path is not None)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(LAUNCHER_NODE, context=self.context)
        raw = functools.partial(self.on_raw, cdr.CdrError)
        for name in (*SUMMARY_ENERGY, topics.ENERGY_MEASURED):
            topic = topics.energy(name)
            self.node.create_subscription(Float64, topic, functools.partial(
                raw, topic, cdr.decode_float64, functools.partial(self.on_energy, name)), ros.QOS_STREAM, raw=True)
        # Progress from the decimated pose (its last one is stamped at the stop), never from /clock.
        self.node.create_subscription(PoseStamped, topics.POSE, functools.partial(
            raw, topics.POSE, cdr.decode_header_stamp, self.on_pose_stamp), 10, raw=True)
        # The loop's last odometry stamp, to know when the monitor has reached it.
        self.node.create_subscription(Odometry, topics.ODOM, functools.partial(
            raw, topics.ODOM, cdr.decode_header_stamp, self.on_odometry_stamp), 10, raw=True)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.on_diagnostics, 10)
        if plan.path is not None:
            self.node.create_subscription(DiagnosticArray, topics.GUIDANCE, self.on_guidance, ros.QOS_DEEP)
        self.pause = self.node.create_client(SetBool, topics.SIMULATOR_PAUSE)
        self.set_bool = SetBool.Request
        self.executor = ros.make_executor(context=self.context)
        self.executor.add_node(self.node)

    def on_raw(self, error_type, topic: str, decode, handle, data: bytes) -> None:
        """A raw message decoded with ``decode`` and handed to ``handle``; logged and dropped if it is garbage."""
        try:
            value = decode(data)
        except error_type as exc:
            self.node.get_logger().warn(f"ignored a malformed {topic} message: {exc}", throttle_duration_sec=5.0)
            return
        handle(value)

    def on_energy(self, name: str, value: float) -> None:
        """An energy figure from the monitor."""
        self.progress.on_energy(name, value, time.monotonic())

    def on_pose_stamp(self, stamp_ns: int) -> None:
        """A pose's stamp: the swim's simulation time."""
        self.progress.on_sim_time(stamp_seconds(stamp_ns))

    def on_odometry_stamp(self, stamp_ns: int) -> None:
        """An odometry's stamp: the loop's last one, for the monitor's catch-up."""
        self.progress.on_odometry(stamp_seconds(stamp_ns))

    def on_diagnostics(self, msg) -> None:

        """A /diagnostics array: each status to the progress."""
        for st in msg.status:
            self.progress.on_status(st.name, st.level == DiagnosticStatus.ERROR, st.message,
                                    {kv.key: kv.value for kv in st.values})

    def on_guidance(self, msg) -> None:
        """The guidance's status, at its stamp."""
        for st in msg.status:
            self.progress.on_guidance({kv.key: kv.value for kv in st.values}, stamp_seconds(msg.header.stamp))

    def spin(self, seconds: float = 0.05) -> None:
        """Serve the watcher's subscriptions for at most ``seconds``."""
        self.executor.spin_once(timeout_sec=seconds)

    def check_children(self, during: str) -> None:
        """LaunchError naming the children that died ``during`` a phase of the swim."""
        dead = self.children.dead()
        if dead:
            what = "; ".join(f"{k} {exit_description(self.children.procs[k].returncode)}" for k in dead)
            raise LaunchError(f"{what} {during}")

    def ready(self) -> tuple[bool, list[str]]:
        """(every listener subscribed and matched by the simulator, the topics it has not matched yet)."""
        def subscribers(topic: str) -> set[str]:
            return {i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)}

        if not_listening(subscribers, self.children.procs, self.plan.recording, self.plan.energy_source,
                         self.plan.external_controller):
            return False, []
        # Observers: the nodes the domain check saw, and any other node this graph shows by now that is
        # not one of the swim's (the domain check's discovery may have been too short to see them).
        suite = swim_node_names(self.children.procs, self.plan.recording)
        self.observers |= {name for name, _ in self.node.get_node_names_and_namespaces()} - suite
        if self.observers:
            if self.simulator_seen is None and self.node.count_publishers(topics.JOINT_STATES):
                self.simulator_seen = time.monotonic()
            if self.simulator_seen is None or time.monotonic() < self.simulator_seen + JOIN_GRACE:
                return False, []
        ours = suite | self.observers
        external = self.plan.external_controller
        state_topics = topics.SIMULATOR_STATE + ((external[1],) if external else ())
        expected = {t: sum(1 for i in self.node.get_subscriptions_info_by_topic(t) if i.node_name in ours)
                    for t in state_topics}
        waiting = unmatched_by_simulator(expected, self.progress.simulator_status)
        return not waiting, waiting

    def release(self) -> None:
        """Unpause the simulator once the controller, the monitor, the guidance (if any) and the recorder
        (if recording) listen and the simulator's own publishers have matched each of them. Discovery is
        seen from each side separately: a subscription this process sees may not be matched by the
        simulator yet, and a message sent then is lost (a monitor that missed t = 0 would count its
        energy from the next pose)."""
        # A controller from outside the swim comes when its user starts it: it may take the whole swim's time.
        external = self.plan.external_controller
        deadline = time.monotonic() + (self.plan.time_limit if external else RELEASE_TIMEOUT)
        told = False
        while True:
            ready, waiting = self.ready()
            if ready and self.pause.service_is_ready():
                break
            self.spin()
            self.check_children("during start-up")
            if external and not told and not self.plan.json:
                told = True
                print(f"swim: waiting for a controller on {external[1]} and {external[0]} (ros2_control with "
                      "TopicBasedSystem, docs/hil.md)", file=sys.stderr, flush=True)
            if time.monotonic() > deadline:
                raise LaunchError(f"the nodes did not come up (no subscriptions / pause service) within "
                                  f"{RELEASE_TIMEOUT:g} s" + (f"; the simulator has not matched {', '.join(waiting)}"
                                                               if waiting else ""))
        # The other nodes' publishers matched in the same discovery round; their first messages answer
        # the simulator's, so a short margin covers their side.
        settle = time.monotonic() + 0.5
        while time.monotonic() < settle:
            self.spin()
        future = self.pause.call_async(self.set_bool(data=False))
        while not future.done():
            self.spin()
            if time.monotonic() > deadline + 10:
                raise LaunchError("the simulator's pause service did not answer")

    def run(self, quiet: bool) -> dict:
        """Release, follow until the swim is over or the wall-time limit; the summary."""
        self.release()
        start = last_print = time.monotonic()
        pausing = None
        while True:
            self.spin()
            now = time.monotonic()
            self.check_children("before the swim ended")
            if self.progress.errors:
                raise LaunchError("; ".join(self.progress.errors))
            if pausing is not None and pausing.done():
                self.progress.on_paused(now)
            action = self.progress.step(now)
            if action is Next.PAUSE:
                pausing = self.pause.call_async(self.set_bool(data=True))
            if action is Next.DONE or now - start > self.plan.time_limit:
                break
            if not quiet and now - last_print > PROGRESS_EVERY:
                last_print = now
                print(self.progress.where(), file=sys.stderr, flush=True)
        return self.progress.summary(time.monotonic() - start, self.plan.path)

    def close(self) -> None:

        """Leave ROS: the node and its context."""
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def watch(plan: SwimPlan, children: Children, observers=()) -> dict:
    """Follow the swim to its end and return its summary (the watcher joins the swim's domain)."""
    watcher = Watcher(plan, children, observers)
    try:
        return watcher.run(quiet=plan.json)
    finally:
        watcher.close()

