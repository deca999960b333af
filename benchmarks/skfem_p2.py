"""An independent quadratic-triangle (P2) scikit-fem reference of the plane-strain finger.

It shares nothing with ``finger_sim`` but the geometry's data (``FingerGeometry`` and its
outline) and the material-law functions of ``skfem_finger.py`` (``LAWS``: energy density,
first Piola stress and its derivative written for scikit-fem's quadrature arrays).

Discretisation
    Unknown: the displacement u in ``ElementVector(ElementTriP2())`` on a straight-sided
    ``MeshTri`` (the corner nodes); x = X + u, F = I + grad u, plane strain (out-of-plane
    stretch 1), every force times the section depth. Quadrature ``intorder=4`` by default
    (skfem's 6-point Dunavant rule, exact for polynomials of degree 4: grad u is linear on a
    P2 triangle, so |F|^2 and J = det F are quadratic and integrated exactly; only the
    logarithms of the Neo-Hookean law are not polynomial). Per-element Lame parameters by
    region (SOFT = 0, LIMITING = 1). Clamped base: both dofs of every node on x = 0 (corner
    and mid-side nodes).

Follower pressure on the curved walls
    Each chamber edge is the quadratic curve through its two vertices and its mid-side node,
    x(s) = sum_i N_i(s) x_i on s in [-1, 1] with N_a = s(s - 1)/2, N_m = 1 - s^2,
    N_b = s(s + 1)/2 (a, m, b = first vertex, mid-side node, second vertex). The pressure's
    work is p * depth * A(x) with the enclosed area A = sum over the loops' edges of
    (1/2) int (x dy - y dx) = (1/2) int_{-1}^{1} (x y' - y x') ds. The integrand is a
    quadratic times a linear polynomial (cubic in s), so the 3-point Gauss-Legendre rule used
    here is exact. A, dA/dx and the constant d2A/dx2 are all evaluated by that quadrature:

        dA/dx_i = (1/2) sum_q w_q (N_i y' - y N_i'),   dA/dy_i = (1/2) sum_q w_q (x N_i' - N_i x'),
        d2A/dx_i dy_j = (1/2) sum_q w_q (N_i N_j' - N_j N_i')   (d2A/dx dx = d2A/dy dy = 0),

    with no closed-form (cross-product) formula anywhere.

Solvers
    ``static_angle``: load continuation in small pressure increments (default 1.25 kPa), each
    level solved by Newton on the total potential Pi(x) = W(x) - p depth A(x) with an Armijo
    backtracking on Pi while far from the solution (else the full step, halved only to keep the
    Neo-Hookean elements uninverted at the quadrature points), started from a secant predictor
    through the two previous levels, to ||r_free|| <= rtol * ||f_p,free|| (rtol = 1e-10; or,
    below 1e3 rtol, once the residual stops halving: round-off). From rest the increments
    start at dp / 8 and double up to dp (the first kilopascal rotates the tip most).
    ``step``: backward Euler with Rayleigh damping alpha M + beta K(x_n), the incremental
    potential of ``skfem_finger.py``, and HRZ-lumped mass (the diagonal of each element's
    consistent P2 mass matrix, scaled to the element's mass: 3/57 of it at each corner and 16/57
    at each mid-side node of a straight-sided triangle). Linear solves: SuperLU
    (``scipy.sparse.linalg.splu`` in symmetric mode, MMD(A^T + A) ordering, diagonal pivots),
    with one step of iterative refinement.

Mesher
    ``p2_finger_mesh`` meshes the section with Triangle's 6-node ('o2') output, uniformly or
    graded towards the corner singularities (``GRADINGS`` and its docstring give the laws).
    ``p1_finger_mesh`` + a (m, 3) connectivity run the same code on linear triangles
    (``ElementTriP1``) as a cross-check against the main simulator's P1 figures.
"""
from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import triangle
from scipy.sparse.linalg import splu
from skfem import Basis, BilinearForm, ElementTriP1, ElementTriP2, ElementVector, Functional, LinearForm, MeshTri
from skfem.helpers import ddot, det, grad, identity

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from skfem_finger import LAWS, EnergyLineSearch  # noqa: E402


