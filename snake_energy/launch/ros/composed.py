"""The simulator, controller and energy monitor (and, with -o, the recorder) in one process on one
executor: ``swim --composed``, for the fastest offline run.

    python -m snake_energy.launch.ros.composed [-o BAG --all [--custom-data K=V ...]] --ros-args --params-file F ...

The nodes are the same classes as the separate executables, with the same parameters (node-scoped
``-p simulator:name:=value`` overrides work as they do for separate processes). The simulator hands
each state to the controller and the controller each command to the simulator straight through the
process (snake_sim.ros.in_process); both still publish them on /joint_states and /joint_command for every
other subscriber, from Fast DDS's asynchronous publication thread (nothing in the loop waits for a
send), and a recorder in the process (-o) takes their bytes, and those of the nodes' other busy
topics, as they are published; a child process writes its file. Separate processes stay the default:
that is what ``ros2 run`` users get.
"""

from __future__ import annotations

import os
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.signals import SignalHandlerOptions

from snake_control.ros.controller_node import ControllerNode
from snake_energy.ros.monitor_node import EnergyMonitorNode
from snake_sim import topics
from snake_sim.bag.ros import recorder_node
from snake_sim.bag.writer_process import BagWriterProcess
from snake_sim.ros import interface as ros
from snake_sim.ros.in_process import Trampoline, record_as_published
from snake_sim.ros.launch_gate import wait_for_launcher
from snake_sim.ros.simulator_node import SimulatorNode

FLUSH_TIMEOUT = 2.0  # s in all for the subscribers to acknowledge the last messages of a stopped loop


def connect(simulator: SimulatorNode, controller: ControllerNode, executor,
            recorder: recorder_node.RecorderNode | None = None, monitor: EnergyMonitorNode | None = None) -> Trampoline:
    """States and commands between the two straight through the process (snake_sim.ros.in_process), unless
    the simulator takes ros2_control's topic-based commands, which no controller here sends; and with a
    recorder in the process, the nodes' busy topics (topics.RECORDED_IN_PROCESS) straight to it as they
    are published."""
    trampoline = Trampoline(executor)
    if simulator.topic_commands is None:
        simulator.connect_in_process(controller.take_state, trampoline)
        controller.connect_in_process(simulator.take_command, trampoline)
        if recorder is not None:
            record = recorder.take_in_process(list(topics.RECORDED_IN_PROCESS))
            for node in (n for n in (simulator, controller, monitor) if n is not None):
                for publisher in node.publishers:
                    if publisher.topic_name in topics.RECORDED_IN_PROCESS:
                        record_as_published(publisher, record)
    return trampoline


def flush(nodes, timeout: float = FLUSH_TIMEOUT) -> None:
    """Wait until every subscriber has acknowledged what the nodes published: sent asynchronously, the
    last messages may still be queued when the loop stops."""

    deadline = time.monotonic() + timeout
    for node in nodes:
        for publisher in node.publishers:
            left = deadline - time.monotonic()
            if left <= 0 or not publisher.wait_for_all_acked(Duration(seconds=left)):
                return


def main(argv: list[str] | None = None) -> int:
    """The composed process: the exit status (2: invalid parameters, 3: the bag could not be written)."""
    argv = list(sys.argv if argv is None else argv)
    own = rclpy.utilities.remove_ros_args(argv)[1:]
    if own and own[0] in ("-h", "--help"):
        print((__doc__ or "").strip() + "\n\nThe recording options are snake-bag record's; each node's parameters: "
              "simulator --help, controller --help, energy_monitor --help.")
        return 0
    record = recorder_node.parse_args(own, prog="composed") if own else None
    ros.ensure_localhost_discovery()
    # The bag's file is written by a process of its own, on the other CPU (snake_sim.bag.writer_process),
    # started now so that its imports overlap the launcher's domain check.
    writer_process = BagWriterProcess() if record is not None else None
    wait_for_launcher()  # started by swim: nothing is created before the swim starts
    writer = None
    if record is not None:
        try:
            writer = recorder_node.open_writer(record, writer_process)
        except recorder_node.RecorderStartError as exc:
            print(exc.line, file=sys.stderr)
            return exc.code
    stop = ros.stop_on_signals(exit_after=recorder_node.DRAIN_LIMIT + 60.0)
    # The loop hands states and commands over in the process, so nothing here waits for a message to
    # go out: Fast DDS sends them from its own thread, on the other CPU, not from the loop's.
    os.environ.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    nodes: list = []
    recorder = None
    executor = ros.make_executor("events")
    try:
        try:
            if writer is not None and record is not None:  # first, so that it hears the first state
                recorder = recorder_node.RecorderNode(writer, record.topics, record.all, record.exclude,
                                                      regex=record.regex, exclude_topics=record.exclude_topics)
                nodes.append(recorder)
            nodes += [SimulatorNode(), ControllerNode(), EnergyMonitorNode()]
        except ValueError as exc:
            print(f"composed: invalid parameters: {exc}", file=sys.stderr)
            return 2  # the finally below still closes the bag
        run_loop(nodes, recorder, executor, stop)
    finally:
        # The exit status: the recorder's (3: the bag could not be written), else 0.
        recorded = recorder_node.finish(writer, recorder) if writer is not None and recorder is not None else 0
        if writer is not None and recorder is None:
            writer.close()
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return recorded


def run_loop(nodes: list, recorder: recorder_node.RecorderNode | None, executor, stop: dict) -> None:
    """Spin the connected nodes until a signal, a shutdown or the recorder's write error; then stop the
    loop and let the recorder drain what it still holds."""
    for node in nodes:
        executor.add_node(node)
    simulator = next(node for node in nodes if isinstance(node, SimulatorNode))
    controller = next(node for node in nodes if isinstance(node, ControllerNode))
    monitor = next(node for node in nodes if isinstance(node, EnergyMonitorNode))
    trampoline = connect(simulator, controller, executor, recorder, monitor)
    ros.spin(executor, lambda: stop["signal"] is None and rclpy.ok()
             and (recorder is None or recorder.write_error is None), simulator.take_over_ticks())
    trampoline.close()
    flush(nodes)
    if recorder is not None:
        # The loop stops first: spinning the simulator while draining would keep it stepping, and
        # the recorder would chase it until the drain limit.
        for node in nodes:
            if node is not recorder:
                executor.remove_node(node)
        recorder_node.drain(recorder, recorder_node.by_executor(executor, recorder))


if __name__ == "__main__":
    sys.exit(main())
