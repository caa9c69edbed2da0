"""Physical validity of a configuration: links that pass through each other, joint angles past a limit.

The model itself lets two links occupy the same water (it has no contact forces), so a gait with a
large amplitude can fold the body onto itself and still 'swim'. These checks say when that happened.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .model import SnakeModel

Array = NDArray[np.float64]


def _cross(ax: Array, ay: Array, bx: Array, by: Array) -> Array:
    return ax * by - ay * bx


def crossing_links(model: SnakeModel, x: Array) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j - 1, of links whose centre lines cross in state x (links are numbered from 0
    at the tail; neighbours share a joint and are never counted)."""
    xs, ys = model.joint_positions(x)  # n + 1 link ends, tail to head
    n = model.n
    i, j = np.triu_indices(n, k=2)
    if i.size == 0:
        return []
    ax, ay, bx, by = xs[i], ys[i], xs[i + 1], ys[i + 1]
    cx, cy, dx, dy = xs[j], ys[j], xs[j + 1], ys[j + 1]
    # Segments AB and CD cross when C, D lie on opposite sides of AB and A, B on opposite sides of CD.
    d1 = _cross(bx - ax, by - ay, cx - ax, cy - ay)
    d2 = _cross(bx - ax, by - ay, dx - ax, dy - ay)
    d3 = _cross(dx - cx, dy - cy, ax - cx, ay - cy)
    d4 = _cross(dx - cx, dy - cy, bx - cx, by - cy)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    return [(int(a), int(b)) for a, b in zip(i[crossing], j[crossing], strict=True)]


def first_crossing(model: SnakeModel, states: Array) -> int | None:
    """Index of the first state (rows of ``states``) in which two links cross, or None."""
    for k, x in enumerate(np.atleast_2d(states)):
        if crossing_links(model, x):
            return k
    return None


def max_joint_angle(model: SnakeModel, states: Array) -> float:
    """max |phi_i| over the states (rows) and joints, rad."""
    theta = np.atleast_2d(states)[:, model.layout.theta]
    return float(np.max(np.abs(theta @ model.mats.D.T))) if model.n > 1 else 0.0