def _load_geometry():
    """finger_sim/geometry.py as a standalone module (it needs only numpy and triangle), so that
    this reference does not import the rest of the simulator package."""
    import importlib.util
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src", "finger_sim", "finger_sim", "geometry.py")
    spec = importlib.util.spec_from_file_location("_finger_geometry_for_skfem_p2", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up by name
    spec.loader.exec_module(mod)
    return mod


_geometry = _load_geometry()
FingerGeometry, _outline = _geometry.FingerGeometry, _geometry._outline

SOFT, LIMITING = 0, 1

# 3-point Gauss-Legendre on [-1, 1] and the quadratic edge shape functions (a, m, b) there
_GAUSS_S = np.array([-math.sqrt(0.6), 0.0, math.sqrt(0.6)])
_GAUSS_W = np.array([5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0])
_EDGE_N = np.stack([_GAUSS_S * (_GAUSS_S - 1.0) / 2.0, 1.0 - _GAUSS_S ** 2, _GAUSS_S * (_GAUSS_S + 1.0) / 2.0])  # (3 nodes, 3 q)
_EDGE_dN = np.stack([_GAUSS_S - 0.5, -2.0 * _GAUSS_S, _GAUSS_S + 0.5])
# straight 2-node edges of the P1 cross-check mode: N_a = (1 - s)/2, N_b = (1 + s)/2
_EDGE_N1 = np.stack([(1.0 - _GAUSS_S) / 2.0, (1.0 + _GAUSS_S) / 2.0])
_EDGE_dN1 = np.stack([np.full(3, -0.5), np.full(3, 0.5)])


def default_lame(young=0.55e6, poisson=0.45, limiting_ratio=30.0, limiting_poisson=0.3):
    """(mu_of_region, lam_of_region) of the project's defaults (config.py), plane strain = 3D Lame."""
    def lame(E, nu):
        return E / (2.0 * (1.0 + nu)), E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    m0, l0 = lame(young, poisson)
    m1, l1 = lame(young * limiting_ratio, limiting_poisson)
    return np.array([m0, m1]), np.array([l0, l1])


class SkfemP2Finger(EnergyLineSearch):
    """The clamped plane-strain finger on P2 triangles, with scikit-fem and SuperLU.

    nodes (n, 2): rest positions of all nodes, mid-side nodes included (straight edges: each
    mid-side node at its edge's midpoint). tri6 (m, 6): [v0, v1, v2, m01, m12, m20]. region (m,):
    SOFT / LIMITING. chamber_loops: per cavity, node indices vertex, mid-side, vertex, ... going
    counter-clockwise around it. clamped: node indices on x = 0. mu_of_region / lam_of_region:
    Lame parameters indexed by region id. depth: section depth [m].

    Cross-check mode: ``tri6`` of shape (m, 3) (corner nodes only, counter-clockwise) runs the
    same code with ``ElementVector(ElementTriP1())``; its chamber loops are then vertex-only and
    their straight edges use 2-node edge shape functions in the same Gauss quadrature.
    """

    def __init__(self, nodes, tri6, region, chamber_loops, clamped, mu_of_region, lam_of_region, depth,
                 law="neo_hookean", intorder=4, density=1070.0, rayleigh_mass=0.1, rayleigh_stiffness=0.01,
                 tip_nodes=None):
        nodes = np.asarray(nodes, float)
        tri6 = np.asarray(tri6, np.int64)
        region = np.asarray(region, np.int64)
        self.nodes, self.tri6, self.region = nodes, tri6, region
        self.depth = float(depth)
        self.law = law
        self.neo = law == "neo_hookean"
        self.intorder = intorder
        self.n_nodes = n = len(nodes)
        # ---- skfem mesh of the corners, P2 facet dofs for the mid-side nodes
        corners = np.unique(tri6[:, :3])
        vert_of_node = np.full(n, -1, np.int64)
        vert_of_node[corners] = np.arange(len(corners))
        t = vert_of_node[tri6[:, :3]]
        a = nodes[tri6[:, 1]] - nodes[tri6[:, 0]]
        b = nodes[tri6[:, 2]] - nodes[tri6[:, 0]]
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        if np.any(cross <= 0):
            raise ValueError("tri6 corners must be counter-clockwise")
        self.quadratic = tri6.shape[1] == 6
        if not self.quadratic and tri6.shape[1] != 3:
            raise ValueError("tri6 must have 6 (P2) or 3 (P1 cross-check) columns")
        scalar = ElementTriP2 if self.quadratic else ElementTriP1
        self.mesh = MeshTri(np.ascontiguousarray(nodes[corners].T), np.ascontiguousarray(t.T))
        self.basis = Basis(self.mesh, ElementVector(scalar()), intorder=intorder)
        self.n_dofs = self.basis.N
        dof = np.full((n, 2), -1, np.int64)
        dof[corners] = self.basis.nodal_dofs.T
        facets = self.mesh.facets  # (2, n_facets), sorted vertex pairs
        key = facets[0].astype(np.int64) * len(corners) + facets[1]
        order = np.argsort(key)
        for (i, j), k in (((0, 1), 3), ((1, 2), 4), ((2, 0), 5)) if self.quadratic else ():
            va, vb = np.minimum(t[:, i], t[:, j]), np.maximum(t[:, i], t[:, j])
            pos = np.searchsorted(key[order], va * len(corners) + vb)
            f = order[pos]
            if not np.all(key[f] == va * len(corners) + vb):
                raise ValueError("an element edge is not a skfem facet")
            mid = tri6[:, k]
            if not np.allclose(nodes[mid], 0.5 * (nodes[tri6[:, i]] + nodes[tri6[:, j]]), rtol=0, atol=1e-12 * np.ptp(nodes)):
                raise ValueError("mid-side nodes must lie at their edge midpoints (straight-sided mesh)")
            dof[mid] = self.basis.facet_dofs[:, f].T
        if np.any(dof < 0):
            raise ValueError("some nodes belong to no element")
        self.dof = dof  # dof of (node i, component k) is dof[i, k]
        self.X = np.zeros(self.n_dofs)
        self.X[dof] = nodes
        # ---- materials at the quadrature points
        nqp = self.basis.X.shape[-1]
        self.mu = np.repeat(np.asarray(mu_of_region, float)[region][:, None], nqp, axis=1)
        self.lam = np.repeat(np.asarray(lam_of_region, float)[region][:, None], nqp, axis=1)
        psi, P, dP = LAWS[law]
        dep = self.depth

        def F_of(w):
            return identity(w["u"].grad) + w["u"].grad

        @Functional
        def strain_energy(w):
            return dep * psi(F_of(w), w["mu"], w["lam"])

        @LinearForm
        def internal_force(v, w):
            return dep * ddot(P(F_of(w), w["mu"], w["lam"]), grad(v))

        @BilinearForm(nthreads=int(os.environ.get("SKFEM_P2_THREADS", "2")))
        def tangent(du, v, w):
            # C = dP/dF at the quadrature points, tabulated once per assembly from the law's dP
            # (four calls with the unit dF instead of one per pair of basis functions)
            C, G = self._C, grad(du)
            return dep * ddot(C[:, :, 0, 0] * G[0, 0] + C[:, :, 0, 1] * G[0, 1]
                              + C[:, :, 1, 0] * G[1, 0] + C[:, :, 1, 1] * G[1, 1], grad(v))

        self._dP = dP
        self._energy_form, self._force_form, self._tangent_form = strain_energy, internal_force, tangent
        self._C = None  # dP/dF (2, 2, 2, 2, elements, points) during a tangent assembly
        # ---- boundary conditions
        clamped = np.asarray(clamped, np.int64)
        self.clamped = clamped
        self.free = self.basis.complement_dofs(dof[clamped].ravel())
        # ---- HRZ-lumped mass
        self.density = float(density)
        sbasis = Basis(self.mesh, scalar(), intorder=intorder)
        dx = sbasis.dx  # (m, nqp) quadrature weights times |det J|
        diag = np.stack([np.sum(np.asarray(sbasis.basis[i][0]) ** 2 * dx, axis=1) for i in range(sbasis.Nbfun)])  # (6, m)
        elem_mass = density * self.depth * np.sum(dx, axis=1)
        lumped = diag * (elem_mass / diag.sum(axis=0))[None, :]
        node_mass_sdof = np.zeros(sbasis.N)
        np.add.at(node_mass_sdof, sbasis.element_dofs, lumped)
        # scalar P2 dofs: vertices then facets, same order as the vector basis' components
        self.mass = np.zeros(self.n_dofs)
        self.mass[self.basis.nodal_dofs] = node_mass_sdof[sbasis.nodal_dofs[0]][None, :].repeat(2, 0)
        if self.quadratic:
            self.mass[self.basis.facet_dofs] = node_mass_sdof[sbasis.facet_dofs[0]][None, :].repeat(2, 0)
        self.rayleigh_mass, self.rayleigh_stiffness = rayleigh_mass, rayleigh_stiffness
        # ---- pressure: the quadratic chamber edges (a, m, b) and the constant d2A/dx2
        edges = []
        for loop in chamber_loops:
            loop = np.asarray(loop, np.int64)
            if not self.quadratic:
                edges.append(np.stack([loop, np.roll(loop, -1)], axis=1))
                continue
            if len(loop) % 2:
                raise ValueError("a chamber loop must alternate vertex, mid-side node, ...")
            edges.append(np.stack([loop[0::2], loop[1::2], np.roll(loop[0::2], -1)], axis=1))
        self.chamber_loops = [np.asarray(l, np.int64) for l in chamber_loops]
        ke = 3 if self.quadratic else 2
        self._eN, self._edN = (_EDGE_N, _EDGE_dN) if self.quadratic else (_EDGE_N1, _EDGE_dN1)
        self.edges = np.concatenate(edges) if edges else np.zeros((0, ke), np.int64)
        B = 0.5 * np.einsum("q,iq,jq->ij", _GAUSS_W, self._eN, self._edN)
        B = B - B.T  # d2A/dx_i dy_j of one edge
        ex, ey = dof[self.edges, 0], dof[self.edges, 1]  # (E, ke)
        rows = np.concatenate([np.repeat(ex, ke, axis=1).ravel(), np.tile(ey, (1, ke)).ravel()])
        cols = np.concatenate([np.tile(ey, (1, ke)).ravel(), np.repeat(ex, ke, axis=1).ravel()])
        vals = np.concatenate([np.tile(B.ravel(), len(self.edges)), np.tile(B.ravel(), len(self.edges))])
        self.area_hessian = sp.coo_matrix((vals, (rows, cols)), shape=(self.n_dofs, self.n_dofs)).tocsr()
        # ---- tip face corners: bottom and top node on x = max
        if tip_nodes is None:
            L = nodes[:, 0].max()
            on_tip = np.flatnonzero(np.abs(nodes[:, 0] - L) < 1e-9 * L)
            tip_nodes = (on_tip[np.argmin(nodes[on_tip, 1])], on_tip[np.argmax(nodes[on_tip, 1])])
        self.tip_bottom, self.tip_top = int(tip_nodes[0]), int(tip_nodes[1])
        self.rest_tip_dir = nodes[self.tip_top] - nodes[self.tip_bottom]
        volume = np.sum(dx, axis=1) * self.depth
        self.energy_resolution = 1e4 * np.finfo(float).eps * float(np.sum(volume * (np.asarray(mu_of_region)[region] + np.asarray(lam_of_region)[region])))
        self.stats = dict(assemblies=0, solves=0, t_assemble=0.0, t_solve=0.0)
        self.reset()

    @classmethod
    def from_mesh(cls, mesh: "P2Mesh", law="neo_hookean", mu_of_region=None, lam_of_region=None, **kwargs):
        if mu_of_region is None:
            mu_of_region, lam_of_region = default_lame()
        return cls(mesh.nodes, mesh.tri6, mesh.region, mesh.chamber_loops, mesh.clamped, mu_of_region,
                   lam_of_region, mesh.depth, law=law, tip_nodes=mesh.tip_corners, **kwargs)

    # ---- state ----------------------------------------------------------------------------
    def reset(self):
        self.x = self.X.copy()
        self.v = np.zeros(self.n_dofs)
        self.pressure = 0.0
        self.time = 0.0
        self.iterations = 0
        return self.tip_angle()

    def positions(self, x=None) -> np.ndarray:
        return (self.x if x is None else x)[self.dof]

    def tip_angle(self, x=None) -> float:
        """Clockwise rotation [rad] of the tip face (bottom corner to top corner) from rest."""
        xy = self.positions(x)
        d = xy[self.tip_top] - xy[self.tip_bottom]
        d0 = self.rest_tip_dir
        return -math.atan2(d0[0] * d[1] - d0[1] * d[0], d0 @ d)

    # ---- physics --------------------------------------------------------------------------
    def _fields(self, x):
        return dict(u=self.basis.interpolate(x - self.X), mu=self.mu, lam=self.lam)

    def _F(self, x):
        G = self.basis.interpolate(x - self.X).grad
        return identity(G) + G

    def min_J(self, x=None) -> float:
        """Smallest det F at the quadrature points."""
        return float(det(self._F(self.x if x is None else x)).min())

    def strain_energy(self, x) -> float:
        if self.neo and not self.min_J(x) > 0.0:
            return math.inf
        return float(self._energy_form.assemble(self.basis, **self._fields(x)))

    def internal_force(self, x):
        return self._force_form.assemble(self.basis, **self._fields(x))

    def stiffness(self, x):
        t0 = time.perf_counter()
        w = self._fields(x)
        F = identity(w["u"].grad) + w["u"].grad
        C = np.empty((2, 2) + F.shape)
        for k in range(2):
            for l in range(2):
                E = np.zeros_like(F)
                E[k, l] = 1.0
                C[:, :, k, l] = self._dP(F, E, self.mu, self.lam)
        self._C = C
        K = self._tangent_form.assemble(self.basis, **w).tocsr()
        self._C = None
        self.stats["assemblies"] += 1
        self.stats["t_assemble"] += time.perf_counter() - t0
        return K

    def _edge_geometry(self, x):
        xy = x[self.dof][self.edges]  # (E, 3 nodes, 2)
        pq = np.einsum("ekd,kq->eqd", xy, self._eN)  # positions at the Gauss points
        tq = np.einsum("ekd,kq->eqd", xy, self._edN)  # d/ds
        return pq, tq

    def chamber_area(self, x=None) -> float:
        """A(x) = sum of (1/2) int (x dy - y dx) over the quadratic chamber edges [m^2], 3-point Gauss."""
        pq, tq = self._edge_geometry(self.x if x is None else x)
        return 0.5 * float(np.sum(_GAUSS_W[None, :] * (pq[..., 0] * tq[..., 1] - pq[..., 1] * tq[..., 0])))

    def chamber_areas(self, x=None) -> np.ndarray:
        """The enclosed area of each loop separately [m^2]."""
        pq, tq = self._edge_geometry(self.X if x is None else x)
        per_edge = 0.5 * np.sum(_GAUSS_W[None, :] * (pq[..., 0] * tq[..., 1] - pq[..., 1] * tq[..., 0]), axis=1)
        counts = [len(l) // (2 if self.quadratic else 1) for l in self.chamber_loops]
        return np.array([s.sum() for s in np.split(per_edge, np.cumsum(counts)[:-1])])

    def area_gradient(self, x) -> np.ndarray:
        """dA/dx by the same 3-point Gauss rule."""
        pq, tq = self._edge_geometry(x)
        w = 0.5 * _GAUSS_W
        N, dN = self._eN, self._edN
        gx = np.einsum("q,kq,eq->ek", w, N, tq[..., 1]) - np.einsum("q,kq,eq->ek", w, dN, pq[..., 1])
        gy = np.einsum("q,kq,eq->ek", w, dN, pq[..., 0]) - np.einsum("q,kq,eq->ek", w, N, tq[..., 0])
        g = np.zeros(self.n_dofs)
        np.add.at(g, self.dof[self.edges, 0], gx)
        np.add.at(g, self.dof[self.edges, 1], gy)
        return g

    def pressure_force(self, x, p):
        return p * self.depth * self.area_gradient(x)

    def _solve(self, A, b):
        t0 = time.perf_counter()
        A = A.tocsc()
        # symmetric mode: diagonal pivots and the MMD(A^T + A) ordering (the matrices are symmetric)
        lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
        du = lu.solve(b)
        du += lu.solve(b - A @ du)  # one step of iterative refinement (graded meshes: cond ~ 1e8)
        self.stats["solves"] += 1
        self.stats["t_solve"] += time.perf_counter() - t0
        return du

    # ---- statics --------------------------------------------------------------------------
    def equilibrium(self, p, x0=None, rtol=1e-10, max_iterations=30):
        """Newton on Pi(x) = W(x) - p depth A(x) from x0; returns (x, iterations, relative residual)."""
        x = (self.x if x0 is None else x0).copy()
        fr = self.free
        K_p = (-p * self.depth) * self.area_hessian
        ref = None
        best = math.inf

        def potential(y):
            W = self.strain_energy(y)
            return W - p * self.depth * self.chamber_area(y) if np.isfinite(W) else math.inf

        rel = math.inf
        for it in range(max_iterations + 1):
            f_p = self.pressure_force(x, p)
            r = (self.internal_force(x) - f_p)[fr]
            if ref is None:
                ref = max(np.linalg.norm(f_p[fr]), 1e-300)
            rnorm = float(np.linalg.norm(r))
            if not np.isfinite(rnorm):
                raise RuntimeError(f"non-finite residual at p = {p:.6g} Pa")
            rel = rnorm / ref
            if rel <= rtol:
                return x, it, rel
            if it == max_iterations:
                break
            if rel < 1e3 * rtol and rnorm >= 0.5 * best:
                # round-off floor: the residual no longer halves near the tolerance
                return x, it, rel
            best = min(best, rnorm)
            A = (self.stiffness(x) + K_p)[fr][:, fr]
            du = self._solve(A, -r)
            x = self._line_search(x, du, r, potential, far=rel > 1e-3)
            if x is None:
                raise RuntimeError(f"no Newton step reduces the potential at p = {p:.6g} Pa")
        raise RuntimeError(f"Newton did not converge at p = {p:.6g} Pa: relative residual {rel:.3g}")

    def static_angle(self, p, dp=1250.0, rtol=1e-10, record=None, first=None, verbose=False):
        """Static tip angle [rad] at pressure p [Pa] and the smallest J at the quadrature points.

        Load continuation from rest through the levels dp, 2 dp, ..., p (and the pressures in
        ``record``, whose (p, theta, min J, Newton iterations, relative residual) are kept in
        ``self.history``). From rest the increments start at ``first`` (default dp / 8: the
        first steps rotate the tip most) and double after each level solved in <= 8 Newton
        iterations, up to dp; a level whose Newton fails is retried with half the increment.
        Each level starts from the secant predictor through the two previous solutions."""
        targets = set(np.round(np.linspace(0.0, p, int(math.ceil(p / dp - 1e-9)) + 1)[1:], 9))
        if record:
            targets |= {float(q) for q in record if 0 < q <= p}
        targets = sorted(targets)
        inc = dp / 8.0 if first is None else float(first)
        x_prev, p_prev = self.X.copy(), 0.0
        x, p_cur = self.X.copy(), 0.0
        self.history, self.path = [], []
        its_total = 0
        k = 0
        while k < len(targets):
            q = min(targets[k], p_cur + inc)
            if targets[k] - q < 1e-6 * dp:
                q = targets[k]
            guess = x + (x - x_prev) * ((q - p_cur) / (p_cur - p_prev)) if p_cur > 0 else x
            if self.neo and not self.min_J(guess) > 0:
                guess = x
            try:
                x_new, its, rel = self.equilibrium(q, guess, rtol=rtol, max_iterations=30)
            except RuntimeError:
                if inc < dp / 1024:
                    raise
                inc *= 0.5
                continue
            its_total += its
            x_prev, p_prev, x, p_cur = x, p_cur, x_new, q
            self.path.append((q, its))
            if its <= 8:
                inc = min(2.0 * inc, dp)
            if q == targets[k]:
                th, mj = self.tip_angle(x), self.min_J(x)
                self.history.append((q, th, mj, its, rel))
                k += 1
                if verbose:
                    print(f"  p = {q / 1e3:7.3f} kPa  theta = {math.degrees(th):9.4f} deg  min J = {mj:.4f}  "
                          f"Newton {its}  rel. residual {rel:.2e}", flush=True)
        self.x, self.v, self.pressure = x, np.zeros(self.n_dofs), p
        self.iterations = its_total
        return self.tip_angle(x), self.min_J(x)

    # ---- dynamics -------------------------------------------------------------------------
    def step(self, p, dt=0.05, substeps=1, rtol=1e-6, atol=1e-9, max_iterations=25):
        """Advance dt [s] at chamber pressure p [Pa] by `substeps` backward-Euler steps; tip angle."""
        h = dt / substeps
        x, v, its = self.x, self.v, 0
        for _ in range(substeps):
            x_new, k = self._implicit_euler(x, v, float(p), h, rtol, atol, max_iterations)
            v = (x_new - x) / h
            x = x_new
            its += k
        self.x, self.v, self.pressure = x, v, float(p)
        self.time += dt
        self.iterations = its
        return self.tip_angle()

    def _implicit_euler(self, x_n, v_n, p, h, rtol, atol, max_iterations):
        """Newton on E(x) = |dx|^2_M (1/h^2 + alpha/h)/2 - dx.M v_n/h + dx.K(x_n) dx beta/(2h)
        + W(x) - p depth A(x), dx = x - x_n."""
        alpha, beta = self.rayleigh_mass, self.rayleigh_stiffness
        fr = self.free
        M_coef = self.mass * (1.0 / h ** 2 + alpha / h)
        inertia_rhs = self.mass * v_n / h
        K_p = (-p * self.depth) * self.area_hessian
        K_damp = (beta / h) * self.stiffness(x_n)
        x = x_n + h * v_n
        if self.neo and not self.min_J(x) > 0.0:
            x = x_n.copy()

        def potential(y):
            W = self.strain_energy(y)
            if not np.isfinite(W):
                return math.inf
            dx = y - x_n
            return (0.5 * np.dot(M_coef * dx, dx) - np.dot(inertia_rhs, dx) + W
                    - p * self.depth * self.chamber_area(y) + 0.5 * np.dot(dx, K_damp @ dx))

        ref = None
        for it in range(1, max_iterations + 1):
            f_p = self.pressure_force(x, p)
            dx = x - x_n
            r = (M_coef * dx - inertia_rhs + self.internal_force(x) - f_p + K_damp @ dx)[fr]
            if ref is None:
                ref = max(np.linalg.norm(f_p[fr]), np.linalg.norm(inertia_rhs[fr]), atol)
            rnorm = np.linalg.norm(r)
            if rnorm <= atol or rnorm <= rtol * ref:
                return x, it - 1
            A = (sp.diags(M_coef) + K_damp + self.stiffness(x) + K_p).tocsr()[fr][:, fr]
            du = self._solve(A, -r)
            x = self._line_search(x, du, r, potential, far=rnorm > 1e-3 * ref)
            if x is None:
                raise RuntimeError(f"no Newton step reduces the energy at p = {p:.6g} Pa")
        raise RuntimeError(f"Newton did not converge in {max_iterations} iterations at p = {p:.6g} Pa")


# ============================================================================ the P2 mesher

@dataclass
class P2Mesh:
    nodes: np.ndarray
    """(n, 2), mid-side nodes included."""
    tri6: np.ndarray
    """(m, 6) [v0, v1, v2, m01, m12, m20], corners counter-clockwise."""
    region: np.ndarray
    chamber_loops: list
    """Per chamber: vertex, mid-side, vertex, ... counter-clockwise around the cavity."""
    clamped: np.ndarray
    tip_corners: tuple
    """(bottom, top) corner nodes of the tip face."""
    depth: float
    info: dict = field(default_factory=dict)

    @property
    def n_nodes(self):
        return len(self.nodes)


_OUTER, _INTERFACE, _CHAMBER0 = 1, 2, 10


def singular_points(g: FingerGeometry) -> np.ndarray:
    """The points the graded mesh refines towards: the re-entrant (270 deg) corners at the
    bottoms of the slits and at the chamber corners, plus the corners of the clamped face and
    the ends of the limiting-layer interface (clamp-free corners, bimaterial free edge)."""
    pts = []
    for i in range(1, g.n_chambers):
        x_box = g.base_length + i * g.pitch
        pts += [(x_box, g.spine), (x_box - g.slit_width, g.spine)]
    for i in range(g.n_chambers):
        x0, y0, x1, y1 = g.chamber_rect(i)
        pts += [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    pts += [(0.0, 0.0), (0.0, g.limiting_layer), (0.0, g.height), (g.length, g.limiting_layer)]
    return np.array(pts)


def _pslg(g: FingerGeometry):
    outline = _outline(g)
    yl = g.limiting_layer
    outline = [outline[0], outline[1], (g.length, yl)] + outline[2:] + [(0.0, yl)]
    vertices, segments, markers = list(outline), [], []
    for k in range(len(outline)):
        segments.append((k, (k + 1) % len(outline)))
        markers.append(_OUTER)
    segments.append((len(outline) - 1, 2))  # the interface (0, yl) -> (length, yl)
    markers.append(_INTERFACE)
    holes = []
    for i in range(g.n_chambers):
        x0, y0, x1, y1 = g.chamber_rect(i)
        s = len(vertices)
        vertices += [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for k in range(4):
            segments.append((s + k, s + (k + 1) % 4))
            markers.append(_CHAMBER0 + i)
        holes.append(((x0 + x1) / 2, (y0 + y1) / 2))
    return dict(vertices=np.array(vertices, float), segments=np.array(segments),
                segment_markers=np.array(markers, np.int32)[:, None], holes=np.array(holes),
                regions=np.array([[g.length / 2, yl / 2, LIMITING, 0.0],
                                  [g.length / 2, (yl + g.spine) / 2, SOFT, 0.0]]))


def _solid_area(g):
    p = np.array(_outline(g))
    a = 0.5 * float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(np.roll(p[:, 0], -1), p[:, 1]))
    return a - sum((r[2] - r[0]) * (r[3] - r[1]) for r in map(g.chamber_rect, range(g.n_chambers)))


GRADINGS = {
    # geometric grading: element size proportional to the distance d from the nearest corner
    # (h = h0 d / R within R of it) down to the floor h0 * floor
    "geometric": dict(R=2.0e-3, gamma=1.0, floor=1.0 / 50.0, distance="centroid"),
    # Babuska-type power grading h = h0 (d / R)^0.75 (gamma = 1 - mu with mu = 0.25 ~ lambda / 2,
    # lambda ~ 0.54 the exponent of a 270 deg traction-free corner), no floor: the corner
    # elements stop shrinking where their centroid distance meets the law (h_min ~ h0^4 / R^3)
    "power": dict(R=2.0e-3, gamma=0.75, floor=0.0, distance="centroid"),
}
"""The grading laws of ``p2_finger_mesh``: per-triangle area bound a0 * clip(d / R, floor, 1)^(2 gamma)."""


def _grade(out, pts, a0, min_angle, R, gamma, floor, distance, passes=40):
    """Refine a corner-node mesh with Triangle ('r' + per-triangle area bounds) towards pts
    until every triangle meets a0 * clip(d / R, floor, 1)^(2 gamma) (at most `passes` passes)."""
    for _ in range(passes):
        v, t = out["vertices"], out["triangles"]
        if distance == "centroid":
            c = v[t].mean(axis=1)
            d = np.min(np.linalg.norm(c[:, None, :] - pts[None, :, :], axis=2), axis=1)
        else:
            dv = np.min(np.linalg.norm(v[:, None, :] - pts[None, :, :], axis=2), axis=1)
            d = dv[t].min(axis=1)
        bound = a0 * np.clip(d / R, floor, 1.0) ** (2.0 * gamma)
        e1, e2 = v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        if np.all(area <= 1.05 * bound):
            break
        # at most a quarter of its area per pass: Triangle applies a triangle's bound to all of
        # it, so a corner triangle asked for the floor at once would be filled with floor-sized
        # elements; quartering lets the bounds follow the distances as the mesh refines
        src = dict(vertices=v, triangles=t, segments=out["segments"], segment_markers=out["segment_markers"],
                   triangle_attributes=out["triangle_attributes"], triangle_max_area=np.maximum(bound, 0.25 * area),
                   holes=out.get("holes", np.zeros((0, 2))))
        out = triangle.triangulate(src, f"rpq{min_angle:g}aAQ")
    return out


def p2_finger_mesh(target_nodes, min_angle=30.0, graded=False, geometry: FingerGeometry | None = None,
                   a0=None, grading="power", points=None, **grading_overrides) -> P2Mesh:
    """Mesh the finger section with 6-node triangles (Triangle's 'o2'), about target_nodes nodes in all.

    PSLG as geometry.build_mesh: the outline with the slits, the limiting-layer interface
    segment, the seven chamber rectangles as holes, two regions. Uniform: one quality pass
    'pq<min_angle>Aa<a0>', a0 the area bound. Graded (``graded=True``): that mesh is refined by
    repeated Triangle passes 'rpq<min_angle>aA' with the per-triangle area bound

        a(d) = a0 * clip(d / R, floor, 1)^(2 gamma)     (element size h(d) = h0 clip(d/R, floor, 1)^gamma)

    d the distance of the triangle to the nearest of ``singular_points`` (the 40 re-entrant
    corners and 4 clamp / interface corners), until every triangle meets its bound. The law is
    ``GRADINGS[grading]`` (keys R, gamma, floor, distance; each may be overridden by keyword):
    'power' (default): R = 2 mm, gamma = 0.75, no floor (Babuska's grading; the corner elements
    stop shrinking near h0^4 / R^3); 'geometric': R = 2 mm, gamma = 1, floor = 1/50: elements
    of size h0 d / R, the corner elements h0 / 50 (about 20k nodes at h0 = 1.5 mm: use it with
    a given a0 and floor, as p2_reference.py's corner study does, rather than a node target). d is measured from the triangle's centroid
    (``distance="vertex"``: from its nearest vertex). A pass refines a triangle to at most a
    quarter of its area, so that the bounds follow the distances as the mesh refines. The 6-node triangles come
    from a last 'rpo2Y' pass that adds no vertex. a0 (unless given) is corrected until the node
    count is within 3 % of target_nodes.
    """
    g = geometry or FingerGeometry()
    pslg = _pslg(g)
    pts = singular_points(g) if points is None else np.asarray(points, float)
    fixed = a0 is not None
    law = dict(GRADINGS[grading], **grading_overrides)
    # nodes ~ 2 * triangles for P2 (one vertex per two triangles plus 3/2 edges per triangle)
    a0 = _solid_area(g) / (0.5 * target_nodes) if a0 is None else float(a0)
    for _ in range(20):
        out = triangle.triangulate(pslg, f"pq{min_angle:g}Aa{a0:.15f}Q")
        if graded:
            out = _grade(out, pts, a0, min_angle, **law)
        n_est = len(out["vertices"]) + _n_edges(out["triangles"])
        if fixed or abs(n_est - target_nodes) <= 0.03 * target_nodes:
            break
        a0 *= (n_est / target_nodes) ** (1.0 if not graded else 1.15)
    out2 = triangle.triangulate(dict(vertices=out["vertices"], triangles=out["triangles"], segments=out["segments"],
                                     segment_markers=out["segment_markers"],
                                     triangle_attributes=out["triangle_attributes"],
                                     holes=out.get("holes", np.zeros((0, 2)))), "rpo2AQY")
    nodes = np.asarray(out2["vertices"], float)
    t6 = np.asarray(out2["triangles"], np.int64)
    if len(out2["vertices"]) != len(out["vertices"]) + _n_edges(out["triangles"]):
        raise RuntimeError("the o2 pass changed the mesh")
    region = np.asarray(out2["triangle_attributes"][:, 0]).round().astype(np.int64)
    # Triangle's 6-node order: corners, then the nodes opposite corners 0, 1, 2 = [m12, m20, m01]
    tri6 = t6[:, [0, 1, 2, 5, 3, 4]]
    a = nodes[tri6[:, 1]] - nodes[tri6[:, 0]]
    b = nodes[tri6[:, 2]] - nodes[tri6[:, 0]]
    flip = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] < 0  # reverse: [v0, v2, v1, m20, m12, m01]
    tri6[flip] = tri6[flip][:, [0, 2, 1, 5, 4, 3]]
    # mid-side node of each edge
    mid = {}
    for (i, j), k in (((0, 1), 3), ((1, 2), 4), ((2, 0), 5)):
        for va, vb, m in zip(tri6[:, i], tri6[:, j], tri6[:, k]):
            mid[(min(va, vb), max(va, vb))] = m
    seg = np.asarray(out2["segments"], np.int64)
    smark = np.asarray(out2["segment_markers"]).ravel()
    loops = []
    for i in range(g.n_chambers):
        vloop = _geometry._loop(seg[smark == _CHAMBER0 + i], nodes)
        full = []
        for a_, b_ in zip(vloop, np.roll(vloop, -1)):
            full += [a_, mid[(min(a_, b_), max(a_, b_))]]
        loops.append(np.array(full, np.int64))
    tol = 1e-9 * g.length
    clamped = np.flatnonzero(np.abs(nodes[:, 0]) < tol)
    tip = np.flatnonzero(np.abs(nodes[:, 0] - g.length) < tol)
    tip_corners = (int(tip[np.argmin(nodes[tip, 1])]), int(tip[np.argmax(nodes[tip, 1])]))
    e1, e2 = nodes[tri6[:, 1]] - nodes[tri6[:, 0]], nodes[tri6[:, 2]] - nodes[tri6[:, 0]]
    h = np.sqrt(np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) * 2.0 / math.sqrt(3.0))
    info = dict(target_nodes=target_nodes, graded=graded, grading=dict(law, name=grading) if graded else None,
                min_angle=min_angle, n_nodes=len(nodes),
                n_triangles=len(tri6), n_vertices=len(out["vertices"]), a0=a0, h_min=float(h.min()),
                h_max=float(h.max()))
    return P2Mesh(nodes, tri6, region, loops, clamped, tip_corners, g.depth, info)


def p1_finger_mesh(target_nodes, min_angle=30.0, geometry: FingerGeometry | None = None) -> P2Mesh:
    """The main simulator's linear-triangle mesh (``geometry.build_mesh``), for the P1 cross-check
    mode: ``tri6`` holds the 3 corners and the chamber loops only vertices."""
    g = geometry or FingerGeometry()
    m = _geometry.build_mesh(g, target_nodes, min_angle)
    tip = (int(m.tip_face[0]), int(m.tip_face[-1]))
    return P2Mesh(m.nodes, m.triangles, m.region, list(m.chambers), m.clamped, tip, g.depth,
                  dict(m.info, h_min=float("nan"), h_max=float("nan")))


def _n_edges(t):
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    return len(np.unique(e[:, 0].astype(np.int64) * (t.max() + 1) + e[:, 1]))
