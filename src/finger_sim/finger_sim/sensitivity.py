"""Exact sensitivities of a step, from the implicit function theorem, and the gradient of a whole
trajectory's tracking cost with respect to its pressure commands (one adjoint sweep), for the
full model and for the reduced one.

A backward-Euler substep (SDIRK2: each of its two stages, the same way) solves R(x; x_n, v_n, p) = 0 with
    R = M [(x - x_n)/h^2 - v_n/h] + alpha M (x - x_n)/h + beta/h K(x_n)(x - x_n)
        + g(x) + grad B(x) - p depth grad A(x) - f_g,
and v = (x - x_n)/h. At the converged x, dR/dx is the Newton matrix A (mass, damping, material,
contact and pressure stiffness), so dx = -A^-1 (dR/dp dp + dR/dx_n dx_n + dR/dv_n dv_n): one
factorisation of A at x and one solve per direction (forward) or per cotangent (adjoint).
dR/dx_n holds the derivative of the damping matrix, beta/h T(x_n)[x - x_n, .], with T the third
derivative of the strain energy; it is the only term not in closed form here: an extrapolated
central difference of the tangent along the direction (error O(eps^4)).

The stage algebra is written once; a linearisation supplies the pieces in the model's own
coordinates: the full model's free dofs (a sparse matrix factorised by QDLDL) or the reduced
model's q (mass-orthonormal, so M = I; a dense r x r matrix). The substeps of the period are
replayed as finger_sim.stepping took them, error-controlled lengths and halvings included, and
differentiated with those lengths held fixed.
"""
from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

import qdldl

from . import assembly
from .errors import FingerSimError
from .model import SDIRK_GAMMA, FingerModel, FingerState, StepResult
from .rom import ReducedFinger, one_blas_thread
from .rom_kernels import tangent_change
from .stepping import advance


class SensitivityError(FingerSimError, ValueError):
    """A sensitivity that cannot be had: another scheme, a split or failed step, a linearised mode."""


@dataclass
class _Stage:
    """One implicit stage: v = c_v (x - x_n) - b_v, a = c_a (x - x_n) - b_a, damping at d."""

    c_v: float
    c_a: float
    x: np.ndarray  # the stage's converged positions (the linearisation's vector: free dofs or q)
    d: np.ndarray  # positions of the damping tangent (the same)
    velocity: np.ndarray  # c_v (x - x_n) - b_v, what the damping acts on
    d_kind: str  # how d depends on the stage's inputs: "x_n", "predictor" or "stage1"
    solve: object  # the factorised Newton matrix at x
    K_d: np.ndarray | None  # material tangent at d (the linearisation's form)
    p: float
    x_model: np.ndarray  # x as the model steps it: (n, 2) positions or q


