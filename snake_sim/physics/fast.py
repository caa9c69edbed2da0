"""Compiled (numba) Newton-Euler accelerations and RK4 control period: the fast path.

Same equations as :meth:`snake_sim.physics.model.SnakeModel.mass_matrix_and_bias` (the numpy reference),
the servo law of :func:`snake_sim.physics.servo.impedance_torque` and the state layout of
:func:`snake_sim.robot.state.offsets`, both compiled from those very functions; tests hold the compiled
accelerations and period to the numpy ones. numba caches the machine code after the first run.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from snake_sim.physics import servo
from snake_sim.physics.methods import ROSENBROCK_GAMMA
from snake_sim.physics.model import SnakeModel
from snake_sim.robot import state

state_offsets = njit(cache=True)(state.offsets)
impedance_torque = njit(cache=True)(servo.impedance_torque)
motor_torque = njit(cache=True)(servo.motor_torque)
stop_torque = njit(cache=True)(servo.stop_torque)
motor_gains = njit(cache=True)(servo.motor_gains)
stop_gains = njit(cache=True)(servo.stop_gains)


def constants(model: SnakeModel) -> tuple:
    """The flat arguments every compiled function takes, built once per robot."""
    p = model.params
    scal = np.array([p.l, p.m, p.J, p.c_t, p.c_n, p.mu_n, p.lambda1, p.lambda2, p.lambda3,
                     p.current[0], p.current[1]])
    return (scal, np.ascontiguousarray(model.mats.K), np.ascontiguousarray(model.mats.K.T),
            np.ascontiguousarray(model.mats.V), np.ascontiguousarray(model.mats.D))


@njit(cache=True, fastmath=False)
def accelerations(x, u, scal, K, Kt, V, D):  # pragma: no cover - compiled
    """[thdd; pdd] for state x and joint torques u (eq. 18)."""
    n = K.shape[0]
    M = np.empty((n + 2, n + 2))
    h = np.empty(n + 2)
    mass_matrix_and_forces(x, u, scal, K, Kt, V, D, M, h)
    cholesky_solve(M, h)
    return h


@njit(cache=True)
def cholesky_solve(A, b):  # pragma: no cover - compiled
    """Solve A z = b in place for a symmetric positive definite A (the mass matrix): b becomes z, A its
    Cholesky factor. At sizes 7-22 plain loops beat LAPACK's call overhead."""
    cholesky_factor(A)
    cholesky_substitute(A, b)


@njit(cache=True)
def cholesky_factor(A):  # pragma: no cover - compiled
    """A = L L^T in place (L in the lower triangle) for a symmetric positive definite A; False if it is not."""
    m = A.shape[0]
    for j in range(m):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, m):
            v = A[i, j]
            for k in range(j):
                v -= A[i, k] * A[j, k]
            A[i, j] = v / d
    return True


@njit(cache=True)
def cholesky_substitute(A, b):  # pragma: no cover - compiled
    """Solve L L^T z = b in place with cholesky_factor's A: b becomes z."""
    m = A.shape[0]
    for i in range(m):
        v = b[i]
        for k in range(i):
            v -= A[i, k] * b[k]
        b[i] = v / A[i, i]
    for i in range(m - 1, -1, -1):
        v = b[i]
        for k in range(i + 1, m):
            v -= A[k, i] * b[k]
        b[i] = v / A[i, i]


