"""Element forces and tangents of linear and quadratic triangles, scattered into a fixed sparse pattern.

The system matrix is stored as the upper triangle of a CSC matrix over the free degrees
of freedom (dof 2a is x of node a, 2a+1 is y). Its pattern never changes, so every
assembly writes straight into the same ``data`` array through a precomputed scatter map.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numba as nb
import numpy as np
import scipy.sparse as sp

from .materials import stress_and_tangent, energy_density


#: quadrature on the reference triangle: barycentric points (q, 3) and weights summing to 1.
#: Linear triangles have a constant F (one point is exact). Quadratic ones get Strang and Fix's
#: six-point rule of degree 4: F is linear in a straight-sided 6-node triangle, so the
#: quadratic part of both energies and the linear-elastic tangent (degree 2) are exact, and the
#: logarithmic Neo-Hookean term is integrated to fourth order.
QUADRATURE = {
    1: (np.array([[1.0, 1.0, 1.0]]) / 3.0, np.array([1.0])),
    2: (np.array([[0.816847572980459, 0.091576213509771, 0.091576213509771],
                  [0.091576213509771, 0.816847572980459, 0.091576213509771],
                  [0.091576213509771, 0.091576213509771, 0.816847572980459],
                  [0.108103018168070, 0.445948490915965, 0.445948490915965],
                  [0.445948490915965, 0.108103018168070, 0.445948490915965],
                  [0.445948490915965, 0.445948490915965, 0.108103018168070]]),
        np.array([0.109951743655322] * 3 + [0.223381589678011] * 3)),
}


@dataclass(frozen=True)
class Elements:
    """What assembly needs, computed once from the rest mesh."""

    tris: np.ndarray  # (m, k) node indices, k = 3 (linear) or 6 (quadratic)
    grad: np.ndarray  # (m, q, k, 2) rest gradients of the k shape functions at the q quadrature points
    weight: np.ndarray  # (m, q) quadrature weight times rest area times depth [m^3]
    volume: np.ndarray  # (m,) rest area times depth [m^3]
    mu: np.ndarray  # (m,)
    lam: np.ndarray  # (m,)

    @property
    def order(self) -> int:
        return 2 if self.tris.shape[1] == 6 else 1


def make_elements(nodes, tris, depth, mu, lam) -> Elements:
    """Shape-function gradients and weights of straight-sided 3- or 6-node triangles."""
    tris = np.asarray(tris, np.int64)
    order = 2 if tris.shape[1] == 6 else 1
    X = nodes[tris[:, :3]]  # (m, 3, 2) corners
    Dm = np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]], axis=2)  # columns are edges
    det = Dm[:, 0, 0] * Dm[:, 1, 1] - Dm[:, 0, 1] * Dm[:, 1, 0]
    if np.any(det <= 0):
        raise ValueError("mesh has degenerate or clockwise triangles")
    Binv = np.linalg.inv(Dm)  # (m, 2, 2): rows are grad L1, grad L2
    gL = np.empty((len(tris), 3, 2))  # gradients of the barycentric coordinates
    gL[:, 1] = Binv[:, 0]
    gL[:, 2] = Binv[:, 1]
    gL[:, 0] = -gL[:, 1] - gL[:, 2]
    points, weights = QUADRATURE[order]
    if order == 1:
        grad = gL[:, None, :, :].copy()
    else:
        # N_i = L_i (2 L_i - 1) at the corners, N_ij = 4 L_i L_j at the mid-side of edge i-j
        grad = np.empty((len(tris), len(weights), 6, 2))
        for q, L in enumerate(points):
            for a in range(3):
                grad[:, q, a] = (4.0 * L[a] - 1.0) * gL[:, a]
            for a, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):
                grad[:, q, 3 + a] = 4.0 * (L[j] * gL[:, i] + L[i] * gL[:, j])
    volume = 0.5 * det * depth
    return Elements(tris, np.ascontiguousarray(grad), volume[:, None] * weights[None, :], volume,
                    np.asarray(mu, float), np.asarray(lam, float))


def lumped_mass(elements: Elements, density: float, n_nodes: int) -> np.ndarray:
    """Node masses [kg]: a third of each linear triangle's mass to each corner; for quadratic
    ones HRZ lumping (the consistent mass's diagonal scaled to the element mass: 3/57 to each
    corner, 16/57 to each mid-side node), since row sums would give the corners zero mass."""
    share = np.full(3, 1.0 / 3.0) if elements.order == 1 else np.array([3, 3, 3, 16, 16, 16]) / 57.0
    mass = np.zeros(n_nodes)
    np.add.at(mass, elements.tris.ravel(), (density * elements.volume[:, None] * share[None, :]).ravel())
    return mass


@dataclass(frozen=True)
class Pattern:
    """Upper-triangular CSC pattern over free dofs, with the maps that fill it."""

    n_free: int
    indptr: np.ndarray
    indices: np.ndarray
    free_of_dof: np.ndarray  # (2 n_nodes,) free index or -1
    dof_of_free: np.ndarray  # (n_free,)
    elem_slot: np.ndarray  # (m, 2k, 2k) position in data, -1 where unused (fixed or lower)
    diag_slot: np.ndarray  # (n_free,) position of each diagonal entry

    def matrix(self, data) -> sp.csc_matrix:
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n_free, self.n_free))

    @property
    def nnz(self) -> int:
        return len(self.indices)


def make_pattern(n_nodes: int, tris: np.ndarray, fixed_nodes: np.ndarray, extra_blocks=()) -> Pattern:
    """The pattern of the element blocks plus ``extra_blocks``: further (b, k) node groups whose
    dofs couple (contact pairs); ``block_slots`` then gives each group's (b, 2k, 2k) slots."""
    fixed = np.zeros(2 * n_nodes, bool)
    fixed[2 * fixed_nodes] = True
    fixed[2 * fixed_nodes + 1] = True
    free_of_dof = np.full(2 * n_nodes, -1, np.int64)
    dof_of_free = np.flatnonzero(~fixed)
    free_of_dof[dof_of_free] = np.arange(len(dof_of_free))
    n = len(dof_of_free)
    rows, cols = [], []
    for block in (tris, *extra_blocks):
        r, c = _block_entries(free_of_dof, np.asarray(block, np.int64))
        keep = (r >= 0) & (c >= 0) & (r <= c)
        rows.append(r[keep])
        cols.append(c[keep])
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    A = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    A.sum_duplicates()
    A.sort_indices()
    indptr, indices = A.indptr.astype(np.int64), A.indices.astype(np.int64)
    diag = _find_slots(indptr, indices, np.arange(n), np.arange(n))
    pattern = Pattern(n, indptr, indices, free_of_dof, dof_of_free, None, diag)
    return dataclasses.replace(pattern, elem_slot=block_slots(pattern, tris))


