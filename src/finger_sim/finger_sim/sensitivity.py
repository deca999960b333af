"""Exact sensitivities of a step, from the implicit function theorem, and the gradient of a whole
trajectory's tracking cost with respect to its pressure commands (one adjoint sweep).

A backward-Euler substep solves R(x; x_n, v_n, p) = 0 with
    R = M [(x - x_n)/h^2 - v_n/h] + alpha M (x - x_n)/h + beta/h K(x_n)(x - x_n)
        + g(x) + grad B(x) - p depth grad A(x) - f_g,
and v = (x - x_n)/h. At the converged x, dR/dx is the Newton matrix A (mass, damping, material,
contact and pressure stiffness), so dx = -A^-1 (dR/dp dp + dR/dx_n dx_n + dR/dv_n dv_n): one
factorisation of A at x and one solve per direction (forward) or per cotangent (adjoint).
dR/dx_n holds the derivative of the damping matrix, beta/h T(x_n)[x - x_n, .], with T the third
derivative of the strain energy; it is the only term not in closed form here: a central
difference of the tangent along the direction (relative error about 1e-9).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import assembly
from .errors import FingerSimError
from .model import FingerModel, FingerState, StepResult


class SensitivityError(FingerSimError, ValueError):
    """A sensitivity that cannot be had: another scheme, a split or failed step, a linearised mode."""


@dataclass
class _Substep:
    x_n: np.ndarray
    v_n: np.ndarray
    x: np.ndarray
    p: float
    h: float
    solve: object  # the factorised Newton matrix at x (free dofs)
    K_n: np.ndarray  # material tangent at x_n (pattern data)


class StepSensitivity:
    """Derivatives of one step (state, command) -> next state, forward (jvp) and adjoint (vjp).

    Positions and velocities are (n, 2) arrays; clamped nodes have zero derivatives.
    ``dp_dcommand`` is 1 where the command reached the finger unchanged, 0 where a limit acted.
    """

    def __init__(self, model: FingerModel, state: FingerState, result: StepResult):
        s = model.config.solver
        if s.scheme != "euler":
            raise SensitivityError(f"step sensitivities need solver.scheme 'euler', not {s.scheme!r}")
        if s.mode != "newton":
            raise SensitivityError("step sensitivities need solver.mode 'newton' (a linearised step solves no equation)")
        model.check_state(state)
        if result.state.step != state.step + 1 or result.state.model_id != model.id:
            raise SensitivityError("the step result given does not follow the state given")
        if result.refinements:
            raise SensitivityError(f"the step was split into smaller substeps ({result.refinements} refinements): "
                                   "no sensitivity of a split step")
        self.model = model
        self.dp_dcommand = 1.0 if result.clamped == "" else 0.0
        h = s.dt / s.substeps
        self._subs = []
        x, v, p = state.x, state.v, result.pressure_applied
        for _ in range(s.substeps):  # replay the substeps: the same arithmetic gives the same x
            x_new, _ = model._implicit_step(state, x, p, h, (1.0 / h, None, 1.0 / h ** 2, v / h), start=x + h * v)
            self._subs.append(self._factorise(x, v, x_new, p, h))
            x, v = x_new, (x_new - x) / h
        if not np.array_equal(x, result.state.x):
            raise SensitivityError("replaying the step did not reach the result's state (another model or state?)")

    # ---- pieces -----------------------------------------------------------------------
    def _factorise(self, x_n, v_n, x, p, h):
        m, pat, s = self.model, self.model.pattern, self.model.config.solver
        _, data, _ = m.internal_force(x)
        K_n = m.internal_force(x_n)[1] if s.rayleigh_stiffness > 0 else None
        m.add_contact(x, np.zeros_like(x), data)
        data[pat.diag_slot] += m.mass_free * (1.0 / h ** 2 + s.rayleigh_mass / h)
        if K_n is not None:
            data += (s.rayleigh_stiffness / h) * K_n
        m.add_pressure_stiffness(data, p)
        import qdldl

        solver = qdldl.Solver(pat.matrix(data), upper=True)
        return _Substep(x_n, v_n, x, p, h, solver, K_n)

    def _free(self, a):
        return np.ascontiguousarray(np.asarray(a, float).ravel()[self.model.pattern.dof_of_free])

    def _full(self, f):
        out = np.zeros(self.model.mesh.nodes.size)
        out[self.model.pattern.dof_of_free] = f
        return out.reshape(-1, 2)

    def _K(self, data, f):
        pat = self.model.pattern
        return assembly.sym_matvec(pat.indptr, pat.indices, data, f, np.empty(pat.n_free))

    def _T(self, x_n, a, b):
        """T(x_n)[a, b]: the derivative of K(x) b along a at x_n (free dofs), by a central difference."""
        m = self.model
        scale = np.abs(a).max()
        if scale == 0.0 or not np.any(b):
            return np.zeros(m.pattern.n_free)
        eps = 1e-6 * m.config.geometry.height / scale
        plus, minus = x_n.copy(), x_n.copy()
        plus.ravel()[m.pattern.dof_of_free] += eps * a
        minus.ravel()[m.pattern.dof_of_free] -= eps * a
        return (self._K(m.internal_force(plus)[1], b) - self._K(m.internal_force(minus)[1], b)) / (2.0 * eps)

    def _dRdp(self, sub):
        return -self._free(self.model.pressure_force(sub.x, 1.0))

    # ---- forward and adjoint --------------------------------------------------------------
    def jvp(self, d_command=0.0, dx=None, dv=None):
        """(dx, dv) of the next state for a change of the command and of the state's x and v."""
        s = self.model.config.solver
        n_free = self.model.pattern.n_free
        dx = np.zeros(n_free) if dx is None else self._free(dx)
        dv = np.zeros(n_free) if dv is None else self._free(dv)
        dp = self.dp_dcommand * float(d_command)
        mass = self.model.mass_free
        for sub in self._subs:
            c = mass * (1.0 / sub.h ** 2 + s.rayleigh_mass / sub.h)
            rhs = self._dRdp(sub) * dp - c * dx - mass * dv / sub.h
            if sub.K_n is not None:
                step = self._free(sub.x - sub.x_n)
                rhs += (s.rayleigh_stiffness / sub.h) * (self._T(sub.x_n, dx, step) - self._K(sub.K_n, dx))
            dx_new = -sub.solve.solve(rhs)
            dv = (dx_new - dx) / sub.h
            dx = dx_new
        return self._full(dx), self._full(dv)

    def vjp(self, gx=None, gv=None):
        """(d/d command, d/d x, d/d v) of a scalar whose gradient in the next state is (gx, gv)."""
        s = self.model.config.solver
        n_free = self.model.pattern.n_free
        gx = np.zeros(n_free) if gx is None else self._free(gx)
        gv = np.zeros(n_free) if gv is None else self._free(gv)
        gp = 0.0
        mass = self.model.mass_free
        for sub in reversed(self._subs):
            mu = gx + gv / sub.h  # the cotangent of x (v = (x - x_n)/h)
            w = sub.solve.solve(mu)
            gp -= float(w @ self._dRdp(sub))
            c = mass * (1.0 / sub.h ** 2 + s.rayleigh_mass / sub.h)
            gx_n = c * w - gv / sub.h
            if sub.K_n is not None:
                step = self._free(sub.x - sub.x_n)
                gx_n += (s.rayleigh_stiffness / sub.h) * (self._K(sub.K_n, w) - self._T(sub.x_n, w, step))
            gx, gv = gx_n, mass * w / sub.h
        return gp * self.dp_dcommand, self._full(gx), self._full(gv)


