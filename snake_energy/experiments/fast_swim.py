"""Compiled (numba) continuous-time swim: the closed-loop right-hand side and a stiff integrator.

The fast path of the study. The reference is :func:`snake_energy.experiments.swim.swim` (scipy Radau on the numpy
model); tests hold the two together. Everything that runs per step is compiled:

- the closed loop f(t, y), y = [x (2n+4), E, s]: eq. (19) gait, eq. (20) PD, Newton-Euler dynamics
  from :mod:`snake_sim.physics.fast`, dE/dt = u . phid (eq. 22), ds/dt = forward velocity (eq. 3);
- Radau IIA of order 5 (the default; Hairer & Wanner, Solving ODEs II, IV.8, the method of scipy's
  Radau and of RADAU5): three collocation stages solved by simplified Newton in the eigenbasis of the
  coefficient matrix (one real and one complex factorisation), the embedded third-order error estimate
  filtered through the real factor, Gustafsson's predictive step control. Tuned here by measurement:
  8 Newton iterations, a new Jacobian only when Newton contracted slower than 0.3 (a Jacobian costs
  2n + 2 right-hand sides, about eight Newton iterations), and a step-size cap after a Newton
  failure that relaxes by 1.2 per step (without it the controller doubles into the same failure
  every other step);
- TR-BDF2 (``method="TR-BDF2"``; Bank et al.; Hosea & Shampine, the method of MATLAB's ode23tb that
  the paper used): a trapezoidal stage to t + gamma h and a BDF2 stage to t + h, both with the matrix
  I - (gamma/2) h J, L-stable, second order. The error estimate is the step's residual against the
  third-order quadrature on the three nodes, filtered through (I - (gamma/2) h J)^-1 as Shampine
  recommends for stiff problems. J reused while Newton converges;
- J by forward differences over the joint angles and all rates; the CM position's columns are zero
  (the model is invariant to translation, with a uniform current too), E and s feed nothing back;
- the stop at |p - p(0)| = distance, located on the cubic Hermite interpolant of the step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from snake_control.controller import GaitController
from snake_energy.experiments.periodic import SteadyCycle
from snake_energy.experiments.swim import (
    SwimError,
    SwimOptions,
    TrajectoryValidity,
    initial_state,
    require_unlimited_joints,
)
from snake_energy.metrics import SwimMetrics, swim_metrics
from snake_sim.physics import fast
from snake_sim.physics.fast import lu_factor, lu_solve
from snake_sim.physics.model import SnakeModel

FEEDFORWARD_CODES = {"acceleration": 0, "velocity": 1, "none": 2}
GAMMA = 2.0 - math.sqrt(2.0)
# Agreements of consecutive cycle starts before a swim counts as settled: one at settle_tolerance 0.3 is as
# accurate as two at 1.0 and cheaper (benchmarks/bench_study.py measures both against full integration).
SETTLE_AGREEMENTS = 1



@njit(cache=True)
def closed_loop_rhs(t, y, out, amp, offsets, omega, gamma, kp, kd, ff_mode, scal, K, Kt, V, D):  # pragma: no cover
    """The closed loop's right-hand side (eqs. 18-20) into ``out``, compiled."""
    n = K.shape[0]
    _, rates, velocity, size = fast.state_offsets(n)
    x = y[:size]
    phi = D @ x[:n]
    phid = D @ x[rates:velocity]
    ph = omega * t + offsets
    sn = np.sin(ph)
    ref = amp * sn + gamma  # eq. (19)
    refd = amp * omega * np.cos(ph)
    u = kp * (ref - phi) + kd * (refd - phid)  # eq. (20)
    if ff_mode == 0:
        u += -amp * omega * omega * sn
    elif ff_mode == 1:
        u += refd
    z = fast.accelerations(x, u, scal, K, Kt, V, D)
    out[:rates] = x[rates:size]
    out[rates:size] = z
    heading = x[:n].mean()
    out[size] = u @ phid  # eq. (22): E follows the state
    out[size + 1] = x[velocity] * math.cos(heading) + x[velocity + 1] * math.sin(heading)  # eq. (3): s


