"""Continuous-time closed-loop swim: model + gait + PD in one ODE, integrated by a scipy stiff solver.

The PD torque is evaluated inside the right-hand side, the joint work and the forward distance are
integrated as two extra states, and the run stops when the CM has moved ``distance`` from its start
(or at the time cap).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from snake_control.controller import GaitController
from snake_control.gait import Gait
from snake_control.pd import JointPD
from snake_energy.metrics import SwimMetrics, swim_metrics
from snake_sim import defaults
from snake_sim.physics.model import SnakeModel, closed_form_accelerations
from snake_sim.robot.geometry import first_crossing, max_joint_angle
from snake_sim.robot.params import RobotParams, load_preset

Array = NDArray[np.float64]
Dynamics = Literal["newton_euler", "closed_form"]


class SwimError(RuntimeError):
    """The integration failed (solver error or a non-finite state)."""


@dataclass(frozen=True)
class SwimOptions:
    """The continuous-time swim's solver and stop settings."""
    distance: float = defaults.DISTANCE  # m; stop when |p - p(0)| reaches it
    t_max: float = 400.0  # s; time cap
    method: str = "Radau"
    rtol: float = 1e-4  # the paper's tolerances
    atol: float = 1e-4
    steady_cycles: int = 2
    initial_rates: str = "gait"
    dynamics: Dynamics = "newton_euler"
    dense_output: bool = False
    # Stop integrating once the gait cycle repeats (the periodic steady state) and finish the swim in
    # closed form (snake_energy.experiments.periodic; the compiled path only). Settled: consecutive cycle starts
    # agree to settle_tolerance in the integrator's error norm (atol + rtol |z|).
    extrapolate: bool = False
    settle_tolerance: float = 0.3

    def __post_init__(self) -> None:
        if not (self.distance > 0 and math.isfinite(self.distance)):
            raise ValueError(f"distance must be a positive number, got {self.distance}")
        if not (self.t_max > 0 and math.isfinite(self.t_max)):
            raise ValueError(f"t_max must be a positive number, got {self.t_max}")
        if not (self.rtol > 0 and self.atol > 0):
            raise ValueError("rtol and atol must be > 0")
        if self.steady_cycles < 1:
            raise ValueError(f"steady_cycles must be >= 1, got {self.steady_cycles}")
        if not (self.settle_tolerance > 0 and math.isfinite(self.settle_tolerance)):
            raise ValueError(f"settle_tolerance must be a positive number, got {self.settle_tolerance}")
        if self.dynamics not in ("newton_euler", "closed_form"):
            raise ValueError(f"dynamics must be 'newton_euler' or 'closed_form', got {self.dynamics!r}")


class Trajectory(Protocol):
    """What :class:`TrajectoryValidity` reads: the model, the times and the states (rows)."""

    @property
    def model(self) -> SnakeModel:
        """The robot's model."""

    @property
    def t(self) -> Array:
        """The stored times, s."""

    @property
    def x(self) -> Array:
        """The stored states, one row per time."""


class TrajectoryValidity:
    """Physical validity of a stored trajectory (a :class:`Trajectory`)."""

    @property
    def max_joint_angle(self: Trajectory) -> float:
        """max |phi_i| over the trajectory's states, rad (compare with the robot's joint limit)."""
        return max_joint_angle(self.model, self.x)

    @property
    def first_link_crossing(self: Trajectory) -> float | None:
        """Time of the first stored state in which two links cross (the body folded onto itself), or None."""
        k = first_crossing(self.model, self.x)
        return None if k is None else float(self.t[k])


