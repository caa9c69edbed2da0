"""The tests' oracles: the plain numpy periods of the fixed-step methods the simulator runs compiled.

:class:`NumpyFixedStep` is a FixedStepIntegrator whose rosenbrock and rk4 periods are written out in
numpy from the same servo law (snake_sim.physics.servo) and the numpy Newton-Euler solve
(SnakeModel.mass_matrix_and_bias): an independent implementation that test_fast holds the compiled
periods to. Production never runs it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from snake_sim.physics import servo
from snake_sim.physics.fixed_step import FixedStepIntegrator, StepResult
from snake_sim.physics.methods import ROSENBROCK_GAMMA
from snake_sim.physics.servo import JointCommand, impedance_torque, motor_torque, stop_torque

Array = NDArray[np.float64]


class NumpyFixedStep(FixedStepIntegrator):
    """rosenbrock and rk4 in plain numpy (stable_pd as the production integrator runs it)."""

    def _period(self, x: Array, dt: float, steps: int, command: JointCommand, phi_k: Array, phid_k: Array,
                tau0: float, applied: Array) -> tuple[StepResult, float]:
        h = dt / steps
        if self.integrator == "rk4":
            return self._rk4(x, h, steps, command, phi_k, phid_k, tau0), math.inf
        if self.integrator == "rosenbrock":
            return self._rosenbrock(x, h, steps, command, phi_k, phid_k, tau0, applied), math.inf
        return super()._period(x, dt, steps, command, phi_k, phid_k, tau0, applied)

    def _demand(self, tau: float, x: Array, cmd: JointCommand, phi_k: Array, phid_k: Array) -> tuple[Array, Array]:
        """(the servo's demand before the motors' limits, the motors' torque for it) at x, tau into the command."""
        phi, phid = self.model.joints(x)
        if self.mode == "effort":
            demand = np.asarray(cmd.effort, float)
        else:
            demand = impedance_torque(cmd.effort, cmd.position, cmd.velocity, cmd.kp, cmd.kd, tau, phi, phid,
                                      phi_k, phid_k)
        return demand, motor_torque(demand, phid, self.limits)

    def _period_end(self, x: Array, work: float, applied: Array | None, tau: float, cmd: JointCommand, phi_k: Array,
                    phid_k: Array) -> StepResult:
        demand, u = self._demand(tau, x, cmd, phi_k, phid_k)
        at_stop = bool(np.any(np.abs(self.model.joints(x)[0]) > self.limits[servo.ANGLE]))
        return StepResult(x=x, effort=u if applied is None else applied, work=work,
                          limited=bool(np.any(u != demand)), at_stop=at_stop)

    def _derivative(self, tau: float, x: Array, cmd: JointCommand, phi_k: Array, phid_k: Array) -> tuple[Array, float]:
        u = self._demand(tau, x, cmd, phi_k, phid_k)[1]
        return self.model.state_derivative(x, u), float(u @ self.model.joints(x)[1])

    def _rk4(self, x: Array, h: float, steps: int, cmd: JointCommand, phi_k: Array, phid_k: Array,
             tau0: float = 0.0) -> StepResult:
        work = 0.0
        f = self._derivative
        for i in range(steps):
            tau = tau0 + i * h
            k1, w1 = f(tau, x, cmd, phi_k, phid_k)
            k2, w2 = f(tau + 0.5 * h, x + 0.5 * h * k1, cmd, phi_k, phid_k)
            k3, w3 = f(tau + 0.5 * h, x + 0.5 * h * k2, cmd, phi_k, phid_k)
            k4, w4 = f(tau + h, x + h * k3, cmd, phi_k, phid_k)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            work += (h / 6.0) * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
            if not np.all(np.isfinite(x)):
                break
        return self._period_end(x, work, None, tau0 + steps * h, cmd, phi_k, phid_k)

    def _rosenbrock(self, x: Array, h: float, steps: int, cmd: JointCommand, phi_k: Array, phid_k: Array,
                    tau0: float = 0.0, applied: Array | None = None) -> StepResult:
        """ROS2 W-method (Verwer, Spee, Blom, Hundsdorfer 1999), gamma = 1 + 1/sqrt(2):
            (I - gamma h J) k1 = f(y) + gh f_t,  (I - gamma h J) k2 = f(y + h k1) - 2 k1 - gh f_t,
            y+ = y + h (3 k1 + k2) / 2,
        with J the stiff part: the joint torques' dependence on the joint angles and rates, as the gains
        Kq, Kv of the motors (servo.motor_gains: the servo's where the motor follows it) and the stops
        (servo.stop_gains), taken at each substep's start (fast.rosenbrock_period explains the reduced
        system).

        With an actuator lag T the motor torque a joins the state, a' = (c - a) / T for the motors' demand
        c(q, v, t), whose Jacobian is -(Kp D, Kd D) / T. A stage (I - gh J) [kq; kv; ka] = [rq; rv; ra]
        then gives ka = keep ra - share (Kp D kq + Kd D kv) with share = gh / (T + gh), keep = T / (T + gh),
        and with kq = rq + gh kv the one (n+2)-system
            [M + D^T (gh Kv + gh^2 Kq) D] kv = M rv - gh D^T Kq D rq + gh keep D^T ra,
        where Kq, Kv hold the motors' gains times share, the stops' in full; the servo's explicit time
        dependence kp phid* / T enters ra."""
        model, n, lay = self.model, self.model.n, self.model.layout
        D, Dt = self._D, self._Dt
        gh = ROSENBROCK_GAMMA * h
        lag = self.actuator_lag
        share, keep = (gh / (lag + gh), lag / (lag + gh)) if lag > 0 else (1.0, 0.0)
        joints = n - 1
        kp, kd = (cmd.kp, cmd.kd) if self.mode == "impedance" else (np.zeros(joints), np.zeros(joints))

        def lift(torque: Array) -> Array:
            return np.concatenate([Dt @ torque, np.zeros(2)])

        def forces(y: Array, tau: float, a: Array) -> tuple[Array, Array, Array, Array, Array, Array]:
            """M, M z (the joint torques included), the servo's demand, the motors' torque for it, the
            torque the motors apply, phid."""
            phi, phid = model.joints(y)
            demand, c = self._demand(tau, y, cmd, phi_k, phid_k)
            u = a if lag > 0 else c
            M, f = model.mass_matrix_and_bias(y)
            f[:n] += Dt @ (u + stop_torque(phi, phid, self.limits) if self.stops else u)
            return M, f, demand, c, u, phid

        y = np.array(x, float)
        a = np.zeros(joints) if applied is None else np.array(applied, float)
        work = 0.0
        for i in range(steps):
            tau = tau0 + i * h
            M0, f0, demand, c0, u0, phid0 = forces(y, tau, a)
            kp_motor, kd_motor = servo.motor_gains(demand, phid0, self.limits, kp, kd)
            ks, ds = servo.stop_gains(model.joints(y)[0], phid0, self.limits, h)
            kq, kv = share * kp_motor + ks, share * kd_motor + ds
            G = np.zeros_like(M0)
            G[:n, :n] = Dt @ ((gh * kv + gh * gh * kq)[:, None] * D)
            A = M0 + G
            ramp = kp_motor * cmd.velocity  # d(demand)/d(tau) where the motor follows the servo
            v0 = y[lay.rates]
            if lag > 0:
                ra1 = (c0 - a) / lag + gh * ramp / lag
                k1v = np.linalg.solve(A, f0 + gh * lift(keep * ra1 - kq * (D @ v0[:n])))
            else:
                k1v = np.linalg.solve(A, f0 + gh * lift(ramp - kq * (D @ v0[:n])))
            k1q = v0 + gh * k1v
            k1a = (keep * ra1 - share * (kp_motor * (D @ k1q[:n]) + kd_motor * (D @ k1v[:n]))) if lag > 0 else 0.0
            y1 = np.concatenate([y[lay.coordinates] + h * k1q, v0 + h * k1v])
            a1 = a + h * k1a
            M1, f1, _, c1, u1, phid1 = forces(y1, tau + h, a1)
            rq = y1[lay.rates] - 2.0 * k1q
            rv = M0 @ (np.linalg.solve(M1, f1) - 2.0 * k1v)
            if lag > 0:
                ra2 = (c1 - a1) / lag - 2.0 * k1a - gh * ramp / lag
                k2v = np.linalg.solve(A, rv + gh * lift(keep * ra2 - kq * (D @ rq[:n])))
                k2q = rq + gh * k2v
                k2a = keep * ra2 - share * (kp_motor * (D @ k2q[:n]) + kd_motor * (D @ k2v[:n]))
                a = a + h * (1.5 * k1a + 0.5 * k2a)
            else:
                k2v = np.linalg.solve(A, rv + gh * lift(-ramp - kq * (D @ rq[:n])))
                k2q = rq + gh * k2v
            y = np.concatenate([y[lay.coordinates] + h * (1.5 * k1q + 0.5 * k2q), v0 + h * (1.5 * k1v + 0.5 * k2v)])
            work += 0.5 * h * (float(u0 @ phid0) + float(u1 @ phid1))
            if not np.all(np.isfinite(y)):
                break
        return self._period_end(y, work, a if lag > 0 else None, tau0 + steps * h, cmd, phi_k, phid_k)