@njit(cache=True)
def _trim(ts, Es, ss, fEs, fss, xs, m):  # pragma: no cover
    return ts[:m], Es[:m], ss[:m], fEs[:m], fss[:m], xs[:m]


@njit(cache=True)
def _rms(v, scale):  # pragma: no cover
    return math.sqrt(np.mean((v / scale) ** 2))


@njit(cache=True)
def _hermite(t0, h, y0, y1, f0, f1, t):  # pragma: no cover
    s = (t - t0) / h
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * y0 + h10 * h * f0 + h01 * y1 + h11 * h * f1


@njit(cache=True)
def _hermite_slope(t0, h, y0, y1, f0, f1, t):  # pragma: no cover
    s = (t - t0) / h
    return ((6 * s**2 - 6 * s) * y0 + (3 * s**2 - 4 * s + 1) * h * f0 + (-6 * s**2 + 6 * s) * y1
            + (3 * s**2 - 2 * s) * h * f1) / h


@njit(cache=True)
def _body_frame(y, n, rotation_invariant):  # pragma: no cover
    """The state with the symmetry of the model taken out, for comparing cycle starts: joint shape
    theta - mean(theta), link rates and the CM velocity in the heading frame (no current: the model is
    invariant to rotations and translations of the plane); theta, rates and velocity as they are
    (a current: translations only)."""
    pos, rates, velocity, _ = fast.state_offsets(n)
    z = np.empty(2 * n + 2)
    heading = y[:n].mean() if rotation_invariant else 0.0
    z[:n] = y[:n] - heading
    z[n:2 * n] = y[rates:velocity]
    c, s = math.cos(heading), math.sin(heading)
    z[2 * n] = c * y[velocity] + s * y[velocity + 1]
    z[2 * n + 1] = -s * y[velocity] + c * y[velocity + 1]
    return z


# Radau IIA of order 5 (Hairer & Wanner, Solving ODEs II, IV.8): the collocation nodes, the error estimate's
# weights, the eigenvalues of the inverse coefficient matrix (one real, one complex pair) and the matrices
# that diagonalise it, so a step needs one real and one complex factorisation of size N.
_S6 = math.sqrt(6.0)
RADAU_C = np.array([(4.0 - _S6) / 10.0, (4.0 + _S6) / 10.0, 1.0])
RADAU_E = np.array([-13.0 - 7.0 * _S6, -13.0 + 7.0 * _S6, -1.0]) / 3.0
RADAU_MU_REAL = 3.0 + 3.0 ** (2.0 / 3.0) - 3.0 ** (1.0 / 3.0)
RADAU_MU_COMPLEX = complex(3.0 + 0.5 * (3.0 ** (1.0 / 3.0) - 3.0 ** (2.0 / 3.0)),
                           -0.5 * (3.0 ** (5.0 / 6.0) + 3.0 ** (7.0 / 6.0)))
RADAU_T = np.array([[0.09443876248897524, -0.14125529502095421, 0.03002919410514742],
                    [0.25021312296533332, 0.20412935229379994, -0.38294211275726192],
                    [1.0, 1.0, 0.0]])
RADAU_TI = np.array([[4.17871859155190428, 0.32768282076106237, 0.52337644549944951],
                     [-4.17871859155190428, -0.32768282076106237, 0.47662355450055044],
                     [0.50287263494578682, -2.57192694985560522, 0.59603920482822492]])
RADAU_P = np.array([[13.0 / 3.0 + 7.0 * _S6 / 3.0, -23.0 / 3.0 - 22.0 * _S6 / 3.0, 10.0 / 3.0 + 5.0 * _S6],
                    [13.0 / 3.0 - 7.0 * _S6 / 3.0, -23.0 / 3.0 + 22.0 * _S6 / 3.0, 10.0 / 3.0 - 5.0 * _S6],
                    [1.0 / 3.0, -8.0 / 3.0, 10.0 / 3.0]])  # the collocation polynomial: Z^T P [s, s^2, s^3]
