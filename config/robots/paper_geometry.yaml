# The paper's robot built from its link geometry with the standard coefficient formulas.
# Reproduces the printed c_t, c_n, mu_n, lambda1-3 and m to four digits.
description: "Paper's robot from geometry (elliptic links, a = 0.03 m, b = 0.05 m, 2l = 0.14 m)"
n: 10
current: [0.0, 0.0]
geometry:
  l: 0.07       # half link length, m
  a: 0.03       # semi-axis, m
  b: 0.05       # semi-axis, m
  rho: 1000.0   # kg/m^3
  C_f: 0.03     # skin friction
  C_D: 2.0      # normal drag
  C_A: 1.0      # added mass
  C_M: 1.0      # added moment of inertia
