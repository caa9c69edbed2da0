# The paper's text taken literally: "2l = 2 x 0.14 m", i.e. l = 0.14 m, with the printed
# coefficients and mass unchanged (they are not consistent with that length; see docs/model.md).
description: "Paper's printed values with l = 0.14 m"
n: 10
current: [0.0, 0.0]
coefficients:
  l: 0.14
  m: 0.6597
  c_t: 0.2639
  c_n: 8.4
  mu_n: 0.3958
  lambda1: 2.2988e-7
  lambda2: 4.3103e-4
  lambda3: 2.2629e-5
