"""Building a reduced model offline: snapshots of the full model, the POD basis, the cubature."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
import numpy as np
from scipy.optimize import nnls

from .errors import FingerSimError
from .model import FingerModel
from .rom_kernels import point_force_columns


class RomError(FingerSimError, ValueError):
    """A reduced model that cannot be built or used (bad settings, a file of another model)."""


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


def fit_reduced_model(full: FingerModel, modes: int = 30, tolerance: float = 1e-3, histories=None,
                      max_snapshots: int = 200, max_points: int = 2000, progress: bool = False):
    """Run the full model on ``histories`` (default ``training_pressures``), fit the basis and the
    cubature: (Phi, G, w, mu, lam, report), what ReducedFinger is made of (rom.build_rom)."""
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
    return phi, G[chosen], w[chosen] * xi, mu[chosen], lam[chosen], report

