"""The finger: a model built once, a state that moves, and ``step`` between them.

Dynamics: M a + C v + g(x) + f_c(x) = f_p(x, p) + M gravity, with g the internal force (the
gradient of the strain energy), f_c the self-contact force (the gradient of a log barrier on
the gaps between facing walls), f_p the follower chamber pressure, lumped mass M and Rayleigh
damping C = alpha M + beta K(x_n), K taken at the start of each substep. Each substep is one
SDIRK2 (or backward-Euler) stage, v = c_v (x - x_n) - b_v and a = c_a (x - x_n) - b_a, so
it is the minimum of one incremental potential, solved by Newton with the exact (symmetric)
tangent (c_a + alpha c_v) M + beta c_v K_n + K(x) + K_c(x) - p depth d2A/dx2, or by one
linear solve in ``linearized`` mode.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np
import qdldl
from finger_common.lockstep import REFUSED, limit_pressure

from . import assembly, contact, pressure
from .config import FingerConfig
from .errors import ConfigError, ElementInversionError, FingerSimError, InvalidCommandError, NewtonDivergenceError
from .geometry import LIMITING, Mesh, build_mesh
from .materials import COROTATIONAL as COROTATIONAL_LAW
from .materials import LAWS, lame
from .stepping import MAX_REFINEMENT, SDIRK_GAMMA, advance  # noqa: F401 (re-exported)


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
    substep: float = 0.0
    """[s] where error-controlled stepping starts the next period (0: the configured substeps)."""

    def copy(self) -> "FingerState":
        return FingerState(self.x.copy(), self.v.copy(), self.pressure, self.time, self.step, self.model_id,
                           self.substep)

    def save(self, path) -> None:
        """Write an .npz archive to exactly this path (numpy would append .npz to a bare name)."""
        with open(path, "wb") as f:
            np.savez(f, x=self.x, v=self.v, pressure=self.pressure, time=self.time, step=self.step,
                     model_id=self.model_id, substep=self.substep)

    @classmethod
    def load(cls, path) -> "FingerState":
        try:
            with np.load(path, allow_pickle=False) as f:
                return cls(f["x"].copy(), f["v"].copy(), float(f["pressure"]), float(f["time"]), int(f["step"]),
                           str(f["model_id"]), float(f["substep"]) if "substep" in f.files else 0.0)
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
    contact_force: float = 0.0
    """Total normal force [N] the facing walls exert on each other (sum over contact pairs)."""
    contact_pressure: float = 0.0
    """Largest contact pressure [Pa]: a node's contact force over its share of the wall (half
    its two boundary segments) times depth."""
    min_gap: float = math.inf
    """Smallest distance [m] between a wall node and a facing wall segment (inf: no contact candidates)."""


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
    """Substeps tried and not kept: split in two after a Newton failure, or (error control)
    over the tolerance."""
    substeps: int = 0
    """Substeps the period took (accepted ones)."""
    error: float = 0.0
    """[rad] the largest local error estimate of the period's substeps (0 for fixed substeps)."""


STATIC_RTOL = 1e-10
RESOLVED_STEP = 1e-12
"""A Newton step shorter than this fraction of the largest coordinate (0.1 pm on the finger) ends
the iteration as converged: its residual is then round-off (2026-12-24: a 0 Pa release on the
8k-node model stalled at 7.2e-8 N against newton_atol 1e-9 N, its steps 7e-18 m)."""
  # the bending mode is soft: a static residual of 1e-6 leaves ~0.02 deg of angle


# solver settings that only choose how time is stepped, not what is simulated
TIME_STEPPING = ("dt", "substeps", "tolerance", "scheme", "mode", "newton_rtol", "newton_atol", "newton_share",
                 "max_iterations")


