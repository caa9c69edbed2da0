"""The stepping session every way of running the robot goes through, its configuration, the bus's
imperfections and real-time lateness statistics. ROS-free."""
