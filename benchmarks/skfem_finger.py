"""A straightforward scikit-fem + scipy implementation of the finger model: the baseline.

It shares only data with ``finger_sim`` (the mesh, the configuration, the per-element Lame
parameters and the lumped node masses of a ``FingerModel``); the physics is written again
here as scikit-fem weak forms (internal force and tangent of both material laws), the
follower pressure with numpy / scipy.sparse, and the backward-Euler Newton loop of
``FingerModel._implicit_euler`` with ``scipy.sparse.linalg.spsolve`` for every linear solve.
The Newton steps are kept by the same line search: an Armijo backtracking on the incremental
potential (strain energy as a scikit-fem Functional, the inertia, damping, pressure and gravity
terms with numpy / scipy) while far from the solution, else halving only to keep the
Neo-Hookean elements uninverted.

Unknown: the displacement u of the P1 vector basis, x = X + u, F = I + grad u (plane strain,
out-of-plane stretch 1). All forces are multiplied by the section depth.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve
from skfem import Basis, BilinearForm, ElementTriP1, ElementVector, Functional, LinearForm, MeshTri
from skfem.helpers import ddot, det, grad, identity, inv, transpose

# ---- material laws on arrays of F with shape (2, 2, n_elements, n_quadrature_points) ------


def deformation_gradient(w):
    """F = I + grad u of the current displacement passed as w['u']."""
    return identity(w["u"].grad) + w["u"].grad


def _mm(A, B):
    return np.einsum("ij...,jk...->ik...", A, B)


def _polar_rotation(F):
    """R and dR/dphi of the 2D polar decomposition F = R S, and r = tr(R^T F)."""
    a = F[0, 0] + F[1, 1]
    b = F[1, 0] - F[0, 1]
    r = np.sqrt(a * a + b * b)
    c, s = a / r, b / r
    R = np.array([[c, -s], [s, c]])
    Rp = np.array([[-s, -c], [c, -s]])
    return R, Rp, r


def neo_hookean_psi(F, mu, lam):
    """psi = mu/2 (I1 - 3) - mu ln J + lam/2 (ln J)^2, I1 = |F|^2 + 1 (plane strain); needs J > 0."""
    lnJ = np.log(det(F))
    return 0.5 * mu * (ddot(F, F) - 2.0) - mu * lnJ + 0.5 * lam * lnJ ** 2


def neo_hookean_P(F, mu, lam):
    """P = mu F + (lam ln J - mu) F^-T."""
    FinvT = transpose(inv(F))
    lnJ = np.log(det(F))
    return mu * F + (lam * lnJ - mu) * FinvT


def neo_hookean_dP(F, dF, mu, lam):
    """dP = mu dF + lam (F^-T : dF) F^-T - (lam ln J - mu) F^-T dF^T F^-T."""
    FinvT = transpose(inv(F))
    lnJ = np.log(det(F))
    return mu * dF + lam * ddot(FinvT, dF) * FinvT - (lam * lnJ - mu) * _mm(_mm(FinvT, transpose(dF)), FinvT)


def corotational_psi(F, mu, lam):
    """psi = mu |S - I|^2 + lam/2 tr(S - I)^2 with F = R S: |S - I| = |F - R|, tr S = tr(R^T F)."""
    R, _, r = _polar_rotation(F)
    D = F - R
    return mu * ddot(D, D) + 0.5 * lam * (r - 2.0) ** 2


def corotational_P(F, mu, lam):
    """psi = mu |S - I|^2 + lam/2 tr(S - I)^2  ->  P = 2 mu (F - R) + lam (tr(R^T F) - 2) R."""
    R, _, r = _polar_rotation(F)
    return 2.0 * mu * (F - R) + lam * (r - 2.0) * R


def corotational_dP(F, dF, mu, lam):
    """dP = 2 mu dF + lam (R : dF) R + (lam (r - 2) - 2 mu) / r (R' : dF) R'.

    With phi the polar angle, dphi = (R' : dF) / r and d(tr(R^T F)) = R : dF (R' : F = 0).
    """
    R, Rp, r = _polar_rotation(F)
    return 2.0 * mu * dF + lam * ddot(R, dF) * R + (lam * (r - 2.0) - 2.0 * mu) / r * ddot(Rp, dF) * Rp


LAWS = {
    "neo_hookean": (neo_hookean_psi, neo_hookean_P, neo_hookean_dP),
    "corotational": (corotational_psi, corotational_P, corotational_dP),
}


class EnergyLineSearch:
    """The Newton line search both scikit-fem baselines share; needs ``free``, ``neo``, ``min_J`` and
    ``energy_resolution`` on the solver."""

    def _line_search(self, x, du, r, potential, far):
        """x + t du, t = 1, 1/2, ... (30 tries): Armijo decrease of E when far from the solution
        and the expected decrease is above E's round-off; otherwise (or if Armijo never passes)
        the full step, halved only to keep Neo-Hookean elements uninverted."""
        slope = float(np.dot(r, du))
        if far and -slope > self.energy_resolution:
            E0 = potential(x)
            t = 1.0
            for _ in range(30):
                trial = x.copy()
                trial[self.free] += t * du
                if potential(trial) <= E0 + 1e-4 * t * slope:
                    return trial
                t *= 0.5
        t = 1.0
        for _ in range(30):
            trial = x.copy()
            trial[self.free] += t * du
            if not self.neo or self.min_J(trial) > 0.0:
                return trial
            t *= 0.5
        return None


class SkfemFinger(EnergyLineSearch):
    """The finger of a ``finger_sim.model.FingerModel``, simulated with scikit-fem and spsolve."""

    def __init__(self, model):
        self.model = model
        c = self.config = model.config
        m = model.mesh
        self.depth = c.geometry.depth
        self.mesh = MeshTri(np.ascontiguousarray(m.nodes.T, dtype=float),
                            np.ascontiguousarray(m.triangles.T, dtype=np.int64))
        self.basis = Basis(self.mesh, ElementVector(ElementTriP1()), intorder=1)
        nqp = self.basis.X.shape[-1]
        # per-element Lame parameters as fields at the quadrature points
        self.mu = np.repeat(np.asarray(model.elements.mu, float)[:, None], nqp, axis=1)
        self.lam = np.repeat(np.asarray(model.elements.lam, float)[:, None], nqp, axis=1)
        # the energy differences below this are round-off (element terms cancel to ~eps * sum V mu)
        areas = 0.5 * np.abs(np.linalg.det(np.stack([model.mesh.nodes[model.mesh.triangles[:, 1]] - model.mesh.nodes[model.mesh.triangles[:, 0]],
                                                      model.mesh.nodes[model.mesh.triangles[:, 2]] - model.mesh.nodes[model.mesh.triangles[:, 0]]], axis=2)))
        volume = areas * model.config.geometry.depth
        self.energy_resolution = 1e4 * np.finfo(float).eps * float(np.sum(volume * (model.elements.mu + model.elements.lam)))
        psi, P, dP = LAWS[c.material.law]
        depth = self.depth

        @Functional
        def strain_energy(w):
            return depth * psi(deformation_gradient(w), w["mu"], w["lam"])

        @LinearForm
        def internal_force(v, w):
            return depth * ddot(P(deformation_gradient(w), w["mu"], w["lam"]), grad(v))

        @BilinearForm
        def tangent(du, v, w):
            return depth * ddot(dP(deformation_gradient(w), grad(du), w["mu"], w["lam"]), grad(v))

        self._energy_form, self._force_form, self._tangent_form = strain_energy, internal_force, tangent
        self.neo = c.material.law == "neo_hookean"
        self.n_nodes = m.n_nodes
        self.n_dofs = self.basis.N
        # dof of (node i, component k) is nodal_dofs[k, i]
        self.dof = np.ascontiguousarray(self.basis.nodal_dofs.T)  # (n, 2)
        self.X = np.zeros(self.n_dofs)
        self.X[self.dof] = m.nodes
        clamped_dofs = self.dof[m.clamped].ravel()
        self.free = self.basis.complement_dofs(clamped_dofs)
        mass = np.zeros(self.n_dofs)
        mass[self.dof] = np.asarray(model.node_mass)[:, None]
        self.mass = mass
        self.f_grav = np.zeros(self.n_dofs)
        self.f_grav[self.dof] = np.asarray(model.node_mass)[:, None] * np.asarray(c.gravity)[None, :]
        # pressure: loops, and the constant d2A/dx2 of all the loops together
        self.loops = [np.asarray(loop, np.int64) for loop in m.chambers]
        rows, cols, vals = [], [], []
        for loop in self.loops:
            a, b = loop, np.roll(loop, -1)
            # the edge term (x_a y_b - x_b y_a) / 2 of the shoelace area
            for r, cc, val in ((self.dof[a, 0], self.dof[b, 1], 0.5), (self.dof[b, 0], self.dof[a, 1], -0.5)):
                rows += [r, cc]
                cols += [cc, r]
                vals += [np.full(len(loop), val)] * 2
        self.area_hessian = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                          shape=(self.n_dofs, self.n_dofs)).tocsr()
        self.tip_bottom, self.tip_top = int(m.tip_face[0]), int(m.tip_face[-1])
        self.rest_tip_dir = m.nodes[self.tip_top] - m.nodes[self.tip_bottom]
        self.iterations = 0
        """Newton iterations (linear solves) of the last step, summed over its substeps."""
        self.total_iterations = 0
        self.reset()

    # ---- state ----------------------------------------------------------------------------
    def reset(self):
        self.x = self.X.copy()
        self.v = np.zeros(self.n_dofs)
        self.pressure = 0.0
        self.time = 0.0
        self.iterations = 0
        self.total_iterations = 0
        return self.tip_angle()

    def positions(self) -> np.ndarray:
        """(n, 2) current node positions."""
        return self.x[self.dof]

    def tip_angle(self, x=None) -> float:
        """Clockwise rotation of the tip face (bottom node to top node) from its rest direction."""
        xy = (self.x if x is None else x)[self.dof]
        d = xy[self.tip_top] - xy[self.tip_bottom]
        d0 = self.rest_tip_dir
        return -math.atan2(d0[0] * d[1] - d0[1] * d[0], d0 @ d)

    # ---- physics --------------------------------------------------------------------------
    def _fields(self, x):
        return dict(u=self.basis.interpolate(x - self.X), mu=self.mu, lam=self.lam)

    def strain_energy(self, x) -> float:
        """W(x) [J]; inf for the Neo-Hookean law once an element is inverted (J <= 0)."""
        if self.neo and not self.min_J(x) > 0.0:
            return math.inf
        return float(self._energy_form.assemble(self.basis, **self._fields(x)))

    def chamber_area(self, x) -> float:
        """Sum of the shoelace areas of the chamber loops [m^2]."""
        xy = x[self.dof]
        total = 0.0
        for loop in self.loops:
            a, b = xy[loop], xy[np.roll(loop, -1)]
            total += 0.5 * float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
        return total

    def internal_force(self, x):
        return self._force_form.assemble(self.basis, **self._fields(x))

    def stiffness(self, x):
        return self._tangent_form.assemble(self.basis, **self._fields(x)).tocsr()

    def pressure_force(self, x, p):
        """p depth dA/dx summed over the chamber loops (follower load)."""
        xy = x[self.dof]
        f = np.zeros(self.n_dofs)
        s = p * self.depth
        for loop in self.loops:
            nxt, prv = np.roll(loop, -1), np.roll(loop, 1)
            np.add.at(f, self.dof[loop, 0], 0.5 * s * (xy[nxt, 1] - xy[prv, 1]))
            np.add.at(f, self.dof[loop, 1], 0.5 * s * (xy[prv, 0] - xy[nxt, 0]))
        return f

    def min_J(self, x):
        G = self.basis.interpolate(x - self.X).grad
        return float(det(identity(G) + G).min())

    # ---- stepping -------------------------------------------------------------------------
    def step(self, pressure: float) -> float:
        p, _ = self.model.limit(float(pressure), self.pressure)
        s = self.config.solver
        h = s.dt / s.substeps
        x, v, its = self.x, self.v, 0
        for _ in range(s.substeps):
            x_new, k = self._implicit_euler(x, v, p, h)
            v = (x_new - x) / h
            x = x_new
            its += k
        self.x, self.v, self.pressure = x, v, p
        self.time += s.dt
        self.iterations = its
        self.total_iterations += its
        return self.tip_angle()

    def _implicit_euler(self, x_n, v_n, p, h):
        """One backward-Euler substep: Newton on the incremental potential

            E(x) = |dx|^2_M (1/h^2 + alpha/h)/2 - dx.M v_n/h + dx.K_n dx beta/(2h) + W(x) - p depth A(x) - dx.f_g,

        dx = x - x_n, whose gradient is the residual r and whose Hessian the Newton matrix.
        """
        s = self.config.solver
        alpha, beta = s.rayleigh_mass, s.rayleigh_stiffness
        newton = s.mode == "newton"
        fr = self.free
        M_coef = self.mass * (1.0 / h ** 2 + alpha / h)
        inertia_rhs = self.mass * v_n / h
        K_p = -p * self.depth * self.area_hessian
        x = x_n.copy()
        K_damp = None
        ref = None
        if newton:  # start from the constant-velocity predictor unless it inverts an element
            predictor = x_n + h * v_n
            if self.min_J(predictor) > 0.0:
                x = predictor
            K_damp = (beta / h) * self.stiffness(x_n)  # beta K(x_n) v = beta/h K(x_n) dx

        def potential(y):
            W = self.strain_energy(y)
            if not np.isfinite(W):
                return math.inf
            dx = y - x_n
            E = 0.5 * np.dot(M_coef * dx, dx) - np.dot(inertia_rhs + self.f_grav, dx) + W
            E -= p * self.depth * self.chamber_area(y)
            return E + 0.5 * np.dot(dx, K_damp @ dx)

        for it in range(1, s.max_iterations + 1):
            g = self.internal_force(x)
            K = self.stiffness(x)
            if K_damp is None:
                K_damp = (beta / h) * K  # beta K(x_n) v = beta/h K(x_n) dx
            f_p = self.pressure_force(x, p)
            dx = x - x_n
            r = (M_coef * dx - inertia_rhs + g - f_p - self.f_grav + K_damp @ dx)[fr]
            if ref is None:
                ref = max(np.linalg.norm((f_p + self.f_grav)[fr]), np.linalg.norm(inertia_rhs[fr]), s.newton_atol)
            rnorm = np.linalg.norm(r)
            if not np.isfinite(rnorm):
                raise RuntimeError(f"non-finite residual at p = {p:.6g} Pa")
            if newton and (rnorm <= s.newton_atol or rnorm <= s.newton_rtol * ref):
                return x, it - 1
            A = (sp.diags(M_coef) + K_damp + K + K_p).tocsr()[fr][:, fr].tocsc()
            du = spsolve(A, -r)
            if not np.all(np.isfinite(du)):
                raise RuntimeError(f"linear solve failed at p = {p:.6g} Pa")
            x = self._line_search(x, du, r, potential, far=newton and rnorm > 1e-3 * ref)
            if x is None:
                raise RuntimeError(f"no Newton step reduces the energy at p = {p:.6g} Pa (iteration {it})")
            if not newton:
                return x, 1
        raise RuntimeError(f"Newton did not converge in {s.max_iterations} iterations at p = {p:.6g} Pa "
                           f"(residual {rnorm:.3g} N)")