RADAU_TI_COMPLEX = RADAU_TI[1] + 1j * RADAU_TI[2]  # the rows of the complex pair's system
# Chosen over scipy's (6, 1e-3, no cap) for fewer right-hand sides per study swim (benchmarks/bench_study.py).
RADAU_NEWTON_ITERATIONS = 8
RADAU_JACOBIAN_RATE = 0.3  # a new Jacobian after a step whose Newton contracted more slowly than this
NEWTON_CAP_GROWTH = 1.2  # after a Newton failure the step may grow back by this factor per accepted step
# Settled also needs the cycle's displacement (in the frame of its start) and energy to repeat, each within
# settle_tolerance (atol + CYCLE_RTOL_FACTOR rtol |value|): the cycle start's state alone let slow swimmers
# (v_bar ~ 0.004 m/s, a per-cycle displacement near atol) settle early by 7e-3 in v_bar.
CYCLE_RTOL_FACTOR = 10.0
METHODS = {"Radau": 1, "TR-BDF2": 0}  # the compiled methods; Radau IIA 5 is the default (benchmarks/bench_study.py)


@njit(cache=True)
def _trbdf2_stages(t, y, f, h, M, piv, scale, newton_tol, fz, f1, fw, rhs_args):  # pragma: no cover
    """Both TR-BDF2 stages with the factorised I - (gamma/2) h J; (converged, y1, f evaluations); fills fz, f1."""
    g = 2.0 - math.sqrt(2.0)
    d = 0.5 * g
    a_z = 1.0 / (g * (2.0 - g))
    a_y = (1.0 - g) ** 2 / (g * (2.0 - g))
    nfev = 0
    # Stage 1, trapezoid to t + g h: z - d h f(z) = y + d h f(y).
    rhs1 = y + d * h * f
    z = y + g * h * f
    y1 = z
    for stage in range(2):
        if stage == 0:
            w, rhs, tw = z, rhs1, t + g * h
        else:
            w, rhs, tw = z + (1.0 - g) * h * fz, a_z * z - a_y * y, t + h
        last = 0.0
        converged = False
        for it in range(12):
            closed_loop_rhs(tw, w, fw, *rhs_args)
            nfev += 1
            delta = lu_solve(M, piv, rhs + d * h * fw - w)
            w = w + delta
            dn = _rms(delta, scale)
            if not math.isfinite(dn):
                break
            if it > 0 and last > 0:
                rate = dn / last
                if rate >= 2.0 or (it > 3 and rate >= 0.9):
                    break  # diverging: a new Jacobian or a shorter step
                if rate / (1.0 - rate) * dn < newton_tol:
                    converged = True
                    break
            elif dn < 0.1 * newton_tol:
                converged = True
                break
            last = dn
        if not converged:
            return False, y1, nfev
        # f(w) evaluated, not taken from w - d h f(w) = rhs: that amplifies the Newton residual by 1/(d h).
        if stage == 0:
            z = w
            closed_loop_rhs(tw, z, fz, *rhs_args)
        else:
            y1 = w
            closed_loop_rhs(tw, y1, f1, *rhs_args)
        nfev += 1
    return True, y1, nfev


@njit(cache=True)
def _radau_collocation(t, y, h, Z0, scale, newton_tol, Er, piv_r, Ec, piv_c, F, rhs_args):  # pragma: no cover
    """Simplified Newton on the Radau IIA 5 collocation system in the variables W = T^-1 Z, which decouple into
    one real and one complex system; (converged, iterations, contraction rate or -1, Z with y + Z[i] the
    stage values)."""
    size = y.shape[0]
    mu_r = RADAU_MU_REAL / h
    mu_c = RADAU_MU_COMPLEX / h
    W = RADAU_TI @ Z0
    Z = Z0.copy()
    rate = -1.0
    last = -1.0
    ti_c = RADAU_TI_COMPLEX
    f_c = np.empty(size, dtype=np.complex128)
    for k in range(RADAU_NEWTON_ITERATIONS):
        for i in range(3):
            closed_loop_rhs(t + RADAU_C[i] * h, y + Z[i], F[i], *rhs_args)
        if not np.all(np.isfinite(F)):
            return False, k + 1, rate, Z
        f_r = RADAU_TI[0, 0] * F[0] + RADAU_TI[0, 1] * F[1] + RADAU_TI[0, 2] * F[2] - mu_r * W[0]
        for j in range(size):
            f_c[j] = ti_c[0] * F[0, j] + ti_c[1] * F[1, j] + ti_c[2] * F[2, j] - mu_c * complex(W[1, j], W[2, j])
        dw_r = lu_solve(Er, piv_r, f_r)
        dw_c = lu_solve(Ec, piv_c, f_c)
        total = 0.0
        for j in range(size):
            total += (dw_r[j] / scale[j]) ** 2 + (dw_c[j].real / scale[j]) ** 2 + (dw_c[j].imag / scale[j]) ** 2
        dn = math.sqrt(total / (3 * size))
        if last >= 0.0:
            rate = dn / last
        if rate >= 0.0 and (rate >= 1.0 or rate ** (RADAU_NEWTON_ITERATIONS - k) / (1.0 - rate) * dn > newton_tol):
            return False, k + 1, rate, Z
        W[0] += dw_r
        W[1] += dw_c.real
        W[2] += dw_c.imag
        Z = RADAU_T @ W
        if dn == 0.0 or (rate >= 0.0 and rate / (1.0 - rate) * dn < newton_tol):
            return True, k + 1, rate, Z
        last = dn
    return False, RADAU_NEWTON_ITERATIONS, rate, Z


