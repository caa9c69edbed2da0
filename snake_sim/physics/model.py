"""Kinematics, fluid forces and dynamics of the planar underwater snake robot (paper eqs. 1-18).

State x = [theta (n), p_CM (2), thetadot (n), pdot_CM (2)]  (eq. 18), length 2n + 4.
Conventions (docs/model.md): phi = D theta, so phi_i = theta_i - theta_{i+1}; link n is the head;
X = -l K^T cos(theta) + e p_x.

The accelerations are implemented twice and tested against each other:
- :func:`closed_form_accelerations`: eqs. (10)-(17) as printed, written straightforwardly
  (the reference path);
- :meth:`SnakeModel.accelerations`: the direct Newton-Euler solve, arranged as one symmetric
  (n+2)x(n+2) mass-matrix system with the constant matrices built once per robot (the engine).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from snake_sim.robot.params import RobotParams
from snake_sim.robot.state import StateLayout

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ConstantMatrices:
    """The constant matrices of eqs. 1-18 for n links."""
    A: Array  # (n-1, n): row i has 1, 1 in columns i, i+1
    D: Array  # (n-1, n): row i has 1, -1 in columns i, i+1
    e: Array  # (n,)
    K: Array  # A^T (D D^T)^-1 D
    V: Array  # A^T (D D^T)^-1 A
    heading_from_joints: Array  # [D; e^T/n]^-1: (phi, theta_bar) -> theta


def constant_matrices(n: int) -> ConstantMatrices:
    """A, D, e, E, K and V for n links."""
    A = np.zeros((n - 1, n))
    D = np.zeros((n - 1, n))
    idx = np.arange(n - 1)
    A[idx, idx] = A[idx, idx + 1] = 1.0
    D[idx, idx] = 1.0
    D[idx, idx + 1] = -1.0
    DDt_inv = np.linalg.inv(D @ D.T)
    K = A.T @ DDt_inv @ D
    V = A.T @ DDt_inv @ A
    T = np.vstack([D, np.full((1, n), 1.0 / n)])
    return ConstantMatrices(A=A, D=D, e=np.ones(n), K=K, V=V, heading_from_joints=np.linalg.inv(T))


class SnakeModel:
    """One robot: its parameters and every configuration-independent matrix, built once."""

    def __init__(self, params: RobotParams) -> None:
        self.params = params
        self.n = params.n
        self.layout = StateLayout(params.n)
        self.mats = constant_matrices(params.n)
        p = params
        self._Kt = np.ascontiguousarray(self.mats.K.T)
        self._K = self.mats.K
        self._V = self.mats.V
        self._D = self.mats.D
        self._Dt = np.ascontiguousarray(self.mats.D.T)
        self._ml2 = p.m * p.l**2
        self._nm = p.n * p.m
        self._Jl = (p.J + p.lambda1) * np.eye(p.n)
        self._current = np.array(p.current, dtype=float)
        self._has_current = bool(np.any(self._current != 0.0))
        self._M = np.empty((p.n + 2, p.n + 2))
        self._h = np.empty(p.n + 2)

    # --- kinematics -----------------------------------------------------------------------------
    def split(self, x: Array) -> tuple[Array, Array, Array, Array]:
        """(theta, p_CM, thetadot, pdot_CM), eq. (18)."""
        return self.layout.split(x)

    def joints(self, x: Array) -> tuple[Array, Array]:
        """Joint angles and rates (phi, phid) = (D theta, D thetadot)."""
        return self._D @ x[self.layout.theta], self._D @ x[self.layout.theta_dot]

    def joint_angles(self, theta: Array) -> Array:
        """phi = D theta."""
        return self._D @ theta

    def link_positions(self, x: Array) -> tuple[Array, Array]:
        """Link CM positions X, Y (from eq. 2 inverted: X = -l K^T cos theta + e p_x)."""
        theta, p, _, _ = self.split(x)
        l = self.params.l  # noqa: E741
        return -l * (self._Kt @ np.cos(theta)) + p[0], -l * (self._Kt @ np.sin(theta)) + p[1]

    def link_velocities(self, x: Array) -> tuple[Array, Array]:
        """The links' CM velocities (Xd, Yd) of state x."""
        theta, _, thd, pd = self.split(x)
        l = self.params.l  # noqa: E741
        return l * (self._Kt @ (np.sin(theta) * thd)) + pd[0], -l * (self._Kt @ (np.cos(theta) * thd)) + pd[1]

    def joint_positions(self, x: Array) -> tuple[Array, Array]:
        """The n+1 link ends from tail (link 1's free end) to head, for drawing."""
        X, Y = self.link_positions(x)
        theta = x[self.layout.theta]
        l = self.params.l  # noqa: E741
        xs = np.concatenate([[X[0] - l * np.cos(theta[0])], X + l * np.cos(theta)])
        ys = np.concatenate([[Y[0] - l * np.sin(theta[0])], Y + l * np.sin(theta)])
        return xs, ys

    # --- fluid forces (eqs. 5-9), except the added-mass term proportional to accelerations -------
    def fluid_forces_without_added_mass_inertia(self, x: Array) -> tuple[Array, Array]:
        """Linear drag (6) + quadratic drag (7) + the current part of the added-mass force (5)."""
        theta, _, thd, _ = self.split(x)
        s, c = np.sin(theta), np.cos(theta)
        Xd, Yd = self.link_velocities(x)
        fx, fy = drag_forces(self.params, s, c, Xd - self._current[0], Yd - self._current[1])
        if self._has_current:
            w = self.params.mu_n * (c * self._current[0] + s * self._current[1]) * thd
            fx += s * w
            fy -= c * w
        return fx, fy

    # --- dynamics: direct Newton-Euler (engine) -------------------------------------------------
    def mass_matrix_and_bias(self, x: Array) -> tuple[Array, Array]:
        """M, h with M [thdd; pdd] = h + [D^T u; 0; 0]. M is symmetric positive definite.

        Joint rows: (J + lambda1) thdd + l S K (m Xdd - f_x) - l C K (m Ydd - f_y)
                    = D^T u - lambda2 thd - lambda3 thd|thd|;   CM rows: n m pdd = e^T f.
        With K e = 0 and K K^T = V, and the added-mass force f_A = -mu_n a_n (-sin, cos) where
        a_n is the normal acceleration of each link CM.
        """
        p = self.params
        n, l, mu = self.n, p.l, p.mu_n  # noqa: E741
        theta, _, thd, _ = self.split(x)
        s, c = np.sin(theta), np.cos(theta)
        Kt = self._Kt
        # N = S K^T S + C K^T C maps thdd to minus the normal link acceleration / l.
        N = s[:, None] * Kt * s[None, :] + c[:, None] * Kt * c[None, :]
        Nt = N.T
        thd2 = thd * thd
        a_n0 = l * (c * (Kt @ (s * thd2)) - s * (Kt @ (c * thd2)))
        fox, foy = self.fluid_forces_without_added_mass_inertia(x)
        V = self._V
        SVS_CVC = s[:, None] * V * s[None, :] + c[:, None] * V * c[None, :]
        SVC_CVS = s[:, None] * V * c[None, :] - c[:, None] * V * s[None, :]
        Nts, Ntc = Nt @ s, Nt @ c
        M, h = self._M, self._h
        M[:n, :n] = self._Jl + self._ml2 * SVS_CVC + (l * l * mu) * (Nt @ N)
        M[:n, n] = M[n, :n] = l * mu * Nts
        M[:n, n + 1] = M[n + 1, :n] = -l * mu * Ntc
        M[n, n] = self._nm + mu * (s @ s)
        M[n + 1, n + 1] = self._nm + mu * (c @ c)
        M[n, n + 1] = M[n + 1, n] = -mu * (s @ c)
        h[:n] = (
            -p.lambda2 * thd
            - p.lambda3 * thd * np.abs(thd)
            - self._ml2 * (SVC_CVS @ thd2)
            + (l * mu) * (Nt @ a_n0)
            + l * (s * (self._K @ fox) - c * (self._K @ foy))
        )
        h[n] = fox.sum() + mu * (s @ a_n0)
        h[n + 1] = foy.sum() - mu * (c @ a_n0)
        return M.copy(), h.copy()

    def accelerations(self, x: Array, u: Array) -> tuple[Array, Array]:
        """(thdd, pdd) for state x and joint torques u (eq. 18), by the Newton-Euler solve."""
        M, h = self.mass_matrix_and_bias(x)
        h[: self.n] += self._Dt @ u
        z = np.linalg.solve(M, h)
        return np.asarray(z[: self.n], float), np.asarray(z[self.n :], float)

    def state_derivative(self, x: Array, u: Array) -> Array:
        """F(x, u) of eq. (18): [thd; pd; thdd; pdd]."""
        lay = self.layout
        thdd, pdd = self.accelerations(x, u)
        dx = np.empty(lay.size)
        dx[lay.coordinates] = x[lay.rates]
        dx[lay.theta_dot] = thdd
        dx[lay.velocity] = pdd
        return dx

    # --- derived quantities ----------------------------------------------------------------------
    def heading(self, x: Array) -> float:
        """theta_bar, eq. (1)."""
        return float(np.mean(x[self.layout.theta]))

    def forward_velocity(self, x: Array) -> float:
        """v_bar_t = pdx cos(theta_bar) + pdy sin(theta_bar), eq. (3)."""
        tb = self.heading(x)
        pd = x[self.layout.velocity]
        return float(pd[0] * np.cos(tb) + pd[1] * np.sin(tb))

    def state_from_joints(
        self, phi: Array, phid: Array, heading: float = 0.0, heading_rate: float = 0.0,
        p: tuple[float, float] = (0.0, 0.0), pd: tuple[float, float] = (0.0, 0.0),
    ) -> Array:
        """Full state from joint angles/rates and the mean link angle/rate (heading)."""
        T_inv = self.mats.heading_from_joints
        theta = T_inv @ np.append(np.asarray(phi, float), heading)
        thd = T_inv @ np.append(np.asarray(phid, float), heading_rate)
        return self.layout.assemble(theta, np.asarray(p, float), thd, np.asarray(pd, float))

    def kinetic_energy(self, x: Array) -> float:
        """Rigid-body kinetic energy of the links (no added mass): sum m v^2 / 2 + J thd^2 / 2."""
        Xd, Yd = self.link_velocities(x)
        thd = x[self.layout.theta_dot]
        p = self.params
        return float(0.5 * p.m * (Xd @ Xd + Yd @ Yd) + 0.5 * p.J * float(thd @ thd))


