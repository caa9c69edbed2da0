# The paper's robot (config/robots/paper.yaml) with joint modules as a real one has them, for the
# hardware-in-the-loop rehearsal (config/hil_rehearsal.yaml, docs/hil.md): a motor of 1.5 N m at rest
# and 3 rad/s no-load speed (the paper's gait asks for at most 0.95 N m and 0.44 rad/s), and stops at
# +-90 deg, where neighbouring links fold onto each other.
description: "Paper's robot with joint modules' limits (1.5 N m, 3 rad/s, +-90 deg stops)"
n: 10
current: [0.0, 0.0]
coefficients:
  l: 0.07          # half link length, m
  m: 0.6597        # kg, neutrally buoyant
  c_t: 0.2639      # printed as c_l
  c_n: 8.4
  mu_n: 0.3958
  lambda1: 2.2988e-7
  lambda2: 4.3103e-4
  lambda3: 2.2629e-5
joint_limits:
  effort: 1.5      # N m
  velocity: 3.0    # rad/s, the motor's no-load speed
  position: 1.5707963267948966  # rad, the stops
  stop_stiffness: 2000.0  # N m/rad
  stop_damping: 5.0       # N m s/rad
