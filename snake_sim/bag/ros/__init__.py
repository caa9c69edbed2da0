"""The bag's ROS side: the recorder and player nodes and the QoS conversion to and from rclpy."""