def tip_angle_gradient(model: FingerModel, x) -> np.ndarray:
    """d theta / dx, (n, 2): theta depends on the tip face's bottom and top corner nodes only."""
    top, bottom = model._tip_top, model._tip_bottom
    d0 = model._rest_tip_dir
    d = x[top] - x[bottom]
    c, s = d0[0] * d[1] - d0[1] * d[0], d0 @ d
    # theta = -atan2(c, s): dtheta = -(s dc - c ds) / (s^2 + c^2), dc/dd = (-d0_y, d0_x), ds/dd = d0
    g = -(s * np.array([-d0[1], d0[0]]) - c * d0) / (s * s + c * c)
    out = np.zeros_like(x)
    out[top] += g
    out[bottom] -= g
    return out


def tracking_cost_and_gradient(model: FingerModel, state: FingerState, commands, reference):
    """(sum_k (theta_k - reference_k)^2 [rad^2], its gradient w.r.t. the commands [rad^2/Pa]).

    theta_k is the tip angle after step k from ``state``; the gradient takes one forward run, one
    factorisation per step and one adjoint solve per step.
    """
    commands = np.asarray(commands, float)
    reference = np.asarray(reference, float)
    if commands.shape != reference.shape or commands.ndim != 1:
        raise SensitivityError(f"commands {commands.shape} and reference {reference.shape} must be equal 1-D arrays")
    states, steps, cost = [state], [], 0.0
    for u, r in zip(commands, reference):
        result = model.step(states[-1], u)
        steps.append(StepSensitivity(model, states[-1], result))
        states.append(result.state)
        cost += (result.observation.tip_angle - r) ** 2
    grad = np.zeros(len(commands))
    gx, gv = np.zeros_like(state.x), np.zeros_like(state.x)
    for k in range(len(commands) - 1, -1, -1):
        err = model.observe(states[k + 1]).tip_angle - reference[k]
        gx = gx + 2.0 * err * tip_angle_gradient(model, states[k + 1].x)
        grad[k], gx, gv = steps[k].vjp(gx, gv)
    if not np.all(np.isfinite(grad)) or not math.isfinite(cost):
        raise SensitivityError("the tracking gradient is not finite")
    return cost, grad
