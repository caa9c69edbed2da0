# Default swim: the paper's n = 10 robot (l = 0.07 m), lateral undulation, alpha = 20 deg,
# omega = 70 deg/s, delta = 20 deg, gamma = 0, lockstep at 1 ms. ROS parameters are SI.
/**:
  ros__parameters:
    preset: paper
    n: 10

simulator:
  ros__parameters:
    mode: lockstep            # lockstep | realtime
    command_mode: impedance   # impedance | effort
    integrator: rosenbrock    # rosenbrock (W-method, 3 substeps per ms) | rk4 | stable_pd
    substeps: 0               # 0 = automatic (rk4: from the closed-loop stiffness)
    control_period: 0.001     # s
    publish_decimation: 20    # odom and applied work every 20 periods, pose/links/markers 10 periods later
    clock_decimation: 10      # /clock every 10 periods (100 Hz); 1: every period
    marker_decimation: 5      # /snake/markers with every 5th pose (10 Hz)
    command_timeout: 1.0      # s without a command: WARN
    stall_error_after: 10.0   # s without a command: ERROR (stalled)
    current: [0.0, 0.0]       # m/s
    initial_pose: [0.0, 0.0, 0.0]

controller:
  ros__parameters:
    gait: lateral_undulation  # lateral_undulation | eel_like
    alpha: 0.3490658503988659   # 20 deg
    omega: 1.2217304763960306   # 70 deg/s
    delta: 0.3490658503988659   # 20 deg
    gamma: 0.0                  # 0 deg
    kp: 200.0
    kd: 5.0
    feedforward: acceleration   # acceleration (phidd*) | velocity (printed phid*) | none
    reference_decimation: 20    # /snake/joint_reference every 20 states (/joint_command has them all)

energy_monitor:
  ros__parameters:
    publish_decimation: 10
