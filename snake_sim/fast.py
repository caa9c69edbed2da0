"""Compiled (numba) Newton-Euler accelerations and RK4 control period: the fast path.

Same equations as :meth:`snake_sim.model.SnakeModel.mass_matrix_and_bias` (the numpy reference),
the servo law of :func:`snake_sim.servo.impedance_torque` and the state layout of
:func:`snake_sim.state.offsets`, both compiled from those very functions; tests hold the compiled
accelerations and period to the numpy ones. numba caches the machine code after the first run.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import servo, state
from .methods import ROSENBROCK_GAMMA
from .model import SnakeModel

state_offsets = njit(cache=True)(state.offsets)
impedance_torque = njit(cache=True)(servo.impedance_torque)
saturate = njit(cache=True)(servo.saturate)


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
    temporaries) cost more than the arithmetic (2.05x / 1.49x / 1.01x faster for n = 5 / 10 / 20 than the
    array form, measured in one run); N^T N, the one n^3 product, stays a BLAS call."""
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
def _derivative(x, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, scal, K, Kt, V, D, limit,
                out):
    n = K.shape[0]
    _, rates, rates_end, _ = state_offsets(n)
    phid = D @ x[rates:rates_end]
    if impedance:
        u = impedance_torque(effort, position, velocity, kp, kd, tau, D @ x[:n], phid, phi_k, phid_k)
    else:
        u = effort.copy()
    u = saturate(u, limit)
    z = accelerations(x, u, scal, K, Kt, V, D)
    out[:rates] = x[rates:]
    out[rates:] = z
    return u @ phid, u


@njit(cache=True)
def fastest_joint_rate(x, D):  # pragma: no cover
    """max |phid| of state x, or inf if x is not finite: the health check, without a trip to Python."""
    n = D.shape[1]
    if not np.all(np.isfinite(x)):
        return np.inf
    _, rates, rates_end, _ = state_offsets(n)
    return np.max(np.abs(D @ x[rates:rates_end])) if n > 1 else 0.0


