"""The controller and guidance nodes and the stand-in for ros2_control's topic-based controller
manager: they convert messages and call the ROS-free cores of ``snake_control``."""
