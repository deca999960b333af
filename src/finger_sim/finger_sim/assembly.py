"""Element forces and tangents of linear triangles, scattered into a fixed sparse pattern.

The system matrix is stored as the upper triangle of a CSC matrix over the free degrees
of freedom (dof 2a is x of node a, 2a+1 is y). Its pattern never changes, so every
assembly writes straight into the same ``data`` array through a precomputed scatter map.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.sparse as sp

from .materials import stress_and_tangent, energy_density


@dataclass(frozen=True)
class Elements:
    """What assembly needs, computed once from the rest mesh."""

    tris: np.ndarray  # (m, 3)
    grad: np.ndarray  # (m, 3, 2) rest gradients of the shape functions
    volume: np.ndarray  # (m,) rest area times depth [m^3]
    mu: np.ndarray  # (m,)
    lam: np.ndarray  # (m,)


def make_elements(nodes, tris, depth, mu, lam) -> Elements:
    X = nodes[tris]  # (m, 3, 2)
    Dm = np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]], axis=2)  # columns are edges
    det = Dm[:, 0, 0] * Dm[:, 1, 1] - Dm[:, 0, 1] * Dm[:, 1, 0]
    if np.any(det <= 0):
        raise ValueError("mesh has degenerate or clockwise triangles")
    Binv = np.linalg.inv(Dm)  # (m, 2, 2): rows are grad N1, grad N2
    grad = np.empty((len(tris), 3, 2))
    grad[:, 1] = Binv[:, 0]
    grad[:, 2] = Binv[:, 1]
    grad[:, 0] = -grad[:, 1] - grad[:, 2]
    return Elements(tris.astype(np.int64), grad, 0.5 * det * depth, np.asarray(mu, float), np.asarray(lam, float))


@dataclass(frozen=True)
class Pattern:
    """Upper-triangular CSC pattern over free dofs, with the maps that fill it."""

    n_free: int
    indptr: np.ndarray
    indices: np.ndarray
    free_of_dof: np.ndarray  # (2 n_nodes,) free index or -1
    dof_of_free: np.ndarray  # (n_free,)
    elem_slot: np.ndarray  # (m, 6, 6) position in data, -1 where unused (fixed or lower)
    diag_slot: np.ndarray  # (n_free,) position of each diagonal entry

    def matrix(self, data) -> sp.csc_matrix:
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n_free, self.n_free))

    @property
    def nnz(self) -> int:
        return len(self.indices)


def make_pattern(n_nodes: int, tris: np.ndarray, fixed_nodes: np.ndarray) -> Pattern:
    fixed = np.zeros(2 * n_nodes, bool)
    fixed[2 * fixed_nodes] = True
    fixed[2 * fixed_nodes + 1] = True
    free_of_dof = np.full(2 * n_nodes, -1, np.int64)
    dof_of_free = np.flatnonzero(~fixed)
    free_of_dof[dof_of_free] = np.arange(len(dof_of_free))
    edofs = np.stack([2 * tris, 2 * tris + 1], axis=2).reshape(len(tris), 6)
    ef = free_of_dof[edofs]  # (m, 6)
    rows = np.broadcast_to(ef[:, :, None], (len(tris), 6, 6)).ravel()
    cols = np.broadcast_to(ef[:, None, :], (len(tris), 6, 6)).ravel()
    keep = (rows >= 0) & (cols >= 0) & (rows <= cols)
    n = len(dof_of_free)
    A = sp.csc_matrix((np.ones(keep.sum()), (rows[keep], cols[keep])), shape=(n, n))
    A.sum_duplicates()
    A.sort_indices()
    indptr, indices = A.indptr.astype(np.int64), A.indices.astype(np.int64)
    slot = np.full(rows.shape, -1, np.int64)
    slot[keep] = _find_slots(indptr, indices, rows[keep], cols[keep])
    diag = _find_slots(indptr, indices, np.arange(n), np.arange(n))
    return Pattern(n, indptr, indices, free_of_dof, dof_of_free, slot.reshape(len(tris), 6, 6), diag)


def find_slots(pattern: Pattern, rows, cols) -> np.ndarray:
    """Positions of the (row, col) entries (upper: row <= col) in the pattern's data."""
    return _find_slots(pattern.indptr, pattern.indices, np.asarray(rows, np.int64), np.asarray(cols, np.int64))


