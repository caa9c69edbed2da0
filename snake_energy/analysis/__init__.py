"""The energy analysis of a recorded bag, and the ``snake-bag`` executable that adds it to the bag verbs.
ROS-free."""