@njit(cache=True, fastmath=False)
def mass_matrix_and_forces(x, u, scal, K, Kt, V, D, M, h):  # pragma: no cover - compiled
    """Fill M and h with M [thdd; pdd] = h, the joint torques D^T u included (SnakeModel.mass_matrix_and_bias).

    Written as loops over the links: at these sizes the matrix-vector products as BLAS calls (and their
    temporaries) cost more than the arithmetic (benchmarks/bench_physics.py measures the period); N^T N,
    the one n^3 product, stays a BLAS call."""
    n = K.shape[0]
    l, m, J, ct, cn, mu, lam1, lam2, lam3, vcx, vcy = (  # noqa: E741 - the paper's symbols
        scal[0], scal[1], scal[2], scal[3], scal[4], scal[5], scal[6], scal[7], scal[8], scal[9], scal[10])
    _, rates, velocity, _ = state_offsets(n)
    s = np.empty(n)
    c = np.empty(n)
    st = np.empty(n)  # s thd, c thd, s thd^2, c thd^2
    ctd = np.empty(n)
    s2 = np.empty(n)
    c2 = np.empty(n)
    for i in range(n):
        s[i] = math.sin(x[i])
        c[i] = math.cos(x[i])
        w = x[rates + i]
        st[i], ctd[i], s2[i], c2[i] = s[i] * w, c[i] * w, s[i] * w * w, c[i] * w * w
    # Link velocities, the non-inertial fluid forces and the normal acceleration term a_n0.
    fox = np.empty(n)
    foy = np.empty(n)
    a_n0 = np.empty(n)
    for i in range(n):
        a1 = a2 = a3 = a4 = 0.0
        for j in range(n):
            kij = Kt[i, j]
            a1 += kij * st[j]
            a2 += kij * ctd[j]
            a3 += kij * s2[j]
            a4 += kij * c2[j]
        dx = l * a1 + x[velocity] - vcx
        dy = -l * a2 + x[velocity + 1] - vcy
        a_n0[i] = l * (c[i] * a3 - s[i] * a4)
        vt = c[i] * dx + s[i] * dy
        vn = -s[i] * dx + c[i] * dy
        qt = ct * (vt + vt * abs(vt))
        qn = cn * (vn + vn * abs(vn))
        w = mu * (c[i] * vcx + s[i] * vcy) * x[rates + i]
        fox[i] = -(c[i] * qt - s[i] * qn) + s[i] * w
        foy[i] = -(s[i] * qt + c[i] * qn) - c[i] * w
    N = np.empty((n, n))
    ml2 = m * l * l
    svc_thd2 = np.zeros(n)
    for i in range(n):
        for j in range(n):
            N[i, j] = s[i] * Kt[i, j] * s[j] + c[i] * Kt[i, j] * c[j]
            svs = s[i] * V[i, j] * s[j] + c[i] * V[i, j] * c[j]
            svc = s[i] * V[i, j] * c[j] - c[i] * V[i, j] * s[j]
            M[i, j] = ml2 * svs
            svc_thd2[i] += svc * x[rates + j] * x[rates + j]
    Nts = np.zeros(n)
    Ntc = np.zeros(n)
    Nta = np.zeros(n)
    for i in range(n):
        for k in range(n):
            Nts[i] += N[k, i] * s[k]
            Ntc[i] += N[k, i] * c[k]
            Nta[i] += N[k, i] * a_n0[k]
    NtN = N.T.copy() @ N
    for i in range(n):
        for j in range(n):
            M[i, j] += l * l * mu * NtN[i, j]
        M[i, i] += J + lam1
        M[i, n] = M[n, i] = l * mu * Nts[i]
        M[i, n + 1] = M[n + 1, i] = -l * mu * Ntc[i]
    ss = cc = sc = sa = ca = fx = fy = 0.0
    for i in range(n):
        ss += s[i] * s[i]
        cc += c[i] * c[i]
        sc += s[i] * c[i]
        sa += s[i] * a_n0[i]
        ca += c[i] * a_n0[i]
        fx += fox[i]
        fy += foy[i]
    M[n, n] = n * m + mu * ss
    M[n + 1, n + 1] = n * m + mu * cc
    M[n, n + 1] = M[n + 1, n] = -mu * sc
    joints = D.shape[0]
    for i in range(n):
        kfx = kfy = dtu = 0.0
        for j in range(n):
            kfx += K[i, j] * fox[j]
            kfy += K[i, j] * foy[j]
        for j in range(joints):
            dtu += D[j, i] * u[j]
        w = x[rates + i]
        h[i] = (-lam2 * w - lam3 * w * abs(w) - ml2 * svc_thd2[i] + (l * mu) * Nta[i] + l * (s[i] * kfx - c[i] * kfy)
                + dtu)
    h[n] = fx + mu * sa
    h[n + 1] = fy - mu * ca


@njit(cache=True)
def _demand(x, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D):  # pragma: no cover
    """(the servo's torque demand before the motor's limits, phi, phid) at state x, tau into the command."""
    n = D.shape[1]
    _, rates, rates_end, _ = state_offsets(n)
    phi = D @ x[:n]
    phid = D @ x[rates:rates_end]
    if impedance:
        return impedance_torque(effort, position, velocity, kp, kd, tau, phi, phid, phi_k, phid_k), phi, phid
    return effort.copy(), phi, phid


