"""A reduced-order finger built from, and validated against, the full finite-element model.

Offline (``build_rom``): the full model (quadratic triangles, wall contact) is run on training
pressure histories; a Galerkin basis Phi (r mass-orthonormal POD modes of the displacements)
spans its motion, x = X + Phi q; an empirical cubature rule (a few hundred of the model's
quadrature points with new non-negative weights, chosen by a greedy non-negative least squares
on the snapshots' reduced internal forces) replaces the sum over every element. Online
(``ReducedFinger``): each stage of the same time scheme is the minimum of the same incremental
potential restricted to q: the cubature's strain energy (F = I + G_p q at each point, G_p fixed),
the exact chamber area (a quadratic in x, hence in q), the contact barrier on the reconstructed
positions of the wall nodes (every candidate pair of the full model, with its continuous
collision test), mass (the identity: Phi is mass-orthonormal), Rayleigh damping and gravity.
The cost per Newton iteration is that of the cubature points and the active contact pairs, not
of the mesh.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numba as nb
import numpy as np
from scipy.optimize import nnls

from . import contact
from .errors import ElementInversionError, FingerSimError, NewtonDivergenceError
from .materials import energy_density, stress_and_tangent
from .model import MAX_REFINEMENT, SDIRK_GAMMA, FingerModel, FingerState, StepResult, sdirk2_second_stage


class RomError(FingerSimError, ValueError):
    """A reduced model that cannot be built or used (bad settings, a file of another model)."""


# ---- numba kernels over the cubature points ------------------------------------------------
@nb.njit(cache=True)
def _point_F(q, G, p, F):
    for i in range(4):
        s = 0.0
        for j in range(q.shape[0]):
            s += G[p, i, j] * q[j]
        F[i] = s
    F[0] += 1.0
    F[3] += 1.0


@nb.njit(cache=True)
def reduced_energy(law, q, G, w, mu, lam):
    F = np.empty(4)
    W = 0.0
    for p in range(G.shape[0]):
        _point_F(q, G, p, F)
        W += w[p] * energy_density(law, F, mu[p], lam[p])
    return W


@nb.njit(cache=True)
def reduced_force_and_tangent(law, q, G, GT, w, mu, lam, force, tangent, with_tangent):
    """force += sum_p w_p G_p^T P(F_p), tangent += sum_p w_p G_p^T C_p G_p; returns the smallest J.

    GT is G reshaped to (4 m, r) and transposed: both sums are one BLAS product over the points,
    which is what makes a fresh tangent cheap enough to take at every Newton iteration."""
    m, r = G.shape[0], q.shape[0]
    F = np.empty(4)
    P = np.empty(4)
    C = np.empty((4, 4))
    WP = np.empty(4 * m)
    CG = np.empty((4 * m if with_tangent else 0, r))
    min_J = np.inf
    for p in range(m):
        _point_F(q, G, p, F)
        J = stress_and_tangent(law, F, mu[p], lam[p], P, C)
        if J < min_J:
            min_J = J
            if J <= 0.0 and law == 1:
                return J
        wp = w[p]
        for a in range(4):
            WP[4 * p + a] = wp * P[a]
        if with_tangent:
            for a in range(4):
                c0, c1, c2, c3 = wp * C[a, 0], wp * C[a, 1], wp * C[a, 2], wp * C[a, 3]
                for j in range(r):
                    CG[4 * p + a, j] = c0 * G[p, 0, j] + c1 * G[p, 1, j] + c2 * G[p, 2, j] + c3 * G[p, 3, j]
    force += GT @ WP
    if with_tangent:
        tangent += GT @ CG
    return min_J


@nb.njit(cache=True)
def contact_positions(q, X_c, phi_c, out):
    """out (n_c, 2) = the wall nodes' positions X_c + Phi_c q."""
    for c in range(X_c.shape[0]):
        for k in range(2):
            t = X_c[c, k]
            for j in range(q.shape[0]):
                t += phi_c[c, k, j] * q[j]
            out[c, k] = t