def _block_entries(free_of_dof, block):
    k = block.shape[1]
    edofs = np.stack([2 * block, 2 * block + 1], axis=2).reshape(len(block), 2 * k)
    ef = free_of_dof[edofs]
    rows = np.broadcast_to(ef[:, :, None], (len(block), 2 * k, 2 * k)).ravel()
    cols = np.broadcast_to(ef[:, None, :], (len(block), 2 * k, 2 * k)).ravel()
    return rows, cols


def block_slots(pattern: Pattern, block) -> np.ndarray:
    """(b, 2k, 2k) positions in the pattern's data of a block's dof pairs; -1 where fixed or lower."""
    block = np.asarray(block, np.int64)
    k = block.shape[1]
    rows, cols = _block_entries(pattern.free_of_dof, block)
    keep = (rows >= 0) & (cols >= 0) & (rows <= cols)
    slot = np.full(rows.shape, -1, np.int64)
    slot[keep] = _find_slots(pattern.indptr, pattern.indices, rows[keep], cols[keep])
    return slot.reshape(len(block), 2 * k, 2 * k)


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
def deformation_gradient(x, tris, grad, e, q, F):
    """F at quadrature point q of element e from positions x (n, 2): F_ij = sum_a x_a,i dN_a/dX_j."""
    for i in range(2):
        for j in range(2):
            s = 0.0
            for a in range(tris.shape[1]):
                s += x[tris[e, a], i] * grad[e, q, a, j]
            F[2 * i + j] = s