def drag_forces(params: RobotParams, s: Array, c: Array, dx: Array, dy: Array) -> tuple[Array, Array]:
    """Linear (eq. 6) plus quadratic (eq. 7) drag on each link, from velocities relative to the current."""
    ct, cn = params.c_t, params.c_n
    vt = c * dx + s * dy  # eq. (8): tangential
    vn = -s * dx + c * dy  # eq. (8): normal
    # Eq. (6) is the same rotation: -(c_t vt t_hat + c_n vn n_hat).
    qt = ct * (vt + vt * np.abs(vt))
    qn = cn * (vn + vn * np.abs(vn))
    return -(c * qt - s * qn), -(s * qt + c * qn)


def fluid_torques(params: RobotParams, thd: Array, thdd: Array) -> Array:
    """tau = -Lambda1 thdd - Lambda2 thd - Lambda3 thd|thd|, eq. (9)."""
    return -params.lambda1 * thdd - params.lambda2 * thd - params.lambda3 * thd * np.abs(thd)


def closed_form_accelerations(model: SnakeModel, x: Array, u: Array) -> tuple[Array, Array]:
    """(thdd, pdd) from eqs. (10)-(17) exactly as printed (with the notation fixes of docs/model.md).

    Deliberately straightforward: every matrix is built with dense diag() products per call, as a
    reference for the Newton-Euler engine and for benchmarks.
    """
    p = model.params
    n, l, m, mu = p.n, p.l, p.m, p.mu_n  # noqa: E741
    A_, K, V, D = model.mats.A, model.mats.K, model.mats.V, model.mats.D
    del A_
    e = np.ones((n, 1))
    I = np.eye(n)  # noqa: E741
    theta, _, thd, _ = model.split(x)
    S, C = np.diag(np.sin(theta)), np.diag(np.cos(theta))
    Vx_a, Vy_a = p.current[0] * I, p.current[1] * I
    thd2 = thd**2
    _, _, _, pd = model.split(x)
    Xd = l * K.T @ S @ thd + pd[0]
    Yd = -l * K.T @ C @ thd + pd[1]
    dX, dY = Xd - p.current[0], Yd - p.current[1]
    # Linear drag, eq. (6).
    fI = -np.block([[p.c_t * C @ C + p.c_n * S @ S, (p.c_t - p.c_n) * S @ C],
                    [(p.c_t - p.c_n) * S @ C, p.c_t * S @ S + p.c_n * C @ C]]) @ np.concatenate([dX, dY])
    # Quadratic drag, eqs. (7)-(8).
    Vr = np.block([[C, S], [-S, C]]) @ np.concatenate([dX, dY])
    fII = -np.block([[p.c_t * C, -p.c_n * S], [p.c_t * S, p.c_n * C]]) @ (Vr * np.abs(Vr))
    fD = fI + fII
    fDx, fDy = fD[:n], fD[n:]
    # Eq. (11).
    eT = e.T
    Mp = np.linalg.inv(np.array([
        [n * m + (eT @ (mu * S @ S) @ e).item(), -(eT @ (mu * S @ C) @ e).item()],
        [-(eT @ (mu * S @ C) @ e).item(), n * m + (eT @ (mu * C @ C) @ e).item()],
    ]))
    m11, m12, m21, m22 = Mp[0, 0], Mp[0, 1], Mp[1, 0], Mp[1, 1]
    # Eqs. (13)-(17).
    A1 = S @ K @ S @ S + C @ K @ S @ C
    A2 = S @ K @ S @ C + C @ K @ C @ C
    eeT = e @ eT
    K1 = A1 + mu * A1 @ eeT @ (m12 * S @ C - m11 * S @ S) - mu * A2 @ eeT @ (m22 * S @ C - m21 * S @ S)
    K2 = A2 - mu * A1 @ eeT @ (m11 * S @ C - m12 * C @ C) + mu * A2 @ eeT @ (m21 * S @ C - m22 * C @ C)
    J = p.J * I
    M_theta = (J + m * l**2 * S @ V @ S + m * l**2 * C @ V @ C + p.lambda1 * I
               + l**2 * mu * K1 @ K.T @ S + l**2 * mu * K2 @ K.T @ C)
    W_theta = m * l**2 * S @ V @ C - m * l**2 * C @ V @ S + l**2 * mu * K1 @ K.T @ C - l**2 * mu * K2 @ K.T @ S
    V_theta = p.lambda2 * I - l * mu * K2 @ Vx_a - l * mu * K1 @ Vy_a
    K_Dx = l * mu * m11 * A1 @ eeT - l * mu * m21 * A2 @ eeT - l * S @ K
    K_Dy = l * mu * m12 * A1 @ eeT - l * mu * m22 * A2 @ eeT + l * C @ K
    # Eq. (12) solved for thdd.
    rhs = D.T @ u - W_theta @ thd2 - V_theta @ thd - p.lambda3 * np.abs(thd) * thd - K_Dx @ fDx - K_Dy @ fDy
    thdd = np.linalg.solve(M_theta, rhs)
    # Eq. (10).
    G1 = np.block([[eT @ (mu * S @ S), -eT @ (mu * S @ C)], [-eT @ (mu * S @ C), eT @ (mu * C @ C)]])
    G2 = np.block([[-eT @ (mu * S @ C), -eT @ (mu * S @ S)], [eT @ (mu * C @ C), eT @ (mu * S @ C)]])
    acc = np.concatenate([l * K.T @ (C @ thd2 + S @ thdd), l * K.T @ (S @ thd2 - C @ thdd)])
    pdd = (-Mp @ G1 @ acc - Mp @ G2 @ np.concatenate([Vx_a @ thd, Vy_a @ thd])
           + Mp @ np.array([fDx.sum(), fDy.sum()]))
    return thdd, pdd