@nb.njit(cache=True)
def reduced_contact(xc, phi_c, pairs, dhat, kappa, grad, hess, with_hessian):
    """The barrier over every candidate pair at the wall positions xc: returns its energy [J] and
    adds its reduced gradient (r,) and, with_hessian, its exact reduced Hessian Phi^T H Phi (r, r).
    Only active pairs (d < dhat) cost more than a distance; inf as soon as one pair touches."""
    r = phi_c.shape[2]
    g = np.empty(6)
    H = np.empty((6, 6))
    Hp = np.empty((6, 6))
    B = np.empty((6, r))
    HB = np.empty((6, r))
    total = 0.0
    for k in range(pairs.shape[0]):
        i, a, b = pairs[k, 0], pairs[k, 1], pairs[k, 2]
        d = contact._distance(xc[i, 0], xc[i, 1], xc[a, 0], xc[a, 1], xc[b, 0], xc[b, 1])
        if d >= dhat:
            continue
        if d <= 0.0:
            return np.inf
        d = contact._distance_derivs(xc[i, 0], xc[i, 1], xc[a, 0], xc[a, 1], xc[b, 0], xc[b, 1], g, H)
        b0, b1, b2 = contact.barrier_derivatives(d, dhat)
        total += b0
        for n in range(3):
            node = pairs[k, n]
            for c in range(2):
                for j in range(r):
                    B[2 * n + c, j] = phi_c[node, c, j]
        k1 = kappa * b1
        for j in range(r):
            t = 0.0
            for e in range(6):
                t += B[e, j] * g[e]
            grad[j] += k1 * t
        if not with_hessian:
            continue
        k2 = kappa * b2
        for e in range(6):
            for f in range(6):
                Hp[e, f] = k2 * g[e] * g[f] + k1 * H[e, f]
        for e in range(6):
            for j in range(r):
                t = 0.0
                for f in range(6):
                    t += Hp[e, f] * B[f, j]
                HB[e, j] = t
        for i2 in range(r):
            for j in range(i2, r):
                t = 0.0
                for e in range(6):
                    t += B[e, i2] * HB[e, j]
                hess[i2, j] += t
                if j != i2:
                    hess[j, i2] += t
    return kappa * total


@nb.njit(cache=True)
def point_force_columns(law, Q, G, w, mu, lam, out):
    """out[s r + j, p] = w_p (G_p^T P(F_p(q_s)))_j: the columns the cubature is fitted on."""
    r = Q.shape[1]
    F = np.empty(4)
    P = np.empty(4)
    C = np.empty((4, 4))
    for s in range(Q.shape[0]):
        for p in range(G.shape[0]):
            _point_F(Q[s], G, p, F)
            stress_and_tangent(law, F, mu[p], lam[p], P, C)
            for j in range(r):
                out[s * r + j, p] = w[p] * (G[p, 0, j] * P[0] + G[p, 1, j] * P[1] + G[p, 2, j] * P[2]
                                            + G[p, 3, j] * P[3])


@nb.njit(cache=True)
def _near_pairs(xc, pairs, limit):
    """The candidate pairs closer than ``limit`` [m] at the wall positions xc (rows of pairs)."""
    keep = np.empty(pairs.shape[0], np.int64)
    n = 0
    for k in range(pairs.shape[0]):
        i, a, b = pairs[k, 0], pairs[k, 1], pairs[k, 2]
        if contact._distance(xc[i, 0], xc[i, 1], xc[a, 0], xc[a, 1], xc[b, 0], xc[b, 1]) < limit:
            keep[n] = k
            n += 1
    return pairs[keep[:n]].copy()


@nb.njit(cache=True)
def _moved(xc, anchor, dxc):
    """The farthest any wall node is from ``anchor`` along xc + t dxc, t in [0, 1] (a bound)."""
    far = 0.0
    for c in range(xc.shape[0]):
        d = math.hypot(xc[c, 0] - anchor[c, 0], xc[c, 1] - anchor[c, 1]) + math.hypot(dxc[c, 0], dxc[c, 1])
        if d > far:
            far = d
    return far


NEAR_MARGIN = 1e-3
"""[m] a stage works on the pairs closer than dhat + this at an anchor position: while no wall
node is farther than half of it from the anchor, no other pair can come within dhat (a pair's
distance falls by at most the motion of its node plus that of its segment's faster end)."""


@nb.njit(cache=True)
def _stage_potential(law, q, q_n, G, w, mu, lam, X_c, phi_c, pair_node, pair_seg, dhat, kappa, xc,
                     diag, rhs, pA, area0, area_grad, area_hess, K_n, bcv):
    """The stage's incremental potential in q (see ReducedFinger._stage); inf where it is undefined."""
    W = reduced_energy(law, q, G, w, mu, lam)
    if not np.isfinite(W):
        return np.inf
    dq = q - q_n
    E = 0.5 * diag * (dq @ dq) - dq @ rhs + W - pA * (area0 + area_grad @ q + 0.5 * (q @ (area_hess @ q)))
    if bcv != 0.0:
        E += 0.5 * bcv * (dq @ (K_n @ dq))
    if pair_node.shape[0]:
        contact_positions(q, X_c, phi_c, xc)
        E += contact.energy(xc, pair_node, pair_seg, dhat, kappa)
    return E


NEWTON_OK, NEWTON_NONFINITE, NEWTON_NO_DESCENT, NEWTON_MAX_ITERATIONS, NEWTON_TOUCH = 0, 1, 2, 3, 4


