"""The equations of motion (eqs. 1-18), the joint servo and the fixed-step integrators that advance
the robot one control period. ROS-free."""
