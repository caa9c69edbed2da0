"""One place for every default that more than one component uses: the paper's robot, gait, gains,
control period and swim (Section IV of the paper). The nodes, the command-line tools and the
launcher read these; ``config/swim.yaml`` is the user's file and a test keeps it equal to them.

Angles are given in the paper's units (degrees, degrees per second) and in SI (rad, rad/s): ROS
parameters are SI, the command-line tools take the paper's units.
"""

from __future__ import annotations

import math

PRESET = "paper"  # config/robots/paper.yaml: l = 0.07 m
N_LINKS = 10
CURRENT = (0.0, 0.0)  # m/s, inertial frame

GAIT = "lateral_undulation"
ALPHA_DEG = 20.0
OMEGA_DEG_S = 70.0
DELTA_DEG = 20.0
GAMMA_DEG = 0.0
ALPHA = math.radians(ALPHA_DEG)
OMEGA = math.radians(OMEGA_DEG_S)
DELTA = math.radians(DELTA_DEG)
GAMMA = math.radians(GAMMA_DEG)
GAIT_PERIOD = 2.0 * math.pi / OMEGA  # s

KP = 200.0  # N m / rad, eq. (20)
KD = 5.0  # N m s / rad
FEEDFORWARD = "acceleration"  # the authors' intended law (docs/model.md)

JOINT_LIMIT_DEG = 90.0  # |phi_i| a joint can reach: beyond it neighbouring links fold onto each other
# |phi_i| no gait may ask for, even past the joint limit: beyond it a link turns through its neighbour and
# the PD torque grows without bound, so the integrator's energy is no longer the robot's.
MAX_JOINT_ANGLE_DEG = 180.0
MAX_LINKS = 100  # the closed loop's cost grows as n^3 per step; the study grids stop here too

CONTROL_PERIOD = 0.001  # s
# Streams a user watches rather than integrates (pose, odometry, links, markers, the controller's
# references) go out every this many control periods: 50 Hz at 1 ms. Each 1 kHz message costs CPU in
# every node that receives it, the recorder too (docs/ros.md).
TOPIC_DECIMATION = 20
# /clock every this many periods (100 Hz at 1 ms): every message carries its stamp, and only nodes
# with use_sim_time read /clock (gazebo_ros publishes it at 10 Hz by default).
CLOCK_DECIMATION = 10
# /snake/markers with every this many poses (10 Hz): the marker array is the simulator's most expensive
# message, and at the pose rate it made late ticks in real time (docs/ros.md).
MARKER_DECIMATION = 5
DISTANCE = 4.0  # m: the study's swims and the main command swim this far
SENSIBLE_SWIM_TIME = 60.0  # s of simulated time a gait the optimizer recommends may take for DISTANCE
