# The paper's robot (Kelasidi, Pettersen, Gravdahl, Section IV-A) with the link length its
# coefficients actually imply: 2l = 0.14 m, l = 0.07 m (see docs/model.md).
# Values as printed in the paper; the paper_geometry preset derives them from the link geometry.
description: "Paper's robot, l = 0.07 m (consistent with its coefficients and mass)"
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
