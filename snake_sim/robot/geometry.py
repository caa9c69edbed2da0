"""Physical validity of a configuration: links that pass through each other, joint angles past a limit.

The model itself lets two links occupy the same water (it has no contact forces), so a gait with a
large amplitude can fold the body onto itself and still 'swim'. These checks say when that happened.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from snake_sim.physics.model import SnakeModel

Array = NDArray[np.float64]


def _cross(ax: Array, ay: Array, bx: Array, by: Array) -> Array:
    return ax * by - ay * bx


def link_ends(model: SnakeModel, states: Array) -> tuple[Array, Array]:
    """The n + 1 link ends, tail to head, of each state (rows): x and y, each (m, n + 1).
    Row-wise form of :meth:`SnakeModel.joint_positions`."""
    states = np.atleast_2d(states)
    lay, l = model.layout, model.params.l  # noqa: E741
    theta, p = states[:, lay.theta], states[:, lay.position]
    c, s = np.cos(theta), np.sin(theta)
    Kt = model.mats.K.T
    X = -l * (c @ Kt.T) + p[:, :1]  # link CMs (eq. 2 inverted), as SnakeModel.link_positions
    Y = -l * (s @ Kt.T) + p[:, 1:2]
    return (np.concatenate([X[:, :1] - l * c[:, :1], X + l * c], axis=1),
            np.concatenate([Y[:, :1] - l * s[:, :1], Y + l * s], axis=1))


def _crossings(model: SnakeModel, states: Array) -> tuple[NDArray[np.bool_], NDArray[np.intp], NDArray[np.intp]]:
    """(crossing mask (m, pairs), i, j) for the link pairs i < j - 1 of each state."""
    xs, ys = link_ends(model, states)
    i, j = np.triu_indices(model.n, k=2)
    ax, ay, bx, by = xs[:, i], ys[:, i], xs[:, i + 1], ys[:, i + 1]
    cx, cy, dx, dy = xs[:, j], ys[:, j], xs[:, j + 1], ys[:, j + 1]
    # Segments AB and CD cross when C, D lie on opposite sides of AB and A, B on opposite sides of CD.
    d1 = _cross(bx - ax, by - ay, cx - ax, cy - ay)
    d2 = _cross(bx - ax, by - ay, dx - ax, dy - ay)
    d3 = _cross(dx - cx, dy - cy, ax - cx, ay - cy)
    d4 = _cross(dx - cx, dy - cy, bx - cx, by - cy)
    return (d1 * d2 < 0) & (d3 * d4 < 0), i, j


def crossing_links(model: SnakeModel, x: Array) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j - 1, of links whose centre lines cross in state x (links are numbered from 0
    at the tail; neighbours share a joint and are never counted)."""
    crossing, i, j = _crossings(model, x)
    return [(int(a), int(b)) for a, b in zip(i[crossing[0]], j[crossing[0]], strict=True)]


def first_crossing(model: SnakeModel, states: Array, batch: int = 4096) -> int | None:
    """Index of the first state (rows of ``states``) in which two links cross, or None."""
    states = np.atleast_2d(states)
    for start in range(0, len(states), batch):  # bounded memory: (batch x n^2 / 2) booleans
        hits = np.flatnonzero(_crossings(model, states[start:start + batch])[0].any(axis=1))
        if hits.size:
            return start + int(hits[0])
    return None


def body_states(model: SnakeModel, phi: Array) -> Array:
    """States (rows) with the given joint angles (rows of n - 1), heading 0 at the origin, at rest: the
    body's shape alone, which is all the crossing check needs (it is invariant to rigid motions)."""
    phi = np.atleast_2d(np.asarray(phi, float))
    theta = np.column_stack([phi, np.zeros(len(phi))]) @ model.mats.heading_from_joints.T
    states = np.zeros((len(phi), model.layout.size))
    states[:, model.layout.theta] = theta
    return states


def max_joint_angle(model: SnakeModel, states: Array) -> float:
    """max |phi_i| over the states (rows) and joints, rad."""
    theta = np.atleast_2d(states)[:, model.layout.theta]
    return float(np.max(np.abs(theta @ model.mats.D.T))) if model.n > 1 else 0.0