@dataclass
class SwimResult(TrajectoryValidity):
    """A swim: its metrics and its trajectory at the solver's steps (``t``, ``y``)."""

    metrics: SwimMetrics
    t: Array  # solver steps
    y: Array  # (2n+6, len(t)): state, energy, forward distance
    sol: object | None  # scipy dense output when asked for
    nfev: int
    model: SnakeModel
    controller: GaitController

    @property
    def x(self) -> Array:
        """States (len(t), 2n+4), eq. (18); ``self.model.layout`` names their parts."""
        return self.y[: self.model.layout.size].T

    @property
    def x_final(self) -> Array:
        """The last state of the swim."""
        return self.y[: self.model.layout.size, -1]

    @property
    def position(self) -> Array:
        """CM positions (len(t), 2), m."""
        return self.x[:, self.model.layout.position]

    @property
    def joint_angles(self) -> Array:
        """phi (len(t), n-1), rad."""
        return self.x[:, self.model.layout.theta] @ self.model.mats.D.T

    @property
    def heading(self) -> Array:
        """Mean link angle theta_bar (len(t),), rad, eq. (1)."""
        return self.x[:, self.model.layout.theta].mean(axis=1)

    @property
    def energy(self) -> Array:
        """Joint work from t = 0 (len(t),), J, eq. (22) integrated."""
        return self.y[self.model.layout.energy]


def require_unlimited_joints(model: SnakeModel) -> None:
    """The continuous engines (this one and snake_energy.experiments.fast_swim) model no joint limits: a robot with
    any runs in the fixed-step simulator, which applies them."""
    if model.params.joints_limited:
        raise ValueError("this robot's joints have limits (joint_limits in its file), which the continuous engines "
                         "do not model: swim it with the simulator node (swim), or drop joint_limits")


def closed_loop_rhs(model: SnakeModel, controller: GaitController, dynamics: Dynamics = "newton_euler"):
    """f(t, y) for y = [x (2n+4), E, s]: eq. (18) under eq. (20), dE/dt = u . phid (eq. 22), ds/dt = v_t (eq. 3)."""
    lay = model.layout
    D = model.mats.D

    def rhs(t: float, y: Array) -> Array:
        x = y[: lay.size]
        theta, _, thd, pd = lay.split(x)
        phid = D @ thd
        u = controller.torque(t, D @ theta, phid)
        if dynamics == "newton_euler":
            thdd, pdd = model.accelerations(x, u)
        else:
            thdd, pdd = closed_form_accelerations(model, x, u)
        heading = theta.mean()
        out = np.empty(lay.size + 2)
        out[lay.coordinates] = x[lay.rates]
        out[lay.theta_dot] = thdd
        out[lay.velocity] = pdd
        out[lay.energy] = u @ phid  # eq. (22)
        out[lay.distance] = pd[0] * math.cos(heading) + pd[1] * math.sin(heading)  # eq. (3)
        return out

    return rhs


def closed_loop_jacobian(rhs, state_size: int):
    """Forward-difference Jacobian of ``rhs`` for Radau/BDF. The trailing integrator states (energy,
    distance) feed nothing back, so their columns are zero and are not differenced (scipy's own
    num_jac keeps growing its step on such columns until it overflows)."""
    eps = np.sqrt(np.finfo(float).eps)

    def jac(t: float, y: Array) -> Array:
        f0 = rhs(t, y)
        J = np.zeros((y.size, y.size))
        for j in range(state_size):
            h = eps * max(1.0, abs(y[j]))
            yj = y.copy()
            yj[j] += h
            J[:, j] = (rhs(t, yj) - f0) / h
        return J

    return jac


def initial_state(model: SnakeModel, controller: GaitController, rates: str = "gait") -> Array:
    """theta from phi(0) = phi*(0) with heading 0; thd from phid(0) = phid*(0) with zero mean rate; p = pd = 0."""
    phi0, phid0 = controller.initial_joint_state(rates)
    return model.state_from_joints(phi0, phid0)


