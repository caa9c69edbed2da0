"""The launcher's ROS side: the domain check, the watcher node and the composed process (the three
nodes, and optionally the recorder, on one executor)."""