@njit(cache=True)
def _derivative(x, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, scal, K, Kt, V, D, limits,
                out):  # pragma: no cover
    _, rates, _, _ = state_offsets(K.shape[0])
    demand, _, phid = _demand(x, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D)
    u = motor_torque(demand, phid, limits)
    z = accelerations(x, u, scal, K, Kt, V, D)
    out[:rates] = x[rates:]
    out[rates:] = z
    return u @ phid, u


@njit(cache=True)
def _period_end(x, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D, limits):  # pragma: no cover
    """(the motor torque at the end of a period, whether the motors' limits cut the demand there, whether a
    joint is in its stop there)."""
    demand, phi, phid = _demand(x, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D)
    u = motor_torque(demand, phid, limits)
    return u, bool(np.any(u != demand)), bool(np.any(np.abs(phi) > limits[servo.ANGLE]))


@njit(cache=True)
def fastest_joint_rate(x, D):  # pragma: no cover
    """max |phid| of state x, or inf if x is not finite: the health check, without a trip to Python."""
    n = D.shape[1]
    if not np.all(np.isfinite(x)):
        return np.inf
    _, rates, rates_end, _ = state_offsets(n)
    return np.max(np.abs(D @ x[rates:rates_end])) if n > 1 else 0.0


@njit(cache=True)
def rk4_period(x, dt, steps, effort, position, velocity, kp, kd, impedance, tau0, phi_k, phid_k, applied, lag,
               scal, K, Kt, V, D, limits):  # pragma: no cover
    """One control period of classic RK4 with ``steps`` substeps; returns (x, motor torque at the end, joint
    work, fastest joint rate at the end, whether the motors' limits cut the demand at the end, whether a joint
    is in its stop at the end). No angle stop, no actuator lag (``applied`` and ``lag`` unused): the
    integrator refuses them.

    The impedance correction is anchored at the command's own state (phi_k, phid_k), tau0 seconds
    before this period starts (0 in lockstep)."""
    h = dt / steps
    size = x.shape[0]
    k1 = np.empty(size)
    k2 = np.empty(size)
    k3 = np.empty(size)
    k4 = np.empty(size)
    x = x.copy()
    work = 0.0
    for i in range(steps):
        tau = tau0 + i * h
        w1, _ = _derivative(x, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, scal, K, Kt, V, D,
                            limits, k1)
        w2, _ = _derivative(x + 0.5 * h * k1, tau + 0.5 * h, effort, position, velocity, kp, kd, phi_k, phid_k,
                            impedance, scal, K, Kt, V, D, limits, k2)
        w3, _ = _derivative(x + 0.5 * h * k2, tau + 0.5 * h, effort, position, velocity, kp, kd, phi_k, phid_k,
                            impedance, scal, K, Kt, V, D, limits, k3)
        w4, _ = _derivative(x + h * k3, tau + h, effort, position, velocity, kp, kd, phi_k, phid_k,
                            impedance, scal, K, Kt, V, D, limits, k4)
        x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        work += (h / 6.0) * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
        if not np.all(np.isfinite(x)):
            break
    u_end, cut, at_stop = _period_end(x, tau0 + steps * h, effort, position, velocity, kp, kd, phi_k, phid_k,
                                      impedance, D, limits)
    return x, u_end, work, fastest_joint_rate(x, D), cut, at_stop


@njit(cache=True)
def lu_factor(a, piv):  # pragma: no cover - LU with partial pivoting, in place; False if singular
    """LU factorization with partial pivoting, in place; False if singular."""
    m = a.shape[0]
    for k in range(m):
        p = k + np.argmax(np.abs(a[k:, k]))
        piv[k] = p
        if p != k:
            for j in range(m):
                a[k, j], a[p, j] = a[p, j], a[k, j]
        if a[k, k] == 0.0:
            return False
        for i in range(k + 1, m):
            a[i, k] /= a[k, k]
            f = a[i, k]
            if f != 0.0:
                for j in range(k + 1, m):
                    a[i, j] -= f * a[k, j]
    return True


@njit(cache=True)
def lu_solve(a, piv, b):  # pragma: no cover - with lu_factor's a and piv
    """Solve with lu_factor's factors and pivots."""
    m = a.shape[0]
    x = b.copy()
    for k in range(m):
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]
    for i in range(m):
        for j in range(i):
            x[i] -= a[i, j] * x[j]
    for i in range(m - 1, -1, -1):
        for j in range(i + 1, m):
            x[i] -= a[i, j] * x[j]
        x[i] /= a[i, i]
    return x


