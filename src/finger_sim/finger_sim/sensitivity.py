"""Exact sensitivities of a step, from the implicit function theorem, and the gradient of a whole
trajectory's tracking cost with respect to its pressure commands (one adjoint sweep).

A backward-Euler substep (SDIRK2: each of its two stages, the same way) solves R(x; x_n, v_n, p) = 0 with
    R = M [(x - x_n)/h^2 - v_n/h] + alpha M (x - x_n)/h + beta/h K(x_n)(x - x_n)
        + g(x) + grad B(x) - p depth grad A(x) - f_g,
and v = (x - x_n)/h. At the converged x, dR/dx is the Newton matrix A (mass, damping, material,
contact and pressure stiffness), so dx = -A^-1 (dR/dp dp + dR/dx_n dx_n + dR/dv_n dv_n): one
factorisation of A at x and one solve per direction (forward) or per cotangent (adjoint).
dR/dx_n holds the derivative of the damping matrix, beta/h T(x_n)[x - x_n, .], with T the third
derivative of the strain energy; it is the only term not in closed form here: an extrapolated
central difference of the tangent along the direction (error O(eps^4)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import qdldl

from . import assembly
from .errors import FingerSimError
from .model import SDIRK_GAMMA, FingerModel, FingerState, StepResult


class SensitivityError(FingerSimError, ValueError):
    """A sensitivity that cannot be had: another scheme, a split or failed step, a linearised mode."""


@dataclass
class _Stage:
    """One implicit stage: v = c_v (x - x_n) - b_v, a = c_a (x - x_n) - b_a, damping at d."""

    c_v: float
    c_a: float
    x: np.ndarray  # the stage's converged positions (free dofs)
    d: np.ndarray  # positions of the damping tangent (free dofs)
    velocity: np.ndarray  # c_v (x - x_n) - b_v, what the damping acts on
    d_kind: str  # how d depends on the stage's inputs: "x_n", "predictor" or "stage1"
    solve: object  # the factorised Newton matrix at x
    K_d: np.ndarray | None  # material tangent at d (pattern data)
    p: float
    x_full: np.ndarray


class StepSensitivity:
    """Derivatives of one step (state, command) -> next state, forward (jvp) and adjoint (vjp).

    Backward Euler (one stage per substep, damping at x_n) and SDIRK2 (two stages, damping at
    each stage's predictor) are both differentiated stage by stage. Positions and velocities are
    (n, 2) arrays; clamped nodes have zero derivatives. ``dp_dcommand`` is 1 where the command
    reached the finger unchanged, 0 where a limit acted.
    """

    def __init__(self, model: FingerModel, state: FingerState, result: StepResult):
        s = model.config.solver
        if s.mode != "newton":
            raise SensitivityError("step sensitivities need solver.mode 'newton' (a linearised step solves no equation)")
        model.check_state(state)
        if result.state.step != state.step + 1 or result.state.model_id != model.id:
            raise SensitivityError("the step result given does not follow the state given")
        if result.refinements:
            raise SensitivityError(f"the step was split into smaller substeps ({result.refinements} refinements): "
                                   "no sensitivity of a split step")
        self.model = model
        self.scheme = s.scheme
        self.dp_dcommand = 1.0 if result.clamped == "" else 0.0
        self.h = h = s.dt / s.substeps
        self._subs = []
        x, v, p = state.x, state.v, result.pressure_applied
        for _ in range(s.substeps):  # replay the substeps: the same arithmetic gives the same x
            stages, x_new, v_new = self._replay(state, x, v, p, h)
            self._subs.append(stages)
            x, v = x_new, v_new
        if not np.array_equal(x, result.state.x):
            raise SensitivityError("replaying the step did not reach the result's state (another model or state?)")

    # ---- replay ---------------------------------------------------------------------------
    def _replay(self, state0, x_n, v_n, p, h):
        m = self.model
        if self.scheme == "euler":
            x1, _ = m._implicit_step(state0, x_n, p, h, (1.0 / h, None, 1.0 / h ** 2, v_n / h), start=x_n + h * v_n)
            v1 = (x1 - x_n) / h
            return [self._stage(1.0 / h, 1.0 / h ** 2, x1, x_n, v1, "x_n", p)], x1, v1
        gh = SDIRK_GAMMA * h
        stages = []
        x2, v2, _ = m._sdirk2(state0, x_n, v_n, p, h, stages)
        (x1, pred1, v1), (_, pred2, _) = stages
        first = self._stage(1.0 / gh, 1.0 / gh ** 2, x1, pred1, v1, "predictor" if pred1 is not x_n else "x_n", p)
        second = self._stage(1.0 / gh, 1.0 / gh ** 2, x2, pred2, v2, "predictor" if pred2 is not x1 else "stage1", p)
        return [first, second], x2, v2

    def _stage(self, c_v, c_a, x, d, velocity, d_kind, p):
        """Factorise the stage's Newton matrix at its converged x."""
        m, pat, s = self.model, self.model.pattern, self.model.config.solver
        _, data, _ = m.internal_force(x)
        K_d = m.internal_force(d)[1] if s.rayleigh_stiffness > 0 else None
        m.add_contact(x, np.zeros_like(x), data)
        data[pat.diag_slot] += m.mass_free * (c_a + s.rayleigh_mass * c_v)
        if K_d is not None:
            data += (s.rayleigh_stiffness * c_v) * K_d
        m.add_pressure_stiffness(data, p)
        solver = qdldl.Solver(pat.matrix(data), upper=True)
        return _Stage(c_v, c_a, self._free(x), self._free(d), self._free(velocity), d_kind, solver, K_d, p, x)

    # ---- pieces -----------------------------------------------------------------------
    def _free(self, a):
        return np.ascontiguousarray(np.asarray(a, float).ravel()[self.model.pattern.dof_of_free])

    def _full(self, f):
        out = np.zeros(self.model.mesh.nodes.size)
        out[self.model.pattern.dof_of_free] = f
        return out.reshape(-1, 2)

    def _K(self, data, f):
        pat = self.model.pattern
        return assembly.sym_matvec(pat.indptr, pat.indices, data, np.ascontiguousarray(f), np.empty(pat.n_free))

    def _T(self, d, a, b):
        """T(d)[a, b]: the derivative of K(x) b along a at x = d (free dofs).

        A central difference extrapolated once (Richardson: 4 D(eps/2) - D(eps), over 3), so its
        error is O(eps^4): the damping terms it enters are large and cancel in the total, and
        the plain central difference's 1e-9 left the adjoint the forward's transpose only to 1e-6.
        """
        m = self.model
        scale = np.abs(a).max()
        if scale == 0.0 or not np.any(b):
            return np.zeros(m.pattern.n_free)
        base = m.mesh.nodes.copy()
        base.ravel()[m.pattern.dof_of_free] = d

        def central(eps):
            plus, minus = base.copy(), base.copy()
            plus.ravel()[m.pattern.dof_of_free] += eps * a
            minus.ravel()[m.pattern.dof_of_free] -= eps * a
            return (self._K(m.internal_force(plus)[1], b) - self._K(m.internal_force(minus)[1], b)) / (2.0 * eps)

        eps = 2e-5 * m.config.geometry.height / scale
        return (4.0 * central(0.5 * eps) - central(eps)) / 3.0

    def _dRdp(self, st):
        return -self._free(self.model.pressure_force(st.x_full, 1.0))

    # ---- one stage, forward and adjoint ---------------------------------------------------------
    def _stage_jvp(self, st, dx_n, db_v, db_a, dd, dp):
        s = self.model.config.solver
        mass = self.model.mass_free
        dR = -(st.c_a + s.rayleigh_mass * st.c_v) * mass * dx_n - mass * db_a - s.rayleigh_mass * mass * db_v
        dR = dR + self._dRdp(st) * dp
        if st.K_d is not None:
            beta = s.rayleigh_stiffness
            dR = dR - beta * self._K(st.K_d, st.c_v * dx_n + db_v) + beta * self._T(st.d, dd, st.velocity)
        return -st.solve.solve(dR)

    def _stage_vjp(self, st, g_x):
        """(d/dx_n, d/db_v, d/db_a, d/d(damping point), d/dp) of a scalar whose gradient in the stage's x is g_x."""
        s = self.model.config.solver
        mass = self.model.mass_free
        w = st.solve.solve(g_x)
        g_xn = (st.c_a + s.rayleigh_mass * st.c_v) * mass * w
        g_bv = s.rayleigh_mass * mass * w
        g_d = np.zeros_like(w)
        if st.K_d is not None:
            beta = s.rayleigh_stiffness
            Kw = self._K(st.K_d, w)
            g_xn = g_xn + beta * st.c_v * Kw
            g_bv = g_bv + beta * Kw
            g_d = -beta * self._T(st.d, w, st.velocity)
        return g_xn, g_bv, mass * w, g_d, -float(w @ self._dRdp(st))

    # ---- forward and adjoint --------------------------------------------------------------
    def jvp(self, d_command=0.0, dx=None, dv=None):
        """(dx, dv) of the next state for a change of the command and of the state's x and v."""
        n_free = self.model.pattern.n_free
        dx = np.zeros(n_free) if dx is None else self._free(dx)
        dv = np.zeros(n_free) if dv is None else self._free(dv)
        dp = self.dp_dcommand * float(d_command)
        zero = np.zeros(n_free)
        h, g = self.h, SDIRK_GAMMA
        for stages in self._subs:
            if self.scheme == "euler":
                (st,) = stages
                dx1 = self._stage_jvp(st, dx, zero, dv / h, dx, dp)
                dx, dv = dx1, (dx1 - dx) / h
                continue
            first, second = stages
            gh = g * h
            dd1 = dx + gh * dv if first.d_kind == "predictor" else dx
            dx1 = self._stage_jvp(first, dx, zero, dv / gh, dd1, dp)
            dv1 = (dx1 - dx) / gh
            da1 = (dv1 - dv) / gh
            db_v = (1.0 - g) / g * dv1
            db_a = (db_v + dv + (1.0 - g) * h * da1) / gh
            dd2 = dx + h * dv1 if second.d_kind == "predictor" else dx1
            dx2 = self._stage_jvp(second, dx, db_v, db_a, dd2, dp)
            dx, dv = dx2, (dx2 - dx) / gh - db_v
        return self._full(dx), self._full(dv)

    def vjp(self, gx=None, gv=None):
        """(d/d command, d/d x, d/d v) of a scalar whose gradient in the next state is (gx, gv)."""
        n_free = self.model.pattern.n_free
        gx = np.zeros(n_free) if gx is None else self._free(gx)
        gv = np.zeros(n_free) if gv is None else self._free(gv)
        gp = 0.0
        h, g = self.h, SDIRK_GAMMA
        for stages in reversed(self._subs):
            if self.scheme == "euler":
                (st,) = stages
                a_xn, _, a_ba, a_d, a_p = self._stage_vjp(st, gx + gv / h)
                gx, gv = a_xn - gv / h + a_d, a_ba / h
                gp += a_p
                continue
            first, second = stages
            gh = g * h
            # v2 = (x2 - x_n)/gh - b_v2
            a_xn, a_bv, a_ba, a_d, a_p = self._stage_vjp(second, gx + gv / gh)
            g_xn = a_xn - gv / gh
            g_bv = a_bv - gv
            g_ba, gp = a_ba, gp + a_p
            # b_a2 = (b_v2 + v_n + (1-g) h a1)/gh, b_v2 = (1-g)/g v1, a1 = (v1 - v_n)/gh, d2 = x_n + h v1 or x1
            g_bv = g_bv + g_ba / gh
            g_vn = g_ba / gh
            g_a1 = (1.0 - g) * h * g_ba / gh
            g_v1 = (1.0 - g) / g * g_bv + g_a1 / gh
            g_vn = g_vn - g_a1 / gh
            g_x1 = np.zeros(n_free)
            if second.d_kind == "predictor":
                g_xn, g_v1 = g_xn + a_d, g_v1 + h * a_d
            else:
                g_x1 = g_x1 + a_d
            g_x1 = g_x1 + g_v1 / gh  # v1 = (x1 - x_n)/gh
            g_xn = g_xn - g_v1 / gh
            b_xn, _, b_ba, b_d, b_p = self._stage_vjp(first, g_x1)
            g_xn = g_xn + b_xn + b_d
            g_vn = g_vn + b_ba / gh + (gh * b_d if first.d_kind == "predictor" else 0.0)
            gx, gv, gp = g_xn, g_vn, gp + b_p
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