def fluid_forces(model: SnakeModel, x: Array, thdd: Array, pdd: Array) -> tuple[Array, Array, Array]:
    """Total fluid force f_x, f_y (eq. 4: added mass + linear + quadratic drag) and torque tau (eq. 9)
    on each link, given the accelerations (the added-mass terms need them)."""
    p = model.params
    l, mu = p.l, p.mu_n  # noqa: E741
    Kt = model.mats.K.T
    theta, _, thd, _ = model.split(x)
    s, c = np.sin(theta), np.cos(theta)
    Xdd = l * Kt @ (c * thd**2 + s * thdd) + pdd[0]
    Ydd = l * Kt @ (s * thd**2 - c * thdd) + pdd[1]
    a_n = -s * Xdd + c * Ydd  # normal acceleration of each link CM
    fox, foy = model.fluid_forces_without_added_mass_inertia(x)
    return fox + mu * s * a_n, foy - mu * c * a_n, fluid_torques(p, thd, thdd)


def fluid_power(model: SnakeModel, x: Array, thdd: Array, pdd: Array) -> float:
    """Power of all fluid forces and torques on the links (negative: the fluid takes energy)."""
    fx, fy, tau = fluid_forces(model, x, thdd, pdd)
    Xd, Yd = model.link_velocities(x)
    return float(fx @ Xd + fy @ Yd + tau @ x[model.layout.theta_dot])