@njit(cache=True)
def _radau_step_factor(h, h_old, err, err_old):  # pragma: no cover
    """Gustafsson's predictive step-size controller (Hairer & Wanner IV.8, eq. 8.21), order 5: the exponent 1/4."""
    if err == 0.0:
        return np.inf
    multiplier = 1.0
    if h_old > 0.0 and err_old > 0.0:
        multiplier = h / h_old * (err_old / err) ** 0.25
    return min(1.0, multiplier) * err ** -0.25


@njit(cache=True)
def integrate(method, y0, t_max, distance, rtol, atol, max_steps, stats, rhs_args, period, settle_tol, agreements,
              rotation_invariant, cycle_y, cycle_f):  # pragma: no cover
    """Integrate the closed loop (``rhs_args``: :func:`closed_loop_rhs`'s parameters) from t = 0 until
    |p - p(0)| = distance, t_max or (``settle_tol`` > 0) the periodic steady state, with ``method`` 0 = TR-BDF2,
    1 = Radau IIA 5.

    Returns (status, t_end, y_end, ts, Es, ss, fEs, fss, xs, steps, nfev, settled_cycle) with xs the
    robot's state at each accepted step (rows; for the validity checks): status 1 = distance reached,
    0 = t_max, 2 = settled, -1 = step size underflow, -2 = too many steps, -3 = non-finite state.
    Settled: the body-frame states (:func:`_body_frame`) at ``agreements`` + 1 consecutive cycle starts agree to
    ``settle_tol`` in the error norm of the integrator (atol + rtol |z|); ``cycle_y`` / ``cycle_f``
    (2 rows) then hold the state and its rate at the start and end of the last cycle, which ends at
    ``t_end`` = settled_cycle * period."""
    n = rhs_args[-1].shape[1]  # D, the last of closed_loop_rhs's parameters, is (n - 1) x n
    size = y0.shape[0]
    pos, _, _, nx = fast.state_offsets(n)  # nx states feed back; E and s (at nx, nx + 1) are quadratures
    energy, forward = nx, nx + 1
    g = 2.0 - math.sqrt(2.0)
    d = 0.5 * g
    w_g = 1.0 / (6.0 * g * (1.0 - g))
    w_1 = 0.5 - 1.0 / (6.0 * (1.0 - g))
    w_0 = 1.0 - w_g - w_1
    newton_tol = max(10.0 * 2.2e-16 / rtol, min(0.03, math.sqrt(rtol)))
    cap = 4096
    ts = np.empty(cap)
    Es = np.empty(cap)
    ss = np.empty(cap)
    fEs = np.empty(cap)
    fss = np.empty(cap)
    xs = np.empty((cap, nx))
    t = 0.0
    y = y0.copy()
    f = np.empty(size)
    closed_loop_rhs(t, y, f, *rhs_args)
    nfev = 1
    p0x, p0y = y0[pos], y0[pos + 1]
    count = 0
    ts[0], Es[0], ss[0], fEs[0], fss[0] = t, y[energy], y[forward], f[energy], f[forward]
    xs[0] = y[:nx]
    J = np.zeros((size, size))
    fj = np.empty(size)
    yj = np.empty(size)
    fw = np.empty(size)  # work buffers: nothing is allocated per Newton iteration
    jac_fresh = False
    need_jac = True
    M = np.empty((size, size))  # TR-BDF2: I - (gamma/2) h J
    piv = np.empty(size, dtype=np.int64)
    Ec = np.empty((size, size), dtype=np.complex128)  # Radau: mu_complex / h I - J (M holds mu_real / h I - J)
    piv_c = np.empty(size, dtype=np.int64)
    F = np.empty((3, size))
    Z0 = np.zeros((3, size))
    Q = np.zeros((size, 3))  # the last Radau step's collocation polynomial, for the next step's Newton start
    have_polynomial = False
    t_poly, h_poly = 0.0, 1.0
    y_poly = y0.copy()
    h_old, err_old = -1.0, -1.0
    rejected = False
    recompute_jac = False
    h_newton = np.inf  # Radau: a step-size cap from the last Newton failure, relaxed step by step
    h = 1e-3
    h_factored = -1.0
    fz = np.empty(size)
    f1 = np.empty(size)
    steps = 0
    cycle = 1  # the next cycle boundary is cycle * period
    z_prev = _body_frame(y0, n, rotation_invariant)
    y_prev_start = y0.copy()
    f_prev_start = f.copy()
    agreed = 0
    motion_prev = np.full(3, np.nan)
    while t < t_max:
        if steps >= max_steps:
            return -2, t, y, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev, 0
        if need_jac:
            yj[:] = y
            for j in range(nx):
                if j == pos or j == pos + 1:
                    continue  # the model is invariant to translation (with a uniform current too): zero columns
                dy = 1.49e-8 * max(1.0, abs(y[j]))
                yj[j] = y[j] + dy
                closed_loop_rhs(t, yj, fj, *rhs_args)
                yj[j] = y[j]
                J[:, j] = (fj - f) / dy
            nfev += nx - 2
            stats[0] += 1
            need_jac = False
            jac_fresh = True
            h_factored = -1.0
        h = min(h, t_max - t)
        if h < 1e-12:
            return -1, t, y, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev, 0
        if h != h_factored:
            shift = 1.0 if method == 0 else RADAU_MU_REAL / h
            scale_j = -d * h if method == 0 else -1.0
            for i in range(size):
                for j in range(size):
                    M[i, j] = scale_j * J[i, j]
                M[i, i] += shift
            lu_factor(M, piv)
            if method == 1:
                mu_c = RADAU_MU_COMPLEX / h
                for i in range(size):
                    for j in range(size):
                        Ec[i, j] = -J[i, j]
                    Ec[i, i] += mu_c
                lu_factor(Ec, piv_c)
            stats[1] += 1
            h_factored = h
        scale = atol + rtol * np.abs(y)
        if method == 0:
            ok, y1, used = _trbdf2_stages(t, y, f, h, M, piv, scale, newton_tol, fz, f1, fw, rhs_args)
            nfev += used
        else:
            if have_polynomial:  # start Newton from the last step's collocation polynomial, extrapolated
                for i in range(3):
                    s = (t + RADAU_C[i] * h - t_poly) / h_poly
                    Z0[i] = y_poly + Q @ np.array([s, s * s, s * s * s]) - y
            ok, iterations, rate, Z = _radau_collocation(t, y, h, Z0, scale, newton_tol, M, piv, Ec, piv_c, F,
                                                         rhs_args)
            nfev += 3 * iterations
            y1 = y + Z[2]
        if not ok:
            if jac_fresh:
                h *= 0.3 if method == 0 else 0.5  # the Jacobian is current: the step is too long for Newton
                h_newton = h
                stats[2] += 1
            else:
                need_jac = True
            continue
        if method == 0:
            est = lu_solve(M, piv, y1 - y - h * (w_0 * f + w_g * fz + w_1 * f1))
            err = _rms(est, atol + rtol * np.maximum(np.abs(y), np.abs(y1)))
            if not math.isfinite(err):
                return -3, t, y, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev, 0
            if err > 1.0:
                h *= max(0.2, 0.9 * err ** (-1.0 / 3.0))
                stats[3] += 1
                continue
            h_next = h * (min(2.0, max(0.2, 0.9 * err ** (-1.0 / 3.0))) if err > 0 else 2.0)
        else:
            ze = (RADAU_E[0] * Z[0] + RADAU_E[1] * Z[1] + RADAU_E[2] * Z[2]) / h
            err_scale = atol + rtol * np.maximum(np.abs(y), np.abs(y1))
            est = lu_solve(M, piv, f + ze)
            err = _rms(est, err_scale)
            safety = 0.9 * (2 * RADAU_NEWTON_ITERATIONS + 1) / (2 * RADAU_NEWTON_ITERATIONS + iterations)
            if rejected and err > 1.0:  # a second, better-filtered estimate (Hairer & Wanner IV.8, eq. 8.20)
                closed_loop_rhs(t, y + est, fw, *rhs_args)
                nfev += 1
                est = lu_solve(M, piv, fw + ze)
                err = _rms(est, err_scale)
            if not math.isfinite(err):
                return -3, t, y, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev, 0
            if err > 1.0:
                h *= max(0.2, safety * _radau_step_factor(h, h_old, err, err_old))
                rejected = True
                stats[3] += 1
                continue
            closed_loop_rhs(t + h, y1, f1, *rhs_args)
            nfev += 1
            factor = min(10.0, safety * _radau_step_factor(h, h_old, err, err_old))
            recompute_jac = iterations > 2 and rate > RADAU_JACOBIAN_RATE
            if not recompute_jac and factor < 1.2:
                factor = 1.0  # keep the factorisations
            h_next = min(h * factor, h_newton)
            h_newton *= NEWTON_CAP_GROWTH
            Q = Z.T @ RADAU_P
            t_poly, h_poly, y_poly = t, h, y
            have_polynomial = True
            h_old, err_old = h, err
            rejected = False
        steps += 1
        t_new = t + h
        reached = math.hypot(y1[pos] - p0x, y1[pos + 1] - p0y) >= distance
        t_end, y_end = t_new, y1
        if reached:
            lo, hi = t, t_new
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                ym = _hermite(t, h, y, y1, f, f1, mid)
                if math.hypot(ym[pos] - p0x, ym[pos + 1] - p0y) >= distance:
                    hi = mid
                else:
                    lo = mid
            t_end = hi
            y_end = _hermite(t, h, y, y1, f, f1, t_end)
        count += 1
        if count >= cap:
            cap *= 2
            ts2, Es2, ss2, fEs2, fss2 = np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap)
            ts2[:count], Es2[:count], ss2[:count], fEs2[:count], fss2[:count] = (
                ts[:count], Es[:count], ss[:count], fEs[:count], fss[:count])
            xs2 = np.empty((cap, nx))
            xs2[:count] = xs[:count]
            ts, Es, ss, fEs, fss, xs = ts2, Es2, ss2, fEs2, fss2, xs2
        ts[count], Es[count], ss[count] = t_new, y1[energy], y1[forward]
        xs[count] = y1[:nx]
        fEs[count], fss[count] = f1[energy], f1[forward]
        if reached:
            return 1, t_end, y_end, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev, 0
        while settle_tol > 0 and t_new >= cycle * period:
            tb = cycle * period
            yb = _hermite(t, h, y, y1, f, f1, tb)
            fb = _hermite_slope(t, h, y, y1, f, f1, tb)
            z = _body_frame(yb, n, rotation_invariant)
            diff = 0.0
            for i in range(z.shape[0]):
                diff += ((z[i] - z_prev[i]) / (atol + rtol * max(abs(z[i]), abs(z_prev[i])))) ** 2
            # What the extrapolation repeats: the cycle's displacement (in the frame of its start) and energy.
            heading = y_prev_start[:n].mean() if rotation_invariant else 0.0
            c, s = math.cos(heading), math.sin(heading)
            dx, dy = yb[pos] - y_prev_start[pos], yb[pos + 1] - y_prev_start[pos + 1]
            motion = np.array([c * dx + s * dy, -s * dx + c * dy, yb[energy] - y_prev_start[energy]])
            moved = math.hypot(motion[0] - motion_prev[0], motion[1] - motion_prev[1])
            repeats = (moved <= settle_tol * (atol + CYCLE_RTOL_FACTOR * rtol * math.hypot(motion[0], motion[1]))
                       and abs(motion[2] - motion_prev[2]) <= settle_tol * (atol + CYCLE_RTOL_FACTOR * rtol
                                                                            * abs(motion[2])))
            agreed = agreed + 1 if math.sqrt(diff / z.shape[0]) <= settle_tol and repeats else 0
            motion_prev = motion
            if agreed >= agreements:
                cycle_y[0], cycle_f[0] = y_prev_start, f_prev_start
                cycle_y[1], cycle_f[1] = yb, fb
                return 2, tb, yb, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev, cycle
            z_prev = z
            y_prev_start, f_prev_start = yb, fb
            cycle += 1
        t, y = t_new, y1
        f[:] = f1
        jac_fresh = False
        if method == 1 and recompute_jac:
            need_jac = True  # Newton contracted slowly: a Jacobian at the new point
        h = h_next
    return 0, t, y, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev, 0


