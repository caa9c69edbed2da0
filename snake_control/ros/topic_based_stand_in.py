"""A stand-in for ros2_control driving this simulator through the topic-based hardware interface.

ros2_control is not on PyPI, so the tests and ``benchmarks/bench_realtime.py`` use this instead. It
does on the wire what the controller manager with ``topic_based_ros2_control/TopicBasedSystem`` and a
forward position controller does, and nothing more:

- reads ``sensor_msgs/JointState`` states from the states topic with the sensor-data QoS (best effort,
  depth 5), keeping the latest, as ``TopicBasedSystem::read`` does;
- every cycle publishes one ``sensor_msgs/JointState`` on the commands topic with QoS depth 1
  (reliable): ``name`` = every joint of the ``<ros2_control>`` block, ``position`` filled (the joints'
  one command interface), ``velocity`` and ``effort`` empty, the stamp the node's clock now, as
  ``TopicBasedSystem::write`` does with ``trigger_joint_command_threshold`` -1;
- the forward controller's targets are the gait's reference phi*(t) (eq. 19) at the state's stamp.

A cycle runs on a timer at ``rate`` Hz (the controller manager's update rate) or, with ``rate`` 0, once
per state received (what a lockstep simulator needs).
"""

from __future__ import annotations

import argparse
import sys

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import JointState

from snake_control.gait import Gait
from snake_sim import defaults, stamps
from snake_sim.cli.help_format import DefaultsHelpFormatter
from snake_sim.robot.robot_description import joint_names
from snake_sim.ros import interface as ros

# The plugin's publisher: rclcpp::QoS(1).
COMMANDS_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)


class TopicBasedStandIn:
    """Attach to ``node``; counts what it read and wrote."""

    def __init__(self, node, gait: Gait, rate: float = 0.0, joint_commands_topic: str = "/robot_joint_commands",
                 joint_states_topic: str = "/robot_joint_states", names: list[str] | None = None) -> None:
        self.node, self.gait = node, gait
        self.names = names if names is not None else joint_names(gait.n)
        self.latest: JointState | None = None
        self.states = 0
        self.commands = 0
        self.publisher = node.create_publisher(JointState, joint_commands_topic, COMMANDS_QOS)
        node.create_subscription(JointState, joint_states_topic, self.on_state, qos_profile_sensor_data)
        self.timer = node.create_timer(1.0 / rate, self.cycle) if rate > 0 else None

    def on_state(self, msg: JointState) -> None:
        """A robot state: the latest is what the next controller-manager cycle reads."""
        self.latest = msg
        self.states += 1
        if self.timer is None:
            self.cycle()

    def cycle(self) -> None:
        """read(), the forward position controller's update(), write()."""
        if self.latest is None:
            return
        phi_ref, _, _ = self.gait.reference(stamps.stamp_seconds(self.latest.header.stamp))
        command = JointState(name=self.names, position=[float(v) for v in phi_ref])
        command.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(command)
        self.commands += 1


def main(argv: list[str] | None = None) -> None:
    """``python -m snake_control.ros.topic_based_stand_in [--rate HZ] [--n N] [--alpha --omega --delta DEG]``:
    the stand-in as its own process (benchmarks/bench_realtime.py --topic-based)."""


    own, ros_args = ros.split_ros_args(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(prog="topic_based_stand_in", formatter_class=DefaultsHelpFormatter,
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="controller-manager cycles per second (Hz); "
                        "0: one per state received")
    parser.add_argument("--n", type=int, default=defaults.N_LINKS, help="number of links")
    parser.add_argument("--alpha", type=float, default=defaults.ALPHA_DEG, help="gait amplitude (deg)")
    parser.add_argument("--omega", type=float, default=defaults.OMEGA_DEG_S, help="gait frequency (deg/s)")
    parser.add_argument("--delta", type=float, default=defaults.DELTA_DEG, help="phase offset (deg)")
    args = parser.parse_args(own[1:])
    if not (args.rate >= 0 and 2 <= args.n <= defaults.MAX_LINKS):
        parser.error("--rate must be >= 0 Hz and --n 2..100")
    gait = Gait.from_degrees(args.n, args.alpha, args.omega, args.delta, 0.0)

    class StandInNode(Node):
        def __init__(self) -> None:
            super().__init__("topic_based_ros2_control_stand_in")
            self.stand_in = TopicBasedStandIn(self, gait, rate=args.rate)

    ros.ensure_localhost_discovery()
    ros.run_node(StandInNode, ros_args)


if __name__ == "__main__":
    main()