@nb.njit(cache=True)
def _find_slots(indptr, indices, rows, cols):
    out = np.empty(len(rows), np.int64)
    for k in range(len(rows)):
        c = cols[k]
        lo, hi = indptr[c], indptr[c + 1]
        pos = lo + np.searchsorted(indices[lo:hi], rows[k])
        if pos >= hi or indices[pos] != rows[k]:
            raise ValueError("entry not in pattern")
        out[k] = pos
    return out


@nb.njit(cache=True)
def deformation_gradient(x, tris, grad, e, F):
    """F of element e from current positions x (n, 2): F_ij = sum_a x_a,i dN_a/dX_j."""
    for i in range(2):
        for j in range(2):
            s = 0.0
            for a in range(3):
                s += x[tris[e, a], i] * grad[e, a, j]
            F[2 * i + j] = s


@nb.njit(cache=True)
def internal_energy(law, x, tris, grad, volume, mu, lam):
    F = np.empty(4)
    W = 0.0
    for e in range(tris.shape[0]):
        deformation_gradient(x, tris, grad, e, F)
        W += volume[e] * energy_density(law, F, mu[e], lam[e])
    return W


@nb.njit(cache=True)
def assemble_internal(law, x, tris, grad, volume, mu, lam, elem_slot, force, data, with_tangent):
    """Add the internal force (energy gradient, (n, 2)) into force and the tangent into data.

    Returns the smallest element J; for the Neo-Hookean law a J <= 0 stops the assembly
    early (the energy is undefined there) and is returned as is.
    """
    F = np.empty(4)
    P = np.empty(4)
    C = np.empty((4, 4))
    K = np.empty((6, 6))
    min_J = np.inf
    for e in range(tris.shape[0]):
        deformation_gradient(x, tris, grad, e, F)
        J = stress_and_tangent(law, F, mu[e], lam[e], P, C)
        if J < min_J:
            min_J = J
            if J <= 0.0 and law == 1:
                return J
        V = volume[e]
        for a in range(3):
            n = tris[e, a]
            for i in range(2):
                force[n, i] += V * (P[2 * i] * grad[e, a, 0] + P[2 * i + 1] * grad[e, a, 1])
        if not with_tangent:
            continue
        # K[2a+i, 2b+k] = V sum_jl C[2i+j, 2k+l] dNa/dXj dNb/dXl
        for a in range(3):
            ga0, ga1 = grad[e, a, 0], grad[e, a, 1]
            for i in range(2):
                # row vector w_l = sum_j C[2i+j, 2k+l] ga_j for k, l
                for k in range(2):
                    w0 = C[2 * i, 2 * k] * ga0 + C[2 * i + 1, 2 * k] * ga1
                    w1 = C[2 * i, 2 * k + 1] * ga0 + C[2 * i + 1, 2 * k + 1] * ga1
                    for b in range(3):
                        K[2 * a + i, 2 * b + k] = V * (w0 * grad[e, b, 0] + w1 * grad[e, b, 1])
        for p in range(6):
            for q in range(6):
                k = elem_slot[e, p, q]
                if k >= 0:
                    data[k] += K[p, q]
    return min_J


@nb.njit(cache=True)
def min_jacobian(x, tris, grad):
    F = np.empty(4)
    m = np.inf
    for e in range(tris.shape[0]):
        deformation_gradient(x, tris, grad, e, F)
        J = F[0] * F[3] - F[1] * F[2]
        if J < m:
            m = J
    return m


@nb.njit(cache=True)
def sym_matvec(indptr, indices, data, x, out):
    """out = A x for the symmetric A whose upper triangle (CSC) is given."""
    out[:] = 0.0
    for c in range(len(indptr) - 1):
        xc = x[c]
        acc = 0.0
        for k in range(indptr[c], indptr[c + 1]):
            r = indices[k]
            a = data[k]
            out[r] += a * xc
            if r != c:
                acc += a * x[r]
        out[c] += acc
    return out


@nb.njit(cache=True)
def scatter_add(data, slots, values, scale):
    for k in range(len(slots)):
        data[slots[k]] += scale * values[k]