@dataclass
class FastSwimResult(TrajectoryValidity):
    """A compiled swim: its metrics, final state, solver statistics and the periodic finish."""
    metrics: SwimMetrics
    x_final: np.ndarray
    steps: int
    nfev: int
    t: np.ndarray  # accepted step times, s
    x: np.ndarray  # the robot's state at those times (rows): validity is checked at the accepted steps
    model: SnakeModel
    stats: dict
    extrapolated: bool = False  # the swim was finished in closed form from its periodic steady state
    extrapolated_from_cycle: int | None = None  # whole cycles integrated before that
    circle_radius: float | None = None  # m, of the steady motion's cycle starts (inf: straight)
    never_arrives: str = ""  # why the steady motion never reaches the distance ('' when it does)
    steady: SteadyCycle | None = None

    def periodic_dict(self) -> dict:
        """The extrapolation's keys for a JSON row."""
        return {"extrapolated": self.extrapolated, "extrapolated_from_cycle": self.extrapolated_from_cycle,
                "circle_radius": self.circle_radius, "never_arrives": self.never_arrives}


def _cumulative(ts, values, slopes, t_end, y_end):
    """Cubic Hermite interpolation of a running integral between the accepted steps."""

    def at(t: float) -> float:
        if t >= t_end:
            return float(y_end)
        k = int(np.searchsorted(ts, t, side="right")) - 1
        k = min(max(k, 0), len(ts) - 2)
        h = ts[k + 1] - ts[k]
        s = (t - ts[k]) / h
        return float((2 * s**3 - 3 * s**2 + 1) * values[k] + (s**3 - 2 * s**2 + s) * h * slopes[k]
                     + (-2 * s**3 + 3 * s**2) * values[k + 1] + (s**3 - s**2) * h * slopes[k + 1])

    return at