class StepSensitivity:
    """Derivatives of one step (state, command) -> next state, forward (jvp) and adjoint (vjp).

    Backward Euler (one stage per substep, damping at x_n) and SDIRK2 (two stages, damping at
    each stage's predictor) are both differentiated stage by stage, for the full or the reduced
    model. Positions and velocities are (n, 2) arrays; clamped nodes have zero derivatives (for
    the reduced model, a change of the full state acts through its projection on q).
    ``dp_dcommand`` is 1 where the command reached the finger unchanged, 0 where a limit acted.
    ``record``: the stages ``model.step(state, command, record=record)`` filled; without it the
    period is replayed (one more forward step) to find them. ``step_and_sensitivity`` does both.
    """

    def __init__(self, model, state: FingerState, result: StepResult, record: list | None = None):
        s = model.config.solver
        if s.mode != "newton":
            raise SensitivityError("step sensitivities need solver.mode 'newton' (a linearised step solves no equation)")
        try:
            model.check_state(state)
        except FingerSimError as exc:
            raise SensitivityError(f"no sensitivity: {exc}") from None
        if isinstance(result, BaseException):
            raise SensitivityError(f"no sensitivity of a failed step ({type(result).__name__}: {result})")
        if not isinstance(result, StepResult) or result.state.step != state.step + 1 or result.state.model_id != model.id:
            raise SensitivityError("the step result given does not follow the state given")
        self.model = model
        self.lin = lin = linearisation(model)
        self.scheme = s.scheme
        self.dp_dcommand = 1.0 if result.clamped == "" else 0.0
        p = result.pressure_applied
        if record is None:  # replay the period: the same arithmetic gives the same x
            x, v = lin.coordinates(state)
            record = []
            try:
                with lin.arithmetic():
                    period = advance(model, s, state, x, v, p, state.substep, record=record)
            except FingerSimError as exc:
                raise SensitivityError(f"no sensitivity of a failed step: {exc}") from None
            if not lin.same(period.x, result.state):
                raise SensitivityError("replaying the step did not reach the result's state (another model or state?)")
        elif not record:
            raise SensitivityError("the record given holds no substep (pass the list model.step(..., record=) filled)")
        self._subs = []
        for h, stages in record:
            c_v = 1.0 / h if self.scheme == "euler" else 1.0 / (SDIRK_GAMMA * h)
            self._subs.append((h, [self._stage(c_v, c_v ** 2, x_s, d, vel, kind, p) for x_s, d, vel, kind in stages]))

    def _stage(self, c_v, c_a, x, d, velocity, d_kind, p):
        """Factorise the stage's Newton matrix at its converged x."""
        solve, K_d = self.lin.newton_matrix(x, d, c_v, c_a, p)
        vec = self.lin.vec
        return _Stage(c_v, c_a, vec(x), vec(d), vec(velocity), d_kind, solve, K_d, p, x)

    # ---- one stage, forward and adjoint ---------------------------------------------------------
    def _stage_jvp(self, st, dx_n, db_v, db_a, dd, dp):
        s, lin = self.model.config.solver, self.lin
        mass = lin.mass
        dR = -(st.c_a + s.rayleigh_mass * st.c_v) * mass * dx_n - mass * db_a - s.rayleigh_mass * mass * db_v
        dR = dR + lin.dRdp(st.x_model) * dp
        if st.K_d is not None:
            beta = s.rayleigh_stiffness
            dR = dR - beta * lin.K(st.K_d, st.c_v * dx_n + db_v) + beta * lin.T(st.d, dd, st.velocity)
        return -st.solve(dR)

    def _stage_vjp(self, st, g_x):
        """(d/dx_n, d/db_v, d/db_a, d/d(damping point), d/dp) of a scalar whose gradient in the stage's x is g_x."""
        s, lin = self.model.config.solver, self.lin
        mass = lin.mass
        w = st.solve(g_x)
        g_xn = (st.c_a + s.rayleigh_mass * st.c_v) * mass * w
        g_bv = s.rayleigh_mass * mass * w
        g_d = np.zeros_like(w)
        if st.K_d is not None:
            beta = s.rayleigh_stiffness
            Kw = lin.K(st.K_d, w)
            g_xn = g_xn + beta * st.c_v * Kw
            g_bv = g_bv + beta * Kw
            g_d = -beta * lin.T(st.d, w, st.velocity)
        return g_xn, g_bv, mass * w, g_d, -float(w @ lin.dRdp(st.x_model))

    # ---- forward and adjoint --------------------------------------------------------------
    def jvp(self, d_command=0.0, dx=None, dv=None):
        """(dx, dv) of the next state for a change of the command and of the state's x and v."""
        lin = self.lin
        dx = np.zeros(lin.n) if dx is None else lin.state_in(dx)
        dv = np.zeros(lin.n) if dv is None else lin.state_in(dv)
        dx, dv = self.jvp_vec(d_command, dx, dv)
        return lin.state_out(dx), lin.state_out(dv)

    def jvp_vec(self, d_command, dx, dv):
        """jvp in the linearisation's coordinates (free dofs, or q for the reduced model)."""
        dp = self.dp_dcommand * float(d_command)
        zero = np.zeros(self.lin.n)
        g = SDIRK_GAMMA
        for h, stages in self._subs:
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
            dd2 = {"predictor": dx + h * dv1, "stage1": dx1, "x_n": dx}[second.d_kind]
            dx2 = self._stage_jvp(second, dx, db_v, db_a, dd2, dp)
            dx, dv = dx2, (dx2 - dx) / gh - db_v
        return dx, dv

    def vjp(self, gx=None, gv=None):
        """(d/d command, d/d x, d/d v) of a scalar whose gradient in the next state is (gx, gv)."""
        lin = self.lin
        gx = np.zeros(lin.n) if gx is None else lin.grad_in(gx)
        gv = np.zeros(lin.n) if gv is None else lin.grad_in(gv)
        gp, gx, gv = self.vjp_vec(gx, gv)
        return gp, lin.grad_out(gx), lin.grad_out(gv)

    def vjp_vec(self, gx, gv):
        """vjp in the linearisation's coordinates (free dofs, or q for the reduced model)."""
        gp = 0.0
        g = SDIRK_GAMMA
        for h, stages in reversed(self._subs):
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
            # b_a2 = (b_v2 + v_n + (1-g) h a1)/gh, b_v2 = (1-g)/g v1, a1 = (v1 - v_n)/gh, d2 = x_n + h v1, x1 or x_n
            g_bv = g_bv + g_ba / gh
            g_vn = g_ba / gh
            g_a1 = (1.0 - g) * h * g_ba / gh
            g_v1 = (1.0 - g) / g * g_bv + g_a1 / gh
            g_vn = g_vn - g_a1 / gh
            g_x1 = np.zeros_like(gx)
            if second.d_kind == "predictor":
                g_xn, g_v1 = g_xn + a_d, g_v1 + h * a_d
            elif second.d_kind == "stage1":
                g_x1 = g_x1 + a_d
            else:
                g_xn = g_xn + a_d
            g_x1 = g_x1 + g_v1 / gh  # v1 = (x1 - x_n)/gh
            g_xn = g_xn - g_v1 / gh
            b_xn, _, b_ba, b_d, b_p = self._stage_vjp(first, g_x1)
            g_xn = g_xn + b_xn + b_d
            g_vn = g_vn + b_ba / gh + (gh * b_d if first.d_kind == "predictor" else 0.0)
            gx, gv, gp = g_xn, g_vn, gp + b_p
        return gp * self.dp_dcommand, gx, gv


