"""The experiments that measure: the continuous-time reference swim and its compiled fast path,
the path swims, the periodic steady state, ``snake-swim``, the paper's study and the gait optimizer.
ROS-free."""