@njit(cache=True)
def _joint_space_form(D, w, G):  # pragma: no cover
    """G[:n, :n] = D^T diag(w) D: joint-space gains in the generalized coordinates."""
    n = D.shape[1]
    joints = D.shape[0]
    for r in range(n):
        for c in range(n):
            v = 0.0
            for j in range(joints):
                v += D[j, r] * w[j] * D[j, c]
            G[r, c] = v


@njit(cache=True)
def rosenbrock_period(x, dt, steps, effort, position, velocity, kp, kd, impedance, tau0, phi_k, phid_k, applied, lag,
                      scal, K, Kt, V, D, limits):  # pragma: no cover
    """One control period of the ROS2 W-method with ``steps`` substeps; returns rk4_period's six values.

    Two stages, linearly implicit in the stiff part J = d[qd; qdd]/d[q; qd; tau] with qdd = M^-1 (... -
    D^T Kp D phi - D^T Kd D phid + D^T Kp phid* tau): the (2n+4)-system (I - gamma h J) k = r reduces to
    one (n+2)-system with A = M + gamma h D^T Kd D + (gamma h)^2 D^T Kp D. L-stable for the servo's fast
    mode, second order for the rest (Verwer et al. 1999). Kp and Kd are the motors' gains at the stage
    start (servo.motor_gains: none for a joint at its torque limit) plus the stops' (servo.stop_gains).
    With an actuator lag T the motor torque a is a state, a' = (c - a) / T with c the motors' demand
    (``applied``: a at the start); eliminating its stage increment scales the motors' gains by
    gh / (T + gh) and brings c - a in through D^T (FixedStepIntegrator._rosenbrock derives it). The
    joint work is the trapezoid over the two stage points."""
    n = K.shape[0]
    _, rates, _, size = state_offsets(n)
    m = n + 2
    joints = D.shape[0]
    h = dt / steps
    gh = ROSENBROCK_GAMMA * h
    lagged = lag > 0.0
    share = gh / (lag + gh) if lagged else 1.0  # the motors' share of the implicit part, through the lag
    keep = lag / (lag + gh) if lagged else 0.0
    stops = bool(np.any(np.isfinite(limits[servo.ANGLE])))
    motor_limited = bool(np.any(np.isfinite(limits[servo.EFFORT])) or np.any(np.isfinite(limits[servo.VELOCITY])))
    kp_servo = np.zeros(joints)  # the servo's gains as the state sees them (none in effort mode)
    kd_servo = np.zeros(joints)
    if impedance:
        kp_servo[:] = kp
        kd_servo[:] = kd
    # While the motors follow their servos and no stop is near, the implicit part is the same every substep.
    free = np.zeros((m, m))  # gh D^T Kd D + gh^2 D^T Kp D
    _joint_space_form(D, share * (gh * kd_servo + gh * gh * kp_servo), free)
    kq_free = share * kp_servo
    ramp_free = kp_servo * velocity  # d(demand)/d(tau)
    Bq_free = np.zeros((m, m))  # D^T Kq D and D^T ramp in the generalized coordinates, for the plain case
    _joint_space_form(D, kq_free, Bq_free)
    btau_free = np.zeros(m)
    btau_free[:n] = D.T @ ramp_free
    G = np.zeros((m, m))
    M0 = np.empty((m, m))
    f0 = np.empty(m)
    M1 = np.empty((m, m))
    f1 = np.empty(m)
    A = np.empty((m, m))
    lift = np.zeros(m)  # D^T of a joint-space vector, in the generalized coordinates
    y = x.copy()
    y1 = np.empty(size)
    a = applied.copy()
    k1a = np.zeros(joints)
    k2a = np.zeros(joints)
    work = 0.0
    for i in range(steps):
        tau = tau0 + i * h
        demand, phi0, phid0 = _demand(y, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D)
        c0 = demand
        clipped = False
        if motor_limited:
            c0 = motor_torque(demand, phid0, limits)
            clipped = bool(np.any(c0 != demand))
        kp_motor, kd_motor = kp_servo, kd_servo
        if clipped:
            kp_motor, kd_motor = motor_gains(demand, phid0, limits, kp_servo, kd_servo)
        u0 = a.copy() if lagged else c0
        torque = u0
        ks = kd_servo  # placeholders until the stops say otherwise
        ds = kd_servo
        pushing = False
        if stops:
            torque = u0 + stop_torque(phi0, phid0, limits)
            ks, ds = stop_gains(phi0, phid0, limits, h)
            pushing = bool(np.any(ks > 0.0))
        mass_matrix_and_forces(y, torque, scal, K, Kt, V, D, M0, f0)
        if pushing or clipped:
            kq = share * kp_motor
            kv = share * kd_motor
            if pushing:
                kq += ks
                kv += ds
            _joint_space_form(D, gh * kv + gh * gh * kq, G)
            W = G
            ramp = kp_motor * velocity
        else:
            kq, W, ramp = kq_free, free, ramp_free
        for r in range(m):
            for c in range(m):
                A[r, c] = M0[r, c] + W[r, c]
        v0 = y[rates:]
        # A is symmetric positive definite (M is, the gains' part is semidefinite): one Cholesky
        # factorisation serves both stages, half an LU's work, and M1's solve is one too.
        if not cholesky_factor(A):
            y[:] = np.nan
            break
        # Stage 1: r = f(y) (tau' = 1); with M r_v = f0 no solve with M is needed.
        plain = not (lagged or pushing or clipped)  # the servo's gains as they are: matrices built once
        ra1 = k1a
        if plain:
            k1v = f0 - gh * (Bq_free @ v0) + gh * btau_free
        else:
            if lagged:
                ra1 = (c0 - a) / lag + gh * ramp / lag
                lift[:n] = D.T @ (keep * ra1 - kq * (D @ v0[:n]))
            else:
                lift[:n] = D.T @ (ramp - kq * (D @ v0[:n]))
            k1v = f0 + gh * lift
        cholesky_substitute(A, k1v)
        k1q = v0 + gh * k1v
        y1[:rates] = y[:rates] + h * k1q
        y1[rates:] = v0 + h * k1v
        a1 = a
        if lagged:
            k1a = keep * ra1 - share * (kp_motor * (D @ k1q[:n]) + kd_motor * (D @ k1v[:n]))
            a1 = a + h * k1a
        demand, phi1, phid1 = _demand(y1, tau + h, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D)
        c1 = motor_torque(demand, phid1, limits) if motor_limited else demand
        u1 = a1 if lagged else c1
        torque = u1 + stop_torque(phi1, phid1, limits) if stops else u1
        mass_matrix_and_forces(y1, torque, scal, K, Kt, V, D, M1, f1)
        if not cholesky_factor(M1):
            y[:] = np.nan
            break
        cholesky_substitute(M1, f1)  # f1 becomes z1, the accelerations at the stage point
        # Stage 2: r = f(y + h k1) - 2 k1 (tau' = 1 - 2).
        rq = y1[rates:] - 2.0 * k1q
        ra2 = k1a
        if plain:
            k2v = M0 @ (f1 - 2.0 * k1v) - gh * (Bq_free @ rq) - gh * btau_free
        else:
            if lagged:
                ra2 = (c1 - a1) / lag - 2.0 * k1a - gh * ramp / lag
                lift[:n] = D.T @ (keep * ra2 - kq * (D @ rq[:n]))
            else:
                lift[:n] = D.T @ (-ramp - kq * (D @ rq[:n]))
            k2v = M0 @ (f1 - 2.0 * k1v) + gh * lift
        cholesky_substitute(A, k2v)
        k2q = rq + gh * k2v
        if lagged:
            k2a = keep * ra2 - share * (kp_motor * (D @ k2q[:n]) + kd_motor * (D @ k2v[:n]))
            a += h * (1.5 * k1a + 0.5 * k2a)
        y[:rates] += h * (1.5 * k1q + 0.5 * k2q)
        y[rates:] += h * (1.5 * k1v + 0.5 * k2v)
        work += 0.5 * h * (u0 @ phid0 + u1 @ phid1)
        if not np.all(np.isfinite(y)):
            break
    u_end, cut, at_stop = _period_end(y, tau0 + steps * h, effort, position, velocity, kp, kd, phi_k, phid_k,
                                      impedance, D, limits)
    return y, a if lagged else u_end, work, fastest_joint_rate(y, D), cut, at_stop