@nb.njit(cache=True)
def newton_stage(law, G, GT, w, mu, lam, X_c, phi_c, pairs, pair_node, pair_seg, dhat, kappa,
                 area0, area_grad, area_hess, q_n, x0, f, K, min_J, diag, rhs, pA, K_n, bcv,
                 atol, rtol, max_iterations, energy_resolution):
    """Newton's method on one stage's incremental potential, all in q: a fresh tangent at every
    iterate (one BLAS product over the cubature), the barrier's exact Hessian, a diagonal shift
    where the step does not descend, a continuous collision test before an Armijo line search.
    f, K, min_J: the internal force, tangent and smallest J at x0, overwritten with those at the
    result. Returns (status, x, iterations, residual norm); status is one of NEWTON_*."""
    r = q_n.shape[0]
    n_pairs = pairs.shape[0]
    x = x0.copy()
    xc = np.empty((X_c.shape[0], 2))
    xt = np.empty((X_c.shape[0], 2))
    dxc = np.empty((X_c.shape[0], 2))
    zero_c = np.zeros((X_c.shape[0], 2))
    gc = np.empty(r)
    Hc = np.empty((r, r))
    eye = np.eye(r)
    ref = -1.0
    rnorm = np.inf
    E_x = np.nan
    half = 0.5 * NEAR_MARGIN
    anchor = np.full((X_c.shape[0], 2), np.inf)  # no near list yet
    near = pairs[:0].copy()
    for it in range(1, max_iterations + 1):
        if it > 1:
            f[:] = 0.0
            K[:, :] = 0.0
            min_J[0] = reduced_force_and_tangent(law, x, G, GT, w, mu, lam, f, K, True)
        gc[:] = 0.0
        Hc[:, :] = 0.0
        if n_pairs:
            contact_positions(x, X_c, phi_c, xc)
            if _moved(xc, anchor, zero_c) > half:
                anchor[:, :] = xc
                near = _near_pairs(xc, pairs, dhat + NEAR_MARGIN)
            if not np.isfinite(reduced_contact(xc, phi_c, near, dhat, kappa, gc, Hc, True)):
                return NEWTON_TOUCH, x, it - 1, rnorm
        dq = x - q_n
        load = pA * (area_grad + area_hess @ x)
        res = diag * dq - rhs + f + gc - load
        if bcv != 0.0:
            res += bcv * (K_n @ dq)
        if ref < 0.0:
            ref = max(np.linalg.norm(load), np.linalg.norm(rhs), atol)
        rnorm = np.linalg.norm(res)
        if not np.isfinite(rnorm):
            return NEWTON_NONFINITE, x, it - 1, rnorm
        if rnorm <= atol or rnorm <= rtol * ref:
            return NEWTON_OK, x, it - 1, rnorm
        A = K + Hc + diag * eye - pA * area_hess
        if bcv != 0.0:
            A += bcv * K_n
        step = np.linalg.solve(A, -res)
        if not res @ step < 0.0:  # indefinite: shift the diagonal until the step descends
            big = np.abs(np.diag(A)).max()
            for shift in (1e-2, 1e-1, 1.0, 10.0, 100.0):
                step = np.linalg.solve(A + shift * big * eye, -res)
                if res @ step < 0.0:
                    break
        t = 1.0
        covered = True  # the whole step stays where the near list holds every pair that matters
        if n_pairs:
            contact_positions(step, zero_c, phi_c, dxc)
            covered = _moved(xc, anchor, dxc) <= half
            use = near if covered else pairs
            t = contact.max_step(xc, dxc, use[:, 0].copy(), use[:, 1:].copy())
        use = near if covered else pairs
        node_use, seg_use = use[:, 0].copy(), use[:, 1:].copy()
        if np.isnan(E_x):
            E_x = _stage_potential(law, x, q_n, G, w, mu, lam, X_c, phi_c, node_use, seg_use, dhat, kappa, xt,
                                   diag, rhs, pA, area0, area_grad, area_hess, K_n, bcv)
        slope = res @ step
        accepted = False
        trial = x
        E1 = np.inf
        for _ in range(30):
            trial = x + t * step
            E1 = _stage_potential(law, trial, q_n, G, w, mu, lam, X_c, phi_c, node_use, seg_use, dhat, kappa, xt,
                                  diag, rhs, pA, area0, area_grad, area_hess, K_n, bcv)
            if E1 <= E_x + 1e-4 * t * slope or (-slope <= energy_resolution and np.isfinite(E1)):
                accepted = True
                break
            t *= 0.5
        if not accepted:
            return NEWTON_NO_DESCENT, x, it - 1, rnorm
        x, E_x = trial, E1  # the true energy either way: pairs off the near list add 0 where it covers
    return NEWTON_MAX_ITERATIONS, x, max_iterations, rnorm