def fast_swim(model: SnakeModel, controller: GaitController, options: SwimOptions | None = None,
              max_steps: int = 5_000_000) -> FastSwimResult:
    """Same swim and metrics as :func:`snake_energy.experiments.swim.swim`, compiled."""
    require_unlimited_joints(model)
    opt = options or SwimOptions()
    n = model.n
    if controller.gait.n != n:
        raise ValueError(f"gait is for n = {controller.gait.n} but the robot has n = {n}")
    if opt.method not in METHODS:
        raise ValueError(f"the fast path integrates with {' or '.join(METHODS)}, not {opt.method!r}")
    if opt.dynamics != "newton_euler":
        raise ValueError("the fast path implements the Newton-Euler dynamics only")
    x0 = initial_state(model, controller, opt.initial_rates)
    y0 = np.concatenate([x0, [0.0, 0.0]])
    gait, pd = controller.gait, controller.pd
    stats = np.zeros(4, dtype=np.int64)  # Jacobians, factorisations, Newton failures, error rejections
    current = np.asarray(model.params.current, float)
    cycle_y, cycle_f = np.empty((2, y0.size)), np.empty((2, y0.size))
    rhs_args = (np.ascontiguousarray(gait.amplitudes), np.arange(n - 1) * gait.delta, float(gait.omega),
                float(gait.gamma), np.asarray(pd.kp, float), np.asarray(pd.kd, float),
                FEEDFORWARD_CODES[pd.feedforward], *fast.constants(model))
    status, t_end, y_end, ts, Es, ss, fEs, fss, xs, steps, nfev, settled = integrate(
        METHODS[opt.method], y0, float(opt.t_max), float(opt.distance), float(opt.rtol), float(opt.atol),
        int(max_steps), stats, rhs_args, float(gait.period),
        float(opt.settle_tolerance) if opt.extrapolate else 0.0, SETTLE_AGREEMENTS, not np.any(current),
        cycle_y, cycle_f)
    if status < 0:
        why = {-1: "step size underflow", -2: f"more than {max_steps} steps", -3: "non-finite state"}[status]
        raise SwimError(f"fast integration failed at t = {t_end:.4g} s: {why}")
    lay = model.layout
    energy_at = _cumulative(ts, Es, fEs, t_end, y_end[lay.energy])
    forward_at = _cumulative(ts, ss, fss, t_end, y_end[lay.distance])
    x_end = np.asarray(y_end[: lay.size])
    end_time, reached = float(t_end), status == 1
    extra: dict = {}
    if status == 2:
        steady = steady_cycle(model, gait.period, int(settled), ts, xs, Es, fEs, ss, fss, cycle_y, cycle_f,
                              x0[lay.position], bool(np.any(current)), opt.atol, opt.rtol)
        t_settled = end_time
        hit, why_not = steady.arrival(opt.distance)
        if hit is not None:
            end_time, reached = hit, True
            x_end = steady.state_at(hit)
        energy_at = _continued(energy_at, steady.energy_at, t_settled)
        forward_at = _continued(forward_at, steady.forward_at, t_settled)
        extra = dict(extrapolated=True, extrapolated_from_cycle=int(settled), circle_radius=steady.circle_radius,
                     never_arrives=why_not, steady=steady)
    metrics = swim_metrics(
        energy_at=energy_at, forward_distance_at=forward_at, end_time=end_time, reached=reached,
        distance=float(math.hypot(*(x_end[lay.position] - x0[lay.position]))), period=gait.period,
        total_mass=model.params.total_mass, heading_change=model.heading(x_end) - model.heading(x0),
        steady_cycles=opt.steady_cycles)
    return FastSwimResult(metrics=metrics, x_final=x_end, steps=int(steps), nfev=int(nfev),
                          t=np.asarray(ts), x=np.asarray(xs), model=model,
                          stats=dict(zip(("jacobians", "factorizations", "newton_failures", "rejected"),
                                         stats.tolist(), strict=True)), **extra)


