"""rosbag2-compatible MCAP bags without ROS: writer, reader, recovery, message definitions, QoS, info and the
``snake-bag`` verbs; ``bag/ros`` holds the recorder and player nodes."""