def linearisation(model):
    """The pieces of a stage's linear algebra for this model (full or reduced)."""
    return _ReducedLinearisation(model) if isinstance(model, ReducedFinger) else _FullLinearisation(model)


class _FullLinearisation:
    """The full model's free dofs: a sparse Newton matrix factorised by QDLDL."""

    def __init__(self, model: FingerModel):
        self.model = model
        self.n = model.pattern.n_free
        self.mass = model.mass_free

    def coordinates(self, state):
        return state.x, state.v

    def arithmetic(self):
        """The context the model steps in (so that a replay repeats its sums exactly)."""
        return contextlib.nullcontext()

    def same(self, x, state) -> bool:
        return np.array_equal(x, state.x)

    def vec(self, a):
        return np.ascontiguousarray(np.asarray(a, float).ravel()[self.model.pattern.dof_of_free])

    def state_out(self, f):
        out = np.zeros(self.model.mesh.nodes.size)
        out[self.model.pattern.dof_of_free] = f
        return out.reshape(-1, 2)

    state_in = grad_in = vec
    grad_out = state_out

    def newton_matrix(self, x, d, c_v, c_a, p):
        m, pat, s = self.model, self.model.pattern, self.model.config.solver
        _, data, _ = m.internal_force(x)
        K_d = m.internal_force(d)[1] if s.rayleigh_stiffness > 0 else None
        m.add_contact(x, np.zeros_like(x), data)
        data[pat.diag_slot] += m.mass_free * (c_a + s.rayleigh_mass * c_v)
        if K_d is not None:
            data += (s.rayleigh_stiffness * c_v) * K_d
        m.add_pressure_stiffness(data, p)
        return qdldl.Solver(pat.matrix(data), upper=True).solve, K_d

    def K(self, data, f):
        pat = self.model.pattern
        return assembly.sym_matvec(pat.indptr, pat.indices, data, np.ascontiguousarray(f), np.empty(pat.n_free))

    def T(self, d, a, b):
        """T(d)[a, b]: the derivative of K(x) b along a at x = d (free dofs).

        A central difference extrapolated once (Richardson: 4 D(eps/2) - D(eps), over 3), so its
        error is O(eps^4): the damping terms it enters are large and cancel in the total, and
        the plain central difference's 1e-9 left the adjoint the forward's transpose only to 1e-6.
        """
        m = self.model
        scale = np.abs(a).max()
        if scale == 0.0 or not np.any(b):
            return np.zeros(self.n)
        base = m.mesh.nodes.copy()
        base.ravel()[m.pattern.dof_of_free] = d

        def central(eps):
            plus, minus = base.copy(), base.copy()
            plus.ravel()[m.pattern.dof_of_free] += eps * a
            minus.ravel()[m.pattern.dof_of_free] -= eps * a
            return (self.K(m.internal_force(plus)[1], b) - self.K(m.internal_force(minus)[1], b)) / (2.0 * eps)

        eps = 2e-5 * m.config.geometry.height / scale
        return (4.0 * central(0.5 * eps) - central(eps)) / 3.0

    def dRdp(self, x):
        return -self.vec(self.model.pressure_force(x, 1.0))

    def tip_gradient(self, x):
        return self.vec(tip_angle_gradient(self.model, x))