def newton_euler_link_balance(model: SnakeModel, x: Array, u: Array, thdd: Array, pdd: Array) -> Array:
    """Residual of the per-link Newton-Euler balances with the constraint forces solved explicitly.

    For tests: m Xdd = D^T h_x + f_x, m Ydd = D^T h_y + f_y,
    J thdd = D^T u - l S A^T h_x + l C A^T h_y + tau. Returns the stacked residual (3n,).
    """
    p = model.params
    l, m = p.l, p.m  # noqa: E741
    A, D, Kt = model.mats.A, model.mats.D, model.mats.K.T
    theta, _, thd, _ = model.split(x)
    s, c = np.sin(theta), np.cos(theta)
    Xdd = l * Kt @ (c * thd**2 + s * thdd) + pdd[0]
    Ydd = l * Kt @ (s * thd**2 - c * thdd) + pdd[1]
    fx, fy, tau = fluid_forces(model, x, thdd, pdd)
    DDt_inv = np.linalg.inv(D @ D.T)
    hx = DDt_inv @ D @ (m * Xdd - fx)
    hy = DDt_inv @ D @ (m * Ydd - fy)
    r1 = m * Xdd - D.T @ hx - fx
    r2 = m * Ydd - D.T @ hy - fy
    r3 = p.J * thdd - (D.T @ u - l * s * (A.T @ hx) + l * c * (A.T @ hy) + tau)
    return np.concatenate([r1, r2, r3])