# ---- offline --------------------------------------------------------------------------------
def training_pressures(p_max: float, dt: float, seed: int = 0) -> list[np.ndarray]:
    """Pressure histories that cover the range and the rates a controller asks for: steps up and
    down to four levels, raised cosines of 0.2 to 2 Hz, and a random staircase."""
    rng = np.random.default_rng(seed)
    out = [np.r_[np.full(30, f * p_max), np.zeros(30)] for f in (0.25, 0.5, 0.75, 1.0)]
    k = np.arange(200)
    out += [0.5 * p_max * (1 - np.cos(2 * np.pi * f * k * dt)) for f in (0.2, 0.5, 1.0, 2.0)]
    out.append(np.repeat(rng.uniform(0.0, p_max, 20), 10))
    return out


def collect_snapshots(model: FingerModel, histories, progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(displacements (s, n_free), velocities (s, n_free)) of the full model along each history from rest."""
    free = model.pattern.dof_of_free
    U, V = [], []
    for i, history in enumerate(histories):
        if progress:
            print(f"finger_rom: history {i + 1} of {len(histories)} ({len(history)} steps)", flush=True)
        state = model.initial_state()
        for p in history:
            state = model.step(state, float(p)).state
            U.append((state.x - model.mesh.nodes).ravel()[free])
            V.append(state.v.ravel()[free])
    return np.array(U), np.array(V)


def pod_basis(model: FingerModel, U: np.ndarray, modes: int) -> tuple[np.ndarray, float]:
    """(Phi (n_free, r) with Phi^T M Phi = I, the fraction of the snapshots' energy left out)."""
    L = np.sqrt(model.mass_free)
    u, s, _ = np.linalg.svd((U * L).T, full_matrices=False)
    if modes > len(s):
        raise RomError(f"rom modes = {modes}: the {len(U)} snapshots give at most {len(s)} modes")
    left = float(1.0 - np.sum(s[:modes] ** 2) / np.sum(s ** 2))
    return u[:, :modes] / L[:, None], left


def point_gradients(model: FingerModel, phi_free: np.ndarray):
    """G (m q, 4, r) with F = I + G q at every quadrature point, and the points' weights, mu, lambda."""
    e = model.elements
    n_nodes = model.mesh.n_nodes
    phi = np.zeros((2 * n_nodes, phi_free.shape[1]))
    phi[model.pattern.dof_of_free] = phi_free
    phi = phi.reshape(n_nodes, 2, -1)
    m, nq = e.weight.shape
    # F_ij = sum_a x_a,i dN_a/dX_j  ->  dF_ij/dq = sum_a phi[a, i, :] grad[e, q, a, j]
    G = np.einsum("eaik,eqaj->eqijk", phi[e.tris], e.grad).reshape(m * nq, 4, -1)
    return (np.ascontiguousarray(G), e.weight.ravel().copy(), np.repeat(e.mu, nq), np.repeat(e.lam, nq))


def greedy_cubature(A: np.ndarray, tol: float, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Sparse non-negative xi with |A xi - A 1| <= tol |A 1|: the empirical cubature rule.

    Greedy: the point whose column best matches the residual joins, then the weights of the
    chosen points are refitted by non-negative least squares (points at weight 0 leave)."""
    b = A.sum(axis=1)
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    chosen: list[int] = []
    xi = np.zeros(0)
    residual = b.copy()
    while np.linalg.norm(residual) > tol * np.linalg.norm(b):
        if len(chosen) >= max_points:
            raise RomError(f"the cubature needs more than {max_points} points for a relative force error of {tol:g}")
        score = (A.T @ residual) / scale
        score[chosen] = -np.inf
        batch = max(1, len(chosen) // 10)  # a few at a time: each refit costs a least squares
        chosen += [int(i) for i in np.argsort(score)[::-1][:batch]]
        xi, _ = nnls(A[:, chosen], b, maxiter=50 * len(chosen))
        keep = xi > 0
        chosen = [c for c, k in zip(chosen, keep) if k]
        xi = xi[keep]
        residual = b - A[:, chosen] @ xi
    return np.array(chosen, np.int64), xi


@dataclass
class RomReport:
    """How the reduced model was made and how far it is from the full one."""

    modes: int
    snapshots: int
    energy_left_out: float
    cubature_points: int
    quadrature_points: int
    seconds: dict = field(default_factory=dict)


def build_rom(full: FingerModel, modes: int = 30, tolerance: float = 1e-3, histories=None,
              max_snapshots: int = 200, max_points: int = 2000, progress: bool = False) -> "ReducedFinger":
    """Run the full model on ``histories`` (default ``training_pressures``), fit the basis and the cubature."""
    if not 1 <= modes <= 200:
        raise RomError(f"rom modes = {modes} is out of range: in [1, 200]")
    if not 0 < tolerance < 1:
        raise RomError(f"rom tolerance = {tolerance!r} is out of range: in (0, 1)")
    t0 = time.perf_counter()
    c = full.config
    histories = histories if histories is not None else training_pressures(c.limits.p_max, c.solver.dt)
    U, _ = collect_snapshots(full, histories, progress)
    t1 = time.perf_counter()
    if progress:
        print(f"finger_rom: {len(U)} snapshots in {t1 - t0:.0f} s; fitting the basis and the cubature", flush=True)
    phi, left = pod_basis(full, U, modes)
    G, w, mu, lam = point_gradients(full, phi)
    pick = np.linspace(0, len(U) - 1, min(max_snapshots, len(U))).round().astype(int)
    Q = (U[pick] * full.mass_free) @ phi  # q of the snapshots: Phi^T M u
    A = np.empty((len(pick) * modes, len(w)))
    point_force_columns(full.law, np.ascontiguousarray(Q), G, w, mu, lam, A)
    chosen, xi = greedy_cubature(A, tolerance, max_points)
    t2 = time.perf_counter()
    report = RomReport(modes, len(U), left, len(chosen), len(w),
                       dict(snapshots=t1 - t0, basis_and_cubature=t2 - t1))
    return ReducedFinger(full, phi, G[chosen], w[chosen] * xi, mu[chosen], lam[chosen], report)


# ---- online ---------------------------------------------------------------------------------
_blas = None


def one_blas_thread():
    """A context in which BLAS runs on one thread. The reduced model's products are 30 x 1 300 x 30:
    OpenBLAS's threads cost far more than they save there (steps measured 2.5-5 times slower on
    this 2-core machine with its default two threads, and worse beside other busy processes)."""
    global _blas
    if _blas is None:
        import scipy.linalg.cython_blas  # noqa: F401  (numba's BLAS: loaded before it is looked for)
        from threadpoolctl import ThreadpoolController

        _blas = ThreadpoolController().select(user_api="blas")
    return _blas.limit(limits=1)


class ReducedFinger:
    """The reduced model: the full model's interface (step, observe, initial_state, limit, ...)."""

    def __init__(self, full: FingerModel, phi_free, G, w, mu, lam, report: RomReport | None = None):
        if full.config.solver.mode != "newton":
            raise RomError(f"solver.mode = {full.config.solver.mode!r}: the reduced model iterates Newton; use 'newton'")
        self.full = full
        self.config = full.config
        self.mesh = full.mesh
        self.law = full.law
        self.report = report
        self.id = full.id  # states are full states: a ROM and its full model can exchange them
        self.phi = np.ascontiguousarray(phi_free)  # (n_free, r)
        self.G, self.w = np.ascontiguousarray(G), np.ascontiguousarray(w)
        self.mu, self.lam = np.ascontiguousarray(mu), np.ascontiguousarray(lam)
        r = self.modes = self.phi.shape[1]
        pat, depth = full.pattern, self.config.geometry.depth
        n_nodes = full.mesh.n_nodes
        full_phi = np.zeros((2 * n_nodes, r))
        full_phi[pat.dof_of_free] = self.phi
        self._phi_nodes = full_phi.reshape(n_nodes, 2, r)
        self._Mphi = self.phi * full.mass_free[:, None]  # q = Phi^T M u
        # the chamber area is a quadratic in x, so in q: A0 + a.q + q.H q / 2
        X = full.mesh.nodes
        self._area0 = full.chamber_area(X)
        grad_A = full.pressure_force(X, 1.0).ravel()[pat.dof_of_free] / depth
        self._area_grad = self.phi.T @ grad_A
        hess = np.zeros((r, r))
        for j in range(r):
            dx = np.zeros_like(X)
            dx.ravel()[pat.dof_of_free] = self.phi[:, j]
            col = (full.pressure_force(X + dx, 1.0) - full.pressure_force(X, 1.0)).ravel()[pat.dof_of_free] / depth
            hess[:, j] = self.phi.T @ col  # exact: the area's gradient is linear in x
        self._area_hess = 0.5 * (hess + hess.T)
        grav = (full.node_mass[:, None] * np.asarray(self.config.gravity)[None, :]).ravel()[pat.dof_of_free]
        self._grav = self.phi.T @ grav
        # contact on the reconstructed wall nodes
        pairs = full._pair_nodes
        self._contact_nodes = np.unique(pairs) if len(pairs) else np.zeros(0, np.int64)
        local = np.searchsorted(self._contact_nodes, pairs) if len(pairs) else np.zeros((0, 3), np.int64)
        self._pair_local = np.ascontiguousarray(local.astype(np.int64))
        self._phi_c = np.ascontiguousarray(self._phi_nodes[self._contact_nodes])
        self._X_c = X[self._contact_nodes]
        self._pair_node = np.ascontiguousarray(self._pair_local[:, 0])
        self._pair_seg = np.ascontiguousarray(self._pair_local[:, 1:])
        self._GT = np.ascontiguousarray(self.G.reshape(-1, r).T)  # (r, 4 m): one BLAS product per sum
        self._dhat, self._kappa = full._dhat, full._kappa
        self._energy_resolution = full._energy_resolution
        self._converged = (None, None, np.inf)  # (q, reduced tangent, min J) of the last converged stage
        self._min_J = np.inf

    @property
    def description(self) -> str:
        """One line for logs: what this model is."""
        return f"reduced model ({self.modes} modes, {len(self.w)} cubature points) of the {self.full.description}"

    # ---- files ---------------------------------------------------------------------------------
    def save(self, path) -> None:
        """An .npz with the basis, the cubature, the full model's id and the build report."""
        report = dataclasses.asdict(self.report) if self.report else {}
        arrays = dict(phi=self.phi, G=self.G, w=self.w, mu=self.mu, lam=self.lam)
        digest = _digest(arrays)
        meta = dict(format="finger_rom/2", space_id=self.full.space_id, sha256=digest, report=report,
                    config=self.config.replace(rom_file="").to_dict())
        with open(path, "wb") as f:
            np.savez(f, meta=json.dumps(meta), **arrays)

    # ---- the full model's interface ----------------------------------------------------------
    def initial_state(self) -> FingerState:
        return self.full.initial_state()

    def check_state(self, state: FingerState) -> None:
        self.full.check_state(state)

    def observe(self, state):
        return self.full.observe(state)

    def limit(self, command, previous):
        return self.full.limit(command, previous)

    def min_J(self, state) -> float:
        return float(self._internal(self.to_q(state.x), False)[2])

    # ---- coordinates -------------------------------------------------------------------------
    def to_q(self, x) -> np.ndarray:
        return self._Mphi.T @ (x - self.mesh.nodes).ravel()[self.full.pattern.dof_of_free]

    def to_x(self, q) -> np.ndarray:
        x = self.mesh.nodes.copy()
        x.ravel()[self.full.pattern.dof_of_free] += self.phi @ q
        return x

    def _contact_x(self, q):
        out = np.empty_like(self._X_c)
        contact_positions(q, self._X_c, self._phi_c, out)
        return out

    # ---- physics in q --------------------------------------------------------------------------
    def _internal(self, q, with_tangent=True):
        r = self.modes
        f, K = np.zeros(r), np.zeros((r, r))
        mj = reduced_force_and_tangent(self.law, q, self.G, self._GT, self.w, self.mu, self.lam, f, K, with_tangent)
        return f, K, mj

    def _contact(self, q, with_hessian=True):
        """(barrier energy, gradient (r,), Hessian (r, r)) over every candidate pair."""
        r = self.modes
        g, H = np.zeros(r), np.zeros((r, r))
        if not len(self._pair_local):
            return 0.0, g, H
        E = reduced_contact(self._contact_x(q), self._phi_c, self._pair_local, self._dhat, self._kappa, g, H, with_hessian)
        return E, g, H

    def _area(self, q):
        """The chamber area at q, exact (a quadratic in q); newton_stage evaluates the same sum."""
        return self._area0 + self._area_grad @ q + 0.5 * q @ self._area_hess @ q

    def _cross_free_fraction(self, q, dq) -> float:
        if not len(self._pair_local):
            return 1.0
        xc = self._contact_x(q)
        dxc = np.empty_like(xc)
        contact_positions(dq, np.zeros_like(xc), self._phi_c, dxc)
        return float(contact.max_step(xc, dxc, self._pair_node, self._pair_seg))

    # ---- stepping --------------------------------------------------------------------------------
    def step(self, state: FingerState, command: float) -> StepResult:
        """Advance one control period under a pressure command [Pa]; ``state`` is not modified."""
        with one_blas_thread():
            return self._step(state, command)

    def _step(self, state: FingerState, command: float) -> StepResult:
        requested, p, why = self.full.accept(state, command)
        s = self.config.solver
        h = s.dt / s.substeps
        q = self.to_q(state.x)
        qd = self._Mphi.T @ state.v.ravel()[self.full.pattern.dof_of_free]
        iterations, refinements = 0, 0
        for _ in range(s.substeps):
            q, qd, its, splits = self._substep(state, q, qd, p, h)
            iterations += its
            refinements += splits
        x = self.to_x(q)
        v = np.zeros_like(x)
        v.ravel()[self.full.pattern.dof_of_free] = self.phi @ qd
        new = FingerState(x, v, p, state.time + s.dt, state.step + 1, self.id)
        mj = self._converged[2]
        if not mj > 0.0:
            raise ElementInversionError(f"element inverted (min J = {mj:.3g}) at p = {p:.6g} Pa in the reduced model",
                                        state.copy(), p, dict(min_J=mj))
        return StepResult(new, self.observe(new), requested, p, why, iterations, mj, refinements)

    def _substep(self, state0, q, qd, p, h, depth=0):
        try:
            if self.config.solver.scheme == "euler":
                q1, its = self._stage(state0, q, p, h, (1.0 / h, None, 1.0 / h ** 2, qd / h), q + h * qd,
                                      damping_at_start=False)
                return q1, (q1 - q) / h, its, 0
            gh = SDIRK_GAMMA * h
            q1, i1 = self._stage(state0, q, p, gh, (1.0 / gh, None, 1.0 / gh ** 2, qd / gh), q + gh * qd)
            coef, v1 = sdirk2_second_stage(q1 - q, qd, h)
            q2, i2 = self._stage(state0, q, p, h, coef, q + h * v1, fallback=q1)
            return q2, (q2 - q) / gh - coef[1], i1 + i2, 0
        except NewtonDivergenceError:
            if depth >= MAX_REFINEMENT:
                raise
        q1, v1, i1, r1 = self._substep(state0, q, qd, p, h / 2, depth + 1)
        q2, v2, i2, r2 = self._substep(state0, q1, v1, p, h / 2, depth + 1)
        return q2, v2, i1 + i2, 1 + r1 + r2

    def _stage(self, state0, q_n, p, h, coef, start, fallback=None, damping_at_start=True):
        """Newton on the stage's incremental potential in q (see FingerModel._implicit_step); the
        damping matrix at Newton's first iterate (SDIRK2's predictor) or at q_n (backward Euler)."""
        s = self.config.solver
        depth = self.config.geometry.depth
        alpha, beta = s.rayleigh_mass, s.rayleigh_stiffness
        c_v, b_v, c_a, b_a = coef
        b_v = np.zeros_like(q_n) if b_v is None else b_v
        diag = c_a + alpha * c_v
        rhs = b_a + alpha * b_v
        x = q_n
        for candidate in (start, fallback):
            if candidate is not None and self._cross_free_fraction(q_n, candidate - q_n) >= 1.0:
                x = candidate
                break
        f, K, mj = self._internal(x, True)
        if not mj > 0.0:  # the predictor inverts an element at a cubature point: start at q_n
            x = q_n
            f, K, mj = self._internal(x, True)
        K_n = None
        if beta > 0:
            cq, cK, _ = self._converged
            if damping_at_start:
                K_n = K
            elif cq is not None and cK is not None and np.array_equal(cq, q_n):
                K_n = cK
            else:
                K_n = self._internal(q_n, True)[1]
        if K_n is not None:
            rhs = rhs + beta * K_n @ b_v

        bcv = beta * c_v if K_n is not None else 0.0
        K_n = K_n if K_n is not None else np.zeros((self.modes, self.modes))
        f, K = f.copy(), K.copy()
        min_J = np.array([mj])
        status, x, its, rnorm = newton_stage(
            self.law, self.G, self._GT, self.w, self.mu, self.lam, self._X_c, self._phi_c, self._pair_local,
            self._pair_node, self._pair_seg, self._dhat, self._kappa, self._area0, self._area_grad, self._area_hess,
            q_n, x, f, K, min_J, diag, rhs + self._grav, p * depth, K_n, bcv,
            s.newton_atol, s.newton_rtol, s.max_iterations, self._energy_resolution)
        if status == NEWTON_OK:
            self._converged = (x, K, float(min_J[0]))
            return x, its
        why = {NEWTON_NONFINITE: "non-finite residual",
               NEWTON_NO_DESCENT: "no Newton step reduces the energy",
               NEWTON_TOUCH: "a wall node touched its segment",
               NEWTON_MAX_ITERATIONS: f"Newton did not converge in {s.max_iterations} iterations"}[status]
        raise NewtonDivergenceError(f"{why} at p = {p:.6g} Pa (reduced model, residual {rnorm:.3g})", state0.copy(), p)


def _digest(arrays: dict) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        h.update(k.encode())
        h.update(np.ascontiguousarray(arrays[k]).tobytes())
    return h.hexdigest()


SHIPPED = Path(__file__).resolve().parent / "roms"
"""The reduced models that come with the package, each beside the settings of its full model."""


def _meta(path) -> dict:
    with np.load(path, allow_pickle=False) as f:
        return json.loads(str(f["meta"]))


def shipped_rom(full: FingerModel) -> Path | None:
    """The shipped reduced model of exactly this full model (same space id), or None."""
    for path in sorted(SHIPPED.glob("*.npz")):
        try:
            if _meta(path).get("space_id") == full.space_id:
                return path
        except (OSError, KeyError, ValueError):
            continue
    return None


def load_rom(path, full: FingerModel) -> ReducedFinger:
    """The reduced model in ``path`` for this full model; one-line RomError if it is not one, is
    damaged, or was built from another mesh or configuration."""
    try:
        with np.load(path, allow_pickle=False) as f:
            meta = json.loads(str(f["meta"]))
            arrays = {k: f[k].copy() for k in ("phi", "G", "w", "mu", "lam")}
        if not isinstance(meta, dict):
            raise ValueError("its metadata is not a mapping")
    except (OSError, KeyError, ValueError) as exc:
        raise RomError(f"{path}: not a reduced finger model ({exc})") from None
    if meta.get("format") != "finger_rom/2":
        raise RomError(f"{path}: format {meta.get('format')!r}, expected 'finger_rom/2' (rebuild it with finger_rom)")
    if _digest(arrays) != meta.get("sha256"):
        raise RomError(f"{path}: its arrays do not match their sha256 (damaged file)")
    if meta.get("space_id") != full.space_id:
        raise RomError(f"{path}: built from another full model (id {meta.get('space_id')}, this one {full.space_id}: "
                       f"mesh, material, contact, damping or limits differ): rebuild it with finger_rom for these settings")
    if arrays["phi"].shape[0] != full.pattern.n_free:
        raise RomError(f"{path}: its basis has {arrays['phi'].shape[0]} dofs, the model {full.pattern.n_free}")
    report = meta.get("report") or {}
    return ReducedFinger(full, arrays["phi"], arrays["G"], arrays["w"], arrays["mu"], arrays["lam"],
                         RomReport(**report) if report else None)


def compare(full: FingerModel, rom: ReducedFinger, history) -> dict:
    """Tip-angle difference [deg] between the reduced and the full model along a pressure history, and their speeds."""
    out = {}
    for name, model in (("full", full), ("rom", rom)):
        state, theta = model.initial_state(), []
        t0 = time.perf_counter()
        for p in history:
            r = model.step(state, float(p))
            state = r.state
            theta.append(r.observation.tip_angle)
        out[name] = (np.degrees(theta), len(history) / (time.perf_counter() - t0))
    err = np.abs(out["rom"][0] - out["full"][0])
    return dict(max_deg=float(err.max()), mean_deg=float(err.mean()), range_deg=float(np.ptp(out["full"][0])),
                full_steps_per_s=out["full"][1], rom_steps_per_s=out["rom"][1])


def validation_history(p_max: float, dt: float, n: int = 200) -> np.ndarray:
    """A history unlike the training ones: a 0.7 Hz sine on a rising offset with a step half-way."""
    k = np.arange(n)
    return np.clip(0.4 * p_max + 0.35 * p_max * np.sin(2 * np.pi * 0.7 * k * dt) + 0.25 * p_max * (k > n // 2),
                   0.0, p_max)


def main(argv=None) -> int:
    """finger_rom: build a reduced model from the full one of a configuration, validate it, save it."""
    from .config import FingerConfig
    from .errors import ConfigError

    ap = argparse.ArgumentParser(prog="finger_rom", description=main.__doc__.split(":", 1)[1].strip())
    ap.add_argument("--out", type=Path, required=True, help="the .npz to write")
    ap.add_argument("--config", type=Path, help="a finger YAML (FingerConfig keys); default: the defaults")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a setting of the full model, e.g. mesh_order=2 (YAML values; repeatable)")
    ap.add_argument("--modes", type=int, default=30)
    ap.add_argument("--tolerance", type=float, default=1e-3, help="relative force error of the cubature")
    args = ap.parse_args(argv)
    import yaml

    try:
        data = yaml.safe_load(args.config.read_text()) if args.config else {}
        config = FingerConfig.from_dict(data)
        changes = {}
        for item in args.set:
            key, sep, value = item.partition("=")
            if not sep:
                raise ConfigError(f"--set {item!r}: expected KEY=VALUE")
            changes[key.strip()] = yaml.safe_load(value)
        config = config.replace(**changes, rom_file="")
        full = FingerModel(config)
        print(f"finger_rom: full model {full.mesh.n_nodes} nodes, order {config.mesh_order}, contact "
              f"{'on' if config.contact.enabled else 'off'}, {config.solver.scheme}; collecting snapshots", flush=True)
        rom = build_rom(full, args.modes, args.tolerance, progress=True)
        check = compare(full, rom, validation_history(config.limits.p_max, config.solver.dt))
        rom.save(args.out)
    except (FingerSimError, OSError, yaml.YAMLError) as exc:
        print(f"finger_rom: {exc}", file=sys.stderr)
        return 2
    r = rom.report
    print(f"finger_rom: {r.modes} modes (energy left out {r.energy_left_out:.2e}), {r.cubature_points} of "
          f"{r.quadrature_points} quadrature points, from {r.snapshots} snapshots in "
          f"{sum(r.seconds.values()):.0f} s")
    print(f"finger_rom: on the validation history the tip angle differs from the full model's by "
          f"{check['mean_deg']:.3f} deg on average, {check['max_deg']:.3f} deg at most (range {check['range_deg']:.1f} deg); "
          f"{check['rom_steps_per_s']:.0f} steps/s against {check['full_steps_per_s']:.0f}")
    print(f"finger_rom: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