def swim(model: SnakeModel, controller: GaitController, options: SwimOptions | None = None) -> SwimResult:
    """Swim until |p - p(0)| = distance or t_max, and compute the metrics."""
    require_unlimited_joints(model)
    opt = options or SwimOptions()
    n, lay = model.n, model.layout
    if controller.gait.n != n:
        raise ValueError(f"gait is for n = {controller.gait.n} but the robot has n = {n}")
    if opt.extrapolate:
        raise ValueError("the reference swim integrates every cycle; periodic extrapolation is fast_swim's")
    x0 = initial_state(model, controller, opt.initial_rates)
    y0 = np.concatenate([x0, [0.0, 0.0]])
    p0 = x0[lay.position].copy()

    def moved(y: Array) -> float:
        return math.hypot(*(y[lay.position] - p0))

    def reached(t: float, y: Array) -> float:
        return moved(y) - opt.distance

    reached.terminal = True  # type: ignore[attr-defined]
    reached.direction = 1.0  # type: ignore[attr-defined]

    rhs = closed_loop_rhs(model, controller, opt.dynamics)
    jac = closed_loop_jacobian(rhs, lay.size) if opt.method in ("Radau", "BDF") else None
    sol = solve_ivp(rhs, (0.0, opt.t_max), y0, method=opt.method, rtol=opt.rtol, atol=opt.atol, events=reached,
                    dense_output=True, jac=jac)
    if sol.status < 0:
        raise SwimError(f"integration failed at t = {sol.t[-1]:.4g} s: {sol.message}")
    if not np.all(np.isfinite(sol.y[:, -1])):
        raise SwimError("the state became non-finite")
    hit = sol.status == 1 and len(sol.t_events[0]) > 0
    t_end = float(sol.t_events[0][0]) if hit else float(sol.t[-1])
    y_end = sol.y_events[0][0] if hit else sol.y[:, -1]
    dense = sol.sol

    def energy_at(t: float) -> float:
        return float(y_end[lay.energy]) if t >= t_end else float(dense(t)[lay.energy])

    def forward_at(t: float) -> float:
        return float(y_end[lay.distance]) if t >= t_end else float(dense(t)[lay.distance])

    metrics = swim_metrics(
        energy_at=energy_at, forward_distance_at=forward_at, end_time=t_end, reached=hit,
        distance=moved(y_end), period=controller.gait.period, total_mass=model.params.total_mass,
        heading_change=model.heading(y_end[: lay.size]) - model.heading(x0),
        steady_cycles=opt.steady_cycles,
    )
    t_out, y_out = sol.t, sol.y
    if hit:
        t_out = np.append(sol.t, t_end)
        y_out = np.column_stack([sol.y, y_end])
    return SwimResult(metrics=metrics, t=t_out, y=y_out, sol=dense if opt.dense_output else None,
                      nfev=int(sol.nfev), model=model, controller=controller)


def simulate_swim(
    n: int | None = None, gait: str = defaults.GAIT, alpha: float = defaults.ALPHA_DEG,
    omega: float = defaults.OMEGA_DEG_S, delta: float = defaults.DELTA_DEG, gamma: float = defaults.GAMMA_DEG,
    distance: float = defaults.DISTANCE, preset: str = defaults.PRESET,
    current: tuple[float, float] | None = None, kp: float = defaults.KP, kd: float = defaults.KD,
    feedforward: str = defaults.FEEDFORWARD, options: SwimOptions | None = None,
    robot: RobotParams | str | Path | None = None,
) -> SwimResult:
    """One swim in the paper's units: a robot (``robot``: a RobotParams, a path to a robot YAML file or
    a preset name; default ``preset``; its own n and current unless given: n links, a current in m/s),
    the eq. (19) gait
    with alpha, delta, gamma in degrees and omega in degrees per second, the eq. (20) gains; swims
    until the CM has moved ``distance`` m (or ``options.t_max``). Returns the metrics (v_bar, P_avg,
    energy, COT, time to distance) and the trajectory as arrays (``x``, ``position``, ``joint_angles``,
    ``heading``, ``energy`` at the times ``t``). ``options`` sets the solver (its distance is replaced)."""
    if current is not None and len(current) != 2:
        raise ValueError(f"current must be (V_x, V_y) in m/s, got {current!r}")
    pair = None if current is None else (current[0], current[1])
    if isinstance(robot, RobotParams):
        params = robot.with_links(n) if n is not None else robot
        model = SnakeModel(params.with_current(*pair) if pair is not None else params)
    else:
        model = SnakeModel(load_preset(str(robot if robot is not None else preset), n=n, current=pair))
    controller = GaitController(Gait.from_degrees(model.n, alpha, omega, delta, gamma, shape=gait),
                                JointPD.create(model.n - 1, kp, kd, feedforward))
    return swim(model, controller, replace(options or SwimOptions(), distance=distance))
