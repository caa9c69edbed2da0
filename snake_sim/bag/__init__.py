"""rosbag2-compatible MCAP bags: writer, recovery, message definitions, QoS, recorder and player nodes."""
