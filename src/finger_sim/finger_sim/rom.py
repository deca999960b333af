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
of the mesh. The kernels are in rom_kernels, the building in rom_build; this module re-exports both.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from . import contact
from .errors import ElementInversionError, FingerSimError, NewtonDivergenceError
from .model import FingerModel, FingerState, Observation, StepResult
from .stepping import advance
from .rom_build import (RomError, RomReport, collect_snapshots, fit_reduced_model, greedy_cubature, pod_basis,
                        point_gradients, training_pressures)
from .rom_kernels import (NEAR_MARGIN, NEWTON_MAX_ITERATIONS, NEWTON_NO_DESCENT, NEWTON_NONFINITE, NEWTON_OK,
                          NEWTON_TOUCH, angle_size, contact_positions, near_step, newton_stage,
                          point_force_columns, reduced_contact, reduced_energy, reduced_energy_force_tangent,
                          reduced_force_and_tangent)

__all__ = [
    "NEAR_MARGIN", "NEWTON_MAX_ITERATIONS", "NEWTON_NO_DESCENT", "NEWTON_NONFINITE", "NEWTON_OK", "NEWTON_TOUCH",
    "SHIPPED", "ReducedFinger", "RomError", "RomReport", "build_rom", "collect_snapshots", "compare",
    "contact_positions", "greedy_cubature", "load_rom", "main", "newton_stage", "one_blas_thread", "pod_basis",
    "point_force_columns", "point_gradients", "reduced_contact", "reduced_energy", "reduced_force_and_tangent",
    "shipped_rom", "training_pressures", "validation_history",
]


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


class ReducedState(FingerState):
    """A reduced model's state: its coordinates q and velocities qd, with the full positions and
    velocities reconstructed only when something reads them (the mesh topic, a save, a bag).

    Reconstructing x = X + Phi q and v reads the whole basis (about 4 MB) and cost as much as
    the Newton iterations of a steady step. The arrays it gives are read-only, so q stays the
    truth; ``copy()`` gives an ordinary, writable FingerState. Assigning x or v is allowed and
    makes the reduced model project the new arrays at its next step."""

    def __init__(self, rom: "ReducedFinger", q, qd, pressure, time, step, model_id, substep):
        self._rom, self.q, self.qd, self._x, self._v = rom, q, qd, None, None
        self.pressure, self.time, self.step, self.model_id, self.substep = pressure, time, step, model_id, substep

    @property
    def x(self):
        if self._x is None:
            self._x = self._rom.to_x(self.q)
            self._x.flags.writeable = False
        return self._x

    @x.setter
    def x(self, value):
        self._x, self.q = value, None

    @property
    def v(self):
        if self._v is None:
            self._v = self._rom.to_v(self.qd)
            self._v.flags.writeable = False
        return self._v

    @v.setter
    def v(self, value):
        self._v, self.qd = value, None

    def __reduce__(self):  # pickled (ray, multiprocessing) as the ordinary state it stands for
        return FingerState, (self.x, self.v, self.pressure, self.time, self.step, self.model_id, self.substep)


