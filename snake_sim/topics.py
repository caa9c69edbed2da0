"""Every topic and service name of the suite, and the names inside its messages: the one home for them.

ROS-free (plain strings), so the bag analysis, the launcher, the benchmarks and the tests use the same
names as the nodes without importing rclpy. docs/ros.md lists what each carries.
"""

from __future__ import annotations

# The control loop (1 kHz in lockstep and real time).
JOINT_STATES = "/joint_states"  # sensor_msgs/JointState: phi, phid, applied torque; stamp = sim time
JOINT_COMMAND = "/joint_command"  # sensor_msgs/JointState: u_k (effort), phi*_k, phid*_k; stamp = the state's
GAINS = "/joint_command/gains"  # std_msgs/Float64MultiArray [kp..., kd...], transient local
EFFORT_COMMANDS = "/effort_controller/commands"  # std_msgs/Float64MultiArray, ros2_control effort form
CLOCK = "/clock"  # rosgraph_msgs/Clock

# The robot's body and its work, decimated.
REFERENCE = "/snake/joint_reference"  # sensor_msgs/JointState: phi*, phid*
POSE = "/snake/pose"  # geometry_msgs/PoseStamped: the CM and the mean link heading
ODOM = "/snake/odom"  # nav_msgs/Odometry
LINKS = "/snake/links"  # geometry_msgs/PoseArray: each link's CM and heading
MARKERS = "/snake/markers"  # visualization_msgs/MarkerArray
# sensor_msgs/JointState with one entry APPLIED_WORK_NAME: position = joint work applied since t = 0 (J),
# velocity = joint power at the stamp (W); the integrator's exact per-period sums.
APPLIED_WORK = "/snake/applied_work"
APPLIED_WORK_NAME = "applied_work"
DIAGNOSTICS = "/diagnostics"  # diagnostic_msgs/DiagnosticArray, once a second
TF = "/tf"  # tf2_msgs/TFMessage: odom -> base_link -> link_1 -> ... -> link_n (snake_sim.robot.robot_description)
ROBOT_DESCRIPTION = "/robot_description"  # std_msgs/String: the URDF, transient local

# Steering.
JOINT_OFFSET = "/snake/joint_offset"  # std_msgs/Float64, rad: the heading controller's phi_0
# sensor_msgs/JointState with one entry JOINT_OFFSET_NAME: the same offset stamped with the odometry it
# answers, so a lockstep controller can wait for it (joint_offset_sync_period).
JOINT_OFFSET_STAMPED = "/snake/joint_offset_stamped"
JOINT_OFFSET_NAME = "joint_offset"
PATH = "/snake/path"  # nav_msgs/Path: waypoints for the guidance node
GUIDANCE = "/snake/guidance"  # diagnostic_msgs/DiagnosticArray: cross-track error, segment, ...

# The energy monitor: std_msgs/Float64 each.
ENERGY_PREFIX = "/snake/energy"
ENERGY_NAMES = ("power", "energy", "p_avg", "v_bar", "cot", "distance")
PATH_ENERGY_NAMES = ("energy_per_meter", "cot_path", "cross_track_rms")
ENERGY_MEASURED = "energy_measured"  # with measured_energy: eq. (22) from the published joint states


def energy(name: str) -> str:
    """The monitor's topic for ``name`` (one of ENERGY_NAMES or PATH_ENERGY_NAMES)."""
    return f"{ENERGY_PREFIX}/{name}"


# What a recorder in the composed process takes from its nodes as they publish, not through Fast DDS
# (snake_sim.ros.in_process): the topics they publish more than once a second that no other node of a swim
# publishes. /tf, /diagnostics and the latched topics may have other publishers: the recorder subscribes.
RECORDED_IN_PROCESS = (JOINT_STATES, JOINT_COMMAND, REFERENCE, CLOCK, ODOM, APPLIED_WORK, POSE, LINKS, MARKERS,
                       *(energy(name) for name in (*ENERGY_NAMES, *PATH_ENERGY_NAMES, ENERGY_MEASURED)))


# Services of the simulator node.
SIMULATOR_PAUSE = "/simulator/pause"  # std_srvs/SetBool
SIMULATOR_RESET = "/simulator/reset"  # std_srvs/Trigger

# What the simulator publishes from its state (every subscriber must get their t = 0 messages).
SIMULATOR_STATE = (JOINT_STATES, CLOCK, ODOM, APPLIED_WORK, POSE, LINKS, MARKERS, TF)
# The topics whose publishers close the loop: a second publisher of one of them means two swims mix.
LOOP_INPUTS = (JOINT_STATES, JOINT_COMMAND, JOINT_OFFSET, JOINT_OFFSET_STAMPED)
# Topics that one node of a swim publishes and a result depends on: a second publisher is an ERROR.
SINGLE_PUBLISHER = (*LOOP_INPUTS, APPLIED_WORK, ODOM, GUIDANCE)

# Names of the nodes' diagnostic statuses on /diagnostics.
SIMULATOR_STATUS = "underwater_snake/simulator"
MONITOR_STATUS = "underwater_snake/energy_monitor"
# The monitor's diagnostics key for the newest stamp both its input streams have reached (repr of seconds).
MONITOR_CAUGHT_UP = "caught_up_to_s"


def subscribers_key(topic: str) -> str:
    """The simulator's diagnostics key for how many subscriptions its publisher of ``topic`` has matched."""
    return f"subscribers {topic}"