class _ReducedLinearisation:
    """The reduced model's q: mass-orthonormal (M = I), a dense r x r Newton matrix."""

    def __init__(self, rom):
        self.model = rom
        self.n = rom.modes
        self.mass = np.ones(rom.modes)
        self._free = rom.full.pattern.dof_of_free

    def coordinates(self, state):
        return self.model._coordinates(state)

    def arithmetic(self):
        return one_blas_thread()

    def same(self, q, state) -> bool:
        kept = getattr(state, "q", None)
        if kept is not None and getattr(state, "_rom", None) is self.model:
            return np.array_equal(q, kept)
        return np.allclose(self.model.to_x(q), state.x, rtol=0.0, atol=1e-12)

    def vec(self, q):
        return np.asarray(q, float)

    def state_in(self, a):  # a change of the full state acts through its projection q = Phi^T M (x - X)
        return self.model._Mphi.T @ np.asarray(a, float).ravel()[self._free]

    def state_out(self, dq):
        return self.model.to_v(dq)

    def grad_in(self, g):  # x = X + Phi q
        return self.model.phi.T @ np.asarray(g, float).ravel()[self._free]

    def grad_out(self, g_q):
        out = np.zeros_like(self.model.mesh.nodes)
        out.ravel()[self._free] = self.model._Mphi @ g_q
        return out

    def _tangent(self, q):
        return self.model._internal(q, True)[1]

    def newton_matrix(self, q, d, c_v, c_a, p):
        rom, s = self.model, self.model.config.solver
        A = self._tangent(q) + rom._contact(q)[2] - (p * rom.config.geometry.depth) * rom._area_hess
        A[np.diag_indices_from(A)] += c_a + s.rayleigh_mass * c_v
        K_d = self._tangent(d) if s.rayleigh_stiffness > 0 else None
        if K_d is not None:
            A += (s.rayleigh_stiffness * c_v) * K_d
        lu = scipy.linalg.lu_factor(A)
        return (lambda b: scipy.linalg.lu_solve(lu, b)), K_d

    def K(self, K_d, b):
        return K_d @ b

    def T(self, d, a, b):
        """T(d)[a, b] as _FullLinearisation.T, with the step sized by the largest displacement of a."""
        scale = np.abs(self.model.phi @ a).max()
        if scale == 0.0 or not np.any(b):
            return np.zeros(self.n)

        rom = self.model
        d, a, b = (np.ascontiguousarray(v, dtype=float) for v in (d, a, b))

        def central(eps):  # (K(d + eps a) - K(d - eps a)) b / (2 eps), point by point
            return tangent_change(rom.law, d, a, b, eps, rom.G, rom._GT, rom.w, rom.mu, rom.lam)

        eps = 2e-5 * self.model.config.geometry.height / scale
        return (4.0 * central(0.5 * eps) - central(eps)) / 3.0

    def dRdp(self, q):
        rom = self.model
        return -rom.config.geometry.depth * (rom._area_grad + rom._area_hess @ q)

    def tip_gradient(self, q):
        """d theta / dq: theta = -atan2(d0 x d, d0 . d) with d = tip_rest + tip_phi q."""
        rom = self.model
        d0 = rom.full._rest_tip_dir
        d = rom._tip_rest + rom._tip_phi @ q
        c, s = d0[0] * d[1] - d0[1] * d[0], d0 @ d
        g = -(s * np.array([-d0[1], d0[0]]) - c * d0) / (s * s + c * c)
        return g @ rom._tip_phi


def step_and_sensitivity(model, state: FingerState, command: float) -> tuple[StepResult, "StepSensitivity"]:
    """One step and its sensitivity from the same arithmetic (no replay): what a forward sweep
    that will be differentiated takes. A failed step raises as model.step does."""
    record: list = []
    result = model.step(state, command, record=record)
    return result, StepSensitivity(model, state, result, record=record)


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


def tracking_cost_and_gradient(model, state: FingerState, commands, reference):
    """(sum_k (theta_k - reference_k)^2 [rad^2], its gradient w.r.t. the commands [rad^2/Pa]).

    theta_k is the tip angle after step k from ``state``; the gradient takes one forward run, one
    factorisation per stage and one adjoint solve per stage, in the model's own coordinates
    (the reduced model's q: r x r solves, no full-size vector).
    """
    commands = np.asarray(commands, float)
    reference = np.asarray(reference, float)
    if commands.shape != reference.shape or commands.ndim != 1:
        raise SensitivityError(f"commands {commands.shape} and reference {reference.shape} must be equal 1-D arrays")
    lin = linearisation(model)
    states, steps, cost = [state], [], 0.0
    for u, r in zip(commands, reference):
        result, sensitivity = step_and_sensitivity(model, states[-1], u)
        steps.append(sensitivity)
        states.append(result.state)
        cost += (result.observation.tip_angle - r) ** 2
    grad = np.zeros(len(commands))
    gx, gv = np.zeros(lin.n), np.zeros(lin.n)
    for k in range(len(commands) - 1, -1, -1):
        err = model.observe(states[k + 1]).tip_angle - reference[k]
        gx = gx + 2.0 * err * lin.tip_gradient(lin.coordinates(states[k + 1])[0])
        grad[k], gx, gv = steps[k].vjp_vec(gx, gv)
    if not np.all(np.isfinite(grad)) or not math.isfinite(cost):
        raise SensitivityError("the tracking gradient is not finite")
    return cost, grad