class FingerModel:
    """Geometry, mesh, materials and solver settings, built once; holds no state."""

    def __init__(self, config: FingerConfig | None = None, mesh: Mesh | None = None):
        self.config = c = config or FingerConfig()
        if mesh is None:
            try:
                mesh = build_mesh(c.geometry, c.mesh_nodes, c.mesh_min_angle, c.mesh_order)
            except (ValueError, RuntimeError) as exc:
                raise ConfigError(f"mesh_nodes = {c.mesh_nodes}, mesh_order = {c.mesh_order}: the mesher "
                                  f"cannot build this mesh ({exc})") from None
        elif mesh.order != c.mesh_order:
            raise ConfigError(f"the mesh given has order {mesh.order}, the setting mesh_order is {c.mesh_order}")
        self.mesh = m = mesh
        self.law = LAWS[c.material.law]
        depth = c.geometry.depth
        mu_s, lam_s = lame(c.material.young, c.material.poisson)
        mu_l, lam_l = lame(c.material.young * c.material.limiting_stiffness_ratio, c.material.limiting_poisson)
        limiting = m.region == LIMITING
        self.elements = e = assembly.make_elements(
            m.nodes, m.connectivity, depth, np.where(limiting, mu_l, mu_s), np.where(limiting, lam_l, lam_s))
        # self-contact: the node-segment pairs of the outer wall that may meet, fixed at rest so
        # that the matrix pattern (and its symbolic factorisation) never changes
        k = c.contact
        segments = m.boundary if m.boundary is not None else np.zeros((0, 2), np.int64)
        if k.enabled and len(segments):
            self.contact_pairs = contact.find_candidates(m.nodes, segments, k.search_radius)
        else:
            self.contact_pairs = contact.ContactPairs(np.zeros(0, np.int64), np.zeros((0, 2), np.int64))
        self._pair_nodes = np.ascontiguousarray(
            np.column_stack([self.contact_pairs.node, self.contact_pairs.seg]).astype(np.int64).reshape(-1, 3))
        self._dhat = k.activation_distance
        # the barrier per unit wall length, spread over the boundary nodes by their share of the wall
        self._tributary = tributary = contact.node_stiffness(m.nodes, segments, self.contact_pairs.node, 1.0)  # [m]
        self._kappa = contact.per_length_stiffness(c.material.young, depth, self._dhat, k.stiffness) * tributary
        self.pattern = pat = assembly.make_pattern(m.n_nodes, m.connectivity, m.clamped, (self._pair_nodes,))
        self._pair_slots = assembly.block_slots(pat, self._pair_nodes)
        self._pair_hess = np.zeros((len(self._pair_nodes), 6, 6))
        self.node_mass = node_mass = assembly.lumped_mass(e, c.material.density, m.n_nodes)
        self.mass_free = np.repeat(node_mass, 2)[pat.dof_of_free]
        self._total_mass = float(node_mass.sum())
        # pressure: A(x) as weighted cross products; its stiffness has constant entries, scaled by -p * depth
        self._area_terms = pressure.all_cross_terms(m.chambers, m.order)
        r, cl, v = pressure.area_hessian_entries(*self._area_terms)
        fr, fc = pat.free_of_dof[r], pat.free_of_dof[cl]
        keep = (fr >= 0) & (fc >= 0) & (fr <= fc)
        self._area_slots = assembly.find_slots(pat, fr[keep], fc[keep])
        self._area_vals = v[keep]
        self._tip_bottom, self._tip_top = m.tip_face[0], m.tip_face[-1]
        self._base_centre = np.array([0.0, 0.5 * c.geometry.height])
        self._rest_tip_dir = m.nodes[self._tip_top] - m.nodes[self._tip_bottom]
        self._solver = None
        self._converged_tangent = (None, None)  # (x, K(x)) of the last converged stage
        # energies below this are round-off: the element terms of E cancel to ~eps * sum V mu
        self._energy_resolution = 1e4 * np.finfo(float).eps * float(np.sum(e.volume * (e.mu + e.lam)))
        settings = c.to_dict()
        settings.pop("rom_file")  # a reduced model of this model runs with the same states
        mesh_bytes = np.ascontiguousarray(m.nodes).tobytes() + np.ascontiguousarray(m.connectivity).tobytes()
        self.id = hashlib.sha256(mesh_bytes + repr(settings).encode()).hexdigest()[:16]
        # the model without its time stepping: what a reduced model's basis and cubature depend on
        for key in TIME_STEPPING:
            settings["solver"].pop(key)
        self.space_id = hashlib.sha256(mesh_bytes + repr(settings).encode()).hexdigest()[:16]

    @property
    def description(self) -> str:
        """One line for logs: what this model is."""
        c = self.config
        return (f"full model, {self.mesh.n_nodes} nodes of order {c.mesh_order}, contact "
                f"{'on' if c.contact.enabled else 'off'}, {c.solver.scheme} x {c.solver.substeps}")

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
        volume = self.config.geometry.depth * pressure.area(x, *self._area_terms)
        force, peak, gap = self.contact_state(x)
        return Observation(state.time, theta, omega, -math.atan2(chord[1], chord[0]), tip, volume, state.pressure,
                           force, peak, gap)

    def contact_state(self, x) -> tuple[float, float, float]:
        """(total contact force [N], peak contact pressure [Pa], smallest gap [m]) at positions x."""
        pn = self._pair_nodes
        if not len(pn):
            return 0.0, 0.0, math.inf
        f = contact.pair_forces(x, pn[:, 0], pn[:, 1:], self._dhat, self._kappa)
        per_node = np.zeros(len(x))
        np.add.at(per_node, pn[:, 0], f)
        with np.errstate(divide="ignore", invalid="ignore"):
            pressure_of_node = np.where(self._tributary > 0, per_node / (self._tributary * self.config.geometry.depth), 0.0)
        return float(f.sum()), float(pressure_of_node.max()), float(contact.min_distance(x, pn[:, 0], pn[:, 1:]))

    def min_J(self, state: FingerState) -> float:
        return float(assembly.min_jacobian(state.x, self.elements.tris, self.elements.grad))

    # ---- physics pieces (also what the tests check by finite differences) ---------------
    def internal_force(self, x, with_tangent=True):
        """(g (n, 2), tangent data in the pattern, min J) at positions x."""
        e = self.elements
        g = np.zeros_like(x)
        data = np.zeros(self.pattern.nnz)
        mj = assembly.assemble_internal(self.law, x, e.tris, e.grad, e.weight, e.mu, e.lam,
                                        self.pattern.elem_slot, g, data, with_tangent)
        return g, data, mj

    def strain_energy(self, x) -> float:
        e = self.elements
        return float(assembly.internal_energy(self.law, x, e.tris, e.grad, e.weight, e.mu, e.lam))

    def contact_energy(self, x) -> float:
        """The barrier's energy [J]: 0 while every gap exceeds the activation distance, inf at contact."""
        pn = self._pair_nodes
        return float(contact.energy(x, pn[:, 0], pn[:, 1:], self._dhat, self._kappa)) if len(pn) else 0.0

    def add_contact(self, x, force, data):
        """force += the barrier's gradient (minus the contact force); data += its exact Hessian
        (data None: the Hessian blocks are kept for ``scatter_contact_hessian``)."""
        pn = self._pair_nodes
        if not len(pn):
            return
        contact.add_gradient_and_hessian(x, pn[:, 0], pn[:, 1:], self._dhat, self._kappa, force, self._pair_hess)
        if data is not None:
            self.scatter_contact_hessian(data)

    def scatter_contact_hessian(self, data):
        """data += the contact Hessian blocks of the last ``add_contact``."""
        if len(self._pair_nodes):
            assembly.scatter_blocks(data, self._pair_slots, self._pair_hess)

    def chamber_area(self, x) -> float:
        """Area [m^2] the chamber walls enclose (their edges straight or quadratic)."""
        return float(pressure.area(x, *self._area_terms))

    def pressure_force(self, x, p):
        """Follower force (n, 2) of gauge pressure p on every chamber wall."""
        f = np.zeros_like(x)
        pressure.add_area_gradient(x, *self._area_terms, p * self.config.geometry.depth, f)
        return f

    def add_pressure_stiffness(self, data, p):
        """data += d(-f_p)/dx in the pattern: the load's exact stiffness."""
        assembly.scatter_add(data, self._area_slots, self._area_vals, -p * self.config.geometry.depth)

    # ---- stepping ----------------------------------------------------------------------
    def limit(self, command: float, previous: float) -> tuple[float, str]:
        """The pressure the finger gets for a command, and which limit changed it ('' for none)."""
        lim = self.config.limits
        return limit_pressure(command, previous, lim.p_max, lim.max_rate, self.config.solver.dt)

    def accept(self, state: FingerState, command) -> tuple[float, float, str]:
        """(command as a float, pressure applied, limit that acted) or InvalidCommandError; checks the state."""
        try:
            requested = float(command)
        except (TypeError, ValueError):
            raise InvalidCommandError(f"pressure command must be a number, got {command!r}") from None
        p, why = self.limit(requested, state.pressure)
        if why == REFUSED:
            raise InvalidCommandError(f"pressure command is {requested}: refused, state unchanged")
        self.check_state(state)
        return requested, p, why

    def step(self, state: FingerState, command: float, record: list | None = None) -> StepResult:
        """Advance one control period under a pressure command [Pa]; ``state`` is not modified.
        ``record``, a list, receives each accepted substep's stages (finger_sim.stepping.advance),
        which StepSensitivity differentiates without stepping again."""
        requested, p, why = self.accept(state, command)
        s = self.config.solver
        period = advance(self, s, state, state.x, state.v, p, state.substep, record=record)
        new = FingerState(period.x, period.v, p, state.time + s.dt, state.step + 1, self.id, period.last_substep)
        mj = self.min_J(new)
        if not mj > 0.0:
            raise ElementInversionError(
                f"element inverted (min J = {mj:.3g}) at p = {p:.6g} Pa, t = {new.time:.4g} s: "
                f"the {self.config.material.law} law or the mesh is past its validity",
                state.copy(), p, dict(min_J=mj))
        return StepResult(new, self.observe(new), requested, p, why, period.iterations, mj, period.rejected,
                          period.substeps, period.error)

    # ---- the plant protocol of finger_sim.stepping ---------------------------------------
    def stage(self, state0, x_n, p, h, coef, candidate, fallback, backward_euler):
        """One implicit stage from x_n: (x, Newton iterations, damping point). SDIRK2 starts Newton
        at ``candidate`` where it is valid (else at ``fallback``, else x_n) and takes the damping
        tangent there; backward Euler takes it at x_n."""
        if backward_euler:
            x, its = self._implicit_step(state0, x_n, p, h, coef, start=candidate)
            return x, its, x_n
        pred = self._valid_or(candidate, x_n if fallback is None else fallback)
        try:
            x, its = self._implicit_step(state0, x_n, p, h, coef, start=pred, damping_at=pred)
        except NewtonDivergenceError:  # the predictor overshoots after a sudden jump: start from stage 1
            if fallback is None:
                raise
            x, its = self._implicit_step(state0, x_n, p, h, coef, start=fallback, damping_at=pred)
        return x, its, pred

    def angle_error(self, x, dx) -> float:
        """[rad] the size of a position error dx at x: the tip angle's change, or the rms (mass-
        weighted) displacement over the finger's length, whichever is larger."""
        d = x[self._tip_top] - x[self._tip_bottom]
        dd = dx[self._tip_top] - dx[self._tip_bottom]
        tip = abs(d[0] * dd[1] - d[1] * dd[0]) / (d @ d)
        rms = math.sqrt(float(self.node_mass @ np.einsum("ij,ij->i", dx, dx)) / self._total_mass)
        return max(tip, rms / self.config.geometry.length)

    def _valid_or(self, x, fallback):
        """x if no element is inverted there and it crosses no wall from fallback, else fallback."""
        ok = (assembly.min_jacobian(x, self.elements.tris, self.elements.grad) > 0.0
              and self._cross_free_fraction(fallback, (x - fallback).ravel()[self.pattern.dof_of_free]) >= 1.0)
        return x if ok else fallback

    def _material_tangent(self, x):
        """K(x) in the pattern (material part only); from the last converged stage when it ended at x."""
        cached_x, cached_K = self._converged_tangent
        if cached_x is not None and np.array_equal(cached_x, x):
            return cached_K
        return self.internal_force(x)[1]

    def _solve(self, data, rhs):
        """LDL^T of the system matrix; the ordering and symbolic analysis are done once per model."""
        if self._solver is None:
            self._matrix = self.pattern.matrix(data.copy())
            self._solver = qdldl.Solver(self._matrix, upper=True)
        else:
            self._matrix.data[:] = data
            self._solver.update(self._matrix, upper=True)
        return self._solver.solve(rhs)

    def equilibrium(self, state: FingerState, pressure_pa: float, max_steps: int = 5000, depth: int = 0) -> FingerState:
        """Static equilibrium g(x) + f_c(x) = f_p(x) under a pressure: the quasi-static pressure-angle curve.

        Static Newton with the energy line search first; if it fails (under pressure the bending
        mode is far softer than the tangent at rest suggests, and a large jump overshoots), the
        path is relaxed by backward-Euler steps with the velocity dropped after each
        (pseudo-transient continuation, the damping acting as a trust region), then finished by
        a static Newton to the solver's tolerance. If that fails too, the pressure is raised from
        the state's in halves.
        """
        self.check_state(state)
        p = float(pressure_pa)
        try:
            x = self._relax(state, state.x, p, max_steps)
        except NewtonDivergenceError:
            # contact makes the path non-smooth: continue in two halves (down to 1/16 of the jump)
            if depth >= MAX_REFINEMENT:
                raise
            half = self.equilibrium(state, 0.5 * (state.pressure + p), max_steps, depth + 1)
            x = self.equilibrium(half, p, max_steps, depth + 1).x
        zero = np.zeros_like(state.x)
        return FingerState(x, zero.copy(), p, state.time, state.step, self.id)

    def _relax(self, state, x, p, max_steps):
        """Static Newton from x; if it fails, pseudo-transient continuation, then static Newton."""
        zero = np.zeros_like(x)
        try:
            return self._implicit_step(state, x, p, None, None, newton=True, rtol=STATIC_RTOL)[0]
        except NewtonDivergenceError:
            h = max(self.config.solver.rayleigh_stiffness, 1e-3)
            for _ in range(max_steps):
                x_new, _ = self._implicit_step(state, x, p, h, (1.0 / h, None, 1.0 / h ** 2, zero), newton=True)
                moved = np.abs(x_new - x).max()
                x = x_new
                if moved < 1e-7 * self.config.geometry.length:
                    break
            return self._implicit_step(state, x, p, None, None, newton=True, rtol=STATIC_RTOL)[0]

    def _implicit_step(self, state0, x_n, p, h, coef, start=None, newton=None, rtol=None, damping_at=None):
        """Positions after one implicit stage of length h (h=None: static equilibrium).

        With v = c_v dx - b_v and a = c_a dx - b_a (dx = x - x_n; ``coef`` = (c_v, b_v, c_a, b_a)), the
        stage minimises the incremental potential
            E(x) = dx.[(c_a + alpha c_v) M + beta c_v K_n] dx / 2 - dx.[M (b_a + alpha b_v) + beta K_n b_v]
                   + W(x) + B(x) - p depth A(x) - dx.f_g,
        with W the strain energy and B the contact barrier; its gradient is the stage's residual
        and its Hessian the tangent. Newton steps are kept by an Armijo backtracking on E, which
        also keeps the Neo-Hookean law away from inverted elements (E = inf there), and every
        trial is first cut to the largest fraction of the step that crosses no wall. K_n is the
        material tangent at ``damping_at`` (default x_n): SDIRK2 takes it at each stage's
        predictor, so that the damping matrix lags the stage by O(h^2), not O(h); when Newton
        starts there, its first assembly is that tangent and costs nothing.
        """
        c, pat = self.config, self.pattern
        s = c.solver
        newton = s.mode == "newton" if newton is None else newton
        rtol = s.newton_rtol if rtol is None else rtol
        free = pat.dof_of_free
        mass = self.mass_free
        f_grav = (self.node_mass[:, None] * np.asarray(c.gravity)[None, :]).ravel()[free]
        alpha, beta = s.rayleigh_mass, s.rayleigh_stiffness
        b_v = b_v_free = None
        if h is None:
            beta = 0.0
            inertia_rhs = np.zeros(pat.n_free)
            diag_coef = np.zeros(pat.n_free)
            c_v = 0.0
        else:
            c_v, b_v, c_a, b_a = coef
            b_v_free = None if b_v is None else np.ascontiguousarray(b_v.ravel()[free])
            inertia_rhs = mass * (b_a.ravel()[free] + (0.0 if b_v_free is None else alpha * b_v_free))
            diag_coef = mass * (c_a + alpha * c_v)
        K_n = None
        damp_force = np.empty(pat.n_free)

        def potential(x):
            dx = (x - x_n).ravel()[free]
            W = self.strain_energy(x)
            if not np.isfinite(W):
                return np.inf
            E = 0.5 * np.dot(diag_coef * dx, dx) - np.dot(inertia_rhs + f_grav, dx) + W + self.contact_energy(x)
            E -= p * self.config.geometry.depth * self.chamber_area(x)
            if K_n is not None:
                E += 0.5 * beta * c_v * np.dot(dx, assembly.sym_matvec(pat.indptr, pat.indices, K_n, dx, damp_force))
            return E

        # Newton starts from ``start`` (a predictor) where it inverts and crosses nothing, else
        # from x_n, and takes K(x_n) from the previous stage's last assembly; one linearised
        # step starts at x_n and takes K(x_n) from its first assembly.
        x = x_n
        damped = h is not None and beta > 0
        if newton and start is not None:
            if (assembly.min_jacobian(start, self.elements.tris, self.elements.grad) > 0.0
                    and self._cross_free_fraction(x_n, (start - x_n).ravel()[free]) >= 1.0):
                x = start
        if damped and (newton or damping_at is not None) and not (damping_at is not None and x is damping_at):
            K_n = self._material_tangent(x_n if damping_at is None else damping_at)
        ref = None
        rnorm = np.inf
        base_rhs = inertia_rhs
        for it in range(1, s.max_iterations + 1):
            g, data, mj = self.internal_force(x)
            if damped and K_n is None:
                K_n = data.copy()  # x is the first iterate, the damping point, here
            if damped and it == 1:
                if b_v is not None:  # the damping of the stage's b_v: beta K_n b_v
                    inertia_rhs = base_rhs + beta * assembly.sym_matvec(pat.indptr, pat.indices, K_n, b_v_free,
                                                                        np.empty(pat.n_free))
            self.add_contact(x, g, None)
            f_p = self.pressure_force(x, p).ravel()[free]
            dx = (x - x_n).ravel()[free]
            r = diag_coef * dx - inertia_rhs + g.ravel()[free] - f_p - f_grav
            if K_n is not None:
                r += beta * c_v * assembly.sym_matvec(pat.indptr, pat.indices, K_n, dx, damp_force)
            if ref is None:
                ref = max(np.linalg.norm(f_p + f_grav), np.linalg.norm(inertia_rhs), s.newton_atol)
            rnorm = np.linalg.norm(r)
            if not np.isfinite(rnorm):
                raise NewtonDivergenceError(f"non-finite residual at p = {p:.6g} Pa", state0.copy(), p,
                                            dict(iteration=it))
            if newton and (rnorm <= s.newton_atol or rnorm <= rtol * ref):
                self._converged_tangent = (x, data)
                return x, it - 1
            self.scatter_contact_hessian(data)
            data[pat.diag_slot] += diag_coef
            if K_n is not None:
                data += (beta * c_v) * K_n
            self.add_pressure_stiffness(data, p)
            step = self._solve(data, -r)
            if newton and np.abs(step).max() <= RESOLVED_STEP * np.abs(x).max():
                # x is resolved: what is left of the residual is round-off, the stage matrix (its
                # damping beta K / h large on short substeps) times a few ulps of x
                self._converged_tangent = (None, None)  # data holds the whole stage matrix now
                return x, it - 1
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

    def _cross_free_fraction(self, x, step) -> float:
        """The largest t <= 1 (continuous collision detection, with a margin) for which x + s step,
        s in [0, t], keeps every wall node off the facing wall."""
        pn = self._pair_nodes
        if not len(pn):
            return 1.0
        d = np.zeros_like(x)
        d.ravel()[self.pattern.dof_of_free] = step
        return float(contact.max_step(x, d, pn[:, 0], pn[:, 1:]))

    def _line_search(self, x, step, r, potential, far):
        """x + t step, t halved until E decreases enough (Armijo) and no Neo-Hookean element inverts.

        t starts at the largest fraction of the step that crosses no wall. The energy test is
        used only far from the solution and while the expected decrease stands clear of the
        round-off of E (whose terms cancel to about eps * sum V mu); near the solution, or if no
        trial passes it, the full (wall-safe) step guarded against inversion is taken.
        """
        t0 = self._cross_free_fraction(x, step)
        slope = float(np.dot(r, step))
        if far and -slope > self._energy_resolution:
            E0 = potential(x)
            t = t0
            for _ in range(30):
                trial = x.copy()
                trial.ravel()[self.pattern.dof_of_free] += t * step
                if potential(trial) <= E0 + 1e-4 * t * slope:
                    return trial
                t *= 0.5
        return self._uninverted(x, step, t0)

    def _uninverted(self, x, step, t=1.0):
        """x + t step with t halved until no element is inverted (the Neo-Hookean energy needs J > 0)."""
        e, free = self.elements, self.pattern.dof_of_free
        for _ in range(30):
            trial = x.copy()
            trial.ravel()[free] += t * step
            if self.law == COROTATIONAL_LAW or assembly.min_jacobian(trial, e.tris, e.grad) > 0.0:
                return trial
            t *= 0.5
        return None
