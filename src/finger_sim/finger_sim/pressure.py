"""Follower pressure on the chamber walls, as the gradient of the enclosed area.

A chamber wall is a closed polygon of nodes, counter-clockwise around the cavity. The
pressure does work p * depth * A(x) with the shoelace area A, so its nodal force is
p * depth * dA/dx: the edge length times the edge normal, shared by the edge's two
nodes, following the deformation. Its exact stiffness is -p * depth * d2A/dx2, a constant
matrix that couples the x of each node with the y of its two neighbours.
"""
from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def cavity_area(x, loop):
    """Shoelace area [m^2] enclosed by the node loop (counter-clockwise is positive)."""
    n = len(loop)
    s = 0.0
    for k in range(n):
        a, b = loop[k], loop[(k + 1) % n]
        s += x[a, 0] * x[b, 1] - x[b, 0] * x[a, 1]
    return 0.5 * s


@nb.njit(cache=True)
def add_area_gradient(x, loop, scale, force):
    """force += scale * dA/dx; dA/dx_k = (y_{k+1} - y_{k-1}) / 2, dA/dy_k = (x_{k-1} - x_{k+1}) / 2."""
    n = len(loop)
    for k in range(n):
        nxt, prv = loop[(k + 1) % n], loop[(k - 1) % n]
        force[loop[k], 0] += 0.5 * scale * (x[nxt, 1] - x[prv, 1])
        force[loop[k], 1] += 0.5 * scale * (x[prv, 0] - x[nxt, 0])


@nb.njit(cache=True)
def total_area(x, loop_nodes, loop_start):
    """Sum of the cavity areas of the loops stored back to back (loop i is loop_nodes[start[i]:start[i+1]])."""
    s = 0.0
    for i in range(len(loop_start) - 1):
        s += cavity_area(x, loop_nodes[loop_start[i]:loop_start[i + 1]])
    return s


@nb.njit(cache=True)
def add_total_area_gradient(x, loop_nodes, loop_start, scale, force):
    for i in range(len(loop_start) - 1):
        add_area_gradient(x, loop_nodes[loop_start[i]:loop_start[i + 1]], scale, force)


def area_hessian_entries(loop: np.ndarray):
    """The non-zero entries (dof_i, dof_j, value) of d2A/dx2, both triangles, for one loop."""
    rows, cols, vals = [], [], []
    n = len(loop)
    for k in range(n):
        a, b = int(loop[k]), int(loop[(k + 1) % n])
        # the edge term (x_a y_b - x_b y_a) / 2
        for (r, c, v) in ((2 * a, 2 * b + 1, 0.5), (2 * b, 2 * a + 1, -0.5)):
            rows += [r, c]
            cols += [c, r]
            vals += [v, v]
    return np.array(rows), np.array(cols), np.array(vals)
