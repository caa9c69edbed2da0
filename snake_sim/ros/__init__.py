"""ROS glue: QoS, message checks and bytes (CDR), the publisher lock, the start gate, the in-process
hand-off, the topic-based hardware interface's commands, and the simulator node. The only folder of
``snake_sim`` (with ``bag/ros``) whose modules may import rclpy."""
