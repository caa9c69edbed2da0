"""Compiled (numba) continuous-time swim: the closed-loop right-hand side and a stiff integrator.

The fast path of the study. The reference is :func:`snake_energy.swim.swim` (scipy Radau on the numpy
model); tests hold the two together. Everything that runs per step is compiled:

- the closed loop f(t, y), y = [x (2n+4), E, s]: eq. (19) gait, eq. (20) PD, Newton-Euler dynamics
  from :mod:`snake_sim.fast`, dE/dt = u . phid (eq. 22), ds/dt = forward velocity (eq. 3);
- TR-BDF2 (Bank et al.; Hosea & Shampine, the method of MATLAB's ode23tb that the paper used):
  a trapezoidal stage to t + gamma h and a BDF2 stage to t + h, both with the matrix
  I - (gamma/2) h J, L-stable, second order. The error estimate is the step's residual against the
  third-order quadrature on the three nodes, filtered through (I - (gamma/2) h J)^-1 as Shampine
  recommends for stiff problems. J by forward differences, reused while Newton converges;
- the stop at |p - p(0)| = distance, located on the cubic Hermite interpolant of the step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from snake_control.controller import GaitController
from snake_sim import fast
from snake_sim.fast import lu_factor, lu_solve
from snake_sim.model import SnakeModel

from .metrics import SwimMetrics, swim_metrics
from .swim import SwimError, SwimOptions, TrajectoryValidity, initial_state

FEEDFORWARD_CODES = {"acceleration": 0, "velocity": 1, "none": 2}
GAMMA = 2.0 - math.sqrt(2.0)



@njit(cache=True)
def closed_loop_rhs(t, y, out, amp, offsets, omega, gamma, kp, kd, ff_mode, scal, K, Kt, V, D):  # pragma: no cover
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
def integrate(y0, t_max, distance, rtol, atol, max_steps, stats, amp, offsets, omega, gamma, kp, kd, ff_mode,
              scal, K, Kt, V, D):  # pragma: no cover
    """TR-BDF2 from t = 0 until |p - p(0)| = distance or t_max.

    Returns (status, t_end, y_end, ts, Es, ss, fEs, fss, xs, steps, nfev) with xs the robot's state at
    each accepted step (rows; for the validity checks): status 1 = distance reached,
    0 = t_max, -1 = step size underflow, -2 = too many steps, -3 = non-finite state."""
    n = K.shape[0]
    size = y0.shape[0]
    pos, _, _, nx = fast.state_offsets(n)  # nx states feed back; E and s (at nx, nx + 1) are quadratures
    energy, forward = nx, nx + 1
    g = 2.0 - math.sqrt(2.0)
    d = 0.5 * g
    a_z = 1.0 / (g * (2.0 - g))
    a_y = (1.0 - g) ** 2 / (g * (2.0 - g))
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
    closed_loop_rhs(t, y, f, amp, offsets, omega, gamma, kp, kd, ff_mode, scal, K, Kt, V, D)
    nfev = 1
    p0x, p0y = y0[pos], y0[pos + 1]
    count = 0
    ts[0], Es[0], ss[0], fEs[0], fss[0] = t, y[energy], y[forward], f[energy], f[forward]
    xs[0] = y[:nx]
    J = np.zeros((size, size))
    fj = np.empty(size)
    yj = np.empty(size)
    fw = np.empty(size)  # f at the Newton iterate (work buffers: nothing is allocated per iteration)
    jac_fresh = False
    need_jac = True
    M = np.empty((size, size))
    piv = np.empty(size, dtype=np.int64)
    h = 1e-3
    h_factored = -1.0
    fz = np.empty(size)
    f1 = np.empty(size)
    steps = 0
    while t < t_max:
        if steps >= max_steps:
            return -2, t, y, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev
        if need_jac:
            yj[:] = y
            for j in range(nx):
                dy = 1.49e-8 * max(1.0, abs(y[j]))
                yj[j] = y[j] + dy
                closed_loop_rhs(t, yj, fj, amp, offsets, omega, gamma, kp, kd, ff_mode, scal, K, Kt, V, D)
                yj[j] = y[j]
                J[:, j] = (fj - f) / dy
            nfev += nx
            stats[0] += 1
            need_jac = False
            jac_fresh = True
            h_factored = -1.0
        h = min(h, t_max - t)
        if h < 1e-12:
            return -1, t, y, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev
        if h != h_factored:
            for i in range(size):
                for j in range(size):
                    M[i, j] = -d * h * J[i, j]
                M[i, i] += 1.0
            lu_factor(M, piv)
            stats[1] += 1
            h_factored = h
        scale = atol + rtol * np.abs(y)
        # Stage 1, trapezoid to t + g h: z - d h f(z) = y + d h f(y).
        rhs1 = y + d * h * f
        z = y + g * h * f
        ok = True
        for stage in range(2):
            if stage == 0:
                w, rhs, tw = z, rhs1, t + g * h
            else:
                w, rhs, tw = z + (1.0 - g) * h * fz, a_z * z - a_y * y, t + h
            last = 0.0
            converged = False
            for it in range(12):
                closed_loop_rhs(tw, w, fw, amp, offsets, omega, gamma, kp, kd, ff_mode, scal, K, Kt, V, D)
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
                ok = False
                break
            # f(w) evaluated, not taken from w - d h f(w) = rhs: that amplifies the Newton residual by 1/(d h).
            if stage == 0:
                z = w
                closed_loop_rhs(tw, z, fz, amp, offsets, omega, gamma, kp, kd, ff_mode, scal, K, Kt, V, D)
            else:
                y1 = w
                closed_loop_rhs(tw, y1, f1, amp, offsets, omega, gamma, kp, kd, ff_mode, scal, K, Kt, V, D)
            nfev += 1
        if not ok:
            if jac_fresh:
                h *= 0.3  # the Jacobian is current: the step is too long for Newton
                stats[2] += 1
            else:
                need_jac = True
            continue
        est = lu_solve(M, piv, y1 - y - h * (w_0 * f + w_g * fz + w_1 * f1))
        err = _rms(est, atol + rtol * np.maximum(np.abs(y), np.abs(y1)))
        if not math.isfinite(err):
            return -3, t, y, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev
        if err > 1.0:
            h *= max(0.2, 0.9 * err ** (-1.0 / 3.0))
            stats[3] += 1
            continue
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
            return 1, t_end, y_end, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev
        t, y = t_new, y1
        f[:] = f1
        jac_fresh = False
        h *= min(2.0, max(0.2, 0.9 * err ** (-1.0 / 3.0))) if err > 0 else 2.0
    return 0, t, y, *_trim(ts, Es, ss, fEs, fss, xs, count + 1), steps, nfev


@dataclass
class FastSwimResult(TrajectoryValidity):
    metrics: SwimMetrics
    x_final: np.ndarray
    steps: int
    nfev: int
    t: np.ndarray  # accepted step times, s
    x: np.ndarray  # the robot's state at those times (rows): validity is checked at the accepted steps
    model: SnakeModel
    stats: dict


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
    """Same swim and metrics as :func:`snake_energy.swim.swim`, compiled."""
    opt = options or SwimOptions()
    n = model.n
    if controller.gait.n != n:
        raise ValueError(f"gait is for n = {controller.gait.n} but the robot has n = {n}")
    if opt.dynamics != "newton_euler":
        raise ValueError("the fast path implements the Newton-Euler dynamics only")
    x0 = initial_state(model, controller, opt.initial_rates)
    y0 = np.concatenate([x0, [0.0, 0.0]])
    gait, pd = controller.gait, controller.pd
    stats = np.zeros(4, dtype=np.int64)  # Jacobians, factorisations, Newton failures, error rejections
    status, t_end, y_end, ts, Es, ss, fEs, fss, xs, steps, nfev = integrate(
        y0, float(opt.t_max), float(opt.distance), float(opt.rtol), float(opt.atol), int(max_steps), stats,
        np.ascontiguousarray(gait.amplitudes), np.arange(n - 1) * gait.delta, gait.omega, gait.gamma,
        np.asarray(pd.kp, float), np.asarray(pd.kd, float), FEEDFORWARD_CODES[pd.feedforward], *fast.constants(model))
    if status < 0:
        why = {-1: "step size underflow", -2: f"more than {max_steps} steps", -3: "non-finite state"}[status]
        raise SwimError(f"fast integration failed at t = {t_end:.4g} s: {why}")
    lay = model.layout
    x_end = np.asarray(y_end[: lay.size])
    metrics = swim_metrics(
        energy_at=_cumulative(ts, Es, fEs, t_end, y_end[lay.energy]),
        forward_distance_at=_cumulative(ts, ss, fss, t_end, y_end[lay.distance]),
        end_time=float(t_end), reached=status == 1,
        distance=float(math.hypot(*(x_end[lay.position] - x0[lay.position]))), period=gait.period,
        total_mass=model.params.total_mass, heading_change=model.heading(x_end) - model.heading(x0),
        steady_cycles=opt.steady_cycles)
    return FastSwimResult(metrics=metrics, x_final=x_end, steps=int(steps), nfev=int(nfev),
                          t=np.asarray(ts), x=np.asarray(xs), model=model,
                          stats=dict(zip(("jacobians", "factorizations", "newton_failures", "rejected"),
                                         stats.tolist(), strict=True)))