def _continued(integrated, extrapolated, t_switch: float):
    return lambda t: integrated(t) if t <= t_switch else extrapolated(t)


def steady_cycle(model: SnakeModel, period: float, cycle: int, ts, xs, Es, fEs, ss, fss, cycle_y, cycle_f,
                 origin, translation_only: bool, atol: float, rtol: float) -> SteadyCycle:
    """The last integrated cycle [(cycle - 1) T, cycle T]: the accepted steps inside it and the states at
    its two ends (interpolated by the integrator)."""
    lay = model.layout
    t0, t1 = (cycle - 1) * period, cycle * period
    inside = (ts > t0) & (ts < t1)
    tau = np.concatenate([[0.0], ts[inside] - t0, [period]])
    keep = np.diff(tau) > 1e-12 * period  # a step that landed on a boundary
    tau = tau[np.concatenate([[True], keep])]

    def column(ends, values):
        out = np.concatenate([[ends[0]], values[inside], [ends[1]]])
        return out[np.concatenate([[True], keep])]

    x = np.vstack([cycle_y[0, : lay.size], xs[inside], cycle_y[1, : lay.size]])[np.concatenate([[True], keep])]
    return SteadyCycle(n=model.n, period=period, t0=t0, cycle=cycle - 1, tau=tau, x=x,
                       E=column(cycle_y[:, lay.energy], Es), fE=column(cycle_f[:, lay.energy], fEs),
                       s=column(cycle_y[:, lay.distance], ss), fs=column(cycle_f[:, lay.distance], fss),
                       origin=np.asarray(origin, float), translation_only=translation_only, atol=atol, rtol=rtol)