@njit(cache=True)
def rk4_period(x, dt, steps, effort, position, velocity, kp, kd, impedance, tau0, phi_k, phid_k,
               scal, K, Kt, V, D, limit):  # pragma: no cover
    """One control period of classic RK4 with ``steps`` substeps; returns (x, u at the end, joint work,
    fastest joint rate at the end).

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
                            limit, k1)
        w2, _ = _derivative(x + 0.5 * h * k1, tau + 0.5 * h, effort, position, velocity, kp, kd, phi_k, phid_k,
                            impedance, scal, K, Kt, V, D, limit, k2)
        w3, _ = _derivative(x + 0.5 * h * k2, tau + 0.5 * h, effort, position, velocity, kp, kd, phi_k, phid_k,
                            impedance, scal, K, Kt, V, D, limit, k3)
        w4, _ = _derivative(x + h * k3, tau + h, effort, position, velocity, kp, kd, phi_k, phid_k,
                            impedance, scal, K, Kt, V, D, limit, k4)
        x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        work += (h / 6.0) * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
        if not np.all(np.isfinite(x)):
            break
    _, u_end = _derivative(x, tau0 + steps * h, effort, position, velocity, kp, kd, phi_k, phid_k, impedance,
                           scal, K, Kt, V, D, limit, k1)
    return x, u_end, work, fastest_joint_rate(x, D)


@njit(cache=True)
def _servo_torque(x, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D, limit):  # pragma: no cover
    n = D.shape[1]
    _, rates, rates_end, _ = state_offsets(n)
    phid = D @ x[rates:rates_end]
    if impedance:
        u = impedance_torque(effort, position, velocity, kp, kd, tau, D @ x[:n], phid, phi_k, phid_k)
    else:
        u = effort.copy()
    return saturate(u, limit), phid


@njit(cache=True)
def lu_factor(a, piv):  # pragma: no cover - LU with partial pivoting, in place; False if singular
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
def rosenbrock_period(x, dt, steps, effort, position, velocity, kp, kd, impedance, tau0, phi_k, phid_k,
                      scal, K, Kt, V, D, limit):  # pragma: no cover
    """One control period of the ROS2 W-method with ``steps`` substeps; returns (x, u at the end, joint work,
    fastest joint rate at the end).

    Two stages, linearly implicit in the servo's stiff part J = d[qd; qdd]/d[q; qd; tau] with
    qdd = M^-1 (... - D^T Kp D phi - D^T Kd D phid + D^T Kp phid* tau): the (2n+4)-system
    (I - gamma h J) k = r reduces to one (n+2)-system with A = M + gamma h D^T Kd D + (gamma h)^2 D^T Kp D.
    L-stable for the servo's fast mode, second order for the rest (Verwer et al. 1999). The joint
    work is the trapezoid over the two stage points."""
    n = K.shape[0]
    _, rates, _, size = state_offsets(n)
    m = n + 2
    h = dt / steps
    gh = ROSENBROCK_GAMMA * h
    Bp = np.zeros((m, m))  # D^T Kp D, D^T Kd D and D^T Kp phid* in generalized coordinates
    Bd = np.zeros((m, m))
    btau = np.zeros(m)
    if impedance:
        Bp[:n, :n] = D.T @ (kp.reshape(-1, 1) * D)
        Bd[:n, :n] = D.T @ (kd.reshape(-1, 1) * D)
        btau[:n] = D.T @ (kp * velocity)
    M0 = np.empty((m, m))
    f0 = np.empty(m)
    M1 = np.empty((m, m))
    f1 = np.empty(m)
    A = np.empty((m, m))
    y = x.copy()
    y1 = np.empty(size)
    work = 0.0
    for i in range(steps):
        tau = tau0 + i * h
        u0, phid0 = _servo_torque(y, tau, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D, limit)
        mass_matrix_and_forces(y, u0, scal, K, Kt, V, D, M0, f0)
        for r in range(m):
            for c in range(m):
                A[r, c] = M0[r, c] + gh * Bd[r, c] + (gh * gh) * Bp[r, c]
        v0 = y[rates:]
        # A is symmetric positive definite (M is, D^T Kd D and D^T Kp D are semidefinite): one Cholesky
        # factorisation serves both stages, half an LU's work, and M1's solve is one too.
        if not cholesky_factor(A):
            y[:] = np.nan
            break
        # Stage 1: r = f(y) (tau' = 1); with M r_v = f0 no solve with M is needed.
        k1v = f0 - gh * (Bp @ v0) + gh * btau
        cholesky_substitute(A, k1v)
        k1q = v0 + gh * k1v
        y1[:rates] = y[:rates] + h * k1q
        y1[rates:] = v0 + h * k1v
        u1, phid1 = _servo_torque(y1, tau + h, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D, limit)
        mass_matrix_and_forces(y1, u1, scal, K, Kt, V, D, M1, f1)
        if not cholesky_factor(M1):
            y[:] = np.nan
            break
        cholesky_substitute(M1, f1)  # f1 becomes z1, the accelerations at the stage point
        # Stage 2: r = f(y + h k1) - 2 k1 (tau' = 1 - 2).
        rq = y1[rates:] - 2.0 * k1q
        k2v = M0 @ (f1 - 2.0 * k1v) - gh * (Bp @ rq) - gh * btau
        cholesky_substitute(A, k2v)
        k2q = rq + gh * k2v
        y[:rates] += h * (1.5 * k1q + 0.5 * k2q)
        y[rates:] += h * (1.5 * k1v + 0.5 * k2v)
        work += 0.5 * h * (u0 @ phid0 + u1 @ phid1)
        if not np.all(np.isfinite(y)):
            break
    u_end, _ = _servo_torque(y, tau0 + steps * h, effort, position, velocity, kp, kd, phi_k, phid_k, impedance, D,
                             limit)
    return y, u_end, work, fastest_joint_rate(y, D)
