"""Fixed-step integration over one control period, as the ROS simulator's joint servos do it.

A joint command (:class:`snake_sim.physics.servo.JointCommand`) for the period [t_k, t_k + dt) is the
controller's torque u_k (eq. 20 at t_k) with its references and gains. Two command modes:

- ``impedance`` (default): the servo runs the PD loop locally at every internal step
  (:func:`snake_sim.physics.servo.impedance_torque`), so u(t_k) = u_k and the loop's damping acts continuously;
- ``effort``: u(t) = u_k held (zero-order hold, pure torque control). With the paper's gains this
  is unstable for dt above about 0.12 ms (docs/model.md, stiffness); the integrator detects the
  divergence and raises :class:`SimulationDiverged` instead of returning garbage.

Integrators:

- ``rosenbrock`` (default): the two-stage ROS2 W-method, linearly implicit in the servo's stiff
  part (the joint PD on the small link inertias, |lambda| about 16,000 1/s with the paper's gains),
  so its substeps are set by accuracy, not stability: at most ``ROSENBROCK_MAX_SUBSTEP`` each, three
  per 1 ms period, whatever the gains;
- ``rk4`` (classic; substeps chosen from the closed loop's fastest mode unless given: 13 per 1 ms
  with the paper's gains, and more as kd grows);
- ``stable_pd`` (semi-implicit: the PD torque at the end of each substep is solved together with
  the accelerations, then a symplectic Euler update; stiffly stable, first order).

rosenbrock and rk4 run compiled (:mod:`snake_sim.physics.fast`), their one production implementation;
the plain numpy periods they are tested against are the tests' oracle (``test/support/oracles.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from snake_sim.physics import fast, servo
from snake_sim.physics.methods import (
    COMMAND_MODES,
    INTEGRATORS,
    MAX_SUBSTEPS,
    RK4_STABILITY_LIMIT,
    ROSENBROCK_MAX_SUBSTEP,
    ROSENBROCK_STIFFNESS_LIMIT,
)
from snake_sim.physics.model import SnakeModel
from snake_sim.physics.servo import CommandAnchor, JointCommand, impedance_torque

Array = NDArray[np.float64]
CommandMode = Literal["impedance", "effort"]
IntegratorName = Literal["rosenbrock", "rk4", "stable_pd"]


class SimulationDiverged(RuntimeError):
    """The state left the physically meaningful range (or became non-finite)."""


def closed_loop_fastest_rate(model: SnakeModel, x: Array, kd: Array) -> float:
    """|lambda| of the fastest closed-loop mode: largest eigenvalue of M^-1 (D^T K_d D) at state x.

    The derivative gain acting on the joint-space inertia dominates the stiffness; kp adds only
    about kp/kd to it."""
    M, _ = model.mass_matrix_and_bias(x)
    n = model.n
    Kd = np.zeros_like(M)
    D = model.mats.D
    Kd[:n, :n] = D.T @ (kd[:, None] * D)
    return float(scipy.linalg.eigh(Kd, M, eigvals_only=True)[-1])


def health_problem(model: SnakeModel, x: Array, max_joint_rate: float) -> str | None:
    """Why x is not a state worth publishing, or None."""
    if not np.all(np.isfinite(x)):
        return "non-finite state"
    _, phid = model.joints(x)
    worst = float(np.max(np.abs(phid))) if phid.size else 0.0
    if worst > max_joint_rate:
        return f"joint rate {worst:.3g} rad/s exceeds {max_joint_rate:.3g} rad/s"
    return None


@dataclass
class StepResult:
    """One period's outcome: the state, the torque at its end, the joint work and the limits' activity."""
    x: Array  # state at t_k + dt
    effort: Array  # motor torque at the end of the period (left limit), N m
    work: float  # joint work over the period, J
    limited: bool = False  # the motors' limits cut the servo's demand at the end of the period
    at_stop: bool = False  # a joint is in its mechanical stop at the end of the period


class FixedStepIntegrator:
    """Advance the robot over one control period under a held joint command."""

    def __init__(
        self, model: SnakeModel, integrator: str = "rosenbrock", mode: str = "impedance", substeps: int | str = "auto",
        max_substep: float | None = None, safety: float = 0.5, max_joint_rate: float = 100.0,
        actuator_lag: float = 0.0,
    ) -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
        if mode not in COMMAND_MODES:
            raise ValueError(f"mode must be one of {', '.join(COMMAND_MODES)}, got {mode!r}")
        if substeps != "auto" and (isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1):
            raise ValueError(f"substeps must be 'auto' or an integer >= 1, got {substeps!r}")
        if not 0 < safety <= 1:
            raise ValueError(f"safety must be in (0, 1], got {safety}")
        if not (math.isfinite(actuator_lag) and actuator_lag >= 0):
            raise ValueError(f"actuator_lag must be >= 0 s, got {actuator_lag}")
        self.model = model
        self.integrator = integrator
        self.mode = mode
        self.substeps = substeps
        self.max_substep = max_substep
        self.safety = safety
        self.max_joint_rate = max_joint_rate
        self._D = model.mats.D
        self._Dt = model.mats.D.T
        # The joint modules' limits (the robot file's joint_limits; inf: none), on every torque, and the
        # motors' first-order lag (s; 0: none), which makes the motor torque a state across periods.
        p = model.params
        self.limits = servo.joint_limits(p.effort_limit, p.velocity_limit, p.angle_limit, p.stop_stiffness,
                                         p.stop_damping, model.n - 1)
        self.stops = math.isfinite(p.angle_limit)
        self.actuator_lag = float(actuator_lag)
        if integrator == "stable_pd" and (p.joints_limited or self.actuator_lag > 0):
            raise ValueError("stable_pd solves the servo law implicitly and cannot apply joint limits or an actuator "
                             "lag: use rosenbrock")
        if integrator == "rk4" and (self.stops or self.actuator_lag > 0):
            raise ValueError("rk4 is explicit and a joint's angle stop and an actuator lag are stiff: use rosenbrock, "
                             "whose implicit part takes them")
        self._compiled_period = None
        if integrator in ("rk4", "rosenbrock"):

            self._compiled_period = fast.rk4_period if integrator == "rk4" else fast.rosenbrock_period
            self._fast_constants = (*fast.constants(model), self.limits)
        self._cached_kd: Array | None = None
        self._cached_rate: float = 0.0
        self._cached_source: object = None

    def warm_up(self, x: Array, dt: float) -> None:
        """Load (or compile) the compiled period now, not in the first real-time period: loading numba's
        cache takes a few hundred ms, which real time would count as dropped periods."""
        joints = self.model.n - 1
        zeros = np.zeros(joints)
        try:
            self.step(x, dt, JointCommand(effort=zeros, position=zeros, velocity=zeros, kp=np.ones(joints),
                                          kd=np.ones(joints)))
        except SimulationDiverged:
            pass  # the first real period will say so, with its own command

    # --- substep choice ---------------------------------------------------------------------------
    def substep_count(self, x: Array, dt: float, kd: Array) -> int:
        """Substeps for one period of dt under gains kd; ValueError if that would exceed MAX_SUBSTEPS, or
        if given substeps leave the W-method beyond ROSENBROCK_STIFFNESS_LIMIT (wrong work, not a crash)."""
        if self.substeps != "auto":
            steps = int(self.substeps)
            if self.integrator == "rosenbrock" and self.mode == "impedance":
                stiffness = self._fastest_rate(x, kd) * dt / steps
                if stiffness > ROSENBROCK_STIFFNESS_LIMIT:
                    raise ValueError(f"with {steps} substeps these gains put the servo's |lambda| h at {stiffness:.3g} "
                                     f"(at most {ROSENBROCK_STIFFNESS_LIMIT:g} for a right energy): use substeps: 0 "
                                     "(automatic) or lower kd")
            return steps
        h_max = self.max_substep if self.max_substep is not None else self._auto_substep(x, kd)
        steps = max(1, math.ceil(dt / h_max - 1e-9))
        if steps > MAX_SUBSTEPS:
            raise ValueError(f"{self.integrator} would need {steps} substeps per {dt * 1e3:g} ms period with these "
                             f"gains (at most {MAX_SUBSTEPS}): lower kd")
        return steps

    def _fastest_rate(self, x: Array, kd: Array) -> float:
        """|lambda| of the servo's fastest mode under kd (cached per set of gains, at the state in hand)."""
        if kd is not self._cached_source and (self._cached_kd is None or not np.array_equal(kd, self._cached_kd)):
            self._cached_rate = closed_loop_fastest_rate(self.model, x, kd) if self.mode == "impedance" else 0.0
            self._cached_kd = np.array(kd, float)
        self._cached_source = kd  # the session passes the same gains array every period: no comparison then
        return self._cached_rate

    def _auto_substep(self, x: Array, kd: Array) -> float:
        if self.integrator == "stable_pd":
            return 1e-4  # accuracy, not stability, sets it: first order
        rate = self._fastest_rate(x, kd)
        if self.integrator == "rosenbrock":
            # L-stable for the servo's fast mode: accuracy sets the substep, and for stiff gains the
            # accuracy of the joint work (ROSENBROCK_STIFFNESS_LIMIT).
            return min(ROSENBROCK_MAX_SUBSTEP, ROSENBROCK_STIFFNESS_LIMIT / rate if rate > 0 else math.inf)
        # RK4: stability; safety covers configuration changes. The fluid and feedforward dynamics: never
        # coarser than 1 ms.
        return self.safety * RK4_STABILITY_LIMIT / (rate + 1.0 / 1e-3)

    def effort_mode_stability(self, x: Array, dt: float, kd: Array) -> float:
        """|lambda| dt for a torque held over dt; above 2 the sampled PD loop is unstable."""
        return closed_loop_fastest_rate(self.model, x, kd) * dt

    # --- one period -------------------------------------------------------------------------------
    def step(self, x: Array, dt: float, command: JointCommand, anchor: CommandAnchor | None = None,
             applied: Array | None = None) -> StepResult:
        """State at t + dt from x = x(t) under ``command``; raises SimulationDiverged.

        Without ``anchor`` the command answers x itself (lockstep). A command that answers an older
        state (real time: it arrives late) carries that state as its anchor, so that the servo's
        correction is relative to the state the torque u_k was computed from. ``applied`` is the motor
        torque at t (the previous result's effort; zero if None), which an actuator lag starts from."""
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        x = np.asarray(x, float)
        steps = self.substep_count(x, dt, command.kd)
        if anchor is None:
            tau0, (phi_k, phid_k) = 0.0, self.model.joints(x)
        else:
            tau0, phi_k, phid_k = float(anchor.age), np.asarray(anchor.phi, float), np.asarray(anchor.phid, float)
        a0 = np.zeros(self.model.n - 1) if applied is None else np.asarray(applied, float)
        try:
            out, fastest = self._period(x, dt, steps, command, phi_k, phid_k, tau0, a0)
        except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError) as exc:
            # A state blown up inside the period (an extreme command): a failure of the run, not of the process.
            raise SimulationDiverged(f"simulation diverged (numerical failure inside the period: {exc})") from None
        # The compiled periods report their fastest joint rate; the full check only when that is in doubt.
        problem = None if fastest <= self.max_joint_rate else health_problem(self.model, out.x, self.max_joint_rate)
        if problem is not None:
            hint = ""
            if self.mode == "effort":
                ratio = self.effort_mode_stability(x, dt, command.kd) if np.all(np.isfinite(x)) else math.nan
                hint = (f"; effort mode holds the torque over {dt * 1e3:.3g} ms, |lambda| dt = {ratio:.3g} "
                        f"(stable only below 2): use impedance mode or a shorter period")
            raise SimulationDiverged(f"simulation diverged ({problem}){hint}")
        return out

    def _period(self, x: Array, dt: float, steps: int, command: JointCommand, phi_k: Array, phid_k: Array,
                tau0: float, applied: Array) -> tuple[StepResult, float]:
        """(one period's result, the fastest joint rate met in it): the compiled W-method or RK4, or the
        semi-implicit stable_pd."""
        if self._compiled_period is None:
            return self._stable_pd(x, dt / steps, steps, command, phi_k, phid_k, tau0), math.inf
        xn, u_end, work, fastest, limited, at_stop = self._compiled_period(
            x, dt, steps, np.asarray(command.effort, float), np.asarray(command.position, float),
            np.asarray(command.velocity, float), np.asarray(command.kp, float),
            np.asarray(command.kd, float), self.mode == "impedance", tau0, phi_k, phid_k, applied,
            self.actuator_lag, *self._fast_constants)
        return StepResult(x=xn, effort=u_end, work=float(work), limited=limited, at_stop=at_stop), fastest

    def _stable_pd(self, x: Array, h: float, steps: int, cmd: JointCommand, phi_k: Array, phid_k: Array,
                   tau0: float = 0.0) -> StepResult:
        """Semi-implicit Euler with the PD torque taken at the end of the substep:
        u = u_free - (kp h^2 + kd h) D thdd, solved with M z = bias + [D^T u; 0]."""
        model, n, D, Dt, lay = self.model, self.model.n, self._D, self._Dt, self.model.layout
        impedance = self.mode == "impedance"
        implicit = Dt @ ((cmd.kp * h * h + cmd.kd * h)[:, None] * D) if impedance else None
        work = 0.0
        u = cmd.effort
        x = x.copy()
        for i in range(steps):
            tau_end = tau0 + (i + 1) * h
            phi, phid = model.joints(x)
            M, bias = model.mass_matrix_and_bias(x)
            if implicit is not None:  # impedance
                # The servo law at the end of the substep, with phi predicted by phi + h phid.
                u_free = impedance_torque(cmd.effort, cmd.position, cmd.velocity, cmd.kp, cmd.kd, tau_end,
                                          phi + h * phid, phid, phi_k, phid_k)
                M[:n, :n] += implicit
            else:
                u_free = cmd.effort
            bias[:n] += Dt @ u_free
            z = np.linalg.solve(M, bias)
            thdd = z[:n]
            u = u_free - (cmd.kp * h * h + cmd.kd * h) * (D @ thdd) if impedance else u_free
            x[lay.rates] += h * z
            x[lay.coordinates] += h * x[lay.rates]
            work += h * float(u @ model.joints(x)[1])
            if not np.all(np.isfinite(x)):
                break
        return StepResult(x=x, effort=np.asarray(u, float), work=work)
