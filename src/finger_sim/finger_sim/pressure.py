"""Follower pressure on the chamber walls, as the gradient of the enclosed area.

A chamber wall is a closed loop of nodes, counter-clockwise around the cavity. The pressure
does work p * depth * A(x) with A the area the wall encloses, so its nodal force is
p * depth * dA/dx, following the deformation, and its exact stiffness -p * depth * d2A/dx2.

With straight (linear) edges A is the shoelace sum of (a x b)/2 over the edges, a x b =
x_a y_b - x_b y_a. With quadratic edges a-m-b (the curve through the corners and the
mid-side node) the edge's exact contribution is (1/2) int (x y' - y x') ds, a cubic in s that
Simpson's rule integrates exactly: 2/3 (a x m + m x b) - 1/6 (a x b). Either way A is a sum
of weighted cross products w (x_i y_j - x_j y_i) over node pairs, a quadratic form: its
gradient is linear in x and its Hessian a constant matrix.
"""
from __future__ import annotations

import numba as nb
import numpy as np


def cross_terms(loop: np.ndarray, order: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The area of one loop as weighted cross products: (i, j, w) with A = sum w (x_i y_j - x_j y_i)."""
    loop = np.asarray(loop, np.int64)
    if order == 1:
        return loop, np.roll(loop, -1), np.full(len(loop), 0.5)
    if order != 2 or len(loop) % 2:
        raise ValueError(f"a quadratic wall loop alternates corner and mid-side nodes, got {len(loop)} nodes")
    a, m, b = loop[0::2], loop[1::2], np.roll(loop[0::2], -1)
    i = np.concatenate([a, m, a])
    j = np.concatenate([m, b, b])
    w = np.concatenate([np.full(len(a), 2.0 / 3.0), np.full(len(a), 2.0 / 3.0), np.full(len(a), -1.0 / 6.0)])
    return i, j, w


def all_cross_terms(loops, order: int = 1):
    """cross_terms of every loop, concatenated."""
    parts = [cross_terms(loop, order) for loop in loops]
    if not parts:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return tuple(np.concatenate(a) for a in zip(*parts))


@nb.njit(cache=True)
def area(x, ti, tj, tw):
    """A = sum w (x_i y_j - x_j y_i) [m^2]: the area the walls enclose (counter-clockwise positive)."""
    s = 0.0
    for k in range(len(ti)):
        i, j = ti[k], tj[k]
        s += tw[k] * (x[i, 0] * x[j, 1] - x[j, 0] * x[i, 1])
    return s


@nb.njit(cache=True)
def add_area_gradient(x, ti, tj, tw, scale, force):
    """force += scale * dA/dx."""
    for k in range(len(ti)):
        i, j = ti[k], tj[k]
        w = scale * tw[k]
        force[i, 0] += w * x[j, 1]
        force[i, 1] -= w * x[j, 0]
        force[j, 0] -= w * x[i, 1]
        force[j, 1] += w * x[i, 0]


def area_hessian_entries(ti, tj, tw):
    """The non-zero entries (dof_r, dof_c, value) of the constant d2A/dx2, both triangles."""
    ti, tj, tw = (np.asarray(a) for a in (ti, tj, tw))
    # d2/dx_i dy_j = w, d2/dx_j dy_i = -w, each entered at (r, c) and (c, r)
    r = np.concatenate([2 * ti, 2 * tj + 1, 2 * tj, 2 * ti + 1])
    c = np.concatenate([2 * tj + 1, 2 * ti, 2 * ti + 1, 2 * tj])
    v = np.concatenate([tw, tw, -tw, -tw])
    return r, c, v


def loop_area(x, loop, order: int = 1) -> float:
    """Area [m^2] one wall loop encloses (its edges straight or quadratic)."""
    return float(area(x, *cross_terms(loop, order)))


@nb.njit(cache=True)
def cavity_area(x, loop):
    """Shoelace area [m^2] of a node loop with straight edges (counter-clockwise is positive)."""
    n = len(loop)
    s = 0.0
    for k in range(n):
        a, b = loop[k], loop[(k + 1) % n]
        s += x[a, 0] * x[b, 1] - x[b, 0] * x[a, 1]
    return 0.5 * s
