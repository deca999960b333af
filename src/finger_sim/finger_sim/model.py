"""The finger: a model built once, a state that moves, and ``step`` between them.

Dynamics: M a + C v + g(x) = f_p(x, p) + M gravity, with g the internal force (the
gradient of the strain energy), f_p the follower chamber pressure, lumped mass M and
Rayleigh damping C = alpha M + beta K(x_n), K taken at the start of each substep. Each
substep is one backward-Euler step, solved by Newton with the exact (symmetric) tangent
M/h^2 + C/h + K(x) - p depth d2A/dx2, or by one linear solve in ``linearized`` mode.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import qdldl

from . import assembly, pressure
from .config import FingerConfig
from .errors import ElementInversionError, FingerSimError, InvalidCommandError, NewtonDivergenceError
from .geometry import LIMITING, Mesh, build_mesh
from .materials import COROTATIONAL as COROTATIONAL_LAW
from .materials import LAWS, lame


@dataclass
class FingerState:
    """Everything that moves. Arrays are (n_nodes, 2), SI units."""

    x: np.ndarray
    """Current node positions [m]."""
    v: np.ndarray
    """Node velocities [m/s]."""
    pressure: float = 0.0
    """Pressure applied during the last step [Pa]."""
    time: float = 0.0
    """Simulated time [s]."""
    step: int = 0
    model_id: str = ""

    def copy(self) -> "FingerState":
        return FingerState(self.x.copy(), self.v.copy(), self.pressure, self.time, self.step, self.model_id)

    def save(self, path) -> None:
        """Write an .npz archive to exactly this path (numpy would append .npz to a bare name)."""
        with open(path, "wb") as f:
            np.savez(f, x=self.x, v=self.v, pressure=self.pressure, time=self.time, step=self.step,
                     model_id=self.model_id)

    @classmethod
    def load(cls, path) -> "FingerState":
        try:
            with np.load(path, allow_pickle=False) as f:
                return cls(f["x"].copy(), f["v"].copy(), float(f["pressure"]), float(f["time"]), int(f["step"]),
                           str(f["model_id"]))
        except (OSError, KeyError, ValueError) as exc:
            raise FingerSimError(f"{path}: not a saved finger state ({exc})") from None


@dataclass(frozen=True)
class Observation:
    """What a sensor or a controller sees of a state."""

    time: float
    tip_angle: float
    """theta [rad]: rotation of the tip face relative to its rest orientation, positive as the
    finger curls towards its strain-limiting layer. The base is clamped, so this is the angle
    between the tip and the base."""
    tip_angular_velocity: float
    """d theta / dt [rad/s]."""
    chord_angle: float
    """Angle [rad] of the line from the base-face centre to the tip centre (same sign)."""
    tip_position: np.ndarray
    """Centre of the tip face [m]."""
    chamber_volume: float
    """Total cavity volume [m^3] (areas times depth)."""
    pressure: float


@dataclass(frozen=True)
class StepResult:
    state: FingerState
    observation: Observation
    pressure_requested: float
    pressure_applied: float
    clamped: str
    """'' if the command was applied as given, else which limit changed it."""
    newton_iterations: int
    """Total over the substeps."""
    min_J: float
    """Smallest element area ratio after the step (1 at rest; <= 0 is inverted)."""
    refinements: int = 0
    """Substeps that Newton could not solve whole and that were split in two (0 normally)."""


MAX_REFINEMENT = 4  # a failing substep is halved at most four times (1/16 of it)
STATIC_RTOL = 1e-10  # the bending mode is soft: a static residual of 1e-6 leaves ~0.02 deg of angle


class FingerModel:
    """Geometry, mesh, materials and solver settings, built once; holds no state."""

    def __init__(self, config: FingerConfig | None = None, mesh: Mesh | None = None):
        self.config = c = config or FingerConfig()
        self.mesh = m = mesh or build_mesh(c.geometry, c.mesh_nodes, c.mesh_min_angle)
        self.law = LAWS[c.material.law]
        depth = c.geometry.depth
        mu_s, lam_s = lame(c.material.young, c.material.poisson)
        mu_l, lam_l = lame(c.material.young * c.material.limiting_stiffness_ratio, c.material.limiting_poisson)
        limiting = m.region == LIMITING
        self.elements = e = assembly.make_elements(
            m.nodes, m.triangles, depth, np.where(limiting, mu_l, mu_s), np.where(limiting, lam_l, lam_s))
        self.pattern = pat = assembly.make_pattern(m.n_nodes, m.triangles, m.clamped)
        # lumped mass: a third of each triangle's mass to each of its nodes
        node_mass = np.zeros(m.n_nodes)
        np.add.at(node_mass, m.triangles.ravel(), np.repeat(c.material.density * e.volume / 3.0, 3))
        self.node_mass = node_mass
        self.mass_free = np.repeat(node_mass, 2)[pat.dof_of_free]
        # pressure stiffness: constant entries, scaled by -p * depth at each assembly
        entries = [pressure.area_hessian_entries(loop) for loop in m.chambers] or [(np.zeros(0, int),) * 2 + (np.zeros(0),)]
        r, cl, v = (np.concatenate(a) for a in zip(*entries))
        fr, fc = pat.free_of_dof[r], pat.free_of_dof[cl]
        keep = (fr >= 0) & (fc >= 0) & (fr <= fc)
        self._area_slots = assembly.find_slots(pat, fr[keep], fc[keep])
        self._area_vals = v[keep]
        self._loop_nodes = np.concatenate(m.chambers) if m.chambers else np.zeros(0, np.int64)
        self._loop_start = np.cumsum([0] + [len(c) for c in m.chambers]).astype(np.int64)
        self._tip_bottom, self._tip_top = m.tip_face[0], m.tip_face[-1]
        self._base_centre = np.array([0.0, 0.5 * c.geometry.height])
        self._rest_tip_dir = m.nodes[self._tip_top] - m.nodes[self._tip_bottom]
        self._solver = None
        self._converged_tangent = (None, None)  # (x, K(x)) of the last converged substep
        # energies below this are round-off: the element terms of E cancel to ~eps * sum V mu
        self._energy_resolution = 1e4 * np.finfo(float).eps * float(np.sum(e.volume * (e.mu + e.lam)))
        self.id = hashlib.sha256(np.ascontiguousarray(m.nodes).tobytes() + repr(c.to_dict()).encode()).hexdigest()[:16]

    # ---- state -------------------------------------------------------------------------
    def initial_state(self) -> FingerState:
        return FingerState(self.mesh.nodes.copy(), np.zeros_like(self.mesh.nodes), 0.0, 0.0, 0, self.id)

    def check_state(self, state: FingerState) -> None:
        if state.model_id != self.id or state.x.shape != self.mesh.nodes.shape:
            raise FingerSimError(f"state belongs to another model (model id {state.model_id!r}, this one {self.id!r})")

    # ---- outputs -----------------------------------------------------------------------
    def observe(self, state: FingerState) -> Observation:
        x, v = state.x, state.v
        d = x[self._tip_top] - x[self._tip_bottom]
        d0 = self._rest_tip_dir
        theta = -math.atan2(d0[0] * d[1] - d0[1] * d[0], d0 @ d)
        dv = v[self._tip_top] - v[self._tip_bottom]
        omega = -(d[0] * dv[1] - d[1] * dv[0]) / (d @ d)
        tip = 0.5 * (x[self._tip_top] + x[self._tip_bottom])
        chord = tip - self._base_centre
        volume = self.config.geometry.depth * pressure.total_area(x, self._loop_nodes, self._loop_start)
        return Observation(state.time, theta, omega, -math.atan2(chord[1], chord[0]), tip, volume, state.pressure)

    def min_J(self, state: FingerState) -> float:
        return float(assembly.min_jacobian(state.x, self.elements.tris, self.elements.grad))

    # ---- physics pieces (also what the tests check by finite differences) ---------------
    def internal_force(self, x, with_tangent=True):
        """(g (n, 2), tangent data in the pattern, min J) at positions x."""
        e = self.elements
        g = np.zeros_like(x)
        data = np.zeros(self.pattern.nnz)
        mj = assembly.assemble_internal(self.law, x, e.tris, e.grad, e.volume, e.mu, e.lam,
                                        self.pattern.elem_slot, g, data, with_tangent)
        return g, data, mj

    def strain_energy(self, x) -> float:
        e = self.elements
        return float(assembly.internal_energy(self.law, x, e.tris, e.grad, e.volume, e.mu, e.lam))

    def pressure_force(self, x, p):
        """Follower force (n, 2) of gauge pressure p on every chamber wall."""
        f = np.zeros_like(x)
        pressure.add_total_area_gradient(x, self._loop_nodes, self._loop_start, p * self.config.geometry.depth, f)
        return f

    def add_pressure_stiffness(self, data, p):
        """data += d(-f_p)/dx in the pattern: the load's exact stiffness."""
        assembly.scatter_add(data, self._area_slots, self._area_vals, -p * self.config.geometry.depth)

    # ---- stepping ----------------------------------------------------------------------
    def limit(self, command: float, previous: float) -> tuple[float, str]:
        """The pressure the finger gets for a command, and which limit changed it ('' for none)."""
        lim = self.config.limits
        p, why = command, ""
        if lim.max_rate > 0:
            dp = lim.max_rate * self.config.solver.dt
            if p > previous + dp or p < previous - dp:
                p, why = min(max(p, previous - dp), previous + dp), "rate"
        if p < 0.0:
            p, why = 0.0, "min"
        elif p > lim.p_max:
            p, why = lim.p_max, "max"
        return p, why

    def step(self, state: FingerState, command: float) -> StepResult:
        """Advance one control period under a pressure command [Pa]; ``state`` is not modified."""
        try:
            requested = float(command)
        except (TypeError, ValueError):
            raise InvalidCommandError(f"pressure command must be a number, got {command!r}") from None
        if not math.isfinite(requested):
            raise InvalidCommandError(f"pressure command is {requested}: refused, state unchanged")
        self.check_state(state)
        p, why = self.limit(requested, state.pressure)
        s = self.config.solver
        h = s.dt / s.substeps
        x, v, iterations, refinements = state.x, state.v, 0, 0
        for _ in range(s.substeps):
            x, v, its, splits = self._substep(state, x, v, p, h)
            iterations += its
            refinements += splits
        new = FingerState(x, v, p, state.time + s.dt, state.step + 1, self.id)
        mj = self.min_J(new)
        if not mj > 0.0:
            raise ElementInversionError(
                f"element inverted (min J = {mj:.3g}) at p = {p:.6g} Pa, t = {new.time:.4g} s: "
                f"the {self.config.material.law} law or the mesh is past its validity",
                state.copy(), p, dict(min_J=mj))
        return StepResult(new, self.observe(new), requested, p, why, iterations, mj, refinements)

    def _substep(self, state0, x, v, p, h, depth=0):
        """One backward-Euler substep; if Newton fails, the substep is done as two halves (up to 1/16)."""
        try:
            x_new, its = self._implicit_euler(state0, x, v, p, h)
            return x_new, (x_new - x) / h, its, 0
        except NewtonDivergenceError:
            if depth >= MAX_REFINEMENT:
                raise
        x1, v1, i1, r1 = self._substep(state0, x, v, p, h / 2, depth + 1)
        x2, v2, i2, r2 = self._substep(state0, x1, v1, p, h / 2, depth + 1)
        return x2, v2, i1 + i2, 1 + r1 + r2

    def _solve(self, data, rhs):
        """LDL^T of the system matrix; the ordering and symbolic analysis are done once per model."""
        if self._solver is None:
            self._matrix = self.pattern.matrix(data.copy())
            self._solver = qdldl.Solver(self._matrix, upper=True)
        else:
            self._matrix.data[:] = data
            self._solver.update(self._matrix, upper=True)
        return self._solver.solve(rhs)

    def equilibrium(self, state: FingerState, pressure_pa: float, max_steps: int = 5000) -> FingerState:
        """Static equilibrium g(x) = f_p(x) under a pressure: the quasi-static pressure-angle curve.

        Static Newton with the energy line search first; if it fails (under pressure the bending
        mode is far softer than the tangent at rest suggests, and a large jump overshoots), the
        path is relaxed by backward-Euler steps with the velocity dropped after each
        (pseudo-transient continuation, the damping acting as a trust region), then finished by
        a static Newton to the solver's tolerance.
        """
        self.check_state(state)
        p = float(pressure_pa)
        zero = np.zeros_like(state.x)
        try:
            x, _ = self._implicit_euler(state, state.x, zero, p, None, newton=True, rtol=STATIC_RTOL)
        except NewtonDivergenceError:
            h = max(self.config.solver.rayleigh_stiffness, 1e-3)
            x = state.x
            for _ in range(max_steps):
                x_new, _ = self._implicit_euler(state, x, zero, p, h, newton=True)
                moved = np.abs(x_new - x).max()
                x = x_new
                if moved < 1e-7 * self.config.geometry.length:
                    break
            x, _ = self._implicit_euler(state, x, zero, p, None, newton=True, rtol=STATIC_RTOL)
        return FingerState(x, zero.copy(), p, state.time, state.step, self.id)

    def _implicit_euler(self, state0, x_n, v_n, p, h, newton=None, rtol=None):
        """Positions after one backward-Euler substep of length h (h=None: static equilibrium).

        The substep minimises the incremental potential
            E(x) = |dx|^2_M (1/h^2 + alpha/h)/2 - dx.M v_n/h + dx.K_n dx beta/(2h) + W(x) - p depth A(x) - dx.f_g,
        dx = x - x_n, whose gradient is the backward-Euler residual and whose Hessian is the
        tangent. Newton steps are kept by an Armijo backtracking on E, which also keeps the
        Neo-Hookean law away from inverted elements (E = inf there).
        """
        c, pat = self.config, self.pattern
        s = c.solver
        newton = s.mode == "newton" if newton is None else newton
        rtol = s.newton_rtol if rtol is None else rtol
        free = pat.dof_of_free
        mass = self.mass_free
        f_grav = (self.node_mass[:, None] * np.asarray(c.gravity)[None, :]).ravel()[free]
        if h is None:
            beta = 0.0
            inertia_rhs = np.zeros(pat.n_free)
            diag_coef = np.zeros(pat.n_free)
        else:
            beta = s.rayleigh_stiffness
            inertia_rhs = mass * (v_n.ravel()[free] / h)
            diag_coef = mass * (1.0 / h ** 2 + s.rayleigh_mass / h)
        K_damp = None
        damp_force = np.empty(pat.n_free)

        def potential(x):
            dx = (x - x_n).ravel()[free]
            W = self.strain_energy(x)
            if not np.isfinite(W):
                return np.inf
            E = 0.5 * np.dot(diag_coef * dx, dx) - np.dot(inertia_rhs + f_grav, dx) + W
            E -= p * self.config.geometry.depth * pressure.total_area(x, self._loop_nodes, self._loop_start)
            if K_damp is not None:
                E += 0.5 * np.dot(dx, assembly.sym_matvec(pat.indptr, pat.indices, K_damp, dx, damp_force))
            return E

        # Newton starts from the constant-velocity predictor (where it inverts nothing), and
        # takes K(x_n) from the previous substep's last assembly; one linearised step starts at x_n.
        x = x_n
        if newton and h is not None:
            x = x_n + h * v_n
            if not assembly.min_jacobian(x, self.elements.tris, self.elements.grad) > 0.0:
                x = x_n
            if beta > 0:
                cached_x, cached_K = self._converged_tangent
                same = cached_x is not None and np.array_equal(cached_x, x_n)
                K_damp = (beta / h) * (cached_K if same else self.internal_force(x_n)[1])
        ref = None
        rnorm = np.inf
        for it in range(1, s.max_iterations + 1):
            g, data, mj = self.internal_force(x)
            if K_damp is None and h is not None and beta > 0:
                K_damp = (beta / h) * data  # x is x_n here
            f_p = self.pressure_force(x, p).ravel()[free]
            dx = (x - x_n).ravel()[free]
            r = diag_coef * dx - inertia_rhs + g.ravel()[free] - f_p - f_grav
            if K_damp is not None:
                r += assembly.sym_matvec(pat.indptr, pat.indices, K_damp, dx, damp_force)
            if ref is None:
                ref = max(np.linalg.norm(f_p + f_grav), np.linalg.norm(inertia_rhs), s.newton_atol)
            rnorm = np.linalg.norm(r)
            if not np.isfinite(rnorm):
                raise NewtonDivergenceError(f"non-finite residual at p = {p:.6g} Pa", state0.copy(), p,
                                            dict(iteration=it))
            if newton and (rnorm <= s.newton_atol or rnorm <= rtol * ref):
                self._converged_tangent = (x, data)
                return x, it - 1
            data[pat.diag_slot] += diag_coef
            if K_damp is not None:
                data += K_damp
            self.add_pressure_stiffness(data, p)
            step = self._solve(data, -r)
            far = newton and rnorm > 1e-3 * ref
            if far and not np.dot(r, step) < 0.0:
                step = self._descent_step(data, r)
            if not np.all(np.isfinite(step)):
                raise NewtonDivergenceError(f"linear solve failed at p = {p:.6g} Pa (singular tangent)",
                                            state0.copy(), p, dict(iteration=it))
            x = self._line_search(x, step, r, potential, far=far)
            if x is None:
                raise NewtonDivergenceError(
                    f"no Newton step reduces the energy at p = {p:.6g} Pa (iteration {it}, residual {rnorm:.3g} N)",
                    state0.copy(), p, dict(iteration=it, residual=rnorm))
            if not newton:
                return x, 1
        raise NewtonDivergenceError(
            f"Newton did not converge in {s.max_iterations} iterations at p = {p:.6g} Pa "
            f"(residual {rnorm:.3g} N against tolerance {max(s.newton_atol, rtol * ref):.3g} N)",
            state0.copy(), p, dict(residual=rnorm, iterations=s.max_iterations))

    def _descent_step(self, data, r):
        """A descent direction where the tangent is indefinite (the pressure softens past the stiffness).

        Levenberg-Marquardt: the diagonal is raised by a growing multiple of itself until the
        solve points downhill; the plain gradient step is the last resort.
        """
        diag = np.abs(data[self.pattern.diag_slot])
        for mu in (1e-2, 1e-1, 1.0, 10.0, 100.0):
            shifted = data.copy()
            shifted[self.pattern.diag_slot] += mu * diag
            step = self._solve(shifted, -r)
            if np.dot(r, step) < 0.0:
                return step
        return -r / diag.max()

    def _line_search(self, x, step, r, potential, far):
        """x + t step, t halved until E decreases enough (Armijo) and no Neo-Hookean element inverts.

        The energy test is used only far from the solution and while the expected decrease
        stands clear of the round-off of E (whose terms cancel to about eps * sum V mu); near the
        solution, or if no trial passes it, the full step guarded against inversion is taken.
        """
        slope = float(np.dot(r, step))
        if far and -slope > self._energy_resolution:
            E0 = potential(x)
            t = 1.0
            for _ in range(30):
                trial = x.copy()
                trial.ravel()[self.pattern.dof_of_free] += t * step
                if potential(trial) <= E0 + 1e-4 * t * slope:
                    return trial
                t *= 0.5
        return self._uninverted(x, step)

    def _uninverted(self, x, step):
        """x + t step with t halved until no element is inverted (the Neo-Hookean energy needs J > 0)."""
        e, free = self.elements, self.pattern.dof_of_free
        t = 1.0
        for _ in range(30):
            trial = x.copy()
            trial.ravel()[free] += t * step
            if self.law == COROTATIONAL_LAW or assembly.min_jacobian(trial, e.tris, e.grad) > 0.0:
                return trial
            t *= 0.5
        return None


class FingerSim:
    """A model and its current state: the object a node or an environment holds."""

    def __init__(self, config: FingerConfig | None = None, model: FingerModel | None = None):
        self.model = model or FingerModel(config)
        self.state = self.model.initial_state()
        self.last: StepResult | None = None

    def reset(self) -> Observation:
        self.state = self.model.initial_state()
        self.last = None
        return self.observe()

    def observe(self) -> Observation:
        return self.model.observe(self.state)

    def step(self, command: float) -> StepResult:
        result = self.model.step(self.state, command)
        self.state = result.state
        self.last = result
        return result

    def save(self, path) -> None:
        self.state.save(path)

    def restore(self, path_or_state) -> None:
        state = path_or_state if isinstance(path_or_state, FingerState) else FingerState.load(Path(path_or_state))
        self.model.check_state(state)
        self.state = state.copy()
