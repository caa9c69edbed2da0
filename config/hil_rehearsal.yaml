# A hardware-in-the-loop rehearsal (docs/hil.md): the default swim with what real joint modules and
# their bus do to it, off in config/swim.yaml: joint modules with torque, speed and angle limits
# (config/robots/paper_hil.yaml), a 2 ms motor lag, a 12-bit encoder, noise on angles and rates, a
# period of latency with a period of jitter each way, one message in a thousand lost, and the servos
# holding their angles when commands stop. Seeded: the same seed gives the same run (in lockstep, to
# rounding).
#
#   swim --params-file config/hil_rehearsal.yaml                          # lockstep, reproducible
#   swim --params-file config/hil_rehearsal.yaml --mode realtime --duration 60
/**:
  ros__parameters:
    preset: paper_hil         # the paper's robot with joint limits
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
    encoder_resolution: 0.0015339807878856412  # rad: 2 pi / 4096, a 12-bit absolute encoder
    angle_noise: 0.0005        # rad (std)
    rate_noise: 0.01           # rad/s (std)
    state_latency: 1           # periods from a state to its publication
    state_jitter: 1            # up to one period more
    state_loss: 0.001          # one state in a thousand never arrives
    command_latency: 1         # periods from a command's arrival to its effect
    command_jitter: 1
    command_loss: 0.001
    actuator_lag: 0.002        # s: the motors' torque follows the servo's demand with a 2 ms time constant
    command_timeout_action: hold_position  # realtime: the servos keep the angles when commands stop
    imperfection_seed: 1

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
    energy_source: applied_work  # the work the simulator applied ...
    measured_energy: true        # ... and beside it eq. (22) from the noisy published joint states