@nb.njit(cache=True)
def internal_energy(law, x, tris, grad, weight, mu, lam):
    F = np.empty(4)
    W = 0.0
    for e in range(tris.shape[0]):
        for q in range(weight.shape[1]):
            deformation_gradient(x, tris, grad, e, q, F)
            W += weight[e, q] * energy_density(law, F, mu[e], lam[e])
    return W


@nb.njit(cache=True)
def assemble_internal(law, x, tris, grad, weight, mu, lam, elem_slot, force, data, with_tangent):
    """Add the internal force (energy gradient, (n, 2)) into force and the tangent into data.

    Returns the smallest J over the quadrature points; for the Neo-Hookean law a J <= 0 stops
    the assembly early (the energy is undefined there) and is returned as is.
    """
    k_nodes = tris.shape[1]
    nd = 2 * k_nodes
    F = np.empty(4)
    P = np.empty(4)
    C = np.empty((4, 4))
    K = np.empty((nd, nd))
    min_J = np.inf
    for e in range(tris.shape[0]):
        if with_tangent:
            K[:, :] = 0.0
        for q in range(weight.shape[1]):
            deformation_gradient(x, tris, grad, e, q, F)
            J = stress_and_tangent(law, F, mu[e], lam[e], P, C)
            if J < min_J:
                min_J = J
                if J <= 0.0 and law == 1:
                    return J
            V = weight[e, q]
            for a in range(k_nodes):
                n = tris[e, a]
                ga0, ga1 = grad[e, q, a, 0], grad[e, q, a, 1]
                for i in range(2):
                    force[n, i] += V * (P[2 * i] * ga0 + P[2 * i + 1] * ga1)
            if not with_tangent:
                continue
            # K[2a+i, 2b+k] += V sum_jl C[2i+j, 2k+l] dNa/dXj dNb/dXl, upper triangle (b >= a) only
            for a in range(k_nodes):
                ga0, ga1 = grad[e, q, a, 0], grad[e, q, a, 1]
                for i in range(2):
                    for k in range(2):
                        w0 = V * (C[2 * i, 2 * k] * ga0 + C[2 * i + 1, 2 * k] * ga1)
                        w1 = V * (C[2 * i, 2 * k + 1] * ga0 + C[2 * i + 1, 2 * k + 1] * ga1)
                        for b in range(a, k_nodes):
                            K[2 * a + i, 2 * b + k] += w0 * grad[e, q, b, 0] + w1 * grad[e, q, b, 1]
        if not with_tangent:
            continue
        for p in range(nd):
            for r in range(nd):
                # node blocks with b >= a were filled; the pattern wants row <= col of the free dofs
                src_p, src_r = (p, r) if p // 2 <= r // 2 else (r, p)
                slot = elem_slot[e, p, r]
                if slot >= 0:
                    data[slot] += K[src_p, src_r]
    return min_J


@nb.njit(cache=True)
def min_jacobian(x, tris, grad):
    """Smallest J = det F over the quadrature points."""
    F = np.empty(4)
    m = np.inf
    for e in range(tris.shape[0]):
        for q in range(grad.shape[1]):
            deformation_gradient(x, tris, grad, e, q, F)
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


@nb.njit(cache=True)
def scatter_blocks(data, slots, blocks):
    """data += each (2k, 2k) block at its slots (-1: fixed or lower triangle, skipped)."""
    for b in range(slots.shape[0]):
        for p in range(slots.shape[1]):
            for q in range(slots.shape[2]):
                k = slots[b, p, q]
                if k >= 0:
                    data[k] += blocks[b, p, q]