class ReducedFinger:
    """The reduced model: the full model's interface (step, observe, initial_state, limit, ...)."""

    reuse_tangent = True
    """Newton's stages iterate on the tangent at their start, taken afresh only where that
    converges slowly (rom_kernels.newton_stage); False takes it at every iterate. Both stop at
    the same residual; benchmarks/bench_default.py --tangent compares them."""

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
        self._dhat = full._dhat
        self._kappa = np.ascontiguousarray(full._kappa[self._contact_nodes]) if len(pairs) else np.zeros(0)
        # the pairs near the walls' positions at an anchor, kept from stage to stage (rom_kernels.near_step)
        self._anchor = np.full((len(self._contact_nodes), 2), np.inf)
        self._near = self._pair_local[:0].copy()
        self._energy_resolution = full._energy_resolution
        self._converged = (None, None, np.inf)  # (q, reduced tangent, min J) of the last converged stage
        top, bottom = full._tip_top, full._tip_bottom
        self._tip_rest = X[top] - X[bottom]
        self._tip_phi = np.ascontiguousarray(self._phi_nodes[top] - self._phi_nodes[bottom])  # (2, r)
        self._tip_nodes = tuple((X[n].copy(), np.ascontiguousarray(self._phi_nodes[n])) for n in (top, bottom))
        self._tributary = full._tributary[self._contact_nodes] if len(pairs) else np.zeros(0)
        self._sqrt_mass = math.sqrt(full._total_mass)
        self._rms_scale = 1.0 / self._sqrt_mass / full.config.geometry.length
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

    def _keeps_q(self, state) -> bool:
        """Whether ``state`` is this model's own and still holds its q (not a full state, nor one
        whose x was assigned since)."""
        return isinstance(state, ReducedState) and state._rom is self and state.q is not None

    def check_state(self, state: FingerState) -> None:
        if self._keeps_q(state):
            if state.model_id != self.id:
                raise FingerSimError(f"state belongs to another model (model id {state.model_id!r}, this one {self.id!r})")
            return
        self.full.check_state(state)

    def observe(self, state):
        """The full model's observation, computed from q where the state keeps it: the tip's two
        nodes, the exact chamber area and the wall nodes, without the whole mesh."""
        if not (self._keeps_q(state) and state.qd is not None):
            return self.full.observe(state)
        full, q = self.full, state.q
        top, bottom = self._tip_nodes
        x_top, x_bottom = top[0] + top[1] @ q, bottom[0] + bottom[1] @ q
        d = x_top - x_bottom
        d0 = full._rest_tip_dir
        theta = -math.atan2(d0[0] * d[1] - d0[1] * d[0], d0 @ d)
        dv = self._tip_phi @ state.qd
        omega = -(d[0] * dv[1] - d[1] * dv[0]) / (d @ d)
        tip = 0.5 * (x_top + x_bottom)
        chord = tip - full._base_centre
        volume = self.config.geometry.depth * self._area(q)
        force, peak, gap = self._contact_state(q)
        return Observation(state.time, theta, omega, -math.atan2(chord[1], chord[0]), tip, volume, state.pressure,
                           force, peak, gap)

    def _contact_state(self, q) -> tuple[float, float, float]:
        """FingerModel.contact_state on the reconstructed wall nodes only."""
        if not len(self._pair_local):
            return 0.0, 0.0, math.inf
        xc = self._contact_x(q)
        f = contact.pair_forces(xc, self._pair_node, self._pair_seg, self._dhat, self._kappa)
        per_node = np.bincount(self._pair_node, weights=f, minlength=len(xc))
        with np.errstate(divide="ignore", invalid="ignore"):
            pressure_of_node = np.where(self._tributary > 0, per_node / (self._tributary * self.config.geometry.depth), 0.0)
        return float(f.sum()), float(pressure_of_node.max()), float(contact.min_distance(xc, self._pair_node, self._pair_seg))

    def limit(self, command, previous):
        return self.full.limit(command, previous)

    accept = FingerModel.accept  # with this model's limit and check_state, which keep x unread

    def min_J(self, state) -> float:
        return float(self._internal(self._coordinates(state)[0], False)[2])

    # ---- coordinates -------------------------------------------------------------------------
    def to_q(self, x) -> np.ndarray:
        return self._Mphi.T @ (x - self.mesh.nodes).ravel()[self.full.pattern.dof_of_free]

    def to_x(self, q) -> np.ndarray:
        x = self.mesh.nodes.copy()
        x.ravel()[self.full.pattern.dof_of_free] += self.phi @ q
        return x

    def to_v(self, qd) -> np.ndarray:
        v = np.zeros_like(self.mesh.nodes)
        v.ravel()[self.full.pattern.dof_of_free] = self.phi @ qd
        return v

    def _coordinates(self, state: FingerState):
        """(q, qd) of a state: kept by this model's own states, projected otherwise."""
        mine = isinstance(state, ReducedState) and state._rom is self
        q = state.q if self._keeps_q(state) else self.to_q(state.x)
        qd = state.qd if mine and state.qd is not None else self._Mphi.T @ state.v.ravel()[self.full.pattern.dof_of_free]
        return q, qd

    def _contact_x(self, q):
        out = np.empty_like(self._X_c)
        contact_positions(q, self._X_c, self._phi_c, out)
        return out

    # ---- physics in q --------------------------------------------------------------------------
    def _internal(self, q, with_tangent=True, with_energy=False):
        """(force, tangent, smallest J[, strain energy]) of the cubature at q."""
        r = self.modes
        f, K = np.zeros(r), np.zeros((r, r))
        mj, W = reduced_energy_force_tangent(self.law, q, self.G, self._GT, self.w, self.mu, self.lam, f, K,
                                             with_tangent)
        return (f, K, mj, W) if with_energy else (f, K, mj)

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
        """contact.max_step of the motion q + t dq over the near pairs where they cover it."""
        if not len(self._pair_local):
            return 1.0
        xc = self._contact_x(q)
        dxc = np.empty_like(xc)
        contact_positions(dq, np.zeros_like(xc), self._phi_c, dxc)
        t, self._near = near_step(xc, dxc, self._pair_local, self._anchor, self._near, self._dhat + NEAR_MARGIN,
                                  0.5 * NEAR_MARGIN)
        return float(t)

    # ---- stepping --------------------------------------------------------------------------------
    def step(self, state: FingerState, command: float, record: list | None = None) -> StepResult:
        """Advance one control period under a pressure command [Pa]; ``state`` is not modified.
        ``record``: as FingerModel.step's, in q."""
        with one_blas_thread():
            return self._step(state, command, record)

    def _step(self, state: FingerState, command: float, record: list | None = None) -> StepResult:
        requested, p, why = self.accept(state, command)
        s = self.config.solver
        q, qd = self._coordinates(state)
        period = advance(self, s, state, q, qd, p, state.substep, record=record)
        new = ReducedState(self, period.x, period.v, p, state.time + s.dt, state.step + 1, self.id, period.last_substep)
        mj = self._converged[2]
        if not mj > 0.0:
            raise ElementInversionError(f"element inverted (min J = {mj:.3g}) at p = {p:.6g} Pa in the reduced model",
                                        state.copy(), p, dict(min_J=mj))
        return StepResult(new, self.observe(new), requested, p, why, period.iterations, mj, period.rejected,
                          period.substeps, period.error)

    # ---- the plant protocol of finger_sim.stepping -----------------------------------------------
    def stage(self, state0, q_n, p, h, coef, candidate, fallback, backward_euler):
        """One implicit stage in q: (q, Newton iterations, damping point); see _stage."""
        return self._stage(state0, q_n, p, h, coef, candidate, fallback, damping_at_start=not backward_euler)

    def angle_error(self, q, dq) -> float:
        """[rad] the size of an error dq at q: the tip angle's change, or the rms displacement
        (|dq| over the square root of the mass: Phi is mass-orthonormal) over the finger's length."""
        return float(angle_size(q, dq, self._tip_rest, self._tip_phi, self._rms_scale))

    def _stage(self, state0, q_n, p, h, coef, start, fallback=None, damping_at_start=True):
        """Newton on the stage's incremental potential in q (see FingerModel._implicit_step); the
        damping matrix at Newton's first iterate (SDIRK2's predictor) or at q_n (backward Euler).
        Returns (q, Newton iterations, the point the damping matrix was taken at)."""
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
        f, K, mj, W = self._internal(x, True, with_energy=True)
        if not mj > 0.0:  # the predictor inverts an element at a cubature point: start at q_n
            x = q_n
            f, K, mj, W = self._internal(x, True, with_energy=True)
        damping_point = x if damping_at_start else q_n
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
        status, x, its, rnorm, self._near, fresh = newton_stage(
            self.law, self.G, self._GT, self.w, self.mu, self.lam, self._X_c, self._phi_c, self._pair_local,
            self._dhat, self._kappa, self._area0, self._area_grad, self._area_hess,
            q_n, x, f, K, min_J, W, diag, rhs + self._grav, p * depth, K_n, bcv,
            s.newton_atol, s.newton_rtol, s.max_iterations, self._energy_resolution, self._anchor, self._near,
            self.reuse_tangent, self._tip_rest, self._tip_phi, self._rms_scale, s.newton_share * s.tolerance)
        if status == NEWTON_OK:
            self._converged = (x, K if fresh else None, float(min_J[0]))
            return x, its, damping_point
        why = {NEWTON_NONFINITE: "non-finite residual",
               NEWTON_NO_DESCENT: "no Newton step reduces the energy",
               NEWTON_TOUCH: "a wall node touched its segment",
               NEWTON_MAX_ITERATIONS: f"Newton did not converge in {s.max_iterations} iterations"}[status]
        raise NewtonDivergenceError(f"{why} at p = {p:.6g} Pa (reduced model, residual {rnorm:.3g})", state0.copy(), p)


def build_rom(full: FingerModel, modes: int = 30, tolerance: float = 1e-3, **settings) -> ReducedFinger:
    """The reduced model of ``full``, built offline (the settings of rom_build.fit_reduced_model)."""
    return ReducedFinger(full, *fit_reduced_model(full, modes, tolerance, **settings))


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
    ap.add_argument("--fitted-snapshots", type=int, default=200,
                    help="snapshots the cubature is fitted on, evenly spread (default 200; memory: this times "
                         "modes times quadrature points doubles)")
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
        if not 1 <= args.fitted_snapshots <= 100_000:
            raise ConfigError(f"--fitted-snapshots {args.fitted_snapshots}: must be in [1, 100000]")
        rom = build_rom(full, args.modes, args.tolerance, max_snapshots=args.fitted_snapshots, progress=True)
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
